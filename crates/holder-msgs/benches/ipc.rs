//! IPC latency between two processes over iceoryx2, as percentiles of an HDR histogram.
//!
//! The bench binary starts a second copy of itself as the peer process (selected by the
//! `HOLDER_IPC_BENCH_PEER` environment variable) on an isolated iceoryx2 instance, and measures:
//!
//! - `wrench`: a wrench sample from the sensor-driver side (the peer publishes at a fixed rate)
//!   to the daemon side (this process), from the publisher's time stamp (`header.stamp_ns`, the
//!   monotonic clock, which both processes share) to the moment the subscriber holds the copy;
//! - `state->command`: a joint state in to a joint command out: this process (the robot side)
//!   publishes a stamped joint state at a fixed rate, the peer (the daemon side) answers each
//!   with a joint command, and this process takes the time from the state's stamp to the
//!   moment it holds the command;
//! - `event`: iceoryx2's own event wake-up latency (notifier to a listener blocked in
//!   `timed_wait`), one way (the notify's time against the listener's wake-up time, which the
//!   peer reports after the run) and as half of a ping-pong round trip, which is how iceoryx2's
//!   own event benchmark measures it. The one-way figure is the reference for wait mode.
//!
//! Each publish-subscribe case runs in both wake-up modes of the daemon: `wait` (block on the
//! service's event) and `spin` (busy-poll the subscriber). Samples are paced at
//! `HOLDER_IPC_BENCH_RATE` Hz (default 1000) so that every one finds its reader asleep (wait)
//! or polling (spin), as in the control loop; `HOLDER_IPC_BENCH_SAMPLES` (default 5000) sets the
//! count per case. The one-way event and the wait-mode wrench sample run alternately in
//! `HOLDER_IPC_BENCH_ROUNDS` rounds (default 4), and their p50 ratio is printed for each round
//! and over all samples. The wrench sample runs twice per round: with a publisher that sleeps
//! to its next period right after the sample (a timer-paced driver), and with one that first
//! gives up its core (`yield_now`, as the simulator does after its joint state). Run with
//! `cargo bench -p holder-msgs --bench ipc`.

use std::process::{Child, Command};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use holder_msgs::{
    Ipc, IpcConfig, JointCommand, JointCommandMode, JointState, PeerState, WrenchSample,
    monotonic_ns, quiet_ipc_logging,
};

const PEER_ENV: &str = "HOLDER_IPC_BENCH_PEER";
const ROOT_ENV: &str = "HOLDER_IPC_BENCH_ROOT";
const SAMPLES_ENV: &str = "HOLDER_IPC_BENCH_SAMPLES";
const ROUNDS_ENV: &str = "HOLDER_IPC_BENCH_ROUNDS";
const PREFIX: &str = "bench";
const PEER_NODE: &str = "bench-peer";
const PING: &str = "bench/ping";
const PONG: &str = "bench/pong";

/// A joint state with this tick tells the answering peer to stop.
const STOP_TICK: u64 = u64::MAX;

fn env_u64(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&v| v > 0)
        .unwrap_or(default)
}

fn open(root: &std::path::Path, node: &str) -> Ipc {
    Ipc::open(IpcConfig::isolated(root, PREFIX, node)).expect("iceoryx2 opens")
}

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("valid bounds")
}

/// Sleep to an absolute deadline on the monotonic clock, as the simulator's pacing does.
fn sleep_until(next: Instant) {
    let now = Instant::now();
    if next > now {
        std::thread::sleep(next - now);
    }
}

