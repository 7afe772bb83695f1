//! From the checked structure to rcm-core's types: inertias folded into their chain links, the
//! joints, and the tool frames with the tip offset and the sensor's payload.

use nalgebra::{Isometry3, Unit, UnitQuaternion, Vector3};
use rcm_core::{Inertia, Joint, JointKind, ToolFrames};
use urdf_rs::JointType;

use crate::chain::{Structure, link_inertia, structure, urdf_pose};
use crate::error::ModelError;
use crate::{LoadOptions, NamedFrame};

/// How far the tip may sit off the tool's z axis, m.
const TIP_AXIS_TOLERANCE: f64 = 1e-9;

/// Everything `load_str` needs, with a run-time joint count.
pub(crate) struct Analysis {
    pub joints: Vec<Joint>,
    pub joint_names: Vec<String>,
    pub link_names: Vec<String>,
    pub frames: Vec<NamedFrame>,
    pub tool: ToolFrames,
    pub base_inertia: Inertia,
}

/// The whole load: structure, folded inertias, joints and tool frames.
pub(crate) fn analyse(text: &str, opts: &LoadOptions) -> Result<Analysis, ModelError> {
    let s = structure(text, opts)?;
    let robot = &s.robot;
    let n = s.moving.len();

    // Fold every link's inertial into the chain link it is attached to.
    let mut folded = vec![Inertia::zero(); n + 1];
    for (i, link) in robot.links.iter().enumerate() {
        let (k, at) = s.attach[i];
        folded[k] = folded[k].combined(&link_inertia(link).transformed(&at));
    }

    let mut joints = Vec::with_capacity(n);
    let mut joint_names = Vec::with_capacity(n);
    let mut link_names = vec![opts.base_link.clone()];
    for (k, &j) in s.moving.iter().enumerate() {
        let joint = &robot.joints[j];
        let (_, parent_pose) = s.attach[s.link_index[&joint.parent.link]];
        let continuous = joint.joint_type == JointType::Continuous;
        joints.push(Joint {
            kind: if joint.joint_type == JointType::Prismatic {
                JointKind::Prismatic
            } else {
                JointKind::Revolute
            },
            origin: parent_pose * urdf_pose(&joint.origin),
            axis: Unit::new_normalize(Vector3::from(joint.axis.xyz.0)),
            lower: if continuous {
                f64::NEG_INFINITY
            } else {
                joint.limit.lower
            },
            upper: if continuous {
                f64::INFINITY
            } else {
                joint.limit.upper
            },
            velocity: joint.limit.velocity,
            effort: joint.limit.effort,
            armature: s
                .raw
                .joints
                .get(&joint.name)
                .and_then(|j| j.armature)
                .unwrap_or(0.0),
            inertia: folded[k + 1],
        });
        joint_names.push(joint.name.clone());
        link_names.push(joint.child.link.clone());
    }

    let frames = robot
        .links
        .iter()
        .zip(&s.attach)
        .map(|(link, &(k, at))| NamedFrame {
            name: link.name.clone(),
            link: k,
            pose: at,
        })
        .collect();
    let tool = tool_frames(&s, opts, &link_names)?;
    Ok(Analysis {
        joints,
        joint_names,
        link_names,
        frames,
        tool,
        base_inertia: folded[0],
    })
}

/// The tool frames on the last link, the tip offset and the sensor's payload.
fn tool_frames(
    s: &Structure,
    opts: &LoadOptions,
    link_names: &[String],
) -> Result<ToolFrames, ModelError> {
    let n = s.moving.len();
    let last = &link_names[n];
    let on_last = |role: &'static str, name: &str| -> Result<(usize, Isometry3<f64>), ModelError> {
        let i = s
            .link_index
            .get(name)
            .copied()
            .ok_or_else(|| ModelError::MissingFrame {
                role,
                name: name.to_owned(),
            })?;
        let (k, at) = s.attach[i];
        if k != n {
            return Err(ModelError::FrameNotOnLastLink {
                role,
                name: name.to_owned(),
                link: link_names[k].clone(),
                last: last.clone(),
            });
        }
        Ok((i, at))
    };

    let (tool_i, tool) = on_last("tool frame", &opts.tool_frame)?;
    let (sensor_i, sensor) = on_last("sensor frame", &opts.sensor_frame)?;
    let (_, tip) = on_last("tip frame", &opts.tip_frame)?;
    let (_, mut view) = on_last("view frame", &opts.view_frame)?;
    let flange = if opts.flange_frame.is_empty() {
        ["flange", "tool0"]
            .iter()
            .find_map(|name| {
                let i = *s.link_index.get(*name)?;
                let (k, at) = s.attach[i];
                (k == n).then_some(at)
            })
            .unwrap_or_else(Isometry3::identity)
    } else {
        on_last("flange frame", &opts.flange_frame)?.1
    };

    // The payload: every link strictly below the sensor frame, in the sensor frame.
    let below_sensor = |mut i: usize| {
        while let Some(j) = s.parent[i] {
            i = s.link_index[&s.robot.joints[j].parent.link];
            if i == sensor_i {
                return true;
            }
        }
        false
    };
    if tool_i != sensor_i && !below_sensor(tool_i) {
        return Err(ModelError::ToolNotBelowSensor {
            tool: opts.tool_frame.clone(),
            sensor: opts.sensor_frame.clone(),
        });
    }
    let sensor_inv = sensor.inverse();
    let mut payload = Inertia::zero();
    for (i, link) in s.robot.links.iter().enumerate() {
        if below_sensor(i) {
            let at = sensor_inv * s.attach[i].1;
            payload = payload.combined(&link_inertia(link).transformed(&at));
        }
    }

    let rel = (tool.inverse() * tip).translation.vector;
    if rel.x.abs() > TIP_AXIS_TOLERANCE || rel.y.abs() > TIP_AXIS_TOLERANCE || rel.z < 0.0 {
        return Err(ModelError::TipOffAxis {
            tip: opts.tip_frame.clone(),
            x: rel.x,
            y: rel.y,
            z: rel.z,
        });
    }

    if let Some(angle) = opts.view_angle {
        if !angle.is_finite() {
            return Err(ModelError::BadOption {
                option: "view_angle",
                problem: format!("{angle} is not a finite angle"),
            });
        }
        view.rotation = tool.rotation * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle);
    }

    Ok(ToolFrames {
        flange,
        sensor,
        tool,
        view,
        tip_offset: rel.z,
        payload,
    })
}
