//! The load cell against hand-computed fixtures: the payload's weight at rest, a known hand force
//! with its lever arm, and the body-wall force at a static equilibrium off the trocar.
//!
//! Fixture geometry (the built-in model, `models/ra605_710.urdf`): the shaft is parallel to the
//! sensor's z axis and off it sideways; the payload's mass and centre of mass and the tool
//! origin in the sensor frame are read from the loaded tool ([`Fixture`]), never copied. In the
//! start pose the scope points straight down, so sensor z = -world z and sensor x = world x,
//! sensor y = -world y, and the payload's weight `W` reads `(0, 0, m g)` in the sensor frame
//! with the moment `c x W` about its origin.

use holder_sim::hand::{Axes, HandAction, Shape};
use holder_sim::loadcell::LoadCellConfig;
use holder_sim::patient::TrocarConfig;
use holder_sim::reference::ra605_710;
use holder_sim::scenario::Scenario;
use holder_sim::servo::Command;
use holder_sim::sim::{Sim, SimConfig, StepOutput};
use nalgebra::Vector3;
use rcm_core::ToolFrames;
use rcm_core::chain::STANDARD_GRAVITY;

/// The load cell's fixture, from the model's tool, sensor frame.
struct Fixture {
    /// The payload's weight with the scope straight down, N.
    weight: Vector3<f64>,
    /// The payload's centre of mass, m.
    com: Vector3<f64>,
    /// The tool origin, on the shaft where it leaves the bracket, m.
    tool_origin: Vector3<f64>,
}

impl Fixture {
    fn of(tool: &ToolFrames) -> Self {
        let tool_in_sensor = tool.sensor.inverse() * tool.tool;
        // The shaft is parallel to the sensor's z axis: the start pose's axes hold for both.
        assert!(tool_in_sensor.rotation.angle() < 1e-12);
        Self {
            weight: Vector3::new(0.0, 0.0, tool.payload.mass * STANDARD_GRAVITY),
            com: tool.payload.com,
            tool_origin: tool_in_sensor.translation.vector,
        }
    }

    /// The payload weight's moment about the sensor origin, N m.
    fn weight_moment(&self) -> Vector3<f64> {
        self.com.cross(&self.weight)
    }

    /// The point `depth` (m) down the shaft from the tool origin.
    fn on_shaft(&self, depth: f64) -> Vector3<f64> {
        self.tool_origin + Vector3::new(0.0, 0.0, depth)
    }
}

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
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(
        &robot.chain,
        &robot.tool,
        &SimConfig::default(),
        Scenario::hands_off(1.0),
    )
    .unwrap();
    let fixture = Fixture::of(&robot.tool);
    let mut mean = Vector3::zeros();
    let mut mean_moment = Vector3::zeros();
    let n = 500;
    for _ in 0..n {
        let r = sim.step().reading.si;
        mean += Vector3::new(r[0], r[1], r[2]) / n as f64;
        mean_moment += Vector3::new(r[3], r[4], r[5]) / n as f64;
    }
    // Scope down: the weight pulls the sensor along its own +z, with the moment of the centre
    // of mass off the sensor axis. Tolerance: the noise (0.03 N, 0.0008 N m) averaged over 500
    // samples plus half a quantum.
    let weight = fixture.weight;
    assert!(
        (mean.z - weight.z).abs() < 0.01,
        "Fz {} vs {}",
        mean.z,
        weight.z
    );
    assert!(mean.x.abs() < 0.01 && mean.y.abs() < 0.01, "Fx Fy {mean:?}");
    let expected = fixture.weight_moment();
    assert!(
        (0..3).all(|i| (mean_moment[i] - expected[i]).abs() < 0.001),
        "moments {mean_moment:?} vs {expected:?}"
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
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(&robot.chain, &robot.tool, &quiet_config(), scenario).unwrap();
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
    // the tool, and the tool passes the push on to the sensor, so F = +5 N along x_s. Its point
    // r is `grasp` down the shaft from the tool origin; the moment about the sensor origin is
    // r x F. The weight adds W along z_s and its moment c x W.
    let fixture = Fixture::of(&robot.tool);
    let hand = Vector3::new(5.0, 0.0, 0.0);
    let r = fixture.on_shaft(grasp);
    let w = out.truth.wrench;
    println!("reading {:?}", out.reading.si);
    // The servo holds the arm within a fraction of a millimetre, so the tool's tilt is tiny.
    assert!(
        (w.force - (hand + fixture.weight)).norm() < 0.01,
        "force {:?}",
        w.force
    );
    let expected = r.cross(&hand) + fixture.weight_moment();
    assert!(
        (w.torque - expected).norm() < 0.005,
        "torque {:?} vs {expected:?}",
        w.torque
    );
}

#[test]
fn off_the_trocar_the_reading_carries_stiffness_times_offset_and_the_weight() {
    // Push the trocar 10 mm sideways from the start pose's shaft: at equilibrium the wall pulls
    // the shaft 5 N toward the trocar at the insertion point (0.24 m below the tool origin).
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(
        &robot.chain,
        &robot.tool,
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
    // Sensor frame: x_s = x_w, so F = +k dx along x_s, acting on the shaft where the wall
    // does, `depth_along_shaft` down from the tool origin: the moment p x F. The weight adds W
    // and c x W.
    let fixture = Fixture::of(&robot.tool);
    let f = Vector3::new(k * offset.x, 0.0, 0.0);
    let p = fixture.on_shaft(wall.depth_along_shaft);
    let w = out.truth.wrench;
    assert!(
        (w.force - (f + fixture.weight)).norm() < 0.02,
        "force {:?}",
        w.force
    );
    let expected = p.cross(&f) + fixture.weight_moment();
    assert!(
        (w.torque - expected).norm() < 0.005,
        "torque {:?} vs {expected:?}",
        w.torque
    );
    // The measured chain (no noise here) reports the same.
    assert!((out.reading.si[0] - f.x).abs() < 0.02);
}
