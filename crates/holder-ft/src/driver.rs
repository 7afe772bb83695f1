//! The sensor driver: an RDT client that publishes [`WrenchSample`]s.
//!
//! One [`FtDriver::poll_once`] call waits at most [`DriverConfig::recv_timeout`] for one
//! datagram and handles it:
//!
//! - a datagram from any address other than the configured sensor address *and* port is
//!   counted and ignored (logged on the first occurrence and every 1000th);
//! - a datagram that is not a 36-byte record is counted and ignored;
//! - the record's `rdt_sequence` is checked by a [`SequenceTracker`]: a gap sets
//!   [`wrench_flags::GAP`] and adds to the lost count; a duplicate or an older (reordered)
//!   record is dropped and counted, and the next published sample carries
//!   [`wrench_flags::DUPLICATE_DROPPED`] or [`wrench_flags::REORDERED_DROPPED`]; records that
//!   arrive late are not subtracted from the lost count;
//! - a non-zero status word sets [`wrench_flags::BAD_STATUS`]; a count whose magnitude reaches
//!   the configured saturation limit sets [`wrench_flags::SATURATED`];
//! - the counts are converted to SI and published with the monotonic publication time.
//!
//! When no record has been published for [`DriverConfig::silence_timeout`], the driver reports
//! the silence on stderr, re-sends the start request, and repeats it every
//! [`DriverConfig::restart_interval`] until records flow again. A Net F/T restarts its
//! sequence numbers on each start request, so the sequence check restarts too, and the first
//! sample afterwards carries [`wrench_flags::STALE_RESTART`]. A frozen sensor (the same
//! sequence number again and again) publishes nothing and is handled as silent.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use holder_msgs::{Ipc, IpcConfig, IpcError, Publisher, WrenchSample, wrench_flags};

use crate::rdt::{Calibration, RdtRecord, RdtRequest};

/// The Mini45 force ranges (Fx, Fy, Fz), N: the default saturation limits.
pub const MINI45_FORCE_RANGE_N: [f64; 3] = [290.0, 290.0, 580.0];
/// The Mini45 torque ranges (Tx, Ty, Tz), N m: the default saturation limits.
pub const MINI45_TORQUE_RANGE_NM: [f64; 3] = [10.0, 10.0, 10.0];

/// Backward jumps of the sequence number larger than this are a sensor restart, not reordering.
const REORDER_WINDOW: u32 = 1000;
/// This many older records in a row are a sensor restart, not reordering.
const OLDER_IN_A_ROW_IS_RESTART: u32 = 8;

