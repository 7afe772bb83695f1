//! The industrial plant's effects, each measured in the physics it models: the elastic joint's
//! unseen deflection under its load, the backlash's lost motion on reversal, the position
//! interface's lag, the kinematic error at the tool, the rotated load cell's reading; and the
//! shipped industrial plant parses, runs bit for bit and refuses bad fields.

use std::path::PathBuf;

use holder_sim::loadcell::LoadCellConfig;
use holder_sim::plant::PlantConfig;
use holder_sim::reference::ra605_710;
use holder_sim::scenario::Scenario;
use holder_sim::servo::Command;
use holder_sim::sim::{Sim, SimConfig};
use nalgebra::{SVector, UnitQuaternion, Vector3};

fn config_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// A world on `plant` with a noise-free, unquantised load cell; `free` moves the trocar far
/// away so that the body wall neither helps nor loads the arm.
fn world(plant: PlantConfig, free: bool) -> Sim {
    let loadcell = LoadCellConfig {
        force_noise: 0.0,
        torque_noise: 0.0,
        force_resolution: 0.0,
        torque_resolution: 0.0,
        ..LoadCellConfig::default()
    };
    world_with(plant, loadcell, free)
}

/// A world on `plant` with the load cell `loadcell`; `free` as in [`world`].
fn world_with(plant: PlantConfig, loadcell: LoadCellConfig, free: bool) -> Sim {
    let config = SimConfig {
        plant,
        loadcell,
        ..SimConfig::default()
    };
    let robot = ra605_710().unwrap();
    let mut sim = Sim::new(
        &robot.chain,
        &robot.tool,
        &config,
        Scenario::hands_off(10.0),
    )
    .unwrap();
    if free {
        let mut far = sim.scenario().trocar.clone();
        far.position = [5.0, 5.0, 5.0];
        sim.set_trocar(far);
    }
    sim
}

fn elastic_plant() -> PlantConfig {
    PlantConfig {
        name: "elastic".into(),
        joint_stiffness: [1.0e5, 1.0e5, 5.0e4, 1.0e4, 1.0e4, 4.0e3],
        joint_damping: [27.0, 37.0, 12.0, 1.5, 1.4, 0.3],
        ..PlantConfig::default()
    }
}

/// Steps `n` times holding the measured start position.
fn hold(sim: &mut Sim, n: usize) {
    let q = sim.joint_state().q;
    for _ in 0..n {
        sim.command(Command::Position { q, qd: [0.0; 6] });
        sim.step();
    }
}

#[test]
fn an_elastic_joint_deflects_by_its_load_over_its_stiffness_unseen_by_the_encoder() {
    let plant = elastic_plant();
    let mut sim = world(plant.clone(), true);
    hold(&mut sim, 500);
    let q = sim.arm().q();
    let load = sim.arm().plant_gravity_torque();
    let measured = sim.joint_state().q;
    let mut worst = 0.0f64;
    for i in 0..6 {
        let motor = sim.transmission().joint(i).unwrap().theta;
        let deflection = q[i] - motor;
        let expected = load[i] / plant.joint_stiffness[i];
        println!(
            "joint {}: load {:+.3} N m, link - motor {:+.4e} rad, load / K {:+.4e} rad",
            i + 1,
            load[i],
            deflection,
            expected
        );
        worst = worst.max((deflection - expected).abs());
        // The encoder reads the motor, not the link.
        assert_eq!(measured[i], motor, "joint {}", i + 1);
    }
    // J2 carries 19 N m at the start pose: 1.9e-4 rad of deflection (J3: 2.0e-4 rad); at rest
    // the link is off the motor by load / K to 1e-7 rad.
    assert!(
        (load[1] / plant.joint_stiffness[1]).abs() > 1e-4,
        "J2 is loaded"
    );
    assert!(worst < 1e-7, "deflection off load / K by {worst:.2e} rad");

    // Rigid joints: the encoder reads the link itself.
    let mut rigid = world(PlantConfig::default(), true);
    hold(&mut rigid, 100);
    assert!(rigid.transmission().joint(1).is_none());
    assert_eq!(rigid.joint_state().q, rigid.arm().q());
}

