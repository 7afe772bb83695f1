//! Timing of rcm-core's kernels and full control steps on the shipped models (RA605-710 with
//! its endoscope, N = 6, and the 7-joint arm, N = 7): FK, frame Jacobian, `Jdot q_dot`, RNEA,
//! CRBA (also from the step's own forward kinematics, and with the servo law's port-inertia
//! solve), gravity, the projectors (SVD, pseudoinverse, null space of 2 x N, 4 x N and 6 x N
//! Jacobians) and one step of each law (the servo step also with its disturbance observer or
//! its payload inertia compensation switched off).
//!
//! Run with `cargo bench --bench core`; medians are reported in docs/performance.md.

use std::hint::black_box;

use criterion::{Criterion, criterion_main};
use holder_harness::{BENCH_Q_ARM7, BENCH_Q_RA605, model_path};
use holder_model::{LoadOptions, load_file};
use nalgebra::{SVector, Unit, Vector3};
use rcm_core::dynamics;
use rcm_core::kinematics::{self, forward};
use rcm_core::laws::{self, CommandState, Input, Params, ServoState, TranslateState};
use rcm_core::linalg::{self, GramSolver, PinvConfig, pinv, svd};
use rcm_core::mass_damper::Admittance;
use rcm_core::rcm::{Shaft, Trocar, rcm_kinematics};
use rcm_core::wrench::{self, Wrench};

