//! A synthetic session through the real controller, logged exactly as the daemon logs it.
//!
//! The robot is an ideal position servo: each joint reaches the commanded position by the next
//! cycle (velocity = step / period); a hold keeps it still. The load cell reads the payload's
//! modelled weight plus a constant bias, plus the surgeon's hand: a force in world axes applied
//! at the tool origin, ramped up and down smoothly, plus a small deterministic noise. The
//! operator tares, registers the RCM and enables co-working with a deadman heartbeat every
//! cycle. Every cycle's records go to holder-log's `Logger` on the daemon's topics with the
//! daemon's file header (URDF, effective configuration, `holder.run`, start snapshot), so these
//! logs replay like daemon logs.
//!
//! The loop-timing fields of `/controller/state` are a fixed synthetic pattern (there is no
//! real loop to time). Used by the tests and benchmarks of replay; whole-system logs come from
//! `holder up`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use holder_log::{Compression, CycleRecords, Logger, LoggerConfig, LoggerHandle, SnapshotRecord};
use holderd::config::Loaded;
use holderd::controller::{Action, CommandMode, CycleInput, Level, WrenchIn};
use holderd::records;
use nalgebra::{SVector, Vector3};
use rcm_core::kinematics::forward;
use rcm_core::laws::Params;
use rcm_core::wrench::{Wrench, payload_wrench};

use crate::error::ReplayError;
use crate::source::START_SNAPSHOT;

/// The session's script.
#[derive(Clone, Debug)]
pub struct Session {
    /// The configuration (`Loaded::defaults()` with overrides, for instance).
    pub config: Loaded,
    /// The robot model's URDF text (a 6- or 7-joint arm).
    pub urdf: String,
    /// Control cycles to run (one per robot tick, at the configured rate).
    pub cycles: u64,
    /// Start joint positions, rad, one per joint of the model.
    pub start: Vec<f64>,
    /// The sensor's constant bias (force N, moment N m), sensor frame.
    pub bias: [f64; 6],
    /// Tick of the tare request.
    pub tare_at: u64,
    /// Tick of the RCM registration.
    pub register_at: u64,
    /// Tick of the enable request.
    pub enable_at: u64,
    /// The hand's push: first and last tick, and the peak force in world axes at the tool
    /// origin, N. The force ramps up and down with a raised cosine over the first and last
    /// quarter of the push.
    pub push: (u64, u64, [f64; 3]),
    /// Amplitude of the deterministic sensor noise, N (moments get a hundredth of it, N m).
    pub noise: f64,
    /// Chunk size of the log, bytes (the daemon uses holder-log's default, 1 MiB).
    pub chunk_bytes: u64,
    /// Chunk compression.
    pub compression: Compression,
}

/// The RA605-710's start pose with the scope pointing straight down, rad (see
/// `models/README.md`): every joint inside its limits, the wrist and elbow far from their
/// singularities (the length-scaled condition of the tool's Jacobian is about 4.5).
pub const RA605_SCOPE_DOWN: [f64; 6] = [
    0.0,
    -0.2,
    -0.3,
    0.0,
    -core::f64::consts::FRAC_PI_2 + 0.5,
    0.0,
];

impl Session {
    /// A short co-working session on `urdf` from [`RA605_SCOPE_DOWN`] with the default
    /// configuration: tare at tick 110
    /// (after the 100 still cycles a tare averages), register at 120, enable at 140, a 1 N push
    /// along world x from tick 200 to `cycles - 200`.
    pub fn new(urdf: &str, cycles: u64) -> Session {
        Session {
            config: Loaded::defaults(),
            urdf: urdf.to_string(),
            cycles,
            start: RA605_SCOPE_DOWN.to_vec(),
            bias: [0.4, -0.3, 0.2, 0.01, -0.02, 0.005],
            tare_at: 110,
            register_at: 120,
            enable_at: 140,
            push: (200, cycles.saturating_sub(200), [1.0, 0.0, 0.0]),
            noise: 0.02,
            chunk_bytes: 64 * 1024,
            compression: Compression::Zstd,
        }
    }

