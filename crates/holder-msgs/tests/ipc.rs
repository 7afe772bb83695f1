//! Publish-subscribe through real iceoryx2, each test in its own isolated instance.
//!
//! Covers: every message type across two threads, refusal of a sample written with another
//! layout version, refusal of a service created with another type name, instance isolation,
//! the overflow behaviour of the subscriber buffer, blocking waits (also shorter than a
//! microsecond), and dead-node detection of a process killed with SIGKILL.

use std::time::{Duration, Instant};

use holder_msgs::*;

/// A test's own iceoryx2 root: a temporary folder, and the guard that removes the instance's
/// objects from /dev/shm when the test ends (the guard first, after the test's handles, then the
/// folder).
struct Root {
    _cleanup: InstanceCleanup,
    dir: tempfile::TempDir,
}

impl Root {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        Self {
            _cleanup: InstanceCleanup::new(dir.path()),
            dir,
        }
    }
}

impl std::ops::Deref for Root {
    type Target = tempfile::TempDir;
    fn deref(&self) -> &tempfile::TempDir {
        &self.dir
    }
}

fn config(root: &tempfile::TempDir, node: &str) -> IpcConfig {
    IpcConfig::isolated(root.path(), "test", node)
}

/// Sends `msg` from a second thread (with its own node) and receives it here.
fn round_trip<T: Message + PartialEq + Send>(
    root: &tempfile::TempDir,
    service: fn(&ServiceNames) -> String,
    msg: T,
) -> T {
    let ipc = Ipc::open(config(root, "receiver")).unwrap();
    let mut sub = ipc.subscriber::<T>(&service(ipc.names())).unwrap();
    let cfg = config(root, "sender");
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let sender = std::thread::spawn(move || {
        let ipc = Ipc::open(cfg).unwrap();
        let mut publisher = ipc.publisher::<T>(&service(ipc.names())).unwrap();
        let seq = publisher.send(&msg).unwrap();
        let _ = done_rx.recv_timeout(Duration::from_secs(10));
        seq
    });
    let got = sub
        .wait(Duration::from_secs(5))
        .unwrap()
        .expect("no sample within 5 s");
    done_tx.send(()).unwrap();
    assert_eq!(sender.join().unwrap(), 1);
    assert_eq!(got.header().seq, 1);
    assert!(got.header().stamp_ns > 0);
    got
}

