//! The real estimator behind the fusion task.

use super::fusion_task::Fusion;
use crate::fusion::{Estimator, EstimatorConfig};
use crate::geodesy::Datum;
use crate::landmarks::Landmark;
use crate::measurement::Measurement;
use crate::pose::Pose;
use crate::protocol::finite;
use crate::protocol::reply::{EstimatorReport, FixAgeReport};
use std::collections::BTreeMap;

pub struct EstimatorFusion {
    estimator: Estimator,
}

impl EstimatorFusion {
    pub fn new(config: EstimatorConfig) -> Self {
        EstimatorFusion {
            estimator: Estimator::new(config),
        }
    }
}

/// The serde name of a unit enum (`"good"`), for the protocol's plain strings.
fn name_of<T: serde::Serialize>(value: &T) -> Option<String> {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
}

impl Fusion for EstimatorFusion {
    fn handle(&mut self, measurement: &Measurement) {
        self.estimator.handle(measurement);
    }

    fn pose(&self) -> Pose {
        self.estimator.pose()
    }

    fn report(&self) -> EstimatorReport {
        let status = self.estimator.status();
        let pose = self.estimator.pose();
        let mut details = BTreeMap::new();
        for (key, value) in [
            ("gyro_bias_status", serde_json::to_value(status.gyro_bias)),
            ("gps_status", serde_json::to_value(status.gps)),
            ("effective_axle", serde_json::to_value(status.effective_axle)),
            ("rejected", serde_json::to_value(status.rejected)),
            ("saturated", serde_json::to_value(status.saturated)),
            ("late", serde_json::to_value(status.late)),
            ("gaps", serde_json::to_value(status.gaps)),
            ("filter_rejects", serde_json::to_value(status.filter_rejects)),
        ] {
            if let Ok(value) = value {
                details.insert(key.to_string(), value);
            }
        }
        // The fused global filter's counters (rejected fixes, resets, its bias), once `mode = "fuse"` has started it.
        if let Some(Ok(value)) = status.fused.map(serde_json::to_value) {
            details.insert("fused".to_string(), value);
        }
        EstimatorReport {
            source: pose.source,
            heading_source: status.heading_source,
            gyro_bias: status.gyro_bias.bias_deg_s.and_then(finite),
            gps: name_of(&status.gps.state),
            distance: finite(status.distance),
            since_good_fix: pose.since_good_fix.as_ref().map(FixAgeReport::from),
            measurements: status.measurements,
            details,
        }
    }

    fn mark(&self, label: &str) -> Landmark {
        self.estimator.mark(label)
    }

    fn datum(&self) -> Option<Datum> {
        self.estimator.status().gps.datum
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::{GyroRate, GyroSource, WheelSpeeds};

    #[test]
    fn status_reports_the_effective_axle_learned_while_turning() {
        // Turning in place at 30 deg/s with a true effective axle of 1.2 x 600 mm, against a configured beta of 1:
        // four 3 s turns, 2 s still between them (the gyro's bias is 0 and measured at the first rest).
        let mut fusion = EstimatorFusion::new(EstimatorConfig::default());
        let rate: f64 = 30.0;
        let half = 0.5 * rate.to_radians() * 1.2 * 600.0;
        let mut t = 0.0;
        for turn in 0..5 {
            for k in 0..500 {
                let turning = turn > 0 && k < 300;
                if k % 10 == 0 {
                    let v = if turning { half } else { 0.0 };
                    fusion.handle(&Measurement::Wheels(WheelSpeeds {
                        t,
                        left: -v,
                        right: v,
                        odometry: None,
                    }));
                }
                fusion.handle(&Measurement::Gyro(GyroRate {
                    t,
                    rate: if turning { rate } else { 0.0 },
                    saturated: false,
                    source: GyroSource::Adc,
                }));
                t += 0.01;
            }
        }
        let report = fusion.report();
        let axle = &report.details["effective_axle"];
        assert_eq!(axle["turns"], 4, "{axle}");
        assert_eq!(axle["in_use"], true);
        let beta = axle["beta"].as_f64().unwrap();
        assert!((beta - 1.2).abs() < 0.01, "{axle}");
        assert!(axle["beta_sigma"].as_f64().unwrap() > 0.0);
    }
}
