//! From a parsed URDF to rcm-core's chain: the base-to-tool path, the rigid attachment of every
//! link to a chain link, folded inertias, and the tool frames.
//!
//! Every URDF link is rigidly attached to exactly one chain link k (0 = base, 1..=N = the link
//! moved by the k-th moving joint on the path): the links on the path between two moving joints
//! and everything hanging on them by fixed joints. A link reachable only through a moving joint
//! off the path is refused, since the chain cannot move it.

use std::collections::HashMap;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};
use rcm_core::{Inertia, Joint, JointKind, ToolFrames};
use urdf_rs::JointType;

use crate::error::ModelError;
use crate::raw::{self, RawDoc};
use crate::{LoadOptions, NamedFrame};

/// Shortest axis length accepted as non-zero, before normalisation.
const MIN_AXIS_NORM: f64 = 1e-9;

/// How far the tip may sit off the tool's z axis, m.
const TIP_AXIS_TOLERANCE: f64 = 1e-9;

/// The checked structure of the file: the path and every link's attachment.
pub(crate) struct Structure {
    robot: urdf_rs::Robot,
    raw: RawDoc,
    /// Index into `robot.links` by name.
    link_index: HashMap<String, usize>,
    /// Index into `robot.joints` of each link's parent joint.
    parent: Vec<Option<usize>>,
    /// Indices into `robot.joints` of the moving joints on the path, base first.
    moving: Vec<usize>,
    /// For each link: (chain link, pose in that chain link's frame).
    attach: Vec<(usize, Isometry3<f64>)>,
}

impl Structure {
    pub fn moving_joints(&self) -> usize {
        self.moving.len()
    }
}

/// Everything `load_str` needs, with a run-time joint count.
pub(crate) struct Analysis {
    pub joints: Vec<Joint>,
    pub joint_names: Vec<String>,
    pub link_names: Vec<String>,
    pub frames: Vec<NamedFrame>,
    pub tool: ToolFrames,
    pub base_inertia: Inertia,
}

/// The pose a URDF `<origin>` describes: translation xyz (m), then fixed-axis roll, pitch, yaw
/// (rad; R = Rz(yaw) Ry(pitch) Rx(roll)). Use it to place a `<visual>` or `<collision>` in its
/// link's frame, and `NamedFrame::pose` to place that link on the chain.
pub fn urdf_pose(origin: &urdf_rs::Pose) -> Isometry3<f64> {
    let [x, y, z] = origin.xyz.0;
    let [roll, pitch, yaw] = origin.rpy.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

fn pose_is_finite(origin: &urdf_rs::Pose) -> bool {
    origin
        .xyz
        .iter()
        .chain(origin.rpy.iter())
        .all(|v| v.is_finite())
}

/// The inertia tensor of a URDF `<inertia>`, in the inertial frame.
fn tensor(i: &urdf_rs::Inertia) -> Matrix3<f64> {
    Matrix3::new(
        i.ixx, i.ixy, i.ixz, //
        i.ixy, i.iyy, i.iyz, //
        i.ixz, i.iyz, i.izz,
    )
}

/// Sylvester's criterion on a symmetric 3 x 3 matrix: strictly positive leading minors, or, if
/// `semi`, positive semidefinite by its eigenvalues.
fn is_positive_definite(m: &Matrix3<f64>, semi: bool) -> bool {
    if semi {
        let eig = m.symmetric_eigenvalues();
        let scale = m.abs().max().max(f64::MIN_POSITIVE);
        return eig.iter().all(|&e| e >= -1e-12 * scale);
    }
    let m1 = m[(0, 0)];
    let m2 = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    let m3 = m.determinant();
    m1 > 0.0 && m2 > 0.0 && m3 > 0.0
}

/// A link's own inertial, expressed in the link's frame.
fn link_inertia(link: &urdf_rs::Link) -> Inertia {
    let body = Inertia {
        mass: link.inertial.mass.value,
        com: Vector3::zeros(),
        inertia: tensor(&link.inertial.inertia),
    };
    body.transformed(&urdf_pose(&link.inertial.origin))
}

fn is_moving(kind: &JointType) -> bool {
    matches!(
        kind,
        JointType::Revolute | JointType::Continuous | JointType::Prismatic
    )
}

fn joint_type_name(kind: &JointType) -> &'static str {
    match kind {
        JointType::Revolute => "revolute",
        JointType::Continuous => "continuous",
        JointType::Prismatic => "prismatic",
        JointType::Fixed => "fixed",
        JointType::Floating => "floating",
        JointType::Planar => "planar",
        JointType::Spherical => "spherical",
    }
}

