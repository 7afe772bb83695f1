//! Trocar force relief judged by the body wall's true force on the shaft (holder-sim's
//! `/sim/truth`), relief on against the same run with relief off:
//!
//! - on the industrial plant (elastic joints, backlash, motor-side encoders, a turned sensor
//!   mount) at the servo level, where the payload's vibration swings each reading's least wall
//!   force between 0 and 3.5 N while the wall feels under 1 N, relief does not raise the true
//!   wall force in push-x or push-y (before relief filtered the reading ahead of the least wall
//!   force it filtered the least force itself, and raised push-y's standing force from 0.05 to
//!   0.34 N);
//! - with the port registered 18 mm off along the shaft, relief at least halves the standing
//!   wall force, at both levels, on the nominal and the industrial plant.
//!
//! The loop is holderd's controller against holder-sim's world in lockstep (`tests/lockstep`).

#[allow(dead_code, reason = "each test uses part of the rig")]
mod lockstep;

use holder_sim::scenario::Scenario;
use holderd::controller::State;
use lockstep::Rig;
use nalgebra::Vector3;

/// The relief rate of the runs with relief on, 1/s (`holder compare`'s).
const RATE: f64 = 8.0;
/// What counts as raising the wall force, N (`holder compare`'s tolerance).
const TOLERANCE: f64 = 0.01;

/// The true wall force across the shaft over a run's co-working: its peak and its mean over
/// the last 0.5 s, N.
struct Wall {
    peak: f64,
    standing: f64,
}

fn run(level: &str, plant: &str, scenario: Scenario, rate: f64) -> Wall {
    let urdf = lockstep::root().join("models/ra605_710.urdf");
    let config = format!("[controller]\nlevel = {level:?}\n[relief]\nrate = {rate:?}\n");
    let mut rig = Rig::new(&urdf, &config, lockstep::plant(plant), scenario, 1.0);
    let duration = rig.sim.scenario().duration;
    let ticks = (duration / rig.sim.dt()).round() as u64;
    let (mut peak, mut sum, mut n, mut co_working) = (0.0f64, 0.0, 0usize, 0usize);
    for _ in 0..ticks {
        let tick = rig.tick();
        assert_ne!(tick.output.state, State::Fault, "{level} {plant}: faulted");
        if tick.output.state != State::CoWorking {
            continue;
        }
        co_working += 1;
        let truth = &tick.step.truth;
        let z = truth.tool_pose.rotation * Vector3::z();
        let f = truth.wall.lateral;
        let across = (f - z * z.dot(&f)).norm();
        peak = peak.max(across);
        if tick.step.state.time > duration - 0.5 {
            sum += across;
            n += 1;
        }
    }
    assert!(
        co_working > 4000,
        "{level} {plant}: co-working {co_working} ticks"
    );
    Wall {
        peak,
        standing: sum / n as f64,
    }
}

#[test]
fn on_the_industrial_plant_relief_does_not_raise_the_true_wall_force_at_the_servo_level() {
    for name in ["push-x", "push-y"] {
        let off = run("servo", "industrial", lockstep::scenario(name), 0.0);
        let on = run("servo", "industrial", lockstep::scenario(name), RATE);
        println!(
            "{name}: peak {:.3} -> {:.3} N, standing {:.3} -> {:.3} N",
            off.peak, on.peak, off.standing, on.standing
        );
        assert!(
            on.peak <= off.peak + TOLERANCE,
            "{name}: relief raised the peak from {:.3} to {:.3} N",
            off.peak,
            on.peak
        );
        assert!(
            on.standing <= off.standing + TOLERANCE,
            "{name}: relief raised the standing force from {:.3} to {:.3} N",
            off.standing,
            on.standing
        );
    }
}

/// push-x with the port registered 18 mm too deep along the shaft (0.098 m from the tip instead
/// of the true 0.08 m), as `holder compare`'s misregistered study.
fn misregistered() -> Scenario {
    let mut s = lockstep::scenario("push-x");
    let register = s
        .operator
        .iter_mut()
        .find(|step| step.action == "register")
        .expect("push-x registers");
    register.arg[0] = s.insertion_depth + 0.018;
    s
}

#[test]
fn relief_at_least_halves_the_standing_wall_force_of_a_misregistered_port() {
    for (level, plant) in [
        ("command", "nominal"),
        ("servo", "nominal"),
        ("command", "industrial"),
        ("servo", "industrial"),
    ] {
        let off = run(level, plant, misregistered(), 0.0);
        let on = run(level, plant, misregistered(), RATE);
        println!(
            "{level} {plant}: standing {:.3} -> {:.3} N (peak {:.3} -> {:.3} N)",
            off.standing, on.standing, off.peak, on.peak
        );
        assert!(
            off.standing > 3.0,
            "{level} {plant}: the misregistration loads the wall: {:.3} N",
            off.standing
        );
        assert!(
            on.standing <= 0.5 * off.standing,
            "{level} {plant}: standing {:.3} -> {:.3} N",
            off.standing,
            on.standing
        );
    }
}
