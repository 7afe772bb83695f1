//! Quick end-to-end check of the world: the start pose is found and a hands-off holder stays put.
use holder_sim::reference::{endoscope_tool, ra605_chain};
use holder_sim::scenario::Scenario;
use holder_sim::sim::{Sim, SimConfig};
#[test]
fn hands_off_holds_the_start_pose() {
    let mut sim = Sim::new(
        &ra605_chain(),
        &endoscope_tool(),
        &SimConfig::default(),
        Scenario::hands_off(2.0),
    )
    .unwrap();
    let q0 = sim.start_pose();
    println!("start {:?}", q0);
    let t0 = std::time::Instant::now();
    let mut last = None;
    for _ in 0..2000 {
        last = Some(sim.step());
    }
    println!("2000 steps {:?}", t0.elapsed());
    let out = last.unwrap();
    println!(
        "q {:?}\nreading {:?}\nwall {:?}",
        out.truth.q, out.reading.si, out.truth.wall
    );
    let drift: f64 = out
        .truth
        .q
        .iter()
        .zip(q0)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(drift < 1e-4, "drift {drift}");
}