/// Errors of the driver.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DriverError {
    /// The configuration is not usable.
    #[error("invalid driver configuration: {0}")]
    Config(&'static str),
    /// The UDP socket could not be bound.
    #[error("cannot bind UDP socket to {addr}: {source}")]
    Bind {
        /// The requested address.
        addr: SocketAddr,
        /// The operating-system error.
        source: io::Error,
    },
    /// A socket operation failed.
    #[error("UDP socket error: {0}")]
    Io(#[from] io::Error),
    /// Publishing failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// How to run the driver.
#[derive(Debug, Clone)]
pub struct DriverConfig {
    /// The sensor's address and port; datagrams from anywhere else are refused.
    pub sensor_addr: SocketAddr,
    /// The local address to bind (port 0 picks a free port).
    pub bind_addr: SocketAddr,
    /// The sensor's counts-per-unit factors.
    pub calibration: Calibration,
    /// No published record for this long means the sensor is silent, s.
    pub silence_timeout: Duration,
    /// While silent, the start request is re-sent this often, s.
    pub restart_interval: Duration,
    /// The longest one [`FtDriver::poll_once`] waits for a datagram, s (must be > 0).
    pub recv_timeout: Duration,
    /// Per-axis saturation limits (Fx Fy Fz Tx Ty Tz), counts: a magnitude at or above the
    /// limit sets [`wrench_flags::SATURATED`].
    pub saturation_counts: [u32; 6],
    /// Where to publish.
    pub ipc: IpcConfig,
}

impl DriverConfig {
    /// A configuration with the defaults: bind 127.0.0.1:0, 50 ms silence timeout, 100 ms
    /// restart interval, 5 ms receive timeout, Mini45 saturation ranges.
    pub fn new(sensor_addr: SocketAddr, calibration: Calibration, ipc: IpcConfig) -> Self {
        Self {
            sensor_addr,
            bind_addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            calibration,
            silence_timeout: Duration::from_millis(50),
            restart_interval: Duration::from_millis(100),
            recv_timeout: Duration::from_millis(5),
            saturation_counts: saturation_from_ranges(
                &calibration,
                MINI45_FORCE_RANGE_N,
                MINI45_TORQUE_RANGE_NM,
            ),
            ipc,
        }
    }
}

/// Saturation limits in counts from force ranges (N) and torque ranges (N m).
pub fn saturation_from_ranges(
    calibration: &Calibration,
    force_range: [f64; 3],
    torque_range: [f64; 3],
) -> [u32; 6] {
    let counts = calibration.to_counts(force_range, torque_range);
    counts.map(i32::unsigned_abs)
}

/// What the sequence number of a record says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// The first record since the tracker (re)started.
    First,
    /// The next record in order.
    Next,
    /// Records were skipped.
    Gap {
        /// How many.
        lost: u32,
    },
    /// The same sequence number as the last accepted record.
    Duplicate,
    /// Older than the last accepted record (reordered); not accepted.
    Older,
    /// The sensor restarted its numbering; accepted as a new baseline.
    Restart,
}

/// Tracks RDT sequence numbers (with wrap-around at 2^32).
#[derive(Debug, Clone, Default)]
pub struct SequenceTracker {
    last: Option<u32>,
    older_in_a_row: u32,
}

impl SequenceTracker {
    /// Classifies `seq` and, if it is accepted, makes it the new reference.
    pub fn classify(&mut self, seq: u32) -> SeqVerdict {
        let Some(last) = self.last else {
            self.last = Some(seq);
            return SeqVerdict::First;
        };
        let ahead = seq.wrapping_sub(last);
        if ahead == 0 {
            return SeqVerdict::Duplicate;
        }
        if ahead < 1 << 31 {
            self.last = Some(seq);
            self.older_in_a_row = 0;
            return if ahead == 1 {
                SeqVerdict::Next
            } else {
                SeqVerdict::Gap { lost: ahead - 1 }
            };
        }
        let behind = last.wrapping_sub(seq);
        self.older_in_a_row += 1;
        if behind > REORDER_WINDOW || self.older_in_a_row >= OLDER_IN_A_ROW_IS_RESTART {
            self.last = Some(seq);
            self.older_in_a_row = 0;
            return SeqVerdict::Restart;
        }
        SeqVerdict::Older
    }

    /// Forgets the reference (the next record is [`SeqVerdict::First`]).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
}

/// Counters since the driver started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DriverStats {
    /// Valid records received from the sensor (including dropped ones).
    pub received: u64,
    /// Wrench samples published.
    pub published: u64,
    /// Records lost in sequence gaps.
    pub lost: u64,
    /// Duplicated records dropped.
    pub duplicates: u64,
    /// Older (reordered) records dropped.
    pub reordered: u64,
    /// Datagrams from another address or port, ignored.
    pub foreign: u64,
    /// Datagrams from the sensor that are not records, ignored.
    pub malformed: u64,
    /// Times the sensor's numbering restarted without a request.
    pub restarts: u64,
    /// Times the sensor fell silent.
    pub silences: u64,
    /// Start requests sent (the first one included).
    pub start_requests: u64,
}

/// Why a record from the sensor was not published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DropReason {
    /// Same sequence number as the last accepted record.
    Duplicate,
    /// Older than the last accepted record.
    Older,
}

/// What one [`FtDriver::poll_once`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PollOutcome {
    /// A record was published as this sample.
    Published(WrenchSample),
    /// A record was dropped.
    Dropped {
        /// Its sequence number.
        rdt_sequence: u32,
        /// Why.
        reason: DropReason,
    },
    /// A datagram from another address or port was ignored.
    Foreign {
        /// Its source.
        from: SocketAddr,
    },
    /// A datagram from the sensor that is not a record was ignored.
    Malformed {
        /// Its length, bytes.
        len: usize,
    },
    /// Nothing arrived within the receive timeout.
    Idle,
    /// The sensor is silent.
    Silent {
        /// Time since the last published record, s.
        since: Duration,
        /// Whether a start request was sent by this call.
        requested: bool,
    },
}

/// The RDT client and wrench publisher.
pub struct FtDriver {
    config: DriverConfig,
    socket: UdpSocket,
    publisher: Publisher<WrenchSample>,
    _ipc: Ipc,
    tracker: SequenceTracker,
    stats: DriverStats,
    pending_flags: u32,
    last_published: Instant,
    last_request: Instant,
    silent: bool,
    streaming_requested: bool,
}

