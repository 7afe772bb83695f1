//! One small broken URDF per refusal: each test asserts the error variant and that the message
//! names the offending element (and its line where the loader can locate it).

use holder_model::{LoadOptions, ModelError, joint_count, load_str};

/// A valid two-joint arm with a load cell, a tool, a tip and a view frame.
const GOOD: &str = r#"<?xml version="1.0"?>
<robot name="two_link" xmlns:holder="https://github.com/holder-robotics/holder/urdf">
  <link name="base_link"/>
  <link name="link_1">
    <inertial>
      <origin xyz="0 0 0.1"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <link name="link_2">
    <inertial>
      <origin xyz="0 0 0.1"/>
      <mass value="0.5"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.002"/>
    </inertial>
  </link>
  <link name="ft_sensor"/>
  <link name="tool">
    <inertial>
      <origin xyz="0 0 0.05"/>
      <mass value="0.3"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0001"/>
    </inertial>
  </link>
  <link name="scope_tip"/>
  <link name="view"/>
  <joint name="joint_1" type="revolute">
    <origin xyz="0 0 0.2"/>
    <parent link="base_link"/>
    <child link="link_1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="10"/>
    <holder:armature value="0.2"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <origin xyz="0 0 0.3"/>
    <parent link="link_1"/>
    <child link="link_2"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" velocity="1" effort="10"/>
  </joint>
  <joint name="sensor_mount" type="fixed">
    <origin xyz="0 0 0.2"/>
    <parent link="link_2"/>
    <child link="ft_sensor"/>
  </joint>
  <joint name="tool_mount" type="fixed">
    <origin xyz="0.05 0 0.01"/>
    <parent link="ft_sensor"/>
    <child link="tool"/>
  </joint>
  <joint name="tip_mount" type="fixed">
    <origin xyz="0 0 0.3"/>
    <parent link="tool"/>
    <child link="scope_tip"/>
  </joint>
  <joint name="view_mount" type="fixed">
    <parent link="scope_tip"/>
    <child link="view"/>
  </joint>
</robot>
"#;

/// GOOD with `from` replaced by `to` (exactly once, so a typo in a test cannot pass silently).
fn broken(from: &str, to: &str) -> String {
    assert_eq!(
        GOOD.matches(from).count(),
        1,
        "fixture text `{from}` must be unique"
    );
    GOOD.replace(from, to)
}

/// The 1-based line of the first occurrence of `needle` in `text`.
fn line_of(text: &str, needle: &str) -> u32 {
    let at = text.find(needle).expect("needle in text");
    text[..at].matches('\n').count() as u32 + 1
}

fn err2(text: &str) -> ModelError {
    load_str::<2>(text, &LoadOptions::default()).expect_err("the URDF must be refused")
}

fn assert_names(err: &ModelError, words: &[&str]) {
    let msg = err.to_string();
    for w in words {
        assert!(msg.contains(w), "message `{msg}` should contain `{w}`");
    }
}

#[test]
fn the_fixture_itself_loads() {
    let m = load_str::<2>(GOOD, &LoadOptions::default()).unwrap();
    assert_eq!(m.joint_names, ["joint_1", "joint_2"]);
    assert_eq!(m.chain.joints[0].armature, 0.2);
    assert_eq!(m.chain.joints[1].armature, 0.0);
    assert!((m.tool.tip_offset - 0.3).abs() < 1e-12);
    assert!((m.tool.payload.mass - 0.3).abs() < 1e-12);
}

#[test]
fn malformed_xml() {
    let text = broken("<link name=\"ft_sensor\"/>", "<link name=\"ft_sensor\">");
    let err = err2(&text);
    assert!(matches!(err, ModelError::Xml { .. }), "{err:?}");
    assert_names(&err, &["line"]);
}

#[test]
fn link_with_two_parents() {
    let text = broken(
        "</robot>",
        "<joint name=\"second_parent\" type=\"fixed\"><parent link=\"base_link\"/><child link=\"link_2\"/></joint>\n</robot>",
    );
    let err = err2(&text);
    assert!(matches!(err, ModelError::TwoParents { .. }), "{err:?}");
    let line = line_of(&text, "name=\"second_parent\"");
    assert_names(&err, &["link_2", "second_parent", &format!("line {line}")]);
}

