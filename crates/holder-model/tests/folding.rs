//! Inertial origins with rotations and fixed links folded into the moving link that carries
//! them, checked against tensors and parallel-axis sums worked out by hand.

use holder_model::{LoadOptions, Model, load_str};
use nalgebra::{Matrix3, Vector3};

/// A one-joint arm whose moving link carries `inertial` (an `<inertial>` element's contents).
fn one_link(inertial: &str) -> String {
    format!(
        r#"<robot name="one">
  <link name="base_link"/>
  <link name="link_1"><inertial>{inertial}</inertial></link>
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/><child link="link_1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/>
  </joint>
</robot>"#
    )
}

/// Every tool role on one link, for arms without a tool.
fn bare(link: &str) -> LoadOptions {
    LoadOptions {
        tool_frame: link.into(),
        sensor_frame: link.into(),
        tip_frame: link.into(),
        view_frame: link.into(),
        ..LoadOptions::default()
    }
}

fn load1(inertial: &str) -> Model<1> {
    load_str::<1>(&one_link(inertial), &bare("link_1")).unwrap()
}

fn close(a: &Matrix3<f64>, b: &Matrix3<f64>) -> bool {
    (a - b).abs().max() < 1e-12
}

#[test]
fn yaw_rotated_inertial_equals_the_rotated_tensor() {
    // diag(a, b, c) turned 30 degrees about z: Ixx = a c^2 + b s^2, Iyy = a s^2 + b c^2,
    // Ixy = (a - b) c s, with c^2 = 3/4, s^2 = 1/4, c s = sqrt(3)/4.
    let (a, b, c) = (0.01, 0.04, 0.02);
    let cs = 3f64.sqrt() / 4.0;
    let hand = Matrix3::new(
        a * 0.75 + b * 0.25,
        (a - b) * cs,
        0.0,
        (a - b) * cs,
        a * 0.25 + b * 0.75,
        0.0,
        0.0,
        0.0,
        c,
    );
    let rotated = load1(&format!(
        r#"<origin xyz="0.1 0.2 0.3" rpy="0 0 {}"/><mass value="2"/>
           <inertia ixx="{a}" ixy="0" ixz="0" iyy="{b}" iyz="0" izz="{c}"/>"#,
        30f64.to_radians()
    ));
    let plain = load1(&format!(
        r#"<origin xyz="0.1 0.2 0.3"/><mass value="2"/>
           <inertia ixx="{}" ixy="{}" ixz="0" iyy="{}" iyz="0" izz="{c}"/>"#,
        hand[(0, 0)],
        hand[(0, 1)],
        hand[(1, 1)]
    ));
    let r = rotated.chain.joints[0].inertia;
    let p = plain.chain.joints[0].inertia;
    assert!(close(&r.inertia, &hand), "{}", r.inertia);
    assert!(close(&p.inertia, &hand), "{}", p.inertia);
    assert!((r.com - Vector3::new(0.1, 0.2, 0.3)).norm() < 1e-12);
    assert_eq!(r.mass, 2.0);
}

#[test]
fn roll_then_yaw_applies_in_urdf_order() {
    // rpy = (pi/2, 0, pi/2) is R = Rz(pi/2) Rx(pi/2): Rx(pi/2) turns diag(a, b, c) into
    // diag(a, c, b), then Rz(pi/2) swaps x and y: diag(c, a, b). The other order would give
    // diag(b, c, a).
    let (a, b, c) = (0.01, 0.04, 0.02);
    let m = load1(&format!(
        r#"<origin rpy="1.5707963267948966 0 1.5707963267948966"/><mass value="1"/>
           <inertia ixx="{a}" ixy="0" ixz="0" iyy="{b}" iyz="0" izz="{c}"/>"#
    ));
    let hand = Matrix3::from_diagonal(&Vector3::new(c, a, b));
    assert!(
        close(&m.chain.joints[0].inertia.inertia, &hand),
        "{}",
        m.chain.joints[0].inertia.inertia
    );
}

