//! When the robot must not move: the pose it would steer on is stale, not finite, or too uncertain in position or
//! heading. Each is an abort reason the navigator reports with its numbers.

use super::config::SafetyConfig;
use crate::pose::PlanarPose;
use serde::Serialize;

/// Why a route stopped before its end.
#[derive(Clone, Debug, PartialEq, Serialize, thiserror::Error)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum AbortReason {
    #[error("pose is {age_s:.2} s old (limit {limit_s} s)")]
    PoseStale { age_s: f64, limit_s: f64 },
    #[error("position uncertainty {sigma_m:.2} m (1 sigma) is above the limit of {limit_m} m")]
    PositionUncertain { sigma_m: f64, limit_m: f64 },
    #[error("heading uncertainty {sigma_deg:.1} degrees (1 sigma) is above the limit of {limit_deg} degrees")]
    HeadingUncertain { sigma_deg: f64, limit_deg: f64 },
    #[error("the pose is not finite")]
    PoseInvalid,
    #[error("{message}")]
    NoTarget { message: String },
    #[error("stopped by request")]
    Stopped,
}

/// The 1-sigma semi-major axis of the position ellipse of `pose`'s covariance, metres (NaN for a covariance that
/// is not one).
pub fn position_sigma_m(pose: &PlanarPose) -> f64 {
    let (a, b, c) = (pose.cov[0], 0.5 * (pose.cov[1] + pose.cov[3]), pose.cov[4]);
    let largest = 0.5 * (a + c) + (0.25 * (a - c).powi(2) + b * b).sqrt();
    if a >= 0.0 && c >= 0.0 {
        largest.max(0.0).sqrt()
    } else {
        f64::NAN
    }
}

/// The reason the robot may not move on `pose` (estimated at `pose_t`) at time `t`, if there is one.
pub fn check_pose(t: f64, pose_t: f64, pose: &PlanarPose, cfg: &SafetyConfig) -> Option<AbortReason> {
    if ![pose.x, pose.y, pose.theta, pose_t].iter().all(|v| v.is_finite()) {
        return Some(AbortReason::PoseInvalid);
    }
    let age_s = t - pose_t;
    if age_s > cfg.max_pose_age_s {
        return Some(AbortReason::PoseStale {
            age_s,
            limit_s: cfg.max_pose_age_s,
        });
    }
    let sigma_m = position_sigma_m(pose);
    if sigma_m.is_nan() || sigma_m > cfg.max_position_sigma_m {
        return Some(AbortReason::PositionUncertain {
            sigma_m,
            limit_m: cfg.max_position_sigma_m,
        });
    }
    let sigma_deg = pose.cov[8].sqrt().to_degrees();
    if sigma_deg.is_nan() || sigma_deg > cfg.max_heading_sigma_deg {
        return Some(AbortReason::HeadingUncertain {
            sigma_deg,
            limit_deg: cfg.max_heading_sigma_deg,
        });
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(cov: [f64; 9]) -> PlanarPose {
        PlanarPose {
            x: 1.0,
            y: 2.0,
            theta: 0.1,
            cov,
        }
    }

    #[test]
    fn sigma_is_the_ellipse_semi_major_axis() {
        let p = pose([4.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.01]);
        assert!((position_sigma_m(&p) - 2.0).abs() < 1e-12);
        // Fully correlated unit variances: the ellipse degenerates to a line of variance 2.
        let p = pose([1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        assert!((position_sigma_m(&p) - 2f64.sqrt()).abs() < 1e-12);
        assert!(position_sigma_m(&pose([-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0])).is_nan());
    }

    #[test]
    fn stale_uncertain_or_invalid_poses_stop_the_robot() {
        let cfg = SafetyConfig::default();
        let good = pose([0.25, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(check_pose(10.0, 9.8, &good, &cfg), None);
        assert_eq!(
            check_pose(10.0, 9.0, &good, &cfg),
            Some(AbortReason::PoseStale {
                age_s: 1.0,
                limit_s: 0.5
            })
        );
        let wide = pose([16.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        let reason = check_pose(10.0, 10.0, &wide, &cfg).unwrap();
        assert_eq!(
            reason,
            AbortReason::PositionUncertain {
                sigma_m: 4.0,
                limit_m: 3.0
            }
        );
        assert_eq!(
            reason.to_string(),
            "position uncertainty 4.00 m (1 sigma) is above the limit of 3 m"
        );
        let mut unaligned = good;
        unaligned.cov[8] = std::f64::consts::PI.powi(2) / 3.0;
        let reason = check_pose(10.0, 10.0, &unaligned, &cfg).unwrap();
        assert!(
            matches!(reason, AbortReason::HeadingUncertain { sigma_deg, limit_deg: 30.0 } if (sigma_deg - 103.92).abs() < 0.01),
            "{reason:?}"
        );
        let nan = PlanarPose { x: f64::NAN, ..good };
        assert_eq!(check_pose(10.0, 10.0, &nan, &cfg), Some(AbortReason::PoseInvalid));
        let nan_cov = pose([f64::NAN, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(matches!(
            check_pose(10.0, 10.0, &nan_cov, &cfg),
            Some(AbortReason::PositionUncertain { .. })
        ));
    }
}
