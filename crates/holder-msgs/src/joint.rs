//! The joint state published by the robot and the joint command it answers with.

use iceoryx2::prelude::ZeroCopySend;

use crate::header::{code_enum, impl_message};
use crate::{Header, MAX_JOINTS, MessageKind, MsgError};

code_enum! {
    /// How the robot interprets [`JointCommand::values`], and the mode a robot reports in
    /// [`JointState::mode`].
    pub enum JointCommandMode: "mode" {
        /// Track joint positions, rad (with optional velocity feed-forward, rad/s).
        Position = 1,
        /// Apply joint torques, N m (gravity not added by the robot).
        Torque = 2,
        /// Hold the current position with the robot's own position servo; values ignored.
        Hold = 3,
        /// Stop and engage the brakes; values ignored.
        Brake = 4,
    }
}

/// Bit flags of [`JointState::flags`].
pub mod joint_state_flags {
    /// The brakes are engaged.
    pub const BRAKED: u32 = 1 << 0;
    /// No valid command arrived within the robot's command timeout; the robot holds or brakes.
    pub const COMMAND_TIMEOUT: u32 = 1 << 1;
    /// The previous command arrived after its deadline and was ignored.
    pub const LATE_COMMAND: u32 = 1 << 2;
    /// The previous command was refused (invalid, wrong tick, mode not allowed).
    pub const COMMAND_REFUSED: u32 = 1 << 3;
    /// The robot is simulated.
    pub const SIMULATED: u32 = 1 << 4;
    /// All flags this layout version defines.
    pub const ALL: u32 = BRAKED | COMMAND_TIMEOUT | LATE_COMMAND | COMMAND_REFUSED | SIMULATED;
}

/// The robot's measured state at one control cycle. 248 bytes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("holder.v1.JointState")]
#[repr(C)]
pub struct JointState {
    /// The common header.
    pub header: Header,
    /// The robot's cycle counter; the answering [`JointCommand::tick`] must repeat it.
    pub tick: u64,
    /// The robot's (or simulator's) time of the measurement, ns.
    pub sim_time_ns: u64,
    /// The number of valid joints (at most [`MAX_JOINTS`]).
    pub n: u32,
    /// The [`JointCommandMode`] code the robot is executing.
    pub mode: u32,
    /// Joint positions, rad.
    pub position: [f64; MAX_JOINTS],
    /// Joint velocities, rad/s.
    pub velocity: [f64; MAX_JOINTS],
    /// Measured joint torques, N m.
    pub torque: [f64; MAX_JOINTS],
    /// A combination of [`joint_state_flags`].
    pub flags: u32,
    /// Explicit padding, always 0.
    pub reserved: u32,
}

impl JointState {
    /// A state of `n` joints at zero, in `mode`, with all other fields zero.
    ///
    /// `n` is not checked here; [`crate::Message::validate`] refuses `n > MAX_JOINTS`.
    pub const fn new(n: u32, mode: JointCommandMode) -> Self {
        Self {
            header: Header::new(MessageKind::JointState),
            tick: 0,
            sim_time_ns: 0,
            n,
            mode: mode.code(),
            position: [0.0; MAX_JOINTS],
            velocity: [0.0; MAX_JOINTS],
            torque: [0.0; MAX_JOINTS],
            flags: 0,
            reserved: 0,
        }
    }

    /// The decoded mode.
    pub fn mode(&self) -> Result<JointCommandMode, MsgError> {
        JointCommandMode::try_from(self.mode)
    }

    /// The valid joint positions, rad (empty if `n` is out of range).
    pub fn positions(&self) -> &[f64] {
        self.position.get(..self.n as usize).unwrap_or(&[])
    }
}

impl_message!(JointState, MessageKind::JointState, |s| {
    check_joint_count(s.n)?;
    JointCommandMode::try_from(s.mode)?;
    if s.flags & !joint_state_flags::ALL != 0 {
        return Err(MsgError::UnknownCode {
            field: "flags",
            code: s.flags & !joint_state_flags::ALL,
        });
    }
    Ok(())
});

/// The controller's command for one robot cycle. 168 bytes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("holder.v1.JointCommand")]
#[repr(C)]
pub struct JointCommand {
    /// The common header.
    pub header: Header,
    /// The [`JointState::tick`] this command answers.
    pub tick: u64,
    /// The [`JointCommandMode`] code.
    pub mode: u32,
    /// The number of valid joints (at most [`MAX_JOINTS`]).
    pub n: u32,
    /// Positions (rad) in position mode, torques (N m) in torque mode; ignored otherwise.
    pub values: [f64; MAX_JOINTS],
    /// Velocity feed-forward in position mode, rad/s; ignored otherwise.
    pub velocity_ff: [f64; MAX_JOINTS],
}

