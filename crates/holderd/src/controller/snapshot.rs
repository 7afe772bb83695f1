//! The controller's snapshot: its whole state as bytes (a hand-written, versioned codec), from
//! which replay and a log's rotation start.

use nalgebra::{Isometry3, SVector, Vector3};
use rcm_core::laws::{self, CommandState, ServoState, TranslateState};
use rcm_core::rcm::Trocar;
use rcm_core::registration::PivotCalibration;
use rcm_core::wrench::Wrench;

use super::types::*;
use super::{Controller, LawState};
use crate::still::StillEstimate;

/// Version of the snapshot layout.
pub const SNAPSHOT_VERSION: u8 = 5;

/// Why a snapshot cannot be restored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SnapshotError {
    /// Too short, a wrong version or a wrong joint count.
    #[error("snapshot is not a version 1 to {SNAPSHOT_VERSION} snapshot of a {0}-joint controller")]
    Layout(usize),
    /// A code inside it names nothing.
    #[error("snapshot holds an unknown {0} code")]
    Code(&'static str),
}

/// Why [`Controller::snapshot`] wrote no snapshot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum NoSnapshot {
    /// A tool identification holds samples, which a snapshot does not carry: there is no
    /// snapshot until they are solved or cleared. Legitimate: a replay starts at another one.
    #[error("a tool identification holds samples, which a snapshot does not carry")]
    IdentificationPending,
    /// The buffer is shorter than the snapshot. Never with [`snapshot_max_len`] bytes.
    #[error("the controller's snapshot needs {needed} bytes, the buffer holds {capacity}")]
    TooSmall {
        /// The snapshot's length, bytes.
        needed: usize,
        /// The buffer's length, bytes.
        capacity: usize,
    },
}

/// The longest snapshot [`Controller::snapshot`] writes for a controller of `joints` joints,
/// bytes: every optional part present (the trocar, the last joint state, the last position
/// command, a pivot calibration, an accepted wrench sample) and the servo law, the largest law
/// state (the RCM reference and three joint vectors, where the command law has one). 1094 + 56
/// = 1150 bytes for 7 joints, 1206 for 8 (`holder_log::MAX_JOINTS`). The controller's tests
/// check it against what a snapshot of every part really writes.
pub const fn snapshot_max_len(joints: usize) -> usize {
    // One f64 or u64; a joint vector.
    const F: usize = 8;
    let q = joints * F;
    // Version, joint count, state, fault.
    let head = 4;
    // The bias (6) and whether tared.
    let bias = 6 * F + 1;
    // Flag, point and axis.
    let trocar = 1 + 6 * F;
    let hold_q = q;
    // Flag, tick, time stamp, positions.
    let last = 1 + 2 * F + q;
    // Wrench sequence and age, deadman age and whether seen, trocar-force count.
    let counters = 3 * F + 1 + F;
    let last_command = 1 + q;
    let last_mode = 1;
    // Mass and centre of mass.
    let payload = 4 * F;
    let pivot = 1 + 16 * F;
    // Code, the RCM reference (29 values), the feed-forward's ramp, the commanded
    // accelerations, previous speeds and disturbance, whether primed, the reference's
    // angular and insertion accelerations.
    let servo = 1 + 29 * F + F + 3 * q + 1 + 3 * F + F;
    // The spike filter's accepted sample and run.
    let spike = 1 + 6 * F + F;
    // The still test's filtered speeds, statistics and run.
    let still = q + 12 * F + F;
    let tare_pending = F;
    head + bias
        + trocar
        + hold_q
        + last
        + counters
        + last_command
        + last_mode
        + payload
        + pivot
        + servo
        + spike
        + still
        + tare_pending
}

/// Writes the snapshot's fields in order; past the buffer's end it only counts, so that a short
/// buffer reports the length it needed.
struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
    ok: bool,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) {
        match self.buf.get_mut(self.pos..self.pos + b.len()) {
            Some(dst) => dst.copy_from_slice(b),
            None => self.ok = false,
        }
        self.pos += b.len();
    }
    fn u8(&mut self, x: u8) {
        self.bytes(&[x]);
    }
    fn u64(&mut self, x: u64) {
        self.bytes(&x.to_le_bytes());
    }
    fn f(&mut self, x: f64) {
        self.u64(x.to_bits());
    }
    fn fs(&mut self, xs: &[f64]) {
        for x in xs {
            self.f(*x);
        }
    }
}

struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take<const K: usize>(&mut self) -> Option<[u8; K]> {
        let s = self.buf.get(self.pos..self.pos + K)?;
        self.pos += K;
        s.try_into().ok()
    }
    fn u8(&mut self) -> Option<u8> {
        self.take::<1>().map(|b| b[0])
    }
    fn u64(&mut self) -> Option<u64> {
        self.take::<8>().map(u64::from_le_bytes)
    }
    fn f(&mut self) -> Option<f64> {
        self.u64().map(f64::from_bits)
    }
    fn fs<const K: usize>(&mut self) -> Option<[f64; K]> {
        let mut out = [0.0; K];
        for x in out.iter_mut() {
            *x = self.f()?;
        }
        Some(out)
    }
    fn vec<const N: usize>(&mut self) -> Option<SVector<f64, N>> {
        let mut v = SVector::<f64, N>::zeros();
        for i in 0..N {
            v[i] = self.f()?;
        }
        Some(v)
    }
}

fn write_reference(w: &mut Writer<'_>, r: &laws::RcmReference) {
    w.fs(r.trocar.point.as_slice());
    w.fs(r.trocar.axis.as_slice());
    w.fs(r.rotation.coords.as_slice());
    w.f(r.depth);
    w.fs(r.omega.as_slice());
    w.f(r.depth_rate);
    w.fs(r.hold_rotation.coords.as_slice());
    w.f(r.hold_depth);
    w.fs(r.registered.as_slice());
    // Version 4: relief's filtered lateral force; version 5: its filtered pivot moment.
    w.fs(r.wall.as_slice());
    w.fs(r.wall_moment.as_slice());
}

fn read_reference(r: &mut Reader<'_>, version: u8) -> Option<laws::RcmReference> {
    let quat = |c: [f64; 4]| {
        nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(c[3], c[0], c[1], c[2]))
    };
    let point = Vector3::from(r.fs::<3>()?);
    let axis = nalgebra::Unit::new_unchecked(Vector3::from(r.fs::<3>()?));
    let rotation = quat(r.fs::<4>()?);
    let depth = r.f()?;
    let omega = Vector3::from(r.fs::<3>()?);
    let depth_rate = r.f()?;
    let hold_rotation = quat(r.fs::<4>()?);
    let hold_depth = r.f()?;
    let registered = Vector3::from(r.fs::<3>()?);
    let wall = if version >= 4 {
        Vector3::from(r.fs::<3>()?)
    } else {
        Vector3::zeros()
    };
    // Before version 5 relief filtered the least wall force itself: as a lateral force with no
    // pivot moment it is its own least force.
    let wall_moment = if version >= 5 {
        Vector3::from(r.fs::<3>()?)
    } else {
        Vector3::zeros()
    };
    Some(laws::RcmReference {
        trocar: Trocar { point, axis },
        rotation,
        depth,
        omega,
        depth_rate,
        hold_rotation,
        hold_depth,
        registered,
        wall,
        wall_moment,
    })
}

