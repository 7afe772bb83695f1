//! `holder ctl` against a running system: `holder up` in real time with the scenario's operator
//! switched off, and the procedure driven from the command line as an operator would.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn ctl(iox: &std::path::Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_holder"))
        .arg("ctl")
        .args(args)
        .arg("--iceoryx-root")
        .arg(iox)
        .output()
        .expect("holder ctl runs");
    (
        out.status.success(),
        format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ),
    )
}

#[test]
fn an_operator_drives_the_procedure_with_holder_ctl() {
    let dir = tempfile::tempdir().unwrap();
    let iox = dir.path().join("iox");
    let _cleanup = holder_msgs::InstanceCleanup::new(&iox);
    let mut up = Command::new(env!("CARGO_BIN_EXE_holder"))
        .current_dir(root())
        // 250 Hz: a shared test machine keeps a 4 ms real-time cycle without command timeouts.
        .args([
            "up",
            "--mode",
            "realtime",
            "--rate",
            "250",
            "--scenario",
            "hands-off",
            "--duration",
            "12",
            "--log",
        ])
        .arg(dir.path().join("ctl.mcap"))
        .arg("--iceoryx-root")
        .arg(&iox)
        .arg("--verbose")
        // The operator interface is under test here, not the machine's real-time margin: the
        // robot tolerates a late command (100 cycles) and the daemon a late joint state
        // (0.5 s) on a loaded test machine.
        .args(["--set", "procedure.joint_state_timeout_ms=500"])
        .args(["--", "--no-operator", "--command-timeout-cycles", "100"])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.path().join("up.err")).unwrap())
        .spawn()
        .unwrap();
    let log = || std::fs::read_to_string(dir.path().join("up.err")).unwrap_or_default();
    // Wait for the daemon to publish its status.
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let (ok, text) = ctl(&iox, &["status", "--timeout", "0.5"]);
        if ok && text.contains("state: idle") {
            break;
        }
        assert!(Instant::now() < until, "no status: {text}\n{}", log());
    }
    let (ok, text) = ctl(&iox, &["enable"]);
    assert!(
        !ok && text.contains("refused"),
        "enable from idle is refused: {text}"
    );
    // The status names the refusal.
    let status = ctl(&iox, &["status"]).1;
    assert!(
        status.contains("refused requests: 1 (last: Enable: "),
        "{status}"
    );
    // The tare averages 100 still cycles (0.4 s at 250 Hz): it answers "taring" or "tared",
    // and the status says when it is done.
    let (ok, text) = ctl(&iox, &["tare"]);
    assert!(ok && text.contains("tar"), "{text}\n{}", log());
    let until = Instant::now() + Duration::from_secs(10);
    while !ctl(&iox, &["status"]).1.contains("tared yes") {
        assert!(Instant::now() < until, "the tare completes\n{}", log());
        std::thread::sleep(Duration::from_millis(50));
    }
    let (ok, text) = ctl(&iox, &["register", "0.08"]);
    assert!(ok, "{text}\n{}", log());
    let status = ctl(&iox, &["status"]).1;
    assert!(status.contains("state: holding"), "{status}");
    let (ok, text) = ctl(&iox, &["enable"]);
    assert!(!ok && text.contains("no enabling signal"), "{text}");
    // Hold the pedal in the background and enable.
    let mut pedal = Command::new(env!("CARGO_BIN_EXE_holder"))
        .args(["ctl", "deadman", "3", "--iceoryx-root"])
        .arg(&iox)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let (ok, text) = ctl(&iox, &["enable"]);
    assert!(ok, "{text}\n{}", log());
    assert!(ctl(&iox, &["status"]).1.contains("state: co-working"));
    // Releasing the pedal stops co-working: the arm holds.
    pedal.wait().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let status = ctl(&iox, &["status"]).1;
    assert!(status.contains("state: holding"), "{status}");
    assert!(ctl(&iox, &["estop"]).0);
    assert!(ctl(&iox, &["status"]).1.contains("state: fault"));
    assert!(ctl(&iox, &["reset"]).0);
    assert!(ctl(&iox, &["status"]).1.contains("state: idle"));
    let (ok, text) = ctl(&iox, &["shutdown"]);
    assert!(ok, "{text}\n{}", log());
    // The daemon stops; the supervisor reports it and ends.
    let until = Instant::now() + Duration::from_secs(20);
    while up.try_wait().unwrap().is_none() {
        assert!(
            Instant::now() < until,
            "holder up did not end after a shutdown"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
