//! The ATI Net F/T Raw Data Transfer (RDT) protocol: requests, records and calibration.
//!
//! All integers are big-endian on the wire.
//!
//! Request (8 bytes): `u16 header = 0x1234`, `u16 command`, `u32 sample_count` (0 = until
//! stopped). Record (36 bytes): `u32 rdt_sequence`, `u32 ft_sequence`, `u32 status`, then
//! `i32 Fx Fy Fz Tx Ty Tz` in counts. Force = counts / counts_per_force (N), torque = counts /
//! counts_per_torque (N m).
//!
//! Parsing is total: every byte slice gives a value or an [`RdtError`], never a panic.

/// The sensor's UDP port.
pub const RDT_PORT: u16 = 49152;
/// The first two bytes of every request.
pub const RDT_HEADER: u16 = 0x1234;
/// The length of a request, bytes.
pub const REQUEST_LEN: usize = 8;
/// The length of a record, bytes.
pub const RECORD_LEN: usize = 36;

/// Errors of the RDT codec.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RdtError {
    /// A request is not 8 bytes long.
    #[error("RDT request must be 8 bytes, got {len}")]
    RequestLength {
        /// The received length, bytes.
        len: usize,
    },
    /// A request does not start with 0x1234.
    #[error("RDT request header must be 0x1234, got {found:#06x}")]
    BadHeader {
        /// The received header.
        found: u16,
    },
    /// A request carries a command code this protocol does not define.
    #[error("unknown RDT command {code:#06x}")]
    UnknownCommand {
        /// The received command code.
        code: u16,
    },
    /// A record is not 36 bytes long.
    #[error("RDT record must be 36 bytes, got {len}")]
    RecordLength {
        /// The received length, bytes.
        len: usize,
    },
    /// A calibration factor is not a finite positive number.
    #[error("{field} must be a finite number > 0, got {value}")]
    BadCalibration {
        /// The name of the factor.
        field: &'static str,
        /// The refused value.
        value: f64,
    },
}

/// An RDT command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum RdtCommand {
    /// Stop streaming.
    Stop = 0x0000,
    /// Stream records at the sensor's internal rate.
    Realtime = 0x0002,
    /// Stream records in buffered bursts.
    Buffered = 0x0003,
    /// Set the sensor's software bias (tare) to the current reading.
    Bias = 0x0042,
}

impl RdtCommand {
    /// The wire code.
    pub const fn code(self) -> u16 {
        self as u16
    }
}

impl TryFrom<u16> for RdtCommand {
    type Error = RdtError;

    fn try_from(code: u16) -> Result<Self, RdtError> {
        match code {
            0x0000 => Ok(Self::Stop),
            0x0002 => Ok(Self::Realtime),
            0x0003 => Ok(Self::Buffered),
            0x0042 => Ok(Self::Bias),
            _ => Err(RdtError::UnknownCommand { code }),
        }
    }
}

/// A request from the client to the sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RdtRequest {
    /// What to do.
    pub command: RdtCommand,
    /// How many records to stream (0 = until stopped); ignored by stop and bias.
    pub sample_count: u32,
}

impl RdtRequest {
    /// Start real-time streaming of `sample_count` records (0 = until stopped).
    pub const fn start_realtime(sample_count: u32) -> Self {
        Self {
            command: RdtCommand::Realtime,
            sample_count,
        }
    }

    /// Stop streaming.
    pub const fn stop() -> Self {
        Self {
            command: RdtCommand::Stop,
            sample_count: 0,
        }
    }

    /// Set the sensor's software bias.
    pub const fn bias() -> Self {
        Self {
            command: RdtCommand::Bias,
            sample_count: 0,
        }
    }

    /// The 8 bytes on the wire.
    pub fn encode(&self) -> [u8; REQUEST_LEN] {
        let mut out = [0u8; REQUEST_LEN];
        out[0..2].copy_from_slice(&RDT_HEADER.to_be_bytes());
        out[2..4].copy_from_slice(&self.command.code().to_be_bytes());
        out[4..8].copy_from_slice(&self.sample_count.to_be_bytes());
        out
    }

    /// Parses a datagram; refuses a wrong length, a wrong header and an unknown command.
    pub fn parse(bytes: &[u8]) -> Result<Self, RdtError> {
        let bytes: &[u8; REQUEST_LEN] = bytes
            .try_into()
            .map_err(|_| RdtError::RequestLength { len: bytes.len() })?;
        let header = u16::from_be_bytes([bytes[0], bytes[1]]);
        if header != RDT_HEADER {
            return Err(RdtError::BadHeader { found: header });
        }
        let command = RdtCommand::try_from(u16::from_be_bytes([bytes[2], bytes[3]]))?;
        let sample_count = u32::from_be_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
        Ok(Self {
            command,
            sample_count,
        })
    }
}

