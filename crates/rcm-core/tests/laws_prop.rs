//! Property tests of the control step: for any finite input near the working pose, each law
//! returns a finite command within limits (joint step within `q_dot_max dt`, torques within
//! effort) or a typed refusal, and never panics.

mod common;

use nalgebra::{SVector, Unit, Vector3};
use proptest::prelude::*;
use rcm_core::kinematics::forward;
use rcm_core::laws::{self, CommandState, Input, Params, ServoState, TranslateState};
use rcm_core::rcm::{Shaft, Trocar};
use rcm_core::wrench::Wrench;

fn arrays() -> impl Strategy<Value = ([f64; 6], [f64; 6], [f64; 6], f64, usize)> {
    (
        prop::array::uniform6(-0.6f64..0.6),
        prop::array::uniform6(-3.0f64..3.0),
        prop::array::uniform6(-60.0f64..60.0),
        0.0002f64..0.005,
        1usize..40,
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn steps_stay_finite_and_within_limits((dq, qd, w, dt, steps) in arrays()) {
        let params = Params::new(common::ra605(), common::tool(), common::admittance());
        let q0 = common::ra605_pose();
        let shaft = Shaft::new(&forward(&params.chain, &q0), &params.tool);
        let trocar = Trocar { point: shaft.tip - shaft.z * 0.08, axis: Unit::new_normalize(shaft.z) };
        let q = q0 + SVector::<f64, 6>::from(dq);
        let input = Input {
            q,
            qd: SVector::<f64, 6>::from(qd),
            wrench: Wrench::new(Vector3::new(w[0], w[1], w[2]), Vector3::new(w[3], w[4], w[5]) * 0.1),
            dt,
        };
        let mut t = TranslateState::start(&params, &q, Wrench::zero());
        let mut c = CommandState::start(&params, &q, trocar, Wrench::zero());
        let mut s = ServoState::start(&params, &q, trocar, Wrench::zero());
        for _ in 0..steps {
            for (prev, out) in [
                (t.q_cmd, laws::translate_step(&params, &mut t, &input)),
                (c.q_cmd, laws::command_step(&params, &mut c, &input)),
            ] {
                if let Ok(o) = out {
                    for i in 0..6 {
                        prop_assert!(o.q[i].is_finite() && o.qd[i].is_finite());
                        let j = &params.chain.joints[i];
                        prop_assert!((o.q[i] - prev[i]).abs() <= j.velocity * dt * (1.0 + 1e-12));
                        prop_assert!((o.q[i] - q[i]).abs() <= params.limits.max_deviation + j.velocity * dt + 1e-12);
                    }
                }
            }
            if let Ok(o) = laws::servo_step(&params, &mut s, &input) {
                for i in 0..6 {
                    prop_assert!(o.tau[i].is_finite());
                    prop_assert!(o.tau[i].abs() <= params.chain.joints[i].effort);
                }
            }
        }
    }
}