#[test]
fn every_message_type_crosses_threads() {
    let root = Root::new();

    let mut w = WrenchSample::new([1.5, -2.25, 9.81], [0.125, -0.5, 0.0625]);
    w.counts = [1_500_000, -2_250_000, 9_810_000, 125_000, -500_000, 62_500];
    w.rdt_sequence = 77;
    w.flags = wrench_flags::GAP;
    w.lost_total = 3;
    let got = round_trip(&root, ServiceNames::wrench, w);
    assert_eq!(got.force, w.force);
    assert_eq!(got.counts, w.counts);
    assert_eq!(
        (got.rdt_sequence, got.flags, got.lost_total),
        (77, wrench_flags::GAP, 3)
    );

    let mut s = JointState::new(6, JointCommandMode::Torque);
    s.tick = 1234;
    s.position[..6].copy_from_slice(&[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
    s.torque[1] = -76.0;
    s.flags = joint_state_flags::SIMULATED;
    let got = round_trip(&root, ServiceNames::joint_state, s);
    assert_eq!(got.positions(), &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
    assert_eq!((got.tick, got.torque[1]), (1234, -76.0));
    assert_eq!(got.mode(), Ok(JointCommandMode::Torque));

    let c = JointCommand::position(1234, &[0.0, -1.0, 1.0, 0.0, 0.5, 0.0], &[]).unwrap();
    let got = round_trip(&root, ServiceNames::joint_command, c);
    assert_eq!((got.tick, got.n, got.values[1]), (1234, 6, -1.0));

    let mut st = ControllerStatus::new(ControllerState::Holding, ControlLevel::Command);
    st.rcm_error_m = 0.0004;
    st.compute.p99_ns = 41_000;
    let got = round_trip(&root, ServiceNames::status, st);
    assert_eq!(got.state(), Ok(ControllerState::Holding));
    assert_eq!((got.rcm_error_m, got.compute.p99_ns), (0.0004, 41_000));

    let mut rq = OperatorRequest::new(OperatorAction::RegisterPivot, 9);
    rq.arg = [0.01, 0.0, 0.0, 0.0];
    let got = round_trip(&root, ServiceNames::request, rq);
    assert_eq!(got.action(), Ok(OperatorAction::RegisterPivot));
    assert_eq!((got.client_id, got.arg[0]), (9, 0.01));

    let mut rp = OperatorReply::new(&rq, false, 4);
    rp.set_message("enable refused: load 3.1 N above 2.0 N")
        .unwrap();
    let got = round_trip(&root, ServiceNames::reply, rp);
    assert_eq!(got.message(), Ok("enable refused: load 3.1 N above 2.0 N"));
    assert!(!got.is_ok());

    let dm = OperatorRequest::new(OperatorAction::Deadman, 2);
    let got = round_trip(&root, ServiceNames::deadman, dm);
    assert_eq!(got.action(), Ok(OperatorAction::Deadman));

    let mut t = SimTruth::new(55);
    t.body_wall_force = [0.0, 2.5, 0.0];
    t.tool_pose = [0.1, 0.45, 0.5, 0.0, 0.0, 0.0, 1.0];
    let got = round_trip(&root, ServiceNames::sim_truth, t);
    assert_eq!(
        (got.tick, got.body_wall_force[1], got.tool_pose[1]),
        (55, 2.5, 0.45)
    );
}

/// The same type name and size as [`WrenchSample`], so iceoryx2 connects it, but written by a
/// "build" whose header says layout version 2.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("holder.v1.WrenchSample")]
#[repr(C)]
struct ForeignWrench {
    header: Header,
    body: [u8; 112],
}

impl Message for ForeignWrench {
    const KIND: MessageKind = MessageKind::WrenchSample;
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn validate(&self) -> Result<(), MsgError> {
        Ok(())
    }
}

#[test]
fn a_sample_of_another_layout_version_is_refused() {
    assert_eq!(
        core::mem::size_of::<ForeignWrench>(),
        core::mem::size_of::<WrenchSample>()
    );
    let root = Root::new();
    let ipc = Ipc::open(config(&root, "node")).unwrap();
    let name = ipc.names().wrench();
    let mut sub = ipc.subscriber::<WrenchSample>(&name).unwrap();
    let mut foreign = ipc.publisher::<ForeignWrench>(&name).unwrap();
    let mut header = Header::new(MessageKind::WrenchSample);
    header.layout_version = 2;
    foreign
        .send(&ForeignWrench {
            header,
            body: [0xAB; 112],
        })
        .unwrap();
    let err = sub.recv().unwrap_err();
    match &err {
        IpcError::Invalid { source, .. } => assert_eq!(
            *source,
            MsgError::LayoutVersion {
                expected: 1,
                found: 2
            }
        ),
        other => panic!("unexpected error {other:?}"),
    }
    let text = err.to_string();
    assert!(text.contains("layout version 2"), "{text}");
    assert!(text.contains("test/wrench"), "{text}");
    assert_eq!(sub.refused(), 1);
    // The refused sample was consumed; a valid one after it is delivered.
    let mut good = ipc.publisher::<WrenchSample>(&name).unwrap();
    good.send(&WrenchSample::new([1.0, 0.0, 0.0], [0.0; 3]))
        .unwrap();
    assert_eq!(sub.recv().unwrap().unwrap().force[0], 1.0);
}

/// A type that a build with layout version 2 would register.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("holder.v2.WrenchSample")]
#[repr(C)]
struct WrenchV2 {
    header: Header,
    body: [u8; 112],
}

impl Message for WrenchV2 {
    const KIND: MessageKind = MessageKind::WrenchSample;
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn validate(&self) -> Result<(), MsgError> {
        Ok(())
    }
}

#[test]
fn a_service_of_another_type_name_is_refused_at_open() {
    let root = Root::new();
    let ipc = Ipc::open(config(&root, "node")).unwrap();
    let name = ipc.names().wrench();
    let _v2 = ipc.publisher::<WrenchV2>(&name).unwrap();
    let err = ipc.subscriber::<WrenchSample>(&name).err().unwrap();
    assert!(
        matches!(
            err,
            IpcError::IncompatibleLayout {
                type_name: "holder.v1.WrenchSample",
                ..
            }
        ),
        "{err:?}"
    );
    assert!(err.to_string().contains("different message layout"));
}

#[test]
fn instances_with_different_roots_do_not_meet() {
    let a = Root::new();
    let b = Root::new();
    let ipc_a = Ipc::open(config(&a, "a")).unwrap();
    let ipc_b = Ipc::open(config(&b, "b")).unwrap();
    let mut sub_b = ipc_b
        .subscriber::<JointState>(&ipc_b.names().joint_state())
        .unwrap();
    let mut sub_a = ipc_a
        .subscriber::<JointState>(&ipc_a.names().joint_state())
        .unwrap();
    let mut pub_a = ipc_a
        .publisher::<JointState>(&ipc_a.names().joint_state())
        .unwrap();
    pub_a
        .send(&JointState::new(6, JointCommandMode::Hold))
        .unwrap();
    assert!(sub_a.recv().unwrap().is_some());
    assert!(sub_b.wait(Duration::from_millis(50)).unwrap().is_none());
}

#[test]
fn a_slow_subscriber_keeps_the_newest_samples() {
    let root = Root::new();
    let ipc = Ipc::open(config(&root, "node")).unwrap();
    let name = ipc.names().joint_state();
    let mut sub = ipc.subscriber::<JointState>(&name).unwrap();
    let mut publisher = ipc.publisher::<JointState>(&name).unwrap();
    for tick in 1..=10u64 {
        let mut s = JointState::new(6, JointCommandMode::Position);
        s.tick = tick;
        publisher.send(&s).unwrap();
    }
    let mut seen = Vec::new();
    while let Some(s) = sub.recv().unwrap() {
        seen.push((s.header.seq, s.tick));
    }
    let expected: Vec<(u64, u64)> = (11 - SUBSCRIBER_BUFFER as u64..=10)
        .map(|k| (k, k))
        .collect();
    assert_eq!(seen, expected);

    for tick in 11..=13u64 {
        let mut s = JointState::new(6, JointCommandMode::Position);
        s.tick = tick;
        publisher.send(&s).unwrap();
    }
    assert_eq!(sub.drain_latest().unwrap().map(|s| s.tick), Some(13));
    assert_eq!(sub.recv().unwrap(), None);
}

#[test]
fn wait_times_out_and_wakes_on_a_sample() {
    let root = Root::new();
    let ipc = Ipc::open(config(&root, "node")).unwrap();
    let name = ipc.names().joint_state();
    let mut sub = ipc.subscriber::<JointState>(&name).unwrap();
    let t0 = Instant::now();
    assert!(sub.wait(Duration::from_millis(30)).unwrap().is_none());
    let waited = t0.elapsed();
    assert!(waited >= Duration::from_millis(30), "{waited:?}");
    assert!(waited < Duration::from_millis(500), "{waited:?}");

    let cfg = config(&root, "robot");
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let robot = std::thread::spawn(move || {
        let ipc = Ipc::open(cfg).unwrap();
        let mut publisher = ipc
            .publisher::<JointState>(&ipc.names().joint_state())
            .unwrap();
        std::thread::sleep(Duration::from_millis(50));
        publisher
            .send(&JointState::new(6, JointCommandMode::Hold))
            .unwrap();
        let _ = done_rx.recv_timeout(Duration::from_secs(10));
    });
    let t0 = Instant::now();
    let got = sub.wait(Duration::from_secs(5)).unwrap();
    let woke_after = t0.elapsed();
    done_tx.send(()).unwrap();
    robot.join().unwrap();
    assert!(got.is_some());
    assert!(woke_after < Duration::from_secs(2), "{woke_after:?}");
}

#[test]
fn a_wait_shorter_than_a_microsecond_times_out() {
    // iceoryx2 passes the timeout to the socket in whole microseconds, where zero means "no
    // timeout": without a floor such a wait would block until the next notification.
    let root = Root::new();
    let cfg = config(&root, "node");
    let (tx, rx) = std::sync::mpsc::channel();
    // In a thread of its own, so that a wait that never returns fails the test instead of
    // hanging it.
    std::thread::spawn(move || {
        let ipc = Ipc::open(cfg).unwrap();
        let listener = ipc.listener("test/short").unwrap();
        let _notifier = ipc.notifier("test/short").unwrap();
        let mut sub = ipc
            .subscriber::<JointState>(&ipc.names().joint_state())
            .unwrap();
        let mut results = Vec::new();
        for nanos in [0, 1, 500, 999] {
            let t0 = Instant::now();
            let woke = listener.wait(Duration::from_nanos(nanos)).unwrap();
            results.push((woke, t0.elapsed()));
        }
        for nanos in [1, 999, 1500] {
            let t0 = Instant::now();
            let got = sub.wait(Duration::from_nanos(nanos)).unwrap();
            results.push((got.is_some(), t0.elapsed()));
        }
        let _ = tx.send(results);
    });
    let results = rx
        .recv_timeout(Duration::from_secs(10))
        .expect("every short wait returns");
    assert_eq!(results.len(), 7);
    for (woke, took) in results {
        assert!(!woke);
        assert!(took < Duration::from_secs(1), "{took:?}");
    }
}

#[test]
fn an_invalid_message_is_not_sent() {
    let root = Root::new();
    let ipc = Ipc::open(config(&root, "node")).unwrap();
    let mut publisher = ipc
        .publisher::<JointCommand>(&ipc.names().joint_command())
        .unwrap();
    let mut cmd = JointCommand::hold(1, 6);
    cmd.n = 12;
    assert!(matches!(
        publisher.send(&cmd),
        Err(IpcError::Invalid {
            source: MsgError::TooManyJoints { n: 12, max: 8 },
            ..
        })
    ));
    assert_eq!(publisher.last_seq(), 0);
}

#[test]
fn a_bad_prefix_is_refused_at_open() {
    let root = Root::new();
    let err = Ipc::open(IpcConfig::isolated(root.path(), "bad prefix", "n")).unwrap_err();
    assert!(matches!(err, IpcError::InvalidPrefix { .. }), "{err:?}");
}

const CHILD_ENV: &str = "HOLDER_MSGS_TEST_CHILD_ROOT";

/// Runs only as the child process of the tests that kill a peer (`doomed_child`): opens a node
/// named `doomed` with a publisher and waits to be killed.
#[test]
fn child_process_entry() {
    let Ok(root) = std::env::var(CHILD_ENV) else {
        return;
    };
    quiet_ipc_logging();
    let ipc = Ipc::open(IpcConfig::isolated(root, "test", "doomed")).unwrap();
    let _publisher = ipc
        .publisher::<WrenchSample>(&ipc.names().wrench())
        .unwrap();
    println!("CHILD READY");
    std::thread::sleep(Duration::from_secs(60));
}

#[test]
fn a_killed_peer_is_seen_dead_and_cleaned_up() {
    let root = Root::new();
    let ipc = Ipc::open(config(&root, "watcher")).unwrap();
    assert_eq!(ipc.peer_state("doomed").unwrap(), PeerState::Absent);

    let mut child = doomed_child(&root);
    assert_eq!(ipc.peer_state("doomed").unwrap(), PeerState::Alive);
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(ipc.peer_state("doomed").unwrap(), PeerState::Dead);

    let report = ipc.cleanup_dead_nodes().unwrap();
    assert_eq!(
        report,
        CleanupReport {
            removed: 1,
            failed: 0
        }
    );
    assert_eq!(ipc.peer_state("doomed").unwrap(), PeerState::Absent);
    // The service the dead node held is usable again.
    let mut publisher = ipc
        .publisher::<WrenchSample>(&ipc.names().wrench())
        .unwrap();
    publisher.send(&WrenchSample::default()).unwrap();
}

/// A child process with a node named `doomed` and a publisher, once its ports exist: a process
/// killed in the middle of creating a service can leave resources that iceoryx2 reports as
/// inconsistent instead of stale.
fn doomed_child(root: &Root) -> std::process::Child {
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_process_entry",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, root.path())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    while !line.contains("CHILD READY") {
        line.clear();
        let n = std::io::BufRead::read_line(&mut stdout, &mut line).unwrap();
        assert!(n > 0, "child exited before it was ready");
    }
    child
}

/// Polls `f` every 5 ms for up to 10 s; whether it became true.
fn eventually(mut f: impl FnMut() -> bool) -> bool {
    let until = Instant::now() + Duration::from_secs(10);
    while Instant::now() < until {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

#[test]
fn a_watched_peer_is_seen_alive_then_dead_once_and_its_resources_are_removed() {
    let root = Root::new();
    let ipc = Ipc::open(config(&root, "watcher")).unwrap();
    let period = Duration::from_millis(20);
    let watch = ipc.watch_peers(&["doomed", "never"], period).unwrap();
    assert!(eventually(|| watch.listings() >= 1));
    assert_eq!(watch.state(0), Some(PeerState::Absent));
    assert_eq!(watch.state(1), Some(PeerState::Absent));
    assert_eq!(watch.state(2), None, "past the names");

    let mut child = doomed_child(&root);
    assert!(eventually(|| watch.state(0) == Some(PeerState::Alive)));
    assert_eq!(watch.deaths(0), 0);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(eventually(|| watch.deaths(0) >= 1), "the death is seen");
    // The watch removed what the dead node held: the next listings find no node of that name,
    // and the death is counted once.
    assert!(eventually(|| watch.state(0) == Some(PeerState::Absent)));
    let after = watch.listings();
    assert!(eventually(|| watch.listings() >= after + 3));
    assert_eq!(watch.deaths(0), 1);
    assert_eq!(watch.state(1), Some(PeerState::Absent));
    assert_eq!(watch.deaths(1), 0);
    assert_eq!(ipc.peer_state("doomed").unwrap(), PeerState::Absent);
    // The service the dead node held is usable again.
    let mut publisher = ipc
        .publisher::<WrenchSample>(&ipc.names().wrench())
        .unwrap();
    publisher.send(&WrenchSample::default()).unwrap();

    // Dropping the watch stops its thread at once, in the middle of its wait.
    let stopped_at = Instant::now();
    drop(watch);
    assert!(stopped_at.elapsed() < Duration::from_secs(1));
}

/// The names in /dev/shm that start with `prefix`.
fn shm_objects(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

#[test]
fn an_ended_instance_leaves_nothing_in_dev_shm_once_removed() {
    let root = tempfile::tempdir().unwrap();
    let prefix = instance_prefix(root.path()).unwrap();
    let other = tempfile::tempdir().unwrap();
    let other_ipc = Ipc::open(config(&other, "bystander")).unwrap();
    let _other_pub = other_ipc
        .publisher::<WrenchSample>(&other_ipc.names().wrench())
        .unwrap();
    {
        let ipc = Ipc::open(config(&root, "a")).unwrap();
        let mut publisher = ipc
            .publisher::<WrenchSample>(&ipc.names().wrench())
            .unwrap();
        let mut sub = ipc
            .subscriber::<WrenchSample>(&ipc.names().wrench())
            .unwrap();
        publisher.send(&WrenchSample::default()).unwrap();
        assert!(sub.wait(Duration::from_secs(5)).unwrap().is_some());
    }
    // iceoryx2 leaves at least the instance's node counter behind.
    let left = shm_objects(&prefix);
    assert!(!left.is_empty(), "iceoryx2 left nothing to remove");
    let removed = remove_instance_objects(root.path()).unwrap();
    assert_eq!(removed as usize, left.len(), "{left:?}");
    assert!(shm_objects(&prefix).is_empty());
    // Another instance, still running, keeps its objects.
    let other_prefix = instance_prefix(other.path()).unwrap();
    assert!(!shm_objects(&other_prefix).is_empty());
    drop(_other_pub);
    drop(other_ipc);
    remove_instance_objects(other.path()).unwrap();
}

#[test]
fn the_clean_up_guard_removes_an_instance_after_its_handles_and_before_its_folder() {
    let root = tempfile::tempdir().unwrap();
    let prefix = instance_prefix(root.path()).unwrap();
    {
        let _cleanup = InstanceCleanup::new(root.path());
        let ipc = Ipc::open(config(&root, "guarded")).unwrap();
        let mut publisher = ipc
            .publisher::<WrenchSample>(&ipc.names().wrench())
            .unwrap();
        publisher.send(&WrenchSample::default()).unwrap();
        assert!(!shm_objects(&prefix).is_empty(), "the instance has objects");
        // Dropped in reverse order: the publisher, the instance, then the guard.
    }
    assert!(
        shm_objects(&prefix).is_empty(),
        "{:?}",
        shm_objects(&prefix)
    );
    assert!(root.path().exists(), "the folder is the caller's to remove");
    // A root that never existed is no error.
    drop(InstanceCleanup::new(&root.path().join("never-made")));
}
