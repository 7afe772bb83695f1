//! The body wall's force at the trocar when the surgeon's hand may be anywhere on the shaft
//! between `Limits::hand_min_height` and the sensor: the least consistent wall force (the
//! figure a port-force guard faults on and relief acts on) against the single estimate that
//! assumes the hand at the grasp point.
//!
//! The scene: the RA605-like arm at its working pose, the trocar 0.08 m above the tip, so the
//! tool origin is 0.24 m, the sensor origin 0.29 m and the default grasp point 0.12 m above the
//! trocar along the shaft.

mod common;

use nalgebra::{SVector, Unit, Vector3};
use rcm_core::kinematics::forward;
use rcm_core::laws::{self, CommandState, Input, Params, Status, command_step};
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::wrench::{self, RcmWrench, Wrench, wall_force_bounds};

const DT: f64 = 0.001;

struct Scene {
    params: Params<6>,
    q0: SVector<f64, 6>,
    trocar: Trocar,
    shaft: Shaft,
}

fn scene() -> Scene {
    let params = Params::new(common::ra605(), common::tool(), common::admittance());
    params.validate().unwrap();
    let q0 = common::ra605_pose();
    let shaft = Shaft::new(&forward(&params.chain, &q0), &params.tool);
    let trocar = Trocar {
        point: shaft.tip - shaft.z * 0.08,
        axis: Unit::new_normalize(shaft.z),
    };
    Scene {
        params,
        q0,
        trocar,
        shaft,
    }
}

/// The load cell's raw reading at `q` for forces (world, N) applied at world points, the tool's
/// weight included.
fn reading(p: &Params<6>, q: &SVector<f64, 6>, loads: &[(Vector3<f64>, Vector3<f64>)]) -> Wrench {
    let sensor = forward(&p.chain, q).frame(&p.tool.sensor);
    let mut w = wrench::payload_wrench(&p.tool.payload, &sensor.rotation, &p.chain.gravity);
    for (force, at) in loads {
        w = w + Wrench::new(*force, Vector3::zeros())
            .moved(at, &sensor.translation.vector)
            .rotated(&sensor.rotation.inverse());
    }
    w
}

/// The status of one command-level step from a fresh start at the scene's pose.
fn status(sc: &Scene, params: &Params<6>, loads: &[(Vector3<f64>, Vector3<f64>)]) -> Status {
    let mut state = CommandState::start(params, &sc.q0, sc.trocar, Wrench::zero());
    let input = Input {
        q: sc.q0,
        qd: SVector::zeros(),
        wrench: reading(params, &sc.q0, loads),
        dt: DT,
    };
    command_step(params, &mut state, &input).unwrap().status
}

/// The shaft point `h` m above the trocar.
fn above(sc: &Scene, h: f64) -> Vector3<f64> {
    sc.trocar.point - sc.shaft.z * h
}

#[test]
fn the_hand_height_range_runs_from_the_minimum_to_the_sensor() {
    let sc = scene();
    let fk = forward(&sc.params.chain, &sc.q0);
    let (lo, hi) = laws::hand_height_range(&sc.params, &fk, &sc.shaft, &sc.trocar);
    assert_eq!(lo, 0.03);
    assert!((hi - 0.29).abs() < 1e-9, "sensor height {hi} m");
    // Deeper in, the sensor is closer to the trocar.
    let deeper = Trocar {
        point: sc.trocar.point - sc.shaft.z * 0.1,
        ..sc.trocar
    };
    let (_, hi) = laws::hand_height_range(&sc.params, &fk, &sc.shaft, &deeper);
    assert!((hi - 0.19).abs() < 1e-9, "sensor height {hi} m");
}

