//! The arm as a rapier reduced-coordinate multibody, built from an [`rcm_core::Chain`] and its
//! [`rcm_core::ToolFrames`] (the single source of truth for the model; the URDF is parsed only by
//! the model loader).
//!
//! Bodies: the base link (fixed, at [`Chain::base`]), one dynamic body per moving link with the
//! link's inertia, and the payload the load cell carries (bracket, scope, camera) as its own body
//! fixed to the last link at the sensor frame. Keeping the payload separate is what lets the load
//! cell be computed by Newton-Euler on that body alone.
//!
//! Joints are rapier multibody joints with one free axis. Rapier's free revolute axis is its local
//! x axis, so each joint frame is rotated by a fixed `R_a` that maps x onto the model's joint axis:
//! `local_frame1 = origin * R_a`, `local_frame2 = R_a`, which gives the child pose
//! `origin * Rot(axis, q)` exactly as [`rcm_core::chain`] defines it.
//!
//! Rapier facts this module relies on (rapier3d-f64 0.36, read from its source):
//! - rapier's public math types are glam (`DVec3`, `DQuat`, `DPose3`); nalgebra is used here and
//!   converted at this module's boundary only;
//! - every multibody joint gets a default damping of 0.1 on each free axis; it is replaced here by
//!   the plant's viscous friction (zero for the nominal plant), to which the servo's velocity
//!   feedback is added step by step ([`Arm::set_servo_damping`]); the damping is implicit: it
//!   adds `dt d` to the mass matrix's diagonal and acts on the speed at the step's end;
//! - multibodies support per-degree-of-freedom armature (reflected rotor inertia), added to the
//!   mass matrix diagonal, so the armature is modelled exactly, not emulated;
//! - user forces and torques on a body are mapped to generalized forces through the body Jacobian
//!   transpose, so equal and opposite torques on parent and child about the joint axis give exactly
//!   the joint torque in reduced coordinates;
//! - the integrator is semi-implicit Euler with the Coriolis and gyroscopic terms partly implicit
//!   (their derivative times dt is added to the mass matrix), so at non-zero speed one step's
//!   acceleration differs from the explicit dynamics by O(dt).

use nalgebra::{Isometry3, Quaternion, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use rapier3d_f64::math::{Pose as RPose, Rotation as RRot, Vector as RVec};
use rapier3d_f64::prelude::*;
use rcm_core::{Chain, Inertia, JointKind, ToolFrames};

use crate::error::SimError;

/// Converts a nalgebra vector to rapier's glam vector.
pub(crate) fn to_rv(v: &Vector3<f64>) -> RVec {
    RVec::new(v.x, v.y, v.z)
}

/// Converts rapier's glam vector to a nalgebra vector.
pub(crate) fn from_rv(v: RVec) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

fn to_pose(iso: &Isometry3<f64>) -> RPose {
    let q = iso.rotation.quaternion();
    RPose::from_parts(
        to_rv(&iso.translation.vector),
        RRot::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

fn from_pose(p: &RPose) -> Isometry3<f64> {
    let r = p.rotation;
    Isometry3::from_parts(
        Translation3::from(from_rv(p.translation)),
        UnitQuaternion::from_quaternion(Quaternion::new(r.w, r.x, r.y, r.z)),
    )
}

fn mass_properties(inertia: &Inertia) -> MassProperties {
    let i = &inertia.inertia;
    let m = rapier3d_f64::math::Matrix::from_cols_array(&[
        i[(0, 0)],
        i[(1, 0)],
        i[(2, 0)],
        i[(0, 1)],
        i[(1, 1)],
        i[(2, 1)],
        i[(0, 2)],
        i[(1, 2)],
        i[(2, 2)],
    ]);
    MassProperties::with_inertia_matrix(to_rv(&inertia.com), inertia.mass, m)
}

/// The rotation that maps the x axis onto `axis` (rapier's free axis onto the model's).
fn axis_alignment(axis: &Unit<Vector3<f64>>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::x(), axis).unwrap_or_else(|| {
        // The only failure is an axis opposite to x: a half turn about z maps x onto -x.
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), core::f64::consts::PI)
    })
}

