//! What the daemon opens at start and closes at the end: its iceoryx2 ports (with the instance
//! lock that makes it the only controller there) and its log (with the log name's lock).

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use holder_log::{CycleRecords, LogSummary, Logger, LoggerConfig, LoggerHandle, PushError, Record};
use holder_model::Model;
use holder_msgs::{
    ControllerStatus, Ipc, IpcConfig, JointCommand, JointState, OperatorReply, OperatorRequest,
    Publisher, SimTruth, Subscriber, WrenchSample,
};

use super::{NODE_NAME, log_header, refuse_other_controllers, snapshot_record};
use crate::config::{Config, Loaded, Pairing};
use crate::controller::Controller;
use crate::lock;

/// holderd's iceoryx2 ports, opened once at start. The fields drop in order: the ports, then
/// the instance, then its lock.
pub(super) struct Ports {
    pub joint: Subscriber<JointState>,
    pub wrench: Subscriber<WrenchSample>,
    pub request: Subscriber<OperatorRequest>,
    pub deadman: Subscriber<OperatorRequest>,
    pub command: Publisher<JointCommand>,
    pub status: Publisher<ControllerStatus>,
    pub reply: Publisher<OperatorReply>,
    /// The simulator's ground truth, when there is one: logged for analysis, never given to
    /// the controller.
    pub truth: Subscriber<SimTruth>,
    pub ipc: Ipc,
    /// One controller per instance (see `lock`), held as long as the ports are.
    _instance_lock: lock::Exclusive,
}

impl Ports {
    /// Opens the instance the configuration names (its root's access checked, the instance
    /// locked, another live holderd refused, dead nodes cleaned up), every port, and shares
    /// the ports' resources with the `[ipc] group` when there is one.
    pub fn open(c: &Config) -> Result<Self> {
        holder_msgs::quiet_ipc_logging();
        let ipc_config = match &c.ipc.root {
            Some(root) => {
                let config = IpcConfig::isolated(root.clone(), &c.ipc.prefix, NODE_NAME);
                match crate::access::check_root(root, c.ipc.group.as_deref())? {
                    Some(gid) => config.with_group(gid),
                    None => config,
                }
            }
            None => {
                eprintln!(
                    "holderd: warning: shared memory in the system-wide iceoryx2 instance; set [ipc] root for access control"
                );
                IpcConfig::new(&c.ipc.prefix, NODE_NAME)
            }
        };
        let instance_lock = lock::take(
            &lock::instance_lock_path(c.ipc.root.as_deref(), &c.ipc.prefix),
            &format!("this iceoryx2 instance with prefix {:?}", c.ipc.prefix),
        )?;
        let ipc = Ipc::open(ipc_config).context("cannot open shared memory")?;
        refuse_other_controllers(&ipc)?;
        let cleaned = ipc.startup_cleanup();
        eprintln!(
            "holderd: shared memory under prefix \"{}\" ({cleaned:?})",
            c.ipc.prefix
        );
        let names = ipc.names().clone();
        let ports = Self {
            joint: ipc.subscriber(&names.joint_state())?,
            wrench: ipc.subscriber(&names.wrench())?,
            request: ipc.subscriber(&names.request())?,
            deadman: ipc.subscriber(&names.deadman())?,
            command: ipc.publisher(&names.joint_command())?,
            status: ipc.publisher(&names.status())?,
            reply: ipc.publisher(&names.reply())?,
            truth: ipc.subscriber(&names.sim_truth())?,
            ipc,
            _instance_lock: instance_lock,
        };
        if let (Some(group), Some(_)) = (&c.ipc.group, ports.ipc.group()) {
            // Every port handed its resources over when it was created; this pass only times
            // one. Later passes run on holder-msgs' sharing thread, never in the loop.
            let t0 = Instant::now();
            let report = ports.ipc.share()?;
            eprintln!(
                "holderd: iceoryx2 resources shared with group {group:?} ({} of this process; a pass takes {} us, every {} ms off the control thread)",
                report.seen,
                t0.elapsed().as_micros(),
                holder_msgs::SHARE_INTERVAL.as_millis()
            );
        }
        Ok(ports)
    }
}

/// The daemon's log: the logging thread, the control thread's handle to it, and the lock on
/// the log's name, held as long as the log is written.
pub(super) struct Log {
    pub handle: LoggerHandle,
    logger: Logger,
    /// In lockstep nothing keeps time with the wall clock, so the loop waits for the logger (up
    /// to a second per record) rather than outrunning it: a simulated session of any length is
    /// logged whole. In real time the control thread never waits on the log.
    lockstep: bool,
    _lock: lock::Exclusive,
}

impl Log {
    /// Starts the log the configuration asks for (`None` when logging is off), with the header
    /// that makes every file self-contained: the URDF, the effective configuration, the run's
    /// metadata and the controller's start snapshot.
    pub fn open<const N: usize>(
        loaded: &Loaded,
        urdf: &str,
        model: &Model<N>,
        controller: &Controller<N>,
    ) -> Result<Option<Self>> {
        let c = &loaded.config;
        if !c.log.enabled {
            return Ok(None);
        }
        let dir = c.log.dir.clone();
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create the log folder {}", dir.display()))?;
        let log_lock = lock::take(
            &lock::log_lock_path(&dir, &c.log.name),
            &format!("the log {:?} in {}", c.log.name, dir.display()),
        )?;
        let mut lc = LoggerConfig::new(&dir, &c.log.name);
        lc.compression = c.log.compression.into();
        lc.chunk_max_duration = Duration::from_secs_f64(c.log.chunk_ms * 1e-3);
        lc.rotate_bytes = (c.log.rotate_mb > 0.0).then_some((c.log.rotate_mb * 1e6) as u64);
        lc.rotate_duration =
            (c.log.rotate_s > 0.0).then(|| Duration::from_secs_f64(c.log.rotate_s));
        lc.queue_capacity = c.log.queue;
        lc.file_size_limit = (c.log.file_size_limit > 0).then_some(c.log.file_size_limit);
        let snapshot = snapshot_record(controller, 0, 0)
            .context("the controller's start snapshot")?
            .context("the controller's start snapshot: a tool identification holds samples")?;
        let header = log_header(loaded, urdf, model, snapshot);
        let (logger, handle) = Logger::start(lc, header).context("cannot start the logger")?;
        Ok(Some(Self {
            handle,
            logger,
            lockstep: c.procedure.pairing == Pairing::Lockstep,
            _lock: log_lock,
        }))
    }

    /// Queues one record (in lockstep waiting up to a second for room).
    pub fn push(&self, r: Record) -> Result<(), PushError> {
        if self.lockstep {
            self.handle.push_waiting(r, Duration::from_secs(1))
        } else {
            self.handle.push(r)
        }
    }

    /// Queues one cycle's records as one entry (in lockstep waiting up to a second for room).
    pub fn push_cycle(&self, cycle: CycleRecords) -> Result<(), PushError> {
        if self.lockstep {
            self.handle
                .push_cycle_waiting(cycle, Duration::from_secs(1))
        } else {
            self.handle.push_cycle(cycle)
        }
    }

    /// Closes the log: the logging thread writes what is queued and ends the file.
    pub fn finish(self) -> Result<LogSummary, holder_log::LogError> {
        let Self { handle, logger, .. } = self;
        drop(handle);
        logger.finish()
    }
}
