//! The still-arm test and the tare's average, judged as a real encoder and servo allow.
//!
//! A robot reports joint speeds differenced from its encoders: one count per cycle is a speed of
//! `r / dt` (the RA605's joints resolve `r` = 6e-7 to 1e-6 rad behind their gears, so 0.6 to
//! 1 mrad/s at 1 kHz), and a servo holding still dithers by a count or two. A test on one
//! cycle's speed against `still_speed` (0.01 rad/s, 10 to 17 counts a cycle) sees that dither
//! and any servo ripple; a test on a low-pass filtered speed (time constant `filter`, 50 ms:
//! about 50 cycles averaged) sees a dither of a count at a fiftieth of its raw size, about
//! 2e-5 rad/s, and still catches a real motion of 0.01 rad/s (0.6 deg/s) within a few time
//! constants. The arm counts as still while every joint's filtered speed stays under
//! `still_speed`, and a tare needs it still for `samples` cycles in a row.
//!
//! The tare's bias is the mean of the bias estimates `raw - payload weight(q)` over those cycles
//! (an exact running mean for the first `samples` of a still run, an exponential mean of the
//! same length after), with their spread: a reading that varies more than the sensor's noise
//! (a hand resting on the scope, a loose cable) is refused, not averaged in. All of it is
//! allocation-free and updated once per cycle, so the tare's answer comes at once.

use nalgebra::SVector;
use rcm_core::wrench::Wrench;

/// Settings of the still test and the tare.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StillSettings {
    /// Filtered joint speed below which the arm counts as still, rad/s (m/s).
    pub speed: f64,
    /// Time constant of the speed filter, s.
    pub filter: f64,
    /// Consecutive still cycles a tare (and a tool-identification sample) averages, at least.
    pub samples: u32,
    /// Largest standard deviation of a force component over the tare's samples, N.
    pub spread_force: f64,
    /// Largest standard deviation of a moment component over the tare's samples, N m.
    pub spread_moment: f64,
}

impl Default for StillSettings {
    fn default() -> Self {
        Self {
            speed: 0.01,
            filter: 0.05,
            samples: 100,
            spread_force: 0.3,
            spread_moment: 0.015,
        }
    }
}

/// Why a tare (or an averaged reading) cannot be had now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NotStill {
    /// The arm has not been still for enough cycles.
    Moving,
    /// The reading varied more than the spread allows while the arm was still.
    Spread,
}

impl NotStill {
    /// The operator's explanation.
    pub fn text(self) -> &'static str {
        match self {
            NotStill::Moving => "tare needs the arm still for the tare's samples (see still_speed)",
            NotStill::Spread => {
                "the sensor's reading varies too much for a tare: release the holder"
            }
        }
    }
}

/// The filtered joint speeds and the running statistics of the bias estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StillEstimate<const N: usize> {
    /// Low-pass filtered joint speeds, rad/s.
    pub speed: SVector<f64, N>,
    /// Consecutive cycles the arm has been still with a finite reading.
    pub run: u32,
    /// Mean of the bias estimates over the still run (sensor frame, N and N m).
    pub mean: [f64; 6],
    /// Their variance, per component.
    pub variance: [f64; 6],
}

impl<const N: usize> Default for StillEstimate<N> {
    fn default() -> Self {
        Self {
            speed: SVector::zeros(),
            run: 0,
            mean: [0.0; 6],
            variance: [0.0; 6],
        }
    }
}

impl<const N: usize> StillEstimate<N> {
    /// One cycle: the measured speeds `qd`, the cycle's `dt` (s), and the bias estimate
    /// `sample` (`None` when the joint state or the reading is unusable).
    pub fn update(
        &mut self,
        settings: &StillSettings,
        qd: &SVector<f64, N>,
        dt: f64,
        sample: Option<Wrench>,
    ) {
        let a = (dt / settings.filter).min(1.0);
        if qd.iter().all(|v| v.is_finite()) {
            self.speed += (qd - self.speed) * a;
        } else {
            self.speed = SVector::repeat(f64::INFINITY);
        }
        let Some(sample) = sample.filter(|s| s.is_finite() && self.is_still(settings)) else {
            self.run = 0;
            return;
        };
        self.run = self.run.saturating_add(1);
        let w = 1.0 / f64::from(self.run.min(settings.samples.max(1)));
        for (k, x) in sample.to_array().into_iter().enumerate() {
            let d = x - self.mean[k];
            self.mean[k] += w * d;
            self.variance[k] = (1.0 - w) * (self.variance[k] + w * d * d);
        }
    }

