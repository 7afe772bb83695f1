//! The small-mass model against the paper's discrete recurrence (eq. 18) and the continuous
//! response of `M x'' + B x' = F`, its clamp, its parameter checks, and the force deadband.

use nalgebra::Vector3;
use proptest::prelude::*;
use rcm_core::CoreError;
use rcm_core::mass_damper::{Admittance, Deadband, MassDamper};

/// The continuous response from rest to a constant force F: velocity (m/s) and position (m).
fn continuous(m: f64, b: f64, f: f64, t: f64) -> (f64, f64) {
    let tau = m / b;
    let v = f / b * (1.0 - (-t / tau).exp());
    let x = f / b * (t - tau * (1.0 - (-t / tau).exp()));
    (v, x)
}

#[test]
fn velocity_form_matches_the_eq18_recurrence() {
    let (m, b, dt) = (2.0, 60.0, 1e-3);
    // A clamp far out of reach, so the two forms must agree.
    let md = MassDamper::new(m, b, 1e9).unwrap();
    let (mut x, mut v) = (0.0, 0.0);
    // Eq. 18 from rest: x_{-1} = x_0 = 0.
    let (mut x1, mut x2) = (0.0f64, 0.0f64);
    let (mut max_diff, mut max_x) = (0.0f64, 0.0f64);
    for n in 1..=5000 {
        let t = n as f64 * dt;
        let f = 4.0 * (7.0 * t).sin() + 1.5 * (31.0 * t).cos() + 0.5;
        (x, v) = md.step_position(x, v, f, dt);
        let xr = (f * dt * dt + (2.0 * m + b * dt) * x1 - m * x2) / (m + b * dt);
        x2 = x1;
        x1 = xr;
        max_diff = max_diff.max((x - xr).abs());
        max_x = max_x.max(x.abs());
    }
    // The forms are algebraically identical; only rounding separates them. Eq. 18 carries the
    // velocity as a difference of positions, so each step's rounding (about 2 eps |x|) enters
    // its slow mode amplified by (M + B dt) / (B dt) = 34 and stays there (the position is an
    // integrator): the bound grows linearly with the step count, 4e-11 here after 5000 steps.
    let rel = max_diff / max_x;
    let bound = 5000.0 * 2.0 * f64::EPSILON * (m + b * dt) / (b * dt);
    eprintln!("velocity form vs eq. 18: relative difference {rel:.2e} (bound {bound:.2e})");
    assert!(
        rel < bound,
        "difference {max_diff:e} m for motion of {max_x} m, bound {bound:e}"
    );
    assert!(bound < 1e-10);
    assert!(x.abs() > 1e-3, "the test force must move the mass");
}

#[test]
fn first_order_convergence_to_the_continuous_response() {
    let (m, b, f, t_end) = (2.0, 60.0, 5.0, 0.1);
    let md = MassDamper::new(m, b, 1e9).unwrap();
    let (v_true, x_true) = continuous(m, b, f, t_end);
    let mut errors = [0.0f64; 3];
    for (k, steps) in [100usize, 200, 400].into_iter().enumerate() {
        let dt = t_end / steps as f64;
        let (mut x, mut v) = (0.0, 0.0);
        for _ in 0..steps {
            (x, v) = md.step_position(x, v, f, dt);
        }
        errors[k] = (v - v_true).abs() / v_true + (x - x_true).abs() / x_true;
        eprintln!("dt {dt:.1e} s: relative error {:.3e}", errors[k]);
    }
    for k in 0..2 {
        let ratio = errors[k] / errors[k + 1];
        assert!(
            (1.8..2.2).contains(&ratio),
            "error ratio {ratio} when dt halves (errors {errors:?})"
        );
    }
    assert!(errors[2] < 1e-2, "error at the finest dt {}", errors[2]);
}

#[test]
fn zero_mass_is_a_pure_damper() {
    let md = MassDamper::new(0.0, 50.0, 1.0).unwrap();
    // v = F / B at once, whatever the previous velocity: 3 N / 50 N s/m = 0.06 m/s.
    assert!((md.step(0.4, 3.0, 1e-3) - 0.06).abs() < 1e-15);
    assert!((md.step(-0.2, 3.0, 0.5) - 0.06).abs() < 1e-15);
    assert_eq!(md.time_constant(), 0.0);
}

