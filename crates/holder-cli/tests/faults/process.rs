//! Processes killed with SIGKILL, with the real processes started one by one (`holder daemon`,
//! `holder ft`, `holder sim`) on their own iceoryx2 instance and loopback port: the sensor
//! driver killed mid-push and restarted, the simulator (the robot) killed, and holderd killed
//! while logging. Each test asserts the reaction of the survivors and the bounds from the log
//! or from the robot's own services.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::common::*;
use holder_msgs::joint_state_flags as jf;
use holderd::controller::Fault;

#[test]
fn a_killed_sensor_driver_faults_and_co_working_resumes_only_after_reset_and_tare() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = push_scenario(dir.path(), 30.0);
    let mut sys = System::start(
        dir.path(),
        &[
            "procedure.pairing=\"lockstep\"",
            "procedure.joint_state_timeout_ms=300",
        ],
    );
    let stop = Arc::new(AtomicBool::new(false));
    let (seen, watcher) = watch(&sys.iox, stop.clone());
    sys.start_sim(&scenario, "lockstep", 1000.0, &[]);
    until_tick(&seen, tick_at(FAULT_AT));
    kill9(&mut sys.ft);
    assert!(
        sys.wait_daemon("peer holder-ft died", Duration::from_secs(10)),
        "the dead driver is reported: {}",
        sys.daemon_text()
    );
    // The watchdog or the node list, whichever sees it first.
    let fault = sys.status().fault;
    assert!(
        [Fault::SensorStale.code(), Fault::PeerDead.code()].contains(&fault),
        "fault {fault}"
    );
    sys.restart_ft();
    std::thread::sleep(Duration::from_millis(500));
    // The sensor is back, but the holder stays in its fault until an explicit reset, and
    // co-working needs a new registration and a tare.
    let (ok, text) = sys.ctl("enable", 0.0);
    assert!(!ok && text.contains("reset first"), "{text}");
    assert_eq!(sys.status().state, 5);
    assert!(sys.ctl("reset", 0.0).0);
    assert!(sys.ctl("register", 0.08).0);
    let (ok, text) = sys.ctl("enable", 0.0);
    assert!(!ok && text.contains("tare first"), "{text}");
    assert!(sys.ctl("tare", 0.0).0);
    let (ok, text) = sys.ctl("enable", 0.0);
    assert!(ok, "co-working after reset and tare: {text}");
    assert_eq!(sys.status().state, 4);
    let resumed_at = seen.lock().unwrap().states.last().unwrap().0;
    until_tick(&seen, resumed_at + 200);
    assert_eq!(
        sys.status().state,
        4,
        "co-working goes on with the new driver"
    );
    // End: the operator shuts the daemon down (it holds and closes its log), then the robot.
    assert!(sys.ctl("shutdown", 0.0).0);
    let status = wait(&mut sys.daemon, Duration::from_secs(15));
    assert!(status.success(), "holderd ended with {status}");
    stop.store(true, Ordering::Relaxed);
    watcher.join().unwrap();

    let log = read(&sys.log);
    assert!(log.complete);
    let at = log.fault().expect("faulted");
    assert_eq!(at.fault, fault);
    // The last cycle that got a new sample before the fault.
    let last_new = log
        .cycles
        .windows(2)
        .filter(|w| w[1].tick <= at.tick && w[1].wseq > w[0].wseq)
        .map(|w| w[1].tick)
        .next_back()
        .unwrap();
    let detection = at.tick - last_new;
    let watchdog = u64::from(holderd::controller::Settings::default().wrench_timeout_cycles);
    assert!(detection <= watchdog + 1, "{detection} cycles");
    // The hold lasts until the reset; the tool stays put while the hand still pushes.
    let reset = log
        .cycles
        .iter()
        .find(|c| c.tick > at.tick && c.mode != 5)
        .copied()
        .unwrap();
    let held: Vec<Truth> = log
        .truth
        .iter()
        .copied()
        .filter(|t| t.time >= at.time && t.time < reset.time)
        .collect();
    assert!(held.len() > 100, "held for {} cycles", held.len());
    let moved = moved_after(&held, at.time, tip_offset());
    let rcm = log.max_rcm_error();
    assert!(moved.0 < 5e-4 && moved.1 < 5e-4, "moved {moved:?} m");
    assert!(rcm < 1e-3, "RCM error {rcm} m");
    assert!(
        log.cycles
            .iter()
            .any(|c| c.tick > reset.tick && c.mode == 4),
        "co-working again after the reset"
    );
    report(
        "sensor driver SIGKILL, restarted",
        &format!(
            "{} after {detection} cycles (bound {}); dead peer reported; reset, register, tare to resume",
            holderd::controller::Fault::from_code(fault).unwrap().text(),
            watchdog + 1
        ),
        moved,
        rcm,
    );
}