#[test]
fn backlash_loses_its_width_of_motion_on_reversal() {
    // The lost-motion test of a reducer's datasheet: the input (motor) held, a torque applied
    // to the output (link) one way then the other; the output's travel between the two is the
    // backlash plus the spring's 2 T / K. J1 turns about the vertical, so a pure moment M about
    // world z is exactly its torque and gravity does not load it.
    let width_arcmin = 2.0;
    let plant = PlantConfig {
        backlash_arcmin: [width_arcmin, 0.0, 0.0, 0.0, 0.0, 0.0],
        ..elastic_plant()
    };
    let b = plant.backlash(0);
    let k = plant.joint_stiffness[0];
    let m = 2.0; // N m
    let hand = format!(
        "name = \"reversal\"\nduration = 1.0\n\
         [[hand]]\nkind = \"force\"\ngrasp = 0.0\naxes = \"world\"\nshape = \"pulse\"\n\
         start = 0.1\nduration = 0.4\nrise = 0.05\nmoment = [0.0, 0.0, {m}]\n\
         [[hand]]\nkind = \"force\"\ngrasp = 0.0\naxes = \"world\"\nshape = \"pulse\"\n\
         start = 0.6\nduration = 0.4\nrise = 0.05\nmoment = [0.0, 0.0, {}]\n",
        -m
    );
    let scenario = Scenario::from_toml(&hand, "reversal.toml").unwrap();
    let lost = |plant: PlantConfig| {
        let config = SimConfig {
            plant,
            ..SimConfig::default()
        };
        let robot = ra605_710().unwrap();
        let mut sim = Sim::new(&robot.chain, &robot.tool, &config, scenario.clone()).unwrap();
        let mut far = sim.scenario().trocar.clone();
        far.position = [5.0, 5.0, 5.0];
        sim.set_trocar(far);
        let mut at = Vec::new();
        for tick in 1..=950 {
            sim.command(Command::Hold);
            let out = sim.step();
            if tick == 450 || tick == 950 {
                let motor = sim.transmission().joint(0).unwrap().theta;
                at.push((out.truth.q[0] - motor, out.truth.hand_moment.z));
            }
        }
        let ((plus, m_plus), (minus, m_minus)) = (at[0], at[1]);
        println!(
            "link - motor {plus:+.4e} rad under {m_plus:+.2} N m, {minus:+.4e} rad under \
             {m_minus:+.2} N m"
        );
        plus - minus
    };
    let travel = lost(plant);
    let spring = 2.0 * m / k;
    println!(
        "backlash {b:.4e} rad: travel {travel:.4e} rad = {:.4e} rad + 2 M / K {spring:.1e} rad",
        travel - spring
    );
    assert!(
        (travel - spring - b).abs() < 0.01 * b,
        "lost motion {:.4e} against {b:.4e}",
        travel - spring
    );
    // Without backlash the same reversal travels by the spring alone.
    let travel = lost(elastic_plant());
    assert!((travel - spring).abs() < 0.01 * b, "{travel:e}");
}

/// The link positions of joint 2 under a ramp command on `plant`, one per step.
fn ramp_response(plant: PlantConfig, steps: usize) -> Vec<f64> {
    let mut sim = world(plant, true);
    let q0 = sim.joint_state().q;
    let rate = 0.2; // rad/s
    let dt = sim.dt();
    let mut out = Vec::with_capacity(steps);
    for k in 0..steps {
        let mut q = q0;
        q[1] += rate * k as f64 * dt;
        let mut qd = [0.0; 6];
        qd[1] = rate;
        sim.command(Command::Position { q, qd });
        out.push(sim.step().truth.q[1]);
    }
    out
}

