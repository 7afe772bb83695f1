//! Loads a robot and its endoscope tool from URDF into rcm-core's serial [`Chain`] and
//! [`ToolFrames`].
//!
//! The loader takes the serial path from a base link to a named tool frame, folds every link that
//! hangs on a fixed joint into the moving link that carries it (inertials combined by the
//! parallel-axis theorem, inertial-origin rotations applied), and turns revolute, continuous
//! (infinite limits) and prismatic joints into rcm-core joints. It refuses, with a typed
//! [`ModelError`] that names the element and its line, everything a serial chain cannot use.
//!
//! Conventions are rcm-core's (see `rcm_core::chain`): the world frame is the base link's frame,
//! lengths in m, angles in rad, masses in kg, inertias in kg m^2, torques in N m.
//!
//! The reflected rotor inertia of each drive comes from the project's URDF extension
//! `<holder:armature value="..."/>` inside a `<joint>`, with
//! `xmlns:holder="https://github.com/holder-robotics/holder/urdf"` on `<robot>`; a joint without
//! it has armature 0.
//!
//! A robot without a sensor or a camera loads by naming one frame for several roles: for a bare
//! arm, `tool_frame`, `sensor_frame`, `tip_frame` and `view_frame` may all name the last link.
//!
//! ```
//! use holder_model::{LoadOptions, load_file};
//! let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/ra605_710.urdf");
//! let model = load_file::<6>(path.as_ref(), &LoadOptions::default())?;
//! assert_eq!(model.joint_names[1], "joint_2");
//! assert!((model.tool.tip_offset - 0.32).abs() < 1e-12);
//! # Ok::<(), holder_model::ModelError>(())
//! ```
//!
//! Architecture invariant: this crate knows URDF and rcm-core's model types, nothing of IPC,
//! logging or control.

mod assemble;
mod chain;
mod checks;
mod error;
mod raw;

use std::path::Path;

use nalgebra::Isometry3;
use rcm_core::{Chain, Inertia, ToolFrames};

pub use chain::urdf_pose;
pub use error::{ElementKind, Line, ModelError};
pub use raw::HOLDER_URDF_NAMESPACE;
/// The URDF parser this crate uses, for callers that read geometry from [`Model::urdf`].
pub use urdf_rs;

/// Which URDF links play which role. Build it with [`LoadOptions::default`] and change fields.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadOptions {
    /// The chain's base link (link 0, the world frame). Default `base_link`.
    pub base_link: String,
    /// The tool frame: origin on the shaft, z along the shaft into the patient. Default `tool`.
    pub tool_frame: String,
    /// The load cell's measuring frame. Default `ft_sensor`. Every link below it is the
    /// payload the sensor carries; the sensor link's own inertial counts on the robot side.
    pub sensor_frame: String,
    /// The robot flange. Empty (the default) means: a link named `flange`, else one named
    /// `tool0`, attached to the last link; else the last moving link's origin.
    pub flange_frame: String,
    /// The scope tip, on the tool's z axis. Default `scope_tip`.
    pub tip_frame: String,
    /// The camera's line of sight at the tip. Default `view`.
    pub view_frame: String,
    /// If set, the view frame's orientation is replaced by the tool's turned by this angle about
    /// the tool x axis, rad (0 for a straight scope, 30 degrees for a 30-degree scope); its
    /// position stays where the URDF puts the view frame.
    pub view_angle: Option<f64>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            base_link: "base_link".to_owned(),
            tool_frame: "tool".to_owned(),
            sensor_frame: "ft_sensor".to_owned(),
            flange_frame: String::new(),
            tip_frame: "scope_tip".to_owned(),
            view_frame: "view".to_owned(),
            view_angle: None,
        }
    }
}

/// One URDF link as a frame rigidly attached to a link of the chain.
#[derive(Clone, Debug, PartialEq)]
pub struct NamedFrame {
    /// The URDF link's name.
    pub name: String,
    /// The chain link it is rigidly attached to, 0 (base) ..= N.
    pub link: usize,
    /// Its pose in that chain link's frame, m.
    pub pose: Isometry3<f64>,
}

/// A loaded robot: the chain, its tool frames and the names that go with them.
#[derive(Clone, Debug)]
pub struct Model<const N: usize> {
    /// The serial chain (base pose identity: the base link is the world frame).
    pub chain: Chain<N>,
    /// Flange, sensor, tool, view frames in the last link's frame, tip offset and payload.
    pub tool: ToolFrames,
    /// Names of the N moving joints, base first.
    pub joint_names: Vec<String>,
    /// Names of the N + 1 chain links: the base link, then the link each joint moves.
    pub link_names: Vec<String>,
    /// Every URDF link, in file order, with the chain link it is attached to.
    pub frames: Vec<NamedFrame>,
    /// Everything rigidly attached to the base link, in the base frame. The chain's dynamics do
    /// not use it; it completes the robot's total mass.
    pub base_inertia: Inertia,
    /// The URDF source text.
    pub urdf: String,
}

impl<const N: usize> Model<N> {
    /// The frame of the URDF link `name`, if the model has one.
    pub fn frame(&self, name: &str) -> Option<&NamedFrame> {
        self.frames.iter().find(|f| f.name == name)
    }

    /// Whether any joint has a non-zero reflected rotor inertia (armature).
    pub fn has_armature(&self) -> bool {
        self.chain.joints.iter().any(|j| j.armature != 0.0)
    }
}

/// Loads a URDF text into a chain of exactly N moving joints.
pub fn load_str<const N: usize>(urdf: &str, opts: &LoadOptions) -> Result<Model<N>, ModelError> {
    let loaded = assemble::analyse(urdf, opts)?;
    let joints: [rcm_core::Joint; N] =
        loaded
            .joints
            .as_slice()
            .try_into()
            .map_err(|_| ModelError::JointCount {
                expected: N,
                found: loaded.joints.len(),
                joints: loaded.joint_names.join(", "),
            })?;
    Ok(Model {
        chain: Chain {
            base: Isometry3::identity(),
            joints,
            gravity: nalgebra::Vector3::new(0.0, 0.0, -rcm_core::chain::STANDARD_GRAVITY),
        },
        tool: loaded.tool,
        joint_names: loaded.joint_names,
        link_names: loaded.link_names,
        frames: loaded.frames,
        base_inertia: loaded.base_inertia,
        urdf: urdf.to_owned(),
    })
}

/// Reads and loads a URDF file; see [`load_str`].
pub fn load_file<const N: usize>(path: &Path, opts: &LoadOptions) -> Result<Model<N>, ModelError> {
    let text = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
        path: path.to_owned(),
        source,
    })?;
    load_str(&text, opts)
}

/// The number of moving joints on the path from the base link to the tool frame, so that a
/// program can pick N at run time before calling [`load_str`]. Checks the structure and the
/// joints, not the tool frames.
pub fn joint_count(urdf: &str, opts: &LoadOptions) -> Result<usize, ModelError> {
    Ok(chain::structure(urdf, opts)?.moving_joints())
}
