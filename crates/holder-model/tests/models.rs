//! The shipped models load and match the published figures they were written from: the RA605-710
//! joint table, its zero-pose flange position, masses, the tool frames; the 30-degree scope by
//! both routes; the 7-DOF arm.

#![allow(
    clippy::approx_constant,
    reason = "6.2832 rad is the vendor's published limit, written as published"
)]

use std::f64::consts::FRAC_PI_2;
use std::path::PathBuf;

use holder_model::{LoadOptions, Model, joint_count, load_file};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

fn model_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../models")
        .join(name)
}

fn ra605() -> Model<6> {
    load_file::<6>(&model_path("ra605_710.urdf"), &LoadOptions::default()).unwrap()
}

/// The motion of a revolute joint about a unit axis by q rad.
fn revolute(axis: Vector3<f64>, q: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), q),
    )
}

/// The last link's pose, composed by hand: base * (origin_i * motion_i(q_i)) for every joint.
fn last_link<const N: usize>(m: &Model<N>, q: &[f64; N]) -> Isometry3<f64> {
    let mut t = m.chain.base;
    for (joint, &qi) in m.chain.joints.iter().zip(q) {
        t = t * joint.origin * revolute(joint.axis.into_inner(), qi);
    }
    t
}

#[test]
fn ra605_joint_table_matches_the_reference() {
    let m = ra605();
    // (origin xyz, axis, lower, upper, velocity, peak effort, armature) from
    // shared/reference/ra605-710.md and the armature estimates.
    type Row = ([f64; 3], [f64; 3], f64, f64, f64, f64, f64);
    let table: [Row; 6] = [
        (
            [0.0, 0.0, 0.375],
            [0.0, 0.0, 1.0],
            -2.8798,
            2.8798,
            6.2832,
            300.0,
            0.45,
        ),
        (
            [0.0, 0.030, 0.0],
            [1.0, 0.0, 0.0],
            -2.1817,
            1.4835,
            5.0265,
            380.0,
            0.45,
        ),
        (
            [0.0, 0.0, 0.340],
            [1.0, 0.0, 0.0],
            -0.9599,
            3.2289,
            7.3304,
            150.0,
            0.09,
        ),
        (
            [0.0, 0.0, 0.040],
            [0.0, 1.0, 0.0],
            -3.3161,
            3.3161,
            7.7493,
            100.0,
            0.06,
        ),
        (
            [0.0, 0.338, 0.0],
            [1.0, 0.0, 0.0],
            -2.0071,
            2.0071,
            7.8540,
            38.0,
            0.016,
        ),
        (
            [0.0, 0.0865, 0.0],
            [0.0, 1.0, 0.0],
            -6.2832,
            6.2832,
            12.566,
            24.0,
            0.006,
        ),
    ];
    assert_eq!(
        m.joint_names,
        [
            "joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6"
        ]
    );
    assert_eq!(
        m.link_names,
        [
            "base_link",
            "link_1",
            "link_2",
            "link_3",
            "link_4",
            "link_5",
            "link_6"
        ]
    );
    for (joint, (xyz, axis, lower, upper, velocity, effort, armature)) in
        m.chain.joints.iter().zip(table)
    {
        assert_eq!(joint.kind, rcm_core::JointKind::Revolute);
        assert!((joint.origin.translation.vector - Vector3::from(xyz)).norm() < 1e-12);
        assert!(
            joint.origin.rotation.angle() < 1e-12,
            "every joint origin has rpy = 0"
        );
        assert!((joint.axis.into_inner() - Vector3::from(axis)).norm() < 1e-12);
        assert_eq!((joint.lower, joint.upper), (lower, upper));
        assert_eq!(
            (joint.velocity, joint.effort, joint.armature),
            (velocity, effort, armature)
        );
    }
}

#[test]
fn ra605_flange_at_zero_pose() {
    let m = ra605();
    let flange = last_link(&m, &[0.0; 6]) * m.tool.flange;
    let expected = Vector3::new(0.0, 0.030 + 0.338 + 0.0865, 0.375 + 0.340 + 0.040);
    assert!((expected - Vector3::new(0.0, 0.4545, 0.755)).norm() < 1e-12);
    assert!(
        (flange.translation.vector - expected).norm() < 1e-12,
        "{flange}"
    );
    // At the zero pose every frame is parallel to the base: the flange normal is world +y.
    assert!(flange.rotation.angle() < 1e-12);
}