/// Linear and angular velocity of a body: the linear part at its centre of mass, world axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyTwist {
    /// Velocity of the centre of mass, m/s, world axes.
    pub linear: Vector3<f64>,
    /// Angular velocity, rad/s, world axes.
    pub angular: Vector3<f64>,
}

/// A force applied at a world point of the payload body (the hand, the body wall).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointForce {
    /// Force, N, world axes.
    pub force: Vector3<f64>,
    /// Pure moment added to the force, N m, world axes.
    pub moment: Vector3<f64>,
    /// Point of application, m, world coordinates.
    pub point: Vector3<f64>,
}

/// The arm in rapier: the multibody, its bodies and the mapping to model joint indices.
pub struct Arm<const N: usize> {
    world: PhysicsWorld,
    /// Rigid bodies of the base (index 0) and of links 1..=N.
    links: Vec<RigidBodyHandle>,
    payload: RigidBodyHandle,
    /// Multibody joint handle of the payload's fixed joint, used to reach the multibody.
    handle: MultibodyJointHandle,
    /// Multibody link id of the payload body.
    payload_link: usize,
    kinds: [JointKind; N],
    /// Joint axis in the child link's frame (the joint frame and the child frame share axes).
    axes: [Unit<Vector3<f64>>; N],
    payload_mass: f64,
    payload_com: Vector3<f64>,
    payload_inertia: nalgebra::Matrix3<f64>,
    /// The plant's viscous friction per joint, N m s/rad.
    viscous: [f64; N],
    dt: f64,
}

/// How the multibody is set up beyond the model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmOptions {
    /// Physics step, s.
    pub dt: f64,
    /// Viscous joint friction, N m s/rad per joint, integrated implicitly by rapier.
    pub viscous: [f64; 6],
    /// Rapier solver substeps per physics step (1 is exact for a constraint-free multibody).
    pub substeps: usize,
}

impl Default for ArmOptions {
    fn default() -> Self {
        Self {
            dt: 1e-3,
            viscous: [0.0; 6],
            substeps: 1,
        }
    }
}

/// The link bodies of the chain in a rapier world, as [`insert_links`] builds them.
struct LinkBodies<const N: usize> {
    /// Rigid bodies of the base (index 0) and of links 1..=N.
    links: Vec<RigidBodyHandle>,
    /// The last link's pose at q = 0, world.
    last_pose: Isometry3<f64>,
    kinds: [JointKind; N],
    /// Joint axis in the child link's frame.
    axes: [Unit<Vector3<f64>>; N],
}

/// The payload body fixed to the last link at the sensor frame, as [`insert_payload`] builds it.
struct PayloadBody {
    body: RigidBodyHandle,
    /// Multibody joint handle of the payload's fixed joint, used to reach the multibody.
    handle: MultibodyJointHandle,
    /// Multibody link id of the payload body.
    link: usize,
}

/// A rapier world with `chain`'s gravity (m/s^2) and `options`' step (s) and substeps; fails
/// when the step is not positive and finite.
fn physics_world<const N: usize>(
    chain: &Chain<N>,
    options: &ArmOptions,
) -> Result<PhysicsWorld, SimError> {
    if !(options.dt.is_finite() && options.dt > 0.0) {
        return Err(SimError::Config(format!(
            "physics step {} s is not positive",
            options.dt
        )));
    }
    let mut world = PhysicsWorld::new();
    world.gravity = to_rv(&chain.gravity);
    world.integration_parameters.dt = options.dt;
    world.integration_parameters.num_solver_iterations = options.substeps.max(1);
    Ok(world)
}

