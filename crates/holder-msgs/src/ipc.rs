//! A thin, typed layer over iceoryx2 publish-subscribe and events.
//!
//! Every service of a holder system is opened through [`Ipc`], with the same quality of service
//! for every port, so that any two processes of this workspace agree on it:
//!
//! - no history: a subscriber that joins late sees only samples sent after it connected;
//! - each subscriber buffers the newest [`SUBSCRIBER_BUFFER`] samples; when the buffer is full
//!   the publisher overwrites the oldest sample (iceoryx2's safe overflow), so a slow reader
//!   loses old samples and never blocks the writer; gaps show in [`crate::Header::seq`];
//! - each publish-subscribe service has an event service of the same name; a [`Publisher`]
//!   notifies it after every sample, and a [`Subscriber`] can block on it with
//!   [`Subscriber::wait`];
//! - a sample lives in its publisher's shared memory: samples that a subscriber has not yet
//!   received are lost when their publisher is dropped (a publishing process lives as long as
//!   its stream, so this matters only at shutdown).
//!
//! Receiving and notifying allocate nothing once the ports exist; [`Publisher::send`] makes one
//! 48-byte allocation per sample inside iceoryx2 0.10's loan.
//!
//! iceoryx2's own signal handling is disabled: the binaries handle SIGINT and SIGTERM.
//!
//! # Sharing an instance with a group
//!
//! iceoryx2 0.10 creates every resource readable and writable by its owner only (its shared
//! memory in `/dev/shm`, the unix datagram sockets of its events, the files of its nodes and
//! services). An isolated instance ([`IpcConfig::root`]) can instead be shared with one group
//! ([`IpcConfig::group`]): every process of the instance then hands each resource *it owns* to
//! the group once the resource is initialised — the objects in `/dev/shm` whose names carry the
//! instance's prefix, and the folders, files and sockets under the root — by changing its group
//! (`chown(-1, gid)`, which needs the process's user to be a member) and giving the group what
//! the owner has (read and write; search on folders). Other users get nothing: their bits are
//! cleared, including on the node counter that iceoryx2 creates open to everyone.
//!
//! iceoryx2 marks a resource that is still being set up by its permission bits (a shared-memory
//! object without the owner's read bit, a node's monitor file without it, a service or node
//! description at exactly owner read-write); such a resource is left alone and handed over on a
//! later pass. Passes run right after the node and every port are created, and then every
//! [`SHARE_INTERVAL`] on a thread of their own (a new peer creates connection segments later),
//! never on the caller's thread while it exchanges samples.
//!
//! A peer of another user that opens a resource not yet handed over waits: iceoryx2 retries a
//! shared-memory object it may not open for up to its creation timeout (1 s), so a publisher's
//! data segment and the connection segments reach their peers once the pass after their creation
//! ran. A notifier does not wait for a listener it may not open, and retries only when the
//! service's list of listeners changes; so after a listener is handed over, [`Ipc::listener`]
//! creates and drops a second listener on the same service, which makes every notifier retry.
//! A group process started with a root whose set-group-ID bit is set (holderd sets it on its
//! root when `[ipc] group` is configured) takes the root's group as the instance's group.

use core::marker::PhantomData;
use core::time::Duration;
use std::os::unix::ffi::OsStrExt;
use std::path::PathBuf;
use std::sync::Arc;

use iceoryx2::node::NodeState;
use iceoryx2::port::listener::Listener as IoxListener;
use iceoryx2::port::notifier::Notifier as IoxNotifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

use crate::peers::PeerWatch;
use crate::periodic::Periodic;
use crate::{Message, MsgError, ServiceNames, monotonic_ns};

/// The number of samples each subscriber buffers before the oldest is overwritten.
pub const SUBSCRIBER_BUFFER: usize = 4;
const MAX_PUBLISHERS: usize = 4;
const MAX_SUBSCRIBERS: usize = 8;
const MAX_NODES: usize = 16;
/// The largest event id of our event services. Every notify uses the default id 0; iceoryx2
/// keeps one bit per possible id and a listener's every wake-up clears them one byte at a
/// time, so 255 possible ids (its default) cost 32 atomic swaps and 256 bit tests per wake-up
/// where 8 cost one.
const EVENT_ID_MAX: usize = 7;
const MAX_NOTIFIERS: usize = 8;
const MAX_LISTENERS: usize = 8;
const CLEANUP_TIMEOUT: Duration = Duration::from_millis(500);

