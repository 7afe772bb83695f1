//! `holder ctl`: the operator interface to a running holderd, over iceoryx2.
//!
//! Every action is one `OperatorRequest` on the daemon's request service; the daemon answers on
//! its reply service (matched by this process's client id and the request's sequence number).
//! `deadman` is the enabling signal: heartbeats on the deadman service for as long as it runs,
//! as a foot pedal held down would send them. `status` prints the daemon's latest status.
//!
//! A member of the daemon's `[ipc] group` may do all of this: the daemon marks its root folder
//! with the set-group-ID bit, from which this process learns the group and hands the iceoryx2
//! resources it creates to it (`holder_msgs::ipc`). Any other user is refused.

use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use holder_msgs::{
    ControlLevel, ControllerStatus, IdentifyStep, Ipc, IpcConfig, OperatorAction, OperatorReply,
    OperatorRequest, PivotStep, status_flags,
};
use holderd::controller::{Level, State};

/// Where the daemon is.
#[derive(Clone, Debug)]
pub struct Target {
    /// Service prefix.
    pub prefix: String,
    /// iceoryx2 root (an isolated instance), if any.
    pub root: Option<std::path::PathBuf>,
}

fn open(target: &Target) -> Result<Ipc> {
    holder_msgs::quiet_ipc_logging();
    let name = format!("holder-ctl-{}", std::process::id());
    let cfg = match &target.root {
        // A client never creates the daemon's root: a folder made here would carry this
        // process's permissions, which the daemon then refuses.
        Some(r) if !r.is_dir() => anyhow::bail!(
            "no holder instance under {}: the folder does not exist",
            r.display()
        ),
        Some(r) => IpcConfig::isolated(r.clone(), &target.prefix, &name),
        None => IpcConfig::new(&target.prefix, &name),
    };
    Ipc::open(cfg).context("cannot open shared memory")
}

/// A `holder ctl` command: one operator request, the status, or the enabling pedal.
#[derive(Clone, Debug, PartialEq, clap::Subcommand)]
pub enum Command {
    /// Print the daemon's latest status.
    Status,
    /// Free motion of the tool (no RCM yet), for bringing the scope to the port.
    Translate,
    /// Register the RCM at the scope's current pose.
    Register {
        /// Depth of the scope's tip past the trocar, m (default: the daemon's
        /// procedure.registration_depth).
        #[arg(value_parser = crate::args::positive_number)]
        depth_m: Option<f64>,
    },
    /// Register the RCM by pivot calibration: start, pivot the scope about the port, finish.
    RegisterPivot {
        /// The calibration's step.
        #[arg(value_enum, default_value_t = PivotStep::Start)]
        step: PivotStep,
    },
    /// Enter co-working (needs a tare and a registered RCM).
    Enable,
    /// Leave co-working: hold the RCM.
    Disable,
    /// Hold where the arm is.
    Hold,
    /// Take the sensor's bias from an average of still samples.
    Tare,
    /// Identify the tool's load from still samples at several orientations.
    IdentifyTool {
        /// Add a sample at this orientation, solve from the samples, or clear them.
        #[arg(value_enum, default_value_t = IdentifyStep::Add)]
        step: IdentifyStep,
    },
    /// Leave a fault for idle.
    Reset,
    /// Emergency stop: brake the arm.
    Estop,
    /// Hold the enabling pedal down for a while (heartbeats at 20 Hz).
    Deadman {
        /// How long, s.
        #[arg(default_value_t = 10.0, value_parser = crate::args::positive_seconds)]
        seconds: f64,
    },
    /// Stop the daemon (it holds the arm first).
    Shutdown,
}

