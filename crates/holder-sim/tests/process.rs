//! The simulator process layer end to end, in lockstep, with a controller written here from the
//! robot interface contract (iceoryx2 joint states and commands) and an RDT client written from
//! the protocol (raw UDP): the pairing rule holds (record k is there when joint state k
//! arrives), and two runs give bit-identical joint states and wrench records.

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::sync::mpsc;
use std::time::Duration;

use holder_msgs::{Ipc, IpcConfig, JointCommand, JointState};
use holder_sim::process::{ProcessConfig, RdtFaults, TimeMode, run};
use holder_sim::reference::ra605_710;
use holder_sim::scenario::Scenario;
use holder_sim::sim::{Sim, SimConfig};
use sha2::{Digest, Sha256};

const STEPS: u64 = 300;

fn parse_record(b: &[u8]) -> Option<(u32, [i32; 6])> {
    if b.len() != 36 {
        return None;
    }
    let word = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    let counts = core::array::from_fn(|k| word(12 + 4 * k) as i32);
    Some((word(0), counts))
}

fn lockstep_run(tag: &str, faults: RdtFaults) -> ([u8; 32], Vec<u32>) {
    let root = tempfile::tempdir().unwrap();
    let _cleanup = holder_msgs::InstanceCleanup::new(root.path());
    let prefix = format!("simtest-{tag}");
    let ipc = Ipc::open(IpcConfig::isolated(root.path(), &prefix, "holderd")).unwrap();
    let mut states = ipc
        .subscriber::<JointState>(&ipc.names().joint_state())
        .unwrap();
    let mut commands = ipc
        .publisher::<JointCommand>(&ipc.names().joint_command())
        .unwrap();

    let scenario = Scenario::resolve(
        "bump",
        std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/scenarios"
        )),
    )
    .unwrap();
    let robot = ra605_710().unwrap();
    let sim = Sim::new(&robot.chain, &robot.tool, &SimConfig::default(), scenario).unwrap();
    let config = ProcessConfig {
        mode: TimeMode::Lockstep,
        prefix: prefix.clone(),
        iceoryx_root: Some(root.path().to_path_buf()),
        rdt_bind: "127.0.0.1:0".into(),
        duration: STEPS as f64 * 1e-3,
        lockstep_wait: 1.0,
        faults: faults.clone(),
        robot: Default::default(),
        operator: true,
        pacing_log: Some(root.path().join("pacing.bin")),
    };
    let (tx, rx) = mpsc::channel();
    let stop = Arc::new(AtomicBool::new(false));
    let handle = std::thread::spawn(move || run(sim, &config, stop, |addr| tx.send(addr).unwrap()));
    let addr = rx.recv_timeout(Duration::from_secs(10)).unwrap();

    // RDT client: start streaming (0x1234, command 0x0002, count 0).
    let client = UdpSocket::bind("127.0.0.1:0").unwrap();
    client
        .send_to(&[0x12, 0x34, 0x00, 0x02, 0, 0, 0, 0], addr)
        .unwrap();
    client
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();

    let mut hash = Sha256::new();
    let mut newest_record: Option<u32> = None;
    let mut q_hold = None;
    let mut buf = [0u8; 64];
    let mut sequences = Vec::new();
    for k in 0..STEPS {
        let state = states
            .wait(Duration::from_secs(5))
            .unwrap()
            .expect("a joint state");
        assert_eq!(state.tick, k, "ticks advance by one");
        if faults != RdtFaults::default() {
            // With faults injected, take whatever arrived.
            client.set_nonblocking(true).unwrap();
            while let Ok((len, _)) = client.recv_from(&mut buf) {
                let (seq, _) = parse_record(&buf[..len]).expect("a 36-byte record");
                sequences.push(seq);
            }
        } else if k >= 2 {
            // Pairing: the record for this tick was sent before the state; read up to it.
            while newest_record.is_none_or(|s| s < k as u32) {
                let (len, _) = client.recv_from(&mut buf).expect("the record of this tick");
                let (seq, counts) = parse_record(&buf[..len]).expect("a 36-byte record");
                newest_record = Some(seq);
                // Streaming starts at tick 0 or 1 depending on when the request lands; the
                // digest covers the records from tick 2 on, which every run receives.
                if seq >= 2 {
                    sequences.push(seq);
                    hash.update(seq.to_le_bytes());
                    for c in counts {
                        hash.update(c.to_le_bytes());
                    }
                }
            }
            assert_eq!(newest_record, Some(k as u32));
        }
        for v in state.position[..6]
            .iter()
            .chain(&state.velocity[..6])
            .chain(&state.torque[..6])
        {
            hash.update(v.to_bits().to_le_bytes());
        }
        // The contract: the controller's first command is Hold; then hold the first pose in
        // position mode.
        let cmd = if k == 0 {
            JointCommand::hold(k, 6)
        } else {
            let q = *q_hold.get_or_insert(state.position);
            JointCommand::position(k, &q[..6], &[0.0; 6]).unwrap()
        };
        commands.send(&cmd).unwrap();
    }
    let summary = handle.join().unwrap().unwrap();
    assert_eq!(summary.steps, STEPS);
    assert_eq!(summary.missed_commands, 0);
    assert_eq!(summary.refused_commands, 0);
    // The pacing log holds one start time per tick, in order, spanning the run's wall time.
    let bytes = std::fs::read(root.path().join("pacing.bin")).unwrap();
    assert_eq!(bytes.len() as u64, 8 * STEPS);
    let starts: Vec<u64> = bytes
        .chunks_exact(8)
        .map(|b| u64::from_le_bytes(b.try_into().unwrap()))
        .collect();
    assert!(
        starts.windows(2).all(|w| w[1] > w[0]),
        "tick starts advance"
    );
    let span_s = (starts[starts.len() - 1] - starts[0]) as f64 * 1e-9;
    assert!(span_s > 0.0 && span_s <= summary.wall_seconds, "{span_s} s");
    (hash.finalize().into(), sequences)
}

