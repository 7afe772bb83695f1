//! The golden runs: 10,000 steps of each control law on a fixed input sequence, reduced to a
//! SHA-256 digest of every output bit. Compiled twice, in rcm-core's own tests and in the
//! workspace's, so feature unification in the full workspace cannot change the bits unseen.
//!
//! A deliberate change of a law's output changes its digest: update the constants in
//! `golden.rs` and say why in the commit.

use super::common;
use nalgebra::{SVector, Unit, Vector3};
use rcm_core::kinematics::forward;
use rcm_core::laws::{self, CommandState, Input, Output, Params, ServoState, TranslateState};
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::wrench::Wrench;
use sha2::{Digest, Sha256};

/// Digests of the translate, command-level and servo-level runs.
///
/// Last changed on purpose: the servo law's condition comes from the extreme eigenvalues of the
/// task's Gram matrix by a tridiagonal reduction and Laguerre's iteration
/// (`linalg::sym_extreme_eigenvalues`) instead of all four by Jacobi rotations: the reported
/// condition (`status.condition`) differs in its last bits (9,791 of the 10,000 steps, by at most
/// 2.4e-14 relative); every torque, position, velocity and flag keeps its bits, and the
/// translate and command-level runs are untouched. Before that: condition numbers on
/// unit-consistent Jacobians, the servo task's insertion row and the differential IK's
/// translation rows divided by the scope's length (the tool's tip offset); near a singularity
/// the RCM laws damp their inverse and slow the reference instead of refusing (from
/// `cond_slow`, 25), which the golden runs never reach (their largest conditions are 11.1 servo,
/// 14.6 command).
pub const EXPECTED: [&str; 3] = [
    "f49eb82d7d8ec26b2999d42f8c714ad02c72dfcee899ccef39db8ef6e54a5b65",
    "4a81a8b045fe73d200cd7abad52e14e36cbb63dcdd7b7c7478f12007454c3ace",
    "532fe2945b084630e1f788e7f8f3d911f46277870ee4f4d92e209247f3077a16",
];

/// Steps per golden run.
pub const STEPS: usize = 10_000;

/// The fixed input of step `n`: joints swaying around the start pose, a hand wrench that
/// varies in every axis, a constant 1 ms step.
pub fn input(n: usize) -> Input<6> {
    let t = n as f64 * 1e-3;
    let q0 = common::ra605_pose();
    let mut q = q0;
    let mut qd = SVector::<f64, 6>::zeros();
    for i in 0..6 {
        let w = 0.5 + 0.3 * i as f64;
        q[i] += 0.02 * (w * t).sin();
        qd[i] = 0.02 * w * (w * t).cos();
    }
    let force = Vector3::new(
        2.0 * (0.9 * t).sin(),
        1.5 * (0.7 * t).cos(),
        -3.4 + 0.5 * (2.0 * t).sin(),
    );
    let torque = Vector3::new(
        0.1 * (1.3 * t).sin(),
        -0.2 * (0.4 * t).cos(),
        0.05 * (3.0 * t).sin(),
    );
    Input {
        q,
        qd,
        wrench: Wrench::new(force, torque),
        dt: 1e-3,
    }
}

fn absorb(h: &mut Sha256, out: &Result<Output<6>, rcm_core::CoreError>) -> bool {
    match out {
        Ok(o) => {
            for x in o.q.iter().chain(o.qd.iter()).chain(o.tau.iter()) {
                h.update(x.to_bits().to_le_bytes());
            }
            let s = &o.status;
            for x in [
                s.rcm_error.x,
                s.rcm_error.y,
                s.depth,
                s.pivot_angle,
                s.condition,
                s.trocar_force,
                s.trocar_force_at_grasp,
                s.trocar_force_upper,
                s.tool_speed,
                s.tip_speed,
            ] {
                h.update(x.to_bits().to_le_bytes());
            }
            for x in s.external.to_array() {
                h.update(x.to_bits().to_le_bytes());
            }
            h.update(s.flags.to_le_bytes());
            true
        }
        Err(e) => {
            h.update(format!("{e:?}").as_bytes());
            false
        }
    }
}

/// The golden runs' parameters and trocar.
pub fn setup() -> (Params<6>, Trocar) {
    let params = Params::new(common::ra605(), common::tool(), common::admittance());
    let shaft = Shaft::new(&forward(&params.chain, &common::ra605_pose()), &params.tool);
    (
        params,
        Trocar {
            point: shaft.tip - shaft.z * 0.08,
            axis: Unit::new_normalize(shaft.z),
        },
    )
}

/// Digests of the translate, command-level and servo-level runs, hex.
pub fn digests() -> [String; 3] {
    let (params, trocar) = setup();
    let q0 = common::ra605_pose();
    let bias = laws::tare(&params, &q0, &input(0).wrench);
    let mut hashes = [Sha256::new(), Sha256::new(), Sha256::new()];
    let mut t = TranslateState::start(&params, &q0, bias);
    let mut c = CommandState::start(&params, &q0, trocar, bias);
    let mut s = ServoState::start(&params, &q0, trocar, bias);
    let mut ok = [0usize; 3];
    for n in 0..STEPS {
        let i = input(n);
        ok[0] += absorb(&mut hashes[0], &laws::translate_step(&params, &mut t, &i)) as usize;
        ok[1] += absorb(&mut hashes[1], &laws::command_step(&params, &mut c, &i)) as usize;
        ok[2] += absorb(&mut hashes[2], &laws::servo_step(&params, &mut s, &i)) as usize;
    }
    // Every step of the fixed sequence is a real step, not a refusal.
    assert_eq!(ok, [STEPS; 3], "steps that succeeded");
    hashes.map(|h| h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}