impl FtDriver {
    /// Binds the socket, opens the wrench publisher and requests streaming (sample count 0).
    pub fn new(config: DriverConfig) -> Result<Self, DriverError> {
        if config.recv_timeout.is_zero() {
            return Err(DriverError::Config("recv_timeout must be > 0"));
        }
        if config.silence_timeout.is_zero() {
            return Err(DriverError::Config("silence_timeout must be > 0"));
        }
        if config.restart_interval.is_zero() {
            return Err(DriverError::Config("restart_interval must be > 0"));
        }
        let socket = UdpSocket::bind(config.bind_addr).map_err(|source| DriverError::Bind {
            addr: config.bind_addr,
            source,
        })?;
        socket.set_read_timeout(Some(config.recv_timeout))?;
        let ipc = Ipc::open(config.ipc.clone())?;
        let publisher = ipc.publisher::<WrenchSample>(&ipc.names().wrench())?;
        let now = Instant::now();
        let mut driver = Self {
            config,
            socket,
            publisher,
            _ipc: ipc,
            tracker: SequenceTracker::default(),
            stats: DriverStats::default(),
            pending_flags: 0,
            last_published: now,
            last_request: now,
            silent: false,
            streaming_requested: false,
        };
        driver.request_streaming()?;
        Ok(driver)
    }

    /// The local address of the socket.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The wrench service name.
    pub fn service(&self) -> &str {
        self.publisher.service()
    }

    /// Counters since start.
    pub fn stats(&self) -> DriverStats {
        self.stats
    }

    /// Whether the sensor is currently considered silent.
    pub fn is_silent(&self) -> bool {
        self.silent
    }

    /// Waits at most the receive timeout for one datagram and handles it (see the module docs).
    pub fn poll_once(&mut self) -> Result<PollOutcome, DriverError> {
        let mut buf = [0u8; 128];
        let outcome = match self.socket.recv_from(&mut buf) {
            Ok((len, from)) => self.handle(&buf[..len.min(buf.len())], len, from)?,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                        // An ICMP port-unreachable from a sensor that is not listening.
                        | io::ErrorKind::ConnectionRefused
                ) =>
            {
                PollOutcome::Idle
            }
            Err(e) => return Err(e.into()),
        };
        if matches!(outcome, PollOutcome::Published(_)) {
            return Ok(outcome);
        }
        Ok(self.check_silence()?.unwrap_or(outcome))
    }

    /// Polls until `stop` is set, then sends the stop request. Returns the final counters.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<DriverStats, DriverError> {
        while !stop.load(Ordering::Relaxed) {
            self.poll_once()?;
        }
        self.shutdown()?;
        Ok(self.stats)
    }

    /// Asks the sensor to stop streaming.
    pub fn shutdown(&mut self) -> Result<(), DriverError> {
        self.streaming_requested = false;
        self.send(RdtRequest::stop())
    }

    fn request_streaming(&mut self) -> Result<(), DriverError> {
        self.send(RdtRequest::start_realtime(0))?;
        self.streaming_requested = true;
        self.stats.start_requests += 1;
        self.last_request = Instant::now();
        Ok(())
    }

    fn send(&self, request: RdtRequest) -> Result<(), DriverError> {
        match self
            .socket
            .send_to(&request.encode(), self.config.sensor_addr)
        {
            Ok(_) => Ok(()),
            // An unreachable sensor is the silence case; it is retried.
            Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(e.into()),
        }
    }

    fn handle(
        &mut self,
        datagram: &[u8],
        len: usize,
        from: SocketAddr,
    ) -> Result<PollOutcome, DriverError> {
        if from != self.config.sensor_addr {
            self.stats.foreign += 1;
            if self.stats.foreign % 1000 == 1 {
                eprintln!(
                    "holder-ft: ignored a datagram from {from} (the sensor is {}); {} so far",
                    self.config.sensor_addr, self.stats.foreign
                );
            }
            return Ok(PollOutcome::Foreign { from });
        }
        let Ok(record) = RdtRecord::parse(&datagram[..len.min(datagram.len())]) else {
            self.stats.malformed += 1;
            if self.stats.malformed % 1000 == 1 {
                eprintln!(
                    "holder-ft: ignored a {len}-byte datagram from the sensor (records are 36 bytes); {} so far",
                    self.stats.malformed
                );
            }
            return Ok(PollOutcome::Malformed { len });
        };
        self.stats.received += 1;
        let mut flags = self.pending_flags;
        if self.silent {
            eprintln!(
                "holder-ft: sensor streaming again after {} ms of silence",
                self.last_published.elapsed().as_millis()
            );
            self.silent = false;
            self.tracker.reset();
            flags |= wrench_flags::STALE_RESTART;
        }
        match self.tracker.classify(record.rdt_sequence) {
            SeqVerdict::First | SeqVerdict::Next => {}
            SeqVerdict::Gap { lost } => {
                self.stats.lost += u64::from(lost);
                flags |= wrench_flags::GAP;
            }
            SeqVerdict::Restart => {
                self.stats.restarts += 1;
                flags |= wrench_flags::STALE_RESTART;
                eprintln!(
                    "holder-ft: the sensor restarted its sequence numbers at {}",
                    record.rdt_sequence
                );
            }
            SeqVerdict::Duplicate => {
                self.stats.duplicates += 1;
                self.pending_flags |= wrench_flags::DUPLICATE_DROPPED;
                return Ok(PollOutcome::Dropped {
                    rdt_sequence: record.rdt_sequence,
                    reason: DropReason::Duplicate,
                });
            }
            SeqVerdict::Older => {
                self.stats.reordered += 1;
                self.pending_flags |= wrench_flags::REORDERED_DROPPED;
                return Ok(PollOutcome::Dropped {
                    rdt_sequence: record.rdt_sequence,
                    reason: DropReason::Older,
                });
            }
        }
        if record.status != 0 {
            flags |= wrench_flags::BAD_STATUS;
        }
        let saturated = record
            .counts
            .iter()
            .zip(self.config.saturation_counts)
            .any(|(c, limit)| c.unsigned_abs() >= limit);
        if saturated {
            flags |= wrench_flags::SATURATED;
        }
        let (force, torque) = self.config.calibration.to_si(&record.counts);
        let mut sample = WrenchSample::new(force, torque);
        sample.counts = record.counts;
        sample.rdt_sequence = record.rdt_sequence;
        sample.ft_sequence = record.ft_sequence;
        sample.status_word = record.status;
        sample.flags = flags;
        sample.lost_total = self.stats.lost;
        sample.duplicates_total = self.stats.duplicates;
        sample.reordered_total = self.stats.reordered;
        let seq = self.publisher.send(&sample)?;
        sample.header.seq = seq;
        self.pending_flags = 0;
        self.stats.published += 1;
        self.last_published = Instant::now();
        Ok(PollOutcome::Published(sample))
    }

    /// Detects silence and re-requests streaming; `None` while records flow.
    fn check_silence(&mut self) -> Result<Option<PollOutcome>, DriverError> {
        let since = self.last_published.elapsed();
        if since <= self.config.silence_timeout {
            return Ok(None);
        }
        if !self.silent {
            self.silent = true;
            self.stats.silences += 1;
            eprintln!(
                "holder-ft: sensor {} silent for {} ms; re-requesting streaming",
                self.config.sensor_addr,
                since.as_millis()
            );
            self.request_streaming()?;
            return Ok(Some(PollOutcome::Silent {
                since,
                requested: true,
            }));
        }
        let requested = self.last_request.elapsed() >= self.config.restart_interval;
        if requested {
            self.request_streaming()?;
        }
        Ok(Some(PollOutcome::Silent { since, requested }))
    }
}