/// Parses the text, checks every joint and link, finds the path and attaches every link.
pub(crate) fn structure(text: &str, opts: &LoadOptions) -> Result<Structure, ModelError> {
    let raw = raw::scan(text)?;
    let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Urdf {
        message: e.to_string(),
    })?;
    let link_index: HashMap<String, usize> = robot
        .links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.clone(), i))
        .collect();

    // Parents and children; refuse unknown links and second parents.
    let mut parent: Vec<Option<usize>> = vec![None; robot.links.len()];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); robot.links.len()];
    for (j, joint) in robot.joints.iter().enumerate() {
        let line = raw.joint_line(&joint.name);
        let find = |role: &'static str, link: &str| {
            link_index
                .get(link)
                .copied()
                .ok_or_else(|| ModelError::MissingLink {
                    joint: joint.name.clone(),
                    role,
                    link: link.to_owned(),
                    line,
                })
        };
        let p = find("parent", &joint.parent.link)?;
        let c = find("child", &joint.child.link)?;
        if let Some(first) = parent[c] {
            return Err(ModelError::TwoParents {
                link: joint.child.link.clone(),
                first: robot.joints[first].name.clone(),
                second: joint.name.clone(),
                line,
            });
        }
        parent[c] = Some(j);
        children[p].push(j);
    }

    for joint in &robot.joints {
        check_joint(joint, &raw)?;
    }
    for (i, link) in robot.links.iter().enumerate() {
        let moved = parent[i].is_some_and(|j| is_moving(&robot.joints[j].joint_type));
        check_link(link, moved, &raw)?;
    }

    // The path: walk up from the tool to the base.
    let find_frame = |role: &'static str, name: &str| {
        link_index
            .get(name)
            .copied()
            .ok_or_else(|| ModelError::MissingFrame {
                role,
                name: name.to_owned(),
            })
    };
    let base = find_frame("base link", &opts.base_link)?;
    let tool = find_frame("tool frame", &opts.tool_frame)?;
    let mut path = Vec::new();
    let mut at = tool;
    let mut steps = 0;
    while at != base {
        let Some(j) = parent[at] else {
            return Err(ModelError::ToolNotBelowBase {
                tool: opts.tool_frame.clone(),
                base: opts.base_link.clone(),
            });
        };
        steps += 1;
        if steps > robot.links.len() {
            let name = &robot.links[at].name;
            return Err(ModelError::Cycle {
                link: name.clone(),
                line: raw.link_line(name),
            });
        }
        path.push(j);
        at = link_index[&robot.joints[j].parent.link];
    }
    path.reverse();
    for &j in &path {
        let joint = &robot.joints[j];
        if joint.mimic.is_some() && is_moving(&joint.joint_type) {
            return Err(ModelError::UnsupportedJointType {
                joint: joint.name.clone(),
                kind: format!("{} with <mimic>", joint_type_name(&joint.joint_type)),
                line: raw.joint_line(&joint.name),
            });
        }
    }

    // Attach the path links, then everything reachable from them over fixed joints.
    let mut attach: Vec<Option<(usize, Isometry3<f64>)>> = vec![None; robot.links.len()];
    attach[base] = Some((0, Isometry3::identity()));
    let mut moving = Vec::new();
    for &j in &path {
        let joint = &robot.joints[j];
        let child = link_index[&joint.child.link];
        // The path runs from the base down, so each joint's parent was attached one step
        // earlier (the base before the first).
        let (k, parent_pose) = attach[link_index[&joint.parent.link]].expect("path order");
        attach[child] = Some(if is_moving(&joint.joint_type) {
            moving.push(j);
            (moving.len(), Isometry3::identity())
        } else {
            (k, parent_pose * urdf_pose(&joint.origin))
        });
    }
    let mut queue: Vec<usize> = (0..robot.links.len())
        .filter(|&i| attach[i].is_some())
        .collect();
    while let Some(link) = queue.pop() {
        let Some((k, here)) = attach[link] else {
            continue;
        };
        // Down to fixed children.
        for &j in &children[link] {
            let joint = &robot.joints[j];
            let child = link_index[&joint.child.link];
            if attach[child].is_none() && joint.joint_type == JointType::Fixed {
                attach[child] = Some((k, here * urdf_pose(&joint.origin)));
                queue.push(child);
            }
        }
        // Up to a fixed parent (only above the base, where the path does not go).
        if let Some(j) = parent[link] {
            let joint = &robot.joints[j];
            let up = link_index[&joint.parent.link];
            if attach[up].is_none() && joint.joint_type == JointType::Fixed {
                attach[up] = Some((k, here * urdf_pose(&joint.origin).inverse()));
                queue.push(up);
            }
        }
    }
    let mut attached = Vec::with_capacity(robot.links.len());
    for (i, a) in attach.iter().enumerate() {
        match a {
            Some(a) => attached.push(*a),
            None => return Err(unattached(&robot, &raw, &parent, &link_index, i, &attach)),
        }
    }
    Ok(Structure {
        robot,
        raw,
        link_index,
        parent,
        moving,
        attach: attached,
    })
}