#[test]
fn a_hand_anywhere_in_its_range_never_raises_the_least_wall_force_above_the_wall() {
    let sc = scene();
    let (x, y, z) = (sc.shaft.x, sc.shaft.y, sc.shaft.z);
    let walls = [Vector3::zeros(), x * 2.0, y * 2.0, (x - y) * 1.5, x * -4.0];
    // Lateral pushes, one with an axial part (no moment about the trocar from the axis).
    let hands = [x * 5.0, y * -3.0, (x + y) * 4.0 + z * 2.0, x * 10.0];
    let grasp = 0.12;
    let steps = 26;
    for k in 0..=steps {
        let h = 0.03 + (0.29 - 0.03) * k as f64 / steps as f64;
        for wall in walls {
            for hand in hands {
                let s = status(
                    &sc,
                    &sc.params,
                    &[(hand, above(&sc, h)), (wall, sc.trocar.point)],
                );
                let w = wall.norm();
                assert!(
                    s.trocar_force <= w + 1e-9,
                    "hand {hand:?} at {h} m, wall {w} N: least {} N",
                    s.trocar_force
                );
                assert!(
                    s.trocar_force_upper >= w - 1e-9,
                    "hand at {h} m, wall {w} N: upper {} N",
                    s.trocar_force_upper
                );
                if (h - grasp).abs() < 1e-12 {
                    assert!((s.trocar_force_at_grasp - w).abs() < 1e-9);
                }
            }
        }
    }
}

#[test]
fn a_hand_off_the_grasp_point_fools_the_grasp_estimate_but_not_the_least_wall_force() {
    let sc = scene();
    let x = sc.shaft.x;
    // The scenarios' hand: 10 N on the bracket, 2 cm above the tool origin (0.26 m above the
    // trocar, 0.14 m above the grasp point), the wall resisting with 2 N. Assuming the hand at
    // the grasp point reads |-2 - 10 * 0.14 / 0.12| = 13.67 N: the 8 N guard would fault.
    let s = status(
        &sc,
        &sc.params,
        &[(x * 10.0, above(&sc, 0.26)), (x * -2.0, sc.trocar.point)],
    );
    assert!(
        (s.trocar_force_at_grasp - (2.0 + 10.0 * 0.14 / 0.12)).abs() < 1e-9,
        "at the grasp point {} N",
        s.trocar_force_at_grasp
    );
    assert!(s.trocar_force_at_grasp > 8.0);
    // The least: F_lat = 8 N, u = 2.6 N, s = 1/0.29 at the end of the range: |8 - 2.6/0.29|.
    assert!(
        (s.trocar_force - (2.6 / 0.29 - 8.0)).abs() < 1e-9,
        "least {} N",
        s.trocar_force
    );
    assert!(s.trocar_force <= 2.0);

    // The same with a grasp point 15 mm above the port and a 5 N hand 2 cm above it: the grasp
    // estimate is |-2 - 5 * 0.02 / 0.015| = 8.67 N; a hand alone at 5.8 cm (in range) explains the
    // reading, so the least wall force is zero.
    let mut params = sc.params;
    params.limits.grasp_point = Vector3::new(0.0, 0.0, 0.24 - 0.015);
    params.validate().unwrap();
    let s = status(
        &sc,
        &params,
        &[(x * 5.0, above(&sc, 0.035)), (x * -2.0, sc.trocar.point)],
    );
    assert!(
        (s.trocar_force_at_grasp - (2.0 + 5.0 * 0.02 / 0.015)).abs() < 1e-9,
        "at the grasp point {} N",
        s.trocar_force_at_grasp
    );
    assert!(s.trocar_force_at_grasp > 8.0);
    assert!(s.trocar_force < 1e-12, "least {} N", s.trocar_force);
}

/// The wall's force on the shaft when the true port is at `port` (a lateral spring, N/m), and
/// the shaft point it acts at.
fn wall_force(shaft: &Shaft, port: &Vector3<f64>, k: f64) -> (Vector3<f64>, Vector3<f64>) {
    let along = (port - shaft.origin).dot(&shaft.z);
    let at = shaft.origin + shaft.z * along;
    ((port - at) * k, at)
}

