//! The whole control loop in one process, in lockstep: holder-sim's world (the rapier arm, its
//! servo, the patient, the surgeon's hand, the load cell) beside holderd's own controller
//! (`holderd::daemon::build`), joined as `holder up --mode lockstep` joins them, without the
//! processes and the wire formats in between.
//!
//! Per tick k, as in `holder_sim::process` and `holderd::daemon` in lockstep: the operator's
//! request due at tick k and the deadman heartbeat (every 10 ticks) go with joint state k; the
//! controller steps on joint state k paired with the load cell's record of tick k (in SI, as the
//! sensor driver converts the counts); its command is handed to the servo; the world steps to
//! tick k + 1. The ground truth of that step (the hand's true wrench, the true tool pose and
//! the arm's own state) is what the tests judge by; the controller never sees it.

use std::path::{Path, PathBuf};

use holder_model::LoadOptions;
use holder_msgs::joint_state_flags;
use holder_sim::plant::PlantConfig;
use holder_sim::scenario::Scenario;
use holder_sim::servo::Command;
use holder_sim::sim::{DOF, JointState, Sim, SimConfig, StepOutput};
use holderd::config::Loaded;
use holderd::controller::{Action, CommandMode, Controller, CycleInput, CycleOutput, WrenchIn};
use nalgebra::SVector;

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A plant from `config/plants/NAME.toml`.
pub fn plant(name: &str) -> PlantConfig {
    PlantConfig::from_file(&root().join(format!("config/plants/{name}.toml"))).expect("plant")
}

/// What one tick gave: the controller's input and output, and the world's step after the
/// command (the joint state and truth of tick k + 1).
pub struct Tick {
    /// The controller's input of tick k.
    pub input: CycleInput<DOF>,
    /// Its output.
    pub output: CycleOutput<DOF>,
    /// The world's step from tick k to k + 1 under that command.
    pub step: StepOutput,
}

/// The simulator and the controller in lockstep.
pub struct Rig {
    /// The simulated world.
    pub sim: Sim,
    /// holderd's controller, built from the configuration as the daemon builds it.
    pub controller: Controller<DOF>,
    script: Vec<(u64, Action, [f64; 4])>,
    next_request: usize,
    request_seq: u64,
    last: StepOutput,
}

impl Rig {
    /// Builds both from one robot model `urdf` (the simulator's plant perturbs it, the
    /// controller believes it), the daemon's configuration lines `config` (TOML, after
    /// `[robot] urdf = ...`), the plant, the scenario (its operator script and pedal are played)
    /// and the load cell's noise as a multiple of its default (0 = noise-free).
    pub fn new(
        urdf: &Path,
        config: &str,
        plant: PlantConfig,
        scenario: Scenario,
        noise_scale: f64,
    ) -> Rig {
        let text = format!("[robot]\nurdf = {:?}\n{config}", urdf.display().to_string());
        let loaded = Loaded::from_str(&text, &root().join("test.toml")).expect("configuration");
        let urdf_text = std::fs::read_to_string(urdf).expect("URDF");
        let (model, controller) =
            holderd::daemon::build::<DOF>(&loaded, &urdf_text, &LoadOptions::default())
                .expect("controller");
        let mut sim_config = SimConfig {
            rate_hz: loaded.config.robot.rate_hz,
            plant,
            ..SimConfig::default()
        };
        // As `holder-sim`'s defaults: a 10-cycle command timeout, noise seed 1.
        sim_config.servo.timeout = 10.0 / sim_config.rate_hz;
        sim_config.loadcell.seed = 1;
        sim_config.loadcell.force_noise *= noise_scale;
        sim_config.loadcell.torque_noise *= noise_scale;
        let script = scenario
            .operator
            .iter()
            .filter_map(|step| {
                let action = Action::from_code(step.action_code()?.code())?;
                let mut arg = step.arg;
                if step.action == "register" && arg[0] == 0.0 {
                    arg[0] = scenario.insertion_depth;
                }
                Some((((step.at * sim_config.rate_hz).round()) as u64, action, arg))
            })
            .collect();
        let mut sim = Sim::new(&model.chain, &model.tool, &sim_config, scenario).expect("sim");
        let last = sim.step_zero();
        Rig {
            sim,
            controller,
            script,
            next_request: 0,
            request_seq: 0,
            last,
        }
    }

    /// One tick: the controller answers the current joint state, the world steps.
    pub fn tick(&mut self) -> Tick {
        let out = self.last;
        let s = &out.state;
        let mut requests = 0;
        let (mut request_seq, mut request_arg) = (0, [0.0; 4]);
        if self.sim.scenario().deadman && s.tick.is_multiple_of(10) {
            requests |= Action::Deadman.bit();
        }
        if let Some(&(at, action, arg)) = self.script.get(self.next_request)
            && at <= s.tick
        {
            self.next_request += 1;
            self.request_seq += 1;
            requests |= action.bit();
            request_seq = self.request_seq;
            request_arg = arg;
        }
        let r = &out.reading.si;
        let time_ns = (s.time * 1e9).round() as u64;
        let input = CycleInput::<DOF> {
            tick: s.tick,
            robot_time_ns: time_ns,
            q: SVector::from(s.q),
            qd: SVector::from(s.qd),
            tau: SVector::from(s.tau),
            joint_flags: flags(s),
            wrench: WrenchIn {
                seq: s.tick,
                stamp_ns: time_ns,
                force: [r[0], r[1], r[2]],
                torque: [r[3], r[4], r[5]],
                flags: 0,
            },
            requests,
            request_seq,
            request_arg,
            raised: 0,
        };
        let output = self.controller.step(&input);
        let v: [f64; DOF] = output.values.into();
        let command = match output.mode {
            CommandMode::Position => Command::Position {
                q: v,
                qd: output.velocity.into(),
            },
            CommandMode::Torque => Command::Torque { tau: v },
            CommandMode::Hold => Command::Hold,
            CommandMode::Brake => Command::Brake,
        };
        self.sim.command(command);
        let step = self.sim.step();
        self.last = step;
        Tick {
            input,
            output,
            step,
        }
    }
}

/// The joint state's flags as the simulator process sets them.
fn flags(s: &JointState) -> u32 {
    let mut f = joint_state_flags::SIMULATED;
    if s.braked {
        f |= joint_state_flags::BRAKED;
    }
    if s.command_timeout {
        f |= joint_state_flags::COMMAND_TIMEOUT;
    }
    if s.command_refused {
        f |= joint_state_flags::COMMAND_REFUSED;
    }
    if s.late_command {
        f |= joint_state_flags::LATE_COMMAND;
    }
    f
}