/// Errors of the IPC layer.
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// The service-name prefix is not acceptable.
    #[error("invalid IPC prefix {prefix:?}: {reason}")]
    InvalidPrefix {
        /// The refused prefix.
        prefix: String,
        /// Why it was refused.
        reason: &'static str,
    },
    /// A node or service name is not acceptable to iceoryx2.
    #[error("invalid name {name:?}: {reason}")]
    InvalidName {
        /// The refused name.
        name: String,
        /// Why it was refused.
        reason: String,
    },
    /// The iceoryx2 root directory cannot be used.
    #[error("iceoryx2 root {path:?} cannot be used: {reason}")]
    Root {
        /// The root directory.
        path: PathBuf,
        /// Why it cannot be used.
        reason: String,
    },
    /// The iceoryx2 node could not be created.
    #[error("iceoryx2 node {name:?} could not be created: {reason}")]
    Node {
        /// The node name.
        name: String,
        /// The iceoryx2 failure.
        reason: String,
    },
    /// The service exists with another message type or layout version.
    #[error(
        "service {service:?} exists with a different message layout (this build uses {type_name}); \
         the peer was built from another layout version"
    )]
    IncompatibleLayout {
        /// The service name.
        service: Arc<str>,
        /// The type name this build uses.
        type_name: &'static str,
    },
    /// A service could not be opened or created.
    #[error("service {service:?} could not be opened: {reason}")]
    Service {
        /// The service name.
        service: Arc<str>,
        /// The iceoryx2 failure.
        reason: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("{port} port on service {service:?} could not be created: {reason}")]
    Port {
        /// The service name.
        service: Arc<str>,
        /// The kind of port.
        port: &'static str,
        /// The iceoryx2 failure.
        reason: String,
    },
    /// Sending, receiving, notifying or waiting failed in iceoryx2.
    #[error("{operation} on service {service:?} failed: {reason}")]
    Transfer {
        /// The service name.
        service: Arc<str>,
        /// What was being done.
        operation: &'static str,
        /// The iceoryx2 failure.
        reason: String,
    },
    /// A sample was refused by [`Message::validate`].
    #[error("sample on service {service:?} refused: {source}")]
    Invalid {
        /// The service name.
        service: Arc<str>,
        /// The validation failure.
        source: MsgError,
    },
    /// Listing or cleaning up nodes failed.
    #[error("node list failed: {reason}")]
    NodeList {
        /// The iceoryx2 failure.
        reason: String,
    },
    /// The instance's resources cannot be handed to its group.
    #[error("iceoryx2 resources cannot be handed to group id {gid}: {reason}")]
    Share {
        /// The group.
        gid: u32,
        /// Why not.
        reason: String,
    },
}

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
    /// The group (numeric id) this process hands its iceoryx2 resources to (see the module
    /// documentation); only with a `root`. `None` takes the root folder's group when the folder
    /// has its set-group-ID bit, and shares nothing otherwise.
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
    sharing: Option<(Arc<Share>, Option<Periodic>)>,
    node: Node<ipc::Service>,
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
            let gid = match config.group {
                Some(gid) if !is_group_member(gid) => {
                    return Err(IpcError::Share {
                        gid,
                        reason: "this process's user is not a member of the group".into(),
                    });
                }
                Some(gid) => Some(gid),
                // A process outside the root's group has nothing to share: what it may reach is
                // up to the permissions (nothing).
                None => root_group(&abs).filter(|&gid| is_group_member(gid)),
            };
            if let Some(gid) = gid {
                share = Some(Arc::new(Share {
                    root: abs,
                    shm_prefix: prefix,
                    // SAFETY: geteuid has no preconditions and cannot fail.
                    uid: unsafe { libc::geteuid() },
                    gid,
                    monitor_suffix: iox.global.node.monitor_suffix.as_bytes().to_vec(),
                }));
            }
        }
        // Dead nodes are cleaned up explicitly below, so the count can be reported.
        iox.global.node.cleanup_dead_nodes_on_creation = false;
        let startup_cleanup = cleanup_dead_nodes_in(&iox)?;
        let node_name = NodeName::new(&config.node_name).map_err(|e| IpcError::InvalidName {
            name: config.node_name.clone(),
            reason: format!("{e:?}"),
        })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&iox)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| IpcError::Node {
                name: config.node_name.clone(),
                reason: format!("{e:?}"),
            })?;
        let sharing = match share {
            Some(share) => {
                // The first pass proves that the group can be given what this process owns.
                share.pass().map_err(|e| IpcError::Share {
                    gid: share.gid,
                    reason: e.to_string(),
                })?;
                // Then every SHARE_INTERVAL on a thread of its own (none if it cannot start).
                let passes = share.clone();
                let thread =
                    Periodic::start("iox-share", SHARE_INTERVAL, SHARE_INTERVAL, move || {
                        passes.pass().map(|_| ()).map_err(|e| {
                            format!(
                                "iceoryx2 resources not handed to group id {}: {e}",
                                passes.gid
                            )
                        })
                    })
                    .ok();
                Some((share, thread))
            }
            None => None,
        };
        Ok(Self {
            sharing,
            node,
            names,
            startup_cleanup,
        })
    }

    /// The group this instance is shared with, if any (see the module documentation).
    pub fn group(&self) -> Option<u32> {
        self.sharing.as_ref().map(|(s, _)| s.gid)
    }

    /// Hands every resource of this instance that this process owns and that is initialised to
    /// the group now (a no-op without a group). The sharing thread does this every
    /// [`SHARE_INTERVAL`]; ports do it when they are created.
    pub fn share(&self) -> Result<ShareReport, IpcError> {
        match &self.sharing {
            Some((share, _)) => share.pass().map_err(|e| IpcError::Share {
                gid: share.gid,
                reason: e.to_string(),
            }),
            None => Ok(ShareReport::default()),
        }
    }

    /// The service names of this system.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// The dead nodes cleaned up when this context was opened.
    pub fn startup_cleanup(&self) -> CleanupReport {
        self.startup_cleanup
    }

    /// A publisher of `T` on `service` (a name from [`Ipc::names`]).
    pub fn publisher<T: Message>(&self, service: &str) -> Result<Publisher<T>, IpcError> {
        let service_name: Arc<str> = service.into();
        let factory = self.pubsub::<T>(&service_name)?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_error(&service_name, "publisher", e))?;
        self.share()?;
        let notifier = self.notifier(service)?;
        Ok(Publisher {
            service: service_name,
            publisher,
            notifier,
            seq: 0,
        })
    }

    /// A subscriber of `T` on `service` (a name from [`Ipc::names`]).
    pub fn subscriber<T: Message>(&self, service: &str) -> Result<Subscriber<T>, IpcError> {
        let service_name: Arc<str> = service.into();
        let factory = self.pubsub::<T>(&service_name)?;
        let subscriber = factory
            .subscriber_builder()
            .buffer_size(SUBSCRIBER_BUFFER)
            .create()
            .map_err(|e| port_error(&service_name, "subscriber", e))?;
        self.share()?;
        let listener = self.listener(service)?;
        Ok(Subscriber {
            service: service_name,
            subscriber,
            listener,
            refused: 0,
            _marker: PhantomData,
        })
    }

    /// A notifier on the event service `service`.
    pub fn notifier(&self, service: &str) -> Result<Notifier, IpcError> {
        let service_name: Arc<str> = service.into();
        let factory = self.event(&service_name)?;
        let notifier = factory
            .notifier_builder()
            .create()
            .map_err(|e| port_error(&service_name, "notifier", e))?;
        self.share()?;
        Ok(Notifier {
            service: service_name,
            notifier,
        })
    }

    /// A listener on the event service `service`.
    pub fn listener(&self, service: &str) -> Result<Listener, IpcError> {
        let service_name: Arc<str> = service.into();
        let factory = self.event(&service_name)?;
        let listener = factory
            .listener_builder()
            .create()
            .map_err(|e| port_error(&service_name, "listener", e))?;
        if self.sharing.is_some() {
            self.share()?;
            // A notifier that tried this listener before it was handed over gave up on it and
            // retries only when the service's listeners change: add one and take it away.
            // (iceoryx2 0.10, port/notifier.rs: ListenerConnections::create ignores a listener it
            // may not open; update_connections repopulates only on a changed listener list.)
            drop(
                factory
                    .listener_builder()
                    .create()
                    .map_err(|e| port_error(&service_name, "listener", e))?,
            );
        }
        Ok(Listener {
            service: service_name,
            listener,
        })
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

    fn pubsub<T: Message>(
        &self,
        service: &Arc<str>,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
        IpcError,
    > {
        let name = service_name(service)?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(0)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| match e {
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError::IncompatibleTypes,
                ) => IpcError::IncompatibleLayout {
                    service: service.clone(),
                    // SAFETY: the type name is a static string set by the derive macro.
                    type_name: unsafe { <T as ZeroCopySend>::type_name() },
                },
                other => IpcError::Service {
                    service: service.clone(),
                    reason: format!("{other:?}"),
                },
            })
    }

    fn event(
        &self,
        service: &Arc<str>,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
        let name = service_name(service)?;
        self.node
            .service_builder(&name)
            .event()
            .event_id_max_value(EVENT_ID_MAX)
            .max_notifiers(MAX_NOTIFIERS)
            .max_listeners(MAX_LISTENERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| IpcError::Service {
                service: service.clone(),
                reason: format!("{e:?}"),
            })
    }
}

