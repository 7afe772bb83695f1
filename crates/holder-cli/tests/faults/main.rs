//! The fault-injection suite: every fault of docs/faults.md injected into the real processes,
//! one test per fault, each asserting the reaction, the detection time and the tool's
//! displacement. One test binary, one system at a time (`common::serial`).

mod common;
mod process;
mod robot;
mod sensor;
