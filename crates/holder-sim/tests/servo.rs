//! The servo: position mode tracks a step within its bandwidth, a command timeout brakes and
//! holds, torques saturate at the drives' peaks.

use holder_sim::plant::PlantConfig;
use holder_sim::reference::ra605_710;
use holder_sim::scenario::Scenario;
use holder_sim::servo::{Command, DriveModel, Mode, Servo, ServoConfig};
use holder_sim::sim::{Sim, SimConfig};

/// A model without gravity or inertia: the servo's torques are its feedback alone.
struct Weightless;

impl DriveModel<6> for Weightless {
    fn gravity(&self, _: &[f64; 6]) -> [f64; 6] {
        [0.0; 6]
    }

    fn inverse_dynamics(&self, _: &[f64; 6], _: &[f64; 6], _: &[f64; 6]) -> [f64; 6] {
        [0.0; 6]
    }
}

fn sim_out_of_port() -> Sim {
    sim_out_of_port_with(ServoConfig::default())
}

fn sim_out_of_port_with(servo: ServoConfig) -> Sim {
    let mut scenario = Scenario::hands_off(10.0);
    // The trocar far away: the body wall must not help or hinder the servo here.
    scenario.trocar.position = [0.0, 0.45, 0.25];
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(
        &robot.chain,
        &robot.tool,
        &SimConfig {
            servo,
            ..SimConfig::default()
        },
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
        // A loop of tens of Hz reaches 90 % well within 0.1 s and settles within 0.5 s.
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

/// The mode and delivered torque of joint 1 reported after each of 12 steps: Hold handed over
/// at tick 0, 5 N m on every joint at ticks 1 to 5, then nothing, with a command delay of
/// `delay` steps.
fn torque_burst(delay: usize) -> Vec<(Mode, f64)> {
    let config = SimConfig {
        plant: PlantConfig {
            command_delay_steps: delay,
            ..PlantConfig::default()
        },
        ..SimConfig::default()
    };
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(&robot.chain, &robot.tool, &config, Scenario::hands_off(1.0)).unwrap();
    (0..12)
        .map(|k| {
            match k {
                0 => assert!(sim.command(Command::Hold)),
                1..=5 => assert!(sim.command(Command::Torque { tau: [5.0; 6] })),
                _ => {}
            }
            let out = sim.step();
            (out.state.mode, out.state.tau[0])
        })
        .collect()
}

#[test]
fn commands_and_their_absence_reach_the_drive_after_the_command_delay() {
    let now = torque_burst(0);
    let late = torque_burst(2);
    // At once: torque in the steps from ticks 1 to 5, reused once (tick 6), Hold from tick 7.
    let modes: Vec<Mode> = now.iter().map(|m| m.0).collect();
    let (h, t) = (Mode::Hold, Mode::Torque);
    assert_eq!(modes, [h, t, t, t, t, t, t, h, h, h, h, h]);
    // Two steps late, the same sequence two steps later: the commands, the missing ones and
    // the timeout they lead to. Until the first command arrives the drive holds.
    let modes: Vec<Mode> = late.iter().map(|m| m.0).collect();
    assert_eq!(modes, [h, h, h, t, t, t, t, t, t, h, h, h]);
    for k in 0..12 {
        if now[k].0 == t {
            assert_eq!(now[k].1, 5.0, "step {k}");
            assert_eq!(late[k + 2].1, 5.0, "step {}", k + 2);
        }
    }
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
    let chain = ra605_710().unwrap().chain;
    let effort = chain.joints.map(|j| j.effort);
    let mut servo = Servo::<6>::new(ServoConfig::default(), effort);
    let tau = [1000.0, -1000.0, 10.0, -150.0, 50.0, -30.0];
    assert!(servo.command(0.0, Command::Torque { tau }));
    let out = servo.update(0.0, &[0.0; 6], &[0.0; 6], &Weightless);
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
    for explicit in [false, true] {
        let config = ServoConfig::default();
        let mut servo = Servo::<6>::new(config.clone(), effort);
        assert!(servo.command(0.0, Command::Hold));
        servo.update(0.0, &q0, &[0.0; 6], &Weightless);
        let held = servo.update(0.1, &loaded, &[0.0; 6], &Weightless);
        assert_eq!(held.mode, Mode::Hold);
        let braked = if explicit {
            assert!(servo.command(0.2, Command::Brake));
            servo.update(0.2, &loaded, &[0.0; 6], &Weightless)
        } else {
            servo.update(config.brake_timeout + 0.1, &loaded, &[0.0; 6], &Weightless)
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

/// A model whose feed-forward shows what the servo asked of it: gravity 7 N m on every joint,
/// and inverse dynamics `7 + 100 qd + qdd` (N m, from rad/s and rad/s^2).
struct Probe;

impl DriveModel<6> for Probe {
    fn gravity(&self, _: &[f64; 6]) -> [f64; 6] {
        [7.0; 6]
    }

    fn inverse_dynamics(&self, _: &[f64; 6], qd: &[f64; 6], qdd: &[f64; 6]) -> [f64; 6] {
        core::array::from_fn(|i| 7.0 + 100.0 * qd[i] + qdd[i])
    }
}

#[test]
fn position_mode_feeds_forward_the_acceleration_of_the_streamed_velocities() {
    let speeds = |k: f64| -> [f64; 6] { core::array::from_fn(|i| 0.001 * k * (i as f64 + 1.0)) };
    let q = [0.3; 6];
    let position = |k: f64| Command::Position { q, qd: speeds(k) };
    // On the reference (q = q_ref, qd = qd_ref) the feedback is zero: the torque is the model's.
    let run = |config: ServoConfig| {
        let mut servo = Servo::<6>::new(config, [1e6; 6]);
        let mut torques = Vec::new();
        for (t, k, fresh) in [(0.0, 1.0, true), (0.001, 3.0, true), (0.002, 3.0, false)] {
            if fresh {
                assert!(servo.command(t, position(k)));
            }
            let qd = if fresh { speeds(k) } else { [0.0; 6] };
            torques.push(servo.update(t, &q, &qd, &Probe).tau);
        }
        // After the reused cycle: the change over the 2 ms since the last command.
        assert!(servo.command(0.003, position(7.0)));
        torques.push(servo.update(0.003, &q, &speeds(7.0), &Probe).tau);
        // Through Hold: the first Position command has nothing to differentiate against.
        assert!(servo.command(0.004, Command::Hold));
        assert!(servo.command(0.005, position(1.0)));
        torques.push(servo.update(0.005, &q, &speeds(1.0), &Probe).tau);
        torques
    };
    let on = run(ServoConfig::default());
    let off = run(ServoConfig {
        inertia_feedforward: false,
        ..ServoConfig::default()
    });
    for i in 0..6 {
        let s = 0.001 * (i as f64 + 1.0);
        // First command: no acceleration yet; then (3 s - s) / 1 ms; a reused command is a
        // target at rest (gravity alone); then (7 s - 3 s) / 2 ms; after Hold none again.
        let expected = [
            7.0 + 100.0 * s,
            7.0 + 300.0 * s + 2.0 * s / 0.001,
            7.0,
            7.0 + 700.0 * s + 4.0 * s / 0.002,
            7.0 + 100.0 * s,
        ];
        for (n, e) in expected.iter().enumerate() {
            assert!(
                (on[n][i] - e).abs() < 1e-9,
                "joint {} cycle {n}: {} against {e}",
                i + 1,
                on[n][i]
            );
            assert_eq!(off[n][i], 7.0, "joint {} cycle {n}: gravity alone", i + 1);
        }
    }
}

/// The largest tracking error per joint (rad) over the last second of 2 s streaming
/// `q0 + a sin(2 pi 4 t)` (a = 0.02 rad on every joint) with the velocity of each step, as
/// holderd streams it (`(q_k - q_{k-1}) / dt`), each command against the true position after
/// the step it acted in.
fn tracking_error_at_4_hz(config: ServoConfig) -> [f64; 6] {
    let mut sim = sim_out_of_port_with(config);
    let q0 = sim.start_pose();
    let dt = sim.dt();
    let reference = |k: usize| -> [f64; 6] {
        let s = (core::f64::consts::TAU * 4.0 * k as f64 * dt).sin();
        core::array::from_fn(|i| q0[i] + 0.02 * s)
    };
    let mut worst = [0.0f64; 6];
    for k in 0..2000 {
        let (q, last) = (reference(k + 1), reference(k));
        let qd = core::array::from_fn(|i| (q[i] - last[i]) / dt);
        assert!(sim.command(Command::Position { q, qd }));
        let out = sim.step();
        if k >= 1000 {
            for i in 0..6 {
                worst[i] = worst[i].max((out.truth.q[i] - q[i]).abs());
            }
        }
    }
    worst
}

/// A 20 Hz class servo (about 20 Hz on every axis at the start pose), whose feedback alone
/// lets the heavy axes lag behind the reference's inertia where the shipped, stiffer gains
/// hide most of it.
fn servo_at_20_hz() -> ServoConfig {
    ServoConfig {
        kp: [20000.0, 20000.0, 8000.0, 2000.0, 600.0, 150.0],
        kd: [300.0, 300.0, 100.0, 20.0, 6.0, 1.5],
        ..ServoConfig::default()
    }
}

#[test]
fn the_inertia_feedforward_tracks_a_4_hz_reference() {
    let shipped = tracking_error_at_4_hz(ServoConfig::default());
    let on = tracking_error_at_4_hz(servo_at_20_hz());
    let off = tracking_error_at_4_hz(ServoConfig {
        inertia_feedforward: false,
        ..servo_at_20_hz()
    });
    println!(
        "largest error at 4 Hz, 20 mrad: shipped gains {shipped:?} rad; at 20 Hz with the inertia \
         feed-forward {on:?} rad, without {off:?} rad"
    );
    // One tick of the reference's motion is a w dt = 0.02 * 25.1 * 0.001 = 0.50 mrad: with the
    // shipped gains, and at 20 Hz with the feed-forward, every joint stays within 0.6 mrad of
    // it (0.49 to 0.51 measured); at 20 Hz without it the heavy axes fall behind their own
    // inertia (joints 2 and 3: 1.4 and 1.2 mrad).
    for (errors, with) in [(shipped, "the shipped gains"), (on, "the feed-forward")] {
        for (i, e) in errors.iter().enumerate() {
            assert!(*e < 0.6e-3, "joint {}: {e} rad with {with}", i + 1);
        }
    }
    for i in [1, 2] {
        assert!(
            off[i] > 1.5 * on[i],
            "joint {}: {} rad without",
            i + 1,
            off[i]
        );
    }
}

#[test]
fn the_drive_damps_with_its_velocity_loop_only_where_it_closes_one() {
    // The velocity feedback the world applies implicitly (`ServoOutput::velocity_gain`) is the
    // position loop's kd in Position mode, the hold's in Hold and Brake (a torque-mode timeout
    // included), and none in Torque mode, where the controller's torques act alone, nor where a
    // drive saturates.
    let config = ServoConfig::default();
    let q = [0.3; 6];
    let mut servo = Servo::<6>::new(config.clone(), [1e6; 6]);
    let gains = |servo: &mut Servo<6>, t: f64| servo.update(t, &q, &[0.0; 6], &Probe).velocity_gain;
    assert_eq!(
        gains(&mut servo, 0.0),
        config.hold_kd,
        "the robot starts in Hold"
    );
    assert!(servo.command(0.001, Command::Position { q, qd: [0.0; 6] }));
    assert_eq!(gains(&mut servo, 0.001), config.kd, "Position");
    assert!(servo.command(0.002, Command::Hold));
    assert!(servo.command(0.003, Command::Torque { tau: [7.0; 6] }));
    assert_eq!(gains(&mut servo, 0.003), [0.0; 6], "Torque");
    // A torque command is used for one cycle only; then the drive holds.
    gains(&mut servo, 0.004);
    let after = gains(&mut servo, 0.005);
    assert_eq!(servo.mode(), Mode::Hold, "a torque-mode timeout holds");
    assert_eq!(after, config.hold_kd);
    assert!(servo.command(0.006, Command::Brake));
    assert_eq!(gains(&mut servo, 0.006), config.hold_kd, "Brake");
    // A saturated drive delivers its peak and no velocity feedback beyond it.
    let mut weak = Servo::<6>::new(config.clone(), [1e-3; 6]);
    assert!(weak.command(
        0.0,
        Command::Position {
            q: [1.0; 6],
            qd: [0.0; 6]
        }
    ));
    let out = weak.update(0.0, &q, &[0.0; 6], &Probe);
    assert!(out.saturated.iter().all(|s| *s));
    assert_eq!(out.velocity_gain, [0.0; 6]);
}
