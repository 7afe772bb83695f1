//! The servo level's joint-space disturbance observer (`ServoGains::disturbance_filter`): joint
//! friction and a model's mass error leave no steady RCM error.
//!
//! Plant (`tests/common/plant.rs`): rcm-core's rigid-body dynamics at 1 kHz, but the arm's links
//! 10 % heavier (mass and inertia) than the model the law uses, 2 N m of Coulomb friction on the
//! three main axes (smoothed over 0.01 rad/s), and the torques applied two cycles late. The
//! surgeon pushes 5 N laterally at the grasp point from t = 0.3 s on, so the holder pivots at a
//! steady 0.26 rad/s (the admittance's 2 N m s/rad) through the friction while the gravity error
//! changes with the pose.

mod common;

use common::plant::Plant;
use nalgebra::{SVector, Unit};
use rcm_core::Chain;
use rcm_core::kinematics::forward;
use rcm_core::laws::{self, Input, Params, ServoState};
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::wrench::Wrench;

const DT: f64 = 0.001;

/// The model's arm with every link but the last (which carries the tool) 10 % heavier.
fn heavier(model: &Chain<6>) -> Chain<6> {
    let mut c = *model;
    for j in c.joints.iter_mut().take(5) {
        j.inertia.mass *= 1.1;
        j.inertia.inertia *= 1.1;
    }
    c
}

/// What one run measured.
struct Run {
    /// Largest RCM error over the steady window (1.5 s to 2.5 s), m.
    steady: f64,
    /// Largest RCM error over the whole run, m.
    worst: f64,
    /// Largest second difference of the observer's estimate over the steady window, rad/s^2.
    ripple: f64,
    /// Largest observer estimate over the steady window, rad/s^2.
    estimate: f64,
    /// Pivot angle reached, rad.
    pivot: f64,
}

fn run(filter: f64) -> Run {
    let q0 = common::ra605_pose();
    let mut params = Params::new(common::ra605(), common::tool(), common::admittance());
    params.servo.disturbance_filter = filter;
    params.validate().unwrap();
    let p = &params;
    let shaft0 = Shaft::new(&forward(&p.chain, &q0), &p.tool);
    let trocar = Trocar {
        point: shaft0.tip - shaft0.z * 0.08,
        axis: Unit::new_normalize(shaft0.z),
    };
    let mut plant = Plant::new(heavier(&p.chain), p.tool.payload, p.tool.sensor, q0, DT);
    plant.friction = SVector::from([2.0, 2.0, 2.0, 0.0, 0.0, 0.0]);
    plant.delay = 2;
    plant.prime();
    let mut state = ServoState::start(p, &q0, trocar, Wrench::zero());
    let mut out = Run {
        steady: 0.0,
        worst: 0.0,
        ripple: 0.0,
        estimate: 0.0,
        pivot: 0.0,
    };
    let mut history = [SVector::<f64, 6>::zeros(); 2];
    for n in 0..2500 {
        let t = n as f64 * DT;
        let shaft = Shaft::new(&forward(&p.chain, &plant.q), &p.tool);
        let grasp = shaft.origin + shaft.rotation * p.limits.grasp_point;
        let force = if t >= 0.3 {
            shaft.x * 5.0
        } else {
            shaft.x * 0.0
        };
        let input = Input {
            q: plant.q,
            qd: plant.qd,
            wrench: plant.reading(force, grasp, Wrench::zero()),
            dt: DT,
        };
        let step = laws::servo_step(p, &mut state, &input).unwrap();
        plant.step_torque(&step.tau, force, grasp);
        let shaft = Shaft::new(&forward(&p.chain, &plant.q), &p.tool);
        let e = shaft.rcm_error(&trocar.point).norm();
        out.worst = out.worst.max(e);
        let d = state.disturbance;
        if t >= 1.5 {
            out.steady = out.steady.max(e);
            out.estimate = out.estimate.max(d.amax());
            out.ripple = out.ripple.max((d - history[0] * 2.0 + history[1]).amax());
        }
        history = [d, history[0]];
        out.pivot = shaft.pivot_angle(&trocar.axis);
    }
    out
}