/// Typed publisher of one service. Stamps every sample with its sequence number and the
/// monotonic time, and wakes the service's listeners.
pub struct Publisher<T: Message> {
    service: Arc<str>,
    publisher: IoxPublisher<ipc::Service, T, ()>,
    notifier: Notifier,
    seq: u64,
}

impl<T: Message> Publisher<T> {
    /// Sends `msg` with `header.seq` set to this publisher's next sequence number (the first
    /// sample gets 1) and `header.stamp_ns` set to the current monotonic time. Returns the
    /// sequence number.
    /// Copies the message into a loaned shared-memory sample (one 48-byte heap allocation
    /// inside iceoryx2) and wakes the listeners.
    ///
    /// Refuses (and does not count) a message that fails [`Message::validate`].
    pub fn send(&mut self, msg: &T) -> Result<u64, IpcError> {
        let mut sample = *msg;
        let header = sample.header_mut();
        header.seq = self.seq + 1;
        header.stamp_ns = monotonic_ns();
        self.send_unstamped(&sample)?;
        self.seq += 1;
        Ok(self.seq)
    }

    /// Sends `msg` with its header as given (for replay and tests). Refuses a message that fails
    /// [`Message::validate`].
    pub fn send_unstamped(&mut self, msg: &T) -> Result<(), IpcError> {
        msg.validate().map_err(|source| IpcError::Invalid {
            service: self.service.clone(),
            source,
        })?;
        let transfer = |operation, e: &dyn core::fmt::Debug| IpcError::Transfer {
            service: self.service.clone(),
            operation,
            reason: format!("{e:?}"),
        };
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| transfer("loan", &e))?;
        sample
            .write_payload(*msg)
            .send()
            .map_err(|e| transfer("send", &e))?;
        self.notifier.notify()
    }

    /// The sequence number of the last sample sent (0 before the first).
    pub fn last_seq(&self) -> u64 {
        self.seq
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }
}

