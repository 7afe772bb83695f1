//! Per-run metrics of a whole-system log: how well the RCM was held, how the holder answered the
//! hand, how it settled and whether it drifted, judged by the simulator's ground truth
//! (`/sim/truth`: the hand's wrench, the body wall's force, the true tool pose, the true port),
//! with the controller's own estimates (its RCM error, its port force) beside them and their
//! errors against the truth as figures of their own.
//!
//! The true RCM error is the distance of the port's true rest point from the true shaft line:
//! what the patient's wall feels, whatever the controller believes. It is taken while the
//! controller holds an RCM (holding or co-working).
//!
//! [`RunLog::read`] gathers the series once; [`RunMetrics::of`] computes every figure, and each
//! figure also has its own public function so other commands can take only what they need:
//! [`touch_window`], [`settling`], [`band_energy`], [`peak_speed`], [`fit_mass_damper`] (the time
//! constant M/B), [`steady_response`] (the speed under a constant push against F/B), [`drift`].
//!
//! Units: SI in the data (m, s, N, N m, rad); the [`RunMetrics`] fields name their unit (mm,
//! mm/N, um, us) because those are the sizes a person compares.

use std::path::{Path, PathBuf};

use holder_log::{LogReader, Record, WrenchFrame};
use holderd::config::Loaded;
use holderd::controller::{Fault, State};
use nalgebra::{Matrix2, Quaternion, UnitQuaternion, Vector2, Vector3};
use rcm_core::mass_damper::Deadband;
use serde::Serialize;

use holder_replay::ReplayError;

/// One cycle of the simulator's ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthSample {
    /// Simulated time, s.
    pub t: f64,
    /// The hand's force on the tool, world axes, N.
    pub hand_force: Vector3<f64>,
    /// The hand's moment about the tool origin, world axes, N m.
    pub hand_moment: Vector3<f64>,
    /// The body wall's force on the shaft, world axes, N.
    pub wall_force: Vector3<f64>,
    /// The tool origin, world, m.
    pub tool: Vector3<f64>,
    /// The tool orientation (z along the shaft into the patient).
    pub rotation: UnitQuaternion<f64>,
    /// The port's true rest point, world, m.
    pub port: Vector3<f64>,
}

impl TruthSample {
    /// The true RCM error: the port's distance from the shaft line, m.
    pub fn rcm_error(&self) -> f64 {
        let z = self.rotation * Vector3::z();
        let d = self.port - self.tool;
        (d - z * z.dot(&d)).norm()
    }

    /// The body wall's force across the shaft, N.
    pub fn lateral_wall_force(&self) -> f64 {
        let z = self.rotation * Vector3::z();
        (self.wall_force - z * z.dot(&self.wall_force)).norm()
    }

    /// The hand's moment about the port, world axes, N m.
    pub fn hand_moment_about_port(&self) -> Vector3<f64> {
        self.hand_moment + (self.tool - self.port).cross(&self.hand_force)
    }
}

/// One cycle of the controller's logged state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateSample {
    /// Log time, s.
    pub t: f64,
    /// The controller state's code (`holderd::controller::State::code`).
    pub state: u32,
    /// RCM error |e|, m.
    pub rcm_error: f64,
    /// The controller's estimated trocar force, N.
    pub trocar_force: f64,
    /// Insertion depth of the tip past the trocar, m.
    pub depth: f64,
    /// Compute time of the step, ns.
    pub compute_ns: u64,
    /// The speed of the controller's small-mass model (the linear part of its admittance
    /// velocity), m/s.
    pub admittance_speed: f64,
}

/// The series of one whole-system run, read from its log.
#[derive(Clone, Debug)]
pub struct RunLog {
    /// The log file.
    pub path: PathBuf,
    /// The configuration the daemon ran with.
    pub loaded: Loaded,
    /// Tool origin to scope tip along the shaft, m (from the log's robot model).
    pub tip_offset: f64,
    /// Ground truth, in time order.
    pub truth: Vec<TruthSample>,
    /// Controller state, in time order.
    pub states: Vec<StateSample>,
    /// The external wrench the controller measured (world axes, moments about the trocar once
    /// registered): time (s), force (N), moment (N m).
    pub sensed: Vec<(f64, Vector3<f64>, Vector3<f64>)>,
    /// Each entry into the fault state: time (s) and the controller's reason.
    pub faults: Vec<(f64, String)>,
}

fn quat(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]))
}

impl RunLog {
    /// Reads the series from the log at `path`. Refuses a log without ground truth or
    /// controller state, or without a configuration or robot model, naming what is missing.
    pub fn read(path: &Path) -> Result<RunLog, ReplayError> {
        let run = RunLog::read_any(path)?;
        let missing = |what: &str| ReplayError::Missing {
            path: path.to_path_buf(),
            what: what.to_string(),
        };
        if run.truth.len() < 10 {
            return Err(missing("the simulator's ground truth (/sim/truth)"));
        }
        if run.states.is_empty() {
            return Err(missing("the controller state (/controller/state)"));
        }
        Ok(run)
    }

