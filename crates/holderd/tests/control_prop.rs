//! Property test of the control step through holderd's controller (state machine, guards and
//! laws together): for any finite input sequence (joint states near the working pose that
//! follow the commands, any finite wrench and flags, any operator request with any finite
//! argument, the deadman and the sensor coming and going), every command is finite, a position
//! command stays within the joint limits and moves each joint by at most q_dot_max * dt from
//! the previous position command, and torques stay within the drives' effort.

use std::path::{Path, PathBuf};

use holder_model::LoadOptions;
use holderd::config::Loaded;
use holderd::controller::{Action, CommandMode, Controller, CycleInput, WrenchIn};
use nalgebra::SVector;
use proptest::prelude::*;

fn controller(level: &str) -> Controller<6> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let urdf_path = root.join("models/ra605_710.urdf");
    let text = format!(
        "[robot]\nurdf = \"{}\"\n[controller]\nlevel = \"{level}\"\n",
        urdf_path.display()
    );
    let loaded = Loaded::from_str(&text, Path::new("prop.toml")).expect("config");
    let urdf = std::fs::read_to_string(&urdf_path).unwrap();
    holderd::daemon::build::<6>(&loaded, &urdf, &LoadOptions::default())
        .expect("builds")
        .1
}

fn start_q() -> SVector<f64, 6> {
    SVector::from([
        0.0,
        -0.2,
        -0.3,
        0.0,
        -std::f64::consts::FRAC_PI_2 + 0.5,
        0.0,
    ])
}

/// One cycle's randomness.
#[derive(Clone, Debug)]
struct Step {
    noise: [f64; 6],
    qd: [f64; 6],
    force: [f64; 3],
    torque: [f64; 3],
    new_sample: bool,
    flags: u32,
    joint_flags: u32,
    deadman: bool,
    request: Option<(u32, f64)>,
}

fn step() -> impl Strategy<Value = Step> {
    (
        prop::array::uniform6(-1e-4f64..1e-4),
        prop::array::uniform6(-0.005f64..0.005),
        prop::array::uniform3(-300.0f64..300.0),
        prop::array::uniform3(-12.0f64..12.0),
        // Mostly a light touch (below 1 N), sometimes a push, rarely anything up to the range.
        prop::sample::select(vec![
            0.002f64, 0.002, 0.002, 0.002, 0.002, 0.002, 0.02, 0.05, 1.0,
        ]),
        prop::bool::weighted(0.95),
        // Rarely a saturated, bad-status or gap flag; rarely a braked or timed-out robot.
        prop::option::weighted(0.005, prop::sample::select(vec![1u32, 2, 4]))
            .prop_map(|f| f.unwrap_or(0)),
        prop::option::weighted(0.002, prop::sample::select(vec![1u32 << 1, 1 << 2]))
            .prop_map(|f| f.unwrap_or(0)),
        prop::bool::weighted(0.98),
        prop::option::weighted(0.03, (1u32..=13, -1.0f64..2.0)),
    )
        .prop_map(
            |(
                noise,
                qd,
                force,
                torque,
                scale,
                new_sample,
                flags,
                joint_flags,
                deadman,
                request,
            )| Step {
                noise,
                qd,
                force: force.map(|f| f * scale),
                torque: torque.map(|t| t * scale),
                new_sample,
                flags,
                joint_flags,
                deadman,
                request,
            },
        )
}

/// Force the usual procedure first (tare, register, enable), then the random steps.
fn run(level: &str, steps: &[Step]) -> Result<(), TestCaseError> {
    let mut c = controller(level);
    let chain = c.params().chain;
    let dt = 1e-3;
    let mut q = start_q();
    let mut last_position: Option<SVector<f64, 6>> = None;
    let mut seq = 0u64;
    let mut wrench = WrenchIn {
        seq: 0,
        stamp_ns: 0,
        force: [0.0; 3],
        torque: [0.0; 3],
        flags: 0,
    };
    let scripted = [
        Some((Action::Tare as u32, 0.0)),
        Some((Action::Register as u32, 0.08)),
        Some((Action::Enable as u32, 0.0)),
    ];
    // Still cycles with a steady reading first, so the scripted tare has its average.
    const SETTLE: u64 = 110;
    for tick in 1..=SETTLE {
        seq += 1;
        wrench.seq = seq;
        wrench.stamp_ns = tick * 1_000_000;
        c.step(&CycleInput {
            tick,
            robot_time_ns: tick * 1_000_000,
            q,
            qd: SVector::zeros(),
            tau: SVector::zeros(),
            joint_flags: 0,
            wrench,
            requests: Action::Deadman.bit(),
            request_seq: 0,
            request_arg: [0.0; 4],
            raised: 0,
        });
    }
    for (k, s) in steps.iter().enumerate() {
        let tick = SETTLE + k as u64 + 1;
        if s.new_sample {
            seq += 1;
            wrench = WrenchIn {
                seq,
                stamp_ns: tick * 1_000_000,
                force: s.force,
                torque: s.torque,
                flags: s.flags,
            };
        }
        let request = if k < 3 { scripted[k] } else { s.request };
        let mut requests = if s.deadman { Action::Deadman.bit() } else { 0 };
        let (mut request_seq, mut request_arg) = (0, [0.0; 4]);
        if let Some((code, arg)) = request
            && let Some(a) = Action::from_code(code)
        {
            requests |= a.bit();
            request_seq = tick;
            request_arg = [arg, 0.0, 0.0, 0.0];
        }
        let measured = q + SVector::from(s.noise);
        let out = c.step(&CycleInput {
            tick,
            robot_time_ns: tick * 1_000_000,
            q: measured,
            qd: SVector::from(s.qd),
            tau: SVector::zeros(),
            joint_flags: s.joint_flags,
            wrench,
            requests,
            request_seq,
            request_arg,
            raised: 0,
        });
        prop_assert!(
            out.values
                .iter()
                .chain(out.velocity.iter())
                .all(|x| x.is_finite())
        );
        if std::env::var_os("HOLDER_PROP_STATES").is_some() {
            eprintln!("state {}", out.state.name());
        }
        match out.mode {
            CommandMode::Position => {
                for i in 0..6 {
                    let j = &chain.joints[i];
                    prop_assert!(
                        out.values[i] >= j.lower && out.values[i] <= j.upper,
                        "joint {} commanded to {} outside [{}, {}]",
                        i + 1,
                        out.values[i],
                        j.lower,
                        j.upper
                    );
                    if let Some(prev) = last_position {
                        let step = (out.values[i] - prev[i]).abs();
                        prop_assert!(
                            step <= j.velocity * dt * (1.0 + 1e-9),
                            "joint {} stepped {} rad at cycle {} ({:?})",
                            i + 1,
                            step,
                            tick,
                            out.state
                        );
                    }
                }
                // The ideal servo reaches the command.
                q = out.values;
                last_position = Some(out.values);
            }
            CommandMode::Torque => {
                for i in 0..6 {
                    prop_assert!(out.values[i].abs() <= chain.joints[i].effort * (1.0 + 1e-12));
                }
                last_position = None;
            }
            CommandMode::Hold | CommandMode::Brake => last_position = None,
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn command_level_commands_are_finite_within_limits_and_continuous(
        steps in prop::collection::vec(step(), 4..160)
    ) {
        run("command", &steps)?;
    }

    #[test]
    fn servo_level_commands_are_finite_and_within_effort(
        steps in prop::collection::vec(step(), 4..160)
    ) {
        run("servo", &steps)?;
    }
}
