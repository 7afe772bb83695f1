//! The still-arm test and the tare's average, judged as a real encoder and servo allow.
//!
//! A robot reports joint speeds differenced from its encoders: one count in a cycle is a speed
//! of `r / dt` (the RA605's joints resolve `r` = 4.4e-7 to 9.6e-7 rad behind their gears, so
//! 0.4 to 1 mrad/s at 1 kHz), and a servo holding still dithers by a count or two. A test on one
//! cycle's speed sees that dither at full size; the test here is on a low-pass filtered speed,
//! the exponential filter `v <- v + a (qd - v)` with `a = dt / tau` (time constant `tau`,
//! `filter`). Fed with encoder differences `qd = (x_k - x_(k-1)) / dt` it reads exactly
//! `v = (x - m) / tau`, `m` a weighted mean of the earlier positions (`m <- m + a (x - m)`), so
//! a joint that stays within a band of `D` counts never reads more than `D r / tau`, whatever
//! its dither's pattern, and a steady motion reads its own speed after a few `tau`. With the
//! filter as long as `n = tau / dt` cycles this is `D / n` counts a cycle: the threshold
//! [`still_speed`] is derived from the encoder's resolution and the cycle time, and judges the
//! band a still joint keeps, not its raw speed (a filter shorter than a cycle is no filter:
//! `a` is 1 and the bound `D r / dt`).
//!
//! The default band is 50 counts of the coarsest joint's resolution (the RA605's wrist, 50:1
//! behind a 17-bit encoder: 9.6e-7 rad) over the 50 ms filter: 9.6e-4 rad/s (0.055 deg/s).
//! That is 25 times a servo's dither of a count or two, and 4 times the settling of the
//! simulated industrial arm after its start (about 12 such counts on joint 3, 5 at the tare).
//! Any joint turning steadily faster than that, 0.055 deg/s, is not still; one threshold serves
//! every joint, so at the tool that is from about 0.05 mm/s (the wrist) to 0.7 mm/s (the base
//! joints' longer lever). The arm counts as
//! still while every joint's filtered speed stays under the threshold, and a tare needs it
//! still for `samples` cycles in a row.
//!
//! The tare's bias is the mean of the bias estimates `raw - payload weight(q)` over those cycles
//! (an exact running mean for the first `samples` of a still run, an exponential mean of the
//! same length after), with their spread: a reading that varies more than the sensor's noise
//! (a hand resting on the scope, a loose cable) is refused, not averaged in. All of it is
//! allocation-free and updated once per cycle, so the tare's answer comes at once.

use nalgebra::SVector;
use rcm_core::wrench::Wrench;

/// The link-side resolution of the RA605's coarsest joint, rad per count: its 17-bit motor
/// encoders (131072 counts a turn) behind the wrist's 50:1 gear.
pub const RA605_ENCODER_RESOLUTION: f64 = core::f64::consts::TAU / (131072.0 * 50.0);

/// The default band a still joint keeps, in counts of the encoder resolution (see the module).
pub const STILL_BAND_COUNTS: f64 = 50.0;

/// The still threshold, rad/s (m/s): the largest filtered speed of a joint that stays within
/// `band_counts` counts of `resolution` (rad or m per count), for a filter of time constant
/// `filter` run every `period` (s): `band_counts * resolution / max(filter, period)`.
pub fn still_speed(band_counts: f64, resolution: f64, filter: f64, period: f64) -> f64 {
    band_counts * resolution / filter.max(period)
}

