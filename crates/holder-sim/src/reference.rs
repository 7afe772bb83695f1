//! A built-in HIWIN RA605-710 model with the endoscope tool, from the public figures in the
//! project's robot reference (kinematics from HIWIN's description; masses, inertias and rotor
//! inertias are estimates). It lets the simulator and its tests run without a URDF; the binary
//! prefers `models/ra605_710.urdf` through the model loader when it is present.
//!
//! Tool: the flange is the last link's origin with its normal along the last link's +y; the
//! sensor (ATI Mini45 class, 15.7 mm thick) sits on it with z along that normal; the scope's
//! tool frame is 50 mm further along z, and the tip 320 mm past the tool origin. The payload
//! (bracket, scope, camera head) is 0.35 kg with its centre of mass 60 mm past the sensor.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use rcm_core::chain::STANDARD_GRAVITY;
use rcm_core::{Chain, Inertia, Joint, JointKind, ToolFrames};

/// Sensor thickness between flange and tool side, m.
pub const SENSOR_THICKNESS: f64 = 0.0157;
/// Distance from the sensor origin to the tool frame on the shaft, m.
pub const TOOL_OFFSET: f64 = 0.05;
/// Scope working length from the tool origin to the tip, m.
pub const TIP_OFFSET: f64 = 0.32;
/// Payload mass (bracket, scope, camera head), kg.
pub const PAYLOAD_MASS: f64 = 0.35;
/// Payload centre of mass past the sensor origin along the sensor z axis, m.
pub const PAYLOAD_COM: f64 = 0.06;

/// Gear ratios of the six drives (motor turns per joint turn).
pub const GEAR_RATIOS: [f64; 6] = [80.0, 100.0, 80.0, 108.0, 80.0, 50.0];

fn diag(x: f64, y: f64, z: f64) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(x, y, z))
}

/// The RA605-710 chain: base at the world origin, gravity down the world z axis, the tool's
/// payload folded into the last link (as holder-model loads a URDF).
#[allow(
    clippy::approx_constant,
    reason = "the limits are the vendor's rounded figures, not 2 pi"
)]
pub fn ra605_chain() -> Chain<6> {
    // (origin xyz, axis, lower, upper, velocity, effort, armature, mass, com, inertia diagonal)
    type Row = (
        [f64; 3],
        [f64; 3],
        f64,
        f64,
        f64,
        f64,
        f64,
        f64,
        [f64; 3],
        [f64; 3],
    );
    let rows: [Row; 6] = [
        (
            [0.0, 0.0, 0.375],
            [0.0, 0.0, 1.0],
            -2.8798,
            2.8798,
            6.2832,
            300.0,
            0.45,
            6.0,
            [0.0, 0.01, -0.06],
            [0.032, 0.032, 0.024],
        ),
        (
            [0.0, 0.030, 0.0],
            [1.0, 0.0, 0.0],
            -2.1817,
            1.4835,
            5.0265,
            380.0,
            0.45,
            5.5,
            [0.0, 0.0, 0.15],
            [0.060, 0.060, 0.011],
        ),
        (
            [0.0, 0.0, 0.340],
            [1.0, 0.0, 0.0],
            -0.9599,
            3.2289,
            7.3304,
            150.0,
            0.10,
            3.5,
            [0.0, 0.03, 0.03],
            [0.010, 0.008, 0.010],
        ),
        (
            [0.0, 0.0, 0.040],
            [0.0, 1.0, 0.0],
            -3.3161,
            3.3161,
            7.7493,
            100.0,
            0.06,
            2.0,
            [0.0, 0.18, 0.0],
            [0.016, 0.002, 0.016],
        ),
        (
            [0.0, 0.338, 0.0],
            [1.0, 0.0, 0.0],
            -2.0071,
            2.0071,
            7.8540,
            38.0,
            0.016,
            0.8,
            [0.0, 0.03, 0.0],
            [0.00075, 0.00064, 0.00075],
        ),
        (
            [0.0, 0.0865, 0.0],
            [0.0, 1.0, 0.0],
            -6.2832,
            6.2832,
            12.566,
            24.0,
            0.006,
            0.2,
            [0.0, -0.008, 0.0],
            [5e-5, 9e-5, 5e-5],
        ),
    ];
    let joints = rows.map(
        |(o, a, lower, upper, velocity, effort, armature, mass, com, i)| Joint {
            kind: JointKind::Revolute,
            origin: Isometry3::from_parts(
                Translation3::new(o[0], o[1], o[2]),
                UnitQuaternion::identity(),
            ),
            axis: nalgebra::Unit::new_normalize(Vector3::new(a[0], a[1], a[2])),
            lower,
            upper,
            velocity,
            effort,
            armature,
            inertia: Inertia {
                mass,
                com: Vector3::new(com[0], com[1], com[2]),
                inertia: diag(i[0], i[1], i[2]),
            },
        },
    );
    let mut joints = joints;
    // As holder-model loads a URDF, the last link carries the tool it holds.
    let tool = endoscope_tool();
    joints[5].inertia = joints[5]
        .inertia
        .combined(&tool.payload.transformed(&tool.sensor));
    Chain {
        base: Isometry3::identity(),
        joints,
        gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
    }
}

/// The endoscope tool on the RA605 flange, frames in the last link's frame.
pub fn endoscope_tool() -> ToolFrames {
    // The flange normal is link 6's +y: a quarter turn about x maps z onto +y.
    let flange = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -core::f64::consts::FRAC_PI_2),
    );
    let sensor = flange * Isometry3::translation(0.0, 0.0, SENSOR_THICKNESS);
    let tool = sensor * Isometry3::translation(0.0, 0.0, TOOL_OFFSET);
    let view = tool * Isometry3::translation(0.0, 0.0, TIP_OFFSET);
    // A slender scope with a camera head near the sensor: inertia of a 0.35 kg body about its
    // centre of mass, small about the shaft axis.
    let payload = Inertia {
        mass: PAYLOAD_MASS,
        com: Vector3::new(0.0, 0.0, PAYLOAD_COM),
        inertia: diag(2.0e-3, 2.0e-3, 2.0e-4),
    };
    ToolFrames {
        flange,
        sensor,
        tool,
        view,
        tip_offset: TIP_OFFSET,
        payload,
    }
}
