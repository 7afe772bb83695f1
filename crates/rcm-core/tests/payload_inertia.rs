//! The payload's inertia is counted once: the admittance the surgeon's hand feels, fitted from
//! the TRUE hand force and the TRUE tool motion of a closed-loop simulation (not from the
//! sensed wrench or the controller's reference), is the configured one at both levels.
//!
//! Plant (`tests/common/plant.rs`): rcm-core's rigid-body dynamics at 1 kHz with a 1 kg payload
//! of 0.02 kg m^2 (about its centre, across the shaft) folded into the last link, a load cell
//! that reads the payload's inertial reaction by Newton-Euler from the plant's accelerations,
//! and a hand pushing laterally at the grasp point with two sines (1.5 Hz and 4 Hz, so that
//! mass and damping separate). Servo level: torque mode. Command level: a stiff joint
//! position servo (computed torque, 250 rad/s) tracking the law's command.
//!
//! The fit: `M_hand = M alpha + B w` by least squares over 2.4 s, with `M_hand` the hand's
//! moment about the trocar, `w` and `alpha` the tool's true angular velocity and acceleration
//! across the shaft.

mod common;

use common::plant::Plant;
use nalgebra::{Matrix2, Unit, Vector2, Vector3};
use rcm_core::kinematics::{forward, jdot_qdot};
use rcm_core::laws::{self, CommandState, Input, Params, ServoState};
use rcm_core::mass_damper::{Deadband, MassDamper};
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::wrench::Wrench;

const DT: f64 = 0.001;
const ROT_MASS: f64 = 0.1;
const ROT_DAMPING: f64 = 2.0;

/// The tool with a 1 kg payload (0.02 kg m^2 across the shaft about its centre of mass, which
/// sits on the shaft 0.12 m above the trocar: 0.034 kg m^2 about the trocar, a third of the
/// virtual mass, so the command level compensates it in full, see
/// `laws::PAYLOAD_COMPENSATION_LOOP_GAIN`), the arm carrying it, the admittance under test (no
/// deadbands: they would bias a fit against the true force) and a trocar 8 cm above the tip.
fn setup(compensation: f64) -> (Params<6>, Trocar) {
    let tool = common::tool_with(common::payload(1.0, [0.07, 0.0, 0.17], [0.02, 0.02, 0.002]));
    let chain = common::ra605_carrying(&tool);
    let mut adm = common::admittance();
    adm.rotation = MassDamper::new(ROT_MASS, ROT_DAMPING, 0.5).unwrap();
    adm.moment_deadband = Deadband::none();
    adm.force_deadband = Deadband::none();
    let mut params = Params::new(chain, tool, adm);
    params.payload_inertia_compensation = compensation;
    params.validate().unwrap();
    let shaft = Shaft::new(&forward(&params.chain, &common::ra605_pose()), &params.tool);
    let trocar = Trocar {
        point: shaft.tip - shaft.z * 0.08,
        axis: Unit::new_normalize(shaft.z),
    };
    (params, trocar)
}

/// The hand's lateral push at time `t`, N, in the shaft's current x and y directions.
fn hand(shaft: &Shaft, t: f64) -> Vector3<f64> {
    let envelope = (t / 0.2).min(1.0);
    let tau = core::f64::consts::TAU;
    (shaft.x * (1.5 * (tau * 1.5 * t).sin()) + shaft.y * (1.2 * (tau * 4.0 * t + 0.7).sin()))
        * envelope
}

/// Least-squares fit accumulator for `m = M alpha + B w` over 3-vectors.
#[derive(Default)]
struct Fit {
    ata: Matrix2<f64>,
    atb: Vector2<f64>,
}

impl Fit {
    fn add(&mut self, moment: Vector3<f64>, alpha: Vector3<f64>, w: Vector3<f64>) {
        self.ata += Matrix2::new(alpha.dot(&alpha), alpha.dot(&w), alpha.dot(&w), w.dot(&w));
        self.atb += Vector2::new(alpha.dot(&moment), w.dot(&moment));
    }

    /// `(M, B)`.
    fn solve(&self) -> (f64, f64) {
        let x = self.ata.try_inverse().unwrap() * self.atb;
        (x[0], x[1])
    }
}

