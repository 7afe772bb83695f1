//! The servo: position mode tracks a step within its bandwidth, a command timeout brakes and
//! holds, torques saturate at the drives' peaks.

use holder_sim::reference::{endoscope_tool, ra605_chain};
use holder_sim::scenario::Scenario;
use holder_sim::servo::{Command, Servo, ServoConfig};
use holder_sim::sim::{Sim, SimConfig};

fn sim_out_of_port() -> Sim {
    let mut scenario = Scenario::hands_off(10.0);
    // The trocar far away: the body wall must not help or hinder the servo here.
    scenario.trocar.position = [0.0, 0.45, 0.25];
    let mut sim = Sim::new(
        &ra605_chain(),
        &endoscope_tool(),
        &SimConfig::default(),
        scenario,
    )
    .unwrap();
    let mut far = sim.scenario().trocar.clone();
    far.position = [5.0, 5.0, 5.0];
    sim.set_trocar(far);
    sim
}

#[test]
fn position_mode_tracks_a_step_within_its_bandwidth() {
    let mut sim = sim_out_of_port();
    let q0 = sim.start_pose();
    let mut target = q0;
    let step = 0.01;
    for t in target.iter_mut() {
        *t += step;
    }
    let mut rise_time = [f64::NAN; 6];
    let mut overshoot = [0.0f64; 6];
    for _ in 0..500 {
        sim.command(Command::Position {
            q: target,
            qd: [0.0; 6],
        });
        let out = sim.step();
        for i in 0..6 {
            let progress = (out.truth.q[i] - q0[i]) / step;
            if rise_time[i].is_nan() && progress >= 0.9 {
                rise_time[i] = out.state.time;
            }
            overshoot[i] = overshoot[i].max(progress - 1.0);
        }
    }
    let q = sim.arm().q();
    println!("rise times (90 %) {rise_time:?} s, overshoot {overshoot:?}");
    for i in 0..6 {
        // A 20 Hz class loop reaches 90 % well within 0.1 s and settles within 0.5 s.
        assert!(
            rise_time[i] < 0.1,
            "joint {} rise time {}",
            i + 1,
            rise_time[i]
        );
        assert!(
            overshoot[i] < 0.3,
            "joint {} overshoot {}",
            i + 1,
            overshoot[i]
        );
        assert!(
            (q[i] - target[i]).abs() < 0.05 * step,
            "joint {} final error {}",
            i + 1,
            q[i] - target[i]
        );
    }
}

#[test]
fn command_timeout_brakes_and_holds() {
    let mut sim = sim_out_of_port();
    let q0 = sim.start_pose();
    // Torque mode with zero torque: the arm starts to fall, then the commands stop.
    let mut braked_at = None;
    let mut q_settled = [0.0; 6];
    for k in 0..1000 {
        if k == 600 {
            q_settled = sim.arm().q();
        }
        if k < 50 {
            sim.command(Command::Torque { tau: [0.0; 6] });
        }
        let out = sim.step();
        if out.state.braked && braked_at.is_none() {
            braked_at = Some((out.state.time, out.truth.q));
        }
    }
    let (t_brake, q_brake) = braked_at.expect("the servo must brake after the timeout");
    // Last command at t = 0.049 s, timeout 0.1 s.
    assert!((t_brake - 0.15).abs() < 0.003, "braked at {t_brake}");
    let q_end = sim.arm().q();
    let fell: f64 = (0..6)
        .map(|i| (q_brake[i] - q0[i]).abs())
        .fold(0.0, f64::max);
    let stopping: f64 = (0..6)
        .map(|i| (q_end[i] - q_brake[i]).abs())
        .fold(0.0, f64::max);
    let creep: f64 = (0..6)
        .map(|i| (q_end[i] - q_settled[i]).abs())
        .fold(0.0, f64::max);
    println!(
        "fell {fell:.4} rad before the brake, stopped within {stopping:.2e} rad, then crept {creep:.2e} rad in 0.4 s"
    );
    assert!(fell > 0.01, "the unpowered arm must have sagged ({fell})");
    // The falling arm is caught within a few milliradians and then holds still.
    assert!(stopping < 0.05 * fell, "stopping distance {stopping}");
    assert!(creep < 1e-5, "after braking the arm holds ({creep})");
    assert!(sim.joint_state().braked);
}

#[test]
fn torques_saturate_at_the_drive_peak() {
    let chain = ra605_chain();
    let effort = chain.joints.map(|j| j.effort);
    let mut servo = Servo::<6>::new(ServoConfig::default(), effort, [0.0; 6]);
    servo.command(
        0.0,
        Command::Torque {
            tau: [1000.0, -1000.0, 10.0, f64::NAN, 50.0, -30.0],
        },
    );
    let out = servo.update(0.0, &[0.0; 6], &[0.0; 6], &[0.0; 6]);
    assert_eq!(out.tau, [300.0, -380.0, 10.0, 0.0, 38.0, -24.0]);
    assert_eq!(out.saturated, [true, true, false, true, true, true]);

    // In the world the delivered torque reported in the joint state is the saturated one.
    let mut sim = sim_out_of_port();
    sim.command(Command::Torque { tau: [1000.0; 6] });
    let out = sim.step();
    assert!(out.torque_saturated);
    assert_eq!(out.state.tau, effort);
}