#[test]
fn steady_speed_is_force_over_damping() {
    let md = MassDamper::new(2.0, 60.0, 1.0).unwrap();
    // 5 N / 60 N s/m = 0.08333 m/s, independent of the mass.
    assert!((md.steady_speed(5.0) - 5.0 / 60.0).abs() < 1e-15);
    let mut v = 0.0;
    for _ in 0..2000 {
        v = md.step(v, 5.0, 1e-3);
    }
    assert!(
        (v - 5.0 / 60.0).abs() < 1e-12,
        "after 2 s (60 time constants) v = {v}"
    );
    // After one time constant (33.3 ms) about 63.2 % of the steady speed.
    let md = MassDamper::new(2.0, 60.0, 1.0).unwrap();
    assert!((md.time_constant() - 2.0 / 60.0).abs() < 1e-15);
    let dt = 1e-5;
    let steps = (md.time_constant() / dt).round() as usize;
    let mut v = 0.0;
    for _ in 0..steps {
        v = md.step(v, 5.0, dt);
    }
    let fraction = v / md.steady_speed(5.0);
    assert!(
        (fraction - (1.0 - (-1.0f64).exp())).abs() < 1e-3,
        "{fraction}"
    );
}

#[test]
fn clamp_holds_and_release_is_jump_free() {
    let (m, b, dt, vmax) = (2.0, 60.0, 1e-3, 0.1);
    let md = MassDamper::new(m, b, vmax).unwrap();
    // 30 N would give 0.5 m/s steady: the clamp must hold at 0.1 m/s.
    let mut v = 0.0;
    for _ in 0..1000 {
        v = md.step(v, 30.0, dt);
        assert!(v <= vmax);
    }
    assert_eq!(v, vmax);
    // Release: the decay starts from the stored, clamped 0.1 m/s:
    // v = 2 * 0.1 / (2 + 60 * 0.001) = 0.0970874 m/s, not from a hidden 0.5 m/s.
    let v1 = md.step(v, 0.0, dt);
    assert!((v1 - 0.2 / 2.06).abs() < 1e-15, "{v1}");
    let mut prev = v1;
    for _ in 0..500 {
        let next = md.step(prev, 0.0, dt);
        // Each step loses at most the fraction B dt / (M + B dt) = 2.9 %.
        assert!(next < prev && prev - next <= prev * 0.06 / 2.06 + 1e-15);
        prev = next;
    }
}

#[test]
fn varying_dt_tracks_the_continuous_response() {
    let (m, b, f) = (2.0, 60.0, 5.0);
    let md = MassDamper::new(m, b, 1e9).unwrap();
    // A repeatable jittery period between 0.5 ms and 1.5 ms.
    let (mut x, mut v, mut t) = (0.0, 0.0, 0.0);
    let mut seed = 12345u64;
    while t < 0.2 {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let dt = 0.5e-3 + 1e-3 * ((seed >> 11) as f64 / (1u64 << 53) as f64);
        (x, v) = md.step_position(x, v, f, dt);
        t += dt;
    }
    let (v_true, x_true) = continuous(m, b, f, t);
    // Backward Euler's position lag is about F/B * dt (here <= 0.083 m/s * 1.5 ms = 0.125 mm).
    assert!((x - x_true).abs() < 1.3e-4, "x {x} vs {x_true}");
    assert!((v - v_true).abs() < 1e-3 * v_true, "v {v} vs {v_true}");
}