/// Runs `seconds` of co-working with the hand and returns the fitted `(M, B)` (kg m^2,
/// N m s/rad) and the largest RCM error, m.
fn run(level: &str, compensation: f64, seconds: f64) -> (f64, f64, f64) {
    let (params, trocar) = setup(compensation);
    let q0 = common::ra605_pose();
    let p = &params;
    let mut plant = Plant::new(p.chain, p.tool.payload, p.tool.sensor, q0, DT);
    let mut servo = ServoState::start(p, &q0, trocar, Wrench::zero());
    let mut command = CommandState::start(p, &q0, trocar, Wrench::zero());
    let mut fit = Fit::default();
    let mut max_e = 0.0f64;
    let steps = (seconds / DT) as usize;
    for n in 0..steps {
        let t = n as f64 * DT;
        let fk = forward(&p.chain, &plant.q);
        let shaft = Shaft::new(&fk, &p.tool);
        let grasp = shaft.origin + shaft.rotation * p.limits.grasp_point;
        let force = hand(&shaft, t);
        // The truth at this instant: the hand's moment about the trocar, the tool's angular
        // velocity and (over the last step) acceleration across the shaft.
        if t >= 0.6 {
            let j = fk.jacobian(&grasp);
            let acc = j * plant.qdd + jdot_qdot(&fk, &plant.qd, &grasp);
            let w = (j * plant.qd).fixed_rows::<3>(3).into_owned();
            let alpha = Vector3::new(acc[3], acc[4], acc[5]);
            let across = |v: Vector3<f64>| v - shaft.z * shaft.z.dot(&v);
            let moment = (grasp - trocar.point).cross(&force);
            fit.add(across(moment), across(alpha), across(w));
        }
        let input = Input {
            q: plant.q,
            qd: plant.qd,
            wrench: plant.reading(force, grasp, Wrench::zero()),
            dt: DT,
        };
        if level == "servo" {
            let out = laws::servo_step(p, &mut servo, &input).unwrap();
            plant.step_torque(&out.tau, force, grasp);
        } else {
            let out = laws::command_step(p, &mut command, &input).unwrap();
            plant.step_position(&out.q, &out.qd, 250.0, force, grasp);
        }
        let e = Shaft::new(&forward(&p.chain, &plant.q), &p.tool).rcm_error(&trocar.point);
        max_e = max_e.max(e.norm());
    }
    let (m, b) = fit.solve();
    (m, b, max_e)
}

fn check(level: &str) {
    let (m, b, e) = run(level, 1.0, 3.0);
    println!("{level} level: fitted M = {m:.5} kg m^2, B = {b:.4} N m s/rad, |e| <= {e:.2e} m");
    assert!(
        (m - ROT_MASS).abs() < 0.05 * ROT_MASS,
        "{level}: fitted mass {m} against {ROT_MASS}"
    );
    assert!(
        (b - ROT_DAMPING).abs() < 0.05 * ROT_DAMPING,
        "{level}: fitted damping {b} against {ROT_DAMPING}"
    );
    assert!(e < 1e-3, "{level}: the RCM held: {e} m");
}

// Measured (this plant, 3 s, fit over the last 2.4 s), against the configured 0.1 kg m^2 and
// 2.0 N m s/rad:
//
// | level   | payload inertia added back          | fitted M | fitted B |
// |---------|-------------------------------------|----------|----------|
// | servo   | yes (reference's last acceleration) | 0.0994   | 1.983    |
// | command | yes (reference's last acceleration) | 0.0996   | 1.961    |
// | servo   | no (`payload_inertia_compensation` 0) | 0.1326 | 1.990    |
// | command | no                                  | 0.1330   | 1.964    |
// | servo   | the code before this change         | 0.1319   | 1.958    |
// | command | the code before this change         | 0.1330   | 1.964    |
//
// Without the correction the hand feels the configured mass plus the tool's 0.034 kg m^2 about
// the trocar (+33 %): the reading lacks the payload's inertial reaction, which the admittance
// then has to overcome (command level); at the servo level the inverse dynamics supplies the
// payload's inertial force and the feed-forward of the reading cancels it again, and the
// admittance, seeing the same short reading, ends up at the same excess. (Whatever the
// configured mass: it is the tool's inertia that is added, so a light admittance misses by a
// larger fraction.)

