//! The shipped scenario and plant files parse, run, and a run is bit-identical when repeated
//! (a SHA-256 digest of every joint state and load-cell record).

use std::path::PathBuf;

use holder_sim::plant::PlantConfig;
use holder_sim::reference::ra605_710;
use holder_sim::scenario::Scenario;
use holder_sim::servo::Command;
use holder_sim::sim::{Sim, SimConfig};
use sha2::{Digest, Sha256};

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

fn digest_run(scenario: &Scenario, plant: &PlantConfig, seconds: f64) -> ([u8; 32], Sim) {
    let config = SimConfig {
        plant: plant.clone(),
        ..SimConfig::default()
    };
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(&robot.chain, &robot.tool, &config, scenario.clone()).unwrap();
    let q0 = sim.start_pose();
    let mut hash = Sha256::new();
    let steps = (seconds / sim.dt()).round() as usize;
    for _ in 0..steps {
        sim.command(Command::Position {
            q: q0,
            qd: [0.0; 6],
        });
        let out = sim.step();
        for v in out
            .state
            .q
            .iter()
            .chain(&out.state.qd)
            .chain(&out.state.tau)
        {
            hash.update(v.to_bits().to_le_bytes());
        }
        for c in out.reading.counts {
            hash.update(c.to_le_bytes());
        }
    }
    (hash.finalize().into(), sim)
}

#[test]
fn every_shipped_scenario_parses_and_names_itself() {
    let dir = config_dir().join("scenarios");
    let expected = [
        "push-x",
        "push-y",
        "pivot",
        "insert",
        "twist",
        "hands-off",
        "bump",
        "wall-shift",
        "breathing",
    ];
    for name in expected {
        let s = Scenario::resolve(name, &dir).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.name, name);
        assert!(s.duration > 0.0);
    }
    let bad = Scenario::from_toml("name = \"x\"\nduration = 1.0\nspeed = 3\n", "bad.toml");
    assert!(bad.is_err(), "unknown fields are refused");
}

#[test]
fn shipped_plants_parse() {
    let dir = config_dir().join("plants");
    let nominal = PlantConfig::from_file(&dir.join("nominal.toml")).unwrap();
    assert_eq!(
        nominal,
        PlantConfig {
            name: "nominal".into(),
            ..PlantConfig::default()
        }
    );
    let realistic = PlantConfig::from_file(&dir.join("realistic.toml")).unwrap();
    assert_eq!(realistic.command_delay_steps, 2);
    // The parameter's former name is still read.
    let old = PlantConfig::from_toml("torque_delay_steps = 3\n", "old.toml").unwrap();
    assert_eq!(old.command_delay_steps, 3);
    // 17-bit encoder behind an 80:1 gear: 2 pi / (131072 * 80) rad.
    let res = realistic.joint_resolution(0);
    assert!((res - 5.992e-7).abs() < 1e-9, "resolution {res}");
}

#[test]
fn a_run_repeats_bit_for_bit() {
    let dir = config_dir();
    let scenario = Scenario::resolve("push-x", &dir.join("scenarios")).unwrap();
    let plant = PlantConfig::from_file(&dir.join("plants/realistic.toml")).unwrap();
    let (a, _) = digest_run(&scenario, &plant, 2.0);
    let (b, _) = digest_run(&scenario, &plant, 2.0);
    assert_eq!(a, b);
    // A different plant perturbation must change the digest (the digest sees the physics).
    let mut other = plant.clone();
    other.perturbation_seed += 1;
    let (c, _) = digest_run(&scenario, &other, 2.0);
    assert_ne!(a, c);
}

#[test]
fn hands_off_on_the_realistic_plant_does_not_drift() {
    let dir = config_dir();
    let scenario = Scenario::resolve("hands-off", &dir.join("scenarios")).unwrap();
    let plant = PlantConfig::from_file(&dir.join("plants/realistic.toml")).unwrap();
    let (_, sim) = digest_run(&scenario, &plant, 3.0);
    let q0 = sim.start_pose();
    let q = sim.arm().q();
    let drift = (0..6).map(|i| (q[i] - q0[i]).abs()).fold(0.0, f64::max);
    // The model's gravity feed-forward is off by up to 10 % of the true load; the servo's
    // stiffness keeps the resulting offset below a milliradian.
    println!("hands-off drift on the realistic plant after 3 s: {drift:.2e} rad");
    assert!(drift < 1e-3, "drift {drift}");
}

#[test]
fn push_x_pushes_the_shaft_into_the_wall() {
    let dir = config_dir();
    let scenario = Scenario::resolve("push-x", &dir.join("scenarios")).unwrap();
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(&robot.chain, &robot.tool, &SimConfig::default(), scenario).unwrap();
    let q0 = sim.start_pose();
    let mut peak_hand: f64 = 0.0;
    let mut peak_fx: f64 = 0.0;
    for _ in 0..3000 {
        sim.command(Command::Position {
            q: q0,
            qd: [0.0; 6],
        });
        let out = sim.step();
        peak_hand = peak_hand.max(out.truth.hand_force.x);
        peak_fx = peak_fx.max(out.reading.si[0]);
    }
    // A stiff holder passes the whole push to the sensor (sensor x = world x in the start pose).
    assert!((peak_hand - 5.0).abs() < 1e-9);
    assert!((peak_fx - 5.0).abs() < 0.2, "peak Fx {peak_fx}");
}

