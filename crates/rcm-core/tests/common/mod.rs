//! Test models built in code (rcm-core cannot read URDF): an RA605-710-like 6-joint arm with a
//! holder tool, a 7-joint arm with the same tool, and helpers shared by the test files.
#![allow(dead_code)]
// Joint limits are the datasheet's rounded figures (6.2832 rad/s, 3.1416 rad), not constants.
#![allow(clippy::approx_constant)]

use nalgebra::{Isometry3, Matrix3, SVector, Translation3, Unit, UnitQuaternion, Vector3};
use rcm_core::chain::STANDARD_GRAVITY;
use rcm_core::mass_damper::Admittance;
use rcm_core::{Chain, Inertia, Joint, JointKind, ToolFrames};

pub mod plant;

fn inertia(mass: f64, com: [f64; 3], diag: [f64; 3]) -> Inertia {
    Inertia {
        mass,
        com: Vector3::from(com),
        inertia: Matrix3::from_diagonal(&Vector3::from(diag)),
    }
}

fn revolute(
    origin: [f64; 3],
    axis: [f64; 3],
    limits: (f64, f64),
    vel: f64,
    effort: f64,
    armature: f64,
    i: Inertia,
) -> Joint {
    Joint {
        kind: JointKind::Revolute,
        origin: Isometry3::from_parts(
            Translation3::from(Vector3::from(origin)),
            UnitQuaternion::identity(),
        ),
        axis: Unit::new_normalize(Vector3::from(axis)),
        lower: limits.0,
        upper: limits.1,
        velocity: vel,
        effort,
        armature,
        inertia: i,
    }
}

/// The holder tool on a flange whose normal is the last link's +y: sensor 15.7 mm out, the shaft
/// offset 0.07 m sideways and parallel to the flange normal, 0.32 m to the tip.
pub fn tool() -> ToolFrames {
    let flange = Isometry3::identity();
    let to_z_along_y =
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -core::f64::consts::FRAC_PI_2);
    let sensor = Isometry3::from_parts(Translation3::new(0.0, 0.0157, 0.0), to_z_along_y);
    let tool = sensor * Isometry3::translation(0.07, 0.0, 0.05);
    ToolFrames {
        flange,
        sensor,
        tool,
        view: tool * Isometry3::translation(0.0, 0.0, 0.32),
        tip_offset: 0.32,
        payload: inertia(0.35, [0.05, 0.0, 0.06], [0.003, 0.003, 0.0002]),
    }
}

/// [`tool`] carrying another payload (sensor frame).
pub fn tool_with(payload: Inertia) -> ToolFrames {
    ToolFrames { payload, ..tool() }
}

/// A payload of `mass` kg at `com` (sensor frame, m) with the principal inertia `diag` about it
/// (kg m^2, sensor axes).
pub fn payload(mass: f64, com: [f64; 3], diag: [f64; 3]) -> Inertia {
    inertia(mass, com, diag)
}

/// An RA605-710-like arm (kinematics from the reference, inertias the estimates; the tool's
/// mass folded into the last link).
pub fn ra605() -> Chain<6> {
    ra605_carrying(&tool())
}

/// [`ra605`] with the payload of the tool `t` folded into its last link.
pub fn ra605_carrying(t: &ToolFrames) -> Chain<6> {
    let link6 = inertia(0.2, [0.0, -0.008, 0.0], [5e-5, 9e-5, 5e-5])
        .combined(&t.payload.transformed(&t.sensor));
    Chain {
        base: Isometry3::identity(),
        gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
        joints: [
            revolute(
                [0.0, 0.0, 0.375],
                [0.0, 0.0, 1.0],
                (-2.8798, 2.8798),
                6.2832,
                300.0,
                0.45,
                inertia(6.0, [0.0, 0.01, -0.06], [0.032, 0.032, 0.024]),
            ),
            revolute(
                [0.0, 0.030, 0.0],
                [1.0, 0.0, 0.0],
                (-2.1817, 1.4835),
                5.0265,
                380.0,
                0.45,
                inertia(5.5, [0.0, 0.0, 0.15], [0.060, 0.060, 0.011]),
            ),
            revolute(
                [0.0, 0.0, 0.340],
                [1.0, 0.0, 0.0],
                (-0.9599, 3.2289),
                7.3304,
                150.0,
                0.09,
                inertia(3.5, [0.0, 0.03, 0.03], [0.010, 0.008, 0.010]),
            ),
            revolute(
                [0.0, 0.0, 0.040],
                [0.0, 1.0, 0.0],
                (-3.3161, 3.3161),
                7.7493,
                100.0,
                0.06,
                inertia(2.0, [0.0, 0.18, 0.0], [0.016, 0.002, 0.016]),
            ),
            revolute(
                [0.0, 0.338, 0.0],
                [1.0, 0.0, 0.0],
                (-2.0071, 2.0071),
                7.8540,
                38.0,
                0.016,
                inertia(0.8, [0.0, 0.03, 0.0], [0.00075, 0.00064, 0.00075]),
            ),
            revolute(
                [0.0, 0.0865, 0.0],
                [0.0, 1.0, 0.0],
                (-6.2832, 6.2832),
                12.566,
                24.0,
                0.006,
                link6,
            ),
        ],
    }
}