#[test]
fn the_position_interface_adds_its_period_less_one_step_to_a_ramps_lag() {
    // Transport 2 steps either way; the interface takes a setpoint every 4 steps and ramps to
    // it over the next 4: a ramp's reference then lags by 2 + 4 - 1 = 5 steps instead of 2.
    let delayed = PlantConfig {
        command_delay_steps: 2,
        ..PlantConfig::default()
    };
    let streamed = PlantConfig {
        interface_period_steps: 4,
        ..delayed.clone()
    };
    let n = 300;
    let off = ramp_response(delayed, n);
    let on = ramp_response(streamed, n);
    // After the start transient, the streamed link is the delayed one shifted by `lag` steps.
    let misfit = |lag: usize| {
        (150..n)
            .map(|k| (on[k] - off[k - lag]).abs())
            .fold(0.0, f64::max)
    };
    let fits: Vec<f64> = (0..6).map(misfit).collect();
    let shown: Vec<String> = fits.iter().map(|f| format!("{f:.2e}")).collect();
    println!(
        "largest misfit (rad) of the streamed ramp to the delayed one shifted by 0..6 steps: {shown:?}"
    );
    let step = 0.2 * 1e-3; // the ramp's travel per step, rad
    assert!(
        fits[3] < 0.01 * step,
        "shifted by 3 steps: {:.3e} rad",
        fits[3]
    );
    assert!(
        fits[2] > 0.9 * step && fits[4] > 0.9 * step,
        "and by no other: {fits:?}"
    );
}

#[test]
fn the_interface_ramps_a_step_over_one_period_after_the_next_take() {
    let plant = PlantConfig {
        command_delay_steps: 2,
        interface_period_steps: 4,
        ..PlantConfig::default()
    };
    let mut sim = world(plant, true);
    let q0 = sim.joint_state().q;
    let mut target = q0;
    target[1] += 1e-3;
    // The step is handed over at tick 5: it reaches the interface at tick 7, is taken at tick 8
    // and ramped over ticks 8..12. The servo's reference (its torque's position term) moves only
    // from the step from tick 8 on.
    let mut tau = Vec::new();
    for k in 0..14 {
        let q = if k < 5 { q0 } else { target };
        sim.command(Command::Position { q, qd: [0.0; 6] });
        let out = sim.step();
        tau.push(out.state.tau[1]);
    }
    let change: Vec<f64> = tau.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    println!("J2 torque change per step: {change:.3?}");
    // Steps 0..8 hold (the rest's own tiny motion); from tick 8 on the reference ramps by a
    // quarter of the step each step, at 0.25 rad/s (with the drive's velocity and acceleration
    // feed-forward of that slope: hundreds of N m at once).
    assert!(change[..7].iter().all(|c| *c < 1.0), "{change:?}");
    assert!(change[7] > 10.0, "the ramp starts at tick 8: {change:?}");
}

#[test]
fn the_kinematic_error_puts_the_true_tool_a_fraction_of_a_mm_off_the_models_fk() {
    let robot = ra605_710().unwrap();
    let (chain, tool) = (robot.chain, robot.tool);
    let tool_error = |plant: PlantConfig| {
        let mut sim = world(plant, false);
        let out = sim.step_zero();
        let q = SVector::from(out.state.q);
        let fk = rcm_core::kinematics::forward(&chain, &q).frame(&tool.tool);
        let truth = out.truth.tool_pose;
        let dp = (truth.translation.vector - fk.translation.vector).norm();
        let da = (truth.rotation * fk.rotation.inverse()).angle();
        (dp, da)
    };
    let (dp, da) = tool_error(PlantConfig::default());
    println!("no kinematic error: tool {dp:.2e} m, {da:.2e} rad from the model's FK");
    assert!(dp < 1e-12 && da < 1e-12);
    let off = PlantConfig::default();
    let (plant_chain, _) = off.perturb(&chain, &tool);
    assert!(
        (0..6).all(|i| plant_chain.joints[i].origin == chain.joints[i].origin),
        "with the error off the simulated chain is the model's, bit for bit"
    );

    let industrial = PlantConfig::from_file(&config_dir().join("plants/industrial.toml")).unwrap();
    let kinematic = PlantConfig {
        link_offset_error_mm: industrial.link_offset_error_mm,
        link_angle_error_deg: industrial.link_angle_error_deg,
        joint_offset_error_deg: industrial.joint_offset_error_deg,
        perturbation_seed: industrial.perturbation_seed,
        ..PlantConfig::default()
    };
    let (dp, da) = tool_error(kinematic.clone());
    println!(
        "industrial kinematic error (seed {}): tool {:.3} mm, {:.4} deg from the model's FK",
        kinematic.perturbation_seed,
        dp * 1e3,
        da.to_degrees()
    );
    assert!(
        (0.1e-3..0.5e-3).contains(&dp),
        "a calibrated arm's error: {dp:.3e} m"
    );
    // Over seeds, the tool error stays of the calibrated order.
    let spread: Vec<f64> = (0..8)
        .map(|seed| {
            tool_error(PlantConfig {
                perturbation_seed: seed,
                ..kinematic.clone()
            })
            .0 * 1e3
        })
        .collect();
    println!("tool error over seeds 0..8, mm: {spread:.3?}");
    assert!(spread.iter().all(|e| (0.03..1.0).contains(e)), "{spread:?}");
}

