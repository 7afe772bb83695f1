//! # holder-replay
//!
//! Replay of holder MCAP logs through the controller, and playback of their samples onto the
//! IPC services.
//!
//! - [`replay()`]: reads the configuration, the robot model and the start state from the log
//!   itself, feeds every logged controller input in recorded order through the same controller
//!   (`holderd::controller`, rcm-core's laws) and compares every output with the logged joint
//!   command, bit for bit. With `--set key=value` overrides it also runs the changed controller
//!   on the same inputs (open-loop what-if) and summarises how its commands differ. It exports
//!   the main signals as CSV ([`signals`]); [`replay_with_signals`] hands them to a caller
//!   that draws them (holder-lab's plot, for `holder replay --plot`).
//! - [`play()`]: publishes the logged joint states and wrench samples onto the iceoryx2 services
//!   at recorded pace, so a running holderd (or any consumer) sees recorded data.
//! - [`cli`]: the command lines of the open-loop replay and of `holder play` (clap `Args` and
//!   runners that map results to exit codes); the `holder` command's `replay` adds its plot
//!   and `--resim` to them.
//! - [`synthetic`]: a session driven through the real controller with an ideal position-servo
//!   robot and a modelled load cell, logged exactly as the daemon logs it (tests, benches).
//!
//! Architecture invariant: this crate reads logs only through holder-log and runs the
//! controller only through holderd's public, pure `Controller::step`; it knows neither MCAP nor
//! the shared-memory layout; it draws nothing. A damaged log is reported, never a panic.

pub mod cli;
mod error;
pub mod euler;
mod play;
mod replay;
mod report;
pub mod signals;
mod source;
pub mod synthetic;

pub use error::ReplayError;
pub use play::{PlayOptions, PlayReport, play, play_until};
pub use replay::{ReplayOptions, replay, replay_with_signals};
pub use report::{
    FieldDiff, Gap, Mismatch, Percentiles, RecoveryInfo, ReplayReport, Summary, TimingSummary,
    TransitionEvent, WhatIfReport,
};
pub use source::{LoadedLog, START_SNAPSHOT, StartPoint, load_log};
