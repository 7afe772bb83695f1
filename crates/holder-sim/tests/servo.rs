//! The servo: position mode tracks a step within its bandwidth, a command timeout brakes and
//! holds, torques saturate at the drives' peaks.

use holder_sim::reference::{endoscope_tool, ra605_chain};
use holder_sim::scenario::Scenario;
use holder_sim::servo::{Command, Mode, Servo, ServoConfig};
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
fn command_timeout_holds_then_brakes() {
    let mut sim = sim_out_of_port();
    let q0 = sim.start_pose();
    // Torque mode with zero torque: the arm starts to fall, then the commands stop.
    assert!(sim.command(Command::Hold));
    sim.step();
    let mut held_at = None;
    let mut braked_at = None;
    let mut q_settled = [0.0; 6];
    for k in 0..1000 {
        if k < 50 {
            assert!(sim.command(Command::Torque { tau: [0.0; 6] }));
        }
        if k == 900 {
            q_settled = sim.arm().q();
        }
        let out = sim.step();
        if out.state.command_timeout && held_at.is_none() {
            assert_eq!(out.state.mode, Mode::Hold);
            held_at = Some((out.state.time, out.truth.q));
        }
        if out.state.braked && braked_at.is_none() {
            braked_at = Some(out.state.time);
        }
    }
    let (t_hold, q_hold) = held_at.expect("the servo must hold after the timeout");
    let t_brake = braked_at.expect("the servo must brake after the brake timeout");
    // Last command at t = 0.050 s; torques are reused for one cycle only, then Hold; the brake
    // timeout is 0.5 s.
    assert!(t_hold <= 0.053, "held at {t_hold}");
    assert!((t_brake - 0.551).abs() < 0.003, "braked at {t_brake}");
    let q_end = sim.arm().q();
    let fell: f64 = (0..6)
        .map(|i| (q_hold[i] - q0[i]).abs())
        .fold(0.0, f64::max);
    let stopping: f64 = (0..6)
        .map(|i| (q_end[i] - q_hold[i]).abs())
        .fold(0.0, f64::max);
    let creep: f64 = (0..6)
        .map(|i| (q_end[i] - q_settled[i]).abs())
        .fold(0.0, f64::max);
    println!(
        "fell {fell:.4} rad unpowered, stopped within {stopping:.2e} rad, then crept {creep:.2e} rad"
    );
    assert!(fell > 0.005, "the unpowered arm must have sagged ({fell})");
    // The falling arm is caught within a fraction of its fall and then holds still.
    assert!(stopping < 0.2 * fell, "stopping distance {stopping}");
    assert!(creep < 1e-6, "after braking the arm holds ({creep})");
    // Leaving the timeout needs Hold first: a torque command is refused.
    assert!(!sim.command(Command::Torque { tau: [0.0; 6] }));
    assert!(sim.step().state.command_refused);
    assert!(sim.command(Command::Hold));
    assert!(sim.command(Command::Torque { tau: [0.0; 6] }));
}

#[test]
fn mode_switches_follow_the_contract() {
    let mut servo = Servo::<6>::new(ServoConfig::default(), [100.0; 6]);
    assert_eq!(servo.mode(), Mode::Hold);
    assert!(servo.command(
        0.0,
        Command::Position {
            q: [0.0; 6],
            qd: [0.0; 6]
        }
    ));
    // Position to torque only through Hold.
    assert!(!servo.command(0.001, Command::Torque { tau: [0.0; 6] }));
    assert!(servo.take_refused());
    assert!(servo.command(0.001, Command::Hold));
    assert!(servo.command(0.002, Command::Torque { tau: [0.0; 6] }));
    // Non-finite values are refused; Brake is left only to Hold.
    assert!(!servo.command(0.003, Command::Torque { tau: [f64::NAN; 6] }));
    assert!(servo.command(0.003, Command::Brake));
    assert!(!servo.command(
        0.004,
        Command::Position {
            q: [0.0; 6],
            qd: [0.0; 6]
        }
    ));
    assert!(servo.command(0.004, Command::Hold));
    assert_eq!(servo.mode(), Mode::Hold);
}

#[test]
fn torques_saturate_at_the_drive_peak() {
    let chain = ra605_chain();
    let effort = chain.joints.map(|j| j.effort);
    let mut servo = Servo::<6>::new(ServoConfig::default(), effort);
    let tau = [1000.0, -1000.0, 10.0, -150.0, 50.0, -30.0];
    assert!(servo.command(0.0, Command::Torque { tau }));
    let out = servo.update(0.0, &[0.0; 6], &[0.0; 6], &[0.0; 6]);
    assert_eq!(out.tau, [300.0, -380.0, 10.0, -100.0, 38.0, -24.0]);
    assert_eq!(out.saturated, [true, true, false, true, true, true]);

    // In the world the delivered torque reported in the joint state is the saturated one.
    let mut sim = sim_out_of_port();
    sim.command(Command::Torque { tau: [1000.0; 6] });
    let out = sim.step();
    assert!(out.torque_saturated);
    assert_eq!(out.state.tau, effort);
}

#[test]
fn the_brakes_engage_where_the_hold_keeps_a_loaded_arm() {
    // A load holds the arm 2 mrad off the position Hold latched. When the brakes engage (after
    // the brake timeout, or on a Brake command) they must keep pushing back towards that
    // position, not take the deflected pose as a new rest position (which would let the load
    // deflect the arm once more).
    let effort = [1e6; 6];
    let q0 = [0.1, -0.4, 0.3, 0.2, -0.5, 0.7];
    let loaded = q0.map(|q| q + 0.002);
    let g = [0.0; 6];
    for explicit in [false, true] {
        let config = ServoConfig::default();
        let mut servo = Servo::<6>::new(config.clone(), effort);
        assert!(servo.command(0.0, Command::Hold));
        servo.update(0.0, &q0, &[0.0; 6], &g);
        let held = servo.update(0.1, &loaded, &[0.0; 6], &g);
        assert_eq!(held.mode, Mode::Hold);
        let braked = if explicit {
            assert!(servo.command(0.2, Command::Brake));
            servo.update(0.2, &loaded, &[0.0; 6], &g)
        } else {
            servo.update(config.brake_timeout + 0.1, &loaded, &[0.0; 6], &g)
        };
        assert_eq!(braked.mode, Mode::Brake);
        assert!(braked.braked);
        for i in 0..6 {
            let expected = config.hold_kp[i] * (q0[i] - loaded[i]);
            assert!(expected < 0.0);
            assert!(
                (held.tau[i] - expected).abs() < 1e-9 * expected.abs(),
                "joint {i}: hold {} against {expected}",
                held.tau[i]
            );
            assert!(
                (braked.tau[i] - expected).abs() < 1e-9 * expected.abs(),
                "joint {i} (explicit brake: {explicit}): braked {} against {expected}",
                braked.tau[i]
            );
        }
    }
}
