//! The controller status published by the daemon.

use iceoryx2::prelude::ZeroCopySend;

use crate::header::{code_enum, impl_message};
use crate::{Header, MessageKind, MsgError};

code_enum! {
    /// The daemon's state machine state.
    pub enum ControllerState: "state" {
        /// Not commanding motion; the robot holds.
        Idle = 1,
        /// Fixed-attitude translation, bringing the scope to the port.
        Translate = 2,
        /// Stiff at the current pose, RCM locked.
        Holding = 3,
        /// Compliant to the surgeon's touch, RCM locked.
        CoWorking = 4,
        /// A fault was raised; the arm holds or brakes until reset.
        Fault = 5,
    }
}

code_enum! {
    /// Where the RCM constraint is implemented.
    pub enum ControlLevel: "level" {
        /// Admittance projected and tracked by the robot's position servo (joint position mode).
        Command = 1,
        /// Null-space acceleration law and inverse dynamics (joint torque mode).
        Servo = 2,
    }
}

/// Bit flags of [`ControllerStatus::flags`].
pub mod status_flags {
    /// A trocar point is registered.
    pub const RCM_REGISTERED: u32 = 1 << 0;
    /// The enabling (deadman) signal is alive.
    pub const DEADMAN_ALIVE: u32 = 1 << 1;
    /// The wrench bias has been tared.
    pub const TARED: u32 = 1 << 2;
    /// The log writer is running.
    pub const LOGGING: u32 = 1 << 3;
    /// All flags this layout version defines.
    pub const ALL: u32 = RCM_REGISTERED | DEADMAN_ALIVE | TARED | LOGGING;
}

/// Percentiles of a latency distribution, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("holder.v1.LatencySummary")]
#[repr(C)]
pub struct LatencySummary {
    /// Median, ns.
    pub p50_ns: u64,
    /// 99th percentile, ns.
    pub p99_ns: u64,
    /// Maximum, ns.
    pub max_ns: u64,
}

/// The length of [`ControllerStatus::last_refusal`], bytes.
pub const REFUSAL_TEXT_LEN: usize = 64;

/// The daemon's state and health, published once per control cycle or slower. 264 bytes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("holder.v1.ControllerStatus")]
#[repr(C)]
pub struct ControllerStatus {
    /// The common header.
    pub header: Header,
    /// The joint-state tick of the last control step.
    pub tick: u64,
    /// The [`ControllerState`] code.
    pub state: u32,
    /// The fault code (0 when no fault; codes are defined by the daemon).
    pub fault: u32,
    /// The [`ControlLevel`] code.
    pub level: u32,
    /// A combination of [`status_flags`].
    pub flags: u32,
    /// The RCM error |e| (the trocar's offset from the shaft axis), m.
    pub rcm_error_m: f64,
    /// The estimated lateral force at the trocar, N.
    pub trocar_force_n: f64,
    /// The insertion depth of the tool past the trocar, m.
    pub insertion_m: f64,
    /// Wake-up latency (joint state published to control step started).
    pub wake_latency: LatencySummary,
    /// Joint state received to joint command published.
    pub sample_to_command: LatencySummary,
    /// Compute time of the control step.
    pub compute: LatencySummary,
    /// Control cycles that missed their deadline since start.
    pub overruns: u64,
    /// Log records dropped under pressure since start.
    pub log_dropped: u64,
    /// Control cycles run since start.
    pub cycles: u64,
    /// The registered trocar point in world coordinates, m (zero when not registered).
    pub rcm_point: [f64; 3],
    /// Operator requests refused since start.
    pub refused_requests: u64,
    /// The last refusal, "action: reason", UTF-8, NUL padded (cut at a character boundary).
    pub last_refusal: [u8; REFUSAL_TEXT_LEN],
}

