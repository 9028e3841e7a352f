//! The estimator behind the fusion task: [`Estimator`] and the [`LandmarkStore`] of the state directory.

use super::fusion_task::Fusion;
use crate::fusion::{Estimator, EstimatorConfig, GpsState};
use crate::landmarks::{Landmark, LandmarkError, LandmarkStore};
use crate::measurement::Measurement;
use crate::pose::Pose;
use crate::protocol::reply::{EstimatorReport, MarkReport};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

pub struct EstimatorFusion {
    estimator: Estimator,
    marks: LandmarkStore,
}

impl EstimatorFusion {
    /// The estimator with `cfg`, and the marks kept in `state_dir` (loaded now, so earlier marks are served at once).
    pub fn open(cfg: EstimatorConfig, state_dir: &Path) -> Result<Self, LandmarkError> {
        Ok(EstimatorFusion {
            estimator: Estimator::new(cfg),
            marks: LandmarkStore::open(state_dir)?,
        })
    }
}

fn mark_report(m: &Landmark) -> MarkReport {
    MarkReport {
        label: m.label.clone(),
        t: Some(m.t),
        time: m.time.clone(),
        local: (&m.local).into(),
        global: m.global.as_ref().map(Into::into),
        source: m.source,
    }
}

impl Fusion for EstimatorFusion {
    fn handle(&mut self, measurement: &Measurement) {
        self.estimator.handle(measurement);
    }

    fn pose(&self) -> Pose {
        self.estimator.pose()
    }

    fn report(&self) -> EstimatorReport {
        let s = self.estimator.status();
        let pose = self.estimator.pose();
        let gps = match s.gps.state {
            GpsState::NoFix => "no_fix",
            GpsState::Good => "good",
            GpsState::Lost => "lost",
        };
        let mut details: BTreeMap<String, Value> = BTreeMap::new();
        let mut put = |k: &str, v: Value| {
            details.insert(k.to_owned(), v);
        };
        put(
            "gyro_bias_state",
            serde_json::to_value(s.gyro_bias.state).unwrap_or(Value::Null),
        );
        if let Some(spread) = s.gyro_bias.spread_deg_s {
            put("gyro_bias_spread", spread.into());
        }
        put("gyro_bias_restarts", s.gyro_bias.restarts.into());
        put("gyro_bias_updates", s.gyro_bias.zupt_updates.into());
        put("gps_heading_aligned", s.gps.heading_aligned.into());
        put("gps_fixes_used", s.gps.fixes_used.into());
        put("gps_fixes_poor", s.gps.fixes_poor.into());
        put("gps_fixes_gated", s.gps.fixes_gated.into());
        put("gps_fixes_invalid", s.gps.fixes_invalid.into());
        put("gps_switches", s.gps.switches.into());
        put("rejected", s.rejected.into());
        put("saturated", s.saturated.into());
        put("late", s.late.into());
        put("gaps", s.gaps.into());
        put("filter_rejects", s.filter_rejects.into());
        EstimatorReport {
            source: pose.source,
            heading_source: s.heading_source,
            gyro_bias: s.gyro_bias.bias_deg_s,
            gps: Some(gps.to_owned()),
            distance: Some(s.distance),
            since_good_fix: pose.since_good_fix.as_ref().map(Into::into),
            measurements: s.measurements,
            details,
        }
    }

    fn mark(&mut self, label: &str, time: Option<String>) -> Result<MarkReport, String> {
        let mut mark = self.estimator.mark(label);
        mark.time = time;
        let report = mark_report(&mark);
        self.marks.add(mark).map_err(|e| e.to_string())?;
        Ok(report)
    }

    fn marks(&self) -> Vec<MarkReport> {
        self.marks.marks().iter().map(mark_report).collect()
    }

    /// Every mark is durable when `mark` returns; nothing is pending.
    fn flush(&mut self) -> Result<(), String> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::WheelSpeeds;

    #[test]
    fn marks_persist_and_the_report_carries_the_estimator_state() {
        let dir = std::env::temp_dir().join(format!("locd-estimator-fusion-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        {
            let mut f = EstimatorFusion::open(EstimatorConfig::default(), &dir).unwrap();
            for k in 0..=10 {
                f.handle(&Measurement::Wheels(WheelSpeeds {
                    t: k as f64 * 0.1,
                    left: 200.0,
                    right: 200.0,
                    odometry: None,
                }));
            }
            let m = f.mark("door", Some("2026-12-12T10:00:00Z".into())).unwrap();
            assert!((m.local.y.unwrap() - 0.2).abs() < 1e-9);
            assert!(f.mark("", None).is_err());
            let r = f.report();
            assert_eq!(r.gps.as_deref(), Some("no_fix"));
            assert!((r.distance.unwrap() - 0.2).abs() < 1e-9);
            assert_eq!(r.measurements, 11);
            assert_eq!(r.details["gyro_bias_state"], "waiting_for_still");
        }
        let f = EstimatorFusion::open(EstimatorConfig::default(), &dir).unwrap();
        let marks = f.marks();
        assert_eq!(marks.len(), 1);
        assert_eq!(marks[0].label, "door");
        assert_eq!(marks[0].time.as_deref(), Some("2026-12-12T10:00:00Z"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