    /// Reads the series from the log at `path` as [`RunLog::read`] does, but takes a log
    /// without the simulator's ground truth or the controller's state too (a real robot's
    /// recording): those series are then empty, and the figures judged by the truth are zero
    /// or `None`. Refuses a log without a configuration or robot model, naming what is missing.
    pub fn read_any(path: &Path) -> Result<RunLog, ReplayError> {
        let reader = LogReader::open(path)?;
        let missing = |what: &str| ReplayError::Missing {
            path: path.to_path_buf(),
            what: what.to_string(),
        };
        let config = reader
            .config_toml()
            .ok_or_else(|| missing("the configuration metadata"))?;
        let loaded = Loaded::from_str(config, path).map_err(|e| ReplayError::Config {
            origin: path.display().to_string(),
            message: e.to_string(),
        })?;
        let urdf = reader
            .urdf()?
            .ok_or_else(|| missing("the robot model (/robot_description)"))?;
        let opts = holder_model::LoadOptions {
            base_link: loaded.config.robot.base_link.clone(),
            tool_frame: loaded.config.robot.tool_frame.clone(),
            ..holder_model::LoadOptions::default()
        };
        let model_err = |e: holder_model::ModelError| ReplayError::Model {
            origin: path.display().to_string(),
            message: e.to_string(),
        };
        let tip_offset = match holder_model::joint_count(&urdf, &opts).map_err(model_err)? {
            7 => {
                holder_model::load_str::<7>(&urdf, &opts)
                    .map_err(model_err)?
                    .tool
                    .tip_offset
            }
            _ => {
                holder_model::load_str::<6>(&urdf, &opts)
                    .map_err(model_err)?
                    .tool
                    .tip_offset
            }
        };
        let mut run = RunLog {
            path: path.to_path_buf(),
            loaded,
            tip_offset,
            truth: Vec::new(),
            states: Vec::new(),
            sensed: Vec::new(),
            faults: Vec::new(),
        };
        let fault = State::Fault.code();
        for item in reader.records() {
            let (_, record) = item?;
            match record {
                Record::SimTruth(t) => run.truth.push(TruthSample {
                    t: t.time_ns as f64 * 1e-9,
                    hand_force: Vector3::from(t.hand_force),
                    hand_moment: Vector3::from(t.hand_torque),
                    wall_force: Vector3::from(t.body_wall_force),
                    tool: Vector3::from(t.tool_position),
                    rotation: quat(t.tool_orientation),
                    port: Vector3::from(t.port_position),
                }),
                Record::ControllerState(s) => {
                    let before = run.states.last().map(|p| p.state);
                    if u32::from(s.mode) == fault && before.is_some_and(|b| b != fault) {
                        run.faults
                            .push((s.time_ns as f64 * 1e-9, s.fault_text.as_str().to_string()));
                    }
                    run.states.push(StateSample {
                        t: s.time_ns as f64 * 1e-9,
                        state: u32::from(s.mode),
                        rcm_error: s.rcm_error,
                        trocar_force: s.trocar_force,
                        depth: s.insertion_depth,
                        compute_ns: s.compute_time_ns,
                        admittance_speed: Vector3::from_column_slice(&s.admittance_velocity[..3])
                            .norm(),
                    })
                }
                Record::Wrench(w) if w.frame == WrenchFrame::World => run.sensed.push((
                    w.time_ns as f64 * 1e-9,
                    Vector3::from(w.force),
                    Vector3::from(w.torque),
                )),
                _ => {}
            }
        }
        run.truth.sort_by(|a, b| a.t.total_cmp(&b.t));
        run.states.sort_by(|a, b| a.t.total_cmp(&b.t));
        run.sensed.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(run)
    }

    /// The scope tip of truth sample `s`, world, m.
    pub fn tip(&self, s: &TruthSample) -> Vector3<f64> {
        s.tool + s.rotation * Vector3::z() * self.tip_offset
    }

    /// The time the controller first entered co-working, s.
    pub fn co_working_start(&self) -> Option<f64> {
        self.states
            .iter()
            .find(|s| s.state == State::CoWorking.code())
            .map(|s| s.t)
    }

    /// The registered trocar point as the controller took it: on the shaft, the logged
    /// insertion depth before the tip, at the first cycle holding an RCM.
    pub fn trocar(&self) -> Option<Vector3<f64>> {
        let first = self
            .states
            .iter()
            .find(|s| s.state == State::Holding.code() || s.state == State::CoWorking.code())?;
        let s = self.truth_at(first.t)?;
        Some(self.tip(s) - s.rotation * Vector3::z() * first.depth)
    }

    /// The truth sample at or just after `t`.
    pub fn truth_at(&self, t: f64) -> Option<&TruthSample> {
        let i = self.truth.partition_point(|s| s.t < t);
        self.truth.get(i).or(self.truth.last())
    }

    /// The cycles where the controller held an RCM, each with the truth of its tick.
    pub fn held(&self) -> impl Iterator<Item = (&StateSample, &TruthSample)> {
        self.states
            .iter()
            .filter(|s| s.state == State::Holding.code() || s.state == State::CoWorking.code())
            .filter_map(|s| Some((s, self.truth_at(s.t)?)))
    }
}

/// The hand's contact window: the first and the last time its force exceeds 0.1 N or its moment
/// 0.01 N m, s. `None` when the hand never touched the holder.
pub fn touch_window(run: &RunLog) -> Option<(f64, f64)> {
    let touching = |s: &&TruthSample| s.hand_force.norm() > 0.1 || s.hand_moment.norm() > 0.01;
    let first = run.truth.iter().find(touching)?;
    let last = run.truth.iter().rev().find(touching)?;
    Some((first.t, last.t))
}

