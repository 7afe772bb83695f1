//! The shared-memory contract of the holder control stack.
//!
//! This crate is the only place that knows the layout of the samples exchanged between the
//! processes of the system (the robot or simulator, the sensor driver, the daemon and the
//! operator tools). It provides:
//!
//! - the message types ([`WrenchSample`], [`JointState`], [`JointCommand`],
//!   [`ControllerStatus`], [`OperatorRequest`], [`OperatorReply`], [`SimTruth`]): `#[repr(C)]`,
//!   `Copy`, plain fixed-size arrays, each starting with a common [`Header`];
//! - the layout version [`LAYOUT_VERSION`], embedded both in every header and in every iceoryx2
//!   type name, so that two processes built from different layouts cannot exchange samples;
//! - the service names under a configurable prefix ([`ServiceNames`]);
//! - a thin IPC layer over iceoryx2 ([`Ipc`], [`Publisher`], [`Subscriber`], [`Notifier`],
//!   [`Listener`]) that validates every received sample before handing out a copy.
//!
//! # Guarantees
//!
//! - Every message has an explicit layout without implicit padding; its size is pinned by tests.
//! - [`Message::validate`] refuses a wrong layout version, a wrong message kind, a joint count
//!   above [`MAX_JOINTS`], unknown enum codes and malformed text; it never panics.
//! - Enumerations travel as `u32` codes; code 0 is never valid, so a zeroed sample is refused.
//! - Receiving copies a fixed-size value and allocates nothing once the ports exist. Sending
//!   costs one small heap allocation inside iceoryx2 0.10 (the loan's 48-byte shared state,
//!   freed when the sample is sent); `tests/alloc.rs` pins both figures.
//! - Finiteness of the numbers is *not* checked here: a non-finite value is a sensor or robot
//!   fault that the consumer must see and react to, not a transport error.

mod error;
mod header;
mod ipc;
mod joint;
mod names;
mod operator;
mod peers;
mod periodic;
mod sim;
mod status;
mod wrench;

pub use error::MsgError;
pub use header::{Header, LAYOUT_VERSION, MAX_JOINTS, Message, MessageKind, monotonic_ns};
pub use ipc::{
    CleanupReport, InstanceCleanup, Ipc, IpcConfig, IpcError, Listener, Notifier, PeerState,
    Publisher, SHARE_INTERVAL, SUBSCRIBER_BUFFER, ShareReport, Subscriber, instance_prefix,
    is_group_member, quiet_ipc_logging, remove_instance_objects,
};
pub use joint::{JointCommand, JointCommandMode, JointState, joint_state_flags};
pub use names::ServiceNames;
pub use operator::{
    IdentifyStep, OPERATOR_MESSAGE_LEN, OperatorAction, OperatorReply, OperatorRequest, PivotStep,
    UnknownAction,
};
pub use peers::PeerWatch;
pub use sim::SimTruth;
pub use status::{
    ControlLevel, ControllerState, ControllerStatus, LatencySummary, REFUSAL_TEXT_LEN, status_flags,
};
pub use wrench::{WrenchSample, wrench_flags};

/// The iceoryx2 derive macro and trait, re-exported so that test and tool crates that define
/// their own message-shaped types do not need a direct iceoryx2 dependency.
pub use iceoryx2::prelude::ZeroCopySend;