/// One record streamed by the sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RdtRecord {
    /// Incremented by one per record sent since streaming started.
    pub rdt_sequence: u32,
    /// The sensor's internal sample counter.
    pub ft_sequence: u32,
    /// The status word (0 when healthy).
    pub status: u32,
    /// Fx Fy Fz Tx Ty Tz, counts.
    pub counts: [i32; 6],
}

impl RdtRecord {
    /// The 36 bytes on the wire.
    pub fn encode(&self) -> [u8; RECORD_LEN] {
        let mut out = [0u8; RECORD_LEN];
        out[0..4].copy_from_slice(&self.rdt_sequence.to_be_bytes());
        out[4..8].copy_from_slice(&self.ft_sequence.to_be_bytes());
        out[8..12].copy_from_slice(&self.status.to_be_bytes());
        for (i, c) in self.counts.iter().enumerate() {
            out[12 + 4 * i..16 + 4 * i].copy_from_slice(&c.to_be_bytes());
        }
        out
    }

    /// Parses a datagram; refuses any length other than 36 bytes.
    pub fn parse(bytes: &[u8]) -> Result<Self, RdtError> {
        let bytes: &[u8; RECORD_LEN] = bytes
            .try_into()
            .map_err(|_| RdtError::RecordLength { len: bytes.len() })?;
        let word = |i: usize| [bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]];
        let mut counts = [0i32; 6];
        for (k, c) in counts.iter_mut().enumerate() {
            *c = i32::from_be_bytes(word(12 + 4 * k));
        }
        Ok(Self {
            rdt_sequence: u32::from_be_bytes(word(0)),
            ft_sequence: u32::from_be_bytes(word(4)),
            status: u32::from_be_bytes(word(8)),
            counts,
        })
    }
}

/// The sensor's counts-per-unit factors (from its configuration; 1,000,000 each is typical).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    counts_per_force: f64,
    counts_per_torque: f64,
}

impl Calibration {
    /// Counts per N and counts per N m; both must be finite and > 0.
    pub fn new(counts_per_force: f64, counts_per_torque: f64) -> Result<Self, RdtError> {
        for (field, value) in [
            ("counts_per_force", counts_per_force),
            ("counts_per_torque", counts_per_torque),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(RdtError::BadCalibration { field, value });
            }
        }
        Ok(Self {
            counts_per_force,
            counts_per_torque,
        })
    }

    /// Counts per N.
    pub fn counts_per_force(&self) -> f64 {
        self.counts_per_force
    }

    /// Counts per N m.
    pub fn counts_per_torque(&self) -> f64 {
        self.counts_per_torque
    }

    /// Force (N) and torque (N m) from counts. Always finite.
    pub fn to_si(&self, counts: &[i32; 6]) -> ([f64; 3], [f64; 3]) {
        let f = |i: usize| f64::from(counts[i]) / self.counts_per_force;
        let t = |i: usize| f64::from(counts[i]) / self.counts_per_torque;
        ([f(0), f(1), f(2)], [t(3), t(4), t(5)])
    }

    /// Counts from force (N) and torque (N m): rounded to the nearest count (halves away from
    /// zero), saturated at `i32::MIN` and `i32::MAX`; a NaN gives 0 counts.
    pub fn to_counts(&self, force: [f64; 3], torque: [f64; 3]) -> [i32; 6] {
        // A float-to-int `as` cast saturates at the integer range and maps NaN to 0.
        let c = |v: f64, k: f64| (v * k).round() as i32;
        [
            c(force[0], self.counts_per_force),
            c(force[1], self.counts_per_force),
            c(force[2], self.counts_per_force),
            c(torque[0], self.counts_per_torque),
            c(torque[1], self.counts_per_torque),
            c(torque[2], self.counts_per_torque),
        ]
    }
}