/// Why link `i` is not attached: a moving joint between it and the chain, or no connection.
fn unattached(
    robot: &urdf_rs::Robot,
    raw: &RawDoc,
    parent: &[Option<usize>],
    link_index: &HashMap<String, usize>,
    i: usize,
    attach: &[Option<(usize, Isometry3<f64>)>],
) -> ModelError {
    let mut at = i;
    let mut culprit = None;
    for _ in 0..robot.links.len() {
        let Some(j) = parent[at] else { break };
        let joint = &robot.joints[j];
        if is_moving(&joint.joint_type) {
            culprit = Some(j);
        }
        at = link_index[&joint.parent.link];
        if attach[at].is_some() {
            break;
        }
    }
    match culprit {
        Some(j) if attach[at].is_some() => {
            let joint = &robot.joints[j];
            ModelError::OffPath {
                joint: joint.name.clone(),
                link: joint.child.link.clone(),
                line: raw.joint_line(&joint.name),
            }
        }
        _ => {
            let name = &robot.links[i].name;
            ModelError::Detached {
                link: name.clone(),
                line: raw.link_line(name),
            }
        }
    }
}

fn check_joint(joint: &urdf_rs::Joint, raw: &RawDoc) -> Result<(), ModelError> {
    let line = raw.joint_line(&joint.name);
    let name = || joint.name.clone();
    match joint.joint_type {
        JointType::Floating | JointType::Planar | JointType::Spherical => {
            return Err(ModelError::UnsupportedJointType {
                joint: name(),
                kind: joint_type_name(&joint.joint_type).to_owned(),
                line,
            });
        }
        _ => {}
    }
    let non_finite = |field| ModelError::NonFinite {
        element: format!("joint `{}`", joint.name),
        field,
        line,
    };
    if !pose_is_finite(&joint.origin) {
        return Err(non_finite("origin"));
    }
    if !is_moving(&joint.joint_type) {
        return Ok(());
    }
    if !joint.axis.xyz.iter().all(|v| v.is_finite()) {
        return Err(non_finite("axis"));
    }
    if Vector3::from(joint.axis.xyz.0).norm() < MIN_AXIS_NORM {
        return Err(ModelError::ZeroAxis {
            joint: name(),
            line,
        });
    }
    let has_limit = raw.joints.get(&joint.name).is_some_and(|j| j.has_limit);
    let bad = |problem: &str| ModelError::BadLimit {
        joint: name(),
        problem: problem.to_owned(),
        line,
    };
    if !has_limit {
        return Err(bad(
            "a moving joint needs a <limit> with velocity and effort",
        ));
    }
    let limit = &joint.limit;
    if joint.joint_type != JointType::Continuous {
        if !limit.lower.is_finite() || !limit.upper.is_finite() {
            return Err(non_finite("limit lower/upper"));
        }
        if limit.lower > limit.upper {
            return Err(ModelError::InvertedLimits {
                joint: name(),
                lower: limit.lower,
                upper: limit.upper,
                line,
            });
        }
    }
    if !limit.velocity.is_finite() || !limit.effort.is_finite() {
        return Err(non_finite("limit velocity/effort"));
    }
    if limit.velocity <= 0.0 {
        return Err(bad("the velocity limit must be positive"));
    }
    if limit.effort <= 0.0 {
        return Err(bad("the effort limit must be positive"));
    }
    Ok(())
}

fn check_link(link: &urdf_rs::Link, moved: bool, raw: &RawDoc) -> Result<(), ModelError> {
    let line = raw.inertial_line(&link.name);
    let has_inertial = raw
        .links
        .get(&link.name)
        .is_some_and(|l| l.inertial_line.is_some());
    if !has_inertial {
        return if moved {
            Err(ModelError::MissingInertial {
                link: link.name.clone(),
                line,
            })
        } else {
            Ok(())
        };
    }
    let inertial = &link.inertial;
    let non_finite = |field| ModelError::NonFinite {
        element: format!("inertial of link `{}`", link.name),
        field,
        line,
    };
    if !pose_is_finite(&inertial.origin) {
        return Err(non_finite("origin"));
    }
    if !inertial.mass.value.is_finite() {
        return Err(non_finite("mass"));
    }
    let t = tensor(&inertial.inertia);
    if !t.iter().all(|v| v.is_finite()) {
        return Err(non_finite("inertia"));
    }
    let mass = inertial.mass.value;
    if mass < 0.0 || (moved && mass <= 0.0) {
        return Err(ModelError::NonPositiveMass {
            link: link.name.clone(),
            mass,
            line,
        });
    }
    if !is_positive_definite(&t, !moved) {
        return Err(ModelError::NotPositiveDefinite {
            link: link.name.clone(),
            line,
        });
    }
    Ok(())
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
