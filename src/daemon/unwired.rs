//! Until the estimator (`crate::fusion`) is merged into this branch, the daemon runs without one: measurements are
//! counted and dropped, the pose stays at its unknown initial value, and landmark requests are refused with a clear
//! message. Replaced by the real estimator when it lands (see `daemon::run`).

use super::fusion_task::Fusion;
use crate::measurement::Measurement;
use crate::pose::Pose;
use crate::protocol::reply::{EstimatorReport, MarkReport};

#[derive(Default)]
pub struct Unwired;

impl Fusion for Unwired {
    fn handle(&mut self, _measurement: &Measurement) {}

    fn pose(&self) -> Pose {
        Pose::default()
    }

    fn report(&self) -> EstimatorReport {
        EstimatorReport::default()
    }

    fn mark(&mut self, _label: &str, _time: Option<String>) -> Result<MarkReport, String> {
        Err("this build of locd has no estimator wired in".into())
    }

    fn marks(&self) -> Vec<MarkReport> {
        Vec::new()
    }

    fn flush(&mut self) -> Result<(), String> {
        Ok(())
    }
}