#[test]
fn the_observer_takes_friction_and_mass_error_out_of_the_steady_rcm_error() {
    let with = run(0.02);
    let without = run(0.0);
    println!(
        "steady RCM error: {:.4} mm with the observer, {:.4} mm without ({:.1}x); worst {:.3} / \
         {:.3} mm; pivot {:.3} / {:.3} rad; estimate up to {:.2} rad/s^2, second difference \
         up to {:.2e} rad/s^2",
        with.steady * 1e3,
        without.steady * 1e3,
        without.steady / with.steady,
        with.worst * 1e3,
        without.worst * 1e3,
        with.pivot,
        without.pivot,
        with.estimate,
        with.ripple,
    );
    // Both pivot as the admittance says: the observer does not fight the surgeon.
    assert!(with.pivot > 0.3, "pivoted {} rad", with.pivot);
    assert!((with.pivot - without.pivot).abs() < 0.05 * with.pivot);
    assert!(
        with.steady < 0.5e-3,
        "steady RCM error {} m with the observer",
        with.steady
    );
    assert!(
        without.steady > 5.0 * with.steady,
        "without {} m, with {} m",
        without.steady,
        with.steady
    );
    // Converged, not oscillating: over the steady window the estimate is a real correction
    // whose second difference stays a small fraction of it (an oscillation at a few cycles
    // per period would make them comparable).
    assert!(with.estimate > 0.1, "estimate {} rad/s^2", with.estimate);
    assert!(
        with.ripple < 0.01 * with.estimate,
        "second difference {} against {}",
        with.ripple,
        with.estimate
    );
}

#[test]
fn the_first_step_after_start_updates_no_observer() {
    let q0 = common::ra605_pose();
    let params = Params::new(common::ra605(), common::tool(), common::admittance());
    let shaft = Shaft::new(&forward(&params.chain, &q0), &params.tool);
    let trocar = Trocar {
        point: shaft.tip - shaft.z * 0.08,
        axis: Unit::new_normalize(shaft.z),
    };
    let mut state = ServoState::start(&params, &q0, trocar, Wrench::zero());
    assert!(!state.observer_primed);
    // Started while moving: without a previous velocity the first step cannot measure an
    // acceleration, so it leaves the estimate at zero.
    let input = Input {
        q: q0,
        qd: SVector::from([0.1, -0.2, 0.1, 0.0, 0.3, 0.0]),
        wrench: state.quiet_reading(&params, &q0),
        dt: DT,
    };
    laws::servo_step(&params, &mut state, &input).unwrap();
    assert_eq!(state.disturbance, SVector::<f64, 6>::zeros());
    assert!(state.observer_primed);
    assert_eq!(state.qd_prev, input.qd);
    // The next step measures: the velocity did not change while the law commanded an
    // acceleration, so the estimate moves against it by dt / (T + dt) of it.
    let commanded = state.qdd_cmd;
    let input = Input {
        wrench: state.quiet_reading(&params, &q0),
        ..input
    };
    laws::servo_step(&params, &mut state, &input).unwrap();
    let gain = DT / (params.servo.disturbance_filter + DT);
    let expected = (-commanded * gain).map(|x| x.clamp(-50.0, 50.0));
    assert!(
        (state.disturbance - expected).amax() < 1e-12,
        "{:?} against {:?}",
        state.disturbance,
        expected
    );
    // Off, it stays zero.
    let mut off = params;
    off.servo.disturbance_filter = 0.0;
    let mut state = ServoState::start(&off, &q0, trocar, Wrench::zero());
    for _ in 0..3 {
        laws::servo_step(&off, &mut state, &input).unwrap();
    }
    assert_eq!(state.disturbance, SVector::<f64, 6>::zeros());
}

#[test]
fn disturbance_filter_is_validated() {
    let base = Params::new(common::ra605(), common::tool(), common::admittance());
    for t in [-0.01, f64::NAN, f64::INFINITY] {
        let mut p = base;
        p.servo.disturbance_filter = t;
        assert!(p.validate().is_err(), "disturbance_filter {t}");
    }
}