impl<const N: usize> Controller<N> {
    /// Write the controller's state into `out` so a replay can start at this cycle boundary;
    /// returns its length, at most [`snapshot_max_len`]`(N)` bytes (1094 for a 7-joint
    /// servo-level law in co-working with a pivot calibration started). No snapshot while a
    /// tool identification holds samples (they are not carried), or when `out` is too small.
    pub fn snapshot(&self, out: &mut [u8]) -> Result<usize, NoSnapshot> {
        if self.sample_count > 0 {
            return Err(NoSnapshot::IdentificationPending);
        }
        let capacity = out.len();
        let mut w = Writer {
            buf: out,
            pos: 0,
            ok: true,
        };
        w.u8(SNAPSHOT_VERSION);
        w.u8(N as u8);
        w.u8(self.state.code() as u8);
        w.u8(self.fault.code() as u8);
        w.fs(&self.bias.to_array());
        w.u8(self.tared as u8);
        match &self.trocar {
            Some(t) => {
                w.u8(1);
                w.fs(t.point.as_slice());
                w.fs(t.axis.as_slice());
            }
            None => w.u8(0),
        }
        w.fs(self.hold_q.as_slice());
        match &self.last {
            Some((tick, time, q)) => {
                w.u8(1);
                w.u64(*tick);
                w.u64(*time);
                w.fs(q.as_slice());
            }
            None => w.u8(0),
        }
        w.u64(self.last_wrench_seq);
        w.u64(u64::from(self.wrench_age));
        w.u64(u64::from(self.deadman_age));
        w.u8(self.deadman_seen as u8);
        w.u64(u64::from(self.trocar_over));
        match &self.last_command {
            Some(q) => {
                w.u8(1);
                w.fs(q.as_slice());
            }
            None => w.u8(0),
        }
        w.u8(match self.last_mode {
            None => 0,
            Some(CommandMode::Position) => 1,
            Some(CommandMode::Torque) => 2,
            Some(CommandMode::Hold) => 3,
            Some(CommandMode::Brake) => 4,
        });
        let p = &self.params.tool.payload;
        w.f(p.mass);
        w.fs(p.com.as_slice());
        match &self.pivot {
            Some(cal) => {
                w.u8(1);
                w.fs(&cal.to_array());
            }
            None => w.u8(0),
        }
        match &self.law {
            LawState::None => w.u8(0),
            LawState::Translate(s) => {
                w.u8(1);
                w.fs(s.reference.translation.vector.as_slice());
                w.fs(s.reference.rotation.coords.as_slice());
                w.fs(s.velocity.as_slice());
                w.fs(s.q_cmd.as_slice());
            }
            LawState::Command(s) => {
                w.u8(2);
                write_reference(&mut w, &s.reference);
                w.fs(s.q_cmd.as_slice());
                // Version 3: the reference's accelerations (the payload's inertia).
                w.fs(s.alpha.as_slice());
                w.f(s.depth_accel);
            }
            LawState::Servo(s) => {
                w.u8(3);
                write_reference(&mut w, &s.reference);
                // Version 3: the feed-forward's ramp and the disturbance observer.
                w.f(s.feedforward_scale);
                w.fs(s.qdd_cmd.as_slice());
                w.fs(s.qd_prev.as_slice());
                w.fs(s.disturbance.as_slice());
                w.u8(s.observer_primed as u8);
                w.fs(s.alpha.as_slice());
                w.f(s.depth_accel);
            }
        }
        // Version 2: the spike filter's state.
        match &self.accepted {
            Some(a) => {
                w.u8(1);
                w.fs(&a.to_array());
            }
            None => w.u8(0),
        }
        w.u64(u64::from(self.spike_run));
        // Version 3: the still test's filter and the tare's running statistics.
        let (stats, run) = self.still.to_array();
        w.fs(self.still.speed.as_slice());
        w.fs(&stats);
        w.u64(u64::from(run));
        w.u64(self.tare_pending.map_or(0, |s| s + 1));
        if w.ok {
            Ok(w.pos)
        } else {
            Err(NoSnapshot::TooSmall {
                needed: w.pos,
                capacity,
            })
        }
    }

