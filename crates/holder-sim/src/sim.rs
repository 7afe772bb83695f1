//! The simulated world: the arm (plant) with its servo, the patient and the hand, stepped at a
//! fixed rate, and the load cell read from the physics after every step.
//!
//! The physics step is the control cycle: one joint state out and one command in per step
//! (1 kHz by default), and the drives' loops run once per step.
//!
//! ## One step (tick n -> n + 1)
//! 1. The command due now reaches the servo: the one answered to the joint state of tick
//!    `n - d`, `d` the plant's `command_delay_steps` (the streaming interface and fieldbus
//!    between the controller and the drives; with `d = 0` a command reaches the servo when it
//!    is handed over). A tick without a command reaches it as one, `d` steps late too.
//!    With a position interface ([`crate::interface`]) the command due passes through it: a
//!    position setpoint waits for the interface's next take and is interpolated to over the
//!    following period; the servo receives the interpolated reference every step.
//! 2. The servo computes the drive torques from the measured joint state of tick n (encoder
//!    positions; speeds from the encoder difference when the encoders quantise) and the command
//!    it has; the model's feed-forward comes from `rcm_core::dynamics` (gravity, and in
//!    position mode the inverse dynamics of the reference). Its loops act on the state of this
//!    step: the delay is on the command path, not inside the drives' loops. The velocity
//!    feedback (`-kd qd`) is not applied as an explicit torque on the step's start speed but as
//!    rapier's implicit joint damping, on the speed at the step's end: a drive closes its
//!    velocity loop at 4 to 16 kHz, so within one 1 ms step its damping acts on the current
//!    speed, and an explicit damper of the gains a drive has at the wrist (`kd dt / m` near 1)
//!    would chatter at the step's rate, which is the simulation's doing, not a drive's. The
//!    position term and the feed-forward stay explicit, on the encoder positions. The implicit
//!    damping acts on the true joint speed, so the drive's velocity loop does not see the
//!    encoders' quantisation as a real drive differentiating its encoder does (the joint state
//!    it reports does). A saturated drive applies its peak explicitly. The joint state reports the torque the servo
//!    computed on the measured state of the step's start.
//! 3. Coulomb friction is added to the torques (viscous friction is rapier's implicit joint
//!    damping), smoothed no more sharply than one step resolves
//!    ([`PlantConfig::coulomb_speeds`]). On an elastic joint the drive's torque, its velocity
//!    feedback and the friction act on the motor, and the link receives the transmission's
//!    torque, integrated implicitly with the multibody's step ([`crate::transmission`]); the
//!    motors advance from the links' end-of-step speeds after it.
//! 4. The body wall and the hand act on the payload with the pose and speed of tick n.
//! 5. Rapier advances one step; joint speeds are clamped to the velocity limits.
//! 6. The load cell reads Newton-Euler on the payload with the step's mean acceleration
//!    `(v_{n+1} - v_n) / dt` and the forces that acted during the step, in the model's sensor
//!    frame, then in its own frame where the plant mounts it off.
//! 7. The encoders read the drive side: the motors of elastic joints, the links of rigid ones.
//!
//! With kinematic error the simulated links follow the plant's chain, and the start pose is
//! solved on it, so that the true scope starts through the port; the controller's model sees
//! the encoder angles through the nominal chain.
//!
//! ## The start pose
//! Found from the model, not hard-coded: damped least-squares IK from a seed configuration puts
//! the tool frame at the pose where the scope points straight down (tool z = -world z, tool x =
//! world x) with the trocar on the shaft at `insertion_depth` above the tip. The default seed
//! `[0, 0.5, 0.5, 0, -1.0, 0]` rad with the default trocar at (0, 0.45, 0.25) m and 0.08 m
//! insertion converges, on the built-in model (`models/ra605_710.urdf`, the shaft 70 mm beside
//! the flange's axis), to about `[0.154, -0.289, -0.093, -3.142, 1.189, 3.296]` rad: upper arm
//! leaning back, forearm near horizontal and turned a half turn (J4), wrist bent 68 degrees,
//! every joint at least 0.17 rad from its limits (J4 the nearest) and the wrist well away from
//! its singularity (q5 = 0; the tool Jacobian's smallest singular value 0.19). The result is
//! checked against the joint limits and a minimum singular value of the tool Jacobian.

