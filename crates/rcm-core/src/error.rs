//! Errors are values: nothing in rcm-core panics on finite input.

/// Why a computation or a control step refused to produce a result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum CoreError {
    /// An input held a NaN or an infinity; the payload names the input.
    NonFinite(&'static str),
    /// A parameter was out of its valid range; the payload names the parameter.
    InvalidParameter(&'static str),
    /// A Jacobian's condition number exceeded its guard (too close to a singularity).
    Singular,
    /// A joint position lies outside its limits; the payload is the joint index.
    JointLimit(usize),
}

impl core::fmt::Display for CoreError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CoreError::NonFinite(what) => write!(f, "non-finite value in {what}"),
            CoreError::InvalidParameter(what) => write!(f, "invalid parameter: {what}"),
            CoreError::Singular => write!(f, "configuration too close to a singularity"),
            CoreError::JointLimit(i) => write!(f, "joint {} beyond its limit", i + 1),
        }
    }
}

impl core::error::Error for CoreError {}
