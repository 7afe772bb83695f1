//! The errors of the IPC layer, shared by its ports, its instances and the sharing with a group.

use std::path::PathBuf;
use std::sync::Arc;

use crate::MsgError;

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
    /// A sample was refused by [`Message::validate`](crate::Message::validate).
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