use nalgebra::{Isometry3, Matrix3, Matrix6, SVector, Translation3, UnitQuaternion, Vector3};
use rcm_core::kinematics;
use rcm_core::wrench::Wrench;
use rcm_core::{Chain, ToolFrames};

use crate::arm::{Arm, ArmOptions, BodyTwist, PointForce};
use crate::error::SimError;
use crate::hand::{Hand, HandWrench};
use crate::interface::PositionInterface;
use crate::loadcell::{LoadCell, LoadCellConfig, PayloadState, Reading, ideal_reading};
use crate::patient::{TrocarConfig, WallForce};
use crate::plant::{DelayLine, PlantConfig};
use crate::scenario::Scenario;
use crate::servo::{Command, Mode, ModelDynamics, Servo, ServoConfig, ServoOutput};
use crate::transmission::Transmission;

/// Number of joints of the simulated arm.
pub const DOF: usize = 6;

/// Everything the world needs besides the model and the scenario.
#[derive(Clone, Debug)]
pub struct SimConfig {
    /// Physics rate, Hz (1 kHz default).
    pub rate_hz: f64,
    /// The plant's deviations from the model.
    pub plant: PlantConfig,
    /// Servo gains and timeout.
    pub servo: ServoConfig,
    /// Load cell characteristics (its `seed` fixes the noise).
    pub loadcell: LoadCellConfig,
    /// Seed configuration of the start-pose search, rad.
    pub seed_pose: [f64; DOF],
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            plant: PlantConfig::default(),
            servo: ServoConfig::default(),
            loadcell: LoadCellConfig::default(),
            seed_pose: [0.0, 0.5, 0.5, 0.0, -1.0, 0.0],
        }
    }
}

/// The joint state the robot reports.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointState {
    /// Physics tick (sequence number), starting at 0.
    pub tick: u64,
    /// Simulation time, s.
    pub time: f64,
    /// Measured positions (encoders), rad.
    pub q: [f64; DOF],
    /// Measured speeds, rad/s.
    pub qd: [f64; DOF],
    /// Torque the drives delivered in the last step, N m.
    pub tau: [f64; DOF],
    /// The brakes are on.
    pub braked: bool,
    /// The mode the servo executes.
    pub mode: Mode,
    /// No command arrived within the servo's timeout.
    pub command_timeout: bool,
    /// A command since the last state was refused (mode rules, non-finite values).
    pub command_refused: bool,
    /// A command since the last state arrived after its deadline and was ignored.
    pub late_command: bool,
}

/// Ground truth the controller never sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Truth {
    /// Sum of the hand's forces, N, world.
    pub hand_force: Vector3<f64>,
    /// Sum of the hand's moments about `hand_point`, N m, world.
    pub hand_moment: Vector3<f64>,
    /// The point the hand moment is taken about: the sensor origin at the step's start, m, world.
    pub hand_point: Vector3<f64>,
    /// The body wall on the shaft.
    pub wall: WallForce,
    /// True tool pose, world (from the simulated links: their kinematic error and the
    /// transmissions' deflection included).
    pub tool_pose: Isometry3<f64>,
    /// True joint positions (the links'), rad.
    pub q: [f64; DOF],
    /// The ideal load-cell wrench (ATI convention, the model's sensor frame) before the sensor's
    /// mount error and its measuring chain.
    pub wrench: Wrench,
}

/// What one step produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput {
    /// The joint state after the step.
    pub state: JointState,
    /// The load cell's reading for the step.
    pub reading: Reading,
    /// Ground truth.
    pub truth: Truth,
    /// Some drive saturated this step.
    pub torque_saturated: bool,
}

/// The tool pose of the start: the scope straight down, turned by `tilt` (rad) about world x
/// through the trocar (the tool origin toward the robot for a positive tilt), with the trocar
/// `depth` (m) above the tip.
pub fn start_tool_pose(
    trocar: &Vector3<f64>,
    tip_offset: f64,
    depth: f64,
    tilt: f64,
) -> Isometry3<f64> {
    let (s, c) = tilt.sin_cos();
    let turn = Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c);
    let r = turn * Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
    let rotation = UnitQuaternion::from_matrix(&r);
    let origin = trocar - r.column(2) * (tip_offset - depth);
    Isometry3::from_parts(Translation3::from(origin), rotation)
}