/// Typed subscriber of one service. Hands out validated copies.
pub struct Subscriber<T: Message> {
    service: Arc<str>,
    subscriber: IoxSubscriber<ipc::Service, T, ()>,
    listener: Listener,
    refused: u64,
    _marker: PhantomData<T>,
}

impl<T: Message> Subscriber<T> {
    /// The oldest buffered sample, if any. A sample that fails [`Message::validate`] is consumed,
    /// counted in [`Subscriber::refused`] and returned as [`IpcError::Invalid`].
    pub fn recv(&mut self) -> Result<Option<T>, IpcError> {
        let sample = self.subscriber.receive().map_err(|e| IpcError::Transfer {
            service: self.service.clone(),
            operation: "receive",
            reason: format!("{e:?}"),
        })?;
        let Some(sample) = sample else {
            return Ok(None);
        };
        let value = *sample.payload();
        drop(sample);
        match value.validate() {
            Ok(()) => Ok(Some(value)),
            Err(source) => {
                self.refused += 1;
                Err(IpcError::Invalid {
                    service: self.service.clone(),
                    source,
                })
            }
        }
    }

    /// Consumes every buffered sample and returns the newest valid one. Invalid samples are
    /// counted in [`Subscriber::refused`]; if the newest sample is invalid its error is returned.
    pub fn drain_latest(&mut self) -> Result<Option<T>, IpcError> {
        let mut latest = None;
        loop {
            match self.recv() {
                Ok(Some(v)) => latest = Some(v),
                Ok(None) => return Ok(latest),
                Err(IpcError::Invalid { service, source }) => {
                    if !self.subscriber.has_samples().unwrap_or(false) {
                        return Err(IpcError::Invalid { service, source });
                    }
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Returns the oldest buffered sample, or blocks up to `timeout` for one to arrive.
    /// `Ok(None)` means the timeout passed without a sample.
    pub fn wait(&mut self, timeout: Duration) -> Result<Option<T>, IpcError> {
        if let Some(v) = self.recv()? {
            return Ok(Some(v));
        }
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let now = std::time::Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            self.listener.wait(deadline - now)?;
            if let Some(v) = self.recv()? {
                return Ok(Some(v));
            }
        }
    }

    /// Samples refused by validation since this subscriber was created.
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }
}

/// Wakes the listeners of one event service.
pub struct Notifier {
    service: Arc<str>,
    notifier: IoxNotifier<ipc::Service>,
}

impl Notifier {
    /// Wakes every listener of the service.
    pub fn notify(&self) -> Result<(), IpcError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| IpcError::Transfer {
                service: self.service.clone(),
                operation: "notify",
                reason: format!("{e:?}"),
            })
    }
}