#[test]
fn tool_not_below_base() {
    let text = broken(
        "<link name=\"view\"/>",
        "<link name=\"view\"/>\n  <link name=\"stand\"/>",
    );
    let opts = LoadOptions {
        base_link: "stand".into(),
        ..LoadOptions::default()
    };
    let err = load_str::<2>(&text, &opts).unwrap_err();
    assert!(
        matches!(err, ModelError::ToolNotBelowBase { .. }),
        "{err:?}"
    );
    assert_names(&err, &["tool", "stand"]);
}

#[test]
fn joint_names_a_missing_link() {
    let text = broken("<child link=\"link_2\"/>", "<child link=\"link_9\"/>");
    let err = err2(&text);
    assert!(matches!(err, ModelError::MissingLink { .. }), "{err:?}");
    let line = line_of(&text, "name=\"joint_2\"");
    assert_names(&err, &["link_9", "joint_2", &format!("line {line}")]);
}

#[test]
fn duplicate_link() {
    let text = broken(
        "<link name=\"view\"/>",
        "<link name=\"view\"/>\n  <link name=\"view\"/>",
    );
    let err = err2(&text);
    assert!(matches!(err, ModelError::Duplicate { .. }), "{err:?}");
    let first = line_of(&text, "<link name=\"view\"/>");
    assert_names(
        &err,
        &[
            "link `view`",
            &format!("line {}", first + 1),
            &format!("line {first}"),
        ],
    );
}

#[test]
fn duplicate_joint() {
    let text = broken(
        "</robot>",
        "<joint name=\"tip_mount\" type=\"fixed\"><parent link=\"tool\"/><child link=\"view\"/></joint>\n</robot>",
    );
    let err = err2(&text);
    assert!(matches!(err, ModelError::Duplicate { .. }), "{err:?}");
    assert_names(&err, &["joint `tip_mount`"]);
}

#[test]
fn zero_axis() {
    let text = broken("<axis xyz=\"1 0 0\"/>", "<axis xyz=\"0 0 0\"/>");
    let err = err2(&text);
    assert!(matches!(err, ModelError::ZeroAxis { .. }), "{err:?}");
    let line = line_of(&text, "name=\"joint_2\"");
    assert_names(&err, &["joint_2", &format!("line {line}")]);
}

#[test]
fn lower_above_upper() {
    let text = broken("lower=\"-2\" upper=\"2\"", "lower=\"2\" upper=\"-2\"");
    let err = err2(&text);
    assert!(
        matches!(
            err,
            ModelError::InvertedLimits {
                lower: 2.0,
                upper: -2.0,
                ..
            }
        ),
        "{err:?}"
    );
    assert_names(&err, &["joint_2"]);
}

#[test]
fn moving_joint_without_limit() {
    let text = broken(
        "<limit lower=\"-2\" upper=\"2\" velocity=\"1\" effort=\"10\"/>",
        "",
    );
    let err = err2(&text);
    assert!(matches!(err, ModelError::BadLimit { .. }), "{err:?}");
    assert_names(&err, &["joint_2", "<limit>"]);
}

#[test]
fn non_finite_origin() {
    let text = broken(
        "<origin xyz=\"0 0 0.3\"/>\n    <parent link=\"link_1\"/>",
        "<origin xyz=\"0 0 inf\"/>\n    <parent link=\"link_1\"/>",
    );
    let err = err2(&text);
    assert!(
        matches!(
            err,
            ModelError::NonFinite {
                field: "origin",
                ..
            }
        ),
        "{err:?}"
    );
    assert_names(&err, &["joint_2"]);
}

#[test]
fn non_finite_mass() {
    let text = broken("<mass value=\"0.5\"/>", "<mass value=\"NaN\"/>");
    let err = err2(&text);
    assert!(
        matches!(err, ModelError::NonFinite { field: "mass", .. }),
        "{err:?}"
    );
    assert_names(&err, &["link_2"]);
}

#[test]
fn moving_link_without_inertial() {
    let text = broken(
        r#"<link name="link_1">
    <inertial>
      <origin xyz="0 0 0.1"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>"#,
        "<link name=\"link_1\"/>",
    );
    let err = err2(&text);
    assert!(matches!(err, ModelError::MissingInertial { .. }), "{err:?}");
    let line = line_of(&text, "name=\"link_1\"");
    assert_names(&err, &["link_1", &format!("line {line}")]);
}

#[test]
fn moving_link_with_zero_mass() {
    let text = broken("<mass value=\"0.5\"/>", "<mass value=\"0\"/>");
    let err = err2(&text);
    assert!(matches!(err, ModelError::NonPositiveMass { .. }), "{err:?}");
    assert_names(&err, &["link_2"]);
}