/// When the hand lets go, s: the last time its force is above 10 % of its peak force, or its
/// moment above 10 % of its peak moment (a smooth release has no sharp instant; below a tenth
/// the small-mass model's deadband takes most of what is left). `None` without a touch.
pub fn release_time(run: &RunLog) -> Option<f64> {
    touch_window(run)?;
    let peak_f = run
        .truth
        .iter()
        .map(|s| s.hand_force.norm())
        .fold(0.0, f64::max);
    let peak_m = run
        .truth
        .iter()
        .map(|s| s.hand_moment.norm())
        .fold(0.0, f64::max);
    run.truth
        .iter()
        .rev()
        .find(|s| {
            (peak_f > 0.1 && s.hand_force.norm() > 0.1 * peak_f)
                || (peak_m > 0.01 && s.hand_moment.norm() > 0.1 * peak_m)
        })
        .map(|s| s.t)
}

/// The time constant of the holder's coast after the hand lets go ([`release_time`]), s: of
/// the controller's small-mass model, the decay of its admittance speed
/// ([`decay_time_constant`]). Unlike the pivot's fitted M/B ([`fit_mass_damper`], whose drive
/// is the hand's true moment, which also moves the physical payload), it is the virtual
/// mass-damper's own. `None` without a touch or a clean decay.
pub fn release_time_constant(run: &RunLog) -> Option<f64> {
    let release = release_time(run)?;
    let speed: Vec<(f64, f64)> = run
        .states
        .iter()
        .map(|s| (s.t, s.admittance_speed))
        .collect();
    decay_time_constant(&speed, release)
}

/// The time constant of an exponential decay of `speed` (t s, m/s) after `release` (s): a
/// least-squares line through `ln(speed)` from where the speed has fallen to 80 % of its value
/// at the release to where it reaches 5 % (the part where the holder coasts under its own
/// virtual mass and damping, the hand's edge and the noise floor left out).
pub fn decay_time_constant(speed: &[(f64, f64)], release: f64) -> Option<f64> {
    let after: Vec<(f64, f64)> = speed.iter().copied().filter(|s| s.0 >= release).collect();
    let v0 = after.first()?.1;
    if !(v0 > 1e-6) {
        return None;
    }
    let window: Vec<(f64, f64)> = after
        .iter()
        .copied()
        .skip_while(|s| s.1 > 0.8 * v0)
        .take_while(|s| s.1 > 0.05 * v0)
        .collect();
    if window.len() < 5 {
        return None;
    }
    let n = window.len() as f64;
    let (mut st, mut sy, mut stt, mut sty) = (0.0, 0.0, 0.0, 0.0);
    for &(t, v) in &window {
        let y = v.ln();
        st += t;
        sy += y;
        stt += t * t;
        sty += t * y;
    }
    let slope = (n * sty - st * sy) / (n * stt - st * st);
    (slope < 0.0).then(|| -1.0 / slope)
}

/// Settling after the hand lets go ([`release_time`]), on the scope tip's position: the time from the release until
/// the tip stays within a band around where it comes to rest (2 % of its travel, at least
/// 0.1 mm), s, and the overshoot past the rest point along the travel, percent of the travel.
/// `None` without a touch, when the tip travelled less than 1 mm (nothing to settle), or when
/// it is still moving at the end of the run (it moved by more than the band over the last
/// half second: where it comes to rest is not in the log).
pub fn settling(run: &RunLog) -> Option<(f64, f64)> {
    let (touch, _) = touch_window(run)?;
    let release = release_time(run)?;
    let start = run.tip(run.truth_at(touch)?);
    let end = run.tip(run.truth.last()?);
    let travel = end - start;
    if travel.norm() < 1e-3 {
        return None;
    }
    let band = (0.02 * travel.norm()).max(1e-4);
    let last = run.truth.last()?.t;
    let late = run.truth_at(last - 0.5)?;
    if (run.tip(late) - end).norm() > band {
        return None;
    }
    let dir = travel.normalize();
    let mut settled_at = release;
    let mut overshoot = 0.0f64;
    for s in run.truth.iter().filter(|s| s.t >= release) {
        let off = run.tip(s) - end;
        if off.norm() > band {
            settled_at = s.t;
        }
        overshoot = overshoot.max(off.dot(&dir));
    }
    Some((settled_at - release, 100.0 * overshoot / travel.norm()))
}

/// Energy of `signal` above `cutoff_hz`: the signal minus its zero-phase first-order low-pass
/// (run forward and backward), squared and integrated over time, in the signal's unit squared
/// times s. `dt` is the sample period, s. Zero for fewer than three samples.
pub fn band_energy(signal: &[f64], dt: f64, cutoff_hz: f64) -> f64 {
    if signal.len() < 3 || dt <= 0.0 || cutoff_hz <= 0.0 {
        return 0.0;
    }
    let a = 1.0 - (-std::f64::consts::TAU * cutoff_hz * dt).exp();
    let mut low = signal.to_vec();
    for pass in 0..2 {
        let mut y = low[if pass == 0 { 0 } else { low.len() - 1 }];
        let idx: Vec<usize> = if pass == 0 {
            (0..low.len()).collect()
        } else {
            (0..low.len()).rev().collect()
        };
        for i in idx {
            y += a * (low[i] - y);
            low[i] = y;
        }
    }
    signal
        .iter()
        .zip(&low)
        .map(|(x, l)| (x - l) * (x - l) * dt)
        .sum()
}

/// The largest speed of a moving point, m/s: central differences over `points` (time s,
/// position m), in time order.
pub fn peak_speed(points: &[(f64, Vector3<f64>)]) -> f64 {
    points
        .windows(3)
        .filter(|w| w[2].0 > w[0].0)
        .map(|w| (w[2].1 - w[0].1).norm() / (w[2].0 - w[0].0))
        .fold(0.0, f64::max)
}