#[test]
fn a_rotated_load_cell_reads_the_wrench_turned_by_its_mount() {
    let angle_deg = 1.0;
    let offset_mm = [1.0, 0.0, 0.0];
    let plant = PlantConfig {
        sensor_rotation_deg: [angle_deg, 0.0, 0.0],
        sensor_offset_mm: offset_mm,
        ..PlantConfig::default()
    };
    let mut sim = world(plant, true);
    let out = sim.step_zero();
    let truth = out.truth.wrench;
    let read = Vector3::new(out.reading.si[0], out.reading.si[1], out.reading.si[2]);
    let moment = Vector3::new(out.reading.si[3], out.reading.si[4], out.reading.si[5]);
    // The payload hangs along the sensor's z axis; the mount turns the frame about x by 1 deg,
    // perpendicular to the weight, so the reading's force is turned by exactly 1 deg.
    let turned = truth.force.angle(&read).to_degrees();
    println!(
        "true force {:.4?} N, read {:.4?} N: turned by {turned:.5} deg",
        truth.force, read
    );
    assert!((turned - angle_deg).abs() < 1e-3, "turned by {turned} deg");
    assert!((read.norm() - truth.force.norm()).abs() < 1e-6);
    // About the shifted origin the moment gains -p x F (F of 4.9 N, p of 1 mm: 4.9 mN m).
    let r = UnitQuaternion::from_scaled_axis(Vector3::x() * angle_deg.to_radians());
    let p = Vector3::from(offset_mm) * 1e-3;
    let expected = r.inverse() * (truth.torque - p.cross(&truth.force));
    println!("moment read {moment:.5?} N m, expected {expected:.5?} N m");
    assert!((moment - expected).norm() < 1e-6);
    assert!(
        (moment - truth.torque).norm() > 3e-3,
        "the offset shows in the moment"
    );

    // Mounted as the model says, the reading is the true wrench.
    let mut exact = world(PlantConfig::default(), true);
    let out = exact.step_zero();
    let w = out.truth.wrench.to_array();
    assert!((0..6).all(|i| (out.reading.si[i] - w[i]).abs() < 1e-6));
}

#[test]
fn the_industrial_plant_parses_and_bad_fields_are_refused() {
    let plant = PlantConfig::from_file(&config_dir().join("plants/industrial.toml")).unwrap();
    assert_eq!(plant.name, "industrial");
    assert!((0..6).all(|i| plant.elastic(i)));
    assert_eq!(plant.interface_period_steps, 4);
    let refused = [
        (
            "joint_stiffness = [-1.0, 0, 0, 0, 0, 0]\n",
            "joint_stiffness[0]",
        ),
        (
            "joint_damping = [1.0, 0, 0, 0, 0, 0]\n",
            "need a positive joint_stiffness",
        ),
        (
            "backlash_arcmin = [0, 1.0, 0, 0, 0, 0]\n",
            "need a positive joint_stiffness",
        ),
        (
            "joint_stiffness = [1e5, 0, 0, 0, 0, 0]\nbacklash_arcmin = [120.0, 0, 0, 0, 0, 0]\n",
            "at most 60",
        ),
        ("interface_period_steps = 1000\n", "interface_period_steps"),
        ("link_offset_error_mm = -0.1\n", "link_offset_error_mm"),
        ("joint_offset_error_deg = nan\n", "joint_offset_error_deg"),
        ("sensor_rotation_deg = [0, 0, 45]\n", "sensor_rotation_deg"),
        ("sensor_offset_mm = [0, inf, 0]\n", "sensor_offset_mm"),
        ("joint_stiffnes = [0, 0, 0, 0, 0, 0]\n", "unknown field"),
    ];
    for (text, needle) in refused {
        let err = PlantConfig::from_toml(text, "bad.toml").unwrap_err();
        let message = format!("{err}: {:?}", std::error::Error::source(&err));
        assert!(message.contains(needle), "{text}: {message}");
    }
}

