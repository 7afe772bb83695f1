//! Property test: an inertial with any rpy rotation loads to the tensor whose kinetic energy
//! agrees with the unrotated one, with the rotation built by hand from URDF's definition
//! R = Rz(yaw) Ry(pitch) Rx(roll), independent of the loader's own conversion.

use holder_model::{LoadOptions, load_str};
use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;

fn rx(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

fn ry(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

fn rz(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn rotated_inertial_keeps_kinetic_energy(
        roll in -3.1f64..3.1, pitch in -1.5f64..1.5, yaw in -3.1f64..3.1,
        a in 0.01f64..0.1, b in 0.01f64..0.1, c in 0.01f64..0.1,
        w in prop::array::uniform3(-2.0f64..2.0),
    ) {
        let urdf = format!(
            r#"<robot name="r">
  <link name="base_link"/>
  <link name="link_1"><inertial>
    <origin xyz="0.01 0.02 0.03" rpy="{roll} {pitch} {yaw}"/><mass value="1.5"/>
    <inertia ixx="{a}" ixy="0" ixz="0" iyy="{b}" iyz="0" izz="{c}"/></inertial></link>
  <joint name="joint_1" type="continuous">
    <parent link="base_link"/><child link="link_1"/><axis xyz="0 0 1"/>
    <limit velocity="1" effort="1"/>
  </joint>
</robot>"#
        );
        let opts = LoadOptions {
            tool_frame: "link_1".into(),
            sensor_frame: "link_1".into(),
            tip_frame: "link_1".into(),
            view_frame: "link_1".into(),
            ..LoadOptions::default()
        };
        let m = load_str::<1>(&urdf, &opts).unwrap();
        let loaded = m.chain.joints[0].inertia.inertia;
        let r = rz(yaw) * ry(pitch) * rx(roll);
        // The same angular velocity seen in the inertial frame is R^T w.
        let w = Vector3::from(w);
        let w_inertial = r.transpose() * w;
        let d = Matrix3::from_diagonal(&Vector3::new(a, b, c));
        let energy_link = (w.transpose() * loaded * w)[0];
        let energy_inertial = (w_inertial.transpose() * d * w_inertial)[0];
        prop_assert!((energy_link - energy_inertial).abs() < 1e-12);
        // And the principal moments survive the rotation.
        prop_assert!((loaded.trace() - (a + b + c)).abs() < 1e-12);
        prop_assert!((loaded - loaded.transpose()).abs().max() < 1e-15);
    }
}