impl ControllerStatus {
    /// A status in `state` at `level` with all measurements zero.
    pub const fn new(state: ControllerState, level: ControlLevel) -> Self {
        Self {
            header: Header::new(MessageKind::ControllerStatus),
            tick: 0,
            state: state.code(),
            fault: 0,
            level: level.code(),
            flags: 0,
            rcm_error_m: 0.0,
            trocar_force_n: 0.0,
            insertion_m: 0.0,
            wake_latency: LatencySummary {
                p50_ns: 0,
                p99_ns: 0,
                max_ns: 0,
            },
            sample_to_command: LatencySummary {
                p50_ns: 0,
                p99_ns: 0,
                max_ns: 0,
            },
            compute: LatencySummary {
                p50_ns: 0,
                p99_ns: 0,
                max_ns: 0,
            },
            overruns: 0,
            log_dropped: 0,
            cycles: 0,
            rcm_point: [0.0; 3],
            refused_requests: 0,
            last_refusal: [0; REFUSAL_TEXT_LEN],
        }
    }

    /// Record a refusal: counts it and keeps its text (cut to fit, at a character boundary).
    pub fn note_refusal(&mut self, text: &str) {
        self.refused_requests += 1;
        let mut end = text.len().min(REFUSAL_TEXT_LEN);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.last_refusal = [0; REFUSAL_TEXT_LEN];
        self.last_refusal[..end].copy_from_slice(&text.as_bytes()[..end]);
    }

    /// The last refusal's text, if any request was refused.
    pub fn last_refusal(&self) -> Option<&str> {
        let end = self
            .last_refusal
            .iter()
            .position(|b| *b == 0)
            .unwrap_or(REFUSAL_TEXT_LEN);
        let text = core::str::from_utf8(&self.last_refusal[..end]).ok()?;
        (!text.is_empty()).then_some(text)
    }

    /// The decoded state.
    pub fn state(&self) -> Result<ControllerState, MsgError> {
        ControllerState::try_from(self.state)
    }

    /// The decoded control level.
    pub fn level(&self) -> Result<ControlLevel, MsgError> {
        ControlLevel::try_from(self.level)
    }
}

impl_message!(ControllerStatus, MessageKind::ControllerStatus, |s| {
    ControllerState::try_from(s.state)?;
    ControlLevel::try_from(s.level)?;
    if s.flags & !status_flags::ALL != 0 {
        return Err(MsgError::UnknownCode {
            field: "flags",
            code: s.flags & !status_flags::ALL,
        });
    }
    Ok(())
});

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Message;

    #[test]
    fn layout_is_264_bytes() {
        assert_eq!(
            core::mem::size_of::<ControllerStatus>(),
            24 + 8 + 16 + 24 + 3 * 24 + 24 + 24 + 8 + REFUSAL_TEXT_LEN
        );
    }

    #[test]
    fn a_refusal_is_counted_and_cut_at_a_character_boundary() {
        let mut s = ControllerStatus::new(ControllerState::Holding, ControlLevel::Command);
        assert_eq!(s.last_refusal(), None);
        s.note_refusal("Enable: tare first");
        assert_eq!(s.last_refusal(), Some("Enable: tare first"));
        let long = "é".repeat(40);
        s.note_refusal(&long);
        assert_eq!(s.refused_requests, 2);
        assert_eq!(s.last_refusal(), Some("é".repeat(32).as_str()));
    }

    #[test]
    fn validate_refuses_unknown_state_and_level() {
        let mut s = ControllerStatus::new(ControllerState::CoWorking, ControlLevel::Servo);
        assert_eq!(s.validate(), Ok(()));
        assert_eq!(s.state(), Ok(ControllerState::CoWorking));
        s.state = 6;
        assert_eq!(
            s.validate(),
            Err(MsgError::UnknownCode {
                field: "state",
                code: 6
            })
        );
        s.state = 1;
        s.level = 0;
        assert_eq!(
            s.validate(),
            Err(MsgError::UnknownCode {
                field: "level",
                code: 0
            })
        );
    }
}