/// Tilt steps of [`find_tilted_start_pose`]'s walk, at most this many degrees each.
const TILT_STEP_DEG: f64 = 2.5;

/// The start pose of `scenario` ([`start_tool_pose`] at its trocar, depth and start tilt),
/// solved from `seed`. Where that search ends outside the joint limits or does not converge (a
/// tilt can pull damped least squares from the seed onto another branch of the arm), the tilt
/// is walked from zero in steps of at most `TILT_STEP_DEG`, each solved from the last, so the
/// start stays on the upright pose's branch; the first error is returned if the walk fails too.
pub fn find_tilted_start_pose(
    chain: &Chain<DOF>,
    tool: &ToolFrames,
    scenario: &Scenario,
    seed: &[f64; DOF],
) -> Result<[f64; DOF], SimError> {
    let target = |tilt_deg: f64| {
        start_tool_pose(
            &scenario.trocar.point(),
            tool.tip_offset,
            scenario.insertion_depth,
            tilt_deg.to_radians(),
        )
    };
    let tilt = scenario.start_tilt_deg;
    let direct = find_start_pose(chain, tool, &target(tilt), seed);
    if direct.is_ok() || tilt == 0.0 {
        return direct;
    }
    let steps = (tilt.abs() / TILT_STEP_DEG).ceil().max(1.0) as u32;
    let mut q = find_start_pose(chain, tool, &target(0.0), seed);
    for k in 1..=steps {
        let Ok(last) = q.as_ref().map(|q| *q) else {
            break;
        };
        q = find_start_pose(
            chain,
            tool,
            &target(tilt * f64::from(k) / f64::from(steps)),
            &last,
        );
    }
    q.or(direct)
}

/// Smallest singular value of the tool Jacobian below which a start pose is refused.
pub const MIN_SINGULAR_VALUE: f64 = 0.02;

/// Solves the start pose by damped least squares from `seed` (rad).
pub fn find_start_pose(
    chain: &Chain<DOF>,
    tool: &ToolFrames,
    target: &Isometry3<f64>,
    seed: &[f64; DOF],
) -> Result<[f64; DOF], SimError> {
    let mut q = SVector::<f64, DOF>::from(*seed);
    let lambda2 = 1e-4;
    for _ in 0..200 {
        let fk = kinematics::forward(chain, &q);
        let pose = fk.frame(&tool.tool);
        let e = kinematics::pose_error(target, &pose);
        if e.norm() < 1e-12 {
            break;
        }
        let j = fk.jacobian(&pose.translation.vector);
        let jjt = j * j.transpose() + Matrix6::identity() * lambda2;
        let Some(inv) = jjt.try_inverse() else {
            return Err(SimError::StartPose(
                "singular Jacobian during the search".into(),
            ));
        };
        q += j.transpose() * (inv * e);
    }
    let fk = kinematics::forward(chain, &q);
    let pose = fk.frame(&tool.tool);
    let e = kinematics::pose_error(target, &pose);
    if e.norm() > 1e-9 {
        return Err(SimError::StartPose(format!(
            "no convergence, residual {:.3e}",
            e.norm()
        )));
    }
    // A revolute joint's angle is only known modulo a turn: bring it into its range if a whole
    // number of turns does.
    for (i, joint) in chain.joints.iter().enumerate() {
        if joint.kind == rcm_core::JointKind::Revolute {
            let turn = core::f64::consts::TAU;
            while q[i] > joint.upper && q[i] - turn >= joint.lower {
                q[i] -= turn;
            }
            while q[i] < joint.lower && q[i] + turn <= joint.upper {
                q[i] += turn;
            }
        }
    }
    for (i, joint) in chain.joints.iter().enumerate() {
        if q[i] < joint.lower || q[i] > joint.upper {
            return Err(SimError::StartPose(format!(
                "joint {} at {:.3} rad is outside [{:.3}, {:.3}]",
                i + 1,
                q[i],
                joint.lower,
                joint.upper
            )));
        }
    }
    let sv = fk.jacobian(&pose.translation.vector).singular_values();
    let smallest = sv.iter().cloned().fold(f64::INFINITY, f64::min);
    if smallest < MIN_SINGULAR_VALUE {
        return Err(SimError::StartPose(format!(
            "near-singular pose (sigma_min {smallest:.4})"
        )));
    }
    Ok(q.into())
}