/// The shortest wait handed to iceoryx2 (see [`Listener::wait`]).
const MIN_WAIT: Duration = Duration::from_micros(1);

/// Blocks until an event service is notified.
pub struct Listener {
    service: Arc<str>,
    listener: IoxListener<ipc::Service>,
}

impl Listener {
    /// Blocks until a notification arrives or `timeout` passes, then consumes every pending
    /// notification. Returns whether a notification arrived.
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        let mut woke = false;
        // iceoryx2 hands the timeout to the socket in whole microseconds, and a zero there
        // means no timeout at all: a wait shorter than 1 us would block until the next
        // notification, however late. It waits at least 1 us instead.
        self.listener
            .timed_wait(|_| woke = true, timeout.max(MIN_WAIT))
            .map_err(|e| IpcError::Transfer {
                service: self.service.clone(),
                operation: "wait",
                reason: format!("{e:?}"),
            })?;
        Ok(woke)
    }
}

/// Lowers iceoryx2's own logging to errors, unless the `IOX2_LOG_LEVEL` environment variable
/// says otherwise. iceoryx2 reports recoverable conditions (such as running without a config
/// file) as warnings, which would only clutter a service's log. Affects the whole process.
pub fn quiet_ipc_logging() {
    set_log_level_from_env_or(LogLevel::Error);
}

fn service_name(service: &Arc<str>) -> Result<ServiceName, IpcError> {
    ServiceName::new(service).map_err(|e| IpcError::InvalidName {
        name: service.to_string(),
        reason: format!("{e:?}"),
    })
}

fn port_error(service: &Arc<str>, port: &'static str, e: impl core::fmt::Debug) -> IpcError {
    IpcError::Port {
        service: service.clone(),
        port,
        reason: format!("{e:?}"),
    }
}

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

/// How often the sharing thread hands new resources to the group: well inside iceoryx2's
/// creation timeout (1 s), for which a peer waits on a shared-memory object it may not open yet.
pub const SHARE_INTERVAL: Duration = Duration::from_millis(100);

/// What one sharing pass did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ShareReport {
    /// Resources of this process looked at (initialised or not).
    pub seen: u32,
    /// Resources whose group or mode was changed.
    pub changed: u32,
    /// Resources left for a later pass because iceoryx2 is still setting them up.
    pub pending: u32,
}