/// The inertia link `i` (0-based joint index) gets as a body: the model's, except that the
/// last link gives up the payload, which is a body of its own here (the model folds the URDF's
/// tool links into the last link). Fails when the mass (kg) is not positive and finite or the
/// inertia is not finite.
fn link_inertia<const N: usize>(
    chain: &Chain<N>,
    tool: &ToolFrames,
    i: usize,
) -> Result<Inertia, SimError> {
    let joint = &chain.joints[i];
    let inertia = if i + 1 == N {
        joint
            .inertia
            .without(&tool.payload.transformed(&tool.sensor))
    } else {
        joint.inertia
    };
    let finite = inertia.mass.is_finite()
        && inertia.com.iter().all(|c| c.is_finite())
        && inertia.inertia.iter().all(|c| c.is_finite());
    if !(finite && inertia.mass > 0.0) {
        return Err(SimError::Model(format!(
            "link {} has mass {} kg: the multibody needs a positive finite mass",
            i + 1,
            inertia.mass
        )));
    }
    Ok(inertia)
}

/// Inserts the fixed base and one dynamic body per moving link at q = 0, each joined to its
/// parent by a multibody joint with one free axis (rapier's x, turned onto the model's axis).
fn insert_links<const N: usize>(
    world: &mut PhysicsWorld,
    chain: &Chain<N>,
    tool: &ToolFrames,
) -> Result<LinkBodies<N>, SimError> {
    let base = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(&chain.base)));
    let mut links = vec![base];
    let mut pose = chain.base;
    let mut axes = [Vector3::x_axis(); N];
    let mut kinds = [JointKind::Revolute; N];
    for (i, joint) in chain.joints.iter().enumerate() {
        let inertia = link_inertia(chain, tool, i)?;
        pose *= joint.origin;
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(to_pose(&pose))
                .can_sleep(false)
                .additional_mass_properties(mass_properties(&inertia)),
        );
        let align = axis_alignment(&joint.axis);
        let mask = match joint.kind {
            JointKind::Revolute => JointAxesMask::LOCKED_REVOLUTE_AXES,
            JointKind::Prismatic => JointAxesMask::LOCKED_PRISMATIC_AXES,
        };
        let frame1 = joint.origin * Isometry3::from_parts(Translation3::identity(), align);
        let frame2 = Isometry3::from_parts(Translation3::identity(), align);
        let data = GenericJointBuilder::new(mask)
            .local_frame1(to_pose(&frame1))
            .local_frame2(to_pose(&frame2))
            .build();
        let parent = links[i];
        world
            .multibody_joints
            .insert(parent, body, data, true)
            .ok_or_else(|| SimError::Model(format!("rapier refused joint {}", i + 1)))?;
        links.push(body);
        axes[i] = joint.axis;
        kinds[i] = joint.kind;
    }
    Ok(LinkBodies {
        links,
        last_pose: pose,
        kinds,
        axes,
    })
}

/// Inserts the payload (`tool.payload`, sensor frame) as a body fixed to the last link `last`
/// at the sensor frame, the last link at `last_pose` (world). Fails when the payload's mass
/// (kg) is not positive and finite: the load cell is Newton-Euler on this body.
fn insert_payload(
    world: &mut PhysicsWorld,
    last: RigidBodyHandle,
    last_pose: &Isometry3<f64>,
    tool: &ToolFrames,
) -> Result<PayloadBody, SimError> {
    let payload = &tool.payload;
    if !(payload.mass.is_finite() && payload.mass > 0.0) {
        return Err(SimError::Model(format!(
            "payload mass {} kg: the load cell needs a positive payload",
            payload.mass
        )));
    }
    let sensor_pose = last_pose * tool.sensor;
    let body = world.insert_body(
        RigidBodyBuilder::dynamic()
            .pose(to_pose(&sensor_pose))
            .can_sleep(false)
            .additional_mass_properties(mass_properties(payload)),
    );
    let fixed = GenericJointBuilder::new(JointAxesMask::LOCKED_FIXED_AXES)
        .local_frame1(to_pose(&tool.sensor))
        .local_frame2(RPose::IDENTITY)
        .build();
    let handle = world
        .multibody_joints
        .insert(last, body, fixed, true)
        .ok_or_else(|| SimError::Model("rapier refused the payload joint".into()))?;
    let link = world
        .multibody_joints
        .rigid_body_link(body)
        .map(|l| l.id)
        .ok_or_else(|| SimError::Model("payload is not in the multibody".into()))?;
    Ok(PayloadBody { body, handle, link })
}