#[test]
fn a_pure_wall_force_reads_its_whole_magnitude() {
    let sc = scene();
    // The port really is 25 mm to the side of the registered trocar: 12.5 N at 0.5 N/mm.
    let port = sc.trocar.point + (sc.shaft.x * 0.6 + sc.shaft.y * 0.8) * 0.025;
    let (f, at) = wall_force(&sc.shaft, &port, 500.0);
    let s = status(&sc, &sc.params, &[(f, at)]);
    for (name, v) in [
        ("least", s.trocar_force),
        ("upper", s.trocar_force_upper),
        ("at grasp", s.trocar_force_at_grasp),
    ] {
        assert!((v - 12.5).abs() < 1e-9, "{name}: {v} N");
    }
    assert!(
        s.trocar_force > 8.0,
        "a truly shifted wall still trips the 8 N guard"
    );
}

#[test]
fn the_least_wall_force_matches_a_brute_force_scan_over_the_hand_height() {
    let mut rng = common::Rng(0x9e37_79b9_7f4a_7c15);
    let (mut interior, mut clamped) = (0, 0);
    for case in 0..300 {
        let z = Unit::new_normalize(Vector3::new(rng.unit(), rng.unit(), rng.unit() + 0.1));
        let lateral = |v: Vector3<f64>| v - z.into_inner() * v.dot(&z);
        let f = lateral(Vector3::new(rng.unit(), rng.unit(), rng.unit()) * 10.0);
        let m = lateral(Vector3::new(rng.unit(), rng.unit(), rng.unit()) * 2.0);
        let parts = RcmWrench {
            pivot_moment: m,
            roll_moment: rng.unit(),
            axial_force: rng.unit() * 5.0,
            lateral_force: f,
        };
        let h_lo = 0.02 + 0.04 * (rng.unit() + 1.0);
        let h_hi = h_lo + 0.01 + 0.2 * (rng.unit() + 1.0);
        let b = wall_force_bounds(&parts, &z, h_lo, h_hi);

        let u = z.cross(&m);
        let n = 100_000;
        let (mut lo, mut hi) = (f64::MAX, 0.0f64);
        for k in 0..=n {
            let h = h_lo + (h_hi - h_lo) * k as f64 / n as f64;
            let w = (f - u / h).norm();
            lo = lo.min(w);
            hi = hi.max(w);
        }
        // The closed form is the true minimum; the scan misses it by at most half its largest
        // step in s = 1/h (at h_lo), in the direction of u.
        let ds = (h_hi - h_lo) / n as f64 / (h_lo * h_lo);
        let slack = (b.lower * b.lower + (u.norm() * ds / 2.0).powi(2)).sqrt();
        assert!(
            lo >= b.lower - 1e-12,
            "case {case}: scan {lo} < {}",
            b.lower
        );
        assert!(lo <= slack + 1e-12, "case {case}: scan {lo} > {}", b.lower);
        assert!(
            (hi - b.upper).abs() < 1e-12,
            "case {case}: {hi} vs {}",
            b.upper
        );
        assert_eq!(b.lower, b.least.norm());
        // `least` is on the segment: F - s u with s in [1/h_hi, 1/h_lo].
        let s = (f - b.least).dot(&u) / u.norm_squared();
        assert!((f - u * s - b.least).norm() < 1e-12);
        assert!(s >= 1.0 / h_hi - 1e-12 && s <= 1.0 / h_lo + 1e-12);
        if s > 1.0 / h_hi + 1e-9 && s < 1.0 / h_lo - 1e-9 {
            interior += 1;
        } else {
            clamped += 1;
        }
    }
    assert!(
        interior > 30 && clamped > 30,
        "{interior} interior, {clamped} at an end"
    );

    // No pivot moment: every candidate is the lateral force itself. An empty range: the whole
    // lateral force.
    let z = Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0));
    let f = Vector3::new(3.0, -4.0, 0.0);
    let parts = RcmWrench {
        pivot_moment: Vector3::zeros(),
        roll_moment: 0.1,
        axial_force: 1.0,
        lateral_force: f,
    };
    let b = wall_force_bounds(&parts, &z, 0.03, 0.29);
    assert_eq!((b.least, b.lower, b.upper), (f, 5.0, 5.0));
    let parts = RcmWrench {
        pivot_moment: Vector3::new(0.5, 0.0, 0.0),
        ..parts
    };
    for (lo, hi) in [(0.03, 0.03), (0.03, -0.1), (0.0, 0.2), (0.03, f64::NAN)] {
        let b = wall_force_bounds(&parts, &z, lo, hi);
        assert_eq!(
            (b.least, b.lower, b.upper),
            (f, 5.0, 5.0),
            "range {lo}..{hi}"
        );
    }
}

