//! The simulator's dynamics against rcm-core's: applying `tau = inverse_dynamics(q, qd, qdd*)`
//! (RNEA plus armature, with the payload folded into the last link) for one step must give back
//! `qdd*`, and a free swinging arm must keep its energy.
//!
//! Bounds found on this model: at `qd = 0` the relative error is at round-off level (asserted
//! below 1e-6); at joint speeds up to 1 rad/s rapier's semi-implicit Coriolis treatment (the
//! derivative of the Coriolis and gyroscopic forces times dt is added to the mass matrix) leaves
//! a relative error of order `dt |qd|`, asserted below 2 %.
//!
//! Energy over 5 s at 1 kHz of a large free swing (peak kinetic energy about 53 J): the
//! integrator's error grows with the joint speeds, and is mostly a loss (numerical damping).
//! The payload's centre of mass is 58 mm off the wrist's last axis, so after about 2 s the free
//! wrist is flung up to about 40 rad/s (three times its speed limit, which the simulator
//! otherwise enforces). The largest energy error is then 13 % of the peak kinetic energy with
//! one rapier substep per step, 4.0 % with two, and falls as one over the substeps from 20 on
//! (0.69 % with 20, 0.42 % with 32, 0.19 % with 64). Asserted below 1 % with 32.

use holder_sim::arm::{Arm, ArmOptions};
use holder_sim::reference::ra605_710;
use nalgebra::SVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rcm_core::dynamics;

type V6 = SVector<f64, 6>;

fn random_config(rng: &mut ChaCha8Rng, chain: &rcm_core::Chain<6>) -> V6 {
    V6::from_fn(|i, _| {
        let j = &chain.joints[i];
        let margin = 0.2;
        rng.random_range((j.lower + margin)..(j.upper - margin))
    })
}

fn agreement(speed: f64, seed: u64) -> f64 {
    let robot = ra605_710().unwrap();
    let (chain, tool) = (robot.chain, robot.tool);
    let model = chain;
    let mut arm = Arm::<6>::new(&chain, &tool, &ArmOptions::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut worst: f64 = 0.0;
    for _ in 0..20 {
        let q = random_config(&mut rng, &chain);
        let qd = V6::from_fn(|_, _| rng.random_range(-speed..=speed));
        let qdd = V6::from_fn(|_, _| rng.random_range(-3.0..3.0));
        let tau = dynamics::inverse_dynamics(&model, &q, &qd, &qdd);
        arm.set_state(&q.into(), &qd.into());
        arm.step(&tau.into(), &[]);
        let got = V6::from(arm.qdd());
        let rel = (got - qdd).norm() / qdd.norm();
        worst = worst.max(rel);
    }
    worst
}

#[test]
fn rnea_torques_give_back_the_accelerations_at_rest() {
    let worst = agreement(0.0, 11);
    println!("worst relative acceleration error at qd = 0: {worst:.3e}");
    assert!(worst < 1e-6, "relative error {worst:.3e}");
}

#[test]
fn rnea_torques_give_back_the_accelerations_at_speed() {
    let worst = agreement(1.0, 12);
    println!("worst relative acceleration error at |qd| <= 1 rad/s: {worst:.3e}");
    assert!(worst < 0.02, "relative error {worst:.3e}");
}

#[test]
fn free_swinging_arm_keeps_its_energy() {
    let robot = ra605_710().unwrap();
    let (chain, tool) = (robot.chain, robot.tool);
    let model = chain;
    // 32 rapier substeps per 1 ms step; with one substep the semi-implicit integrator loses
    // about 13 % of the peak kinetic energy over these 5 s, with two 4 % (see the module docs).
    let options = ArmOptions {
        substeps: 32,
        ..ArmOptions::default()
    };
    let mut arm = Arm::<6>::new(&chain, &tool, &options).unwrap();
    let q0 = [0.3, 0.4, 0.6, 0.5, -0.8, 0.2];
    arm.set_state(&q0, &[0.0; 6]);
    let energy = |arm: &Arm<6>| {
        let q = V6::from(arm.q());
        let qd = V6::from(arm.qd());
        let rotor: f64 = (0..6)
            .map(|i| 0.5 * chain.joints[i].armature * qd[i] * qd[i])
            .sum();
        dynamics::kinetic_energy(&model, &q, &qd) + rotor + dynamics::potential_energy(&model, &q)
    };
    let e0 = energy(&arm);
    // The energy scale: the potential swing the arm can fall through from its start.
    let mut e_min = e0;
    let mut max_kinetic: f64 = 0.0;
    let mut worst: f64 = 0.0;
    let mut kinetic = Vec::new();
    for step in 0..5000 {
        arm.step(&[0.0; 6], &[]);
        let e = energy(&arm);
        let q = V6::from(arm.q());
        let qd = V6::from(arm.qd());
        let k = dynamics::kinetic_energy(&model, &q, &qd);
        max_kinetic = max_kinetic.max(k);
        e_min = e_min.min(e);
        worst = worst.max((e - e0).abs());
        if step % 1000 == 999 {
            kinetic.push(k);
        }
    }
    let rel = worst / max_kinetic;
    println!(
        "energy drift over 5 s: {worst:.4} J, {:.3} % of the peak kinetic energy {max_kinetic:.2} J",
        rel * 100.0
    );
    assert!(
        max_kinetic > 1.0,
        "the arm must actually swing ({max_kinetic} J)"
    );
    assert!(rel < 0.01, "energy drift {:.3} %", rel * 100.0);
}

/// The same agreement on the project's URDF models (loaded by holder-model), straight and
/// 30-degree scopes: the simulator builds its multibody from whatever chain the loader gives.
#[test]
fn rnea_agreement_holds_on_the_urdf_models() {
    let models = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models");
    for file in ["ra605_710.urdf", "ra605_710_30deg.urdf"] {
        let path = std::path::Path::new(models).join(file);
        let model = holder_model::load_file::<6>(&path, &holder_model::LoadOptions::default())
            .unwrap_or_else(|e| panic!("{file}: {e}"));
        let folded = model.chain;
        let mut arm = Arm::<6>::new(&model.chain, &model.tool, &ArmOptions::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for _ in 0..10 {
            let q = random_config(&mut rng, &model.chain);
            let qdd = V6::from_fn(|_, _| rng.random_range(-3.0..3.0));
            let tau = dynamics::inverse_dynamics(&folded, &q, &V6::zeros(), &qdd);
            arm.set_state(&q.into(), &[0.0; 6]);
            arm.step(&tau.into(), &[]);
            let rel = (V6::from(arm.qdd()) - qdd).norm() / qdd.norm();
            assert!(rel < 1e-6, "{file}: relative error {rel:.3e}");
        }
    }
}
