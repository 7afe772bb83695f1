//! `holder play`: the logged robot and sensor samples published onto the iceoryx2 services at
//! recorded pace, as a rosbag play would, so a running holderd (or any consumer) sees recorded
//! data.
//!
//! The samples come from `/controller/input`, which holds exactly what the daemon consumed each
//! cycle: the joint state (tick, robot time, positions, velocities, torques, flags) and the
//! wrench sample paired with it (sequence, stamp, force, moment, flags). A wrench sample is
//! published when its sequence changes, before the joint state of the same cycle, so a daemon
//! pairs them as it did. Looping shifts ticks, times and wrench sequences by one span per loop,
//! so a consumer sees a session that goes on rather than time running backwards.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use holder_log::msg::topic;
use holder_log::{LogReader, Record};
use holder_msgs::{Ipc, IpcConfig, JointCommandMode, JointState, MAX_JOINTS, WrenchSample};

use crate::error::ReplayError;

/// How to play a log.
#[derive(Clone, Debug)]
pub struct PlayOptions {
    /// Speed relative to the recording (1 = recorded pace, 2 = twice as fast); > 0.
    pub rate: f64,
    /// Start again from the beginning at the end (until stopped).
    pub looping: bool,
    /// Skip the samples before this log time, s from the first input.
    pub start_s: Option<f64>,
    /// Stop at this log time, s from the first input.
    pub end_s: Option<f64>,
    /// The service-name prefix of the holder system to feed.
    pub prefix: String,
    /// An isolated iceoryx2 root (as holderd's `[ipc] root`); `None`: the system-wide one.
    pub iceoryx_root: Option<PathBuf>,
}

impl Default for PlayOptions {
    fn default() -> Self {
        PlayOptions {
            rate: 1.0,
            looping: false,
            start_s: None,
            end_s: None,
            prefix: "holder".into(),
            iceoryx_root: None,
        }
    }
}

/// What a playback published.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PlayReport {
    /// Joint states published.
    pub joint_states: u64,
    /// Wrench samples published.
    pub wrench_samples: u64,
    /// Passes through the selected span.
    pub passes: u64,
    /// Log time of one pass, s.
    pub span_s: f64,
    /// Wall time, s.
    pub elapsed_s: f64,
}

/// One cycle's samples.
struct Cycle {
    time_ns: u64,
    joint: JointState,
    wrench: WrenchSample,
    wrench_seq: u64,
}

fn cycles(path: &Path, options: &PlayOptions) -> Result<Vec<Cycle>, ReplayError> {
    let reader = LogReader::open(path)?;
    reader.verify_schemas()?;
    let mut out = Vec::new();
    let mut messages: Vec<_> = reader.messages_on(topic::CONTROLLER_INPUT).collect();
    messages.sort_by_key(|m| m.sequence);
    for m in messages {
        let decoded = holder_log::codec::decode_topic(m.topic, m.data)?;
        let Some(Record::ControllerInput(r)) = holder_log::codec::to_record(&decoded, &[]) else {
            continue;
        };
        let n = usize::from(r.position.count).min(MAX_JOINTS);
        let mut joint = JointState::new(n as u32, JointCommandMode::Position);
        joint.tick = r.tick;
        joint.sim_time_ns = r.joint_state_stamp_ns;
        joint.position[..n].copy_from_slice(&r.position.as_slice()[..n]);
        let nv = r.velocity.as_slice().len().min(n);
        joint.velocity[..nv].copy_from_slice(&r.velocity.as_slice()[..nv]);
        let nt = r.effort.as_slice().len().min(n);
        joint.torque[..nt].copy_from_slice(&r.effort.as_slice()[..nt]);
        joint.flags = r.joint_flags;
        let mut wrench = WrenchSample::new(r.force, r.torque);
        wrench.rdt_sequence = r.wrench_sequence as u32;
        wrench.ft_sequence = r.wrench_sequence as u32;
        wrench.flags = r.wrench_flags;
        out.push(Cycle {
            time_ns: m.log_time,
            joint,
            wrench,
            wrench_seq: r.wrench_sequence,
        });
    }
    if out.is_empty() {
        return Err(ReplayError::Missing {
            path: path.to_path_buf(),
            what: format!("topic {}", topic::CONTROLLER_INPUT),
        });
    }
    let t0 = out[0].time_ns;
    let from = options.start_s.map_or(0, |s| (s * 1e9) as u64);
    let to = options.end_s.map_or(u64::MAX, |s| (s * 1e9) as u64);
    out.retain(|c| {
        let t = c.time_ns - t0;
        t >= from && t <= to
    });
    if out.is_empty() {
        return Err(ReplayError::Option(format!(
            "{}: no samples between the start and end times",
            path.display()
        )));
    }
    Ok(out)
}