    /// Whether every joint's filtered speed is under the still speed.
    pub fn is_still(&self, settings: &StillSettings) -> bool {
        self.speed.iter().all(|v| v.abs() <= settings.speed)
    }

    /// Forget the statistics (the payload model changed): a tare waits for a new still run.
    pub fn restart(&mut self) {
        self.run = 0;
    }

    /// The averaged bias estimate, if the arm has been still long enough and the reading was
    /// steady.
    pub fn averaged(&self, settings: &StillSettings) -> Result<Wrench, NotStill> {
        if self.run < settings.samples || !self.is_still(settings) {
            return Err(NotStill::Moving);
        }
        let spread = |k: usize| self.variance[k].max(0.0).sqrt();
        let force = (0..3).map(spread).fold(0.0, f64::max);
        let moment = (3..6).map(spread).fold(0.0, f64::max);
        if !(force <= settings.spread_force && moment <= settings.spread_moment) {
            return Err(NotStill::Spread);
        }
        Ok(Wrench::from_array(self.mean))
    }

    /// The state as numbers, for the controller's snapshot.
    pub fn to_array(&self) -> ([f64; 12], u32) {
        let mut out = [0.0; 12];
        out[..6].copy_from_slice(&self.mean);
        out[6..].copy_from_slice(&self.variance);
        (out, self.run)
    }

    /// The inverse of [`StillEstimate::to_array`], with the filtered speeds.
    pub fn from_parts(speed: SVector<f64, N>, stats: &[f64; 12], run: u32) -> Self {
        let mut mean = [0.0; 6];
        let mut variance = [0.0; 6];
        mean.copy_from_slice(&stats[..6]);
        variance.copy_from_slice(&stats[6..]);
        Self {
            speed,
            run,
            mean,
            variance,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn sample(f: f64) -> Option<Wrench> {
        Some(Wrench::new(Vector3::new(f, 0.0, 0.0), Vector3::zeros()))
    }

    #[test]
    fn an_encoder_dither_is_still_and_a_slow_motion_is_not() {
        let s = StillSettings::default();
        let mut e = StillEstimate::<6>::default();
        // One count of J6 (9.6e-7 rad) back and forth every cycle at 1 kHz: raw speed
        // +-0.96 mrad/s; a 17-count limit cycle on top reads 0.016 rad/s raw.
        for k in 0..400 {
            let v = if k % 2 == 0 { 0.016 } else { -0.016 };
            e.update(&s, &SVector::from_element(v), 1e-3, sample(1.0));
        }
        assert!(e.is_still(&s), "filtered {:?}", e.speed);
        assert!(e.averaged(&s).is_ok());
        // A steady 0.012 rad/s on one joint is motion, and is seen within 0.2 s.
        let mut moving = SVector::<f64, 6>::zeros();
        moving[2] = 0.012;
        let mut seen = None;
        for k in 0..400 {
            e.update(&s, &moving, 1e-3, sample(1.0));
            if seen.is_none() && !e.is_still(&s) {
                seen = Some(k);
            }
        }
        let k = seen.expect("a 0.012 rad/s motion is not still");
        assert!(k < 200, "seen after {k} cycles");
        assert_eq!(e.averaged(&s), Err(NotStill::Moving));
    }

    #[test]
    fn the_tare_is_the_mean_of_its_samples_and_refuses_a_spread() {
        let s = StillSettings::default();
        let mut e = StillEstimate::<6>::default();
        let still = SVector::<f64, 6>::zeros();
        for k in 0..99 {
            e.update(&s, &still, 1e-3, sample(if k % 2 == 0 { 1.1 } else { 0.9 }));
        }
        assert_eq!(
            e.averaged(&s),
            Err(NotStill::Moving),
            "99 samples are too few"
        );
        e.update(&s, &still, 1e-3, sample(1.0));
        let b = e.averaged(&s).unwrap();
        assert!((b.force.x - 1.0).abs() < 2e-3, "mean {}", b.force.x);
        // A hand resting on the scope: +-1 N at random is refused.
        for k in 0..300u64 {
            let x = ((k.wrapping_mul(2654435761) % 1000) as f64 / 500.0 - 1.0) * 1.5;
            e.update(&s, &still, 1e-3, sample(1.0 + x));
        }
        assert_eq!(e.averaged(&s), Err(NotStill::Spread));
        // An unusable reading breaks the run.
        e.update(&s, &still, 1e-3, None);
        assert_eq!(e.run, 0);
    }
}