#[test]
fn fixed_link_with_negative_mass() {
    let text = broken("<mass value=\"0.3\"/>", "<mass value=\"-0.3\"/>");
    let err = err2(&text);
    assert!(matches!(err, ModelError::NonPositiveMass { .. }), "{err:?}");
    assert_names(&err, &["link `tool`"]);
}

#[test]
fn inertia_not_positive_definite() {
    // Diagonal entries are positive, but ixy = 0.02 > sqrt(ixx iyy) = 0.01 makes the tensor
    // indefinite (leading 2 x 2 minor 0.0001 - 0.0004 < 0).
    let text = broken(
        "ixx=\"0.01\" ixy=\"0\" ixz=\"0\" iyy=\"0.01\" iyz=\"0\" izz=\"0.01\"",
        "ixx=\"0.01\" ixy=\"0.02\" ixz=\"0\" iyy=\"0.01\" iyz=\"0\" izz=\"0.01\"",
    );
    let err = err2(&text);
    assert!(
        matches!(err, ModelError::NotPositiveDefinite { .. }),
        "{err:?}"
    );
    assert_names(&err, &["link_1"]);
}

#[test]
fn floating_and_planar_joints_refused() {
    for kind in ["floating", "planar"] {
        let text = broken(
            "<joint name=\"joint_2\" type=\"revolute\">",
            &format!("<joint name=\"joint_2\" type=\"{kind}\">"),
        );
        let err = err2(&text);
        assert!(
            matches!(err, ModelError::UnsupportedJointType { .. }),
            "{err:?}"
        );
        assert_names(&err, &["joint_2", kind]);
    }
}

#[test]
fn wrong_joint_count() {
    let err = load_str::<3>(GOOD, &LoadOptions::default()).unwrap_err();
    assert!(
        matches!(
            err,
            ModelError::JointCount {
                expected: 3,
                found: 2,
                ..
            }
        ),
        "{err:?}"
    );
    assert_names(&err, &["joint_1", "joint_2"]);
    assert_eq!(joint_count(GOOD, &LoadOptions::default()).unwrap(), 2);
}

#[test]
fn missing_tool_frames() {
    for (opts, name) in [
        (
            LoadOptions {
                sensor_frame: "load_cell".into(),
                ..LoadOptions::default()
            },
            "load_cell",
        ),
        (
            LoadOptions {
                tip_frame: "tip".into(),
                ..LoadOptions::default()
            },
            "tip",
        ),
        (
            LoadOptions {
                view_frame: "camera".into(),
                ..LoadOptions::default()
            },
            "camera",
        ),
        (
            LoadOptions {
                tool_frame: "shaft".into(),
                ..LoadOptions::default()
            },
            "shaft",
        ),
        (
            LoadOptions {
                flange_frame: "tool0".into(),
                ..LoadOptions::default()
            },
            "tool0",
        ),
    ] {
        let err = load_str::<2>(GOOD, &opts).unwrap_err();
        assert!(matches!(err, ModelError::MissingFrame { .. }), "{err:?}");
        assert_names(&err, &[name]);
    }
}

#[test]
fn tip_off_the_tool_axis() {
    let text = broken(
        "<origin xyz=\"0 0 0.3\"/>\n    <parent link=\"tool\"/>",
        "<origin xyz=\"0.001 0 0.3\"/>\n    <parent link=\"tool\"/>",
    );
    let err = err2(&text);
    assert!(matches!(err, ModelError::TipOffAxis { .. }), "{err:?}");
    assert_names(&err, &["scope_tip"]);
}

#[test]
fn moving_joint_off_the_path() {
    let text = broken(
        "</robot>",
        r#"<link name="finger"><inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link>
  <joint name="finger_joint" type="revolute">
    <parent link="link_1"/><child link="finger"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="1" velocity="1" effort="1"/>
  </joint>
</robot>"#,
    );
    let err = err2(&text);
    assert!(matches!(err, ModelError::OffPath { .. }), "{err:?}");
    let line = line_of(&text, "name=\"finger_joint\"");
    assert_names(&err, &["finger_joint", "finger", &format!("line {line}")]);
}

#[test]
fn sensor_frame_on_an_earlier_link() {
    let opts = LoadOptions {
        sensor_frame: "link_1".into(),
        ..LoadOptions::default()
    };
    let err = load_str::<2>(GOOD, &opts).unwrap_err();
    assert!(
        matches!(err, ModelError::FrameNotOnLastLink { .. }),
        "{err:?}"
    );
    assert_names(&err, &["sensor frame", "link_1", "link_2"]);
}