/// How far a moving point got from where it was at `from` (s): the largest distance, m, of
/// `points` (time s, position m, in time order) at or after `from` from the first of them.
/// `None` without points.
pub fn travel(points: &[(f64, Vector3<f64>)], from: f64) -> Option<f64> {
    let i = points.partition_point(|p| p.0 < from);
    let start = points.get(i).or(points.last())?.1;
    Some(
        points[i..]
            .iter()
            .map(|p| (p.1 - start).norm())
            .fold(0.0, f64::max),
    )
}

/// The largest force of the hand on the tool over the run (ground truth), N; 0 without truth.
pub fn peak_hand_force(run: &RunLog) -> f64 {
    run.truth
        .iter()
        .map(|s| s.hand_force.norm())
        .fold(0.0, f64::max)
}

/// Which of the small-mass model's two parts a fit or a steady response is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Motion {
    /// Pivoting about the trocar: the moment perpendicular to the shaft (N m) against the
    /// shaft's angular velocity (rad/s); M in kg m^2, B in N m s/rad.
    Pivot,
    /// Insertion along the shaft: the axial force (N) against the tool's speed along the shaft
    /// (m/s); M in kg, B in N s/m.
    Insertion,
}

/// A mass-damper fitted to a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MassDamperFit {
    /// Fitted mass (kg or kg m^2).
    pub mass: f64,
    /// Fitted damping (N s/m or N m s/rad).
    pub damping: f64,
}

impl MassDamperFit {
    /// The time constant M/B, s.
    pub fn time_constant(&self) -> f64 {
        self.mass / self.damping
    }
}

/// The drive of `motion` at truth sample `k`: the hand's true wrench (its moment about the true
/// port for a pivot, its force along the shaft for an insertion) after the configured
/// deadband, and the true rate of the motion.
fn drive_and_rate(run: &RunLog, motion: Motion, k: usize) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let (a, b) = (run.truth.get(k)?, run.truth.get(k + 1)?);
    let dt = b.t - a.t;
    if dt <= 0.0 {
        return None;
    }
    let adm = &run.loaded.config.admittance;
    let z = a.rotation * Vector3::z();
    let (force, moment) = (a.hand_force, a.hand_moment_about_port());
    match motion {
        Motion::Pivot => {
            let perp = moment - z * z.dot(&moment);
            let db = Deadband::new(adm.moment_deadband, adm.moment_ramp).ok()?;
            let w = (b.rotation * a.rotation.inverse()).scaled_axis() / dt;
            Some((db.apply_vec(perp), w - z * z.dot(&w)))
        }
        Motion::Insertion => {
            let db = Deadband::new(adm.force_deadband, adm.force_ramp).ok()?;
            let axial = z * z.dot(&force);
            let v = (b.tool - a.tool) / dt;
            Some((db.apply_vec(axial), z * z.dot(&v)))
        }
    }
}

/// Fits `M rate_dot + B rate = drive` to the run over the hand's contact window (from 50 ms
/// before the touch to 300 ms after the release), in its integrated form so that nothing is
/// differentiated twice: the drive's impulse equals M times the rate plus B times the
/// displacement, by linear least squares over all three axes. `None` without a touch or when
/// the fit is degenerate (no motion).
pub fn fit_mass_damper(run: &RunLog, motion: Motion) -> Option<MassDamperFit> {
    let (touch, release) = touch_window(run)?;
    let (t0, t1) = (touch - 0.05, release + 0.3);
    let mut impulse = Vector3::zeros();
    let mut displacement = Vector3::zeros();
    let mut ata = Matrix2::zeros();
    let mut atb = Vector2::zeros();
    for k in 0..run.truth.len().saturating_sub(1) {
        let s = &run.truth[k];
        if s.t < t0 || s.t > t1 {
            continue;
        }
        let dt = run.truth[k + 1].t - s.t;
        let Some((drive, rate)) = drive_and_rate(run, motion, k) else {
            continue;
        };
        impulse += drive * dt;
        displacement += rate * dt;
        for i in 0..3 {
            let row = Vector2::new(rate[i], displacement[i]);
            ata += row * row.transpose();
            atb += row * impulse[i];
        }
    }
    let x = ata.try_inverse()? * atb;
    (x[0].is_finite() && x[1] > 0.0).then_some(MassDamperFit {
        mass: x[0],
        damping: x[1],
    })
}

/// The speed under a constant push: the mean true rate over the middle of the contact window
/// (its second and third quarters, where a held push is steady) and the rate the small-mass
/// model predicts there, |drive| / B with the configured B (rad/s for a pivot, m/s for an
/// insertion). `None` without a touch.
pub fn steady_response(run: &RunLog, motion: Motion) -> Option<(f64, f64)> {
    let (touch, release) = touch_window(run)?;
    let (a, b) = (
        touch + 0.4 * (release - touch),
        touch + 0.75 * (release - touch),
    );
    let adm = &run.loaded.config.admittance;
    let damping = match motion {
        Motion::Pivot => adm.rot_damping,
        Motion::Insertion => adm.damping,
    };
    let (mut measured, mut predicted, mut n) = (0.0, 0.0, 0u32);
    for k in 0..run.truth.len() {
        let t = run.truth[k].t;
        if t < a || t > b {
            continue;
        }
        if let Some((drive, rate)) = drive_and_rate(run, motion, k) {
            measured += rate.norm();
            predicted += drive.norm() / damping;
            n += 1;
        }
    }
    (n > 0).then(|| (measured / f64::from(n), predicted / f64::from(n)))
}