/// Where the shared-memory objects live (iceoryx2-pal-configuration's
/// `SHARED_MEMORY_DIRECTORY` on Linux).
const SHM_DIR: &str = "/dev/shm";
/// The suffix iceoryx2-bb-posix's process guard adds to a node monitor's owner lock file.
const OWNER_LOCK_SUFFIX: &[u8] = b"_owner_lock";
/// How deep the root's folders go (root/nodes/<node id>/<file>), with room to spare.
const MAX_DEPTH: u32 = 6;

/// One process's view of what it hands to the group.
#[derive(Debug)]
struct Share {
    root: PathBuf,
    shm_prefix: String,
    uid: u32,
    gid: u32,
    monitor_suffix: Vec<u8>,
}

/// The kinds of resource a pass meets, and whether iceoryx2 has finished one.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// A shared-memory object: initialised once the owner may read it.
    Shm,
    /// A folder under the root.
    Folder,
    /// A file under the root: a node monitor's lock or state file (final at owner read-write,
    /// being set up at owner write only), or a service or node description (final at owner
    /// read only, being written at owner read-write).
    File { monitor: bool },
    /// A unix datagram socket under the root.
    Socket,
}

/// The mode `mode` should have for the group, or `None` while iceoryx2 is still setting the
/// resource up. The group gets the owner's read and write (and search on folders); other users
/// get nothing; the owner's bits and the special bits stay.
fn shared_mode(kind: Kind, mode: u32) -> Option<u32> {
    let owner = (mode >> 6) & 0o7;
    let ready = match kind {
        Kind::Shm | Kind::Socket => owner & 0o4 != 0,
        Kind::Folder => true,
        Kind::File { monitor: true } => owner & 0o4 != 0,
        Kind::File { monitor: false } => owner & 0o4 != 0 && mode & 0o777 != 0o600,
    };
    if !ready {
        return None;
    }
    let group = if kind == Kind::Folder {
        owner
    } else {
        owner & 0o6
    };
    Some((mode & 0o7700) | (group << 3))
}

/// Whether this process's user may hand files to group `gid` (`chown(-1, gid)`): root, or a
/// member of the group.
pub fn is_group_member(gid: u32) -> bool {
    // SAFETY: geteuid and getegid have no preconditions.
    if unsafe { libc::geteuid() } == 0 || unsafe { libc::getegid() } == gid {
        return true;
    }
    // SAFETY: with a zero size getgroups only returns the number of groups.
    let n = unsafe { libc::getgroups(0, core::ptr::null_mut()) };
    if n <= 0 {
        return false;
    }
    let mut groups = vec![0 as libc::gid_t; n as usize];
    // SAFETY: `groups` has room for `n` entries.
    let n = unsafe { libc::getgroups(n, groups.as_mut_ptr()) };
    n > 0 && groups[..n as usize].contains(&gid)
}

/// The root's group when its set-group-ID bit says the instance is shared with it.
fn root_group(root: &std::path::Path) -> Option<u32> {
    use std::os::unix::fs::MetadataExt;
    let meta = std::fs::metadata(root).ok()?;
    (meta.mode() & libc::S_ISGID != 0).then(|| meta.gid())
}

/// An open folder, closed on drop.
struct Dir(libc::c_int);

impl Drop for Dir {
    fn drop(&mut self) {
        // SAFETY: the descriptor was opened by `Dir::open_at` and is closed once.
        unsafe { libc::close(self.0) };
    }
}

impl Dir {
    /// Opens folder `name` in `at` (a folder descriptor or `AT_FDCWD`) without following a
    /// symbolic link.
    fn open_at(at: libc::c_int, name: &std::ffi::CStr) -> std::io::Result<Dir> {
        // SAFETY: `name` is a valid C string; the flags open a folder for reading only.
        let fd = unsafe {
            libc::openat(
                at,
                name.as_ptr(),
                libc::O_RDONLY | libc::O_DIRECTORY | libc::O_NOFOLLOW | libc::O_CLOEXEC,
            )
        };
        if fd < 0 {
            Err(std::io::Error::last_os_error())
        } else {
            Ok(Dir(fd))
        }
    }

