//! The structure of a URDF as a serial chain: the base-to-tool path and the rigid attachment of
//! every link to a chain link.
//!
//! Every URDF link is rigidly attached to exactly one chain link k (0 = base, 1..=N = the link
//! moved by the k-th moving joint on the path): the links on the path between two moving joints
//! and everything hanging on them by fixed joints. A link reachable only through a moving joint
//! off the path is refused, since the chain cannot move it.

use std::collections::HashMap;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rcm_core::Inertia;
use urdf_rs::JointType;

use crate::LoadOptions;
use crate::checks::{check_joint, check_link, tensor};
use crate::error::ModelError;
use crate::raw::{self, RawDoc};

/// The checked structure of the file: the path and every link's attachment.
pub(crate) struct Structure {
    pub robot: urdf_rs::Robot,
    pub raw: RawDoc,
    /// Index into `robot.links` by name.
    pub link_index: HashMap<String, usize>,
    /// Index into `robot.joints` of each link's parent joint.
    pub parent: Vec<Option<usize>>,
    /// Indices into `robot.joints` of the moving joints on the path, base first.
    pub moving: Vec<usize>,
    /// For each link: (chain link, pose in that chain link's frame).
    pub attach: Vec<(usize, Isometry3<f64>)>,
}

impl Structure {
    pub fn moving_joints(&self) -> usize {
        self.moving.len()
    }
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

/// A link's own inertial, expressed in the link's frame.
pub(crate) fn link_inertia(link: &urdf_rs::Link) -> Inertia {
    let body = Inertia {
        mass: link.inertial.mass.value,
        com: Vector3::zeros(),
        inertia: tensor(&link.inertial.inertia),
    };
    body.transformed(&urdf_pose(&link.inertial.origin))
}

pub(crate) fn is_moving(kind: &JointType) -> bool {
    matches!(
        kind,
        JointType::Revolute | JointType::Continuous | JointType::Prismatic
    )
}

pub(crate) fn joint_type_name(kind: &JointType) -> &'static str {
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
    let tree = Tree::build(&robot, &raw)?;
    for joint in &robot.joints {
        check_joint(joint, &raw)?;
    }
    for (i, link) in robot.links.iter().enumerate() {
        let moved = tree.parent[i].is_some_and(|j| is_moving(&robot.joints[j].joint_type));
        check_link(link, moved, &raw)?;
    }
    let (base, path) = tree.base_to_tool(&robot, &raw, opts)?;
    refuse_mimic_on_path(&robot, &raw, &path)?;
    let (attach, moving) = tree.attach(&robot, base, &path);
    let mut attached = Vec::with_capacity(robot.links.len());
    for (i, a) in attach.iter().enumerate() {
        match a {
            Some(a) => attached.push(*a),
            None => return Err(unattached(&robot, &raw, &tree, i, &attach)),
        }
    }
    Ok(Structure {
        robot,
        raw,
        link_index: tree.link_index,
        parent: tree.parent,
        moving,
        attach: attached,
    })
}

/// Where each link is attached so far: (chain link, pose in that chain link's frame, translation
/// in m), `None` for a link not attached (yet).
type Attachments = Vec<Option<(usize, Isometry3<f64>)>>;

/// The links and joints of the file as a tree: who hangs on whom.
struct Tree {
    /// Index into `robot.links` by name.
    link_index: HashMap<String, usize>,
    /// Index into `robot.joints` of each link's parent joint.
    parent: Vec<Option<usize>>,
    /// Indices into `robot.joints` of each link's child joints.
    children: Vec<Vec<usize>>,
}