/// The peer process: one role, then exit.
fn peer(role: &str) {
    quiet_ipc_logging();
    let root = std::path::PathBuf::from(std::env::var(ROOT_ENV).expect("root given"));
    let ipc = open(&root, PEER_NODE);
    let names = ipc.names().clone();
    let samples = env_u64(SAMPLES_ENV, 5000);
    let rate = env_u64("HOLDER_IPC_BENCH_RATE", 1000);
    match role {
        "wrench" | "wrench-yield" => {
            let yielding = role == "wrench-yield";
            let mut publisher = ipc
                .publisher::<WrenchSample>(&names.wrench())
                .expect("publisher");
            // Let the subscriber's side see this publisher before the first sample.
            std::thread::sleep(Duration::from_millis(300));
            let period = Duration::from_nanos(1_000_000_000 / rate);
            let start = Instant::now();
            // A few more than asked, so the reader's count is met even if one is missed.
            for k in 0..samples + 20 {
                sleep_until(start + period * k as u32);
                let mut s = WrenchSample::new([0.0; 3], [0.0; 3]);
                s.rdt_sequence = k as u32;
                publisher.send(&s).expect("send");
                if yielding {
                    std::thread::yield_now();
                }
            }
            // Keep the samples alive until the reader has taken them.
            std::thread::sleep(Duration::from_millis(300));
        }
        "command-wait" | "command-spin" => {
            let spin = role == "command-spin";
            let mut states = ipc
                .subscriber::<JointState>(&names.joint_state())
                .expect("subscriber");
            let mut commands = ipc
                .publisher::<JointCommand>(&names.joint_command())
                .expect("publisher");
            let idle_limit = Duration::from_secs(5);
            let mut last = Instant::now();
            loop {
                let got = if spin {
                    states.recv().expect("receive")
                } else {
                    states.wait(Duration::from_millis(100)).expect("wait")
                };
                match got {
                    Some(js) if js.tick == STOP_TICK => break,
                    Some(js) => {
                        commands
                            .send(&JointCommand::hold(js.tick, js.n))
                            .expect("send");
                        last = Instant::now();
                    }
                    None => {
                        if last.elapsed() > idle_limit {
                            break;
                        }
                        if spin {
                            std::hint::spin_loop();
                        }
                    }
                }
            }
        }
        "event" => {
            let ping = ipc.listener(PING).expect("listener");
            let pong = ipc.notifier(PONG).expect("notifier");
            // Wake-up times, printed at the end: the one-way latency is taken against the
            // notifier's times after the run, so nothing but the event crosses during it.
            let mut woke = Vec::with_capacity(samples as usize + 100);
            while woke.len() < samples as usize + 100 {
                if ping.wait(Duration::from_secs(5)).expect("wait") {
                    woke.push(monotonic_ns());
                    pong.notify().expect("notify");
                } else {
                    break;
                }
            }
            let text: String = woke.iter().map(|t| format!("{t}\n")).collect();
            std::io::Write::write_all(&mut std::io::stdout(), text.as_bytes()).expect("stdout");
        }
        other => panic!("unknown peer role {other}"),
    }
}

fn spawn_peer(root: &std::path::Path, role: &str, samples: u64) -> Child {
    Command::new(std::env::current_exe().expect("own executable"))
        .env(PEER_ENV, role)
        .env(ROOT_ENV, root)
        .env(SAMPLES_ENV, samples.to_string())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("peer starts")
}

fn wait_alive(ipc: &Ipc) {
    let until = Instant::now() + Duration::from_secs(10);
    while !matches!(ipc.peer_state(PEER_NODE), Ok(PeerState::Alive)) {
        assert!(Instant::now() < until, "the peer process did not come up");
        std::thread::sleep(Duration::from_millis(10));
    }
    // Give the peer time to create its ports after its node appears.
    std::thread::sleep(Duration::from_millis(300));
}

fn finish(mut child: Child) {
    let status = child.wait().expect("peer ends");
    assert!(status.success(), "the peer process failed: {status}");
}

/// Sensor-driver side to daemon side: a wrench sample, from its publisher's stamp. With
/// `yielding` the publisher gives up its core right after each sample, as the simulator does
/// after its joint state.
fn wrench(root: &std::path::Path, spin: bool, yielding: bool, samples: u64) -> Histogram<u64> {
    let ipc = open(root, "bench-main");
    let mut sub = ipc
        .subscriber::<WrenchSample>(&ipc.names().wrench())
        .expect("subscriber");
    let child = spawn_peer(
        root,
        if yielding { "wrench-yield" } else { "wrench" },
        samples,
    );
    let mut h = histogram();
    let until = Instant::now() + Duration::from_secs(30 + samples / 100);
    while h.len() < samples && Instant::now() < until {
        let got = if spin {
            sub.recv().expect("receive")
        } else {
            sub.wait(Duration::from_millis(100)).expect("wait")
        };
        if let Some(s) = got {
            let now = monotonic_ns();
            h.record(now.saturating_sub(s.header.stamp_ns).max(1))
                .expect("in range");
        } else if spin {
            std::hint::spin_loop();
        }
    }
    finish(child);
    h
}

