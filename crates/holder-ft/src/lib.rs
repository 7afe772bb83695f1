//! The ATI Net F/T load cell over RDT (UDP): the protocol codec, a device-side server and the
//! sensor driver that publishes wrench samples over iceoryx2.
//!
//! - [`rdt`]: the Raw Data Transfer protocol, pure and I/O free: 8-byte requests and 36-byte
//!   records, big-endian, and the counts-to-SI calibration.
//! - [`server`]: the device side of the protocol on a non-blocking UDP socket, used by the
//!   simulator so that every test exercises the same client code as a real sensor.
//! - [`driver`]: the client: requests streaming, accepts records only from the configured
//!   sensor address and port, checks sequence numbers and status, converts to SI and publishes
//!   [`holder_msgs::WrenchSample`]s. It never blocks longer than its receive timeout and
//!   re-requests streaming when the sensor falls silent.
//!
//! The wrench keeps ATI's convention (the force and moment applied to the sensor's tool side, in
//! the sensor frame); tare and gravity compensation belong to the daemon, which knows the pose.

pub mod cli;
pub mod driver;
pub mod rdt;
pub mod server;

pub use driver::{DriverConfig, DriverError, DriverStats, FtDriver, PollOutcome, SequenceTracker};
pub use rdt::{Calibration, RdtCommand, RdtError, RdtRecord, RdtRequest};
pub use server::{RdtServer, ServerEvent};
