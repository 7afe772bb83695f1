//! Who may command the arm: holderd refuses an iceoryx2 root that other users can reach or that
//! has the wrong owner or group; with `[ipc] group` a member of the group (not the daemon's
//! user) reads the status and commands the arm through `holder ctl`, while a process of any
//! other user reaches nothing (neither the status nor an emergency stop), and no iceoryx2
//! resource of the instance, in /dev/shm or under the root, is open to other users. The
//! processes run as unprivileged users created for the test (`useradd`), since root bypasses
//! file permissions; without root the test fails, unless `HOLDER_ACCESS_TEST=skip` skips it knowingly.

use std::os::unix::fs::{DirBuilderExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const DAEMON_USER: &str = "holder-acc-d";
const MEMBER_USER: &str = "holder-acc-m";
const OTHER_USER: &str = "holder-acc-x";
const GROUP: &str = "holder-acc-g";

fn root_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn sh(cmd: &str, args: &[&str]) -> Output {
    Command::new(cmd).args(args).output().expect(cmd)
}

fn id(flag: &str, user: &str) -> u32 {
    let out = sh("id", &[flag, user]);
    String::from_utf8_lossy(&out.stdout).trim().parse().unwrap()
}

/// Create the group and the three users once (idempotent: a second run finds them).
fn users() -> (u32, u32) {
    if !sh("getent", &["group", GROUP]).status.success() {
        assert!(sh("groupadd", &["--system", GROUP]).status.success());
    }
    for (user, extra) in [
        (DAEMON_USER, Some(GROUP)),
        (MEMBER_USER, Some(GROUP)),
        (OTHER_USER, None),
    ] {
        if !sh("id", &["-u", user]).status.success() {
            let mut args = vec![
                "--system",
                "--no-create-home",
                "--shell",
                "/usr/sbin/nologin",
            ];
            if let Some(g) = extra {
                args.extend(["--groups", g]);
            }
            args.push(user);
            let out = sh("useradd", &args);
            assert!(out.status.success(), "useradd {user}: {out:?}");
        }
    }
    (id("-u", DAEMON_USER), id("-g", DAEMON_USER))
}

/// What the test's users run and read, staged in a folder they can enter: the checkout itself
/// may sit in a folder only its owner can (a `mktemp -d` clone is 0700).
static STAGE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();

fn stage(base: &Path) {
    let copy = |from: &Path, to: &Path, mode: u32| {
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(from, to).unwrap();
        std::fs::set_permissions(to, std::fs::Permissions::from_mode(mode)).unwrap();
    };
    copy(
        Path::new(env!("CARGO_BIN_EXE_holder")),
        &base.join("holder"),
        0o755,
    );
    copy(
        &root_dir().join("models/ra605_710.urdf"),
        &base.join("models/ra605_710.urdf"),
        0o644,
    );
    for folder in ["config/scenarios", "config/plants"] {
        for entry in std::fs::read_dir(root_dir().join(folder)).unwrap() {
            let from = entry.unwrap().path();
            copy(
                &from,
                &base.join(folder).join(from.file_name().unwrap()),
                0o644,
            );
        }
    }
    for dir in ["models", "config", "config/scenarios", "config/plants"] {
        std::fs::set_permissions(base.join(dir), std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    STAGE.set(base.to_path_buf()).unwrap();
}

fn staged() -> &'static Path {
    STAGE.get().expect("staged")
}

fn as_user(user: &str, args: &[&str]) -> Command {
    let mut c = Command::new("runuser");
    c.args(["-u", user, "--"])
        .arg(staged().join("holder"))
        .args(args)
        .current_dir(staged());
    c
}

fn config(dir: &Path, name: &str, iox: &Path, group: Option<&str>) -> PathBuf {
    let urdf = staged().join("models/ra605_710.urdf");
    let mut text = format!(
        // A lockstep robot and a long robot watchdog: a busy machine must not fault the arm.
        "[robot]\nurdf = {:?}\n[log]\nenabled = false\n[procedure]\njoint_state_timeout_ms = 2000.0\nsimulation = true\n[ipc]\nprefix = \"acc\"\nroot = {:?}\n",
        urdf.display().to_string(),
        iox.display().to_string()
    );
    if let Some(g) = group {
        text.push_str(&format!("group = {g:?}\n"));
    }
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    path
}

/// A folder owned by `uid:gid` with `mode`.
fn folder(path: &Path, uid: u32, gid: u32, mode: u32) {
    std::fs::DirBuilder::new().mode(mode).create(path).unwrap();
    std::os::unix::fs::chown(path, Some(uid), Some(gid)).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

/// The test's folder, its processes, and the /dev/shm prefix of its instance (once known).
struct Cleanup(PathBuf, Vec<std::process::Child>, Option<String>);

impl Drop for Cleanup {
    fn drop(&mut self) {
        for c in &mut self.1 {
            // SAFETY: sends a signal to a child process this test started.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        }
        for c in &mut self.1 {
            let until = Instant::now() + Duration::from_secs(10);
            while c.try_wait().ok().flatten().is_none() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = std::fs::remove_dir_all(&self.0);
        if let Some(prefix) = &self.2 {
            for (path, _) in shm_objects(prefix) {
                let _ = std::fs::remove_file(path);
            }
        }
    }
}

/// The /dev/shm prefix of the instance under `root`, as `holder_msgs::ipc` derives it (64-bit
/// FNV-1a of the canonical path).
fn shm_prefix(root: &Path) -> String {
    use std::os::unix::ffi::OsStrExt;
    let abs = std::fs::canonicalize(root).unwrap();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in abs.as_os_str().as_bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("hx{h:016x}_")
}

/// The instance's objects in /dev/shm with their metadata.
fn shm_objects(prefix: &str) -> Vec<(PathBuf, std::fs::Metadata)> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(Result::ok)
                .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
                .filter_map(|e| Some((e.path(), std::fs::symlink_metadata(e.path()).ok()?)))
                .collect()
        })
        .unwrap_or_default()
}

/// Everything under `dir`, with its metadata.
fn walk(dir: &Path, out: &mut Vec<(PathBuf, std::fs::Metadata)>) {
    for e in std::fs::read_dir(dir).unwrap().filter_map(Result::ok) {
        let Ok(meta) = std::fs::symlink_metadata(e.path()) else {
            continue;
        };
        if meta.is_dir() {
            walk(&e.path(), out);
        }
        out.push((e.path(), meta));
    }
}

/// The daemon as `DAEMON_USER` with `cfg`; its output if it exits within `timeout`.
fn daemon_refuses(cfg: &Path, timeout: Duration) -> Option<String> {
    let mut child = as_user(DAEMON_USER, &["daemon", "--config", cfg.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        if let Ok(Some(status)) = child.try_wait() {
            let out = child.wait_with_output().unwrap();
            assert!(!status.success());
            return Some(String::from_utf8_lossy(&out.stderr).into_owned());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

#[test]
fn the_daemons_user_and_the_groups_members_reach_the_daemon_and_nobody_else() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        // A test that cannot run its users fails, unless it is skipped knowingly.
        assert_eq!(
            std::env::var("HOLDER_ACCESS_TEST").as_deref(),
            Ok("skip"),
            "the access test creates unprivileged users and runs processes as them, which needs \
             root: run the tests as root (CI does), or set HOLDER_ACCESS_TEST=skip to skip it"
        );
        eprintln!("access test skipped (HOLDER_ACCESS_TEST=skip)");
        return;
    }
    let (uid, gid) = users();
    let group = holderd::access::group_id(GROUP).expect("the group exists");
    // A folder everyone can enter, holding one folder per case.
    let base = std::env::temp_dir().join(format!("holder-access-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::DirBuilder::new()
        .mode(0o755)
        .create(&base)
        .unwrap();
    std::fs::set_permissions(&base, std::fs::Permissions::from_mode(0o755)).unwrap();
    let mut cleanup = Cleanup(base.clone(), vec![], None);
    stage(&base);

    // An iceoryx2 root open to everyone: refused, naming the folder and its mode.
    let open = base.join("open");
    folder(&open, uid, gid, 0o777);
    let text = daemon_refuses(&config(&base, "open", &open, None), Duration::from_secs(20))
        .expect("refused at start");
    assert!(
        text.contains("open to other users") && text.contains("open") && text.contains("0777"),
        "{text}"
    );
    // A root with another group than the configured one: refused.
    let wrong = base.join("wrong-group");
    folder(&wrong, uid, gid, 0o750);
    let text = daemon_refuses(
        &config(&base, "wrong", &wrong, Some(GROUP)),
        Duration::from_secs(20),
    )
    .expect("refused at start");
    assert!(
        text.contains("has group id") && text.contains(GROUP),
        "{text}"
    );
    // Someone else's root: refused.
    let foreign = base.join("foreign");
    folder(&foreign, 0, 0, 0o755);
    let text = daemon_refuses(
        &config(&base, "foreign", &foreign, None),
        Duration::from_secs(20),
    )
    .expect("refused at start");
    assert!(text.contains("belongs to uid 0"), "{text}");

    // A missing root: created with the configured group, writable by it and marked with the
    // set-group-ID bit (2770); the daemon runs.
    let home = base.join("home");
    folder(&home, uid, gid, 0o755);
    let iox = home.join("iox");
    let cfg = config(&base, "good", &iox, Some(GROUP));
    let daemon = as_user(DAEMON_USER, &["daemon", "--config", cfg.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    cleanup.1.push(daemon);
    let until = Instant::now() + Duration::from_secs(20);
    while !iox.join("iceoryx2").exists()
        && !std::fs::read_dir(&iox).is_ok_and(|mut d| d.next().is_some())
    {
        assert!(Instant::now() < until, "the daemon did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    let meta = std::fs::metadata(&iox).unwrap();
    use std::os::unix::fs::MetadataExt;
    assert_eq!((meta.uid(), meta.gid()), (uid, group));
    // The set-group-ID bit tells the other holder processes which group to share with.
    assert_eq!(meta.permissions().mode() & 0o7777, 0o2770);
    let prefix = shm_prefix(&iox);
    cleanup.2 = Some(prefix.clone());
    // The robot, as the daemon's user.
    let iox_arg = iox.to_str().unwrap().to_string();
    let sim = as_user(
        DAEMON_USER,
        &[
            "sim",
            "--scenario",
            "hands-off",
            "--mode",
            "lockstep",
            "--duration",
            "600",
            "--no-operator",
            "--prefix",
            "acc",
            "--iceoryx-root",
            &iox_arg,
            "--rdt-port",
            "0",
        ],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    cleanup.1.push(sim);
    let ctl = |user: &str, args: &[&str]| {
        let mut all = vec!["ctl"];
        all.extend_from_slice(args);
        all.extend(["--prefix", "acc", "--iceoryx-root", &iox_arg]);
        let out = as_user(user, &all).output().unwrap();
        (
            out.status.success(),
            format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ),
        )
    };
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let (ok, text) = ctl(DAEMON_USER, &["status", "--timeout", "1"]);
        if ok && text.contains("state: idle") {
            break;
        }
        assert!(
            Instant::now() < until,
            "no status for the daemon's user: {text}"
        );
    }
    // A member of the group, not the daemon's user, reads the status.
    let (ok, text) = ctl(MEMBER_USER, &["status", "--timeout", "5"]);
    assert!(
        ok && text.contains("state: idle"),
        "no status for a member of the group: {text}"
    );
    // Another user reaches nothing: no status, no emergency stop; each attempt is refused
    // with the reason.
    let (ok, text) = ctl(OTHER_USER, &["status", "--timeout", "1"]);
    assert!(!ok, "another user read the status: {text}");
    assert!(
        text.contains("ermission denied") || text.contains("cannot open"),
        "{text}"
    );
    let refused = text.trim().lines().last().unwrap_or("").to_string();
    let (ok, text) = ctl(OTHER_USER, &["estop"]);
    assert!(!ok, "another user stopped the arm: {text}");
    assert!(text.contains("cannot open"), "{text}");
    // The arm was not stopped.
    let (ok, text) = ctl(DAEMON_USER, &["status", "--timeout", "2"]);
    assert!(ok && text.contains("state: idle"), "{text}");

    // The member commands: an emergency stop brakes the arm (the daemon's reply and status say
    // so), and a reset brings it back to idle.
    let (ok, text) = ctl(MEMBER_USER, &["estop", "--timeout", "10"]);
    assert!(
        ok && text.contains("done: braking"),
        "a member's emergency stop: {text}"
    );
    let (ok, text) = ctl(DAEMON_USER, &["status", "--timeout", "2"]);
    assert!(ok && text.contains("state: fault"), "{text}");
    let (ok, text) = ctl(MEMBER_USER, &["reset", "--timeout", "10"]);
    assert!(
        ok && text.contains("done: reset"),
        "a member's reset: {text}"
    );
    let (ok, text) = ctl(MEMBER_USER, &["status", "--timeout", "5"]);
    assert!(ok && text.contains("state: idle"), "{text}");
    let member = text.lines().next().unwrap_or("").to_string();

    // The member holds the enabling pedal: its heartbeats reach the daemon.
    let pedal = as_user(
        MEMBER_USER,
        &[
            "ctl",
            "deadman",
            "120",
            "--prefix",
            "acc",
            "--iceoryx-root",
            &iox_arg,
        ],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    cleanup.1.push(pedal);
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let (ok, text) = ctl(DAEMON_USER, &["status", "--timeout", "1"]);
        if ok && text.contains("deadman yes") {
            break;
        }
        assert!(
            Instant::now() < until,
            "the member's enabling signal did not reach the daemon: {text}"
        );
    }
    // Let the sharing thread pass once more over what the pedal's connections made.
    std::thread::sleep(holder_msgs::SHARE_INTERVAL * 3);

    // No resource of the instance is open to other users; the ones in /dev/shm and the folders
    // under the root belong to the group (the daemon, the simulator and the member made them).
    let mut resources = shm_objects(&prefix);
    let in_shm = resources.len();
    assert!(in_shm > 0, "no shared memory under {prefix}");
    walk(&iox, &mut resources);
    let mut owners = std::collections::BTreeSet::new();
    for (path, meta) in &resources {
        let mode = meta.permissions().mode();
        assert_eq!(
            mode & 0o007,
            0,
            "{} is open to other users (mode {:o})",
            path.display(),
            mode & 0o7777
        );
        if path.starts_with("/dev/shm") || meta.is_dir() {
            assert_eq!(meta.gid(), group, "{} is not the group's", path.display());
        }
        owners.insert(meta.uid());
    }
    assert!(
        owners.contains(&id("-u", MEMBER_USER)),
        "none of the resources is the member's: {owners:?}"
    );
    // And the system agrees: the other user may neither read nor write any of them.
    let mut script = String::from("for f in");
    for (path, _) in &resources {
        script.push_str(&format!(" '{}'", path.display()));
    }
    script.push_str("; do if [ -r \"$f\" ] || [ -w \"$f\" ]; then echo \"$f\"; fi; done");
    let out = sh("runuser", &["-u", OTHER_USER, "--", "sh", "-c", &script]);
    assert!(out.status.success(), "{out:?}");
    let open = String::from_utf8_lossy(&out.stdout);
    assert!(open.trim().is_empty(), "open to another user: {open}");
    println!(
        "ACCESS | open, wrong-group and foreign roots refused | member: {member}, estop and reset done | another user: {refused} | {} resources ({in_shm} in /dev/shm) of {} users, none open to others",
        resources.len(),
        owners.len()
    );
}