/// Robot side: a joint state out, the peer's command back, from the state's stamp.
fn state_to_command(root: &std::path::Path, spin: bool, samples: u64, rate: u64) -> Histogram<u64> {
    let ipc = open(root, "bench-main");
    let names = ipc.names().clone();
    let mut states = ipc
        .publisher::<JointState>(&names.joint_state())
        .expect("publisher");
    let mut commands = ipc
        .subscriber::<JointCommand>(&names.joint_command())
        .expect("subscriber");
    let child = spawn_peer(
        root,
        if spin { "command-spin" } else { "command-wait" },
        samples,
    );
    wait_alive(&ipc);
    let period = Duration::from_nanos(1_000_000_000 / rate);
    let mut h = histogram();
    let start = Instant::now();
    for tick in 1..=samples {
        sleep_until(start + period * tick as u32);
        let mut js = JointState::new(6, JointCommandMode::Position);
        js.tick = tick;
        // Stamped here, as `Publisher::send` does, so this side knows the stamp.
        js.header.seq = tick;
        js.header.stamp_ns = monotonic_ns();
        states.send_unstamped(&js).expect("send");
        let deadline = Instant::now() + period;
        loop {
            let got = if spin {
                commands.recv().expect("receive")
            } else {
                commands
                    .wait(deadline.saturating_duration_since(Instant::now()))
                    .expect("wait")
            };
            match got {
                Some(c) if c.tick == tick => {
                    let now = monotonic_ns();
                    h.record(now.saturating_sub(js.header.stamp_ns).max(1))
                        .expect("in range");
                    break;
                }
                Some(_) => {}
                None if Instant::now() >= deadline => break,
                None => std::hint::spin_loop(),
            }
        }
    }
    let mut stop = JointState::new(6, JointCommandMode::Position);
    stop.tick = STOP_TICK;
    states.send(&stop).expect("send");
    finish(child);
    h
}

/// iceoryx2's own event wake-up, notifier to a listener asleep in `timed_wait`: one way (the
/// notify's time against the listener's wake-up time, which the peer reports after the run)
/// and as half the ping-pong round trip.
fn event(root: &std::path::Path, samples: u64, rate: u64) -> [Histogram<u64>; 2] {
    let ipc = open(root, "bench-main");
    let ping = ipc.notifier(PING).expect("notifier");
    let pong = ipc.listener(PONG).expect("listener");
    let child = spawn_peer(root, "event", samples);
    wait_alive(&ipc);
    let period = Duration::from_nanos(1_000_000_000 / rate);
    let mut half = histogram();
    let mut sent = Vec::with_capacity(samples as usize);
    let start = Instant::now();
    for k in 1..=samples {
        sleep_until(start + period * k as u32);
        let t0 = monotonic_ns();
        ping.notify().expect("notify");
        if !pong.wait(Duration::from_secs(1)).expect("wait") {
            // Without its answer the wake-ups can no longer be matched to the notifies.
            break;
        }
        let rtt = monotonic_ns().saturating_sub(t0);
        half.record((rtt / 2).max(1)).expect("in range");
        sent.push(t0);
    }
    let out = child.wait_with_output().expect("peer ends");
    assert!(
        out.status.success(),
        "the peer process failed: {}",
        out.status
    );
    let woke: Vec<u64> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| l.parse().expect("a wake-up time"))
        .collect();
    let mut one_way = histogram();
    for (t0, t1) in sent.iter().zip(&woke) {
        one_way
            .record(t1.saturating_sub(*t0).max(1))
            .expect("in range");
    }
    [one_way, half]
}