/// Plays `path` once (or until `stop` with `looping`); see the module doc.
pub fn play(path: &Path, options: &PlayOptions) -> Result<PlayReport, ReplayError> {
    play_until(path, options, &AtomicBool::new(false))
}

/// Plays `path` until the end (or, looping, until `stop` is set).
pub fn play_until(
    path: &Path,
    options: &PlayOptions,
    stop: &AtomicBool,
) -> Result<PlayReport, ReplayError> {
    if !(options.rate.is_finite() && options.rate > 0.0) {
        return Err(ReplayError::Option(format!(
            "--rate must be a positive number, got {}",
            options.rate
        )));
    }
    if let (Some(a), Some(b)) = (options.start_s, options.end_s)
        && !(a <= b)
    {
        return Err(ReplayError::Option(format!(
            "--start ({a} s) must not be after --end ({b} s)"
        )));
    }
    let cycles = cycles(path, options)?;
    let ipc_config = match &options.iceoryx_root {
        Some(root) => IpcConfig::isolated(root.clone(), &options.prefix, "holder-play"),
        None => IpcConfig::new(&options.prefix, "holder-play"),
    };
    holder_msgs::quiet_ipc_logging();
    let ipc = Ipc::open(ipc_config).map_err(|e| ReplayError::Ipc(e.to_string()))?;
    let names = ipc.names().clone();
    let mut joints = ipc
        .publisher::<JointState>(&names.joint_state())
        .map_err(|e| ReplayError::Ipc(e.to_string()))?;
    let mut wrenches = ipc
        .publisher::<WrenchSample>(&names.wrench())
        .map_err(|e| ReplayError::Ipc(e.to_string()))?;

    let first = &cycles[0];
    let last = &cycles[cycles.len() - 1];
    // One pass, plus one nominal cycle so the next pass does not repeat a time.
    let step_ns = if cycles.len() > 1 {
        (last.time_ns - first.time_ns) / (cycles.len() as u64 - 1)
    } else {
        1_000_000
    };
    let span_ns = last.time_ns - first.time_ns + step_ns;
    let tick_span = last.joint.tick - first.joint.tick + 1;
    let seq_span = last.wrench_seq.saturating_sub(first.wrench_seq) + 1;
    let mut report = PlayReport {
        span_s: span_ns as f64 * 1e-9,
        ..PlayReport::default()
    };
    let started = Instant::now();
    let mut last_seq = None;
    'passes: for pass in 0u64.. {
        for c in &cycles {
            if stop.load(Ordering::Relaxed) {
                break 'passes;
            }
            let offset = pass * span_ns + (c.time_ns - first.time_ns);
            let due = Duration::from_secs_f64(offset as f64 * 1e-9 / options.rate);
            let now = started.elapsed();
            if due > now {
                std::thread::sleep(due - now);
            }
            let seq = c.wrench_seq + pass * seq_span;
            if last_seq != Some(seq) {
                let mut w = c.wrench;
                w.rdt_sequence = seq as u32;
                w.ft_sequence = seq as u32;
                wrenches
                    .send(&w)
                    .map_err(|e| ReplayError::Ipc(e.to_string()))?;
                report.wrench_samples += 1;
                last_seq = Some(seq);
            }
            let mut j = c.joint;
            j.tick += pass * tick_span;
            j.sim_time_ns += pass * span_ns;
            joints
                .send(&j)
                .map_err(|e| ReplayError::Ipc(e.to_string()))?;
            report.joint_states += 1;
        }
        report.passes += 1;
        if !options.looping {
            break;
        }
    }
    report.elapsed_s = started.elapsed().as_secs_f64();
    Ok(report)
}