#[test]
fn ra605_masses() {
    let m = ra605();
    let moving: f64 = m.chain.joints.iter().map(|j| j.inertia.mass).sum();
    let robot = 6.5 + 6.0 + 5.5 + 3.5 + 2.0 + 0.8 + 0.2;
    assert!((robot - 24.5f64).abs() < 1e-12);
    let sensor = 0.092;
    let bracket = 0.15;
    let scope = 0.35;
    assert!((m.base_inertia.mass - 6.5).abs() < 1e-12);
    assert!((m.base_inertia.mass + moving - (robot + sensor + bracket + scope)).abs() < 1e-12);
    // The tool is folded into link_6 once: its own 0.2 kg plus sensor, bracket and scope.
    assert!((m.chain.joints[5].inertia.mass - (0.2 + sensor + bracket + scope)).abs() < 1e-12);
    // The sensor carries the bracket and the scope, not its own body.
    assert!((m.tool.payload.mass - (bracket + scope)).abs() < 1e-12);
    // Payload centre of mass in the sensor frame, by hand: bracket 0.15 kg at (0.03125, 0, 0.01),
    // scope 0.35 kg at the clamp (0.07, 0, 0.02) plus 0.045714 m down the shaft.
    let com = (Vector3::new(0.03125, 0.0, 0.01) * bracket
        + Vector3::new(0.07, 0.0, 0.02 + 0.045714) * scope)
        / (bracket + scope);
    assert!(
        (m.tool.payload.com - com).norm() < 1e-9,
        "{}",
        m.tool.payload.com
    );
    // The scope's centre of mass sits about 60 mm past the sensor face.
    assert!((0.055..0.07).contains(&(0.02 + 0.045714)));
}

#[test]
fn ra605_tool_frames() {
    let m = ra605();
    let t = &m.tool;
    // Sensor: 15.7 mm out along the flange normal (link_6 +y), its z along that normal.
    assert!((t.sensor.translation.vector - Vector3::new(0.0, 0.0157, 0.0)).norm() < 1e-12);
    assert!((t.sensor * Vector3::z() - Vector3::y()).norm() < 1e-12);
    assert!((t.sensor * Vector3::x() - Vector3::x()).norm() < 1e-12);
    // Tool: shaft parallel to the sensor z axis, 70 mm sideways, 20 mm past the sensor face.
    let in_sensor = t.sensor.inverse() * t.tool;
    assert!((in_sensor.translation.vector - Vector3::new(0.07, 0.0, 0.02)).norm() < 1e-12);
    assert!(in_sensor.rotation.angle() < 1e-12);
    assert!((t.tip_offset - 0.32).abs() < 1e-12);
    // The straight scope looks along the shaft.
    assert!((t.view * Vector3::z() - t.tool * Vector3::z()).norm() < 1e-12);
    let tip = m.frame("scope_tip").unwrap();
    assert_eq!(tip.link, 6);
    assert!((tip.pose.translation.vector - t.view.translation.vector).norm() < 1e-12);
    // Every URDF link is a frame: 7 robot links and 7 tool links.
    assert_eq!(m.frames.len(), 14);
    assert!(m.frames.iter().filter(|f| f.link == 6).count() == 8);
}