/// Settles the multibody behind `handle` as a fixed-base chain of N degrees of freedom and
/// sets each joint's damping to the viscous friction `viscous` (N m s/rad) and its armature
/// to the model's (kg m^2). Fails when rapier counts another number of degrees of freedom.
fn configure_multibody<const N: usize>(
    world: &mut PhysicsWorld,
    handle: MultibodyJointHandle,
    chain: &Chain<N>,
    viscous: &[f64],
) -> Result<(), SimError> {
    let (mb, _) = world
        .multibody_joints
        .get_mut(handle)
        .ok_or_else(|| SimError::Model("multibody missing".into()))?;
    // The root's type (fixed base, no degrees of freedom) is settled by the first forward
    // kinematics; until then rapier counts it as a free 6-DOF root.
    mb.forward_kinematics(&world.bodies, true);
    mb.set_self_contacts_enabled(false);
    let ndofs = mb.ndofs();
    if ndofs != N {
        return Err(SimError::Model(format!(
            "multibody has {ndofs} degrees of freedom, model has {N}"
        )));
    }
    for i in 0..N {
        mb.damping_mut()[i] = viscous.get(i).copied().unwrap_or(0.0);
        mb.armature_mut()[i] = chain.joints[i].armature;
    }
    Ok(())
}

impl<const N: usize> Arm<N> {
    /// Builds the multibody at q = 0, at rest.
    ///
    /// Fails when a link or the payload has no mass or a non-finite inertia, or when `dt` is not
    /// a positive finite step.
    pub fn new(
        chain: &Chain<N>,
        tool: &ToolFrames,
        options: &ArmOptions,
    ) -> Result<Self, SimError> {
        let mut world = physics_world(chain, options)?;
        let bodies = insert_links(&mut world, chain, tool)?;
        let last = *bodies.links.last().unwrap_or(&bodies.links[0]);
        let payload = insert_payload(&mut world, last, &bodies.last_pose, tool)?;
        configure_multibody(&mut world, payload.handle, chain, &options.viscous)?;
        let mut arm = Self {
            world,
            links: bodies.links,
            payload: payload.body,
            handle: payload.handle,
            payload_link: payload.link,
            kinds: bodies.kinds,
            axes: bodies.axes,
            payload_mass: tool.payload.mass,
            payload_com: tool.payload.com,
            payload_inertia: tool.payload.inertia,
            viscous: core::array::from_fn(|i| options.viscous.get(i).copied().unwrap_or(0.0)),
            dt: options.dt,
        };
        arm.set_state(&[0.0; N], &[0.0; N]);
        Ok(arm)
    }

    fn multibody_mut(&mut self) -> (&mut Multibody, usize) {
        // The handle was checked at construction and joints are never removed.
        self.world
            .multibody_joints
            .get_mut(self.handle)
            .expect("the payload joint exists for the arm's lifetime")
    }

    fn multibody(&self) -> &Multibody {
        self.world
            .multibody_joints
            .get(self.handle)
            .map(|(mb, _)| mb)
            .expect("the payload joint exists for the arm's lifetime")
    }

    fn link_id(&self, body: RigidBodyHandle) -> usize {
        self.world
            .multibody_joints
            .rigid_body_link(body)
            .map(|l| l.id)
            .unwrap_or(0)
    }

    /// Physics step, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Joint positions, rad (m for a prismatic joint).
    pub fn q(&self) -> [f64; N] {
        let mb = self.multibody();
        let mut q = [0.0; N];
        for i in 0..N {
            if let Some(link) = mb.link(self.link_id(self.links[i + 1])) {
                let c = link.joint().coords();
                q[i] = match self.kinds[i] {
                    JointKind::Revolute => c[3],
                    JointKind::Prismatic => c[0],
                };
            }
        }
        q
    }

