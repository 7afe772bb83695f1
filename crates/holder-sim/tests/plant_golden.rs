//! The nominal and realistic plants on the built-in model run bit for bit as pinned (the
//! industrial plant's effects, off in both, leave them unchanged): a SHA-256 digest of every
//! joint state, load-cell record and true tool pose of a fixed run is pinned for each.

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

/// The digest of 0.6 s of `push-x` on the plant `name`, at rest commands then a torque burst
/// through Hold, so that position, hold and torque modes are all covered.
fn digest(name: &str) -> String {
    let dir = config_dir();
    let scenario = Scenario::resolve("push-x", &dir.join("scenarios")).unwrap();
    let plant = PlantConfig::from_file(&dir.join(format!("plants/{name}.toml"))).unwrap();
    let config = SimConfig {
        plant,
        ..SimConfig::default()
    };
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(&robot.chain, &robot.tool, &config, scenario).unwrap();
    let q0 = sim.start_pose();
    let mut hash = Sha256::new();
    for k in 0..600 {
        let command = match k {
            0..300 => Command::Position {
                q: core::array::from_fn(|i| q0[i] + 1e-3 * (k as f64 * 1e-2).sin() * i as f64),
                qd: [0.0; 6],
            },
            300..310 => Command::Hold,
            _ => Command::Torque {
                tau: sim.joint_state().tau,
            },
        };
        sim.command(command);
        let out = sim.step();
        let pose = out.truth.tool_pose.to_homogeneous();
        for v in out
            .state
            .q
            .iter()
            .chain(&out.state.qd)
            .chain(&out.state.tau)
            .chain(&out.truth.q)
            .chain(pose.iter())
        {
            hash.update(v.to_bits().to_le_bytes());
        }
        for c in out.reading.counts {
            hash.update(c.to_le_bytes());
        }
    }
    hash.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn nominal_and_realistic_plants_run_as_pinned() {
    let got = [digest("nominal"), digest("realistic")];
    println!("digests: {got:?}");
    // On the built-in model, models/ra605_710.urdf. Until the URDF became the one model these
    // runs used a hand-written copy that disagreed with it (a 0.35 kg payload on the sensor
    // axis, the shaft on it too; the URDF: 0.5 kg, the shaft 70 mm off the axis), pinned as
    // a18d82d9... (nominal) and 8b67716d... (realistic). The same code on that copy still gives
    // those digests: only the model changed them.
    let expected = [
        "8f2a625d4c13a6a2298b9bed597ded00d031abe75f59640c26417574b3bb54f9",
        "8e492d18cdf86cb15e0588666e8100097cb9fc0ce47998d32652ec699ded8d29",
    ];
    assert_eq!(got.each_ref().map(|s| s.as_str()), expected);
}

#[test]
fn the_industrial_plant_repeats_bit_for_bit_and_differs_from_the_realistic() {
    let a = digest("industrial");
    assert_eq!(a, digest("industrial"));
    assert_ne!(a, digest("realistic"));
}
