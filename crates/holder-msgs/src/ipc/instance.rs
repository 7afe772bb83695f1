//! Opening an iceoryx2 instance, the system-wide one or an isolated one under a root folder:
//! this process's node, the clean-up of dead nodes, the node listing behind the peers' liveness,
//! and the removal of an isolated instance's `/dev/shm` objects once every process of it ended.

use core::time::Duration;
use std::os::unix::ffi::OsStrExt;
use std::path::PathBuf;

use iceoryx2::node::NodeState;
use iceoryx2::prelude::*;

use super::IpcError;
use super::sharing::{Share, Sharing, instance_group};
use crate::ServiceNames;
use crate::peers::PeerWatch;

/// How long the clean-up of one dead node waits while another thread of this process cleans
/// it up at the same moment.
const CLEANUP_TIMEOUT: Duration = Duration::from_millis(500);

/// Where the shared-memory objects live (iceoryx2-pal-configuration's
/// `SHARED_MEMORY_DIRECTORY` on Linux).
pub(super) const SHM_DIR: &str = "/dev/shm";

/// How to open the IPC layer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcConfig {
    /// The service-name prefix (see [`ServiceNames::new`]).
    pub prefix: String,
    /// An iceoryx2 root directory. `None` uses iceoryx2's defaults (the system-wide instance).
    /// `Some(dir)` makes an isolated instance: its files live under `dir` and its shared-memory
    /// objects carry a prefix derived from `dir`, so that processes given the same `dir` meet and
    /// processes given different ones never do (tests give each case its own directory).
    pub root: Option<PathBuf>,
    /// The iceoryx2 node name of this process (for example `holderd` or `holder-ft`), used by
    /// peers to see whether this process is alive.
    pub node_name: String,
    /// The group (numeric id) this process hands its iceoryx2 resources to (see the `ipc`
    /// module's documentation); only with a `root`. `None` takes the root folder's group when
    /// the folder has its set-group-ID bit, and shares nothing otherwise.
    pub group: Option<u32>,
}

impl IpcConfig {
    /// The system-wide instance with `prefix`, as node `node_name`.
    pub fn new(prefix: &str, node_name: &str) -> Self {
        Self {
            prefix: prefix.to_owned(),
            root: None,
            node_name: node_name.to_owned(),
            group: None,
        }
    }

    /// An isolated instance under `root` (see [`IpcConfig::root`]).
    pub fn isolated(root: impl Into<PathBuf>, prefix: &str, node_name: &str) -> Self {
        Self {
            prefix: prefix.to_owned(),
            root: Some(root.into()),
            node_name: node_name.to_owned(),
            group: None,
        }
    }

    /// The same, sharing the instance with group `gid` (see [`IpcConfig::group`]).
    pub fn with_group(mut self, gid: u32) -> Self {
        self.group = Some(gid);
        self
    }
}

/// What a node listing says about a peer process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerState {
    /// At least one node of that name is alive.
    Alive,
    /// Only dead nodes of that name exist (the process died without cleaning up).
    Dead,
    /// No node of that name exists.
    Absent,
}

/// The result of a dead-node cleanup.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CleanupReport {
    /// Dead nodes whose stale resources were removed.
    pub removed: u32,
    /// Dead nodes whose resources could not be removed (for example missing permissions).
    pub failed: u32,
}

/// An open IPC context: one iceoryx2 node and the service names of one holder system.
pub struct Ipc {
    // Dropped first: the sharing thread stops before the node goes.
    pub(super) sharing: Option<Sharing>,
    pub(super) node: Node<ipc::Service>,
    names: ServiceNames,
    startup_cleanup: CleanupReport,
}

impl core::fmt::Debug for Ipc {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Ipc")
            .field("node", self.node.name())
            .field("prefix", &self.names.prefix())
            .finish()
    }
}

impl Ipc {
    /// Opens the IPC layer: validates the prefix, removes the stale resources of dead nodes
    /// (processes that were killed) and creates this process's node.
    pub fn open(config: IpcConfig) -> Result<Self, IpcError> {
        let names = ServiceNames::new(&config.prefix)?;
        let mut iox = Config::default();
        let mut share = None;
        if let Some(root) = &config.root {
            let (abs, prefix) = isolate(&mut iox, root)?;
            if let Some(gid) = instance_group(config.group, &abs)? {
                share = Some(Share::new(abs, prefix, gid, &iox));
            }
        }
        // Dead nodes are cleaned up explicitly below, so the count can be reported.
        iox.global.node.cleanup_dead_nodes_on_creation = false;
        let startup_cleanup = cleanup_dead_nodes_in(&iox)?;
        let node = create_node(&config.node_name, &iox)?;
        let sharing = share.map(Sharing::start).transpose()?;
        Ok(Self {
            sharing,
            node,
            names,
            startup_cleanup,
        })
    }

    /// The service names of this system.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// The dead nodes cleaned up when this context was opened.
    pub fn startup_cleanup(&self) -> CleanupReport {
        self.startup_cleanup
    }

    /// Whether a process with node name `node_name` is alive, dead or absent in this instance.
    ///
    /// Lists the nodes (allocates; a few hundred microseconds on a small machine): meant for a
    /// supervision rate, not for a control loop's thread ([`Ipc::watch_peers`] is).
    pub fn peer_state(&self, node_name: &str) -> Result<PeerState, IpcError> {
        Ok(crate::peers::peer_states_in(self.node.config(), &[node_name])?[0])
    }

    /// The process ids of the live nodes named `node_name` in this instance other than this
    /// process's own node (one listing; allocates).
    pub fn other_live_nodes(&self, node_name: &str) -> Result<Vec<u32>, IpcError> {
        crate::peers::other_live_pids_in(self.node.config(), node_name, self.node.id())
    }