impl Default for Calibration {
    /// 1,000,000 counts per N and per N m.
    fn default() -> Self {
        Self {
            counts_per_force: 1.0e6,
            counts_per_torque: 1.0e6,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_request_bytes_are_hand_checked() {
        // 0x1234, command 0x0002, sample count 0.
        let expected = [0x12, 0x34, 0x00, 0x02, 0x00, 0x00, 0x00, 0x00];
        assert_eq!(RdtRequest::start_realtime(0).encode(), expected);
        assert_eq!(
            RdtRequest::parse(&expected),
            Ok(RdtRequest::start_realtime(0))
        );
        // Buffered, 1000 samples = 0x000003E8.
        let buffered = [0x12, 0x34, 0x00, 0x03, 0x00, 0x00, 0x03, 0xE8];
        assert_eq!(
            RdtRequest::parse(&buffered),
            Ok(RdtRequest {
                command: RdtCommand::Buffered,
                sample_count: 1000
            })
        );
        assert_eq!(
            RdtRequest::stop().encode(),
            [0x12, 0x34, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00]
        );
        assert_eq!(
            RdtRequest::bias().encode(),
            [0x12, 0x34, 0x00, 0x42, 0x00, 0x00, 0x00, 0x00]
        );
    }

    #[test]
    fn malformed_requests_are_refused() {
        let good = [0x12, 0x34, 0x00, 0x02, 0x00, 0x00, 0x00, 0x00];
        assert_eq!(
            RdtRequest::parse(&good[..7]),
            Err(RdtError::RequestLength { len: 7 })
        );
        let mut long = good.to_vec();
        long.push(0);
        assert_eq!(
            RdtRequest::parse(&long),
            Err(RdtError::RequestLength { len: 9 })
        );
        assert_eq!(
            RdtRequest::parse(&[]),
            Err(RdtError::RequestLength { len: 0 })
        );
        let wrong_header = [0x34, 0x12, 0x00, 0x02, 0x00, 0x00, 0x00, 0x00];
        assert_eq!(
            RdtRequest::parse(&wrong_header),
            Err(RdtError::BadHeader { found: 0x3412 })
        );
        let unknown = [0x12, 0x34, 0x00, 0x01, 0x00, 0x00, 0x00, 0x00];
        assert_eq!(
            RdtRequest::parse(&unknown),
            Err(RdtError::UnknownCommand { code: 0x0001 })
        );
    }

    #[test]
    fn record_bytes_are_hand_checked() {
        // rdt_sequence 1, ft_sequence 0x01020304, status 0x80000000,
        // Fx = 1,000,000 = 0x000F4240, Fy = -1 = 0xFFFFFFFF, Fz = 256 = 0x00000100,
        // Tx = -1,000,000 = 0xFFF0BDC0, Ty = i32::MAX, Tz = i32::MIN.
        let bytes: [u8; 36] = [
            0x00, 0x00, 0x00, 0x01, //
            0x01, 0x02, 0x03, 0x04, //
            0x80, 0x00, 0x00, 0x00, //
            0x00, 0x0F, 0x42, 0x40, //
            0xFF, 0xFF, 0xFF, 0xFF, //
            0x00, 0x00, 0x01, 0x00, //
            0xFF, 0xF0, 0xBD, 0xC0, //
            0x7F, 0xFF, 0xFF, 0xFF, //
            0x80, 0x00, 0x00, 0x00, //
        ];
        let record = RdtRecord {
            rdt_sequence: 1,
            ft_sequence: 0x0102_0304,
            status: 0x8000_0000,
            counts: [1_000_000, -1, 256, -1_000_000, i32::MAX, i32::MIN],
        };
        assert_eq!(RdtRecord::parse(&bytes), Ok(record));
        assert_eq!(record.encode(), bytes);
    }

    #[test]
    fn records_of_wrong_length_are_refused_with_the_length() {
        let bytes = RdtRecord::default().encode();
        assert_eq!(
            RdtRecord::parse(&bytes[..35]),
            Err(RdtError::RecordLength { len: 35 })
        );
        let mut long = bytes.to_vec();
        long.extend_from_slice(&[0; 4]);
        assert_eq!(
            RdtRecord::parse(&long),
            Err(RdtError::RecordLength { len: 40 })
        );
        assert_eq!(
            RdtError::RecordLength { len: 40 }.to_string(),
            "RDT record must be 36 bytes, got 40"
        );
    }

    #[test]
    fn calibration_converts_counts_with_separate_factors() {
        let cal = Calibration::new(1.0e6, 5.0e5).unwrap();
        let (f, t) = cal.to_si(&[1_500_000, -2_000_000, 9_810_000, 100_000, -250_000, 50_000]);
        assert_eq!(f, [1.5, -2.0, 9.81]);
        assert_eq!(t, [0.2, -0.5, 0.1]);
        assert_eq!(
            cal.to_counts([1.5, -2.0, 9.81], [0.2, -0.5, 0.1]),
            [1_500_000, -2_000_000, 9_810_000, 100_000, -250_000, 50_000]
        );
    }

    #[test]
    fn to_counts_rounds_and_saturates() {
        let cal = Calibration::new(8.0, 376.0).unwrap();
        // 0.0625 N * 8 = 0.5 count rounds away from zero to 1; -0.1875 N * 8 = -1.5 gives -2.
        assert_eq!(
            cal.to_counts([0.0625, -0.1875, 0.06], [0.0; 3])[..3],
            [1, -2, 0]
        );
        let huge = Calibration::new(1.0e6, 1.0e6).unwrap();
        let c = huge.to_counts([1.0e4, -1.0e4, f64::NAN], [f64::INFINITY, 0.0, 0.0]);
        assert_eq!(c, [i32::MAX, i32::MIN, 0, i32::MAX, 0, 0]);
    }

    #[test]
    fn calibration_refuses_non_positive_factors() {
        assert_eq!(
            Calibration::new(0.0, 1.0),
            Err(RdtError::BadCalibration {
                field: "counts_per_force",
                value: 0.0
            })
        );
        assert!(Calibration::new(1.0, -5.0).is_err());
        assert!(Calibration::new(f64::NAN, 1.0).is_err());
        assert!(Calibration::new(1.0, f64::INFINITY).is_err());
    }
}