#[test]
fn constructors_refuse_bad_parameters() {
    let bad = [
        (-0.1, 60.0, 0.1),
        (2.0, 0.0, 0.1),
        (2.0, -1.0, 0.1),
        (2.0, 60.0, 0.0),
        (2.0, 60.0, -0.1),
        (f64::NAN, 60.0, 0.1),
        (2.0, f64::INFINITY, 0.1),
        (2.0, 60.0, f64::NAN),
    ];
    for (m, b, s) in bad {
        assert!(
            matches!(
                MassDamper::new(m, b, s),
                Err(CoreError::InvalidParameter(_))
            ),
            "accepted M={m} B={b} vmax={s}"
        );
    }
    assert!(MassDamper::new(0.0, 1.0, 1.0).is_ok());
    assert!(Deadband::new(-0.1, 0.5).is_err());
    assert!(Deadband::new(0.5, -0.1).is_err());
    assert!(Deadband::new(f64::NAN, 0.5).is_err());
    let d = Admittance::default_holder();
    assert!(
        Admittance::new(
            d.translation,
            d.rotation,
            d.force_deadband,
            d.moment_deadband,
            -1.0,
            0.0
        )
        .is_err()
    );
    assert!(
        Admittance::new(
            d.translation,
            d.rotation,
            d.force_deadband,
            d.moment_deadband,
            0.0,
            f64::NAN
        )
        .is_err()
    );
}

#[test]
fn bad_step_inputs_skip_the_step() {
    let md = MassDamper::new(2.0, 60.0, 0.1).unwrap();
    assert_eq!(md.step(0.05, 3.0, 0.0), 0.05);
    assert_eq!(md.step(0.05, 3.0, -1e-3), 0.05);
    assert_eq!(md.step(0.05, 3.0, f64::NAN), 0.05);
    assert_eq!(md.step(0.05, f64::INFINITY, 1e-3), 0.05);
    assert_eq!(md.step(f64::NAN, 3.0, 0.0), 0.0);
    assert_eq!(md.step_position(1.0, 0.05, f64::NAN, 1e-3), (1.0, 0.05));
    let v = md.step_vec(
        Vector3::new(0.01, 0.0, 0.0),
        Vector3::new(f64::NAN, 0.0, 0.0),
        1e-3,
    );
    assert_eq!(v, Vector3::new(0.01, 0.0, 0.0));
    // A force near f64::MAX still ends at the clamp, in its direction.
    let v = md.step_vec(Vector3::zeros(), Vector3::new(1e308, 1e308, 0.0), 1e-3);
    assert!((v.norm() - 0.1).abs() < 1e-15 && (v.x - v.y).abs() < 1e-15);
}

#[test]
fn vector_step_clamps_the_norm_and_keeps_direction() {
    let md = MassDamper::new(2.0, 60.0, 0.1).unwrap();
    let f = Vector3::new(30.0, -40.0, 0.0);
    let mut v = Vector3::zeros();
    for _ in 0..1000 {
        v = md.step_vec(v, f, 1e-3);
    }
    assert!((v.norm() - 0.1).abs() < 1e-15);
    // Direction (0.6, -0.8, 0).
    assert!((v.x - 0.06).abs() < 1e-15 && (v.y + 0.08).abs() < 1e-15 && v.z == 0.0);
    // Below the clamp the vector step is the scalar step per component.
    let small = Vector3::new(1.0, -2.0, 0.5);
    let vv = md.step_vec(Vector3::new(0.01, 0.0, -0.02), small, 1e-3);
    let expected = Vector3::new(
        md.step(0.01, 1.0, 1e-3),
        md.step(0.0, -2.0, 1e-3),
        md.step(-0.02, 0.5, 1e-3),
    );
    assert!((vv - expected).norm() < 1e-17);
}

#[test]
fn deadband_hand_values() {
    let d = Deadband::new(0.5, 0.5).unwrap();
    assert_eq!(d.apply(0.3), 0.0);
    assert_eq!(d.apply(-0.5), 0.0);
    // In the ramp: (0.75 - 0.5)^2 / (2 * 0.5) = 0.0625.
    assert!((d.apply(0.75) - 0.0625).abs() < 1e-15);
    assert!((d.apply(-0.75) + 0.0625).abs() < 1e-15);
    // Beyond the ramp: 2 - 0.5 - 0.25 = 1.25.
    assert!((d.apply(2.0) - 1.25).abs() < 1e-15);
    assert_eq!(Deadband::none().apply(-0.123), -0.123);
    assert_eq!(d.apply(f64::NAN), 0.0);
}