    /// The hand force at `tick`, world axes, N.
    pub fn hand_force(&self, tick: u64) -> Vector3<f64> {
        let (a, b, f) = self.push;
        if tick < a || tick > b || b <= a {
            return Vector3::zeros();
        }
        let len = (b - a) as f64;
        let s = (tick - a) as f64 / len;
        let ramp = |x: f64| 0.5 - 0.5 * (std::f64::consts::PI * x.clamp(0.0, 1.0)).cos();
        let k = if s < 0.25 {
            ramp(s / 0.25)
        } else if s > 0.75 {
            ramp((1.0 - s) / 0.25)
        } else {
            1.0
        };
        Vector3::from(f) * k
    }
}

/// A small deterministic noise source (xorshift), so that sessions repeat bit for bit.
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// Runs `session` and writes its log as `dir/name.mcap`; returns the file's path.
pub fn write_session(dir: &Path, name: &str, session: &Session) -> Result<PathBuf, ReplayError> {
    let c = &session.config.config;
    let opts = holder_model::LoadOptions {
        base_link: c.robot.base_link.clone(),
        tool_frame: c.robot.tool_frame.clone(),
        view_angle: c.robot.view_angle_deg.map(f64::to_radians),
        ..holder_model::LoadOptions::default()
    };
    let model_error = |message: String| ReplayError::Model {
        origin: "synthetic session".into(),
        message,
    };
    let n =
        holder_model::joint_count(&session.urdf, &opts).map_err(|e| model_error(e.to_string()))?;
    if session.start.len() != n {
        return Err(model_error(format!(
            "the start pose has {} joints, the model {n}",
            session.start.len()
        )));
    }
    match n {
        6 => run::<6>(dir, name, session, &opts),
        7 => run::<7>(dir, name, session, &opts),
        _ => Err(model_error(format!(
            "{n} moving joints; sessions run 6- and 7-joint arms"
        ))),
    }
}

/// The logger of the session's file `dir/name.mcap`, started with the daemon's own header and
/// the marker snapshot replay starts a synthetic log from.
fn start_logger<const N: usize>(
    dir: &Path,
    name: &str,
    session: &Session,
    model: &holder_model::Model<N>,
) -> Result<(Logger, LoggerHandle), ReplayError> {
    let mut lc = LoggerConfig::new(dir, name);
    lc.compression = session.compression;
    lc.chunk_max_bytes = session.chunk_bytes;
    lc.chunk_max_duration = Duration::from_secs(1);
    lc.queue_capacity = 1 << 13;
    let snapshot = SnapshotRecord::new(0, 0, START_SNAPSHOT)
        .ok_or_else(|| ReplayError::Option("the start snapshot does not fit a record".into()))?;
    let header = holderd::daemon::log_header(&session.config, &session.urdf, model, snapshot);
    Ok(Logger::start(lc, header)?)
}

/// The load cell's reading at `tick` with the arm at `q` (rad), sensor frame, N and N m: the
/// payload's weight, the surgeon's hand at the tool origin, the bias, and the noise.
fn load_cell<const N: usize>(
    params: &Params<N>,
    session: &Session,
    q: &SVector<f64, N>,
    tick: u64,
    noise: &mut Noise,
) -> Wrench {
    let fk = forward(&params.chain, q);
    let sensor = fk.frame(&params.tool.sensor);
    let tool = fk.frame(&params.tool.tool);
    let weight = payload_wrench(
        &params.tool.payload,
        &sensor.rotation,
        &params.chain.gravity,
    );
    let f_world = session.hand_force(tick);
    let f_s = sensor.rotation.inverse_transform_vector(&f_world);
    let arm = sensor
        .rotation
        .inverse_transform_vector(&(tool.translation.vector - sensor.translation.vector));
    let hand = Wrench::new(f_s, arm.cross(&f_s));
    let b = session.bias;
    let mut reading = weight
        + hand
        + Wrench::new(
            Vector3::new(b[0], b[1], b[2]),
            Vector3::new(b[3], b[4], b[5]),
        );
    for i in 0..3 {
        reading.force[i] += session.noise * noise.next();
        reading.torque[i] += 0.01 * session.noise * noise.next();
    }
    reading
}