    /// The names in this folder, without `.` and `..`.
    fn names(&self) -> std::io::Result<Vec<std::ffi::CString>> {
        // SAFETY: dup of an open descriptor; fdopendir takes the copy over and closedir closes
        // it; readdir's entries are read before the next call.
        unsafe {
            let fd = libc::dup(self.0);
            if fd < 0 {
                return Err(std::io::Error::last_os_error());
            }
            let dir = libc::fdopendir(fd);
            if dir.is_null() {
                let e = std::io::Error::last_os_error();
                libc::close(fd);
                return Err(e);
            }
            libc::rewinddir(dir);
            let mut names = Vec::new();
            loop {
                let entry = libc::readdir(dir);
                if entry.is_null() {
                    break;
                }
                let name = std::ffi::CStr::from_ptr((*entry).d_name.as_ptr());
                if name.to_bytes() != b"." && name.to_bytes() != b".." {
                    names.push(name.to_owned());
                }
            }
            libc::closedir(dir);
            Ok(names)
        }
    }

    /// The status of `name` in this folder, without following a symbolic link.
    fn stat(&self, name: &std::ffi::CStr) -> std::io::Result<libc::stat> {
        // SAFETY: a zeroed stat is valid storage for fstatat to fill.
        let mut st: libc::stat = unsafe { core::mem::zeroed() };
        // SAFETY: `name` is a valid C string and `st` valid storage.
        let r = unsafe { libc::fstatat(self.0, name.as_ptr(), &mut st, libc::AT_SYMLINK_NOFOLLOW) };
        if r < 0 {
            Err(std::io::Error::last_os_error())
        } else {
            Ok(st)
        }
    }
}

impl Share {
    /// One pass over /dev/shm and the root. Resources that vanish meanwhile are skipped.
    fn pass(&self) -> std::io::Result<ShareReport> {
        let mut report = ShareReport::default();
        let shm = std::ffi::CString::new(SHM_DIR).expect("no NUL");
        let shm = Dir::open_at(libc::AT_FDCWD, &shm)?;
        for name in shm.names()? {
            if name.to_bytes().starts_with(self.shm_prefix.as_bytes()) {
                self.entry(&shm, &name, Some(Kind::Shm), &mut report, 0)?;
            }
        }
        let root = std::ffi::CString::new(self.root.as_os_str().as_bytes())
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        let root = Dir::open_at(libc::AT_FDCWD, &root)?;
        self.folder(&root, &mut report, 0)?;
        Ok(report)
    }

    /// Everything in `dir` (a folder under the root), recursively.
    fn folder(&self, dir: &Dir, report: &mut ShareReport, depth: u32) -> std::io::Result<()> {
        if depth > MAX_DEPTH {
            return Ok(());
        }
        for name in dir.names()? {
            self.entry(dir, &name, None, report, depth)?;
        }
        Ok(())
    }

