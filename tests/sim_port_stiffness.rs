//! The holder's stiffness at the port, judged on holder-sim at three poses: at the command
//! level it is the robot servo's (a static lateral load of about 2 N at the port deflects the
//! shaft there by what the drives' joint stiffness predicts, within 10 %); at the servo level
//! it is the configured `controller.rcm_stiffness` (800 N/m within 10 %), with the integral
//! action of the disturbance observer and the measured-wrench feed-forward off, which otherwise
//! leave no static deflection to measure.
//!
//! The command level streams positions; a load on the shaft at the port is resisted by the
//! drives' position gains `K = diag(kp)` (holder-sim's `ServoConfig::kp`, on the nominal plant
//! whose model is exact, so its gravity compensation holds the unloaded pose). Statically
//! `tau = J^T F = K dq`, so the port moves by `dp = J_v K^-1 J_v^T F`, `J_v` the linear
//! Jacobian of the shaft's point at the port. The measured stiffness is
//! `holder_lab::metrics::port_stiffness` on the truth: the true lateral wall force over the
//! shaft's true lateral displacement at the port's first rest point, each the change of its
//! mean over the last half second from its mean before the load. The load: the wall's rest point
//! moves 4 mm across the shaft from t = 1 s over 1 s (2 N at 0.5 N/mm); nobody touches the
//! scope, co-working is enabled, and the RCM stays registered where it was.
//!
//! The poses: the scope vertical and tilted 20 degrees either way (`start_tilt_deg`).

#[allow(dead_code, reason = "each test uses part of the rig")]
mod lockstep;

use std::path::PathBuf;

use holder_lab::metrics::{RunLog, TruthSample, port_stiffness};
use holder_model::Model;
use holder_sim::scenario::Scenario;
use holder_sim::servo::ServoConfig;
use holderd::config::Loaded;
use holderd::controller::State;
use lockstep::Rig;
use nalgebra::{Matrix3, SVector, Vector3};
use rcm_core::kinematics::forward;

const LOAD_AT: f64 = 1.0;

fn scenario(tilt_deg: f64) -> Scenario {
    let text = format!(
        "name = \"port-load\"\nduration = 3.5\ninsertion_depth = 0.08\n\
         start_tilt_deg = {tilt_deg:?}\n\
         [trocar]\nshift = [0.004, 0.0, 0.0]\nshift_at = {LOAD_AT:?}\nshift_duration = 1.0\n"
    );
    Scenario::from_toml(&text, "port-load").expect("scenario")
}

/// A port-load run measured: the port stiffness (N/m), the change of the mean wall force (N,
/// world), the mean joint positions under the load, the run's truth and the robot model.
struct Measured {
    stiffness: f64,
    force: Vector3<f64>,
    q: SVector<f64, 6>,
    run: RunLog,
    model: Model<6>,
}

/// `(measured, predicted)` port stiffness, N/m, of the command level at the start tilt
/// `tilt_deg`.
fn stiffness(tilt_deg: f64) -> (f64, f64) {
    let m = measure(tilt_deg, "[controller]\nlevel = \"command\"\n");
    // The prediction at the loaded pose, for the measured change of the wall force.
    let p0 = m.run.truth[0].port;
    let fk = forward(&m.model.chain, &m.q);
    let jv = fk.jacobian(&p0).fixed_rows::<3>(0).into_owned();
    let compliance = ServoConfig::default().kp.map(|k| 1.0 / k);
    let c: Matrix3<f64> =
        jv * nalgebra::SMatrix::<f64, 6, 6>::from_diagonal(&compliance.into()) * jv.transpose();
    let z = m.run.truth.last().expect("truth").rotation * Vector3::z();
    let lateral = |v: Vector3<f64>| v - z * z.dot(&v);
    (
        m.stiffness,
        lateral(m.force).norm() / lateral(c * m.force).norm(),
    )
}

/// The port-load run with the daemon configuration `config` at the start tilt `tilt_deg`.
fn measure(tilt_deg: f64, config: &str) -> Measured {
    let urdf = lockstep::root().join("models/ra605_710.urdf");
    let scenario = scenario(tilt_deg);
    let ticks = (scenario.duration * 1000.0).round() as u64;
    let mut rig = Rig::new(&urdf, config, lockstep::plant("nominal"), scenario, 1.0);
    let mut run = RunLog {
        path: PathBuf::from("lockstep"),
        loaded: Loaded::defaults(),
        tip_offset: rig.model.tool.tip_offset,
        truth: Vec::new(),
        states: Vec::new(),
        sensed: Vec::new(),
        faults: Vec::new(),
    };
    let mut q_end = Vec::new();
    for _ in 0..ticks {
        let tick = rig.tick();
        let t = tick.step.truth;
        let time = tick.step.state.time;
        if time > 0.5 {
            assert_eq!(
                tick.output.state,
                State::CoWorking,
                "tilt {tilt_deg}: co-working"
            );
        }
        run.truth.push(TruthSample {
            t: time,
            hand_force: t.hand_force,
            hand_moment: t.hand_moment,
            wall_force: t.wall.lateral,
            tool: t.tool_pose.translation.vector,
            rotation: t.tool_pose.rotation,
            port: t.wall.point + t.wall.offset,
        });
        if time > 3.0 {
            q_end.push(SVector::<f64, 6>::from(t.q));
        }
    }
    let stiffness = port_stiffness(&run, LOAD_AT).expect("both windows");
    let q = q_end.iter().sum::<SVector<f64, 6>>() / q_end.len() as f64;
    let mean_force = |from: f64, to: f64| {
        let w: Vec<Vector3<f64>> = run
            .truth
            .iter()
            .filter(|s| s.t >= from && s.t < to)
            .map(|s| s.wall_force)
            .collect();
        w.iter().sum::<Vector3<f64>>() / w.len() as f64
    };
    let force = mean_force(3.0, 3.5) - mean_force(LOAD_AT - 1.0, LOAD_AT);
    Measured {
        stiffness,
        force,
        q,
        run,
        model: rig.model,
    }
}

#[test]
fn a_static_load_at_the_port_meets_the_drives_stiffness_at_three_poses() {
    for tilt in [0.0, 20.0, -20.0] {
        let (measured, predicted) = stiffness(tilt);
        println!(
            "tilt {tilt} deg: port stiffness {measured:.0} N/m, the drives predict {predicted:.0} N/m"
        );
        assert!(
            (measured - predicted).abs() <= 0.1 * predicted,
            "tilt {tilt} deg: measured {measured:.0} N/m against {predicted:.0} N/m"
        );
    }
}

#[test]
fn the_servo_levels_rcm_hold_has_its_configured_stiffness_at_three_poses() {
    // The configured stiffness alone: the disturbance observer (integral action) and the
    // measured-wrench feed-forward (which cancels the wall's force in the torques) off, each of
    // which makes the static stiffness far higher (the comparison measures 15 MN/m with both).
    let config = "[controller]\nlevel = \"servo\"\nrcm_stiffness = 800.0\n\
                  disturbance_filter_s = 0.0\nexternal_feedforward = 0.0\n";
    for tilt in [0.0, 20.0, -20.0] {
        let measured = measure(tilt, config).stiffness;
        println!("servo, tilt {tilt} deg: port stiffness {measured:.0} N/m, configured 800 N/m");
        assert!(
            (measured - 800.0).abs() <= 80.0,
            "tilt {tilt} deg: measured {measured:.0} N/m against the configured 800 N/m"
        );
    }
}
