//! Fault injection on the robot's side and on the log, with the real processes (`holder up` in
//! lockstep on push-x): joint states repeated, out of order, jumping or paused, commands late at
//! the robot past its timeout, the enabling pedal released, the log's disk full and its folder
//! removed. Each test asserts the daemon's reaction, the detection time in control cycles, and
//! that the tool moved less than 0.5 mm after the fault with the RCM error under 1 mm (from the
//! log's ground truth, or, where the log itself is the fault, from the simulator's services
//! watched by the test).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crate::common::*;
use holderd::controller::Fault;

#[test]
fn a_repeated_joint_state_faults_at_once() {
    faulted(
        "joint state repeated (stale tick)",
        &["--js-repeat-at", "2.0"],
        Fault::JointStateOrder,
        |_| tick_at(FAULT_AT),
        1,
    );
}

#[test]
fn an_out_of_order_joint_state_faults_at_once() {
    faulted(
        "joint state out of order",
        &["--js-reorder-at", "2.0"],
        Fault::JointStateOrder,
        |_| tick_at(FAULT_AT),
        1,
    );
}

#[test]
fn a_joint_position_jump_faults_at_once() {
    faulted(
        "joint position jump (0.05 rad)",
        &["--js-jump-at", "2.0", "--js-jump-rad", "0.05"],
        Fault::JointJump,
        |_| tick_at(FAULT_AT),
        1,
    );
}

#[test]
fn a_robot_that_pauses_faults_on_its_next_joint_state() {
    // 2 s without joint states (the watchdog is 1 s in these lockstep runs, 50 ms by default):
    // the loop raises the fault, which enters the controller and the log with the next joint
    // state.
    faulted(
        "joint states paused 2 s (watchdog 1 s)",
        &["--js-pause-at", "2.0", "--js-pause-ms", "2000"],
        Fault::RobotSilent,
        |_| tick_at(FAULT_AT),
        1,
    );
}

#[test]
fn the_enabling_pedal_released_stops_co_working_and_the_arm_holds() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pedal.mcap");
    let out = up(
        &path,
        "push-x",
        &["--duration", "3"],
        &["--deadman-stop-at", "2.0"],
    );
    assert!(out.ok, "{}{}", out.stdout, out.stderr);
    assert!(out.stdout.contains("faults: none"), "{}", out.stdout);
    let log = read(&path);
    let released = tick_at(FAULT_AT);
    let held = log
        .cycles
        .iter()
        .find(|c| c.tick >= released && c.mode == 3)
        .copied()
        .expect("back to holding");
    assert!(
        log.cycles
            .iter()
            .filter(|c| c.tick > 1500 && c.tick < released)
            .all(|c| c.mode == 4),
        "co-working until the pedal is released"
    );
    assert!(
        log.cycles
            .iter()
            .filter(|c| c.tick >= held.tick)
            .all(|c| c.mode == 3)
    );
    // The pedal beats every 10 cycles; the watchdog is 200 ms = 200 cycles.
    let detection = held.tick - released;
    assert!(detection <= 200 + 10 + 1, "{detection} cycles");
    let moved = log.moved_after(held.time, tip_offset());
    let rcm = log.max_rcm_error();
    assert!(moved.0 < 5e-4 && moved.1 < 5e-4, "moved {moved:?} m");
    assert!(rcm < 1e-3, "RCM error {rcm} m");
    report(
        "enabling pedal released",
        &format!("co-working -> holding after {detection} cycles (watchdog 200 + pedal period 10)"),
        moved,
        rcm,
    );
}