#[test]
fn the_industrial_plant_holds_still_at_every_supported_rate() {
    // The elastic coupling is implicit: stable at 500 Hz and at 4 kHz alike. The drive holds its
    // motors; the links rest deflected, within a few encoder counts of motion.
    let plant = PlantConfig::from_file(&config_dir().join("plants/industrial.toml")).unwrap();
    for rate_hz in [500.0, 1000.0, 4000.0] {
        let config = SimConfig {
            rate_hz,
            plant: plant.clone(),
            ..SimConfig::default()
        };
        let robot = ra605_710().unwrap();
        let mut sim =
            Sim::new(&robot.chain, &robot.tool, &config, Scenario::hands_off(1.0)).unwrap();
        let q0 = sim.arm().q();
        let steps = (0.4 * rate_hz) as usize;
        let mut fastest = 0.0f64;
        for k in 0..steps {
            sim.command(Command::Hold);
            let out = sim.step();
            if k > steps / 2 {
                let qd = sim.arm().qd();
                fastest = fastest.max(qd.iter().fold(0.0, |m, v| m.max(v.abs())));
            }
            assert!(out.truth.q.iter().all(|v| v.is_finite()));
        }
        let q = sim.arm().q();
        let moved = (0..6).map(|i| (q[i] - q0[i]).abs()).fold(0.0, f64::max);
        println!(
            "{rate_hz} Hz: links moved {moved:.2e} rad, fastest {fastest:.2e} rad/s late in the hold"
        );
        assert!(
            moved < 1e-3 && fastest < 1e-2,
            "{rate_hz} Hz: {moved:e} rad, {fastest:e} rad/s"
        );
    }
}

/// The load cell's largest per-axis force standard deviation (N) over the first `n` ticks of a
/// hold on `plant`, with the default (noisy) sensor.
fn reading_spread(plant: PlantConfig, n: usize) -> f64 {
    let mut sim = world_with(plant, LoadCellConfig::default(), false);
    let mut samples = Vec::new();
    for _ in 0..n {
        sim.command(Command::Hold);
        let out = sim.step();
        samples.push(out.reading.si);
    }
    (0..3)
        .map(|k| {
            let mean = samples.iter().map(|w| w[k]).sum::<f64>() / n as f64;
            let var = samples.iter().map(|w| (w[k] - mean).powi(2)).sum::<f64>() / n as f64;
            var.sqrt()
        })
        .fold(0.0, f64::max)
}

/// The shipped industrial plant starts settled (`settle_s`): its elastic joints ring when the
/// hold first latches, and over a tare's 100 cycles the reading would spread past the tare's
/// bound (0.3 N); after the settle it spreads by the sensor's noise alone.
#[test]
fn the_industrial_plant_starts_settled_and_its_reading_is_steady_for_a_tare() {
    let shipped = PlantConfig::from_file(&config_dir().join("plants/industrial.toml")).unwrap();
    assert!(shipped.settle_s >= 0.2, "{}", shipped.settle_s);
    let settled = reading_spread(shipped.clone(), 100);
    let latched = reading_spread(
        PlantConfig {
            settle_s: 0.0,
            ..shipped
        },
        100,
    );
    assert!(settled < 0.1, "settled: {settled} N");
    assert!(latched > 0.3, "at the latch: {latched} N");
}