impl Tree {
    /// Links every joint's parent and child; refuses a joint naming an unknown link and a link
    /// with a second parent.
    fn build(robot: &urdf_rs::Robot, raw: &RawDoc) -> Result<Tree, ModelError> {
        let link_index: HashMap<String, usize> = robot
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.clone(), i))
            .collect();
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
        Ok(Tree {
            link_index,
            parent,
            children,
        })
    }

    /// The base link's index and the joints on the path from it down to the tool frame, base
    /// first (found by walking up from the tool); refuses missing frames, a tool not below the
    /// base and a cycle.
    fn base_to_tool(
        &self,
        robot: &urdf_rs::Robot,
        raw: &RawDoc,
        opts: &LoadOptions,
    ) -> Result<(usize, Vec<usize>), ModelError> {
        let find_frame = |role: &'static str, name: &str| {
            self.link_index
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
            let Some(j) = self.parent[at] else {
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
            at = self.link_index[&robot.joints[j].parent.link];
        }
        path.reverse();
        Ok((base, path))
    }

    /// Attaches the links of `path` (from `base` down: a new chain link after each moving
    /// joint, the pose carried over each fixed one), then everything reachable from them over
    /// fixed joints. Returns the attachments and the moving joints on the path, base first.
    fn attach(
        &self,
        robot: &urdf_rs::Robot,
        base: usize,
        path: &[usize],
    ) -> (Attachments, Vec<usize>) {
        let mut attach: Attachments = vec![None; robot.links.len()];
        attach[base] = Some((0, Isometry3::identity()));
        let mut moving = Vec::new();
        for &j in path {
            let joint = &robot.joints[j];
            let child = self.link_index[&joint.child.link];
            // The path runs from the base down, so each joint's parent was attached one step
            // earlier (the base before the first).
            let (k, parent_pose) = attach[self.link_index[&joint.parent.link]].expect("path order");
            attach[child] = Some(if is_moving(&joint.joint_type) {
                moving.push(j);
                (moving.len(), Isometry3::identity())
            } else {
                (k, parent_pose * urdf_pose(&joint.origin))
            });
        }
        self.spread_over_fixed_joints(robot, &mut attach);
        (attach, moving)
    }

    /// Attaches every link reachable from an attached link over fixed joints, down to fixed
    /// children or up to a fixed parent, to the same chain link.
    fn spread_over_fixed_joints(&self, robot: &urdf_rs::Robot, attach: &mut Attachments) {
        let mut queue: Vec<usize> = (0..robot.links.len())
            .filter(|&i| attach[i].is_some())
            .collect();
        while let Some(link) = queue.pop() {
            let Some((k, here)) = attach[link] else {
                continue;
            };
            // Down to fixed children.
            for &j in &self.children[link] {
                let joint = &robot.joints[j];
                let child = self.link_index[&joint.child.link];
                if attach[child].is_none() && joint.joint_type == JointType::Fixed {
                    attach[child] = Some((k, here * urdf_pose(&joint.origin)));
                    queue.push(child);
                }
            }
            // Up to a fixed parent (only above the base, where the path does not go).
            if let Some(j) = self.parent[link] {
                let joint = &robot.joints[j];
                let up = self.link_index[&joint.parent.link];
                if attach[up].is_none() && joint.joint_type == JointType::Fixed {
                    attach[up] = Some((k, here * urdf_pose(&joint.origin).inverse()));
                    queue.push(up);
                }
            }
        }
    }
}

/// Refuses a moving joint with `<mimic>` on the path: the chain moves each joint on its own.
fn refuse_mimic_on_path(
    robot: &urdf_rs::Robot,
    raw: &RawDoc,
    path: &[usize],
) -> Result<(), ModelError> {
    for &j in path {
        let joint = &robot.joints[j];
        if joint.mimic.is_some() && is_moving(&joint.joint_type) {
            return Err(ModelError::UnsupportedJointType {
                joint: joint.name.clone(),
                kind: format!("{} with <mimic>", joint_type_name(&joint.joint_type)),
                line: raw.joint_line(&joint.name),
            });
        }
    }
    Ok(())
}

/// Why link `i` is not attached: a moving joint between it and the chain, or no connection.
fn unattached(
    robot: &urdf_rs::Robot,
    raw: &RawDoc,
    tree: &Tree,
    i: usize,
    attach: &[Option<(usize, Isometry3<f64>)>],
) -> ModelError {
    let (parent, link_index) = (&tree.parent, &tree.link_index);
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
