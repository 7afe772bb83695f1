//! The breathing wall: the port's rest point rises and falls with each breath, and a holder
//! that keeps its RCM fixed in space feels the wall's stiffness times the port's excursion
//! across the shaft at the height of each breath, and nothing at its end.

use std::path::PathBuf;

use holder_sim::reference::ra605_710;
use holder_sim::scenario::Scenario;
use holder_sim::servo::Command;
use holder_sim::sim::{Sim, SimConfig};

fn scenarios() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios")
}

#[test]
fn a_breathing_wall_loads_a_stiff_holder_at_each_breath() {
    let scenario = Scenario::resolve("breathing", &scenarios()).unwrap();
    let b = scenario.trocar.breathing;
    let k = scenario.trocar.stiffness;
    let period = 1.0 / scenario.trocar.breathing_hz;
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(&robot.chain, &robot.tool, &SimConfig::default(), scenario).unwrap();
    let q0 = sim.start_pose();
    let dt = sim.dt();
    // The scope stands vertical: the part of the excursion across it (world x, y) is what the
    // wall presses with; the vertical part slides the port along the shaft.
    let across = (b[0] * b[0] + b[1] * b[1]).sqrt();
    let (mut peak, mut at_peak, mut at_end) = (0.0f64, 0.0, f64::INFINITY);
    let steps = (period / dt).round() as usize;
    for n in 0..=steps {
        sim.command(Command::Position {
            q: q0,
            qd: [0.0; 6],
        });
        let out = sim.step();
        let f = out.truth.wall.lateral.norm();
        if f > peak {
            peak = f;
            at_peak = out.state.time;
        }
        if n == steps {
            at_end = f;
        }
    }
    assert!(
        (peak / (k * across) - 1.0).abs() < 0.05,
        "the wall's peak {peak:.3} N against k x excursion {:.3} N",
        k * across
    );
    assert!(
        (at_peak - period / 2.0).abs() < 0.1 * period,
        "the peak comes at mid-breath ({at_peak:.2} s of a {period} s breath)"
    );
    assert!(
        at_end < 0.05 * peak,
        "the breath ends unloaded: {at_end:.3} N"
    );
}

#[test]
fn breathing_out_of_range_is_refused() {
    for (text, what) in [
        ("breathing = [0.0, 0.0, 0.08]", "an excursion over 50 mm"),
        (
            "breathing = [0.0, 0.0, 0.005]\nbreathing_hz = 0.0",
            "zero breaths",
        ),
        ("breathing = [0.0, nan, 0.0]", "a NaN excursion"),
    ] {
        let toml = format!("name = \"x\"\nduration = 1.0\n[trocar]\n{text}\n");
        let err = Scenario::from_toml(&toml, "bad.toml").expect_err(what);
        assert!(err.to_string().contains("breathing"), "{what}: {err}");
    }
}