#[test]
fn the_servo_level_hand_feels_the_configured_admittance() {
    check("servo");
}

#[test]
fn the_command_level_hand_feels_the_configured_admittance() {
    check("command");
}

#[test]
fn the_old_behaviour_misses_the_admittance() {
    for level in ["servo", "command"] {
        let (m, b, _) = run(level, 0.0, 3.0);
        println!("{level} level without compensation: M = {m:.5} kg m^2, B = {b:.4} N m s/rad");
        assert!(
            (m - ROT_MASS).abs() > 0.2 * ROT_MASS,
            "{level}: without the compensation the fitted mass {m} is off"
        );
    }
}

#[test]
fn the_compensation_starts_from_zero() {
    // Bumpless: at a start at rest the quiet reading is the static one, and the law's first
    // step on it commands nothing new.
    let (params, trocar) = setup(1.0);
    let q0 = common::ra605_pose();
    let s = ServoState::start(&params, &q0, trocar, Wrench::zero());
    let c = CommandState::start(&params, &q0, trocar, Wrench::zero());
    let still = laws::quiet_reading(&params, &q0, &Wrench::zero());
    assert_eq!(s.quiet_reading(&params, &q0), still);
    assert_eq!(c.quiet_reading(&params, &q0), still);
    // The tool's inertia about the trocar the compensation is limited against: 0.02 kg m^2
    // across the shaft plus 1 kg at 0.12 m, a third of the virtual mass (so compensated in full).
    let i_t = laws::payload_inertia_about_trocar(&params, &q0, &trocar.point);
    assert!((i_t - 0.0344).abs() < 1e-9, "{i_t} kg m^2");
}

#[test]
fn the_trocar_motion_is_the_pivoting_and_sliding_tool_s_by_finite_differences() {
    // A body that turns about the trocar `p_r` by the rotation vector `w t + alpha t^2 / 2` and
    // slides along its own axis by `d_dot t + d_ddot t^2 / 2`: every body point's velocity and
    // classical acceleration at t = 0 by central differences against `trocar_motion`.
    let p_r = Vector3::new(0.3, -0.1, 0.4);
    let z0 = Vector3::new(0.2, 0.3, -0.9).normalize();
    let (w, alpha) = (Vector3::new(0.4, -0.3, 0.2), Vector3::new(-2.0, 1.5, 3.0));
    let (d_dot, d_ddot) = (0.05, -0.8);
    let motion = laws::trocar_motion(&p_r, &z0, &w, &alpha, d_dot, d_ddot);
    assert_eq!(motion.w, w);
    assert_eq!(motion.wdot, alpha);
    let at = |t: f64, p0: &Vector3<f64>| {
        let r = nalgebra::Rotation3::new(w * t + alpha * (0.5 * t * t));
        let s = d_dot * t + 0.5 * d_ddot * t * t;
        p_r + r * (p0 - p_r) + r * z0 * s
    };
    let h = 1e-4;
    for p0 in [
        p_r + z0 * 0.1,
        p_r - z0 * 0.25 + Vector3::new(0.03, 0.0, 0.01),
    ] {
        let v = (at(h, &p0) - at(-h, &p0)) / (2.0 * h);
        let a = (at(h, &p0) - at(0.0, &p0) * 2.0 + at(-h, &p0)) / (h * h);
        assert!((motion.velocity(&p0) - v).norm() < 1e-8, "velocity");
        assert!(
            (motion.acceleration(&p0) - a).norm() < 1e-5,
            "acceleration {:?} against {a:?}",
            motion.acceleration(&p0)
        );
    }
}

#[test]
fn payload_inertia_compensation_is_validated() {
    let (base, _) = setup(1.0);
    for c in [-0.1, 1.1, f64::NAN] {
        let mut p = base;
        p.payload_inertia_compensation = c;
        assert!(p.validate().is_err(), "payload_inertia_compensation {c}");
    }
}