#[test]
fn lockstep_runs_pair_samples_and_repeat_bit_for_bit() {
    let (a, seq_a) = lockstep_run("a", RdtFaults::default());
    let (b, _) = lockstep_run("b", RdtFaults::default());
    assert_eq!(a, b);
    // Without faults the records are numbered by tick without gaps.
    assert!(
        seq_a.windows(2).all(|w| w[1] == w[0] + 1),
        "sequence gaps without faults"
    );
}

#[test]
fn rdt_faults_drop_duplicate_reorder_and_freeze() {
    let faults = RdtFaults {
        drop_percent: 10.0,
        duplicate_percent: 10.0,
        reorder_percent: 10.0,
        frozen_after: Some(0.25),
        seed: 3,
        ..RdtFaults::default()
    };
    let (_, seq) = lockstep_run("faults", faults);
    let before: Vec<u32> = seq.iter().copied().filter(|s| *s < 250).collect();
    let gaps = before.windows(2).filter(|w| w[1] > w[0] + 1).count();
    let duplicates = before.windows(2).filter(|w| w[1] == w[0]).count();
    let reordered = before.windows(2).filter(|w| w[1] < w[0]).count();
    println!(
        "{} records before the freeze: {gaps} gaps, {duplicates} duplicates, {reordered} reorders",
        before.len()
    );
    assert!(gaps > 5 && duplicates > 5 && reordered > 5);
    // Frozen: every record from 0.25 s on repeats the same sequence number.
    let frozen: Vec<u32> = seq.iter().copied().skip_while(|s| *s < 250).collect();
    assert!(frozen.len() > 20, "records keep coming while frozen");
    assert!(
        frozen.iter().all(|s| *s == frozen[0]),
        "frozen records repeat one sequence"
    );
}