impl JointCommand {
    /// A command of `n` joints answering `tick`, with zero values.
    pub const fn new(tick: u64, mode: JointCommandMode, n: u32) -> Self {
        Self {
            header: Header::new(MessageKind::JointCommand),
            tick,
            mode: mode.code(),
            n,
            values: [0.0; MAX_JOINTS],
            velocity_ff: [0.0; MAX_JOINTS],
        }
    }

    /// A hold command (the robot keeps its current position) answering `tick`.
    pub const fn hold(tick: u64, n: u32) -> Self {
        Self::new(tick, JointCommandMode::Hold, n)
    }

    /// A position command answering `tick`; fails if more than [`MAX_JOINTS`] values are given.
    pub fn position(tick: u64, q: &[f64], qd_ff: &[f64]) -> Result<Self, MsgError> {
        Self::with_values(tick, JointCommandMode::Position, q, qd_ff)
    }

    /// A torque command answering `tick`; fails if more than [`MAX_JOINTS`] values are given.
    pub fn torque(tick: u64, tau: &[f64]) -> Result<Self, MsgError> {
        Self::with_values(tick, JointCommandMode::Torque, tau, &[])
    }

    fn with_values(
        tick: u64,
        mode: JointCommandMode,
        values: &[f64],
        ff: &[f64],
    ) -> Result<Self, MsgError> {
        let n = values.len();
        if n > MAX_JOINTS || ff.len() > MAX_JOINTS {
            return Err(MsgError::TooManyJoints {
                n: n.max(ff.len()) as u32,
                max: MAX_JOINTS as u32,
            });
        }
        let mut cmd = Self::new(tick, mode, n as u32);
        cmd.values[..n].copy_from_slice(values);
        cmd.velocity_ff[..ff.len()].copy_from_slice(ff);
        Ok(cmd)
    }

    /// The decoded mode.
    pub fn mode(&self) -> Result<JointCommandMode, MsgError> {
        JointCommandMode::try_from(self.mode)
    }
}

impl_message!(JointCommand, MessageKind::JointCommand, |s| {
    check_joint_count(s.n)?;
    JointCommandMode::try_from(s.mode)?;
    Ok(())
});

fn check_joint_count(n: u32) -> Result<(), MsgError> {
    if n as usize > MAX_JOINTS {
        return Err(MsgError::TooManyJoints {
            n,
            max: MAX_JOINTS as u32,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Message;

    #[test]
    fn layouts_have_the_documented_sizes() {
        assert_eq!(core::mem::size_of::<JointState>(), 24 + 16 + 8 + 3 * 64 + 8);
        assert_eq!(core::mem::size_of::<JointCommand>(), 24 + 8 + 8 + 2 * 64);
    }

    #[test]
    fn joint_state_validate_refuses_bad_counts_modes_and_flags() {
        let mut s = JointState::new(6, JointCommandMode::Position);
        assert_eq!(s.validate(), Ok(()));
        s.n = 9;
        assert_eq!(s.validate(), Err(MsgError::TooManyJoints { n: 9, max: 8 }));
        assert!(s.positions().is_empty());
        s.n = 6;
        s.mode = 0;
        assert_eq!(
            s.validate(),
            Err(MsgError::UnknownCode {
                field: "mode",
                code: 0
            })
        );
        s.mode = 4;
        s.flags = joint_state_flags::BRAKED | (1 << 20);
        assert!(matches!(
            s.validate(),
            Err(MsgError::UnknownCode { field: "flags", .. })
        ));
    }

    #[test]
    fn position_command_copies_values_and_refuses_too_many() {
        let q = [0.1, -0.2, 0.3, 0.0, 1.5, -3.0];
        let cmd = JointCommand::position(42, &q, &[0.5; 6]).unwrap();
        assert_eq!(cmd.tick, 42);
        assert_eq!(cmd.n, 6);
        assert_eq!(cmd.values[4], 1.5);
        assert_eq!(cmd.values[6], 0.0);
        assert_eq!(cmd.velocity_ff[5], 0.5);
        assert_eq!(cmd.mode(), Ok(JointCommandMode::Position));
        assert_eq!(cmd.validate(), Ok(()));
        assert_eq!(
            JointCommand::torque(1, &[0.0; 9]),
            Err(MsgError::TooManyJoints { n: 9, max: 8 })
        );
    }

    #[test]
    fn mode_codes_are_stable() {
        assert_eq!(
            JointCommandMode::try_from(1),
            Ok(JointCommandMode::Position)
        );
        assert_eq!(JointCommandMode::try_from(2), Ok(JointCommandMode::Torque));
        assert_eq!(JointCommandMode::try_from(3), Ok(JointCommandMode::Hold));
        assert_eq!(JointCommandMode::try_from(4), Ok(JointCommandMode::Brake));
        assert!(JointCommandMode::try_from(5).is_err());
    }
}
