//! The built-in robot: `models/ra605_710.urdf` (the HIWIN RA605-710 with the endoscope tool),
//! embedded at compile time and loaded through holder-model, so that the simulator and its
//! tests run without a file on disk.
//!
//! The URDF is the one source of the model: kinematics, limits, efforts, armature, link
//! inertials, the tool's frames and the payload the load cell carries (`models/README.md` says
//! which figures are HIWIN's and which are estimates). Read them from the loaded
//! [`holder_model::Model`], never from a copy.
//!
//! What the URDF does not carry is here: the drives' gear ratios ([`GEAR_RATIOS`]), which the
//! plant's encoder resolution needs. URDF has no field for a transmission's ratio; the file
//! names the ratios in its header comment, and a test holds the two together.

use holder_model::{LoadOptions, Model, ModelError};

/// The text of `models/ra605_710.urdf`, as it was when this crate was built.
pub const RA605_710_URDF: &str = include_str!("../../../models/ra605_710.urdf");

/// How the simulator names the built-in model in its start line.
pub const RA605_710_NAME: &str = "built-in models/ra605_710.urdf";

/// Gear ratios of the RA605-710's six drives (motor turns per joint turn), as the URDF's
/// header comment and `models/README.md` give them.
pub const GEAR_RATIOS: [f64; 6] = [80.0, 100.0, 80.0, 108.0, 80.0, 50.0];

/// The built-in RA605-710 with the endoscope tool: [`RA605_710_URDF`] loaded with the default
/// link roles (`base_link`, `ft_sensor`, `tool`, `scope_tip`, `view`). The chain's last link
/// carries the tool's links, folded in by the loader; `tool.payload` is what the load cell
/// carries (bracket and scope).
pub fn ra605_710() -> Result<Model<6>, ModelError> {
    holder_model::load_str(RA605_710_URDF, &LoadOptions::default())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_model_is_the_urdf_file_and_loads() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/ra605_710.urdf");
        let on_disk = std::fs::read_to_string(path).unwrap();
        assert_eq!(RA605_710_URDF, on_disk, "rebuild after editing the URDF");
        let model = ra605_710().unwrap();
        assert_eq!(model.joint_names[5], "joint_6");
        assert!(model.has_armature());
    }

    #[test]
    fn the_gear_ratios_are_the_urdfs() {
        let ratios: Vec<String> = GEAR_RATIOS.iter().map(|r| format!("{r}")).collect();
        let named = format!("gear ratios {}", ratios.join("/"));
        assert!(RA605_710_URDF.contains(&named), "the URDF names {named}");
    }
}
