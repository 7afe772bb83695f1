//! The arm's servo controller, as an industrial drive behaves: joint position mode (its own PD
//! loop with gravity feed-forward from the controller-side model and velocity feed-forward) and
//! joint torque mode (the commanded torques), torque saturation at each drive's peak (the URDF
//! effort), and a command timeout after which the arm brakes and holds.
//!
//! "Brake and hold" here is a stiff position hold at the position where the timeout struck, with
//! the brakes flag raised in the joint state; it releases when a new command arrives. Before the
//! first command the servo holds its start position (a powered robot holding still), brakes off.
//! Velocity saturation at the URDF limits is applied by the world after each physics step.

use nalgebra::SVector;
use rcm_core::Chain;
use serde::Deserialize;

/// A joint command as the drive receives it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command<const N: usize> {
    /// Track joint positions `q` (rad) with velocity feed-forward `qd` (rad/s).
    Position {
        /// Position reference, rad.
        q: [f64; N],
        /// Velocity feed-forward, rad/s.
        qd: [f64; N],
    },
    /// Apply joint torques, N m (before saturation).
    Torque {
        /// Torque command, N m.
        tau: [f64; N],
    },
}

/// The gravity torque the servo believes in (its feed-forward), from the controller's model.
pub trait GravityModel<const N: usize> {
    /// Torques that hold the arm still at `q` (rad), N m.
    fn gravity(&self, q: &[f64; N]) -> [f64; N];
}

/// Gravity feed-forward from a model chain through `rcm_core::dynamics::gravity`.
#[derive(Clone, Copy, Debug)]
pub struct ModelGravity<const N: usize> {
    /// The model, with the tool payload folded into the last link.
    pub chain: Chain<N>,
}

impl<const N: usize> GravityModel<N> for ModelGravity<N> {
    fn gravity(&self, q: &[f64; N]) -> [f64; N] {
        rcm_core::dynamics::gravity(&self.chain, &SVector::from(*q)).into()
    }
}

/// Servo gains and the command timeout.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ServoConfig {
    /// Position-mode stiffness per joint, N m/rad.
    pub kp: [f64; 6],
    /// Position-mode damping per joint, N m s/rad.
    pub kd: [f64; 6],
    /// Brake-and-hold stiffness per joint, N m/rad.
    pub hold_kp: [f64; 6],
    /// Brake-and-hold damping per joint, N m s/rad.
    pub hold_kd: [f64; 6],
    /// Time without a command after which the arm brakes, s.
    pub timeout: f64,
}

impl Default for ServoConfig {
    fn default() -> Self {
        // About 20 Hz closed-loop bandwidth on the main axes with their reflected rotor inertia,
        // well damped, and stable at 1 kHz with two steps of torque delay on the wrist.
        Self {
            kp: [20000.0, 20000.0, 8000.0, 2000.0, 600.0, 150.0],
            kd: [300.0, 300.0, 100.0, 20.0, 6.0, 1.5],
            hold_kp: [40000.0, 40000.0, 16000.0, 3000.0, 900.0, 200.0],
            hold_kd: [400.0, 400.0, 140.0, 25.0, 8.0, 2.0],
            timeout: 0.1,
        }
    }
}

/// What the servo did this step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServoOutput<const N: usize> {
    /// Torque the drives deliver after saturation, N m.
    pub tau: [f64; N],
    /// Which drives saturated.
    pub saturated: [bool; N],
    /// The brakes are on (command timeout).
    pub braked: bool,
}

/// The drive controller's state.
#[derive(Clone, Debug)]
pub struct Servo<const N: usize> {
    config: ServoConfig,
    effort: [f64; N],
    command: Option<Command<N>>,
    last_command_time: f64,
    hold: [f64; N],
    braked: bool,
}

impl<const N: usize> Servo<N> {
    /// A servo holding `q0` (rad), with drive peaks `effort` (N m).
    pub fn new(config: ServoConfig, effort: [f64; N], q0: [f64; N]) -> Self {
        Self {
            config,
            effort,
            command: None,
            last_command_time: 0.0,
            hold: q0,
            braked: false,
        }
    }

    /// Receives a command at time `t` (s); a command releases the brakes.
    pub fn command(&mut self, t: f64, command: Command<N>) {
        self.command = Some(command);
        self.last_command_time = t;
        self.braked = false;
    }

    /// Whether the brakes are on.
    pub fn braked(&self) -> bool {
        self.braked
    }

    /// The drive torque at time `t` (s) from the measured positions `q` (rad) and speeds `qd`
    /// (rad/s), with the model's gravity torque `g` (N m).
    pub fn update(&mut self, t: f64, q: &[f64; N], qd: &[f64; N], g: &[f64; N]) -> ServoOutput<N> {
        let timed_out = self.command.is_some() && t - self.last_command_time > self.config.timeout;
        if timed_out && !self.braked {
            self.braked = true;
            self.hold = *q;
        }
        let gain = |v: &[f64; 6], i: usize| v.get(i).copied().unwrap_or(0.0);
        let mut tau = [0.0; N];
        match (self.braked, self.command) {
            (false, Some(Command::Torque { tau: cmd })) => tau = cmd,
            (false, Some(Command::Position { q: qr, qd: vr })) => {
                for i in 0..N {
                    tau[i] = g[i]
                        + gain(&self.config.kp, i) * (qr[i] - q[i])
                        + gain(&self.config.kd, i) * (vr[i] - qd[i]);
                }
            }
            (braked, _) => {
                let (kp, kd) = if braked {
                    (&self.config.hold_kp, &self.config.hold_kd)
                } else {
                    (&self.config.kp, &self.config.kd)
                };
                for i in 0..N {
                    tau[i] = g[i] + gain(kp, i) * (self.hold[i] - q[i]) - gain(kd, i) * qd[i];
                }
            }
        }
        let mut saturated = [false; N];
        for i in 0..N {
            let limit = self.effort[i].abs();
            if !tau[i].is_finite() {
                // A non-finite command is refused: the drive delivers nothing on that axis.
                tau[i] = 0.0;
                saturated[i] = true;
            } else if tau[i].abs() > limit {
                tau[i] = tau[i].clamp(-limit, limit);
                saturated[i] = true;
            }
        }
        ServoOutput {
            tau,
            saturated,
            braked: self.braked,
        }
    }
}
