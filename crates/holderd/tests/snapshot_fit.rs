//! The periodic snapshot of the largest controller holderd runs fits the log's record.
//!
//! Replay and log rotation start only at snapshots, so one that does not fit loses the log from
//! there. The largest snapshot comes from the 7-joint arm at the servo level (its law state
//! carries the observer's three joint vectors) with every optional part present: a registered
//! trocar, the last joint state, a pivot calibration in progress and an accepted wrench sample.
//! At the servo level the command is a torque, so the last position command is absent: that
//! snapshot is 1094 bytes, 56 under the layout's worst case of 1150 for 7 joints (checked in the
//! controller's own tests).

use std::path::{Path, PathBuf};

use holder_log::{SNAPSHOT_BYTES, SnapshotRecord};
use holder_model::LoadOptions;
use holderd::config::Loaded;
use holderd::controller::{Action, CommandMode, Controller, CycleInput, State, WrenchIn};
use holderd::daemon::snapshot_record;
use nalgebra::{SVector, Vector3};
use rcm_core::kinematics::forward;
use rcm_core::wrench::{self, Wrench};

const N: usize = 7;

fn controller(extra: &str) -> Controller<N> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let urdf_path = root.join("models/arm7.urdf");
    let text = format!("[robot]\nurdf = \"{}\"\n{extra}", urdf_path.display());
    let loaded = Loaded::from_str(&text, Path::new("test.toml")).expect("config");
    let urdf = std::fs::read_to_string(&urdf_path).unwrap();
    holderd::daemon::build::<N>(&loaded, &urdf, &LoadOptions::default())
        .expect("builds")
        .1
}

/// The scope-down start pose of models/README.md.
fn start_q() -> SVector<f64, N> {
    SVector::from([0.0, 0.3, 0.0, -1.7, 0.0, std::f64::consts::PI - 2.0, 0.0])
}

/// The arm held still at `q` (the torques hold it against gravity), the load cell reading the
/// tool's weight, a sensor bias and a hand force at the tool origin.
struct Still {
    q: SVector<f64, N>,
    tick: u64,
    request_seq: u64,
    hand: Vector3<f64>,
}

impl Still {
    fn input(&mut self, c: &Controller<N>, request: Option<(Action, f64)>) -> CycleInput<N> {
        self.tick += 1;
        let p = c.params();
        let fk = forward(&p.chain, &self.q);
        let sensor = fk.frame(&p.tool.sensor);
        let reading = wrench::payload_wrench(&p.tool.payload, &sensor.rotation, &p.chain.gravity)
            + Wrench::new(self.hand, Vector3::zeros())
                .moved(
                    &fk.frame(&p.tool.tool).translation.vector,
                    &sensor.translation.vector,
                )
                .rotated(&sensor.rotation.inverse())
            + Wrench::new(
                Vector3::new(0.7, -0.3, 1.1),
                Vector3::new(0.02, 0.01, -0.03),
            );
        let mut requests = Action::Deadman.bit();
        let (mut request_seq, mut request_arg) = (0, [0.0; 4]);
        if let Some((a, arg)) = request {
            self.request_seq += 1;
            requests |= a.bit();
            request_seq = self.request_seq;
            request_arg[0] = arg;
        }
        CycleInput {
            tick: self.tick,
            robot_time_ns: self.tick * 1_000_000,
            q: self.q,
            qd: SVector::zeros(),
            tau: SVector::zeros(),
            joint_flags: 0,
            wrench: WrenchIn {
                seq: self.tick,
                stamp_ns: self.tick * 1_000_000,
                force: reading.force.into(),
                torque: reading.torque.into(),
                flags: 0,
            },
            requests,
            request_seq,
            request_arg,
            raised: 0,
        }
    }

    fn request(&mut self, c: &mut Controller<N>, a: Action, arg: f64) {
        let i = self.input(c, Some((a, arg)));
        let out = c.step(&i);
        assert!(out.reply.is_some_and(|r| r.ok), "{a:?}: {:?}", out.reply);
    }
}

#[test]
fn the_largest_servo_level_snapshot_fits_the_log_record_and_restores() {
    let extra = "[controller]\nlevel = \"servo\"\n";
    let mut c = controller(extra);
    let mut arm = Still {
        q: start_q(),
        tick: 0,
        request_seq: 0,
        hand: Vector3::zeros(),
    };
    // Still cycles enough for the tare's average, then tare, register at 8 cm and enable.
    for _ in 0..110 {
        let i = arm.input(&c, None);
        c.step(&i);
    }
    arm.request(&mut c, Action::Tare, 0.0);
    arm.request(&mut c, Action::Register, 0.08);
    arm.request(&mut c, Action::Enable, 0.0);
    // A pivot calibration started during co-working: it collects nothing until the scope is
    // pivoted while idle or in translate, but its state is carried.
    arm.request(&mut c, Action::RegisterPivot, 0.0);
    arm.hand = Vector3::new(0.0, 1.0, 0.0);
    for _ in 0..300 {
        let i = arm.input(&c, None);
        let out = c.step(&i);
        assert_eq!(
            (out.state, out.mode),
            (State::CoWorking, CommandMode::Torque)
        );
    }

    let mut buf = [0u8; SNAPSHOT_BYTES];
    let n = c
        .snapshot(&mut buf)
        .expect("the snapshot fits the log's record");
    assert_eq!(n, 1094, "snapshot of {n} bytes");
    let record = SnapshotRecord::new(0, arm.tick, &buf[..n]).expect("fits the record");

    // Restored from the record, the copy continues bit for bit.
    let mut copy = controller(extra);
    copy.restore(record.data()).unwrap();
    for _ in 0..300 {
        let i = arm.input(&c, None);
        let a = c.step(&i);
        let b = copy.step(&i);
        assert_eq!(a.values.map(f64::to_bits), b.values.map(f64::to_bits));
        assert_eq!((a.state, a.mode), (b.state, b.mode));
    }

    // The daemon's periodic snapshot: written now; while a tool identification holds a sample
    // there is none, and that is no failure; once the samples are cleared, one again.
    let now = |c: &Controller<N>, tick| snapshot_record(c, tick * 1_000_000, tick);
    let written = now(&c, arm.tick).expect("fits").expect("written");
    assert_eq!(written.data().len(), 1094);
    arm.hand = Vector3::zeros();
    arm.request(&mut c, Action::Disable, 0.0);
    // The still test's statistics forget the push over about 100 cycles.
    for _ in 0..1000 {
        let i = arm.input(&c, None);
        c.step(&i);
    }
    arm.request(&mut c, Action::IdentifyTool, 0.0);
    assert_eq!(now(&c, arm.tick), Ok(None));
    arm.request(&mut c, Action::IdentifyTool, 2.0);
    assert!(now(&c, arm.tick).expect("fits").is_some());
}