/// How far the scope tip moved from the start of co-working to the end of the run, m, in a run
/// where the hand never touched the holder (hands-off). `None` after a touch (the tip was moved
/// on purpose) or without co-working.
pub fn drift(run: &RunLog) -> Option<f64> {
    if touch_window(run).is_some() {
        return None;
    }
    let start = run.truth_at(run.co_working_start()?)?;
    Some((run.tip(run.truth.last()?) - run.tip(start)).norm())
}

/// The holder's static lateral stiffness at the port, N/m, from a run whose wall's rest point
/// moves at `at` (s) and then stays: the true wall force across the shaft over the shaft's
/// true displacement at the port's first rest point, both averaged over the last half second
/// and taken from their averages over the second before `at`. `None` without both windows or
/// without a displacement.
pub fn port_stiffness(run: &RunLog, at: f64) -> Option<f64> {
    let p0 = run.truth.first()?.port;
    let end = run.truth.last()?.t;
    let offset = |s: &TruthSample| {
        let z = s.rotation * Vector3::z();
        let d = p0 - s.tool;
        d - z * z.dot(&d)
    };
    let mean = |from: f64, to: f64| -> Option<(Vector3<f64>, f64)> {
        let w: Vec<&TruthSample> = run
            .truth
            .iter()
            .filter(|s| s.t >= from && s.t < to)
            .collect();
        let n = w.len() as f64;
        (n > 0.0).then(|| {
            let d = w.iter().map(|s| offset(s)).sum::<Vector3<f64>>() / n;
            let f = w.iter().map(|s| s.lateral_wall_force()).sum::<f64>() / n;
            (d, f)
        })
    };
    let (d0, f0) = mean(at - 1.0, at)?;
    let (d1, f1) = mean(end - 0.5, end + 1.0)?;
    let moved = (d1 - d0).norm();
    (moved > 1e-7).then(|| (f1 - f0) / moved)
}

/// Every figure of one run. The RCM and port-force figures are the truth's; the `est_` ones are
/// the controller's estimates, and the `_estimate_error_` ones how far those were from the
/// truth. In a run without truth ([`RunLog::read_any`]) the truth's figures are zero or `None`
/// and the controller's stand.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RunMetrics {
    /// Control cycles logged (`/controller/state` records).
    pub cycles: u64,
    /// Largest true RCM error while an RCM was held, mm.
    pub max_rcm_mm: f64,
    /// RMS true RCM error over the same cycles, mm.
    pub rms_rcm_mm: f64,
    /// Largest RCM error the controller estimated over the same cycles, mm.
    pub est_max_rcm_mm: f64,
    /// RMS of the RCM error the controller estimated over the same cycles, mm.
    pub est_rms_rcm_mm: f64,
    /// Largest difference between the controller's RCM error and the true one, mm.
    pub rcm_estimate_error_mm: f64,
    /// Largest lateral body-wall force on the shaft (ground truth, perpendicular to it), N.
    pub max_trocar_force_n: f64,
    /// The standing lateral body-wall force: its mean over the run's last
    /// [`STANDING_WINDOW_S`] (ground truth), N.
    pub standing_trocar_force_n: f64,
    /// Whether the port-force guard faulted while the true wall force never exceeded the
    /// guard's limit (`limits.trocar_force_max` of the run's configuration): a false alarm.
    pub false_trocar_fault: bool,
    /// Largest port force the controller estimated while it held an RCM, N.
    pub est_max_trocar_force_n: f64,
    /// Largest difference between the controller's port force and the true lateral wall
    /// force while it held an RCM, N.
    pub trocar_force_estimate_error_n: f64,
    /// Settling time after the hand lets go, s.
    pub settling_s: Option<f64>,
    /// Overshoot past the rest point, percent of the travel.
    pub overshoot_pct: Option<f64>,
    /// RMS of the true RCM error above 5 Hz during co-working, um (the square times the
    /// co-working time is the band's energy, [`band_energy`]).
    pub oscillation_um: f64,
    /// Largest speed of the tool origin, m/s.
    pub peak_tool_speed: f64,
    /// Largest speed of the scope tip, m/s.
    pub peak_tip_speed: f64,
    /// Largest force of the hand on the tool, N.
    pub max_hand_force_n: f64,
    /// Farthest the tool origin got from where it was at the touch ([`touch_window`]), mm
    /// ([`travel`]); `None` without a touch.
    pub tool_travel_mm: Option<f64>,
    /// Largest distance of the scope tip (the view) from where it was at the touch, per newton
    /// of the largest hand force, mm/N.
    pub view_mm_per_n: Option<f64>,
    /// Scope tip movement from the start of co-working to the end of a hands-off run, mm.
    pub drift_mm: Option<f64>,
    /// Time constant of the pivot response (fitted M/B), s.
    pub pivot_time_constant_s: Option<f64>,
    /// Time constant of the small-mass model's coast after the hand lets go
    /// ([`release_time_constant`]), s.
    pub release_time_constant_s: Option<f64>,
    /// Median compute time of a control step, us.
    pub compute_p50_us: f64,
    /// 99th percentile compute time, us.
    pub compute_p99_us: f64,
    /// Whether the controller faulted.
    pub faulted: bool,
    /// The first fault: time (s) and reason.
    pub first_fault: Option<(f64, String)>,
    /// The reason of each entry into the fault state, in order.
    pub faults: Vec<String>,
    /// Whether it entered co-working at all.
    pub co_worked: bool,
}

