//! The 7-joint arm alongside the RA605, under the same RCM law.
//!
//! The simulator models 6-joint arms only, so this study runs the real controller (command
//! level) through holder-replay's synthetic session: an ideal position-servo robot and a
//! modelled load cell, logged as the daemon logs. Both arms start from their scope-down pose of
//! models/README.md and are pushed the same way: a 2 N hand force at the tool origin (0.24 m
//! above the trocar, about 0.45 N m past the deadband, a pivot rate of about 0.2 rad/s) for 7 s
//! along world +x, -x, +y and -y. What is measured from each log: how far the shaft pivoted
//! (the controller's pivot angle, up to the 60 degree cone), the RCM error, the first fault,
//! and the largest joint speed as a fraction of its limit.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use holder_log::{LogReader, Record};
use holder_model::LoadOptions;
use holder_replay::synthetic::{RA605_SCOPE_DOWN, Session, write_session};
use holderd::config::Loaded;
use holderd::controller::State;

/// One arm pushed one way.
#[derive(Clone, Debug)]
pub struct ArmRun {
    /// The arm's name.
    pub arm: &'static str,
    /// The push's direction in words.
    pub direction: &'static str,
    /// Largest pivot angle from the registered axis, deg.
    pub max_pivot_deg: f64,
    /// Largest RCM error while an RCM was held, mm.
    pub max_rcm_mm: f64,
    /// The first fault: time (s) and reason.
    pub fault: Option<(f64, String)>,
    /// Largest joint speed over its URDF limit.
    pub peak_joint_speed: f64,
}

const ARMS: [(&str, &str, &[f64]); 2] = [
    (
        "RA605-710 (6 joints)",
        "models/ra605_710.urdf",
        &RA605_SCOPE_DOWN,
    ),
    (
        "arm7 (7 joints)",
        "models/arm7.urdf",
        &[0.0, 0.3, 0.0, -1.7, 0.0, std::f64::consts::PI - 2.0, 0.0],
    ),
];

const PUSHES: [(&str, [f64; 3]); 4] = [
    ("+x", [2.0, 0.0, 0.0]),
    ("-x", [-2.0, 0.0, 0.0]),
    ("+y", [0.0, 2.0, 0.0]),
    ("-y", [0.0, -2.0, 0.0]),
];

fn measure(
    arm: &'static str,
    direction: &'static str,
    log: &Path,
    limits: &[f64],
) -> Result<ArmRun> {
    let reader = LogReader::open(log)?;
    let mut run = ArmRun {
        arm,
        direction,
        max_pivot_deg: 0.0,
        max_rcm_mm: 0.0,
        fault: None,
        peak_joint_speed: 0.0,
    };
    for item in reader.records() {
        let (_, record) = item?;
        match record {
            Record::ControllerState(s) => {
                let state = u32::from(s.mode);
                if state == State::Holding.code() || state == State::CoWorking.code() {
                    run.max_rcm_mm = run.max_rcm_mm.max(s.rcm_error * 1e3);
                    run.max_pivot_deg = run.max_pivot_deg.max(s.pivot_angle.to_degrees());
                }
                if state == State::Fault.code() && run.fault.is_none() {
                    run.fault = Some((s.time_ns as f64 * 1e-9, s.fault_text.as_str().into()));
                }
            }
            Record::JointState(j) => {
                for (v, l) in j.velocity.as_slice().iter().zip(limits) {
                    run.peak_joint_speed = run.peak_joint_speed.max(v.abs() / l);
                }
            }
            _ => {}
        }
    }
    Ok(run)
}

/// Runs every arm and push into `dir`; returns the measurements.
pub fn run_arms(root: &Path, dir: &Path) -> Result<Vec<ArmRun>> {
    let mut out = Vec::new();
    for (arm, file, start) in ARMS {
        let path = root.join(file);
        let urdf = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let limits: Vec<f64> = match start.len() {
            7 => holder_model::load_str::<7>(&urdf, &LoadOptions::default())?
                .chain
                .joints
                .iter()
                .map(|j| j.velocity)
                .collect(),
            _ => holder_model::load_str::<6>(&urdf, &LoadOptions::default())?
                .chain
                .joints
                .iter()
                .map(|j| j.velocity)
                .collect(),
        };
        for (direction, force) in PUSHES {
            let mut session = Session::new(&urdf, 8000);
            session.config = Loaded::defaults();
            session.start = start.to_vec();
            session.push = (500, 7500, force);
            let name = format!(
                "arm-{}-{}",
                start.len(),
                direction.replace('+', "p").replace('-', "m")
            );
            let log = write_session(dir, &name, &session)
                .with_context(|| format!("{arm}, push {direction}"))?;
            out.push(measure(arm, direction, &log, &limits)?);
        }
    }
    Ok(out)
}

/// The report's section on the two arms.
pub fn render(runs: &[ArmRun]) -> String {
    let mut s = String::from(
        "\n### A 7-joint arm alongside the RA605\n\n\
         The same command-level law on both arms, each from its scope-down pose \
         (models/README.md), pushed by 2 N at the tool origin for 7 s in four directions; the \
         robot is holder-replay's synthetic ideal position servo (the simulator models 6-joint \
         arms only). The pivot cone is 60 degrees.\n\n\
         | arm | push | largest pivot (deg) | max RCM (mm) | peak joint speed (of its limit) | fault |\n\
         |---|---|---|---|---|---|\n",
    );
    for r in runs {
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} | {:.3} | {:.0} % | {} |",
            r.arm,
            r.direction,
            r.max_pivot_deg,
            r.max_rcm_mm,
            100.0 * r.peak_joint_speed,
            r.fault
                .as_ref()
                .map_or("no".to_string(), |(t, why)| format!(
                    "**{why}** at {t:.2} s"
                ))
        );
    }
    let mut least = Vec::new();
    for arm in ARMS.map(|a| a.0) {
        let mine: Vec<&ArmRun> = runs.iter().filter(|r| r.arm == arm).collect();
        let faults = mine.iter().filter(|r| r.fault.is_some()).count();
        let l = mine
            .iter()
            .map(|r| r.max_pivot_deg)
            .fold(f64::INFINITY, f64::min);
        least.push(l);
        let _ = writeln!(
            s,
            "\n{arm}: {faults} of {} pushes end in a fault; the least pivot reached in any \
             direction is {l:.1} degrees.",
            mine.len()
        );
    }
    if let [six, seven] = least[..] {
        let _ = writeln!(
            s,
            "\n{}The law gives the seventh joint's self-motion no objective (the command level's \
             differential IK takes the least-norm step; the servo level only damps the \
             self-motion), so the extra degree of freedom does not by itself keep the arm off \
             its joint limits: what it buys depends on the pose, and a null-space objective \
             (joint-limit distance, manipulability) is what would make it pay.",
            if seven > six {
                format!(
                    "Here the 7-joint arm pivots further before its first limit ({seven:.1} \
                     against {six:.1} degrees in its worst direction). "
                )
            } else {
                format!(
                    "Here the 7-joint arm does not pivot further before its first limit \
                     ({seven:.1} against {six:.1} degrees in its worst direction). "
                )
            }
        );
    }
    s
}
