//! What the estimator produces and the server publishes.
//!
//! Two poses, as mature estimators give them: `local` is dead reckoning only (smooth, never jumps, drifts), `global`
//! is anchored to GPS while the fix is good and carried by dead reckoning through outages, in both the local metric
//! frame and WGS-84. Frames are documented in docs/architecture.md: local x east-ish, y forward at start (the paper's
//! frame: origin at the start, robot facing +y), heading theta is the angle between the axle and the x axis, so theta
//! = 0 when the robot faces +y and increases counter-clockwise.

use crate::measurement::Seconds;
use serde::{Deserialize, Serialize};

/// The name of the local (dead-reckoning) frame in recordings and the live view.
pub const LOCAL_FRAME: &str = "local";
/// The name of the global frame (GPS-anchored: east, north, metres from the datum) in recordings and the live view.
pub const GLOBAL_FRAME: &str = "global";

/// Where the global position currently comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// GPS fix is good: position re-anchored on it.
    Gps,
    /// No good fix (never had one, or lost): dead reckoning from the last anchor.
    #[default]
    DeadReckoning,
}

/// How the heading rate is obtained right now.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum HeadingSource {
    /// Kalman filter over calibrated wheels and the bias-corrected gyro (the paper's full system).
    Gyro,
    /// The gyro is present but its bias is still being estimated: calibrated odometry only.
    GyroBiasPending,
    /// No gyro: calibrated odometry only.
    #[default]
    Odometry,
}

/// A planar pose in the local metric frame with its covariance over (x, y, theta).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct PlanarPose {
    /// metres
    pub x: f64,
    /// metres
    pub y: f64,
    /// radians, counter-clockwise, 0 facing +y (see module docs)
    pub theta: f64,
    /// row-major 3x3 covariance of (x m, y m, theta rad)
    pub cov: [f64; 9],
}

/// The global pose: local-frame position anchored to GPS, and the same point in WGS-84.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GlobalPose {
    pub pose: PlanarPose,
    /// degrees
    pub lat: f64,
    /// degrees
    pub lon: f64,
    /// metres above the WGS-84 ellipsoid, where known
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height: Option<f64>,
}

/// Time and distance since the last good GPS fix.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FixAge {
    pub seconds: f64,
    pub metres: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Default)]
pub struct Pose {
    /// daemon time of the newest measurement included
    pub t: Seconds,
    pub local: PlanarPose,
    /// None until a datum exists (configured, or from the first good fix)
    #[serde(skip_serializing_if = "Option::is_none")]
    pub global: Option<GlobalPose>,
    pub source: PoseSource,
    pub heading_source: HeadingSource,
    /// None if there never was a good fix
    #[serde(skip_serializing_if = "Option::is_none")]
    pub since_good_fix: Option<FixAge>,
    /// forward speed, m/s (calibrated)
    pub speed: f64,
    /// yaw rate, rad/s, counter-clockwise positive (filtered)
    pub yaw_rate: f64,
    /// metres travelled since start
    pub distance: f64,
}