/// The RCM and port-force figures over the cycles that held an RCM, SI units: the truth's
/// where the run has it, the controller's estimates in any case.
#[derive(Default)]
struct HeldFigures {
    max_rcm: f64,
    rms_rcm: f64,
    est_max_rcm: f64,
    est_rms_rcm: f64,
    rcm_error_error: f64,
    est_max_force: f64,
    force_error: f64,
}

impl HeldFigures {
    fn of(run: &RunLog) -> HeldFigures {
        let mut f = HeldFigures::default();
        let (mut sum_sq, mut n) = (0.0, 0usize);
        let (mut est_sum_sq, mut est_n) = (0.0, 0usize);
        let held = [State::Holding.code(), State::CoWorking.code()];
        for s in run.states.iter().filter(|s| held.contains(&s.state)) {
            f.est_max_rcm = f.est_max_rcm.max(s.rcm_error);
            est_sum_sq += s.rcm_error * s.rcm_error;
            est_n += 1;
            f.est_max_force = f.est_max_force.max(s.trocar_force);
            let Some(t) = run.truth_at(s.t) else {
                continue;
            };
            let e = t.rcm_error();
            f.max_rcm = f.max_rcm.max(e);
            sum_sq += e * e;
            n += 1;
            f.rcm_error_error = f.rcm_error_error.max((s.rcm_error - e).abs());
            f.force_error = f
                .force_error
                .max((s.trocar_force - t.lateral_wall_force()).abs());
        }
        if n > 0 {
            f.rms_rcm = (sum_sq / n as f64).sqrt();
        }
        if est_n > 0 {
            f.est_rms_rcm = (est_sum_sq / est_n as f64).sqrt();
        }
        f
    }
}

/// The window at a run's end over which [`RunMetrics::standing_trocar_force_n`] is averaged, s.
pub const STANDING_WINDOW_S: f64 = 0.5;

/// The mean true lateral wall force over the last `window` s of `run`; 0 without truth.
pub fn standing_wall_force(run: &RunLog, window: f64) -> f64 {
    let Some(end) = run.truth.last().map(|s| s.t) else {
        return 0.0;
    };
    let w: Vec<f64> = run
        .truth
        .iter()
        .filter(|s| s.t > end - window)
        .map(TruthSample::lateral_wall_force)
        .collect();
    w.iter().sum::<f64>() / w.len() as f64
}

/// The cut-off of [`RunMetrics::oscillation_um`], Hz.
pub const OSCILLATION_CUTOFF_HZ: f64 = 5.0;