#[test]
fn a_killed_robot_faults_the_daemon_which_keeps_running_and_closes_its_log() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = push_scenario(dir.path(), 30.0);
    let mut sys = System::start(
        dir.path(),
        &[
            "procedure.pairing=\"lockstep\"",
            "procedure.joint_state_timeout_ms=300",
        ],
    );
    let stop = Arc::new(AtomicBool::new(false));
    let (seen, watcher) = watch(&sys.iox, stop.clone());
    sys.start_sim(&scenario, "lockstep", 1000.0, &[]);
    until_tick(&seen, tick_at(FAULT_AT));
    let killed = Instant::now();
    kill9(sys.sim.as_mut().unwrap());
    // The status turns to a fault at once: a silent robot (the joint-state watchdog) or a dead
    // peer (the node list, looked at every 250 ms), whichever the loop sees first.
    let until = Instant::now() + Duration::from_secs(5);
    let fault = loop {
        if let Some(s) = seen.lock().unwrap().status.last()
            && s.1 == 5
        {
            break s.2;
        }
        assert!(Instant::now() < until, "{}", sys.daemon_text());
        std::thread::sleep(Duration::from_millis(1));
    };
    let detected_ms = killed.elapsed().as_secs_f64() * 1e3;
    assert!(
        [Fault::RobotSilent.code(), Fault::PeerDead.code()].contains(&fault),
        "fault {fault}"
    );
    assert!(
        sys.wait_daemon("peer holder-sim died", Duration::from_secs(10)),
        "{}",
        sys.daemon_text()
    );
    // The robot watchdog is 300 ms here (a lockstep run on a busy machine can stall longer
    // than the default 50 ms), the node list is looked at every 250 ms.
    assert!(detected_ms < 300.0 + 20.0 + 300.0, "{detected_ms} ms");
    let text = Fault::from_code(fault).unwrap().text();
    let exit = sys.stop_daemon();
    assert!(exit.success(), "holderd ended with {exit}");
    stop.store(true, Ordering::Relaxed);
    watcher.join().unwrap();
    let log = read(&sys.log);
    assert!(log.complete, "the log was closed cleanly");
    assert!(log.cycles.len() >= 1900);
    assert!(
        sys.daemon_text().contains(&format!("faults: {text}")),
        "{}",
        sys.daemon_text()
    );
    println!(
        "FAULT | simulator (robot) SIGKILL | {text} after {detected_ms:.0} ms; dead peer reported; log closed | - | -"
    );
}

