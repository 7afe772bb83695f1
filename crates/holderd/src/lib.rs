//! # holderd
//!
//! The service that runs on the robot's control PC: it holds the endoscope through the trocar
//! and lets the surgeon move it by touch, logging everything to MCAP.
//!
//! - [`config`]: the TOML configuration, validated at start with errors that name the field and
//!   line.
//! - [`daemon`]: the loop: IPC, pairing, timing, logging, signals.
//! - [`lock`]: one controller per iceoryx2 instance and per log, by exclusive file locks.
//! - [`records`]: the controller's inputs and outputs as log records, both ways.
//! - [`rt`]: real-time settings.
//! - [`service`]: systemd's readiness notification and watchdog, fed while the loop runs.
//! - [`still`]: the still-arm test on filtered joint speeds and the tare's averaged bias.
//! - [`controller`]: the procedure's state machine around rcm-core's laws, with every guard: a
//!   pure, deterministic step (replay feeds it the logged inputs).
//!
//! Architecture invariant: the controller knows nothing of IPC, files or clocks; the loop
//! (`daemon`) is the only place that touches them.

pub mod access;
pub mod cli;
pub mod config;
pub mod controller;
pub mod daemon;
pub mod lock;
pub mod records;
pub mod rt;
pub mod service;
pub mod still;