    /// Joint velocities, rad/s (m/s).
    pub fn qd(&self) -> [f64; N] {
        let mb = self.multibody();
        let v = mb.generalized_velocity();
        let mut qd = [0.0; N];
        for i in 0..N {
            if let Some(link) = mb.link(self.link_id(self.links[i + 1])) {
                qd[i] = v[link.assembly_id()];
            }
        }
        qd
    }

    /// Joint accelerations of the last step's free dynamics, rad/s^2 (before velocity clamping).
    pub fn qdd(&self) -> [f64; N] {
        let mb = self.multibody();
        let a = mb.generalized_acceleration();
        let mut qdd = [0.0; N];
        for i in 0..N {
            if let Some(link) = mb.link(self.link_id(self.links[i + 1])) {
                qdd[i] = a[link.assembly_id()];
            }
        }
        qdd
    }

    /// Puts the arm at `q` with velocities `qd` and updates every body pose.
    pub fn set_state(&mut self, q: &[f64; N], qd: &[f64; N]) {
        let now = self.q();
        let ids: Vec<usize> = (0..N).map(|i| self.link_id(self.links[i + 1])).collect();
        let world = &mut self.world;
        let Some((mb, _)) = world.multibody_joints.get_mut(self.handle) else {
            return;
        };
        let mut disp = vec![0.0; mb.ndofs()];
        for i in 0..N {
            if let Some(link) = mb.link(ids[i]) {
                disp[link.assembly_id()] = q[i] - now[i];
            }
        }
        mb.apply_displacements(&disp);
        for i in 0..N {
            if let Some(aid) = mb.link(ids[i]).map(|l| l.assembly_id()) {
                mb.generalized_velocity_mut()[aid] = qd[i];
            }
        }
        mb.forward_kinematics(&world.bodies, false);
        mb.update_rigid_bodies(&mut world.bodies, true);
    }

    /// Clamps each joint speed to `limit[i]`, rad/s; returns which joints were clamped.
    pub fn clamp_velocities(&mut self, limit: &[f64; N]) -> [bool; N] {
        let ids: Vec<usize> = (0..N).map(|i| self.link_id(self.links[i + 1])).collect();
        let (mb, _) = self.multibody_mut();
        let mut clamped = [false; N];
        for i in 0..N {
            if let Some(aid) = mb.link(ids[i]).map(|l| l.assembly_id()) {
                let v = mb.generalized_velocity()[aid];
                let l = limit[i].abs();
                if v.abs() > l {
                    mb.generalized_velocity_mut()[aid] = v.clamp(-l, l);
                    clamped[i] = true;
                }
            }
        }
        clamped
    }

    /// Pose of link `i` (0 = base, N = last link) in the world.
    pub fn link_pose(&self, i: usize) -> Isometry3<f64> {
        self.links
            .get(i)
            .and_then(|h| self.world.bodies.get(*h))
            .map(|b| from_pose(b.position()))
            .unwrap_or_else(Isometry3::identity)
    }

    /// Pose of the sensor frame (the payload body's frame) in the world.
    pub fn sensor_pose(&self) -> Isometry3<f64> {
        self.world
            .bodies
            .get(self.payload)
            .map(|b| from_pose(b.position()))
            .unwrap_or_else(Isometry3::identity)
    }

    /// Twist of the payload body from the multibody's body Jacobian and joint velocities.
    pub fn payload_twist(&self) -> BodyTwist {
        let mb = self.multibody();
        let j = mb.body_jacobian(self.payload_link);
        let v = j * mb.generalized_velocity();
        BodyTwist {
            linear: Vector3::new(v[0], v[1], v[2]),
            angular: Vector3::new(v[3], v[4], v[5]),
        }
    }

