//! The servo law's external-wrench feed-forward: it feeds the wrench the admittance feels
//! (through the admittance's deadbands) and ramps in over `ServoGains::feedforward_ramp` after
//! a (re)start, so that enabling co-working after holding on the quiet reading does not step
//! the torques.
//!
//! The feed-forward's share of the torques is isolated by running the law in lockstep with a
//! copy whose `external_feedforward` is 0, on the same inputs at a fixed configuration: the
//! reference evolves alike in both (the feed-forward does not touch it), so the difference of
//! their torques is the feed-forward alone.

mod common;

use nalgebra::{SVector, Unit, Vector3};
use rcm_core::kinematics::forward;
use rcm_core::laws::{self, Input, Params, ServoState, servo_step};
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::wrench::{self, Wrench};

const DT: f64 = 0.001;

fn setup() -> (Params<6>, Trocar, Shaft) {
    let params = Params::new(common::ra605(), common::tool(), common::admittance());
    params.validate().unwrap();
    let shaft = Shaft::new(&forward(&params.chain, &common::ra605_pose()), &params.tool);
    let trocar = Trocar {
        point: shaft.tip - shaft.z * 0.08,
        axis: Unit::new_normalize(shaft.z),
    };
    (params, trocar, shaft)
}

/// The raw reading at `q` for a force (world, N) at a world point, the tool's weight included.
fn reading(p: &Params<6>, q: &SVector<f64, 6>, force: Vector3<f64>, at: Vector3<f64>) -> Wrench {
    let sensor = forward(&p.chain, q).frame(&p.tool.sensor);
    wrench::payload_wrench(&p.tool.payload, &sensor.rotation, &p.chain.gravity)
        + Wrench::new(force, Vector3::zeros())
            .moved(&at, &sensor.translation.vector)
            .rotated(&sensor.rotation.inverse())
}

/// Torques of the laws `params` in lockstep on the same input at the working pose.
fn torques<const K: usize>(
    params: &[Params<6>; K],
    states: &mut [ServoState<6>; K],
    wrench: Wrench,
) -> [SVector<f64, 6>; K] {
    let input = Input {
        q: common::ra605_pose(),
        qd: SVector::zeros(),
        wrench,
        dt: DT,
    };
    core::array::from_fn(|i| {
        let out = servo_step(&params[i], &mut states[i], &input).unwrap();
        assert_eq!(out.status.flags & laws::FLAG_TORQUE_SATURATED, 0);
        out.tau
    })
}

#[test]
fn the_external_feedforward_ramps_in_after_enable_instead_of_stepping() {
    let (mut base, trocar, shaft) = setup();
    // The arm is held at one configuration while the law's reference moves, so the payload's
    // inertial wrench the law would add back (for its reference's accelerations) never happens:
    // without it the feed-forward is the push's alone, the quantity whose ramp is checked.
    base.payload_inertia_compensation = 0.0;
    let q0 = common::ra605_pose();
    let ramp = base.servo.feedforward_ramp;
    assert_eq!(ramp, 0.2);
    let mut none = base;
    none.servo.external_feedforward = 0.0;
    let mut at_once = base;
    at_once.servo.feedforward_ramp = 0.0;
    let params = [base, none, at_once];
    let mut states = params.map(|p| ServoState::start(&p, &q0, trocar, Wrench::zero()));
    assert!(states.iter().all(|s| s.feedforward_scale == 0.0));

    // Holding: the quiet reading, no feed-forward whatever the ramp. (The law counts the
    // payload's inertia from its reference's motion, so the quiet reading is the state's; the
    // three references move alike, the feed-forward does not touch them.)
    assert_eq!(
        states[0].quiet_reading(&base, &q0),
        laws::quiet_reading(&base, &q0, &Wrench::zero()),
        "at rest the quiet readings agree"
    );
    for _ in 0..100 {
        let quiet = states[0].quiet_reading(&base, &q0);
        let [ramped, without, full] = torques(&params, &mut states, quiet);
        assert_eq!(ramped, without);
        assert_eq!(full, without);
    }
    assert!((states[0].feedforward_scale - 0.5).abs() < 1e-12);

    // Enable with the surgeon already pushing 3 N on the shaft 0.24 m above the trocar.
    for s in &mut states {
        s.restart_feedforward();
    }
    assert_eq!(states[0].feedforward_scale, 0.0);
    let loaded = reading(&base, &q0, shaft.x * 3.0, trocar.point - shaft.z * 0.24);
    let mut previous = SVector::<f64, 6>::zeros();
    let mut largest_step = 0.0f64;
    let mut full_first = 0.0;
    for n in 1..=300 {
        let [ramped, without, full] = torques(&params, &mut states, loaded);
        let (share, whole) = (ramped - without, full - without);
        let scale = (n as f64 * DT / ramp).min(1.0);
        assert!(
            (share - whole * scale).norm() <= 1e-9 * whole.norm(),
            "step {n}: {share:?} against {scale} x {whole:?}"
        );
        assert!((states[0].feedforward_scale - scale).abs() < 1e-12);
        assert_eq!(states[2].feedforward_scale, 1.0);
        if n == 1 {
            full_first = whole.norm();
        }
        largest_step = largest_step.max((share - previous).norm());
        previous = share;
    }
    // A real share (several N m at the joints), reached in steps of about dt / ramp of it,
    // where the unramped law takes it all in the first step.
    assert!(full_first > 0.5, "feed-forward {full_first} N m");
    assert!(
        largest_step < 1.5 * DT / ramp * full_first,
        "largest step {largest_step} N m of {full_first} N m"
    );
}