/// `wrench` (the model's sensor frame, moment about its origin, N and N m) expressed in the load
/// cell's own frame `mount`, given in the model's sensor frame (m): the force in the cell's
/// axes, the moment about its origin, `T' = R^T (T - p x F)`.
fn in_mount_frame(wrench: &Wrench, mount: &Isometry3<f64>) -> Wrench {
    wrench
        .moved(&Vector3::zeros(), &mount.translation.vector)
        .rotated(&mount.rotation.inverse())
}

/// The simulated world.
pub struct Sim {
    arm: Arm<DOF>,
    tool: ToolFrames,
    plant: PlantConfig,
    velocity_limit: [f64; DOF],
    /// The controller's model, which the servo's feed-forward believes in.
    drive_model: ModelDynamics<DOF>,
    servo: Servo<DOF>,
    /// The commands on their way to the servo, one slot per step (`None`: no command that
    /// tick).
    commands: DelayLine<Option<Command<DOF>>>,
    /// The robot's position interface, when the plant has one.
    interface: Option<PositionInterface<DOF>>,
    /// The command handed over this tick, entering the delay line with the next step.
    sent: Option<Command<DOF>>,
    /// Each joint's transmission (elastic joints' motors).
    transmission: Transmission<DOF>,
    /// The link speed limits the multibody clamps, rad/s: the joint's for a rigid joint, none
    /// for an elastic one (its drive limits the motor).
    link_velocity_limit: [f64; DOF],
    /// The load cell's frame in the model's sensor frame, when it is mounted off.
    sensor_mount: Option<Isometry3<f64>>,
    /// Each joint's Coulomb smoothing speed, rad/s.
    coulomb_speeds: [f64; DOF],
    trocar: TrocarConfig,
    hand: Hand,
    loadcell: LoadCell,
    scenario: Scenario,
    tick: u64,
    dt: f64,
    q_meas: [f64; DOF],
    qd_meas: [f64; DOF],
    tau_last: [f64; DOF],
    twist: BodyTwist,
    start_pose: [f64; DOF],
    refused: bool,
    late: bool,
}

impl Sim {
    /// Builds the world for `scenario` from the controller's model (`chain`, `tool`): the plant
    /// perturbs it, the arm starts at rest in the start pose found from the model.
    pub fn new(
        chain: &Chain<DOF>,
        tool: &ToolFrames,
        config: &SimConfig,
        scenario: Scenario,
    ) -> Result<Self, SimError> {
        if !(config.rate_hz.is_finite() && config.rate_hz > 0.0) {
            return Err(SimError::Config(format!(
                "rate {} Hz is not positive",
                config.rate_hz
            )));
        }
        let plant = &config.plant;
        plant.validate()?;
        let dt = 1.0 / config.rate_hz;
        let (plant_chain, plant_tool) = plant.perturb(chain, tool);
        // The scope goes through the port on the real arm: the start puts the true tool on the
        // target, with the links of the simulated chain.
        let kinematics = if plant.has_kinematic_error() {
            &plant_chain
        } else {
            chain
        };
        let q0 = find_tilted_start_pose(kinematics, tool, &scenario, &config.seed_pose)?;

        // An elastic joint's rotor inertia and friction are on its motor, not on the link.
        let mut link_chain = plant_chain;
        let mut viscous = plant.viscous;
        for i in (0..DOF).filter(|i| plant.elastic(*i)) {
            link_chain.joints[i].armature = 0.0;
            viscous[i] = 0.0;
        }
        let options = ArmOptions {
            dt,
            viscous,
            substeps: 1,
        };
        let mut arm = Arm::new(&link_chain, &plant_tool, &options)?;
        arm.set_state(&q0, &[0.0; DOF]);
        let rotor = plant_chain.joints.map(|j| j.armature);
        let transmission = Transmission::new(plant, &rotor, &q0, &arm.plant_gravity_torque())?;

        let drive_model = ModelDynamics { chain: *chain };
        let effort = chain.joints.map(|j| j.effort);
        let velocity_limit = chain.joints.map(|j| j.velocity);
        let link_velocity_limit = core::array::from_fn(|i| {
            if plant.elastic(i) {
                f64::INFINITY
            } else {
                velocity_limit[i]
            }
        });
        let servo = Servo::new(config.servo.clone(), effort);
        let commands = DelayLine::new(plant.command_delay_steps, None);
        let interface = (plant.interface_period_steps > 0)
            .then(|| PositionInterface::new(plant.interface_period_steps, dt));
        let drive_q0 = transmission.positions(&q0);
        let q_meas = core::array::from_fn(|i| plant.quantise(i, drive_q0[i]));
        let inertia = rcm_core::dynamics::mass_matrix_with_armature(&plant_chain, &q0.into());
        // The Coulomb term acts on what moves through the friction: the motor of an elastic
        // joint, the whole joint of a rigid one.
        let coulomb_speeds = plant.coulomb_speeds(
            dt,
            &core::array::from_fn(|i| transmission.joint(i).map_or(inertia[(i, i)], |j| j.inertia)),
        );
        let twist = arm.payload_twist();
        let mut sim = Self {
            arm,
            tool: *tool,
            plant: plant.clone(),
            velocity_limit,
            drive_model,
            servo,
            commands,
            interface,
            sent: None,
            transmission,
            link_velocity_limit,
            sensor_mount: plant.sensor_mount(),
            coulomb_speeds,
            trocar: scenario.trocar.clone(),
            hand: Hand::new(scenario.hand.clone()),
            loadcell: LoadCell::new(config.loadcell.clone()),
            scenario,
            tick: 0,
            dt,
            q_meas,
            qd_meas: [0.0; DOF],
            tau_last: [0.0; DOF],
            twist,
            start_pose: q0,
            refused: false,
            late: false,
        };
        sim.settle();
        Ok(sim)
    }

