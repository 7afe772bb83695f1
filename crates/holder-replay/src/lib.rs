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
//!   the main signals as CSV ([`signals`]) and draws them ([`plot`]).
//! - [`play()`]: publishes the logged joint states and wrench samples onto the iceoryx2 services
//!   at recorded pace, so a running holderd (or any consumer) sees recorded data.
//! - [`cli`]: the `holder replay` and `holder play` command lines (clap `Args` and runners that
//!   map results to exit codes).
//! - [`synthetic`]: a session driven through the real controller with an ideal position-servo
//!   robot and a modelled load cell, logged exactly as the daemon logs it (tests, benches).
//!
//! Architecture invariant: this crate reads logs only through holder-log and runs the
//! controller only through holderd's public, pure `Controller::step`; it knows neither MCAP nor
//! the shared-memory layout. A damaged log is reported, never a panic.

pub mod cli;
mod error;
pub mod euler;
mod play;
pub mod plot;
mod replay;
mod report;
pub mod signals;
mod source;
pub mod synthetic;

pub use error::ReplayError;
pub use play::{PlayOptions, PlayReport, play, play_until};
pub use replay::{ReplayOptions, replay};
pub use report::{
    FieldDiff, Gap, Mismatch, Percentiles, RecoveryInfo, ReplayReport, Summary, TimingSummary,
    TransitionEvent, WhatIfReport,
};
pub use source::{LoadedLog, START_SNAPSHOT, StartPoint, load_log};