    /// Restore the state written by [`Controller::snapshot`]. The parameters and settings are
    /// the controller's own (from the same configuration); the state is replaced as a whole or
    /// not at all.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<(), SnapshotError> {
        let mut copy = self.clone();
        copy.restore_into(bytes)?;
        *self = copy;
        Ok(())
    }

    fn restore_into(&mut self, bytes: &[u8]) -> Result<(), SnapshotError> {
        let layout = SnapshotError::Layout(N);
        let mut r = Reader { buf: bytes, pos: 0 };
        (|| -> Option<Result<(), SnapshotError>> {
            let version = r.u8()?;
            if !(1..=SNAPSHOT_VERSION).contains(&version) || r.u8()? as usize != N {
                return Some(Err(layout));
            }
            let Some(state) = State::from_code(u32::from(r.u8()?)) else {
                return Some(Err(SnapshotError::Code("state")));
            };
            self.state = state;
            let Some(fault) = Fault::from_code(u32::from(r.u8()?)) else {
                return Some(Err(SnapshotError::Code("fault")));
            };
            self.fault = fault;
            self.bias = Wrench::from_array(r.fs::<6>()?);
            self.tared = r.u8()? != 0;
            self.trocar = if r.u8()? == 1 {
                let point = Vector3::from(r.fs::<3>()?);
                let axis = nalgebra::Unit::new_unchecked(Vector3::from(r.fs::<3>()?));
                Some(Trocar { point, axis })
            } else {
                None
            };
            self.hold_q = r.vec::<N>()?;
            self.last = if r.u8()? == 1 {
                Some((r.u64()?, r.u64()?, r.vec::<N>()?))
            } else {
                None
            };
            self.last_wrench_seq = r.u64()?;
            self.wrench_age = r.u64()? as u32;
            self.deadman_age = r.u64()? as u32;
            self.deadman_seen = r.u8()? != 0;
            self.trocar_over = r.u64()? as u32;
            self.last_command = if r.u8()? == 1 {
                Some(r.vec::<N>()?)
            } else {
                None
            };
            self.last_mode = match r.u8()? {
                0 => None,
                1 => Some(CommandMode::Position),
                2 => Some(CommandMode::Torque),
                3 => Some(CommandMode::Hold),
                4 => Some(CommandMode::Brake),
                _ => return Some(Err(SnapshotError::Code("command mode"))),
            };
            self.params.tool.payload.mass = r.f()?;
            self.params.tool.payload.com = Vector3::from(r.fs::<3>()?);
            self.pivot = if r.u8()? == 1 {
                Some(PivotCalibration::from_array(&r.fs::<16>()?))
            } else {
                None
            };
            self.sample_count = 0;
            self.law = match read_law::<N>(&mut r, version, self.bias)? {
                Ok(law) => law,
                Err(e) => return Some(Err(e)),
            };
            // A version 1 snapshot has no spike filter state: the next sample is accepted.
            (self.accepted, self.spike_run) = if version >= 2 {
                let accepted = if r.u8()? == 1 {
                    Some(Wrench::from_array(r.fs::<6>()?))
                } else {
                    None
                };
                (accepted, r.u64()? as u32)
            } else {
                (None, 0)
            };
            // Before version 3 the still test starts afresh.
            self.still = if version >= 3 {
                let speed = r.vec::<N>()?;
                let stats = r.fs::<12>()?;
                StillEstimate::from_parts(speed, &stats, r.u64()? as u32)
            } else {
                StillEstimate::default()
            };
            self.tare_pending = if version >= 3 {
                r.u64()?.checked_sub(1)
            } else {
                None
            };
            Some(Ok(()))
        })()
        .unwrap_or(Err(layout))
    }
}

/// A unit quaternion from its snapshot order `[x, y, z, w]`.
fn quat(c: [f64; 4]) -> nalgebra::UnitQuaternion<f64> {
    nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(c[3], c[0], c[1], c[2]))
}

/// The running law's state from a snapshot of layout `version`, with the controller's `bias`
/// (`None`: the bytes end early; an error for a law code no law has). Fields a version lacks
/// take what a start gives them.
fn read_law<const N: usize>(
    r: &mut Reader<'_>,
    version: u8,
    bias: Wrench,
) -> Option<Result<LawState<N>, SnapshotError>> {
    Some(Ok(match r.u8()? {
        0 => LawState::None,
        1 => {
            let t = Vector3::from(r.fs::<3>()?);
            let rot = quat(r.fs::<4>()?);
            let velocity = Vector3::from(r.fs::<3>()?);
            let q_cmd = r.vec::<N>()?;
            LawState::Translate(TranslateState {
                reference: Isometry3::from_parts(t.into(), rot),
                velocity,
                q_cmd,
                bias,
            })
        }
        2 => {
            let reference = read_reference(r, version)?;
            let q_cmd = r.vec::<N>()?;
            let (alpha, depth_accel) = if version >= 3 {
                (Vector3::from(r.fs::<3>()?), r.f()?)
            } else {
                (Vector3::zeros(), 0.0)
            };
            LawState::Command(CommandState {
                reference,
                q_cmd,
                bias,
                alpha,
                depth_accel,
            })
        }
        3 => {
            let reference = read_reference(r, version)?;
            // Before version 3 the feed-forward had no ramp (it was in full) and there
            // was no observer.
            let mut s = ServoState::<N> {
                reference,
                bias,
                feedforward_scale: 1.0,
                qdd_cmd: SVector::zeros(),
                qd_prev: SVector::zeros(),
                disturbance: SVector::zeros(),
                observer_primed: false,
                alpha: Vector3::zeros(),
                depth_accel: 0.0,
            };
            if version >= 3 {
                s.feedforward_scale = r.f()?;
                s.qdd_cmd = r.vec::<N>()?;
                s.qd_prev = r.vec::<N>()?;
                s.disturbance = r.vec::<N>()?;
                s.observer_primed = r.u8()? != 0;
                s.alpha = Vector3::from(r.fs::<3>()?);
                s.depth_accel = r.f()?;
            }
            LawState::Servo(s)
        }
        _ => return Some(Err(SnapshotError::Code("law"))),
    }))
}