impl RunMetrics {
    /// Computes every figure of `run`.
    pub fn of(run: &RunLog) -> RunMetrics {
        let held = HeldFigures::of(run);
        let max_wall = run
            .truth
            .iter()
            .map(TruthSample::lateral_wall_force)
            .fold(0.0, f64::max);
        let co: Vec<(&StateSample, &TruthSample)> = run
            .held()
            .filter(|(s, _)| s.state == State::CoWorking.code())
            .collect();
        let dt = if co.len() > 1 {
            (co[co.len() - 1].0.t - co[0].0.t) / (co.len() - 1) as f64
        } else {
            1e-3
        };
        let co_errors: Vec<f64> = co.iter().map(|(_, t)| t.rcm_error()).collect();
        let duration = dt * co_errors.len() as f64;
        let energy = band_energy(&co_errors, dt, OSCILLATION_CUTOFF_HZ);
        let oscillation = if duration > 0.0 {
            (energy / duration).sqrt()
        } else {
            0.0
        };
        let tool: Vec<(f64, Vector3<f64>)> = run.truth.iter().map(|s| (s.t, s.tool)).collect();
        let tip: Vec<(f64, Vector3<f64>)> = run.truth.iter().map(|s| (s.t, run.tip(s))).collect();
        let touch = touch_window(run).map(|(touch, _)| touch);
        let hand = peak_hand_force(run);
        let view = touch
            .and_then(|t| travel(&tip, t))
            .filter(|_| hand > 0.5)
            .map(|moved| moved * 1e3 / hand);
        let mut compute: Vec<u64> = run.states.iter().map(|s| s.compute_ns).collect();
        let p = holder_replay::Percentiles::of(&mut compute);
        let settle = settling(run);
        RunMetrics {
            cycles: run.states.len() as u64,
            max_rcm_mm: held.max_rcm * 1e3,
            rms_rcm_mm: held.rms_rcm * 1e3,
            est_max_rcm_mm: held.est_max_rcm * 1e3,
            est_rms_rcm_mm: held.est_rms_rcm * 1e3,
            rcm_estimate_error_mm: held.rcm_error_error * 1e3,
            max_trocar_force_n: max_wall,
            standing_trocar_force_n: standing_wall_force(run, STANDING_WINDOW_S),
            false_trocar_fault: max_wall <= run.loaded.config.limits.trocar_force_max
                && run
                    .faults
                    .iter()
                    .any(|(_, why)| why == Fault::TrocarForce.text()),
            est_max_trocar_force_n: held.est_max_force,
            trocar_force_estimate_error_n: held.force_error,
            settling_s: settle.map(|s| s.0),
            overshoot_pct: settle.map(|s| s.1),
            oscillation_um: oscillation * 1e6,
            peak_tool_speed: peak_speed(&tool),
            peak_tip_speed: peak_speed(&tip),
            max_hand_force_n: hand,
            tool_travel_mm: touch.and_then(|t| travel(&tool, t)).map(|d| d * 1e3),
            view_mm_per_n: view,
            drift_mm: drift(run).map(|d| d * 1e3),
            pivot_time_constant_s: fit_mass_damper(run, Motion::Pivot)
                .map(|f| f.time_constant())
                .filter(|t| t.is_finite()),
            release_time_constant_s: release_time_constant(run),
            compute_p50_us: p.p50_ns as f64 * 1e-3,
            compute_p99_us: p.p99_ns as f64 * 1e-3,
            faulted: run.states.iter().any(|s| s.state == State::Fault.code()),
            first_fault: run.faults.first().cloned(),
            faults: run.faults.iter().map(|(_, why)| why.clone()).collect(),
            co_worked: !co.is_empty(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_energy_keeps_a_fast_sine_and_drops_a_slow_one() {
        let dt = 1e-3;
        let sine = |hz: f64| -> Vec<f64> {
            (0..4000)
                .map(|k| (std::f64::consts::TAU * hz * k as f64 * dt).sin())
                .collect()
        };
        // A unit sine over 4 s carries 2 (unit^2 s); far above the cut-off nearly all of it
        // passes, far below it almost nothing.
        let fast = band_energy(&sine(50.0), dt, 5.0);
        let slow = band_energy(&sine(0.2), dt, 5.0);
        assert!((fast - 2.0).abs() < 0.1, "{fast}");
        assert!(slow < 0.01, "{slow}");
        assert_eq!(band_energy(&[1.0, 2.0], dt, 5.0), 0.0);
    }

    #[test]
    fn the_decay_of_an_exponential_after_the_release_gives_its_time_constant() {
        // Held at 0.2 m/s until the release at 1 s, then a 25 ms decay, at 1 kHz.
        let speed: Vec<(f64, f64)> = (0..3000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let v = if t < 1.0 {
                    0.2
                } else {
                    0.2 * (-(t - 1.0) / 0.025).exp()
                };
                (t, v)
            })
            .collect();
        let tau = decay_time_constant(&speed, 1.0).expect("a decay");
        assert!((tau - 0.025).abs() < 1e-9, "{tau}");
        // No speed after the release, or no decay: no time constant.
        assert_eq!(decay_time_constant(&speed[..1000], 1.0), None);
        let held: Vec<(f64, f64)> = speed.iter().map(|s| (s.0, 0.2)).collect();
        assert_eq!(decay_time_constant(&held, 1.0), None);
    }

    #[test]
    fn travel_is_the_farthest_a_point_gets_from_where_it_was() {
        // Still at the origin until 1 s, out to 30 mm along x by 2 s, back to 10 mm by 3 s.
        let half_pi = std::f64::consts::FRAC_PI_2;
        let points: Vec<(f64, Vector3<f64>)> = (0..=3000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let x = if t < 1.0 {
                    0.0
                } else if t < 2.0 {
                    0.03 * (half_pi * (t - 1.0)).sin()
                } else {
                    0.01 + 0.02 * (half_pi * (t - 2.0)).cos()
                };
                (t, Vector3::new(x, 0.0, 0.0))
            })
            .collect();
        let out = travel(&points, 1.0).expect("points");
        assert!((out - 0.03).abs() < 1e-9, "{out}");
        // From 2 s on, the point starts 30 mm out and ends 10 mm out.
        let back = travel(&points, 2.0).expect("points");
        assert!((back - 0.02).abs() < 1e-9, "{back}");
        assert_eq!(travel(&[], 0.0), None);
    }

    #[test]
    fn peak_speed_of_a_point_on_a_circle() {
        // 0.1 m radius at 2 rad/s: 0.2 m/s.
        let pts: Vec<(f64, Vector3<f64>)> = (0..1000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                (
                    t,
                    Vector3::new(0.1 * (2.0 * t).cos(), 0.1 * (2.0 * t).sin(), 0.0),
                )
            })
            .collect();
        let v = peak_speed(&pts);
        assert!((v - 0.2).abs() < 1e-6, "{v}");
    }
}

#[cfg(test)]
mod fit_tests {
    use super::*;
    use nalgebra::Vector3;

    /// A run whose shaft pivots about world y through the trocar exactly as a rotational
    /// mass-damper (M, B) driven by a moment pulse about y (held for 2 s), sampled at 1 kHz.
    fn pivoting_run(m: f64, b: f64, moment: f64) -> RunLog {
        let loaded = Loaded::defaults();
        let adm = &loaded.config.admittance;
        let db = Deadband::new(adm.moment_deadband, adm.moment_ramp).expect("deadband");
        let dt = 1e-3;
        let trocar = Vector3::new(0.0, 0.45, 0.25);
        let (mut angle, mut rate) = (0.0f64, 0.0f64);
        let mut run = RunLog {
            path: PathBuf::from("synthetic"),
            loaded: loaded.clone(),
            tip_offset: 0.32,
            truth: Vec::new(),
            states: Vec::new(),
            sensed: Vec::new(),
            faults: Vec::new(),
        };
        for k in 0..5000 {
            let t = k as f64 * dt;
            let on = (1.0..3.0).contains(&t);
            let applied = if on { moment } else { 0.0 };
            let rotation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
            let z = rotation * Vector3::z();
            // The tool origin 0.24 m above the trocar along the shaft.
            let tool = trocar - z * 0.24;
            // The hand twists the shaft with a pure moment about y (the same about every
            // point, the port included).
            run.truth.push(TruthSample {
                t,
                hand_force: Vector3::zeros(),
                hand_moment: Vector3::y() * applied,
                wall_force: Vector3::zeros(),
                tool,
                rotation,
                port: trocar + Vector3::x() * 1e-5,
            });
            run.states.push(StateSample {
                t,
                state: State::CoWorking.code(),
                rcm_error: 1e-5,
                trocar_force: 0.0,
                depth: 0.08,
                compute_ns: 5000,
                admittance_speed: 0.0,
            });
            run.sensed
                .push((t, Vector3::zeros(), Vector3::y() * applied));
            // The model's velocity form, as the controller integrates it.
            let drive = db.apply(applied);
            rate = (m * rate + drive * dt) / (m + b * dt);
            angle += rate * dt;
        }
        run
    }