/// The load cell's readings of a stiffly held arm under `scenario`, and the hand's wrench about
/// the tool origin at each step: `(t, force, moment)`.
fn stiff_run(scenario: Scenario, steps: usize) -> (Vec<[f64; 6]>, Vec<[f64; 7]>) {
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(&robot.chain, &robot.tool, &SimConfig::default(), scenario).unwrap();
    let q0 = sim.start_pose();
    let (mut readings, mut hand) = (Vec::new(), Vec::new());
    for _ in 0..steps {
        let t = sim.time();
        sim.command(Command::Position {
            q: q0,
            qd: [0.0; 6],
        });
        let out = sim.step();
        readings.push(out.reading.si);
        let f = out.truth.hand_force;
        let about = out.truth.hand_point - out.truth.tool_pose.translation.vector;
        let m = out.truth.hand_moment + about.cross(&f);
        hand.push([t, f.x, f.y, f.z, m.x, m.y, m.z]);
    }
    (readings, hand)
}

#[test]
fn a_recorded_hand_pushes_as_the_hand_it_was_recorded_from() {
    let dir = config_dir();
    let push = Scenario::resolve("push-x", &dir.join("scenarios")).unwrap();
    let (expected, hand) = stiff_run(push.clone(), 2500);
    let tmp = tempfile::tempdir().unwrap();
    let mut csv = String::from("t,fx,fy,fz,mx,my,mz\n");
    for row in &hand {
        let cells: Vec<String> = row.iter().map(|v| format!("{v:e}")).collect();
        csv.push_str(&cells.join(","));
        csv.push('\n');
    }
    std::fs::write(tmp.path().join("hand.csv"), csv).unwrap();
    let scenario = tmp.path().join("recorded.toml");
    std::fs::write(
        &scenario,
        "name = \"recorded\"\nduration = 3.0\n[[hand]]\nkind = \"recorded\"\nfile = \"hand.csv\"\n",
    )
    .unwrap();
    let recorded = Scenario::from_file(&scenario).unwrap();
    let (got, _) = stiff_run(recorded, 2500);
    let mut worst: f64 = 0.0;
    for (a, b) in expected.iter().zip(&got) {
        for k in 0..6 {
            worst = worst.max((a[k] - b[k]).abs());
        }
    }
    let peak = expected.iter().map(|r| r[0]).fold(0.0, f64::max);
    assert!(peak > 4.8, "the push reached the sensor: {peak} N");
    assert!(worst < 1e-6, "readings differ by {worst}");
}

#[test]
fn a_recorded_hand_interpolates_and_refuses_bad_files() {
    use holder_sim::hand::{parse_recorded, recorded_at};
    let rows = parse_recorded("t,fx,fy,fz,mx,my,mz\n0,0,0,0,0,0,0\n1,2,0,0,0,0,1\n", "h").unwrap();
    let w = recorded_at(&rows, 0.25).unwrap();
    assert_eq!(w, [0.5, 0.0, 0.0, 0.0, 0.0, 0.25]);
    assert!(
        recorded_at(&rows, 1.5).is_none(),
        "zero after the recording"
    );
    for (text, says) in [
        ("t,fx\n0,1\n", "header"),
        ("t,fx,fy,fz,mx,my,mz\n0,1,2,3,4,5\n", "fewer than 7"),
        (
            "t,fx,fy,fz,mx,my,mz\n0,1,2,3,4,5,NaN\n",
            "not a finite number",
        ),
        (
            "t,fx,fy,fz,mx,my,mz\n1,0,0,0,0,0,0\n0.5,0,0,0,0,0,0\n",
            "times must increase",
        ),
        ("t,fx,fy,fz,mx,my,mz\n", "no samples"),
    ] {
        let err = parse_recorded(text, "hand.csv").unwrap_err().to_string();
        assert!(err.contains(says) && err.contains("hand.csv"), "{err}");
    }
    let tmp = tempfile::tempdir().unwrap();
    let scenario = tmp.path().join("s.toml");
    std::fs::write(
        &scenario,
        "name = \"s\"\nduration = 1.0\n[[hand]]\nkind = \"recorded\"\nfile = \"missing.csv\"\n",
    )
    .unwrap();
    let err = Scenario::from_file(&scenario).unwrap_err().to_string();
    assert!(err.contains("missing.csv"), "{err}");
}

