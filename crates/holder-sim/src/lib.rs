//! # holder-sim
//!
//! The virtual hardware of the endoscope holder: the arm (a rapier reduced-coordinate multibody
//! built from the robot model) with its industrial servo controller, the patient's body wall at
//! the trocar, the surgeon's hand, and the six-axis load cell between flange and tool.
//!
//! ## Map
//! - [`arm`]: the rapier multibody built from [`rcm_core::Chain`] and [`rcm_core::ToolFrames`].
//! - [`plant`]: what the simulated robot is, as opposed to what the controller believes (mass
//!   and inertia perturbation, joint friction, command delay, encoder quantisation; for an
//!   industrial arm also joint elasticity and backlash, the position interface, kinematic
//!   error and a rotated load cell).
//! - [`servo`]: the drive's joint position and joint torque modes, saturation, command timeout.
//! - [`transmission`]: elastic joints (a motor of their own behind a spring-damper with
//!   backlash; the encoder on the motor).
//! - [`interface`]: the robot's position-streaming interface (setpoints taken at its period and
//!   interpolated).
//! - [`patient`]: the trocar and the abdominal wall acting on the scope shaft.
//! - [`hand`] and [`scenario`]: the surgeon's hand, from the TOML scenarios in `config/scenarios`.
//! - [`loadcell`]: the wrench the sensor feels (ATI convention), with bias, noise, counts and
//!   saturation.
//! - [`sim`]: the fixed-step world that ties them together, and the start pose found from the
//!   model.
//! - [`reference`](mod@reference): the built-in robot, `models/ra605_710.urdf` embedded at compile time and
//!   loaded through holder-model, and the gear ratios a URDF does not carry.
//! - [`process`]: the simulator as a process: joint states and commands over iceoryx2
//!   (holder-msgs), the load cell over RDT/UDP (holder-ft's server), real-time or lockstep.
//!
//! ## Architecture invariants
//! - The simulator never re-implements the core's mathematics: the servo's gravity and inertia
//!   feed-forward come from the controller-side model through [`servo::DriveModel`], and the tests compare
//!   the physics against `rcm_core::dynamics`.
//! - Only [`process`] knows the wire formats (iceoryx2 samples, RDT records); the physics
//!   modules know nothing of them.
//! - A simulation step is a function of (state, command, scenario, seed): the same inputs give
//!   bit-identical joint states and wrenches. Nothing below [`process`] reads the wall clock.
//! - Units are SI throughout: m, rad, s, kg, N, N m.

pub mod arm;
pub mod cli;
pub mod error;
pub mod hand;
pub mod interface;
pub mod loadcell;
pub mod patient;
pub mod plant;
pub mod process;
pub mod reference;
pub mod scenario;
pub mod servo;
pub mod sim;
pub mod transmission;

pub use error::SimError;
