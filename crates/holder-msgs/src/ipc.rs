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

use core::marker::PhantomData;
use core::time::Duration;
use std::os::unix::ffi::OsStrExt;
use std::path::PathBuf;
use std::sync::Arc;

use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::port::listener::Listener as IoxListener;
use iceoryx2::port::notifier::Notifier as IoxNotifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

use crate::{Message, MsgError, ServiceNames, monotonic_ns};

/// The number of samples each subscriber buffers before the oldest is overwritten.
pub const SUBSCRIBER_BUFFER: usize = 4;
const MAX_PUBLISHERS: usize = 4;
const MAX_SUBSCRIBERS: usize = 8;
const MAX_NODES: usize = 16;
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
}

impl IpcConfig {
    /// The system-wide instance with `prefix`, as node `node_name`.
    pub fn new(prefix: &str, node_name: &str) -> Self {
        Self {
            prefix: prefix.to_owned(),
            root: None,
            node_name: node_name.to_owned(),
        }
    }

    /// An isolated instance under `root` (see [`IpcConfig::root`]).
    pub fn isolated(root: impl Into<PathBuf>, prefix: &str, node_name: &str) -> Self {
        Self {
            prefix: prefix.to_owned(),
            root: Some(root.into()),
            node_name: node_name.to_owned(),
        }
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
        if let Some(root) = &config.root {
            isolate(&mut iox, root)?;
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
        Ok(Self {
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

    /// A publisher of `T` on `service` (a name from [`Ipc::names`]).
    pub fn publisher<T: Message>(&self, service: &str) -> Result<Publisher<T>, IpcError> {
        let service_name: Arc<str> = service.into();
        let factory = self.pubsub::<T>(&service_name)?;
        let publisher = factory
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| port_error(&service_name, "publisher", e))?;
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
        Ok(Listener {
            service: service_name,
            listener,
        })
    }

    /// Whether a process with node name `node_name` is alive, dead or absent in this instance.
    ///
    /// Lists the nodes (allocates); meant for a supervision rate, not for every control cycle.
    pub fn peer_state(&self, node_name: &str) -> Result<PeerState, IpcError> {
        let mut alive = false;
        let mut dead = false;
        Node::<ipc::Service>::list(self.node.config(), |state| {
            match &state {
                NodeState::Alive(view) if view_named(view, node_name) => alive = true,
                NodeState::Dead(view) if view_named(view, node_name) => dead = true,
                _ => {}
            }
            CallbackProgression::Continue
        })
        .map_err(|e| IpcError::NodeList {
            reason: format!("{e:?}"),
        })?;
        Ok(if alive {
            PeerState::Alive
        } else if dead {
            PeerState::Dead
        } else {
            PeerState::Absent
        })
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
        self.listener
            .timed_wait(|_| woke = true, timeout)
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

fn view_named(view: &impl NodeView, name: &str) -> bool {
    view.details()
        .as_ref()
        .is_some_and(|d| d.name().as_str() == name)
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

fn cleanup_dead_nodes_in(config: &Config) -> Result<CleanupReport, IpcError> {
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

/// Points `config` at an isolated instance under `root`.
fn isolate(config: &mut Config, root: &std::path::Path) -> Result<(), IpcError> {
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
    let prefix = format!("hx{:016x}_", fnv1a(abs.as_os_str().as_bytes()));
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| refuse(format!("{e:?}")))?;
    Ok(())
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