#[test]
fn tool_not_below_the_sensor() {
    let opts = LoadOptions {
        sensor_frame: "scope_tip".into(),
        ..LoadOptions::default()
    };
    let err = load_str::<2>(GOOD, &opts).unwrap_err();
    assert!(
        matches!(err, ModelError::ToolNotBelowSensor { .. }),
        "{err:?}"
    );
    assert_names(&err, &["tool", "scope_tip"]);
}

#[test]
fn bare_arm_loads_with_one_frame_for_every_role() {
    let opts = LoadOptions {
        tool_frame: "link_2".into(),
        sensor_frame: "link_2".into(),
        tip_frame: "link_2".into(),
        view_frame: "link_2".into(),
        ..LoadOptions::default()
    };
    let m = load_str::<2>(GOOD, &opts).unwrap();
    assert_eq!(m.tool.tip_offset, 0.0);
    // Everything below link_2 (sensor, tool) is the payload: the tool's 0.3 kg.
    assert!((m.tool.payload.mass - 0.3).abs() < 1e-12);
}

#[test]
fn bad_armature() {
    let text = broken(
        "<holder:armature value=\"0.2\"/>",
        "<holder:armature value=\"heavy\"/>",
    );
    let err = err2(&text);
    assert!(matches!(err, ModelError::BadArmature { .. }), "{err:?}");
    let line = line_of(&text, "<holder:armature");
    assert_names(&err, &["joint_1", "heavy", &format!("line {line}")]);
}

#[test]
fn continuous_and_prismatic_joints_load() {
    let text = broken(
        "type=\"revolute\">\n    <origin xyz=\"0 0 0.2\"/>",
        "type=\"continuous\">\n    <origin xyz=\"0 0 0.2\"/>",
    );
    let text = text.replace(
        "<joint name=\"joint_2\" type=\"revolute\">",
        "<joint name=\"joint_2\" type=\"prismatic\">",
    );
    let m = load_str::<2>(&text, &LoadOptions::default()).unwrap();
    assert_eq!(m.chain.joints[0].lower, f64::NEG_INFINITY);
    assert_eq!(m.chain.joints[0].upper, f64::INFINITY);
    assert_eq!(m.chain.joints[1].kind, rcm_core::JointKind::Prismatic);
    assert_eq!(
        (m.chain.joints[1].lower, m.chain.joints[1].upper),
        (-2.0, 2.0)
    );
}

#[test]
fn io_error_names_the_path() {
    let path = std::path::Path::new("/nonexistent/holder/robot.urdf");
    let err = holder_model::load_file::<6>(path, &LoadOptions::default()).unwrap_err();
    assert!(matches!(err, ModelError::Io { .. }), "{err:?}");
    assert_names(&err, &["/nonexistent/holder/robot.urdf"]);
}

#[test]
fn joint_without_child_element() {
    let text = broken("<child link=\"link_2\"/>", "");
    let err = err2(&text);
    assert!(matches!(err, ModelError::MissingElement { .. }), "{err:?}");
    let line = line_of(&text, "name=\"joint_2\"");
    assert_names(
        &err,
        &["joint `joint_2`", "<child", &format!("line {line}")],
    );
}

#[test]
fn inertial_without_mass() {
    let text = broken("<mass value=\"0.5\"/>", "");
    let err = err2(&text);
    assert!(matches!(err, ModelError::MissingElement { .. }), "{err:?}");
    assert_names(&err, &["link `link_2`", "<mass>"]);
}

#[test]
fn nameless_link() {
    let text = broken("<link name=\"view\"/>", "<link/>");
    let err = err2(&text);
    assert!(matches!(err, ModelError::MissingElement { .. }), "{err:?}");
    let line = line_of(&text, "<link/>");
    assert_names(&err, &["<link>", "name", &format!("line {line}")]);
}

#[test]
fn mimic_joint_on_the_path_refused() {
    let text = broken(
        "<limit lower=\"-2\" upper=\"2\" velocity=\"1\" effort=\"10\"/>",
        "<limit lower=\"-2\" upper=\"2\" velocity=\"1\" effort=\"10\"/>\n    <mimic joint=\"joint_1\"/>",
    );
    let err = err2(&text);
    assert!(
        matches!(err, ModelError::UnsupportedJointType { .. }),
        "{err:?}"
    );
    assert_names(&err, &["joint_2", "mimic"]);
}