    /// Runs the plant's `settle_s` before tick 0: the drives in Hold, the port at its start
    /// point and no hand, then the clock back to zero with the arm as it settled.
    fn settle(&mut self) {
        let steps = (self.plant.settle_s / self.dt).round() as u64;
        if steps == 0 {
            return;
        }
        let at_rest = TrocarConfig {
            shift: [0.0; 3],
            breathing: [0.0; 3],
            ..self.trocar.clone()
        };
        let trocar = std::mem::replace(&mut self.trocar, at_rest);
        self.hand = Hand::new(Vec::new());
        for _ in 0..steps {
            self.command(Command::Hold);
            self.step();
        }
        self.trocar = trocar;
        self.hand = Hand::new(self.scenario.hand.clone());
        self.servo.rebase_clock(self.time());
        self.tick = 0;
        self.refused = false;
        self.late = false;
    }

    /// The physics step, s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The current tick.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Simulation time, s.
    pub fn time(&self) -> f64 {
        self.tick as f64 * self.dt
    }

    /// The scenario being played.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The joint positions the run started from (the links', at rest), rad.
    pub fn start_pose(&self) -> [f64; DOF] {
        self.start_pose
    }

    /// The trocar point, m, world.
    pub fn trocar(&self) -> Vector3<f64> {
        self.trocar.point()
    }

    /// Moves the trocar or changes the body wall (a patient who shifts, a test fixture).
    pub fn set_trocar(&mut self, trocar: TrocarConfig) {
        self.trocar = trocar;
    }

    /// The load cell's configuration.
    pub fn loadcell_config(&self) -> &LoadCellConfig {
        self.loadcell.config()
    }

    /// Records that a command was refused before reaching the servo (wrong joint count, unknown
    /// mode); the next joint state reports it.
    pub fn note_refused(&mut self) {
        self.refused = true;
    }

    /// Records that a command arrived after its deadline and was ignored; the next joint state
    /// reports it.
    pub fn note_late(&mut self) {
        self.late = true;
    }

    /// The output of tick 0 without stepping: the start state and a load-cell reading at rest.
    pub fn step_zero(&mut self) -> StepOutput {
        let (mass, com, inertia) = self.arm.payload_inertia();
        let payload = PayloadState {
            sensor: self.arm.sensor_pose(),
            mass,
            com,
            inertia,
            acceleration: Vector3::zeros(),
            angular_velocity: Vector3::zeros(),
            angular_acceleration: Vector3::zeros(),
        };
        let wrench = ideal_reading(&payload, &self.arm.gravity(), []);
        let reading = self.measure(&wrench);
        let tool_pose = self.tool_pose();
        let wall = self
            .trocar
            .wall_force(self.time(), &tool_pose, self.tool.tip_offset, |_| {
                Vector3::zeros()
            });
        StepOutput {
            state: self.joint_state(),
            reading,
            truth: Truth {
                hand_force: Vector3::zeros(),
                hand_moment: Vector3::zeros(),
                hand_point: payload.sensor.translation.vector,
                wall,
                tool_pose,
                q: self.arm.q(),
                wrench,
            },
            torque_saturated: false,
        }
    }

