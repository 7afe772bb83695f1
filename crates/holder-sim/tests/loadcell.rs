//! The load cell against hand-computed fixtures: the payload's weight at rest, a known hand force
//! with its lever arm, and the body-wall force at a static equilibrium off the trocar.
//!
//! Fixture geometry (reference tool): the sensor's z axis is the scope axis, the payload's centre
//! of mass is 0.06 m down that axis, the tool origin 0.05 m and the tip 0.37 m. In the start pose
//! the scope points straight down, so sensor z = -world z and sensor x = world x, sensor y =
//! -world y.

use holder_sim::hand::{Axes, HandAction, Shape};
use holder_sim::loadcell::LoadCellConfig;
use holder_sim::patient::TrocarConfig;
use holder_sim::reference::{PAYLOAD_MASS, TOOL_OFFSET, endoscope_tool, ra605_chain};
use holder_sim::scenario::Scenario;
use holder_sim::servo::Command;
use holder_sim::sim::{Sim, SimConfig, StepOutput};
use nalgebra::Vector3;
use rcm_core::chain::STANDARD_GRAVITY;

fn quiet_config() -> SimConfig {
    SimConfig {
        loadcell: LoadCellConfig {
            force_noise: 0.0,
            torque_noise: 0.0,
            force_resolution: 0.0,
            torque_resolution: 0.0,
            ..LoadCellConfig::default()
        },
        ..SimConfig::default()
    }
}

fn run(sim: &mut Sim, steps: usize) -> StepOutput {
    let mut out = sim.step();
    for _ in 1..steps {
        out = sim.step();
    }
    out
}

#[test]
fn at_rest_the_sensor_reads_the_payload_weight_in_its_frame() {
    let mut sim = Sim::new(
        &ra605_chain(),
        &endoscope_tool(),
        &SimConfig::default(),
        Scenario::hands_off(1.0),
    )
    .unwrap();
    let weight = PAYLOAD_MASS * STANDARD_GRAVITY;
    let mut mean = [0.0; 6];
    let n = 500;
    for _ in 0..n {
        let out = sim.step();
        for i in 0..6 {
            mean[i] += out.reading.si[i] / n as f64;
        }
    }
    // Scope down: the weight pulls the sensor along its own +z; the centre of mass is on the
    // z axis, so no moment. Tolerance: the noise (0.03 N, 0.0008 N m) averaged over 500 samples
    // plus half a quantum.
    assert!(
        (mean[2] - weight).abs() < 0.01,
        "Fz {} vs {weight}",
        mean[2]
    );
    assert!(
        mean[0].abs() < 0.01 && mean[1].abs() < 0.01,
        "Fx Fy {:?}",
        &mean[..2]
    );
    assert!(
        mean[3..].iter().all(|t| t.abs() < 0.001),
        "moments {:?}",
        &mean[3..]
    );
}

#[test]
fn a_hand_force_appears_with_its_sign_and_lever_arm() {
    // 5 N along world +x at 0.15 m below the tool origin, held by the stiff position servo.
    let grasp = 0.15;
    let mut scenario = Scenario::hands_off(2.0);
    scenario.hand.push(HandAction::Force {
        grasp,
        axes: Axes::World,
        shape: Shape::Step,
        start: 0.0,
        duration: 0.0,
        rise: 0.0,
        frequency: 0.0,
        force: [5.0, 0.0, 0.0],
        moment: [0.0; 3],
    });
    let mut sim = Sim::new(&ra605_chain(), &endoscope_tool(), &quiet_config(), scenario).unwrap();
    // Out of the trocar, so that only the hand and the weight act.
    sim.set_trocar(TrocarConfig {
        position: [5.0, 5.0, 5.0],
        ..TrocarConfig::default()
    });
    let q0 = sim.start_pose();
    sim.command(Command::Position {
        q: q0,
        qd: [0.0; 6],
    });
    let out = run(&mut sim, 1500);
    assert!(!out.truth.wall.engaged);
    // Hand computation in the sensor frame (x_s = x_w, y_s = -y_w, z_s = -z_w): the hand pushes
    // the tool, and the tool passes the push on to the sensor, so +5 N along x_s. Its point is
    // r = (0, 0, 0.05 + 0.15) m in the sensor frame; the moment about the sensor origin is
    // r x F = (0, 0, 0.2) x (5, 0, 0) = (0, 1.0, 0) N m. The weight adds +m g along z_s.
    let lever = TOOL_OFFSET + grasp;
    let w = out.truth.wrench;
    let weight = PAYLOAD_MASS * STANDARD_GRAVITY;
    println!("reading {:?}", out.reading.si);
    // The servo holds the arm within a fraction of a millimetre, so the tool's tilt is tiny.
    assert!(
        (w.force - Vector3::new(5.0, 0.0, weight)).norm() < 0.01,
        "force {:?}",
        w.force
    );
    assert!(
        (w.torque - Vector3::new(0.0, 5.0 * lever, 0.0)).norm() < 0.005,
        "torque {:?}",
        w.torque
    );
}

#[test]
fn off_the_trocar_the_reading_carries_stiffness_times_offset_and_the_weight() {
    // Push the trocar 10 mm sideways from the start pose's shaft: at equilibrium the wall pulls
    // the shaft 5 N toward the trocar at the insertion point (0.24 m below the tool origin).
    let mut sim = Sim::new(
        &ra605_chain(),
        &endoscope_tool(),
        &quiet_config(),
        Scenario::hands_off(2.0),
    )
    .unwrap();
    let q0 = sim.start_pose();
    let trocar = sim.trocar();
    let moved = TrocarConfig {
        position: [trocar.x + 0.010, trocar.y, trocar.z],
        friction: 0.0,
        ..TrocarConfig::default()
    };
    let k = moved.stiffness;
    sim.set_trocar(moved);
    sim.command(Command::Position {
        q: q0,
        qd: [0.0; 6],
    });
    let out = run(&mut sim, 2000);
    let wall = out.truth.wall;
    assert!(wall.engaged);
    let offset = wall.offset;
    println!(
        "offset {:?} lateral {:?} reading {:?}",
        offset, wall.lateral, out.reading.si
    );
    // The arm gives a little under the 5 N, so compare against the actual offset.
    assert!((wall.lateral - offset * k).norm() < 1e-3 * k * offset.norm() + 1e-3);
    // The position servo yields under 5 N by a fraction of a millimetre.
    assert!((offset.x - 0.010).abs() < 1.0e-3, "offset {:?}", offset);
    // Sensor frame: x_s = x_w, so +k dx along x_s; moment arm 0.05 + 0.24 m along z_s:
    // (0, 0, 0.29) x (k dx, 0, 0) = (0, 0.29 k dx, 0).
    let f = k * offset.x;
    let arm_len = TOOL_OFFSET + wall.depth_along_shaft;
    let w = out.truth.wrench;
    let weight = PAYLOAD_MASS * STANDARD_GRAVITY;
    assert!(
        (w.force - Vector3::new(f, 0.0, weight)).norm() < 0.02,
        "force {:?}",
        w.force
    );
    assert!(
        (w.torque - Vector3::new(0.0, f * arm_len, 0.0)).norm() < 0.005,
        "torque {:?}",
        w.torque
    );
    // The measured chain (no noise here) reports the same.
    assert!((out.reading.si[0] - f).abs() < 0.02);
}