impl Command {
    /// The operator request this command sends, with its arguments (`None` for the status and
    /// the pedal, which are not requests).
    pub fn request(&self) -> Option<(OperatorAction, [f64; 4])> {
        use OperatorAction as A;
        let one = |x: f64| [x, 0.0, 0.0, 0.0];
        Some(match self {
            Command::Status | Command::Deadman { .. } => return None,
            Command::Translate => (A::Translate, one(0.0)),
            Command::Register { depth_m } => (A::Register, one(depth_m.unwrap_or(0.0))),
            Command::RegisterPivot { step } => (A::RegisterPivot, one(step.arg())),
            Command::Enable => (A::Enable, one(0.0)),
            Command::Disable => (A::Disable, one(0.0)),
            Command::Hold => (A::Hold, one(0.0)),
            Command::Tare => (A::Tare, one(0.0)),
            Command::IdentifyTool { step } => (A::IdentifyTool, one(step.arg())),
            Command::Reset => (A::Reset, one(0.0)),
            Command::Estop => (A::EStop, one(0.0)),
            Command::Shutdown => (A::Shutdown, one(0.0)),
        })
    }
}

/// The operator request a `holder ctl` command word sends (`"tare"`, `"register"`, ...), by the
/// same words as the command line's subcommands.
pub fn action(word: &str) -> Result<OperatorAction> {
    #[derive(clap::Parser)]
    struct One {
        #[command(subcommand)]
        command: Command,
    }
    let one = <One as clap::Parser>::try_parse_from(["ctl", word])
        .map_err(|e| anyhow::anyhow!("{word:?} is not a holder ctl command: {e}"))?;
    match one.command.request() {
        Some((action, _)) => Ok(action),
        None => bail!("{word:?} is not an operator request"),
    }
}

/// Send one request and wait for its reply. Returns (ok, message).
pub fn request(
    target: &Target,
    action: OperatorAction,
    arg: [f64; 4],
    timeout: Duration,
) -> Result<(bool, String)> {
    let ipc = open(target)?;
    let names = ipc.names().clone();
    let mut replies = ipc.subscriber::<OperatorReply>(&names.reply())?;
    let mut requests = ipc.publisher::<OperatorRequest>(&names.request())?;
    let client = u64::from(std::process::id());
    let mut req = OperatorRequest::new(action, client);
    req.arg = arg;
    // Let the daemon's subscriber see the new publisher before the first sample.
    std::thread::sleep(Duration::from_millis(50));
    let seq = requests.send(&req)?;
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        if let Some(r) = replies.wait(Duration::from_millis(50))?
            && r.client_id == client
            && r.request_seq == seq
        {
            return Ok((r.ok != 0, r.message().unwrap_or("").to_string()));
        }
    }
    bail!(
        "no reply from holderd within {timeout:?} (is it running with prefix {:?}?)",
        target.prefix
    )
}

/// The daemon's latest status, waiting up to `timeout` for one.
pub fn status(target: &Target, timeout: Duration) -> Result<ControllerStatus> {
    let ipc = open(target)?;
    let mut sub = ipc.subscriber::<ControllerStatus>(&ipc.names().status())?;
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        if let Some(s) = sub.wait(Duration::from_millis(50))? {
            let newest = sub.drain_latest()?.unwrap_or(s);
            return Ok(newest);
        }
    }
    bail!(
        "no status from holderd within {timeout:?} (is it running with prefix {:?}?)",
        target.prefix
    )
}

/// The status as lines a person reads.
pub fn render_status(s: &ControllerStatus) -> String {
    let state = State::from_code(s.state).map_or("unknown", State::name);
    let level = ControlLevel::try_from(s.level).map_or("unknown", |l| Level::from(l).word());
    let flag = |f: u32| if s.flags & f != 0 { "yes" } else { "no" };
    format!(
        "state: {state} ({level} level), fault code {}\ncycle {}: RCM error {:.3} mm, trocar force {:.2} N, insertion {:.1} mm\nregistered {}, deadman {}, tared {}, logging {}\nsample-to-command p50 {:.1} us, p99 {:.1} us; compute p99 {:.1} us; overruns {}, log drops {}\n",
        s.fault,
        s.tick,
        s.rcm_error_m * 1e3,
        s.trocar_force_n,
        s.insertion_m * 1e3,
        flag(status_flags::RCM_REGISTERED),
        flag(status_flags::DEADMAN_ALIVE),
        flag(status_flags::TARED),
        flag(status_flags::LOGGING),
        s.sample_to_command.p50_ns as f64 * 1e-3,
        s.sample_to_command.p99_ns as f64 * 1e-3,
        s.compute.p99_ns as f64 * 1e-3,
        s.overruns,
        s.log_dropped,
    ) + &match s.last_refusal() {
        Some(text) => format!("refused requests: {} (last: {text})\n", s.refused_requests),
        None => "refused requests: none\n".to_string(),
    }
}

