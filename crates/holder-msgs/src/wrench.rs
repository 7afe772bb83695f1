//! The wrench sample published by the sensor driver.

use iceoryx2::prelude::ZeroCopySend;

use crate::header::impl_message;
use crate::{Header, MessageKind};

/// Bit flags of [`WrenchSample::flags`].
pub mod wrench_flags {
    /// At least one axis reached the configured saturation count.
    pub const SATURATED: u32 = 1 << 0;
    /// The sensor's status word was non-zero.
    pub const BAD_STATUS: u32 = 1 << 1;
    /// Packets were lost between the previous accepted record and this one.
    pub const GAP: u32 = 1 << 2;
    /// Duplicated records were dropped since the previous published sample.
    pub const DUPLICATE_DROPPED: u32 = 1 << 3;
    /// Older (reordered) records were dropped since the previous published sample.
    pub const REORDERED_DROPPED: u32 = 1 << 4;
    /// The first sample after the sensor was silent longer than the driver's timeout.
    pub const STALE_RESTART: u32 = 1 << 5;
    /// All flags this layout version defines.
    pub const ALL: u32 =
        SATURATED | BAD_STATUS | GAP | DUPLICATE_DROPPED | REORDERED_DROPPED | STALE_RESTART;
}

/// One load-cell reading, in SI units, in the sensor frame with ATI's convention (the force and
/// moment applied to the sensor's tool side). 136 bytes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("holder.v1.WrenchSample")]
#[repr(C)]
pub struct WrenchSample {
    /// The common header.
    pub header: Header,
    /// Force (Fx, Fy, Fz) in the sensor frame, N.
    pub force: [f64; 3],
    /// Torque (Tx, Ty, Tz) in the sensor frame, N m.
    pub torque: [f64; 3],
    /// The raw counts (Fx Fy Fz Tx Ty Tz) as received.
    pub counts: [i32; 6],
    /// The RDT sequence number of the record.
    pub rdt_sequence: u32,
    /// The sensor's internal F/T sample sequence number.
    pub ft_sequence: u32,
    /// The sensor's status word (0 when healthy).
    pub status_word: u32,
    /// A combination of [`wrench_flags`].
    pub flags: u32,
    /// Records lost (sequence gaps) since the driver started.
    pub lost_total: u64,
    /// Duplicated records dropped since the driver started.
    pub duplicates_total: u64,
    /// Out-of-order (older) records dropped since the driver started.
    pub reordered_total: u64,
}

impl WrenchSample {
    /// A sample with the given SI values and zero counts, sequence numbers and flags.
    pub const fn new(force: [f64; 3], torque: [f64; 3]) -> Self {
        Self {
            header: Header::new(MessageKind::WrenchSample),
            force,
            torque,
            counts: [0; 6],
            rdt_sequence: 0,
            ft_sequence: 0,
            status_word: 0,
            flags: 0,
            lost_total: 0,
            duplicates_total: 0,
            reordered_total: 0,
        }
    }

    /// Whether every flag bit in `flag` is set.
    pub const fn has(&self, flag: u32) -> bool {
        self.flags & flag == flag
    }
}

impl Default for WrenchSample {
    fn default() -> Self {
        Self::new([0.0; 3], [0.0; 3])
    }
}

impl_message!(WrenchSample, MessageKind::WrenchSample, |s| {
    if s.flags & !wrench_flags::ALL != 0 {
        return Err(crate::MsgError::UnknownCode {
            field: "flags",
            code: s.flags & !wrench_flags::ALL,
        });
    }
    Ok(())
});

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Message, MsgError};

    #[test]
    fn layout_is_136_bytes() {
        assert_eq!(core::mem::size_of::<WrenchSample>(), 24 + 48 + 24 + 16 + 24);
    }

    #[test]
    fn validate_accepts_known_flags_and_refuses_unknown_bits() {
        let mut w = WrenchSample::new([1.0, 2.0, 3.0], [0.1, 0.2, 0.3]);
        w.flags = wrench_flags::GAP | wrench_flags::SATURATED;
        assert_eq!(w.validate(), Ok(()));
        assert!(w.has(wrench_flags::GAP));
        assert!(!w.has(wrench_flags::BAD_STATUS));
        w.flags = 1 << 31;
        assert_eq!(
            w.validate(),
            Err(MsgError::UnknownCode {
                field: "flags",
                code: 1 << 31
            })
        );
    }
}