#[test]
fn ra605_start_pose_points_the_scope_down() {
    // The start pose documented in models/README.md: wrist pitched so that
    // q2 + q3 + q5 = -pi/2 puts the flange normal (and the shaft) along world -z.
    let m = ra605();
    let q = [0.0, -0.2, -0.3, 0.0, -FRAC_PI_2 + 0.5, 0.0];
    let last = last_link(&m, &q);
    let tool = last * m.tool.tool;
    let shaft = tool * Vector3::z();
    assert!(
        (shaft - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12,
        "{shaft}"
    );
    let tip = tool * nalgebra::Point3::new(0.0, 0.0, m.tool.tip_offset);
    // The tip position was composed separately (plain rotation matrices about x, the reference
    // table's offsets and the tool geometry): 0.413 m ahead of the base axis, 0.139 m above the
    // base plane, 70 mm to the side.
    assert!((tip.x - 0.07).abs() < 1e-12);
    assert!((tip.y - 0.41335).abs() < 1e-4, "{tip}");
    assert!((tip.z - 0.13908).abs() < 1e-4, "{tip}");
    // Within limits and away from the wrist singularity (q5 = 0).
    for (joint, qi) in m.chain.joints.iter().zip(q) {
        assert!(joint.lower < qi && qi < joint.upper);
    }
    assert!(q[4].abs() > 0.5);
}

#[test]
fn thirty_degree_scope_by_file_and_by_option_agree() {
    let from_file =
        load_file::<6>(&model_path("ra605_710_30deg.urdf"), &LoadOptions::default()).unwrap();
    let angle = 30f64.to_radians();
    let by_option = load_file::<6>(
        &model_path("ra605_710.urdf"),
        &LoadOptions {
            view_angle: Some(angle),
            ..LoadOptions::default()
        },
    )
    .unwrap();
    let a = from_file.tool.view;
    let b = by_option.tool.view;
    assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
    assert!(a.rotation.angle_to(&b.rotation) < 1e-12);
    // In the tool frame the line of sight is turned 30 degrees about tool x, toward tool -y.
    let sight = from_file.tool.tool.inverse() * (a * Vector3::z());
    assert!(
        (sight - Vector3::new(0.0, -0.5, 0.75f64.sqrt())).norm() < 1e-12,
        "{sight}"
    );
    // And the option turns the 30-degree file back into a straight scope.
    let straight = load_file::<6>(
        &model_path("ra605_710_30deg.urdf"),
        &LoadOptions {
            view_angle: Some(0.0),
            ..LoadOptions::default()
        },
    )
    .unwrap();
    assert!(
        straight
            .tool
            .view
            .rotation
            .angle_to(&ra605().tool.view.rotation)
            < 1e-12
    );
    // Nothing else differs.
    assert_eq!(from_file.chain, ra605().chain);
    assert_eq!(from_file.tool.payload, ra605().tool.payload);
}

#[test]
fn arm7_loads_with_seven_joints() {
    let path = model_path("arm7.urdf");
    let text = std::fs::read_to_string(&path).unwrap();
    assert_eq!(joint_count(&text, &LoadOptions::default()).unwrap(), 7);
    let m = load_file::<7>(&path, &LoadOptions::default()).unwrap();
    let axes = [
        Vector3::z(),
        Vector3::y(),
        Vector3::z(),
        -Vector3::y(),
        Vector3::z(),
        Vector3::y(),
        Vector3::z(),
    ];
    for (joint, axis) in m.chain.joints.iter().zip(axes) {
        assert!((joint.axis.into_inner() - axis).norm() < 1e-12);
        assert_eq!(joint.armature, 0.0, "arm7 declares no armature");
    }
    // Published segment lengths: d_bs + d_se + d_ew + d_wf straight up at the zero pose.
    let flange = last_link(&m, &[0.0; 7]) * m.tool.flange;
    let height = 0.36 + 0.42 + 0.40 + 0.126;
    assert!((flange.translation.vector - Vector3::new(0.0, 0.0, height)).norm() < 1e-12);
    let limits_deg = [170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0f64];
    for (joint, deg) in m.chain.joints.iter().zip(limits_deg) {
        assert!((joint.upper - deg.to_radians()).abs() < 1e-4);
        assert!((joint.lower + deg.to_radians()).abs() < 1e-4);
    }
    // The same tool: 0.5 kg on the sensor, 0.32 m shaft.
    assert!((m.tool.payload.mass - 0.5).abs() < 1e-12);
    assert!((m.tool.tip_offset - 0.32).abs() < 1e-12);
    assert!((m.tool.sensor * Vector3::z() - Vector3::z()).norm() < 1e-12);
    assert!(joint_count(&text, &LoadOptions::default()).is_ok());
    assert!(load_file::<6>(&path, &LoadOptions::default()).is_err());
}

#[test]
fn urdf_rs_reads_every_model_with_the_extension() {
    for name in ["ra605_710.urdf", "ra605_710_30deg.urdf", "arm7.urdf"] {
        let robot = urdf_rs::read_file(model_path(name)).unwrap();
        assert_eq!(robot.links.len(), if name == "arm7.urdf" { 15 } else { 14 });
        assert!(robot.links.iter().any(|l| l.name == "scope_tip"));
    }
}

#[test]
fn ra605_gravity_torques_at_zero_pose_match_a_hand_sum() {
    // G = dV/dq at q = 0. For a joint about +x through the point (y0, z0), a mass m at height
    // z and forward offset y rises by (y - y0) per radian, so G = g sum m (y - y0); about +y,
    // a mass at lateral offset x falls by x per radian, so G = -g sum m x.
    // World centres of mass at q = 0 (every frame parallel to the base):
    //   link_3 y = 0.03 + 0.03, link_4 y = 0.03 + 0.18, link_5 y = 0.368 + 0.03,
    //   link_6 y = 0.4545 - 0.008, sensor body y = 0.4545 + 0.0157 - 0.00785,
    //   bracket y = 0.4702 + 0.01 (x = 0.03125), scope y = 0.4702 + 0.065714 (x = 0.07);
    //   link_2's centre of mass lies on joint 2's axis line (y = 0.03).
    let g = rcm_core::chain::STANDARD_GRAVITY;
    let masses_y = [
        (3.5, 0.06),
        (2.0, 0.21),
        (0.8, 0.398),
        (0.2, 0.4465),
        (0.092, 0.46235),
        (0.15, 0.4802),
        (0.35, 0.535914),
    ];
    let about = |y0: f64, from: usize| -> f64 {
        g * masses_y[from..]
            .iter()
            .map(|(m, y)| m * (y - y0))
            .sum::<f64>()
    };
    let g2 = about(0.03, 0);
    let g5 = about(0.368, 2);
    let g4 = -g * (0.15 * 0.03125 + 0.35 * 0.07);
    let m = ra605();
    let tau = rcm_core::dynamics::gravity(&m.chain, &nalgebra::SVector::<f64, 6>::zeros());
    let hand = [0.0, g2, g2, g4, g5, g4];
    for (i, (t, h)) in tau.iter().zip(hand).enumerate() {
        assert!((t - h).abs() < 1e-4, "joint {}: {t} vs {h}", i + 1);
    }
    // About 11 N m on joint 2: well within the drive (380 N m peak, 127 N m rated).
    assert!((10.0..12.0).contains(&g2));
}

#[test]
fn rcm_core_forward_kinematics_agrees_with_the_hand_composition() {
    // The RA605 start pose and the arm7 start pose, through rcm-core's FK and by hand.
    let m = ra605();
    let q = [0.0, -0.2, -0.3, 0.0, -FRAC_PI_2 + 0.5, 0.0];
    let fk = rcm_core::kinematics::forward(&m.chain, &nalgebra::SVector::from(q));
    let by_hand = last_link(&m, &q) * m.tool.tool;
    let by_core = fk.frame(&m.tool.tool);
    assert!((by_hand.translation.vector - by_core.translation.vector).norm() < 1e-12);
    assert!(by_hand.rotation.angle_to(&by_core.rotation) < 1e-12);
}

#[test]
fn arm7_start_pose_points_the_scope_down() {
    // The arm7 start pose documented in models/README.md: the y-axis joints 2, 4 (about -y)
    // and 6 turn the flange by q2 - q4 + q6 = pi about y, so the shaft points along world -z.
    let m = load_file::<7>(&model_path("arm7.urdf"), &LoadOptions::default()).unwrap();
    let q = [0.0, 0.3, 0.0, -1.7, 0.0, std::f64::consts::PI - 2.0, 0.0];
    let tool = last_link(&m, &q) * m.tool.tool;
    assert!((tool * Vector3::z() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    let tip = tool * nalgebra::Point3::new(0.0, 0.0, m.tool.tip_offset);
    // Composed separately with plain rotation matrices about y: tip at (0.4178, 0, 0.1131) m.
    assert!(
        (tip.coords - Vector3::new(0.41784, 0.0, 0.11308)).norm() < 1e-4,
        "{tip}"
    );
    for (joint, qi) in m.chain.joints.iter().zip(q) {
        assert!(joint.lower < qi && qi < joint.upper);
    }
}