    /// Watches the processes with node names `names` from a thread of its own, which lists the
    /// nodes every `period` (see [`PeerWatch`]): a control loop reads the liveness of its peers
    /// without listing them itself.
    pub fn watch_peers(&self, names: &[&str], period: Duration) -> Result<PeerWatch, IpcError> {
        PeerWatch::start(self.node.config().clone(), names, period)
    }

    /// Removes the stale resources of every dead node in this instance.
    pub fn cleanup_dead_nodes(&self) -> Result<CleanupReport, IpcError> {
        cleanup_dead_nodes_in(self.node.config())
    }
}

/// Creates this process's node `name` in the instance of `iox`, with iceoryx2's signal handling
/// disabled (the binaries handle SIGINT and SIGTERM).
fn create_node(name: &str, iox: &Config) -> Result<Node<ipc::Service>, IpcError> {
    let node_name = NodeName::new(name).map_err(|e| IpcError::InvalidName {
        name: name.to_owned(),
        reason: format!("{e:?}"),
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(iox)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| IpcError::Node {
            name: name.to_owned(),
            reason: format!("{e:?}"),
        })
}

/// Lowers iceoryx2's own logging to errors, unless the `IOX2_LOG_LEVEL` environment variable
/// says otherwise. iceoryx2 reports recoverable conditions (such as running without a config
/// file) as warnings, which would only clutter a service's log. Affects the whole process.
pub fn quiet_ipc_logging() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// Removes the stale resources of every dead node in the instance of `config`.
pub(crate) fn cleanup_dead_nodes_in(config: &Config) -> Result<CleanupReport, IpcError> {
    let mut dead = Vec::new();
    Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::NodeList {
        reason: format!("{e:?}"),
    })?;
    let mut report = CleanupReport::default();
    for view in dead {
        // Another thread of this process may be cleaning up at the same moment; iceoryx2 then
        // reports contention, so wait a bounded time for it instead of failing.
        match view.blocking_remove_stale_resources(CLEANUP_TIMEOUT) {
            Ok(()) => report.removed += 1,
            Err(e) => {
                eprintln!(
                    "holder-msgs: stale resources of a dead node could not be removed: {e:?}"
                );
                report.failed += 1;
            }
        }
    }
    Ok(report)
}

/// Points `config` at an isolated instance under `root`. Returns the root's canonical path and
/// the prefix of the instance's objects in `/dev/shm`.
fn isolate(config: &mut Config, root: &std::path::Path) -> Result<(PathBuf, String), IpcError> {
    let refuse = |reason: String| IpcError::Root {
        path: root.to_owned(),
        reason,
    };
    std::fs::create_dir_all(root).map_err(|e| refuse(e.to_string()))?;
    let abs = std::fs::canonicalize(root).map_err(|e| refuse(e.to_string()))?;
    let path = Path::new(abs.as_os_str().as_bytes()).map_err(|e| refuse(format!("{e:?}")))?;
    config.global.set_root_path(&path);
    // The shared-memory objects live in one system-wide namespace; a prefix derived from the
    // root keeps instances with different roots apart.
    let prefix = shm_prefix(&abs);
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| refuse(format!("{e:?}")))?;
    Ok((abs, prefix))
}

/// The prefix of the `/dev/shm` objects of the isolated instance with canonical root `abs`.
fn shm_prefix(abs: &std::path::Path) -> String {
    format!("hx{:016x}_", fnv1a(abs.as_os_str().as_bytes()))
}

/// The prefix of the `/dev/shm` objects of the isolated instance under `root` (an existing
/// folder).
pub fn instance_prefix(root: &std::path::Path) -> std::io::Result<String> {
    Ok(shm_prefix(&std::fs::canonicalize(root)?))
}

/// Removes the `/dev/shm` objects this user owns of the isolated instance under `root`, once
/// every process of the instance has ended: iceoryx2 0.10 leaves an instance's node counter
/// there (and the segments of processes that were killed), which outlive the root folder.
/// Call it before the root folder goes (the instance's prefix is derived from its canonical
/// path). Returns how many objects were removed.
pub fn remove_instance_objects(root: &std::path::Path) -> std::io::Result<u32> {
    use std::os::unix::fs::MetadataExt;
    let prefix = instance_prefix(root)?;
    // SAFETY: geteuid has no preconditions and cannot fail.
    let uid = unsafe { libc::geteuid() };
    let mut removed = 0;
    for entry in std::fs::read_dir(SHM_DIR)? {
        let entry = entry?;
        let ours = entry.file_name().as_bytes().starts_with(prefix.as_bytes())
            && entry.metadata().is_ok_and(|m| m.uid() == uid);
        if ours && std::fs::remove_file(entry.path()).is_ok() {
            removed += 1;
        }
    }
    Ok(removed)
}

/// Removes the `/dev/shm` objects of the isolated instance under a root when dropped (see
/// [`remove_instance_objects`]): for a test or a tool that starts an instance in a folder of its
/// own. Declare it after the folder's guard and before the instance's processes and handles, so
/// that it is dropped after them and before the folder.
#[derive(Debug)]
pub struct InstanceCleanup {
    root: PathBuf,
}

impl InstanceCleanup {
    /// The clean-up of the instance under `root` (which need not exist yet).
    pub fn new(root: &std::path::Path) -> Self {
        Self {
            root: root.to_owned(),
        }
    }
}

impl Drop for InstanceCleanup {
    fn drop(&mut self) {
        // A root that never came to exist has no objects.
        let _ = remove_instance_objects(&self.root);
    }
}

/// The 64-bit FNV-1a hash.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}