/// One measured case: runs on an iceoryx2 root of its own.
type Case<'a> = dyn Fn(&std::path::Path) -> Histogram<u64> + 'a;

/// Run `case` on an isolated iceoryx2 instance in a folder of its own, whose objects in
/// /dev/shm are removed once the case's processes have ended.
fn isolated<T>(case: impl FnOnce(&std::path::Path) -> T) -> T {
    let dir = tempfile::tempdir().expect("temp dir");
    let _cleanup = holder_msgs::InstanceCleanup::new(dir.path());
    case(dir.path())
}

fn main() {
    if let Ok(role) = std::env::var(PEER_ENV) {
        peer(&role);
        return;
    }
    // `cargo test --benches` runs bench targets with no `--bench` flag: a short smoke run then.
    let benching = std::env::args().any(|a| a == "--bench");
    let samples = if benching {
        env_u64(SAMPLES_ENV, 5000)
    } else {
        200
    };
    let rate = env_u64("HOLDER_IPC_BENCH_RATE", 1000);
    quiet_ipc_logging();
    println!("iceoryx2 IPC between two processes, {samples} samples per case at {rate} Hz (ns):");
    println!(
        "{:<34} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6}",
        "case", "p50", "p99", "p99.9", "max", "mean", "n"
    );
    let row = |name: &str, h: &Histogram<u64>| {
        println!(
            "{name:<34} {:>8} {:>8} {:>8} {:>8} {:>8.0} {:>6}",
            h.value_at_quantile(0.5),
            h.value_at_quantile(0.99),
            h.value_at_quantile(0.999),
            h.max(),
            h.mean(),
            h.len()
        );
    };
    // The bare event and the wait-mode wrench sample, alternated round by round, so that their
    // ratio compares the two under the same state of the machine (on a shared virtual machine
    // the wake-up latency moves by 2x from one minute to the next).
    let rounds = if benching {
        env_u64(ROUNDS_ENV, 4).clamp(1, samples)
    } else {
        1
    };
    let (mut one_way, mut half) = (histogram(), histogram());
    let (mut sleeping, mut yielding) = (histogram(), histogram());
    let (mut sleeping_ratios, mut yielding_ratios) = (Vec::new(), Vec::new());
    let p50 = |h: &Histogram<u64>| h.value_at_quantile(0.5) as f64;
    for _ in 0..rounds {
        let [o, h] = isolated(|r| event(r, samples / rounds, rate));
        let s = isolated(|r| wrench(r, false, false, samples / rounds));
        let y = isolated(|r| wrench(r, false, true, samples / rounds));
        let base = p50(&o).max(1.0);
        sleeping_ratios.push(p50(&s) / base);
        yielding_ratios.push(p50(&y) / base);
        one_way.add(&o).expect("same histogram bounds");
        half.add(&h).expect("same histogram bounds");
        sleeping.add(&s).expect("same histogram bounds");
        yielding.add(&y).expect("same histogram bounds");
    }
    row("event wake-up, one way", &one_way);
    row("event wake-up, half round trip", &half);
    row("wrench, wait", &sleeping);
    row("wrench, wait, publisher yields", &yielding);
    let cases: [(&str, &Case<'_>); 3] = [
        ("wrench, spin", &|r| wrench(r, true, false, samples)),
        ("state->command, wait", &|r| {
            state_to_command(r, false, samples, rate)
        }),
        ("state->command, spin", &|r| {
            state_to_command(r, true, samples, rate)
        }),
    ];
    for (name, run) in cases {
        row(name, &isolated(run));
    }
    let base = p50(&one_way).max(1.0);
    for (name, h, ratios) in [
        ("wrench, wait", &sleeping, &sleeping_ratios),
        (
            "wrench, wait, publisher yields",
            &yielding,
            &yielding_ratios,
        ),
    ] {
        let by_round: Vec<String> = ratios.iter().map(|r| format!("{r:.2}")).collect();
        println!(
            "{name}: p50 {:.2}x the one-way event over all samples; by round ({rounds} {}, alternated): {}",
            p50(h) / base,
            if rounds == 1 { "round" } else { "rounds" },
            by_round.join(", ")
        );
    }
}