    /// Hands `name` in `dir` to the group if this process owns it and iceoryx2 has set it up.
    /// `kind` is known for /dev/shm; under the root it follows from the file type.
    fn entry(
        &self,
        dir: &Dir,
        name: &std::ffi::CStr,
        kind: Option<Kind>,
        report: &mut ShareReport,
        depth: u32,
    ) -> std::io::Result<()> {
        let gone = |e: &std::io::Error| e.raw_os_error() == Some(libc::ENOENT);
        let st = match dir.stat(name) {
            Ok(st) => st,
            Err(e) if gone(&e) => return Ok(()),
            Err(e) => return Err(e),
        };
        let format = st.st_mode & libc::S_IFMT;
        if st.st_uid != self.uid {
            // Another process's folder may hold this process's files (a node's folder in the
            // daemon's `nodes`): look inside, change nothing.
            if kind.is_none() && format == libc::S_IFDIR {
                match Dir::open_at(dir.0, name) {
                    Ok(sub) => self.folder(&sub, report, depth + 1)?,
                    Err(e) if gone(&e) || e.raw_os_error() == Some(libc::EACCES) => {}
                    Err(e) => return Err(e),
                }
            }
            return Ok(());
        }
        let kind = match (kind, format) {
            (Some(Kind::Shm), libc::S_IFREG) => Kind::Shm,
            (Some(_), _) => return Ok(()),
            (None, libc::S_IFDIR) => Kind::Folder,
            (None, libc::S_IFSOCK) => Kind::Socket,
            (None, libc::S_IFREG) => {
                let n = name.to_bytes();
                Kind::File {
                    monitor: n.ends_with(&self.monitor_suffix) || n.ends_with(OWNER_LOCK_SUFFIX),
                }
            }
            // Symbolic links and anything else iceoryx2 does not make.
            (None, _) => return Ok(()),
        };
        report.seen += 1;
        let mode = st.st_mode & 0o7777;
        let Some(want) = shared_mode(kind, mode) else {
            report.pending += 1;
            return Ok(());
        };
        if kind == Kind::Folder {
            // Through a descriptor of the folder itself: nothing can be swapped in between.
            let sub = match Dir::open_at(dir.0, name) {
                Ok(d) => d,
                Err(e) if gone(&e) => return Ok(()),
                Err(e) => return Err(e),
            };
            let mut changed = false;
            // The group first, then its bits: the old group never gets them.
            if st.st_gid != self.gid {
                // SAFETY: `sub` is an open folder descriptor.
                if unsafe { libc::fchown(sub.0, u32::MAX, self.gid) } < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                changed = true;
            }
            if mode != want {
                // SAFETY: `sub` is an open folder descriptor.
                if unsafe { libc::fchmod(sub.0, want) } < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                changed = true;
            }
            report.changed += u32::from(changed);
            return self.folder(&sub, report, depth + 1);
        }
        // Files, sockets and shared memory by name, never opened: closing a descriptor of a
        // node's monitor file would drop the lock that tells peers this process is alive.
        let mut changed = false;
        if st.st_gid != self.gid {
            // SAFETY: `name` is a valid C string; the call does not follow a symbolic link.
            let r = unsafe {
                libc::fchownat(
                    dir.0,
                    name.as_ptr(),
                    u32::MAX,
                    self.gid,
                    libc::AT_SYMLINK_NOFOLLOW,
                )
            };
            if r < 0 {
                let e = std::io::Error::last_os_error();
                return if gone(&e) { Ok(()) } else { Err(e) };
            }
            changed = true;
        }
        if mode != want {
            // SAFETY: as above (glibc does this through an O_PATH descriptor, which holds no
            // lock and so cannot drop one).
            let r =
                unsafe { libc::fchmodat(dir.0, name.as_ptr(), want, libc::AT_SYMLINK_NOFOLLOW) };
            if r < 0 {
                let e = std::io::Error::last_os_error();
                return if gone(&e) { Ok(()) } else { Err(e) };
            }
            changed = true;
        }
        report.changed += u32::from(changed);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_group_gets_what_the_owner_has_once_iceoryx2_is_done() {
        // Shared memory: 0200 while being set up, 0600 after; the node counter 0666.
        assert_eq!(shared_mode(Kind::Shm, 0o200), None);
        assert_eq!(shared_mode(Kind::Shm, 0o600), Some(0o660));
        assert_eq!(shared_mode(Kind::Shm, 0o666), Some(0o660));
        // Descriptions: 0600 while being written, 0400 after.
        let desc = Kind::File { monitor: false };
        assert_eq!(shared_mode(desc, 0o600), None);
        assert_eq!(shared_mode(desc, 0o400), Some(0o440));
        // Monitor files: 0200 while being set up, 0600 after.
        let mon = Kind::File { monitor: true };
        assert_eq!(shared_mode(mon, 0o200), None);
        assert_eq!(shared_mode(mon, 0o600), Some(0o660));
        // Sockets and folders; special bits stay, others lose everything.
        assert_eq!(shared_mode(Kind::Socket, 0o600), Some(0o660));
        assert_eq!(shared_mode(Kind::Folder, 0o750), Some(0o770));
        assert_eq!(shared_mode(Kind::Folder, 0o2755), Some(0o2770));
        assert_eq!(shared_mode(Kind::Folder, 0o777), Some(0o770));
    }
}