    /// Direct access to the physics (tests and diagnostics).
    pub fn arm(&self) -> &Arm<DOF> {
        &self.arm
    }

    /// The joints' transmissions: the motors of elastic joints (tests and diagnostics).
    pub fn transmission(&self) -> &Transmission<DOF> {
        &self.transmission
    }

    /// The load cell's reading of the ideal wrench `wrench` (model sensor frame): expressed in
    /// the sensor's own frame when it is mounted off, then through its measuring chain.
    fn measure(&mut self, wrench: &Wrench) -> Reading {
        match &self.sensor_mount {
            Some(mount) => self.loadcell.measure(&in_mount_frame(wrench, mount)),
            None => self.loadcell.measure(wrench),
        }
    }

    /// The joint state as the robot reports it now.
    pub fn joint_state(&self) -> JointState {
        JointState {
            tick: self.tick,
            time: self.time(),
            q: self.q_meas,
            qd: self.qd_meas,
            tau: self.tau_last,
            braked: self.servo.braked(),
            mode: self.servo.mode(),
            command_timeout: self.servo.timed_out(),
            command_refused: self.refused,
            late_command: self.late,
        }
    }

    /// Hands this tick's command to the drives. Without a command delay it reaches the servo at
    /// once and takes effect in the next step; the return is the servo's verdict (false: refused,
    /// which the next joint state reports). With a delay of `d` steps it reaches the servo `d`
    /// steps later (handed over at tick n, it acts in the step from tick n + d), the joint state
    /// after that step reports a refusal, and the return is true. A second command in the same tick replaces the first on its way, as a
    /// fieldbus cycle carries one.
    /// With a position interface a command is always taken in with the next step (a position
    /// setpoint at the interface's next take), and the return is true.
    pub fn command(&mut self, command: Command<DOF>) -> bool {
        if self.commands.steps() == 0 && self.interface.is_none() {
            self.deliver(command)
        } else {
            self.sent = Some(command);
            true
        }
    }

    /// Passes what is due this step to the servo: the command out of the delay line, through
    /// the position interface when the plant has one.
    fn deliver_due(&mut self) {
        if self.commands.steps() == 0 && self.interface.is_none() {
            return;
        }
        let sent = self.sent.take();
        let due = if self.commands.steps() > 0 {
            self.commands.push(sent)
        } else {
            sent
        };
        let due = match &mut self.interface {
            Some(interface) => interface.next(self.tick, due),
            None => due,
        };
        if let Some(command) = due {
            self.deliver(command);
        }
    }

    /// The servo receives `command` now; a refusal is reported with the next joint state.
    fn deliver(&mut self, command: Command<DOF>) -> bool {
        let ok = self.servo.command(self.time(), command);
        self.refused |= !ok;
        ok
    }

    /// The true tool pose, world.
    pub fn tool_pose(&self) -> Isometry3<f64> {
        self.arm.link_pose(DOF) * self.tool.tool
    }

    /// The torques and implicit damping the links receive this step from the servo's output:
    /// the drive's torque with its velocity feedback made implicit, plus Coulomb friction, on
    /// the link of a rigid joint or through the transmission of an elastic one.
    fn actuate(&mut self, servo: &ServoOutput<DOF>) -> [f64; DOF] {
        // The velocity feedback acts implicitly, on the speed at the step's end: the drive's
        // velocity loop runs many times faster than this step (see the module docs).
        let mut tau: [f64; DOF] =
            core::array::from_fn(|i| servo.tau[i] + servo.velocity_gain[i] * self.qd_meas[i]);
        if !self.transmission.any_elastic() {
            self.arm.set_servo_damping(&servo.velocity_gain);
            let qd_true = self.arm.qd();
            for i in 0..DOF {
                tau[i] += self
                    .plant
                    .coulomb_torque(i, qd_true[i], self.coulomb_speeds[i]);
            }
            return tau;
        }
        // Friction on the drive side; an elastic joint's motor damps with the drive's velocity
        // gain and the viscous friction, and its link receives the transmission's torque.
        let speed = self.transmission.speeds(&self.arm.qd());
        let mut damping = servo.velocity_gain;
        for i in 0..DOF {
            tau[i] += self
                .plant
                .coulomb_torque(i, speed[i], self.coulomb_speeds[i]);
            if self.transmission.joint(i).is_some() {
                damping[i] += self.plant.viscous[i];
            }
        }
        let link = self
            .transmission
            .couple(&self.arm.q(), &tau, &damping, self.dt);
        self.arm.set_servo_damping(&link.damping);
        link.torque
    }