#[test]
fn a_killed_daemon_lets_the_robot_brake_and_its_log_recovers_to_the_last_chunk() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = push_scenario(dir.path(), 30.0);
    let rate = 1000.0;
    let mut sys = System::start(dir.path(), &[&format!("robot.rate_hz={rate}")]);
    let stop = Arc::new(AtomicBool::new(false));
    let (seen, watcher) = watch(&sys.iox, stop.clone());
    sys.start_sim(&scenario, "realtime", rate, &[]);
    let at = (FAULT_AT * rate) as u64;
    until_tick(&seen, at);
    kill9(&mut sys.daemon);
    let last_status = seen
        .lock()
        .unwrap()
        .status
        .last()
        .map(|s| s.0)
        .expect("the daemon ran");
    // The servo's command timeout (10 ms) holds, its brake timeout (0.5 s) brakes.
    until_tick(&seen, last_status + (1.0 * rate) as u64);
    stop.store(true, Ordering::Relaxed);
    watcher.join().unwrap();
    let seen = seen.lock().unwrap();
    // The first joint state with `flag` after the daemon's last status, as the tick interval
    // it lies in: the test's subscriber may miss joint states on a busy machine (the flags,
    // once set, stay set).
    let first = |flag: u32| {
        let i = seen
            .states
            .iter()
            .position(|s| s.0 > last_status && s.1 & flag != 0)
            .expect("flag seen");
        let before = if i > 0 { seen.states[i - 1].0 } else { 0 };
        (before + 1, seen.states[i].0)
    };
    // The servo's own timeouts, counted from the daemon's last command (the newest the test saw
    // on the command service, the answer to the joint state of that tick): the hold comes
    // 11 cycles after it (the first cycle silent for more than 10 ms), the brakes 501 cycles
    // after it, each one cycle later when the rounding of the robot's clock puts the silence a
    // hair under its bound. The flags show in the interval of ticks the test saw them in.
    let last_command = seen.last_command.expect("the daemon commanded the robot");
    assert!(
        last_command >= last_status,
        "command {last_command}, status {last_status}"
    );
    let (tl, tu) = first(jf::COMMAND_TIMEOUT);
    let (bl, bu) = first(jf::BRAKED);
    assert!(
        tl <= last_command + 12 && last_command + 11 <= tu,
        "hold on timeout in ticks {tl}..={tu}, the daemon's last command at {last_command}"
    );
    assert!(
        bl <= last_command + 502 && last_command + 501 <= bu,
        "brakes in ticks {bl}..={bu}, the daemon's last command at {last_command}"
    );
    let truth: Vec<Truth> = seen.truth.iter().map(|t| t.1).collect();
    let kill_time = seen
        .truth
        .iter()
        .find(|t| t.0 >= last_command)
        .unwrap()
        .1
        .time;
    let moved = moved_after(&truth, kill_time, tip_offset());
    let rcm = seen
        .truth
        .iter()
        .filter(|t| t.2.is_finite())
        .map(|t| t.2)
        .fold(0.0, f64::max);
    // Nothing commands the arm any more: it settles on its last target for the servo's own
    // 10 ms timeout, holds, and the brakes engage where it holds.
    assert!(moved.0 < 5e-4 && moved.1 < 5e-4, "moved {moved:?} m");
    assert!(rcm < 1e-3, "RCM error {rcm} m");

    // The log of a killed daemon: recovered up to its last closed chunk.
    let log = read(&sys.log);
    assert!(!log.complete, "a killed writer leaves no footer");
    let logged = log.cycles.iter().map(|c| c.tick).max().unwrap();
    let lost_s = (last_status - logged) as f64 / rate;
    assert!(lost_s <= 1.0, "lost {lost_s} s of log");
    let report_replay = holder_replay::replay(&sys.log, &holder_replay::ReplayOptions::default())
        .expect("the recovered log replays");
    assert!(report_replay.all_matched(), "{}", report_replay.render());
    assert!(
        report_replay.steps as f64 > 1.0 * rate,
        "{} steps replayed",
        report_replay.steps
    );
    report(
        "holderd SIGKILL",
        &format!(
            "robot holds 11 to 12 cycles after the last command (seen in {}..={}), brakes 501 to 502 after it (seen in {}..={}); log recovered, {:.2} s lost, replays bit-exact",
            tl - last_command,
            tu - last_command,
            bl - last_command,
            bu - last_command,
            lost_s
        ),
        moved,
        rcm,
    );
}

