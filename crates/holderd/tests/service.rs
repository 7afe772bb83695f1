//! holderd under systemd's notify protocol, with the socket systemd would give it: `READY=1`
//! once the loop runs, `WATCHDOG=1` at least every half of `WATCHDOG_USEC` while it goes round
//! (no robot: the loop goes round on its wait's timeout), `STOPPING=1` on SIGTERM.

use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixDatagram;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn holderd_tells_systemd_it_is_ready_feeds_its_watchdog_and_says_when_it_stops() {
    let dir = tempfile::tempdir().unwrap();
    let iox = dir.path().join("iox");
    std::fs::create_dir(&iox).unwrap();
    std::fs::set_permissions(&iox, std::fs::Permissions::from_mode(0o700)).unwrap();
    let urdf = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/ra605_710.urdf");
    let config = dir.path().join("holderd.toml");
    std::fs::write(
        &config,
        format!(
            "[robot]\nurdf = {:?}\n[ipc]\nprefix = \"svc\"\nroot = {:?}\n[log]\nenabled = false\n",
            urdf.display().to_string(),
            iox.display().to_string()
        ),
    )
    .unwrap();
    let socket_path = dir.path().join("notify.sock");
    let socket = UnixDatagram::bind(&socket_path).unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let mut daemon = Command::new(env!("CARGO_BIN_EXE_holderd"))
        .arg("--config")
        .arg(&config)
        .env("NOTIFY_SOCKET", &socket_path)
        // 200 ms: holderd pets every 100 ms.
        .env("WATCHDOG_USEC", "200000")
        .env_remove("WATCHDOG_PID")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut buf = [0u8; 512];
    // Every datagram that arrives within `window` (or up to the first that says `until`), with
    // its arrival.
    let mut receive = |window: Duration, until: Option<&str>| {
        let end = Instant::now() + window;
        let mut got = Vec::new();
        while Instant::now() < end {
            if let Ok(n) = socket.recv(&mut buf) {
                let text = String::from_utf8_lossy(&buf[..n]).into_owned();
                let last = until.is_some_and(|u| text.lines().any(|l| l == u));
                got.push((Instant::now(), text));
                if last {
                    break;
                }
            }
        }
        got
    };
    let start = receive(Duration::from_secs(15), Some("READY=1"));
    assert!(
        start
            .last()
            .is_some_and(|(_, m)| m.lines().any(|l| l == "READY=1")),
        "no READY=1: {start:?}"
    );
    let pets: Vec<Instant> = receive(Duration::from_secs(1), None)
        .iter()
        .filter(|(_, m)| m.lines().any(|l| l == "WATCHDOG=1"))
        .map(|(at, _)| *at)
        .collect();
    assert!(pets.len() >= 8, "{} pets in over a second", pets.len());
    let gap = pets
        .windows(2)
        .map(|w| w[1] - w[0])
        .max()
        .unwrap_or_default();
    assert!(
        gap < Duration::from_millis(190),
        "longest gap between pets {gap:?}"
    );
    // SAFETY: sends a signal to the child this test started.
    unsafe { libc::kill(daemon.id() as i32, libc::SIGTERM) };
    let end = receive(Duration::from_secs(3), Some("STOPPING=1"));
    assert!(
        end.iter()
            .any(|(_, m)| m.lines().any(|l| l == "STOPPING=1")),
        "no STOPPING=1: {end:?}"
    );
    let status = daemon.wait().unwrap();
    assert!(status.success(), "{status:?}");
}