/// The operator's requests at `tick`: the deadman every cycle, and the tare, the
/// registration and the enable at their ticks, with the request's sequence number.
fn operator(session: &Session, tick: u64) -> (u32, u64) {
    let mut requests = Action::Deadman.bit();
    let mut request_seq = 0;
    for (at, action) in [
        (session.tare_at, Action::Tare),
        (session.register_at, Action::Register),
        (session.enable_at, Action::Enable),
    ] {
        if tick == at {
            requests |= action.bit();
            request_seq = tick;
        }
    }
    (requests, request_seq)
}

/// The ideal robot: the arm at `q` (rad) moving at `qd` (rad/s), whose load cell reads
/// `reading`; its cycle's input to the controller at `tick` (time `t`, ns).
fn cycle_input<const N: usize>(
    session: &Session,
    tick: u64,
    t: u64,
    q: SVector<f64, N>,
    qd: SVector<f64, N>,
    reading: &Wrench,
) -> CycleInput<N> {
    let (requests, request_seq) = operator(session, tick);
    CycleInput::<N> {
        tick,
        robot_time_ns: t,
        q,
        qd,
        tau: SVector::zeros(),
        joint_flags: holder_msgs::joint_state_flags::SIMULATED,
        wrench: WrenchIn {
            seq: tick,
            stamp_ns: t,
            force: reading.force.into(),
            torque: reading.torque.into(),
            flags: 0,
        },
        requests,
        request_seq,
        request_arg: [0.0; 4],
        raised: 0,
    }
}

/// Pushes a cycle's records to the log, first waiting while more than 32768 records wait to be
/// written (droppable records would be lost from a full hand-off queue); `pushed` counts the
/// records pushed so far.
fn log_cycle(log: &LoggerHandle, cycle: CycleRecords, pushed: &mut u64) -> Result<(), ReplayError> {
    while pushed.saturating_sub(log.health().written + log.health().dropped) > 32_768 {
        std::thread::sleep(Duration::from_micros(200));
    }
    log.push_cycle(cycle)
        .map_err(|e| ReplayError::Option(format!("log push: {e}")))?;
    *pushed += cycle.len() as u64;
    Ok(())
}

/// Runs the session on an `N`-joint arm: each cycle the load cell reads, the controller steps,
/// the cycle is logged, and the ideal position servo follows the command.
fn run<const N: usize>(
    dir: &Path,
    name: &str,
    session: &Session,
    opts: &holder_model::LoadOptions,
) -> Result<PathBuf, ReplayError> {
    let loaded = &session.config;
    let c = &loaded.config;
    let (model, mut controller) = holderd::daemon::build::<N>(loaded, &session.urdf, opts)
        .map_err(|e| ReplayError::Model {
            origin: "synthetic session".into(),
            message: format!("{e:#}"),
        })?;
    let level = controller.settings().level;
    let period_ns = (1e9 / c.robot.rate_hz).round() as u64;
    let dt = period_ns as f64 * 1e-9;
    let (logger, log) = start_logger(dir, name, session, &model)?;

    let params = *controller.params();
    let mut q = SVector::<f64, N>::from_column_slice(&session.start);
    let mut qd = SVector::<f64, N>::zeros();
    let mut noise = Noise(0x9e37_79b9_7f4a_7c15);
    let mut pushed = 0u64;
    for tick in 1..=session.cycles {
        let t = tick * period_ns;
        let reading = load_cell(&params, session, &q, tick, &mut noise);
        let input = cycle_input(session, tick, t, q, qd, &reading);
        let out = controller.step(&input);
        let cycle = records::cycle_records(
            &input,
            &out,
            t,
            if level == Level::Servo { 1 } else { 0 },
            [20_000 + tick % 7 * 1000, 60_000 + tick % 13 * 2000, 30_000],
            0,
            0,
        );
        log_cycle(&log, cycle, &mut pushed)?;
        // The ideal position servo.
        match out.mode {
            CommandMode::Position => {
                qd = (out.values - q) / dt;
                q = out.values;
            }
            _ => qd = SVector::zeros(),
        }
    }
    drop(log);
    let summary = logger.finish()?;
    summary
        .files
        .first()
        .cloned()
        .ok_or_else(|| ReplayError::Option("the logger wrote no file".into()))
}
