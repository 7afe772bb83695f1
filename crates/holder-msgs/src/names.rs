//! Service names under a configurable prefix.
//!
//! Every service of one holder system lives under one prefix (`holder` by default), so that two
//! systems on one machine, or two tests running in parallel, never share a service.

use crate::IpcError;

/// The longest accepted prefix, bytes.
const MAX_PREFIX_LEN: usize = 64;

/// The names of all services of one holder system.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
}

impl ServiceNames {
    /// Names under `prefix`.
    ///
    /// The prefix must be 1 to 64 bytes of ASCII letters, digits, `_`, `-` and `.`, optionally
    /// split into segments by single `/` (no leading, trailing or doubled `/`).
    pub fn new(prefix: &str) -> Result<Self, IpcError> {
        let refuse = |reason: &'static str| IpcError::InvalidPrefix {
            prefix: prefix.to_owned(),
            reason,
        };
        if prefix.is_empty() {
            return Err(refuse("it is empty"));
        }
        if prefix.len() > MAX_PREFIX_LEN {
            return Err(refuse("it is longer than 64 bytes"));
        }
        if !prefix
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.' | b'/'))
        {
            return Err(refuse(
                "only ASCII letters, digits, '_', '-', '.' and '/' are allowed",
            ));
        }
        if prefix.starts_with('/') || prefix.ends_with('/') || prefix.contains("//") {
            return Err(refuse("'/' must separate non-empty segments"));
        }
        Ok(Self {
            prefix: prefix.to_owned(),
        })
    }

    /// The prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    fn name(&self, leaf: &str) -> String {
        format!("{}/{leaf}", self.prefix)
    }

    /// Robot to controller: [`crate::JointState`].
    pub fn joint_state(&self) -> String {
        self.name("joint_state")
    }

    /// Controller to robot: [`crate::JointCommand`].
    pub fn joint_command(&self) -> String {
        self.name("joint_command")
    }

    /// Sensor driver to controller: [`crate::WrenchSample`].
    pub fn wrench(&self) -> String {
        self.name("wrench")
    }

    /// Controller to operators and logs: [`crate::ControllerStatus`].
    pub fn status(&self) -> String {
        self.name("status")
    }

    /// Operators to controller: [`crate::OperatorRequest`].
    pub fn request(&self) -> String {
        self.name("request")
    }

    /// Controller to operators: [`crate::OperatorReply`].
    pub fn reply(&self) -> String {
        self.name("reply")
    }

    /// Simulator ground truth: [`crate::SimTruth`].
    pub fn sim_truth(&self) -> String {
        self.name("sim_truth")
    }

    /// Enabling device heartbeat: [`crate::OperatorRequest`] with
    /// [`crate::OperatorAction::Deadman`].
    pub fn deadman(&self) -> String {
        self.name("deadman")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_sit_under_the_prefix() {
        let n = ServiceNames::new("lab2/arm-a").unwrap();
        assert_eq!(n.joint_state(), "lab2/arm-a/joint_state");
        assert_eq!(n.wrench(), "lab2/arm-a/wrench");
        assert_eq!(n.deadman(), "lab2/arm-a/deadman");
        let all = [
            n.joint_state(),
            n.joint_command(),
            n.wrench(),
            n.status(),
            n.request(),
            n.reply(),
            n.sim_truth(),
            n.deadman(),
        ];
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }

    #[test]
    fn bad_prefixes_are_refused() {
        for bad in [
            "",
            "/holder",
            "holder/",
            "a//b",
            "hol der",
            "ü",
            &"x".repeat(65),
        ] {
            assert!(
                matches!(ServiceNames::new(bad), Err(IpcError::InvalidPrefix { .. })),
                "{bad:?} was accepted"
            );
        }
        assert!(ServiceNames::new(&"x".repeat(64)).is_ok());
    }
}