/// The realistic plant's hold is as quiet as a real servo's: after the start-up transient no
/// joint's encoder moves more than a count or two (it used to limit-cycle on the wrist through
/// the explicit Coulomb term: 18 counts, 0.017 rad/s on J6).
#[test]
fn the_realistic_plants_hold_does_not_limit_cycle() {
    let dir = config_dir();
    let model = holder_model::load_file::<6>(
        &dir.join("../models/ra605_710.urdf"),
        &holder_model::LoadOptions::default(),
    )
    .unwrap();
    let scenario = Scenario::resolve("hands-off", &dir.join("scenarios")).unwrap();
    let plant = PlantConfig::from_file(&dir.join("plants/realistic.toml")).unwrap();
    let resolution: [f64; 6] = core::array::from_fn(|i| plant.joint_resolution(i));
    let config = SimConfig {
        plant,
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&model.chain, &model.tool, &config, scenario).unwrap();
    let (mut lo, mut hi) = ([f64::MAX; 6], [f64::MIN; 6]);
    let mut fastest = [0.0f64; 6];
    for k in 0..3000 {
        sim.command(Command::Hold);
        let out = sim.step();
        if k >= 1000 {
            for i in 0..6 {
                lo[i] = lo[i].min(out.state.q[i]);
                hi[i] = hi[i].max(out.state.q[i]);
                fastest[i] = fastest[i].max(out.state.qd[i].abs());
            }
        }
    }
    for i in 0..6 {
        let counts = (hi[i] - lo[i]) / resolution[i];
        let speed_counts = fastest[i] * sim.dt() / resolution[i];
        println!(
            "J{}: {counts:.0} counts peak to peak, {speed_counts:.1} counts per cycle",
            i + 1
        );
        assert!(counts <= 3.5, "J{} holds within {counts} counts", i + 1);
        assert!(
            speed_counts <= 2.5,
            "J{} reads {speed_counts} counts a cycle",
            i + 1
        );
    }
}

/// The wall-shift scenario's port moves 25 mm and a stiff holder (the servo holding its start
/// pose) feels 12.5 N from the wall at 0.5 N/mm.
#[test]
fn a_shifted_wall_loads_a_stiff_holder_with_stiffness_times_shift() {
    let dir = config_dir();
    let scenario = Scenario::resolve("wall-shift", &dir.join("scenarios")).unwrap();
    let bad = Scenario::from_toml(
        "name = \"x\"\nduration = 1.0\n[trocar]\nshift_duration = -1.0\n",
        "bad.toml",
    );
    assert!(bad.is_err(), "a negative shift duration is refused");
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(&robot.chain, &robot.tool, &SimConfig::default(), scenario).unwrap();
    let q0 = sim.start_pose();
    let (mut before, mut after) = (0.0f64, 0.0f64);
    for k in 0..3500 {
        sim.command(Command::Position {
            q: q0,
            qd: [0.0; 6],
        });
        let out = sim.step();
        let f = out.truth.wall.lateral.norm();
        if k < 1000 {
            before = before.max(f);
        } else if k > 2500 {
            after = after.max(f);
        }
    }
    assert!(before < 0.1, "no wall force before the shift: {before} N");
    assert!((after - 12.5).abs() < 0.5, "12.5 N after it: {after} N");
}

/// A tilted start (`start_tilt_deg`) puts the true scope on its tilted pose through the port,
/// on the shipped URDF, at tilts where the search from the seed alone lands outside a joint
/// limit (10 degrees: joint 1 at -2.96 rad) as well as where it does not.
#[test]
fn a_tilted_start_puts_the_scope_at_its_tilt() {
    let dir = config_dir();
    let model = holder_model::load_file::<6>(
        &dir.join("../models/ra605_710.urdf"),
        &holder_model::LoadOptions::default(),
    )
    .unwrap();
    for tilt in [-20.0f64, -10.0, -5.0, 5.0, 10.0, 15.0, 20.0, 30.0] {
        let mut scenario = Scenario::resolve("hands-off", &dir.join("scenarios")).unwrap();
        scenario.start_tilt_deg = tilt;
        let mut sim = Sim::new(&model.chain, &model.tool, &SimConfig::default(), scenario)
            .unwrap_or_else(|e| panic!("tilt {tilt}: {e}"));
        let pose = sim.step_zero().truth.tool_pose;
        let z = pose.rotation * nalgebra::Vector3::z();
        // The scope points down, turned about world x: z = (0, sin t, -cos t) for tilt t
        // (the tool origin toward the robot for a positive tilt).
        let t = tilt.to_radians();
        let want = nalgebra::Vector3::new(0.0, t.sin(), -t.cos());
        assert!(
            (z - want).norm() < 1e-6,
            "tilt {tilt}: shaft {z:?}, want {want:?}"
        );
        let d = sim.trocar() - pose.translation.vector;
        let off_axis = (d - z * z.dot(&d)).norm();
        assert!(
            off_axis < 1e-9,
            "tilt {tilt}: the shaft misses the port by {off_axis} m"
        );
    }
}