/// A second `holder daemon` with `config`: its exit status and what it printed, or `None` when
/// it still runs after `within` (it is then stopped).
fn second_daemon(config: &std::path::Path, within: Duration) -> Option<(bool, String)> {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_holder"))
        .args(["daemon", "--config"])
        .arg(config)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let until = Instant::now() + within;
    while Instant::now() < until {
        if let Some(status) = child.try_wait().unwrap() {
            let mut text = String::new();
            use std::io::Read;
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut text)
                .unwrap();
            return Some((status.success(), text));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    kill9(&mut child);
    None
}

#[test]
fn a_second_daemon_on_the_instance_or_the_log_is_refused_naming_the_first() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let mut sys = System::start(dir.path(), &[]);
    let first = sys.daemon.id();
    let effective = std::fs::read_to_string(dir.path().join("holderd.toml")).unwrap();
    let base =
        holderd::config::Loaded::from_str(&effective, &dir.path().join("holderd.toml")).unwrap();
    let q = |p: &std::path::Path| format!("{:?}", p.display().to_string());
    let write = |name: &str, sets: &[String]| {
        let path = dir.path().join(name);
        std::fs::write(&path, base.with_overrides(sets).unwrap().effective_toml()).unwrap();
        path
    };
    let other_logs = private_dir(&dir.path().join("other-logs"));
    let other_iox = private_dir(&dir.path().join("other-iox"));
    // The same instance, another log folder: it would command the same robot.
    let same_instance = write(
        "same-instance.toml",
        &[format!("log.dir={}", q(&other_logs))],
    );
    // Another instance, the same log: it would truncate the first one's file.
    let same_log = write("same-log.toml", &[format!("ipc.root={}", q(&other_iox))]);
    for (what, config) in [("instance", &same_instance), ("log", &same_log)] {
        let (ok, text) = second_daemon(config, Duration::from_secs(20))
            .unwrap_or_else(|| panic!("a second daemon on the same {what} kept running"));
        assert!(!ok, "same {what}: exit status success");
        assert!(
            text.contains("another holderd") && text.contains(&format!("process {first}")),
            "same {what}: the refusal names the first daemon (pid {first}): {text}"
        );
    }
    // The first one is untouched.
    assert!(
        sys.daemon.try_wait().unwrap().is_none(),
        "the first daemon still runs"
    );
    // Killed, it holds nothing: a new daemon on the same instance and log comes up (its node
    // alive in the instance) and stays up.
    kill9(&mut sys.daemon);
    let mut third = std::process::Command::new(env!("CARGO_BIN_EXE_holder"))
        .args(["daemon", "--config"])
        .arg(dir.path().join("holderd.toml"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let ipc = holder_msgs::Ipc::open(holder_msgs::IpcConfig::isolated(
        &sys.iox,
        "holder",
        "lock-test-watch",
    ))
    .unwrap();
    let until = Instant::now() + Duration::from_secs(20);
    let alive = loop {
        let pids = ipc.other_live_nodes("holderd").unwrap();
        if pids.contains(&third.id()) {
            break true;
        }
        if Instant::now() > until || third.try_wait().unwrap().is_some() {
            break false;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(300));
    let still = third.try_wait().unwrap().is_none();
    kill9(&mut third);
    assert!(
        alive && still,
        "after the first was killed a new daemon on its instance and log runs"
    );
}

#[test]
fn on_sigterm_the_daemons_hold_reaches_the_robot_before_its_command_timeout() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = push_scenario(dir.path(), 30.0);
    let rate = 1000.0;
    let mut sys = System::start(dir.path(), &[&format!("robot.rate_hz={rate}")]);
    let stop = Arc::new(AtomicBool::new(false));
    let (seen, watcher) = watch(&sys.iox, stop.clone());
    sys.start_sim(&scenario, "realtime", rate, &[]);
    // Co-working, the arm in position mode, then SIGTERM.
    until_tick(&seen, (FAULT_AT * rate) as u64);
    let position = holder_msgs::JointCommandMode::Position as u32;
    assert_eq!(
        seen.lock().unwrap().modes.last().map(|m| m.1),
        Some(position),
        "the robot runs in position mode before the shutdown"
    );
    let status = sys.stop_daemon();
    assert!(status.success(), "holderd stopped cleanly: {status:?}");
    let text = sys.daemon_text();
    let answered: u64 = text
        .split("hold commanded (answering tick ")
        .nth(1)
        .and_then(|t| t.split(')').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("the daemon says which tick its hold answers: {text}"));
    until_tick(&seen, answered + 50);
    stop.store(true, Ordering::Relaxed);
    watcher.join().unwrap();
    let seen = seen.lock().unwrap();
    let hold = holder_msgs::JointCommandMode::Hold as u32;
    let first_hold = seen
        .modes
        .iter()
        .position(|m| m.0 > answered && m.1 == hold)
        .expect("the robot holds");
    let (tick, _) = seen.modes[first_hold];
    let flags = seen.states[first_hold].1;
    // The hold answers a fresh tick, so the robot takes it at once: in Hold from the next
    // cycle, not after its own 10-cycle command timeout (which the old hold, answering a tick
    // already answered, waited for).
    assert_eq!(
        flags & jf::COMMAND_TIMEOUT,
        0,
        "in Hold at tick {tick} by the timeout, not by the daemon's hold of tick {answered}"
    );
    assert!(
        tick <= answered + 2,
        "in Hold at tick {tick}, the hold answered tick {answered}"
    );
    assert!(
        seen.states
            .iter()
            .all(|s| s.0 <= answered || s.1 & jf::COMMAND_REFUSED == 0),
        "the hold was not refused"
    );
}

/// The process id of the sensor driver `holder up` started on the instance `iox`.
fn driver_of(iox: &std::path::Path) -> Option<i32> {
    let iox = iox.display().to_string();
    std::fs::read_dir("/proc").ok()?.find_map(|e| {
        let pid: i32 = e.ok()?.file_name().to_str()?.parse().ok()?;
        let raw = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
        let words: Vec<String> = raw
            .split(|&b| b == 0)
            .map(|w| String::from_utf8_lossy(w).into_owned())
            .collect();
        (words.get(1).is_some_and(|w| w == "ft") && words.contains(&iox)).then_some(pid)
    })
}

/// Starts `holder up` in real time on `scenario` (its iceoryx2 root and log under `run`) and
/// SIGKILLs its sensor driver mid-push, in co-working. Returns the running supervisor, the
/// root, the log and the tick of the last status before the kill; or the fault that fired before
/// the injection (the supervisor then stopped).
#[allow(
    clippy::zombie_processes,
    reason = "the running supervisor is returned to the caller, which waits for it"
)]
fn kill_the_driver_mid_push(
    scenario: &Path,
    run: &Path,
) -> Result<(std::process::Child, PathBuf, PathBuf, u64), String> {
    let iox = private_dir(&run.join("iox"));
    let log_path = run.join("up.mcap");
    let mut up = std::process::Command::new(env!("CARGO_BIN_EXE_holder"))
        .current_dir(root())
        .args(["up", "--mode", "realtime", "--scenario"])
        .arg(scenario)
        .arg("--log")
        .arg(&log_path)
        .arg("--iceoryx-root")
        .arg(&iox)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let target = holder_cli::ctl::Target {
        prefix: "holder".into(),
        root: Some(iox.clone()),
    };
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        if Instant::now() > until {
            let _ = up.kill();
            let _ = up.wait();
            panic!("the run never reached the push");
        }
        if let Ok(s) = holder_cli::ctl::status(&target, Duration::from_millis(200)) {
            if s.state == 5 {
                // SAFETY: sends a signal to the supervisor this function started.
                unsafe { libc::kill(up.id() as i32, libc::SIGINT) };
                let _ = up.wait();
                return Err(Fault::from_code(s.fault)
                    .map_or("unknown", |f| f.text())
                    .to_string());
            }
            if s.state == 4 && s.tick >= tick_at(FAULT_AT) {
                let pid = driver_of(&iox).expect("the sensor driver runs");
                // SAFETY: sends a signal to the driver process `holder up` started for this test.
                unsafe { libc::kill(pid, libc::SIGKILL) };
                return Ok((up, iox, log_path, s.tick));
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn under_holder_up_a_killed_sensor_driver_faults_the_daemon_which_holds_while_the_run_goes_on() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = push_scenario(dir.path(), 6.0);
    // A real-time run on a loaded host can fault on its own before the injection (a command
    // late at the robot): that attempt is reported and run again, at most twice, never passed.
    let mut attempt = 0;
    let (up, iox, log_path, killed_at) = loop {
        attempt += 1;
        let run = dir.path().join(format!("attempt-{attempt}"));
        match kill_the_driver_mid_push(&scenario, &run) {
            Ok(started) => break started,
            Err(fault) => {
                eprintln!(
                    "attempt {attempt}: an uninjected fault ({fault}) fired before the driver was killed; the host is loaded"
                );
                assert!(
                    attempt < 3,
                    "an uninjected fault fired first in {attempt} attempts"
                );
            }
        }
    };
    let _ = &iox;
    let out = up.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    // The run went on to the scenario's end, the driver started again, and says so.
    assert!(
        !out.status.success(),
        "a process died: the run is not clean"
    );
    assert!(
        stdout.contains("sensor driver: died and restarted 1 time(s)"),
        "{stdout}\n{stderr}"
    );
    assert!(
        !stderr.contains("stopping the others"),
        "the driver's death did not stop the run: {stderr}"
    );
    let log = read(&log_path);
    assert!(log.complete, "holderd closed its log");
    assert!(
        log.last_time >= 5.5,
        "the log runs on to the scenario's end: {} s",
        log.last_time
    );
    let at = log.fault().expect("holderd faulted");
    assert!(
        [Fault::SensorStale.code(), Fault::PeerDead.code()].contains(&at.fault),
        "fault {}",
        at.fault
    );
    // From the injection: the status read just before the kill is at most a cycle or two old.
    let detection = at.tick.saturating_sub(killed_at);
    assert!(detection <= 50, "faulted {detection} cycles after the kill");
    // It holds to the end (no one resets it), the hand still pushing: the tool stays put.
    assert!(
        log.cycles
            .iter()
            .filter(|c| c.tick > at.tick)
            .all(|c| c.mode == 5),
        "in its fault to the end"
    );
    let moved = log.moved_after(at.time, tip_offset());
    assert!(moved.0 < 5e-4 && moved.1 < 5e-4, "moved {moved:?} m");
    report(
        "sensor driver SIGKILL under `holder up`",
        &format!(
            "{} {detection} cycles after the kill; the driver started again; the run goes on to its end",
            Fault::from_code(at.fault).unwrap().text()
        ),
        moved,
        log.max_rcm_error(),
    );
}
