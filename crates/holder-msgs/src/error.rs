//! Validation errors of shared-memory messages.

/// Why a message was refused by [`crate::Message::validate`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum MsgError {
    /// The sample was written with a different shared-memory layout version.
    #[error("layout version {found} does not match the expected version {expected}")]
    LayoutVersion {
        /// The version this build understands.
        expected: u32,
        /// The version found in the sample header.
        found: u32,
    },
    /// The header names another message kind than the type it arrived as.
    #[error("message kind code {found} does not match the expected kind {expected}")]
    WrongKind {
        /// The code of the expected kind.
        expected: u32,
        /// The code found in the sample header.
        found: u32,
    },
    /// A joint count above the capacity of the joint arrays.
    #[error("joint count {n} exceeds the maximum of {max}")]
    TooManyJoints {
        /// The joint count found in the sample.
        n: u32,
        /// The capacity of the joint arrays.
        max: u32,
    },
    /// An enumeration field carries a code this build does not know.
    #[error("unknown {field} code {code}")]
    UnknownCode {
        /// The name of the field (for example `"mode"`).
        field: &'static str,
        /// The code found.
        code: u32,
    },
    /// A text field is not valid UTF-8 followed by NUL padding.
    #[error("text field {field} is not NUL-padded UTF-8")]
    BadText {
        /// The name of the field.
        field: &'static str,
    },
    /// A text does not fit its fixed-size field.
    #[error("text of {len} bytes does not fit the {capacity}-byte field")]
    TextTooLong {
        /// The length of the text in bytes.
        len: usize,
        /// The capacity of the field in bytes.
        capacity: usize,
    },
}
