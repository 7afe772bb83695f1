#![allow(
    missing_docs,
    reason = "criterion_group! generates an undocumented public function"
)]
//! Physics step rate of the simulated holder: the 6-DOF arm in position hold with the scope in
//! the trocar and a hand spring dragging the shaft, at 1 kHz. Real time is 1000 steps per
//! second; the target is 50x real time (20 us per step) or better.

use criterion::{Criterion, criterion_group, criterion_main};
use holder_sim::hand::{Axes, HandAction};
use holder_sim::reference::ra605_710;
use holder_sim::scenario::Scenario;
use holder_sim::sim::{Sim, SimConfig};

fn bench_step(c: &mut Criterion) {
    let mut scenario = Scenario::hands_off(1.0e6);
    scenario.hand.push(HandAction::Spring {
        grasp: 0.1,
        axes: Axes::World,
        start: 0.0,
        end: 1.0e6,
        velocity: [0.001, 0.0, 0.0],
        stiffness: 300.0,
        damping: 5.0,
        max_force: 10.0,
    });
    let robot = ra605_710().expect("the built-in model loads");
    let mut sim = Sim::new(&robot.chain, &robot.tool, &SimConfig::default(), scenario)
        .expect("the built-in world builds");
    c.bench_function("sim_step_1khz_arm_trocar_hand", |b| {
        b.iter(|| std::hint::black_box(sim.step()))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default();
    targets = bench_step
}
criterion_main!(benches);