    /// Velocity of a world point rigidly attached to the payload, m/s.
    pub fn payload_point_velocity(&self, point: &Vector3<f64>) -> Vector3<f64> {
        let t = self.payload_twist();
        t.linear + t.angular.cross(&(point - self.payload_com_world()))
    }

    /// The payload's centre of mass in the world, m.
    pub fn payload_com_world(&self) -> Vector3<f64> {
        (self.sensor_pose() * nalgebra::Point3::from(self.payload_com)).coords
    }

    /// The payload's mass (kg), centre of mass in the sensor frame (m) and inertia about the
    /// centre of mass in sensor axes (kg m^2).
    pub fn payload_inertia(&self) -> (f64, Vector3<f64>, nalgebra::Matrix3<f64>) {
        (self.payload_mass, self.payload_com, self.payload_inertia)
    }

    /// Gravity, m/s^2, world axes.
    pub fn gravity(&self) -> Vector3<f64> {
        from_rv(self.world.gravity)
    }

    /// Generalized gravity force of the simulated bodies, `sum J_com^T m g`, N m per joint: the
    /// torque gravity applies at each joint (a holding servo must supply its negative).
    pub fn plant_gravity_torque(&self) -> [f64; N] {
        let mb = self.multibody();
        let g = self.gravity();
        let mut tau = [0.0; N];
        for link in mb.links() {
            let Some(body) = self.world.bodies.get(link.rigid_body_handle()) else {
                continue;
            };
            if !body.is_dynamic() {
                continue;
            }
            let f = g * body.mass();
            let j = mb.body_jacobian(link.link_id());
            let w = Vector6::new(f.x, f.y, f.z, 0.0, 0.0, 0.0);
            let generalized = j.transpose() * w;
            for i in 0..N {
                if let Some(l) = mb.link(self.link_id(self.links[i + 1])) {
                    tau[i] += generalized[l.assembly_id()];
                }
            }
        }
        tau
    }

    /// Sets each joint's implicit damping from the next step on to the plant's viscous friction
    /// plus the servo's velocity gain `gain` (N m s/rad): rapier integrates it on the speed at
    /// the step's end, as a drive's velocity loop many times faster than the step acts.
    pub fn set_servo_damping(&mut self, gain: &[f64; N]) {
        let viscous = self.viscous;
        let (mb, _) = self.multibody_mut();
        for i in 0..N {
            mb.damping_mut()[i] = viscous[i] + gain[i];
        }
    }

    /// Advances the physics by one step with joint torques `tau` (N m) and forces on the payload.
    ///
    /// Each joint torque is applied as equal and opposite torques about the joint axis on the
    /// child and parent links.
    pub fn step(&mut self, tau: &[f64; N], payload_forces: &[PointForce]) {
        for h in self.links.iter().chain(core::iter::once(&self.payload)) {
            if let Some(b) = self.world.bodies.get_mut(*h) {
                b.reset_forces(false);
                b.reset_torques(false);
            }
        }
        for i in 0..N {
            let child_pose = self.link_pose(i + 1);
            let axis = child_pose.rotation * self.axes[i].into_inner();
            let (on_child_t, on_child_f) = match self.kinds[i] {
                JointKind::Revolute => (axis * tau[i], Vector3::zeros()),
                JointKind::Prismatic => (Vector3::zeros(), axis * tau[i]),
            };
            if let Some(b) = self.world.bodies.get_mut(self.links[i + 1]) {
                b.add_torque(to_rv(&on_child_t), true);
                b.add_force(to_rv(&on_child_f), true);
            }
            if let Some(b) = self.world.bodies.get_mut(self.links[i])
                && b.is_dynamic()
            {
                b.add_torque(to_rv(&-on_child_t), true);
                b.add_force(to_rv(&-on_child_f), true);
            }
        }
        if let Some(b) = self.world.bodies.get_mut(self.payload) {
            for f in payload_forces {
                b.add_force_at_point(to_rv(&f.force), to_rv(&f.point), true);
                b.add_torque(to_rv(&f.moment), true);
            }
        }
        self.world.step();
    }
}