    /// The encoders after a step, from the link positions `q` (rad): the drive-side positions
    /// quantised, and the speeds (exact, or the encoder difference when the encoders quantise).
    fn read_encoders(&mut self, q: &[f64; DOF]) {
        let drive_q = self.transmission.positions(q);
        let drive_qd = self.transmission.speeds(&self.arm.qd());
        for i in 0..DOF {
            let q_meas = self.plant.quantise(i, drive_q[i]);
            self.qd_meas[i] = if self.plant.joint_resolution(i) > 0.0 {
                (q_meas - self.q_meas[i]) / self.dt
            } else {
                drive_qd[i]
            };
            self.q_meas[i] = q_meas;
        }
    }

    /// Advances one physics step.
    pub fn step(&mut self) -> StepOutput {
        let t = self.time();
        self.deliver_due();
        let servo = self
            .servo
            .update(t, &self.q_meas, &self.qd_meas, &self.drive_model);
        let tau = self.actuate(&servo);

        let sensor0 = self.arm.sensor_pose();
        let tool_pose = self.tool_pose();
        let arm = &self.arm;
        let wall = self
            .trocar
            .wall_force(t, &tool_pose, self.tool.tip_offset, |p| {
                arm.payload_point_velocity(p)
            });
        let hands: Vec<HandWrench> = self
            .hand
            .wrenches(t, &tool_pose, |p| arm.payload_point_velocity(p));
        let mut forces: Vec<PointForce> = hands
            .iter()
            .map(|h| PointForce {
                force: h.force,
                moment: h.moment,
                point: h.point,
            })
            .collect();
        if wall.engaged {
            forces.push(PointForce {
                force: wall.total(),
                moment: Vector3::zeros(),
                point: wall.point,
            });
        }

        self.arm.step(&tau, &forces);
        self.arm.clamp_velocities(&self.link_velocity_limit);
        self.transmission
            .advance(&self.arm.qd(), &self.velocity_limit, self.dt);
        self.tick += 1;

        let twist = self.arm.payload_twist();
        let (mass, com, inertia) = self.arm.payload_inertia();
        let payload = PayloadState {
            sensor: self.arm.sensor_pose(),
            mass,
            com,
            inertia,
            acceleration: (twist.linear - self.twist.linear) / self.dt,
            angular_velocity: twist.angular,
            angular_acceleration: (twist.angular - self.twist.angular) / self.dt,
        };
        // The forces acted at the pose of the step's start; their lever arms are taken there
        // too, moved with the payload so they stay the same material points.
        let moved = payload.sensor * sensor0.inverse();
        let external = forces.iter().map(|f| {
            (
                moved.rotation * f.force,
                moved.rotation * f.moment,
                moved * nalgebra::Point3::from(f.point),
            )
        });
        let external: Vec<_> = external.map(|(f, m, p)| (f, m, p.coords)).collect();
        let wrench = ideal_reading(&payload, &self.arm.gravity(), external);
        let reading = self.measure(&wrench);
        self.twist = twist;

        let q = self.arm.q();
        self.read_encoders(&q);
        self.tau_last = servo.tau;
        let state = self.joint_state();
        self.refused = false;
        self.late = false;

        let o = sensor0.translation.vector;
        let hand_force = hands.iter().map(|h| h.force).sum();
        let hand_moment = hands
            .iter()
            .map(|h| (h.point - o).cross(&h.force) + h.moment)
            .sum();
        StepOutput {
            state,
            reading,
            truth: Truth {
                hand_force,
                hand_moment,
                hand_point: o,
                wall,
                tool_pose: self.tool_pose(),
                q,
                wrench,
            },
            torque_saturated: servo.saturated.iter().any(|s| *s),
        }
    }
}