/// Send enabling-signal heartbeats at `rate_hz` for `seconds` (the foot pedal).
pub fn deadman(target: &Target, seconds: f64, rate_hz: f64) -> Result<u64> {
    if !(seconds > 0.0 && seconds <= 86_400.0 && rate_hz > 0.0 && rate_hz <= 1e4) {
        bail!("deadman needs a positive duration of at most a day and a rate of at most 10 kHz");
    }
    let ipc = open(target)?;
    let mut pedal = ipc.publisher::<OperatorRequest>(&ipc.names().deadman())?;
    let client = u64::from(std::process::id());
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let until = Instant::now() + Duration::from_secs_f64(seconds);
    let mut sent = 0;
    while Instant::now() < until {
        pedal.send(&OperatorRequest::new(OperatorAction::Deadman, client))?;
        sent += 1;
        std::thread::sleep(period);
    }
    Ok(sent)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_command_word_names_its_request() {
        assert_eq!(action("tare").unwrap(), OperatorAction::Tare);
        assert_eq!(
            action("register-pivot").unwrap(),
            OperatorAction::RegisterPivot
        );
        assert_eq!(action("estop").unwrap(), OperatorAction::EStop);
        assert!(action("status").is_err(), "the status is not a request");
        assert!(action("nonsense").is_err());
    }

    #[test]
    fn every_request_has_its_word_as_a_ctl_command() {
        // The status and the pedal are ctl commands but not requests.
        for &a in OperatorAction::ALL {
            match a {
                OperatorAction::Status | OperatorAction::Deadman => {
                    assert!(action(a.word()).is_err(), "{a}")
                }
                _ => assert_eq!(action(a.word()).unwrap(), a, "{a}"),
            }
        }
    }

    #[test]
    fn the_steps_reach_the_daemon_as_it_reads_them() {
        use holderd::controller::Request;
        for (step, want) in [
            (PivotStep::Start, PivotStep::Start),
            (PivotStep::Finish, PivotStep::Finish),
        ] {
            let (a, arg) = Command::RegisterPivot { step }.request().unwrap();
            assert_eq!(Request::decode(a, arg), Request::RegisterPivot(want));
        }
        for step in [IdentifyStep::Add, IdentifyStep::Solve, IdentifyStep::Clear] {
            let (a, arg) = Command::IdentifyTool { step }.request().unwrap();
            assert_eq!(Request::decode(a, arg), Request::IdentifyTool(step));
        }
        let (a, arg) = Command::Register {
            depth_m: Some(0.07),
        }
        .request()
        .unwrap();
        assert_eq!(
            Request::decode(a, arg),
            Request::Register { depth: Some(0.07) }
        );
        let (a, arg) = Command::Register { depth_m: None }.request().unwrap();
        assert_eq!(Request::decode(a, arg), Request::Register { depth: None });
    }

    #[test]
    fn the_status_names_every_state_and_level_it_can_carry() {
        let mut s =
            ControllerStatus::new(holder_msgs::ControllerState::CoWorking, ControlLevel::Servo);
        assert!(render_status(&s).starts_with("state: co-working (servo level)"));
        s.state = 9;
        s.level = 7;
        assert!(render_status(&s).starts_with("state: unknown (unknown level)"));
    }
}