    #[test]
    fn a_tip_still_moving_at_the_end_has_no_settling_time() {
        // Released at 3 s: with M/B = 25 ms the tip has come to rest by 5 s; with M/B = 2 s it
        // is still gliding, so where it comes to rest is not in the run.
        let (t, _) = settling(&pivoting_run(0.05, 2.0, 0.2)).expect("a quick pivot settles");
        assert!(t < 0.5, "{t}");
        assert_eq!(settling(&pivoting_run(4.0, 2.0, 0.2)), None);
    }

    #[test]
    fn the_standing_wall_force_is_the_mean_across_the_shaft_over_the_last_window() {
        let mut run = pivoting_run(0.05, 2.0, 0.0);
        // 2 N across the shaft for the first 4.5 s, 1 N across it and 5 N along it after.
        for s in &mut run.truth {
            let z = s.rotation * Vector3::z();
            let across = z.cross(&Vector3::y()).normalize();
            s.wall_force = if s.t < 4.5 {
                across * 2.0
            } else {
                across + z * 5.0
            };
        }
        let standing = standing_wall_force(&run, STANDING_WINDOW_S);
        assert!((standing - 1.0).abs() < 1e-9, "{standing}");
        let m = RunMetrics::of(&run);
        assert!((m.standing_trocar_force_n - 1.0).abs() < 1e-9);
        assert!((m.max_trocar_force_n - 2.0).abs() < 1e-9);
        // Over the whole run: 4.5 s at 2 N and 0.5 s at 1 N.
        let whole = standing_wall_force(&run, 10.0);
        assert!((whole - 1.9).abs() < 1e-3, "{whole}");
        assert!(!m.false_trocar_fault, "no fault, no false alarm");
    }

    #[test]
    fn a_port_force_fault_under_the_true_limit_is_a_false_alarm_and_one_over_it_is_not() {
        let mut run = pivoting_run(0.05, 2.0, 0.0);
        let limit = run.loaded.config.limits.trocar_force_max;
        run.faults
            .push((3.0, Fault::TrocarForce.text().to_string()));
        let mut wall = |force: f64| {
            for s in &mut run.truth {
                let z = s.rotation * Vector3::z();
                s.wall_force = z.cross(&Vector3::y()).normalize() * force;
            }
            RunMetrics::of(&run).false_trocar_fault
        };
        assert!(wall(0.5 * limit), "the wall never felt the limit");
        assert!(!wall(1.5 * limit), "the wall felt more than the limit");
        run.faults[0].1 = Fault::RcmError.text().to_string();
        for s in &mut run.truth {
            s.wall_force = Vector3::zeros();
        }
        assert!(!RunMetrics::of(&run).false_trocar_fault, "another fault");
    }

    #[test]
    fn the_fit_recovers_the_mass_and_the_damping() {
        for (m, b) in [(0.05, 2.0), (0.2, 2.0), (0.4, 1.0)] {
            let run = pivoting_run(m, b, 0.5);
            let fit = fit_mass_damper(&run, Motion::Pivot).expect("a fit");
            assert!((fit.mass / m - 1.0).abs() < 0.05, "M {m}: {fit:?}");
            assert!((fit.damping / b - 1.0).abs() < 0.02, "B {b}: {fit:?}");
            assert!((fit.time_constant() / (m / b) - 1.0).abs() < 0.05);
        }
    }

    #[test]
    fn a_held_moment_gives_the_rate_f_over_b_and_the_tip_settles() {
        let run = pivoting_run(0.05, 2.0, 0.5);
        let (rate, predicted) = steady_response(&run, Motion::Pivot).expect("a push");
        // 0.5 N m past the 0.05 N m deadband and its ramp, over B = 2 N m s/rad.
        assert!(
            (predicted - (0.5 - 0.05 - 0.025) / 2.0).abs() < 1e-9,
            "{predicted}"
        );
        assert!(
            (rate / predicted - 1.0).abs() < 0.01,
            "{rate} vs {predicted}"
        );
        let (settle, overshoot) = settling(&run).expect("the tip travelled");
        // A mass-damper stops within a few time constants (25 ms) and never overshoots.
        assert!(settle < 0.1, "{settle}");
        assert!(overshoot.abs() < 1e-6, "{overshoot}");
        let m = RunMetrics::of(&run);
        assert!(m.drift_mm.is_none(), "a touched run has no hands-off drift");
        // The port sits 10 um off the trocar along world x: the true RCM error is that offset
        // across the shaft (the shaft pivots about y by about 0.4 rad, which turns a little of
        // it along the shaft), against the controller's constant 10 um.
        assert!(
            (0.0095..=0.01).contains(&m.max_rcm_mm),
            "true max RCM {} mm",
            m.max_rcm_mm
        );
        assert!(m.rms_rcm_mm <= m.max_rcm_mm && m.rms_rcm_mm > 0.0095);
        assert!((m.est_max_rcm_mm - 0.01).abs() < 1e-12);
        assert!(
            (1e-6..0.002).contains(&m.rcm_estimate_error_mm),
            "{}",
            m.rcm_estimate_error_mm
        );
    }
}