/// A 7-joint arm with alternating axes (an LBR-iiwa-like layout) carrying the same tool.
pub fn arm7() -> Chain<7> {
    let t = tool();
    let last = inertia(0.3, [0.0, 0.02, 0.0], [2e-4, 2e-4, 2e-4])
        .combined(&t.payload.transformed(&t.sensor));
    let lim = |deg: f64| (-deg.to_radians(), deg.to_radians());
    Chain {
        base: Isometry3::identity(),
        gravity: Vector3::new(0.0, 0.0, -STANDARD_GRAVITY),
        joints: [
            revolute(
                [0.0, 0.0, 0.1575],
                [0.0, 0.0, 1.0],
                lim(170.0),
                1.71,
                320.0,
                0.3,
                inertia(4.0, [0.0, -0.03, 0.12], [0.1, 0.09, 0.02]),
            ),
            revolute(
                [0.0, 0.0, 0.2025],
                [0.0, 1.0, 0.0],
                lim(120.0),
                1.71,
                320.0,
                0.3,
                inertia(4.0, [0.0, 0.06, 0.08], [0.05, 0.018, 0.044]),
            ),
            revolute(
                [0.0, 0.0, 0.2045],
                [0.0, 0.0, 1.0],
                lim(170.0),
                1.75,
                176.0,
                0.1,
                inertia(3.0, [0.0, 0.03, 0.13], [0.08, 0.075, 0.01]),
            ),
            revolute(
                [0.0, 0.0, 0.2155],
                [0.0, -1.0, 0.0],
                lim(120.0),
                2.27,
                176.0,
                0.1,
                inertia(2.7, [0.0, 0.067, 0.034], [0.03, 0.01, 0.029]),
            ),
            revolute(
                [0.0, 0.0, 0.1845],
                [0.0, 0.0, 1.0],
                lim(170.0),
                2.44,
                110.0,
                0.05,
                inertia(1.7, [0.0, 0.021, 0.076], [0.02, 0.018, 0.005]),
            ),
            revolute(
                [0.0, 0.0, 0.2155],
                [0.0, 1.0, 0.0],
                lim(120.0),
                3.14,
                40.0,
                0.02,
                inertia(1.8, [0.0, 0.0006, 0.0004], [0.005, 0.0036, 0.0047]),
            ),
            revolute(
                [0.0, 0.081, 0.0],
                [0.0, 1.0, 0.0],
                lim(175.0),
                3.14,
                40.0,
                0.01,
                last,
            ),
        ],
    }
}

/// A non-singular RA605 pose with the scope pointing roughly down.
pub fn ra605_pose() -> SVector<f64, 6> {
    SVector::<f64, 6>::from([0.1, 0.35, 0.45, 0.15, -1.1, 0.2])
}

/// A non-singular 7-joint pose.
pub fn arm7_pose() -> SVector<f64, 7> {
    SVector::<f64, 7>::from([0.1, 0.5, 0.1, -1.2, 0.2, 0.8, 0.3])
}

/// Default admittance for tests.
pub fn admittance() -> Admittance {
    Admittance::default_holder()
}

/// A small deterministic pseudo-random generator (xorshift) for trajectories.
pub struct Rng(pub u64);

impl Rng {
    /// Uniform in [-1, 1).
    pub fn unit(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// A smooth trajectory q(t) = q0 + sum_k a_k sin(w_k t + phi_k) with its exact derivatives.
pub struct Trajectory<const N: usize> {
    q0: SVector<f64, N>,
    terms: [(SVector<f64, N>, f64, f64); 3],
}

impl<const N: usize> Trajectory<N> {
    /// A random trajectory around `q0` with amplitude `amp` (rad) and rates up to 3 rad/s.
    pub fn random(q0: SVector<f64, N>, amp: f64, rng: &mut Rng) -> Self {
        let mut terms = [(SVector::<f64, N>::zeros(), 0.0, 0.0); 3];
        for term in terms.iter_mut() {
            let a = SVector::<f64, N>::from_fn(|_, _| amp * rng.unit());
            *term = (a, 1.0 + 2.0 * rng.unit().abs(), 3.0 * rng.unit());
        }
        Self { q0, terms }
    }

    /// Position, velocity and acceleration at time t.
    pub fn at(&self, t: f64) -> (SVector<f64, N>, SVector<f64, N>, SVector<f64, N>) {
        let mut q = self.q0;
        let mut qd = SVector::<f64, N>::zeros();
        let mut qdd = SVector::<f64, N>::zeros();
        for (a, w, phi) in &self.terms {
            q += a * (w * t + phi).sin();
            qd += a * (w * (w * t + phi).cos());
            qdd -= a * (w * w * (w * t + phi).sin());
        }
        (q, qd, qdd)
    }
}