impl Drop for FtDriver {
    fn drop(&mut self) {
        if self.streaming_requested {
            let _ = self.send(RdtRequest::stop());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracker_classifies_order_gaps_duplicates_and_reordering() {
        let mut t = SequenceTracker::default();
        assert_eq!(t.classify(10), SeqVerdict::First);
        assert_eq!(t.classify(11), SeqVerdict::Next);
        assert_eq!(t.classify(11), SeqVerdict::Duplicate);
        assert_eq!(t.classify(14), SeqVerdict::Gap { lost: 2 });
        assert_eq!(t.classify(13), SeqVerdict::Older);
        assert_eq!(t.classify(15), SeqVerdict::Next);
    }

    #[test]
    fn tracker_handles_wrap_around_and_restarts() {
        let mut t = SequenceTracker::default();
        t.classify(u32::MAX - 1);
        assert_eq!(t.classify(u32::MAX), SeqVerdict::Next);
        assert_eq!(t.classify(0), SeqVerdict::Next);
        assert_eq!(t.classify(2), SeqVerdict::Gap { lost: 1 });
        // A jump back of more than the reordering window is a restart.
        let mut t = SequenceTracker::default();
        t.classify(50_000);
        assert_eq!(t.classify(1), SeqVerdict::Restart);
        assert_eq!(t.classify(2), SeqVerdict::Next);
        // A restart close to the old numbers shows as a run of older records.
        let mut t = SequenceTracker::default();
        t.classify(500);
        for s in 1..OLDER_IN_A_ROW_IS_RESTART {
            assert_eq!(t.classify(s), SeqVerdict::Older);
        }
        assert_eq!(t.classify(OLDER_IN_A_ROW_IS_RESTART), SeqVerdict::Restart);
        assert_eq!(t.classify(OLDER_IN_A_ROW_IS_RESTART + 1), SeqVerdict::Next);
    }

    #[test]
    fn saturation_limits_follow_the_calibration() {
        let cal = Calibration::new(1.0e6, 5.0e5).unwrap();
        let limits = saturation_from_ranges(&cal, MINI45_FORCE_RANGE_N, MINI45_TORQUE_RANGE_NM);
        assert_eq!(
            limits,
            [
                290_000_000,
                290_000_000,
                580_000_000,
                5_000_000,
                5_000_000,
                5_000_000
            ]
        );
    }
}
