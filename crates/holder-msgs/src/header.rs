//! The common message header, the layout version and the [`Message`] trait.

use core::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;

use crate::MsgError;

/// The version of the shared-memory layout of every message in this crate.
///
/// It is written into every [`Header`] and embedded in every iceoryx2 type name (for example
/// `holder.v1.WrenchSample`). Any change to a message's fields, their order or their meaning
/// must increment it.
pub const LAYOUT_VERSION: u32 = 1;

/// The capacity of the joint arrays in [`crate::JointState`] and [`crate::JointCommand`].
pub const MAX_JOINTS: usize = 8;

/// Defines a `u32`-coded enumeration with `TryFrom<u32>` and a `code()` accessor.
macro_rules! code_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident : $field:literal {
            $( $(#[$vmeta:meta])* $variant:ident = $code:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u32)]
        $vis enum $name {
            $( $(#[$vmeta])* $variant = $code, )+
        }

        impl $name {
            /// All variants, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The wire code of this variant.
            pub const fn code(self) -> u32 {
                self as u32
            }
        }

        impl TryFrom<u32> for $name {
            type Error = $crate::MsgError;

            fn try_from(code: u32) -> Result<Self, Self::Error> {
                match code {
                    $( $code => Ok($name::$variant), )+
                    _ => Err($crate::MsgError::UnknownCode { field: $field, code }),
                }
            }
        }
    };
}
pub(crate) use code_enum;

code_enum! {
    /// Which message a header belongs to; stored in [`Header::kind`].
    pub enum MessageKind: "kind" {
        /// [`crate::WrenchSample`].
        WrenchSample = 1,
        /// [`crate::JointState`].
        JointState = 2,
        /// [`crate::JointCommand`].
        JointCommand = 3,
        /// [`crate::ControllerStatus`].
        ControllerStatus = 4,
        /// [`crate::OperatorRequest`].
        OperatorRequest = 5,
        /// [`crate::OperatorReply`].
        OperatorReply = 6,
        /// [`crate::SimTruth`].
        SimTruth = 7,
    }
}

/// The header that starts every message (24 bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("holder.v1.Header")]
#[repr(C)]
pub struct Header {
    /// The layout version the sample was written with; must equal [`LAYOUT_VERSION`].
    pub layout_version: u32,
    /// The [`MessageKind`] code.
    pub kind: u32,
    /// The publisher's sequence number, incremented by one per sample sent.
    pub seq: u64,
    /// The `CLOCK_MONOTONIC` time at publication, in ns.
    pub stamp_ns: u64,
}

impl Header {
    /// A header of the current layout version for `kind`, with sequence number and stamp zero
    /// (the [`crate::Publisher`] fills both in when it sends).
    pub const fn new(kind: MessageKind) -> Self {
        Self {
            layout_version: LAYOUT_VERSION,
            kind: kind.code(),
            seq: 0,
            stamp_ns: 0,
        }
    }

    /// Checks the layout version and that the header belongs to `kind`.
    pub fn check(&self, kind: MessageKind) -> Result<(), MsgError> {
        if self.layout_version != LAYOUT_VERSION {
            return Err(MsgError::LayoutVersion {
                expected: LAYOUT_VERSION,
                found: self.layout_version,
            });
        }
        if self.kind != kind.code() {
            return Err(MsgError::WrongKind {
                expected: kind.code(),
                found: self.kind,
            });
        }
        Ok(())
    }
}

/// A message that travels through shared memory.
///
/// Implemented by every message type of this crate. A type implementing it outside this crate
/// must have the same layout guarantees: `#[repr(C)]`, no pointers, no implicit padding.
pub trait Message: Copy + Debug + ZeroCopySend + 'static {
    /// The kind this type carries in its header.
    const KIND: MessageKind;

    /// The common header.
    fn header(&self) -> &Header;

    /// The common header, mutable (used by the publisher to stamp sequence and time).
    fn header_mut(&mut self) -> &mut Header;

    /// Checks the structural validity of the sample: layout version, kind, counts within
    /// capacity, known enum codes, well-formed text. It does not judge the numbers.
    fn validate(&self) -> Result<(), MsgError>;
}

/// Implements [`Message`] for a type whose header field is `header`, with a type-specific body
/// check.
macro_rules! impl_message {
    ($ty:ty, $kind:expr, |$s:ident| $body:block) => {
        impl $crate::Message for $ty {
            const KIND: $crate::MessageKind = $kind;

            fn header(&self) -> &$crate::Header {
                &self.header
            }

            fn header_mut(&mut self) -> &mut $crate::Header {
                &mut self.header
            }

            fn validate(&self) -> Result<(), $crate::MsgError> {
                self.header.check($kind)?;
                let $s = self;
                $body
            }
        }
    };
}
pub(crate) use impl_message;

/// The current `CLOCK_MONOTONIC` time in ns (the clock of [`Header::stamp_ns`]).
///
/// Returns 0 if the clock cannot be read, which does not happen on Linux.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec and CLOCK_MONOTONIC is always supported.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_24_bytes_without_padding() {
        assert_eq!(core::mem::size_of::<Header>(), 4 + 4 + 8 + 8);
        assert_eq!(core::mem::align_of::<Header>(), 8);
    }

    #[test]
    fn header_check_refuses_version_and_kind() {
        let mut h = Header::new(MessageKind::JointState);
        assert_eq!(h.check(MessageKind::JointState), Ok(()));
        assert_eq!(
            h.check(MessageKind::JointCommand),
            Err(MsgError::WrongKind {
                expected: 3,
                found: 2
            })
        );
        h.layout_version = 7;
        assert_eq!(
            h.check(MessageKind::JointState),
            Err(MsgError::LayoutVersion {
                expected: LAYOUT_VERSION,
                found: 7
            })
        );
    }

    #[test]
    fn kind_codes_round_trip_and_zero_is_refused() {
        for k in MessageKind::ALL {
            assert_eq!(MessageKind::try_from(k.code()), Ok(*k));
        }
        assert!(MessageKind::try_from(0).is_err());
        assert!(MessageKind::try_from(8).is_err());
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = monotonic_ns();
        assert!(a > 0);
        assert!(b - a >= 2_000_000, "clock advanced only {} ns", b - a);
    }
}
