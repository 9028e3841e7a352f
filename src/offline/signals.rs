//! The Kalman filter's inputs against its state over one run: each SIP's wheel speeds and each gyro sample as the
//! devices reported them, and the filter's wheel speeds and yaw rate after each step (paper section 3). The signals
//! figure draws them with the truth.

use crate::fusion::{Estimator, EstimatorConfig};
use crate::measurement::Measurement;

/// The series of one run, each sorted by time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Signals {
    /// (t s, left mm/s, right mm/s) as the encoders reported them, before alpha
    pub wheels: Vec<(f64, f64, f64)>,
    /// (t s, yaw rate deg/s) as the gyro reported it, bias included; saturated samples left out
    pub gyro: Vec<(f64, f64)>,
    /// (t s, left mm/s, right mm/s, yaw rate deg/s): the filter's state after each gyro step, calibrated and
    /// bias-free
    pub filtered: Vec<(f64, f64, f64, f64)>,
}

impl Signals {
    /// Runs the estimator configured by `cfg` over `measurements` in order.
    pub fn of_run(cfg: &EstimatorConfig, measurements: &[Measurement]) -> Signals {
        let mut est = Estimator::new(cfg.clone());
        let mut s = Signals::default();
        for m in measurements {
            est.handle(m);
            match m {
                Measurement::Wheels(w) => s.wheels.push((w.t, w.left, w.right)),
                Measurement::Gyro(g) if !g.saturated => {
                    s.gyro.push((g.t, g.rate));
                    if let Some(f) = est.filter_state() {
                        s.filtered.push((g.t, f.x[0], f.x[1], f.x[2].to_degrees()));
                    }
                }
                Measurement::Gyro(_) | Measurement::Gps(_) => {}
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::{GyroRate, WheelSpeeds};

    #[test]
    fn the_filter_state_follows_the_gyro_once_its_bias_is_known() {
        let mut cfg = EstimatorConfig::default();
        cfg.gyro.initial_bias_deg_s = Some(0.5);
        let mut ms = Vec::new();
        for i in 0..50 {
            let t = 0.01 * i as f64;
            if i % 10 == 0 {
                ms.push(Measurement::Wheels(WheelSpeeds {
                    t,
                    left: 100.0,
                    right: 100.0,
                    odometry: None,
                }));
            }
            ms.push(Measurement::Gyro(GyroRate {
                t,
                rate: 0.5,
                saturated: false,
                source: Default::default(),
            }));
        }
        let s = Signals::of_run(&cfg, &ms);
        assert_eq!(s.wheels.len(), 5);
        assert_eq!(s.wheels[0], (0.0, 100.0, 100.0));
        assert_eq!(s.gyro.len(), 50);
        assert!(!s.filtered.is_empty());
        let &(_, left, right, yaw) = s.filtered.last().unwrap();
        assert!((left - 100.0).abs() < 1.0, "{left}");
        assert!((right - 100.0).abs() < 1.0, "{right}");
        assert!(yaw.abs() < 0.05, "{yaw}");
    }
}
