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
//!
//! # Where things are
//!
//! - `instance`: opening an instance ([`Ipc::open`], [`IpcConfig`]), isolated instances and the
//!   removal of their `/dev/shm` objects once they end ([`InstanceCleanup`]), the clean-up of
//!   dead nodes and the listing of nodes ([`Ipc::peer_state`]);
//! - `ports`: the typed ports ([`Publisher`], [`Subscriber`], [`Notifier`], [`Listener`]) and
//!   the quality of service every port is opened with;
//! - `sharing`: handing the resources this process owns to the instance's group
//!   ([`Ipc::share`]), and the thread that does it every [`SHARE_INTERVAL`];
//! - `error`: [`IpcError`], shared by the three.

mod error;
mod instance;
mod ports;
mod sharing;

pub use error::IpcError;
pub(crate) use instance::cleanup_dead_nodes_in;
pub use instance::{
    CleanupReport, InstanceCleanup, Ipc, IpcConfig, PeerState, instance_prefix, quiet_ipc_logging,
    remove_instance_objects,
};
pub use ports::{Listener, Notifier, Publisher, SUBSCRIBER_BUFFER, Subscriber};
pub use sharing::{SHARE_INTERVAL, ShareReport, is_group_member};
