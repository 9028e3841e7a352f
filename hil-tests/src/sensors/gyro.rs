//! The Systron Donner QRS14 rate gyro, as its analog output reaches the ADC: true yaw rate scaled with a small
//! scale-factor error, plus a constant bias (the paper's 0.4 deg/s), a bias that wanders slowly (random walk),
//! white noise, clipping at the +/-64 deg/s range, then quantised by the board's ADC.

use gyro_adc::Conversion;
use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Everything about the emulated sensor a scenario may set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GyroSensorParams {
    /// Constant zero-rate bias, deg/s (the paper measured 0.4).
    pub bias_dps: f64,
    /// White noise on each sample, 1-sigma, deg/s.
    pub noise_dps: f64,
    /// Bias random walk, deg/s per square root of second: after t seconds the wander has spread
    /// `bias_walk_dps_per_sqrt_s * sqrt(t)` (1-sigma).
    pub bias_walk_dps_per_sqrt_s: f64,
    /// Scale-factor error: the sensor reports `true_rate * (1 + scale_error)`.
    pub scale_error: f64,
    /// Output voltage law and ADC: the same constants the driver converts with (sign, zero level, sensitivity,
    /// range where the output clips, ADC bits and reference).
    pub electrical: Conversion,
    pub seed: u64,
}

impl Default for GyroSensorParams {
    fn default() -> Self {
        GyroSensorParams {
            bias_dps: 0.4,
            noise_dps: 0.05,
            bias_walk_dps_per_sqrt_s: 0.0005,
            scale_error: 0.002,
            electrical: Conversion::default(),
            seed: 0x9e0,
        }
    }
}

/// One emulated QRS14 with its ADC channel. Samples must be taken in time order.
#[derive(Clone, Debug)]
pub struct GyroSensor {
    params: GyroSensorParams,
    rng: StdRng,
    wander_dps: f64,
    last_t: Option<f64>,
}

impl GyroSensor {
    pub fn new(params: GyroSensorParams) -> Self {
        GyroSensor {
            rng: StdRng::seed_from_u64(params.seed),
            params,
            wander_dps: 0.0,
            last_t: None,
        }
    }

    pub fn params(&self) -> &GyroSensorParams {
        &self.params
    }

    /// The sensor's bias right now (constant part plus the wander so far), deg/s: what a perfect bias estimator
    /// would find.
    pub fn true_bias_dps(&self) -> f64 {
        self.params.bias_dps + self.wander_dps
    }

    /// The rate the sensor would indicate before clipping and quantisation, without noise, for a true yaw rate.
    pub fn noiseless_dps(&self, yaw_rate_rad_s: f64) -> f64 {
        yaw_rate_rad_s.to_degrees() * (1.0 + self.params.scale_error) + self.true_bias_dps()
    }

    /// The ADC counts of one sample taken at world time `t` (seconds) while the robot turns at `yaw_rate_rad_s`
    /// (counter-clockwise positive).
    pub fn sample(&mut self, t: f64, yaw_rate_rad_s: f64) -> u16 {
        if let Some(last) = self.last_t {
            let dt = (t - last).max(0.0);
            let step: f64 = StandardNormal.sample(&mut self.rng);
            self.wander_dps += step * self.params.bias_walk_dps_per_sqrt_s * dt.sqrt();
        }
        self.last_t = Some(t);
        let noise: f64 = StandardNormal.sample(&mut self.rng);
        let e = &self.params.electrical;
        let indicated =
            (self.noiseless_dps(yaw_rate_rad_s) + noise * self.params.noise_dps).clamp(-e.range_dps, e.range_dps);
        let counts = e.dps_to_counts_exact(indicated).round();
        counts.clamp(0.0, f64::from(e.full_scale_counts())) as u16
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mean_rate(sensor: &mut GyroSensor, yaw_rate: f64, n: usize) -> f64 {
        let c = sensor.params().electrical;
        let sum: f64 = (0..n)
            .map(|i| c.reading(sensor.sample(i as f64 * 0.01, yaw_rate)).dps)
            .sum();
        sum / n as f64
    }

    #[test]
    fn at_rest_reads_the_bias() {
        let mut s = GyroSensor::new(GyroSensorParams {
            bias_walk_dps_per_sqrt_s: 0.0,
            ..GyroSensorParams::default()
        });
        let m = mean_rate(&mut s, 0.0, 20_000);
        // 0.05 deg/s noise over 20000 samples: standard error 0.00035 deg/s; the noise dithers the 0.031 deg/s steps.
        assert!((m - 0.4).abs() < 0.002, "mean {m}");
        assert_eq!(s.true_bias_dps(), 0.4);
    }

    #[test]
    fn turning_adds_the_scaled_rate() {
        let mut s = GyroSensor::new(GyroSensorParams {
            bias_walk_dps_per_sqrt_s: 0.0,
            ..GyroSensorParams::default()
        });
        let m = mean_rate(&mut s, 30f64.to_radians(), 5_000);
        assert!((m - (30.0 * 1.002 + 0.4)).abs() < 0.005, "mean {m}");
    }

    #[test]
    fn clips_at_the_range_and_the_rails() {
        let mut s = GyroSensor::new(GyroSensorParams::default());
        assert_eq!(s.sample(0.0, 200f64.to_radians()), 4095);
        assert_eq!(s.sample(0.01, -200f64.to_radians()), 0);
        let c = s.params().electrical;
        assert!(c.reading(s.sample(0.02, 100f64.to_radians())).saturated);
    }

    #[test]
    fn bias_wanders_slowly_and_reproducibly() {
        let params = GyroSensorParams {
            bias_walk_dps_per_sqrt_s: 0.01,
            ..GyroSensorParams::default()
        };
        let run = |p: GyroSensorParams| {
            let mut s = GyroSensor::new(p);
            let counts: Vec<u16> = (0..6000).map(|i| s.sample(i as f64 * 0.01, 0.0)).collect();
            (counts, s.true_bias_dps())
        };
        let (a, bias_a) = run(params.clone());
        let (b, bias_b) = run(params.clone());
        assert_eq!(a, b);
        assert_eq!(bias_a, bias_b);
        assert_ne!(bias_a, 0.4);
        // 60 s at 0.01 deg/s/sqrt(s): 1-sigma 0.077 deg/s; five sigma is a generous bound.
        assert!((bias_a - 0.4).abs() < 0.39, "{bias_a}");
        let (c, _) = run(GyroSensorParams { seed: 1, ..params });
        assert_ne!(a, c);
    }
}
