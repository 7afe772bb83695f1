//! Enabling co-working is bumpless, judged on holder-sim's ground truth: the true RCM error (the
//! true port's offset from the true shaft axis) does not step at enable by more than 0.02 mm,
//! at both levels, on the nominal and the realistic plant, hands off.
//!
//! The loop is holderd's controller against holder-sim's world in lockstep, in one process
//! (`tests/lockstep`), with the shipped configuration and model, the load cell's default noise
//! (and none, on the nominal plant): tare at 0.1 s (the tare averages 100 still cycles),
//! register at 0.2 s, enable at 1.0 s, once the hold has settled. Nobody touches the scope. The step is the largest
//! distance, over the 0.5 s after the enable request, of the true offset vector (world, across
//! the shaft) from its mean over the 0.2 s of holding before it, so a turn of the offset
//! counts as much as a change of its length. (Before the feed-forward ramp and the averaged
//! tare, the servo level's feed-forward stepped from zero to full at enable: a standing 0.06 mm,
//! 0.032 mm with a noise-free sensor.)

#[allow(dead_code, reason = "each test uses part of the rig")]
mod lockstep;

use holder_sim::scenario::Scenario;
use holderd::controller::State;
use lockstep::Rig;
use nalgebra::Vector3;

const DT: f64 = 0.001;
const ENABLE_AT: f64 = 1.0;
const BEFORE: f64 = 0.2;
const AFTER: f64 = 0.5;
const STEP_MAX: f64 = 0.02e-3;

/// Nobody touches the scope; the operator enables 0.8 s after registering, once the hold has
/// settled (the realistic plant's servo-level hold takes about 0.1 s to settle after
/// registration, its friction against the disturbance observer).
const SCENARIO: &str = r#"
name = "hands-off-late-enable"
duration = 1.5
insertion_depth = 0.08
operator = [
    { at = 0.1, action = "tare" },
    { at = 0.2, action = "register" },
    { at = 1.0, action = "enable" },
]
"#;

/// `(step, mean error before, largest error after)`, m, with the load cell's noise `noise` times
/// its default.
fn enable_step(level: &str, plant: &str, noise: f64) -> (f64, f64, f64) {
    let config = format!("[controller]\nlevel = {level:?}\n");
    let urdf = lockstep::root().join("models/ra605_710.urdf");
    let mut rig = Rig::new(
        &urdf,
        &config,
        lockstep::plant(plant),
        Scenario::from_toml(SCENARIO, "hands-off-late-enable").unwrap(),
        noise,
    );
    let port = rig.sim.trocar();
    let mut before = Vec::new();
    let mut after = Vec::new();
    let mut enabled_at: Option<f64> = None;
    let ticks = |s: f64| (s / DT).round() as u64;
    let (enable_tick, before_ticks) = (ticks(ENABLE_AT), ticks(BEFORE));
    for _ in 0..ticks(ENABLE_AT + AFTER) {
        let tick = rig.tick();
        let t = tick.input.robot_time_ns as f64 * 1e-9;
        if tick.output.state == State::CoWorking {
            enabled_at.get_or_insert(t);
        }
        // The truth after this tick's command: the pose at tick k + 1.
        let pose = tick.step.truth.tool_pose;
        let z = pose.rotation * Vector3::z();
        let d = port - pose.translation.vector;
        let offset = d - z * z.dot(&d);
        let k = tick.step.state.tick;
        if k > enable_tick - before_ticks && k <= enable_tick {
            assert_eq!(tick.output.state, State::Holding, "{level}, {plant}: held");
            before.push(offset);
        } else if k > enable_tick {
            assert_eq!(
                tick.output.state,
                State::CoWorking,
                "{level}, {plant}: co-working"
            );
            after.push(offset);
        }
    }
    let enabled_at = enabled_at.expect("co-working reached");
    assert!(
        (enabled_at - ENABLE_AT).abs() < 1.5 * DT,
        "{level}, {plant}: enabled at {enabled_at} s"
    );
    let mean = before.iter().sum::<Vector3<f64>>() / before.len() as f64;
    let step = after.iter().map(|e| (e - mean).norm()).fold(0.0, f64::max);
    let largest = after.iter().map(|e| e.norm()).fold(0.0, f64::max);
    println!(
        "{level}, {plant}, noise x{noise}: true RCM error {:.4} mm held before enable, up to {:.4} mm after; \
         step {:.4} mm",
        mean.norm() * 1e3,
        largest * 1e3,
        step * 1e3
    );
    (step, mean.norm(), largest)
}

fn check(level: &str) {
    // The realistic plant, and the nominal one with the default and with a noise-free sensor.
    for (plant, noise) in [("nominal", 1.0), ("nominal", 0.0), ("realistic", 1.0)] {
        let (step, _, _) = enable_step(level, plant, noise);
        assert!(
            step <= STEP_MAX,
            "{level}, {plant}: the true RCM error stepped {:.4} mm at enable",
            step * 1e3
        );
    }
}

#[test]
fn enabling_the_servo_level_does_not_step_the_true_rcm_error() {
    check("servo");
}

#[test]
fn enabling_the_command_level_does_not_step_the_true_rcm_error() {
    check("command");
}