fn bench_arm<const N: usize>(c: &mut Criterion, file: &str, q: SVector<f64, N>) {
    let model = load_file::<N>(&model_path(file), &LoadOptions::default()).expect("model loads");
    let params = Params::new(model.chain, model.tool, Admittance::default_holder());
    let chain = &params.chain;
    let qd = SVector::<f64, N>::from_fn(|i, _| 0.3 - 0.1 * i as f64);
    let qdd = SVector::<f64, N>::from_fn(|i, _| 0.5 + 0.2 * i as f64);
    let fk = forward(chain, &q);
    let shaft = Shaft::new(&fk, &params.tool);
    let trocar = Trocar {
        point: shaft.tip - shaft.z * 0.08,
        axis: Unit::new_normalize(shaft.z),
    };
    let tool_point = shaft.origin;
    let sensor = fk.frame(&params.tool.sensor);
    let reading = wrench::payload_wrench(&params.tool.payload, &sensor.rotation, &chain.gravity)
        + Wrench::new(Vector3::new(1.5, -0.5, 0.2), Vector3::new(0.05, 0.02, 0.0));
    let input = Input {
        q,
        qd,
        wrench: reading,
        dt: 1e-3,
    };

    let mut g = c.benchmark_group(format!("n{N}"));
    g.bench_function("fk", |b| {
        b.iter(|| forward(black_box(chain), black_box(&q)))
    });
    g.bench_function("fk+jacobian", |b| {
        b.iter(|| {
            let fk = forward(black_box(chain), black_box(&q));
            let p = fk.frame(&params.tool.tool).translation.vector;
            fk.jacobian(&p)
        })
    });
    g.bench_function("jdot_qdot", |b| {
        b.iter(|| kinematics::jdot_qdot(black_box(&fk), black_box(&qd), black_box(&tool_point)))
    });
    g.bench_function("rnea", |b| {
        b.iter(|| {
            dynamics::rnea(
                black_box(chain),
                black_box(&q),
                black_box(&qd),
                black_box(&qdd),
            )
        })
    });
    g.bench_function("crba", |b| {
        b.iter(|| dynamics::mass_matrix(black_box(chain), black_box(&q)))
    });
    // The servo law's port inertia: the CRBA from the step's own forward kinematics (no sines),
    // with the armature, then `J_c M^-1 J_c^T` through the Cholesky factor (forward
    // substitution only) and its closed-form square root.
    g.bench_function("crba_fk", |b| {
        b.iter(|| dynamics::mass_matrix_with_armature_fk(black_box(chain), black_box(&fk)))
    });
    g.bench_function("port_inertia_inverse", |b| {
        let jc = rcm_kinematics(&fk, &params.tool, &trocar.point, &qd).jc;
        b.iter(|| {
            let m = dynamics::mass_matrix_with_armature_fk(black_box(chain), black_box(&fk));
            let a = linalg::spd_congruence_inverse(&m, &black_box(&jc).transpose())
                .expect("positive definite");
            (a, linalg::spd_sqrt2(&a))
        })
    });
    g.bench_function("gravity", |b| {
        b.iter(|| dynamics::gravity(black_box(chain), black_box(&q)))
    });
    g.bench_function("rcm_kinematics", |b| {
        b.iter(|| {
            rcm_kinematics(
                black_box(&fk),
                &params.tool,
                black_box(&trocar.point),
                black_box(&qd),
            )
        })
    });
    let rk = rcm_kinematics(&fk, &params.tool, &trocar.point, &qd);
    g.bench_function("projector_2xN", |b| {
        b.iter(|| pinv(black_box(&rk.jc), &PinvConfig::default()))
    });
    // The servo law's task-priority decomposition: the task Jacobian restricted to the RCM
    // constraint's null space, `J_t N_c` (4 x N).
    let jtn = rk.jt * pinv(&rk.jc, &PinvConfig::default()).null;
    g.bench_function("projector_4xN", |b| {
        b.iter(|| {
            pinv(
                black_box(&jtn),
                &PinvConfig {
                    rank_tolerance: 1e-9,
                    damping: 0.0,
                },
            )
        })
    });
    // What the servo law computes in its place: the Gram matrix of `J_t N_c` from `J_t` and the
    // RCM constraint's right singular vectors, its Cholesky solve and the condition.
    let b4 = nalgebra::Vector4::new(0.1, -0.2, 0.3, 0.05);
    g.bench_function("gram_solve_4xN", |b| {
        b.iter(|| {
            let jc = black_box(&rk.jc);
            let jt = black_box(&rk.jt);
            let svd_c = svd(jc);
            let rank = svd_c.rank(PinvConfig::default().rank_tolerance);
            let mut gram = jt * jt.transpose();
            for k in 0..rank {
                let w = jt * svd_c.vt.row(k).transpose();
                gram -= w * w.transpose();
            }
            let solver = GramSolver::new(&gram);
            let xi = svd_c.project_null(rank, &(jt.transpose() * solver.solve(&b4)));
            (xi, solver.condition)
        })
    });
    let j6 = fk.jacobian(&tool_point);
    g.bench_function("projector_6xN_damped", |b| {
        b.iter(|| {
            pinv(
                black_box(&j6),
                &PinvConfig {
                    rank_tolerance: 1e-12,
                    damping: 1e-3,
                },
            )
        })
    });
    // Pinocchio's reference figure: Jacobian + damped pseudoinverse + null space + gravity.
    g.bench_function("jacobian+dpinv+null+gravity", |b| {
        b.iter(|| {
            let fk = forward(black_box(chain), black_box(&q));
            let j = fk.jacobian(&fk.frame(&params.tool.tool).translation.vector);
            let p = pinv(
                &j,
                &PinvConfig {
                    rank_tolerance: 1e-12,
                    damping: 1e-3,
                },
            );
            (p, dynamics::gravity(chain, &q))
        })
    });
    let bias = Wrench::zero();
    g.bench_function("step_translate", |b| {
        let start = TranslateState::start(&params, &q, bias);
        b.iter(|| {
            let mut s = start;
            laws::translate_step(black_box(&params), &mut s, black_box(&input)).unwrap()
        })
    });
    g.bench_function("step_command", |b| {
        let start = CommandState::start(&params, &q, trocar, bias);
        b.iter(|| {
            let mut s = start;
            laws::command_step(black_box(&params), &mut s, black_box(&input)).unwrap()
        })
    });
    g.bench_function("step_servo", |b| {
        let start = ServoState::start(&params, &q, trocar, bias);
        b.iter(|| {
            let mut s = start;
            laws::servo_step(black_box(&params), &mut s, black_box(&input)).unwrap()
        })
    });
    // The servo step with its additions switched off one at a time, for their cost: the
    // disturbance observer (primed, so that it runs), and the payload's inertia compensation.
    let mut primed = ServoState::start(&params, &q, trocar, bias);
    laws::servo_step(&params, &mut primed, &input).unwrap();
    g.bench_function("step_servo_primed", |b| {
        b.iter(|| {
            let mut s = primed;
            laws::servo_step(black_box(&params), &mut s, black_box(&input)).unwrap()
        })
    });
    let mut no_observer = params;
    no_observer.servo.disturbance_filter = 0.0;
    g.bench_function("step_servo_primed_no_observer", |b| {
        b.iter(|| {
            let mut s = primed;
            laws::servo_step(black_box(&no_observer), &mut s, black_box(&input)).unwrap()
        })
    });
    let mut no_payload = params;
    no_payload.payload_inertia_compensation = 0.0;
    g.bench_function("step_servo_primed_no_payload_inertia", |b| {
        b.iter(|| {
            let mut s = primed;
            laws::servo_step(black_box(&no_payload), &mut s, black_box(&input)).unwrap()
        })
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    bench_arm::<6>(c, "ra605_710.urdf", SVector::from(BENCH_Q_RA605));
    bench_arm::<7>(c, "arm7.urdf", SVector::from(BENCH_Q_ARM7));
}

/// The criterion group, in a private module so that the function the macro generates is not
/// public API (and needs no documentation).
mod group {
    use super::benches;
    use criterion::{Criterion, criterion_group};
    use std::time::Duration;

    criterion_group! {
        name = core;
        config = Criterion::default()
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        targets = benches
    }
}
criterion_main!(group::core);
