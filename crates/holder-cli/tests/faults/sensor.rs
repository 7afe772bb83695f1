//! Fault injection on the load cell's path, with the real processes (`holder up` in lockstep on
//! push-x, the paper's figure 8): the simulator's RDT server drops, duplicates, reorders,
//! freezes, saturates or spikes its records, and a foreign publisher puts non-finite samples on
//! the wrench service. Each test asserts the daemon's reaction, the detection time in control
//! cycles, and from the log's ground truth that the tool moved less than 0.5 mm after the fault
//! and the RCM error stayed under 1 mm. The figures are printed (`-- --nocapture`) and
//! collected in docs/faults.md.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::common::*;
use holder_msgs::{Ipc, IpcConfig, JointState, WrenchSample};

use holderd::controller::Fault;

/// A run that should tolerate the fault: no fault, co-working throughout, the RCM held, and the
/// pivot within 10 % of the clean run's.
fn tolerated(name: &str, sim_args: &[&str]) {
    // A short pairing bound: every lost record costs one wait, and the test is not about it.
    let args = ["--duration", "3.5", "--set", "procedure.pairing_wait_ms=20"];
    let turned = |l: &Log| {
        let first = l.truth.iter().find(|t| t.time >= 1.0).unwrap();
        let last = l.truth.last().unwrap();
        (last.rotation * first.rotation.inverse()).angle()
    };
    static CLEAN: std::sync::OnceLock<f64> = std::sync::OnceLock::new();
    let _one = serial();
    let ta = *CLEAN.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let clean = up(&dir.path().join("clean.mcap"), "push-x", &args, &[]);
        assert!(clean.ok, "{}{}", clean.stdout, clean.stderr);
        turned(&read(&dir.path().join("clean.mcap")))
    });
    let dir = tempfile::tempdir().unwrap();
    let faulty = up(&dir.path().join("f.mcap"), "push-x", &args, sim_args);
    assert!(faulty.ok, "{}{}", faulty.stdout, faulty.stderr);
    assert!(
        faulty.stdout.contains("faults: none"),
        "{name} is tolerated: {}",
        faulty.stdout
    );
    let b = read(&dir.path().join("f.mcap"));
    assert!(b.co_worked());
    assert!(b.fault().is_none());
    let tb = turned(&b);
    assert!(ta > 0.05, "the clean run pivots: {ta} rad");
    assert!(
        (tb - ta).abs() < 0.1 * ta,
        "{name}: pivot {tb} rad against {ta} rad without the fault"
    );
    let rcm = b.max_rcm_error();
    assert!(rcm < 1e-3, "{name}: RCM error {rcm} m");
    println!(
        "FAULT | {name} | tolerated: no fault | pivot {:.4} rad (clean {:.4} rad) | RCM max {:.3} mm",
        tb,
        ta,
        rcm * 1e3
    );
}

#[test]
fn one_percent_of_packets_dropped_is_tolerated() {
    tolerated("RDT 1 % dropped", &["--rdt-drop", "1"]);
}

#[test]
fn ten_percent_of_packets_dropped_is_tolerated() {
    tolerated("RDT 10 % dropped", &["--rdt-drop", "10"]);
}

#[test]
fn duplicated_packets_are_tolerated() {
    tolerated("RDT 10 % duplicated", &["--rdt-duplicate", "10"]);
}

#[test]
fn reordered_packets_are_tolerated() {
    tolerated("RDT 10 % reordered", &["--rdt-reorder", "10"]);
}

#[test]
fn a_frozen_sensor_faults_within_its_watchdog_plus_one_cycle() {
    // The frozen record keeps the sequence of the first frozen tick: no new sample after it.
    let watchdog = holderd::controller::Settings::default().wrench_timeout_cycles as u64;
    faulted(
        "frozen sensor",
        &["--rdt-frozen-after", "2.0"],
        Fault::SensorStale,
        |_| tick_at(FAULT_AT),
        watchdog + 1,
    );
}

#[test]
fn a_saturated_sensor_faults_within_two_cycles() {
    faulted(
        "saturated sensor",
        &["--rdt-saturated-after", "2.0"],
        Fault::SensorSaturated,
        |_| tick_at(FAULT_AT),
        2,
    );
}

