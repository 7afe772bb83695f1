//! Runs one control law's step many times on the shipped RA605-710 model, for counting
//! instructions under callgrind, which stays exact on a loaded machine where wall-clock
//! benchmarks move by 20 %:
//!
//! ```sh
//! cargo build --release --example step_count
//! valgrind --tool=callgrind --callgrind-out-file=servo.cg \
//!     target/release/examples/step_count servo 10000
//! callgrind_annotate servo.cg | head -30
//! ```
//!
//! The first argument names the law (translate, command, servo), the second the number of steps.
//! A third argument `primed` takes one step before the loop, so that every counted step starts
//! from a running state (the disturbance observer primed, the feed-forward ramp under way) rather
//! than from a fresh start; it applies to the servo and command laws.

use std::hint::black_box;

use holder_harness::{BENCH_Q_RA605, model_path};
use holder_model::{LoadOptions, load_file};
use nalgebra::{SVector, Unit, Vector3};
use rcm_core::kinematics::forward;
use rcm_core::laws::{self, CommandState, Input, Params, ServoState, TranslateState};
use rcm_core::mass_damper::Admittance;
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::wrench::{self, Wrench};

fn main() {
    let mut args = std::env::args().skip(1);
    let law = args.next().unwrap_or_else(|| "servo".into());
    let steps: usize = match args.next().map(|s| s.parse()) {
        None => 10_000,
        Some(Ok(n)) => n,
        Some(Err(e)) => {
            eprintln!("step_count: the number of steps: {e}");
            std::process::exit(2);
        }
    };
    let primed = match args.next().as_deref() {
        None => false,
        Some("primed") => true,
        Some(other) => {
            eprintln!("step_count: unknown option {other} (primed)");
            std::process::exit(2);
        }
    };
    let model = load_file::<6>(&model_path("ra605_710.urdf"), &LoadOptions::default())
        .unwrap_or_else(|e| {
            eprintln!("step_count: {e}");
            std::process::exit(2);
        });
    let params = Params::new(model.chain, model.tool, Admittance::default_holder());
    // The configuration of the criterion benches (benches/core.rs).
    let q = SVector::from(BENCH_Q_RA605);
    let qd = SVector::<f64, 6>::from_fn(|i, _| 0.3 - 0.1 * i as f64);
    let fk = forward(&params.chain, &q);
    let shaft = Shaft::new(&fk, &params.tool);
    let trocar = Trocar {
        point: shaft.tip - shaft.z * 0.08,
        axis: Unit::new_normalize(shaft.z),
    };
    let sensor = fk.frame(&params.tool.sensor);
    let reading = wrench::payload_wrench(
        &params.tool.payload,
        &sensor.rotation,
        &params.chain.gravity,
    ) + Wrench::new(Vector3::new(1.5, -0.5, 0.2), Vector3::new(0.05, 0.02, 0.0));
    let input = Input {
        q,
        qd,
        wrench: reading,
        dt: 1e-3,
    };
    let bias = Wrench::zero();
    let mut checksum = 0.0;
    match law.as_str() {
        "translate" => {
            let start = TranslateState::start(&params, &q, bias);
            for _ in 0..steps {
                let mut s = start;
                let out = laws::translate_step(black_box(&params), &mut s, black_box(&input));
                checksum += out.map(|o| o.q[0]).unwrap_or(f64::NAN);
            }
        }
        "command" => {
            let mut start = CommandState::start(&params, &q, trocar, bias);
            if primed {
                let _ = laws::command_step(&params, &mut start, &input);
            }
            for _ in 0..steps {
                let mut s = start;
                let out = laws::command_step(black_box(&params), &mut s, black_box(&input));
                checksum += out.map(|o| o.q[0]).unwrap_or(f64::NAN);
            }
        }
        "servo" => {
            let mut start = ServoState::start(&params, &q, trocar, bias);
            if primed {
                let _ = laws::servo_step(&params, &mut start, &input);
            }
            for _ in 0..steps {
                let mut s = start;
                let out = laws::servo_step(black_box(&params), &mut s, black_box(&input));
                checksum += out.map(|o| o.tau[0]).unwrap_or(f64::NAN);
            }
        }
        other => {
            eprintln!("step_count: unknown law {other} (translate, command or servo)");
            std::process::exit(2);
        }
    }
    println!("{steps} {law} steps, checksum {checksum:e}");
}
