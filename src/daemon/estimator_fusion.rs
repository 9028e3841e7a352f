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