/// Central and one-sided numerical derivatives of the deadband.
fn slope(d: &Deadband, x: f64, h: f64) -> (f64, f64) {
    let left = (d.apply(x) - d.apply(x - h)) / h;
    let right = (d.apply(x + h) - d.apply(x)) / h;
    (left, right)
}

#[test]
fn deadband_is_continuous_and_c1_at_both_ends() {
    let d = Deadband::new(0.5, 0.4).unwrap();
    let h = 1e-7;
    for x in [0.5, 0.9, -0.5, -0.9] {
        // Continuity: the output changes by no more than the slope bound times the step.
        assert!((d.apply(x + h) - d.apply(x - h)).abs() <= 2.0 * h + 1e-15);
        // C1: the one-sided slopes agree (0 at the threshold, 1 at the end of the ramp).
        let (l, r) = slope(&d, x, h);
        assert!((l - r).abs() < 1e-5, "slopes {l} and {r} at {x}");
    }
    let (_, r) = slope(&d, 0.5, h);
    assert!(r.abs() < 1e-5);
    let (l, _) = slope(&d, 0.9, h);
    assert!((l - 1.0).abs() < 1e-5);
}

#[test]
fn deadband_vector_keeps_direction() {
    let d = Deadband::new(0.5, 0.5).unwrap();
    let v = Vector3::new(1.2, -1.6, 0.0); // norm 2, deadbanded norm 1.25
    let out = d.apply_vec(v);
    assert!((out.norm() - 1.25).abs() < 1e-15);
    assert!((out.normalize() - v.normalize()).norm() < 1e-15);
    assert_eq!(d.apply_vec(Vector3::new(0.2, 0.3, 0.1)), Vector3::zeros());
}

#[test]
fn admittance_defaults_are_valid_and_hold_still_below_the_deadband() {
    let a = Admittance::default_holder();
    // The defaults pass the validating constructors.
    let t = MassDamper::new(
        a.translation.mass(),
        a.translation.damping(),
        a.translation.max_speed(),
    );
    let r = MassDamper::new(
        a.rotation.mass(),
        a.rotation.damping(),
        a.rotation.max_speed(),
    );
    assert_eq!(t.unwrap(), a.translation);
    assert_eq!(r.unwrap(), a.rotation);
    assert!(a.translation.max_speed() < 0.5);
    // A residual 0.4 N after tare does not make the holder creep.
    let mut v = Vector3::zeros();
    for _ in 0..1000 {
        v = a.step_translation(v, Vector3::zeros(), Vector3::new(0.4, 0.0, 0.0), 1e-3);
    }
    assert_eq!(v, Vector3::zeros());
    // A hold spring of 20 N/m pulls a 1 cm offset back: drive -0.2 N.
    let s = Admittance::new(
        a.translation,
        a.rotation,
        a.force_deadband,
        a.moment_deadband,
        20.0,
        0.0,
    )
    .unwrap();
    let v = s.step_translation(
        Vector3::zeros(),
        Vector3::new(0.01, 0.0, 0.0),
        Vector3::zeros(),
        1e-3,
    );
    assert!((v.x - (-0.2 * 1e-3 / (2.0 + 0.06))).abs() < 1e-15);
}

proptest! {
    #[test]
    fn step_stays_within_the_clamp(
        m in 0.0f64..10.0, b in 0.01f64..500.0, vmax in 0.001f64..2.0,
        v0 in -10.0f64..10.0, f in -1e4f64..1e4, dt in -0.01f64..0.1,
    ) {
        let md = MassDamper::new(m, b, vmax).unwrap();
        let v = md.step(v0, f, dt);
        prop_assert!(v.is_finite() && v.abs() <= vmax);
    }

    #[test]
    fn deadband_is_monotone_with_slope_at_most_one(
        a in 0.0f64..2.0, r in 0.0f64..2.0, x in -5.0f64..5.0, dx in 0.0f64..1.0,
    ) {
        let d = Deadband::new(a, r).unwrap();
        let (y0, y1) = (d.apply(x), d.apply(x + dx));
        prop_assert!(y1 >= y0);
        prop_assert!(y1 - y0 <= dx + 1e-12);
        prop_assert!(d.apply(x).abs() <= x.abs());
    }
}
