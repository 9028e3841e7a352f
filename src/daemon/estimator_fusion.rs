//! The real estimator behind the fusion task: [`Estimator`] for poses, [`LandmarkStore`] for marks.

use super::fusion_task::Fusion;
use crate::fusion::{Estimator, EstimatorConfig};
use crate::landmarks::LandmarkStore;
use crate::measurement::Measurement;
use crate::pose::Pose;
use crate::protocol::finite;
use crate::protocol::reply::{EstimatorReport, FixAgeReport, MarkReport};
use std::collections::BTreeMap;
use std::path::Path;

pub struct EstimatorFusion {
    estimator: Estimator,
    landmarks: LandmarkStore,
}

impl EstimatorFusion {
    /// Opens (and loads) the landmark store in `state_dir`; fails if it is unusable, so start-up says so at once.
    pub fn new(config: EstimatorConfig, state_dir: &Path) -> anyhow::Result<Self> {
        let landmarks =
            LandmarkStore::open(state_dir).map_err(|e| anyhow::anyhow!("landmarks in {}: {e}", state_dir.display()))?;
        tracing::info!(
            "{} landmark(s) loaded from {}",
            landmarks.marks().len(),
            state_dir.display()
        );
        Ok(EstimatorFusion {
            estimator: Estimator::new(config),
            landmarks,
        })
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

    fn mark(&mut self, label: &str, time: Option<String>) -> Result<MarkReport, String> {
        let mut mark = self.estimator.mark(label);
        // Kept with the mark, so ?MARKS shows it after a restart too.
        mark.time = time;
        self.landmarks.add(mark.clone()).map_err(|e| e.to_string())?;
        Ok(MarkReport::from(&mark))
    }

    fn marks(&self) -> Vec<MarkReport> {
        self.landmarks.marks().iter().map(MarkReport::from).collect()
    }

    fn flush(&mut self) -> Result<(), String> {
        // Every mark is persisted (written, synced, renamed) before ?MARK is answered; nothing is pending.
        Ok(())
    }
}