#[test]
fn fixed_links_in_the_middle_fold_into_the_moving_link() {
    let urdf = r#"<robot name="folded">
  <link name="base_link"/>
  <link name="link_1"><inertial>
    <origin xyz="0 0 0.1"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial></link>
  <link name="elbow_block"><inertial>
    <origin xyz="0.1 0 0"/><mass value="2"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.006"/></inertial></link>
  <link name="cover"><inertial>
    <mass value="0.5"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <link name="link_2"><inertial>
    <origin xyz="0 0 0.1"/><mass value="0.5"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0005"/></inertial></link>
  <joint name="joint_1" type="revolute">
    <origin xyz="0 0 0.1"/>
    <parent link="base_link"/><child link="link_1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/>
  </joint>
  <joint name="block_mount" type="fixed">
    <origin xyz="0 0.2 0.3" rpy="0 0 1.5707963267948966"/>
    <parent link="link_1"/><child link="elbow_block"/>
  </joint>
  <joint name="cover_mount" type="fixed">
    <origin xyz="0 0 0.05"/>
    <parent link="elbow_block"/><child link="cover"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <origin xyz="0 0 0.1"/>
    <parent link="elbow_block"/><child link="link_2"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/>
  </joint>
</robot>"#;
    let m = load_str::<2>(urdf, &bare("link_2")).unwrap();

    // In link_1's frame: link_1 1 kg at (0, 0, 0.1), diag(0.01, 0.01, 0.005);
    // elbow_block 2 kg at (0, 0.2, 0.3) + Rz(90)(0.1, 0, 0) = (0, 0.3, 0.3), its tensor turned
    // to diag(0.004, 0.002, 0.006); cover 0.5 kg point mass at (0, 0.2, 0.35).
    // Total 3.5 kg, centre of mass (0, 0.7/3.5, 0.875/3.5) = (0, 0.2, 0.25).
    // Offsets from it: d1 = (0, -0.2, -0.15), d2 = (0, 0.1, 0.05), d3 = (0, 0, 0.1).
    // Ixx = 0.014 + 1(0.04 + 0.0225) + 2(0.01 + 0.0025) + 0.5(0.01) = 0.1065
    // Iyy = 0.012 + 1(0.0225) + 2(0.0025) + 0.5(0.01) = 0.0445
    // Izz = 0.011 + 1(0.04) + 2(0.01) + 0 = 0.071
    // Iyz = -(1(-0.2)(-0.15) + 2(0.1)(0.05) + 0) = -0.04; Ixy = Ixz = 0.
    let hand = Matrix3::new(0.1065, 0.0, 0.0, 0.0, 0.0445, -0.04, 0.0, -0.04, 0.071);
    let link1 = m.chain.joints[0].inertia;
    assert!((link1.mass - 3.5).abs() < 1e-12);
    assert!(
        (link1.com - Vector3::new(0.0, 0.2, 0.25)).norm() < 1e-12,
        "{}",
        link1.com
    );
    assert!(close(&link1.inertia, &hand), "{}", link1.inertia);

    // joint_2's origin in link_1: (0, 0.2, 0.3) + Rz(90)(0, 0, 0.1), turned by Rz(90).
    let origin = m.chain.joints[1].origin;
    assert!((origin.translation.vector - Vector3::new(0.0, 0.2, 0.4)).norm() < 1e-12);
    assert!((origin * Vector3::x() - Vector3::y()).norm() < 1e-12);
    // link_2 carries only itself.
    assert!((m.chain.joints[1].inertia.mass - 0.5).abs() < 1e-12);
    assert_eq!(m.link_names, ["base_link", "link_1", "link_2"]);
    let cover = m.frame("cover").unwrap();
    assert_eq!(cover.link, 1);
    assert!((cover.pose.translation.vector - Vector3::new(0.0, 0.2, 0.35)).norm() < 1e-12);
}

#[test]
fn links_above_the_base_attach_to_the_base() {
    // A world link above base_link by a fixed joint: it is a frame on link 0 at the inverse
    // offset, and its mass counts in the base inertia, not in the chain.
    let urdf = one_link(
        r#"<mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>"#,
    )
    .replace(
        "</robot>",
        r#"<link name="stand"><inertial><mass value="10"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="stand_mount" type="fixed"><origin xyz="0 0 0.8"/><parent link="stand"/><child link="base_link"/></joint>
</robot>"#,
    );
    let m = load_str::<1>(&urdf, &bare("link_1")).unwrap();
    let stand = m.frame("stand").unwrap();
    assert_eq!(stand.link, 0);
    assert!((stand.pose.translation.vector - Vector3::new(0.0, 0.0, -0.8)).norm() < 1e-12);
    assert!((m.base_inertia.mass - 10.0).abs() < 1e-12);
    assert!((m.chain.joints[0].inertia.mass - 1.0).abs() < 1e-12);
}