#[test]
fn relief_moves_the_rcm_no_further_than_the_least_wall_force_implies() {
    let sc = scene();
    let mut params = sc.params;
    params.relief.rate = 8.0;
    // The readings here are static (weight and loads, no payload acceleration), fed to an
    // ideal servo that jumps to each command: the payload's inertial wrench the law would add
    // back for its reference's accelerations is not in them, so it is left out, and the wall
    // forces are exactly the loads' (the bounds under test).
    params.payload_inertia_compensation = 0.0;
    let k = params.relief.wall_stiffness;
    let x = sc.shaft.x;

    // A hand alone, 10 N on the bracket 0.26 m above the trocar: the grasp estimate reads a
    // wall force above 8 N that is not there; relief on the least consistent force (zero)
    // leaves the RCM where it was registered.
    let mut state = CommandState::start(&params, &sc.q0, sc.trocar, Wrench::zero());
    let mut q = sc.q0;
    let mut misread = 0.0f64;
    for _ in 0..500 {
        let shaft = Shaft::new(&forward(&params.chain, &q), &params.tool);
        let at = state.reference.trocar.point - shaft.z * 0.26;
        let input = Input {
            q,
            qd: SVector::zeros(),
            wrench: reading(&params, &q, &[(x * 10.0, at)]),
            dt: DT,
        };
        let out = command_step(&params, &mut state, &input).unwrap();
        misread = misread.max(out.status.trocar_force_at_grasp);
        assert_eq!(out.status.flags & laws::FLAG_RELIEVING, 0);
        q = out.q;
    }
    assert!(misread > 8.0, "the grasp estimate read {misread} N");
    let moved = (state.reference.trocar.point - state.reference.registered).norm();
    assert!(moved < 1e-12, "the RCM moved {moved} m");

    // A hand and a wall together: each step moves the RCM at most by the least consistent wall
    // force's share, less than the grasp estimate's.
    let mut state = CommandState::start(&params, &sc.q0, sc.trocar, Wrench::zero());
    let mut q = sc.q0;
    let mut total = 0.0;
    for _ in 0..300 {
        let shaft = Shaft::new(&forward(&params.chain, &q), &params.tool);
        let at = state.reference.trocar.point - shaft.z * 0.2;
        // The wall partly along the hand's push: the reading is ambiguous.
        let wall = shaft.y * 3.0 - x * 1.5;
        let loads = [(x * 5.0, at), (wall, state.reference.trocar.point)];
        let input = Input {
            q,
            qd: SVector::zeros(),
            wrench: reading(&params, &q, &loads),
            dt: DT,
        };
        let before = state.reference.trocar.point;
        let out = command_step(&params, &mut state, &input).unwrap();
        let step = (state.reference.trocar.point - before).norm();
        let s = &out.status;
        assert!(
            step <= s.trocar_force * params.relief.rate * DT / k * (1.0 + 1e-9),
            "moved {step} m for a least wall force of {} N",
            s.trocar_force
        );
        assert!(s.trocar_force <= wall.norm() + 1e-9);
        assert!(s.trocar_force < s.trocar_force_at_grasp);
        total += step;
        q = out.q;
    }
    assert!(total > 0.0, "a wall it is sure of still moves the RCM");
}

#[test]
fn hand_min_height_is_validated() {
    let sc = scene();
    for h in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        let mut p = sc.params;
        p.limits.hand_min_height = h;
        assert!(p.validate().is_err(), "hand_min_height {h}");
    }
}