#[test]
fn a_200_newton_spike_neither_faults_nor_moves_the_tool() {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let clean = up(
        &dir.path().join("clean.mcap"),
        "push-x",
        &["--duration", "3"],
        &[],
    );
    let spike = up(
        &dir.path().join("spike.mcap"),
        "push-x",
        &["--duration", "3"],
        &["--rdt-spike-at", "2.0", "--rdt-spike-force", "200"],
    );
    assert!(clean.ok && spike.ok, "{}{}", spike.stdout, spike.stderr);
    assert!(spike.stdout.contains("faults: none"), "{}", spike.stdout);
    let (a, b) = (
        read(&dir.path().join("clean.mcap")),
        read(&dir.path().join("spike.mcap")),
    );
    // The spike reached the controller: one input 200 N above the clean run's.
    let tick = tick_at(FAULT_AT);
    let fa = a.cycle_at(tick).unwrap().force[0];
    let fb = b.cycle_at(tick).unwrap().force[0];
    assert!((fb - fa - 200.0).abs() < 1.0, "spike seen: {fa} N, {fb} N");
    // Its effect on the tool: the largest difference from the clean run, origin and tip.
    let off = tip_offset();
    let tip = |t: &Truth| t.position + (t.rotation * nalgebra::Vector3::z()) * off;
    let (mut d_origin, mut d_tip) = (0.0f64, 0.0f64);
    for (x, y) in a.truth.iter().zip(&b.truth) {
        assert_eq!(x.time, y.time);
        d_origin = d_origin.max((x.position - y.position).norm());
        d_tip = d_tip.max((tip(x) - tip(y)).norm());
    }
    let rcm = b.max_rcm_error();
    assert!(
        d_origin < 5e-4 && d_tip < 5e-4,
        "moved {d_origin} m, tip {d_tip} m"
    );
    assert!(rcm < 1e-3, "RCM error {rcm} m");
    report(
        "200 N spike (one sample)",
        "no fault (one sample is no lasting load)",
        (d_origin, d_tip),
        rcm,
    );
}

/// Non-finite samples cannot travel in RDT (integer counts); they come from a faulty driver.
/// Mid-push the test joins the wrench service, answering each joint state with a sample holding
/// `value`, and then freezes the real driver so that only its own samples arrive. Freezing, not
/// killing: a dead driver is a fault of its own (the daemon's peer check, every 250 ms), which
/// would race the first faulty sample on a loaded machine.
fn non_finite(name: &str, value: f64) {
    let _one = serial();
    let dir = tempfile::tempdir().unwrap();
    let scenario = push_scenario(dir.path(), 3.0);
    let mut sys = System::start(
        dir.path(),
        &[
            "procedure.pairing=\"lockstep\"",
            "procedure.joint_state_timeout_ms=1000",
        ],
    );
    let stop = Arc::new(AtomicBool::new(false));
    let (seen, watcher) = watch(&sys.iox, stop.clone());
    let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
    let injector = {
        let (iox, stop) = (sys.iox.clone(), stop.clone());
        std::thread::spawn(move || {
            holder_msgs::quiet_ipc_logging();
            let ipc = Ipc::open(IpcConfig::isolated(&iox, "holder", "faulty-driver")).unwrap();
            let names = ipc.names().clone();
            let mut states = ipc.subscriber::<JointState>(&names.joint_state()).unwrap();
            let mut wrench = ipc.publisher::<WrenchSample>(&names.wrench()).unwrap();
            go_rx.recv().unwrap();
            let mut sent = 0u64;
            let until = Instant::now() + Duration::from_secs(60);
            while !stop.load(Ordering::Relaxed) && Instant::now() < until {
                if let Ok(Some(s)) = states.wait(Duration::from_millis(20)) {
                    let mut w = WrenchSample::new([value, 0.0, 0.0], [0.0; 3]);
                    w.rdt_sequence = s.tick as u32;
                    wrench.send(&w).unwrap();
                    sent += 1;
                }
            }
            sent
        })
    };
    sys.start_sim(&scenario, "lockstep", 1000.0, &[]);
    until_tick(&seen, tick_at(FAULT_AT));
    go_tx.send(()).unwrap();
    freeze(&sys.ft);
    let until = Instant::now() + Duration::from_secs(20);
    while !seen.lock().unwrap().status.iter().any(|s| s.1 == 5) {
        assert!(Instant::now() < until, "no fault: {}", sys.daemon_text());
        std::thread::sleep(Duration::from_millis(5));
    }
    kill9(&mut sys.ft);
    // Let the run end (the scenario's operator shuts the daemon down).
    let exit = wait(&mut sys.daemon, Duration::from_secs(30));
    stop.store(true, Ordering::Relaxed);
    watcher.join().unwrap();
    let sent = injector.join().unwrap();
    assert!(sent > 0, "the faulty samples went out");
    assert!(exit.success(), "holderd ended with {exit}");
    let fault = Fault::SensorNonFinite;
    assert!(
        sys.daemon_text().contains(fault.text()),
        "{}",
        sys.daemon_text()
    );
    let log = read(&sys.log);
    let first = log
        .cycles
        .iter()
        .find(|c| !c.force.iter().all(|x| x.is_finite()))
        .copied()
        .expect("a non-finite sample reached the controller");
    let at = log.fault().expect("faulted");
    assert_eq!(at.fault, fault.code());
    let detection = at.tick - first.tick;
    assert!(detection <= 2, "{name}: {detection} cycles");
    let moved = log.moved_after(at.time, tip_offset());
    let rcm = log.max_rcm_error();
    assert!(
        moved.0 < 5e-4 && moved.1 < 5e-4,
        "{name}: moved {moved:?} m"
    );
    assert!(rcm < 1e-3, "{name}: RCM error {rcm} m");
    report(
        name,
        &format!("{} after {detection} cycles (bound 2)", fault.text()),
        moved,
        rcm,
    );
}

#[test]
fn a_nan_in_a_sample_faults_within_two_cycles() {
    non_finite("NaN in a sample", f64::NAN);
}

#[test]
fn an_infinity_in_a_sample_faults_within_two_cycles() {
    non_finite("infinity in a sample", f64::INFINITY);
}