/// Settings of the still test and the tare.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StillSettings {
    /// Filtered joint speed below which the arm counts as still, rad/s (m/s): by default
    /// [`still_speed`] of the encoder's resolution and the cycle.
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
            speed: still_speed(STILL_BAND_COUNTS, RA605_ENCODER_RESOLUTION, 0.05, 1e-3),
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
            NotStill::Moving => {
                "tare needs the arm still for the tare's samples (see still_band_counts)"
            }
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

    /// The speeds a robot reports for encoder positions (counts of `r`), differenced per cycle.
    fn differenced(counts: &[i64], r: f64, dt: f64) -> Vec<f64> {
        counts
            .windows(2)
            .map(|w| (w[1] - w[0]) as f64 * r / dt)
            .collect()
    }

    /// The largest filtered speed over a run of one joint's encoder positions.
    fn largest_filtered(s: &StillSettings, counts: &[i64], r: f64, dt: f64) -> f64 {
        let mut e = StillEstimate::<6>::default();
        let mut top = 0.0f64;
        for v in differenced(counts, r, dt) {
            let mut qd = SVector::<f64, 6>::zeros();
            qd[5] = v;
            e.update(s, &qd, dt, sample(1.0));
            top = top.max(e.speed[5].abs());
        }
        top
    }

    #[test]
    fn the_threshold_is_the_band_over_the_filter_in_counts_of_the_encoder() {
        let r = RA605_ENCODER_RESOLUTION;
        assert!((r - 9.587379924e-7).abs() < 1e-15, "{r}");
        let s = StillSettings::default();
        assert_eq!(s.speed, STILL_BAND_COUNTS * r / 0.05);
        assert!((s.speed - 9.587e-4).abs() < 1e-6, "{}", s.speed);
        // At 4 kHz the same filter bounds the same band: the threshold does not change; a
        // filter shorter than the cycle is no filter, and the bound is the raw speed's.
        assert_eq!(still_speed(50.0, r, 0.05, 2.5e-4), s.speed);
        assert_eq!(still_speed(50.0, r, 1e-4, 1e-3), 50.0 * r / 1e-3);
    }

    #[test]
    fn a_joint_that_stays_within_the_band_is_still_whatever_its_dither() {
        let s = StillSettings::default();
        let r = RA605_ENCODER_RESOLUTION;
        let dt = 1e-3;
        let band = STILL_BAND_COUNTS as i64;
        // Within 0 ..= band - 1 counts: a random dither, the worst square waves (the whole band
        // held for a while, then jumped), a count's flicker every cycle.
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let random: Vec<i64> = (0..5000)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x % band as u64) as i64
            })
            .collect();
        let square = |period: usize| -> Vec<i64> {
            (0..5000)
                .map(|k| {
                    if (k / period).is_multiple_of(2) {
                        0
                    } else {
                        band - 1
                    }
                })
                .collect()
        };
        let flicker: Vec<i64> = (0..5000).map(|k| (k % 2) as i64).collect();
        for (name, counts) in [
            ("random", random),
            ("square 1", square(1)),
            ("square 20", square(20)),
            ("square 500", square(500)),
            ("flicker", flicker),
        ] {
            let top = largest_filtered(&s, &counts, r, dt);
            assert!(top <= s.speed, "{name}: {top} > {}", s.speed);
        }
        // The bound is tight: a step of a whole band held reads nearly the threshold, and a step
        // of a band and a tenth is motion.
        let step =
            |n: i64| -> Vec<i64> { (0..2000).map(|k| if k < 1000 { 0 } else { n }).collect() };
        let top = largest_filtered(&s, &step(band), r, dt);
        assert!(
            top > 0.97 * s.speed && top <= s.speed,
            "{top} against {}",
            s.speed
        );
        assert!(largest_filtered(&s, &step(band + band / 10), r, dt) > s.speed);
    }

    #[test]
    fn a_steady_motion_above_the_threshold_is_seen_and_one_below_is_still() {
        let s = StillSettings::default();
        let r = RA605_ENCODER_RESOLUTION;
        let dt = 1e-3;
        // Encoder positions of a joint turning steadily at `f` times the threshold.
        let ramp = |f: f64| -> Vec<i64> {
            (0..1000)
                .map(|k| (f * s.speed * k as f64 * dt / r).floor() as i64)
                .collect()
        };
        let run = |counts: &[i64]| -> Option<usize> {
            let mut e = StillEstimate::<6>::default();
            differenced(counts, r, dt).into_iter().position(|v| {
                let mut qd = SVector::<f64, 6>::zeros();
                qd[2] = v;
                e.update(&s, &qd, dt, sample(1.0));
                !e.is_still(&s)
            })
        };
        let seen = run(&ramp(1.2)).expect("1.2 times the threshold is motion");
        assert!(seen < 200, "seen after {seen} cycles");
        assert_eq!(
            run(&ramp(0.8)),
            None,
            "0.8 times the threshold counts as still"
        );
        // Motion breaks the tare's run.
        let mut e = StillEstimate::<6>::default();
        for _ in 0..150 {
            e.update(&s, &SVector::zeros(), dt, sample(1.0));
        }
        assert!(e.averaged(&s).is_ok());
        for _ in 0..200 {
            e.update(&s, &SVector::from_element(2.0 * s.speed), dt, sample(1.0));
        }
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