/// The joint torques `-J(p)^T [f; 0]` of a force `f` (world) at the world point `p` on the
/// tool, as the feed-forward `-k_ext J_s^T w_ext` subtracts them.
fn force_torques(
    p: &Params<6>,
    q: &SVector<f64, 6>,
    f: Vector3<f64>,
    at: Vector3<f64>,
) -> SVector<f64, 6> {
    let j = forward(&p.chain, q).jacobian(&at);
    -(j.fixed_rows::<3>(0).transpose() * f)
}

#[test]
fn a_reading_inside_the_deadbands_feeds_only_its_lateral_force_at_the_trocar() {
    // The rule: the pivot moment, the roll moment and the axial force feed nothing while they
    // are inside their deadbands (the admittance ignores them, so residual bias there moves
    // nothing and feeds nothing); the lateral force at the trocar has no deadband and is fed
    // forward in full, ramped in like the rest.
    let (base, trocar, shaft) = setup();
    let q0 = common::ra605_pose();
    let mut none = base;
    none.servo.external_feedforward = 0.0;
    let mut at_once = base;
    at_once.servo.feedforward_ramp = 0.0;
    let params = [at_once, base, none];
    let ramp = base.servo.feedforward_ramp;

    // Inside every deadband and no lateral force at the trocar: 0.2 N axial on the shaft axis
    // (force deadband 0.5 N) and a couple of 0.03 N m about a lateral axis plus 0.02 N m about
    // the shaft (moment deadband 0.05 N m). Nothing is fed, ramp or no ramp.
    let sensor = forward(&base.chain, &q0).frame(&base.tool.sensor);
    let couple = Wrench::new(Vector3::zeros(), shaft.y * 0.03 + shaft.z * 0.02)
        .rotated(&sensor.rotation.inverse());
    let quiet = reading(&base, &q0, shaft.z * 0.2, trocar.point) + couple;
    let mut states = params.map(|p| ServoState::start(&p, &q0, trocar, Wrench::zero()));
    for _ in 0..50 {
        let [full, ramped, without] = torques(&params, &mut states, quiet);
        assert!((full - without).norm() < 1e-12, "{:?}", full - without);
        assert!((ramped - without).norm() < 1e-12, "{:?}", ramped - without);
    }

    // 0.3 N lateral and 0.2 N axial 0.12 m above the trocar: the pivot moment (0.036 N m) and
    // the axial force are inside their deadbands, the 0.3 N lateral force is not filtered. The
    // feed-forward is exactly that force applied at the trocar, in full, ramped.
    let at = trocar.point - shaft.z * 0.12;
    let small = reading(&base, &q0, shaft.x * 0.3 + shaft.z * 0.2, at);
    let expected = force_torques(&base, &q0, shaft.x * 0.3, trocar.point);
    assert!(expected.norm() > 0.05, "a real share: {expected:?}");
    let mut states = params.map(|p| ServoState::start(&p, &q0, trocar, Wrench::zero()));
    for n in 1..=250 {
        let [full, ramped, without] = torques(&params, &mut states, small);
        let scale = (n as f64 * DT / ramp).min(1.0);
        assert!(
            (full - without - expected).norm() < 1e-9 * expected.norm(),
            "step {n}: {:?} against {expected:?}",
            full - without
        );
        assert!(
            (ramped - without - expected * scale).norm() < 1e-9 * expected.norm(),
            "step {n}: ramped {:?} against {scale} x {expected:?}",
            ramped - without
        );
    }
    let input = Input {
        q: q0,
        qd: SVector::zeros(),
        wrench: small,
        dt: DT,
    };
    let out = servo_step(&params[0], &mut states[0], &input).unwrap();
    assert!((out.status.external.force.norm() - 0.2f64.hypot(0.3)).abs() < 1e-9);

    // Beyond its deadband the pivot moment feeds too: a 2 N push 0.12 m above the trocar feeds
    // more than its lateral force alone.
    let big = reading(&base, &q0, shaft.x * 2.0, at);
    let lateral = force_torques(&base, &q0, shaft.x * 2.0, trocar.point);
    let mut states = params.map(|p| ServoState::start(&p, &q0, trocar, Wrench::zero()));
    let [full, _, without] = torques(&params, &mut states, big);
    assert!((full - without - lateral).norm() > 0.1);
}

#[test]
fn feedforward_ramp_is_validated() {
    let (base, _, _) = setup();
    for r in [-0.1, f64::NAN, f64::INFINITY] {
        let mut p = base;
        p.servo.feedforward_ramp = r;
        assert!(p.validate().is_err(), "feedforward_ramp {r}");
    }
    let mut p = base;
    p.servo.feedforward_ramp = 0.0;
    assert!(p.validate().is_ok());
}