/// A run whose log fails: the controller faults and holds, nothing crashes, the written part
/// reads back. The tool is watched on the simulator's own services.
fn log_fails(name: &str, sets: &[&str], remove_folder_at: Option<u64>) {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let iox = private_dir(&dir.path().join("iox"));
    let _cleanup = holder_msgs::InstanceCleanup::new(&iox);
    let logs = dir.path().join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let path = logs.join("run.mcap");
    let stop = Arc::new(AtomicBool::new(false));
    let (seen, watcher) = watch(&iox, stop.clone());
    let remover = remove_folder_at.map(|tick| {
        let (seen, logs) = (seen.clone(), logs.clone());
        std::thread::spawn(move || {
            for _ in 0..3000 {
                if seen
                    .lock()
                    .unwrap()
                    .states
                    .last()
                    .is_some_and(|s| s.0 >= tick)
                {
                    std::fs::remove_dir_all(&logs).unwrap();
                    return true;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            false
        })
    });
    let iox_arg = iox.display().to_string();
    // With the folder removed at 1.2 s, rotations (at the snapshots, every second) follow at
    // 2, 3 and 4 s: a busy machine that lets the removal slip past one still meets the next.
    let duration = if remove_folder_at.is_some() { "5" } else { "3" };
    let mut args = vec!["--duration", duration, "--iceoryx-root", &iox_arg];
    for s in sets {
        args.extend(["--set", s]);
    }
    let out = up(&path, "push-x", &args, &[]);
    stop.store(true, Ordering::Relaxed);
    watcher.join().unwrap();
    if let Some(r) = remover {
        assert!(r.join().unwrap(), "the folder was removed");
    }
    // Nothing crashed: every process ended cleanly.
    assert!(out.ok, "{}{}", out.stdout, out.stderr);
    assert!(
        out.stdout.contains(Fault::LogFailure.text()),
        "{name}: reported: {}{}",
        out.stdout,
        out.stderr
    );
    let seen = seen.lock().unwrap();
    let at = seen
        .status
        .iter()
        .find(|s| s.1 == 5)
        .copied()
        .expect("the status shows the fault");
    assert_eq!(at.2, Fault::LogFailure.code());
    // The robot kept being commanded (no silent robot, no timeout) and held.
    let after: Vec<Truth> = seen
        .truth
        .iter()
        .filter(|t| t.0 >= at.0)
        .map(|t| t.1)
        .collect();
    assert!(after.len() > 100, "the run went on after the fault");
    let moved = moved_after(&after, after[0].time, tip_offset());
    let rcm = seen
        .truth
        .iter()
        .filter(|t| t.2.is_finite())
        .map(|t| t.2)
        .fold(0.0, f64::max);
    assert!(
        moved.0 < 5e-4 && moved.1 < 5e-4,
        "{name}: moved {moved:?} m"
    );
    assert!(rcm < 1e-3, "{name}: RCM error {rcm} m");
    assert!(
        seen.states.iter().all(|s| s.1
            & (holder_msgs::joint_state_flags::COMMAND_TIMEOUT
                | holder_msgs::joint_state_flags::BRAKED)
            == 0),
        "the robot was commanded throughout"
    );
    // What was written reads back.
    let first = if remove_folder_at.is_some() {
        None
    } else {
        Some(read(&path))
    };
    if let Some(log) = &first {
        assert!(
            log.cycles.len() > 500,
            "{} cycles readable",
            log.cycles.len()
        );
    }
    report(
        name,
        &format!("{} at tick {}", Fault::LogFailure.text(), at.0),
        moved,
        rcm,
    );
}

#[test]
fn a_full_disk_faults_holds_and_keeps_what_was_written() {
    log_fails(
        "disk full (file size limit)",
        &["log.file_size_limit=300000"],
        None,
    );
}

#[test]
fn a_removed_log_folder_faults_at_the_next_rotation_and_holds() {
    log_fails("log folder removed", &["log.rotate_s=1"], Some(1200));
}

#[test]
fn commands_late_at_the_robot_past_its_timeout_fault_once_the_robot_holds() {
    // Eleven commands in a row reach the robot after its deadline. It keeps its last target for
    // its command timeout (10 cycles), then holds by itself and says so in its joint states; the
    // daemon faults on that flag. Fewer late commands are tolerated (system.rs).
    faulted(
        "11 commands in a row late at the robot (its timeout: 10 cycles)",
        &["--cmd-late-at", "2.0", "--cmd-late-cycles", "11"],
        Fault::RobotFault,
        |_| tick_at(FAULT_AT) + 10,
        2,
    );
}
