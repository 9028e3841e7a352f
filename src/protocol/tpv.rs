//! gpsd compatibility: the fused position as gpsd's TPV ("time-position-velocity") object, so gpspipe, cgps and the
//! python `gps` module show locd's position unchanged.
//!
//! Mapping (gpsd_json(5) field meanings):
//! - `mode`: 1 (no fix) until a global pose exists; 3 when the height is known, else 2.
//! - `status`: 1 (normal GPS) while the pose is anchored to a good fix, 5 (dead reckoning) through an outage.
//! - `lat`, `lon`, `altHAE` (and the older `alt`, the same height above the ellipsoid, for old clients).
//! - `epx`, `epy`, `eph`: gpsd's 95 % errors in metres. locd reports the same conservative figure for all three,
//!   2 sigma along the major axis of the horizontal covariance, because the local frame's orientation relative to
//!   north is the estimator's business; `epd` the same for the heading, in degrees.
//! - `track`: degrees clockwise from true north, the bearing of the global position's own motion over the last half
//!   metre travelled (absent until the robot has moved that far); `speed`: m/s over ground.

use super::finite;
use crate::pose::Pose;
use serde::Serialize;

/// gpsd's TPV object (the `class` tag comes from [`super::reply::Reply::Tpv`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TpvReply {
    /// The name gpsd clients show for the source.
    pub device: String,
    pub mode: u8,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub status: Option<u8>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lat: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lon: Option<f64>,
    #[serde(rename = "altHAE", skip_serializing_if = "Option::is_none")]
    pub alt_hae: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub alt: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epx: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epy: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eph: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub track: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epd: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speed: Option<f64>,
}

/// gpsd's `status` for a normal GPS fix.
pub const STATUS_GPS: u8 = 1;
/// gpsd's `status` for dead reckoning.
pub const STATUS_DEAD_RECKONING: u8 = 5;

impl TpvReply {
    /// `time` is the wall-clock rendering of the pose's time; `track` comes from a [`TrackOverGround`].
    pub fn new(device: &str, pose: &Pose, time: Option<String>, track: Option<f64>) -> Self {
        let Some(global) = pose.global.as_ref() else {
            return TpvReply {
                device: device.to_string(),
                mode: 1,
                status: None,
                time,
                lat: None,
                lon: None,
                alt_hae: None,
                alt: None,
                epx: None,
                epy: None,
                eph: None,
                track: None,
                epd: None,
                speed: None,
            };
        };
        let height = global.height.and_then(finite);
        let cov = &global.pose.cov;
        let horizontal = two_sigma_major_axis(cov[0], cov[1], cov[4]);
        TpvReply {
            device: device.to_string(),
            mode: if height.is_some() { 3 } else { 2 },
            status: Some(match pose.source {
                crate::pose::PoseSource::Gps => STATUS_GPS,
                crate::pose::PoseSource::DeadReckoning => STATUS_DEAD_RECKONING,
            }),
            time,
            lat: finite(global.lat),
            lon: finite(global.lon),
            alt_hae: height,
            alt: height,
            epx: horizontal,
            epy: horizontal,
            eph: horizontal,
            track: track.and_then(finite),
            epd: finite(2.0 * cov[8].max(0.0).sqrt().to_degrees()),
            speed: finite(pose.speed.abs()),
        }
    }
}

/// 2 sigma along the major axis of the 2x2 covariance [[xx, xy], [xy, yy]].
fn two_sigma_major_axis(xx: f64, xy: f64, yy: f64) -> Option<f64> {
    let mean = 0.5 * (xx + yy);
    let spread = (0.25 * (xx - yy).powi(2) + xy * xy).sqrt();
    finite(2.0 * (mean + spread).max(0.0).sqrt())
}

/// Track over ground from successive global positions: the bearing of the last stretch of at least
/// [`TrackOverGround::MIN_STRETCH_M`], so standing still or jitter does not spin it.
#[derive(Clone, Debug, Default)]
pub struct TrackOverGround {
    anchor: Option<(f64, f64)>,
    track: Option<f64>,
}

impl TrackOverGround {
    pub const MIN_STRETCH_M: f64 = 0.5;

    /// Feeds the newest global position (degrees) and returns the current track (degrees from true north).
    pub fn update(&mut self, lat: f64, lon: f64) -> Option<f64> {
        if !(lat.is_finite() && lon.is_finite()) {
            return self.track;
        }
        match self.anchor {
            None => self.anchor = Some((lat, lon)),
            Some((lat0, lon0)) => {
                // Equirectangular approximation: exact enough over half a metre anywhere but the poles.
                const EARTH_RADIUS_M: f64 = 6_371_008.8;
                let north = (lat - lat0).to_radians() * EARTH_RADIUS_M;
                let east = (lon - lon0).to_radians() * EARTH_RADIUS_M * lat0.to_radians().cos();
                if north.hypot(east) >= Self::MIN_STRETCH_M {
                    self.track = Some(east.atan2(north).to_degrees().rem_euclid(360.0));
                    self.anchor = Some((lat, lon));
                }
            }
        }
        self.track
    }

    /// The global pose went away (datum reset): forget the stretch.
    pub fn reset(&mut self) {
        *self = TrackOverGround::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::{GlobalPose, PlanarPose, PoseSource};

    #[test]
    fn no_global_pose_is_mode_1_without_position() {
        let tpv = TpvReply::new("locd", &Pose::default(), Some("t".into()), None);
        assert_eq!(tpv.mode, 1);
        assert!(tpv.lat.is_none() && tpv.status.is_none());
        let v = serde_json::to_value(crate::protocol::reply::Reply::Tpv(tpv)).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"class":"TPV","device":"locd","mode":1,"time":"t"})
        );
    }

    #[test]
    fn global_pose_maps_to_a_3d_fix_with_95_percent_errors() {
        let mut cov = [0.0; 9];
        cov[0] = 4.0; // x variance: sigma 2 m
        cov[4] = 1.0;
        cov[8] = (1.0f64.to_radians()).powi(2);
        let pose = Pose {
            global: Some(GlobalPose {
                pose: PlanarPose {
                    cov,
                    ..PlanarPose::default()
                },
                lat: 34.0,
                lon: -118.0,
                height: Some(60.0),
            }),
            source: PoseSource::DeadReckoning,
            speed: -0.3,
            ..Pose::default()
        };
        let tpv = TpvReply::new("locd", &pose, None, Some(90.0));
        assert_eq!(tpv.mode, 3);
        assert_eq!(tpv.status, Some(STATUS_DEAD_RECKONING));
        assert_eq!(tpv.eph, Some(4.0));
        assert!((tpv.epd.unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(tpv.speed, Some(0.3));
        assert_eq!(tpv.alt_hae, Some(60.0));
        let v = serde_json::to_value(crate::protocol::reply::Reply::Tpv(tpv)).unwrap();
        assert_eq!(v["altHAE"], 60.0);
        assert_eq!(v["track"], 90.0);
    }

    #[test]
    fn major_axis_of_a_rotated_covariance() {
        // Variances 9 and 1 rotated by 45 degrees: xx = yy = 5, xy = 4; major sigma 3.
        assert!((two_sigma_major_axis(5.0, 4.0, 5.0).unwrap() - 6.0).abs() < 1e-12);
    }

    #[test]
    fn track_follows_motion_and_holds_when_still() {
        let mut t = TrackOverGround::default();
        assert_eq!(t.update(34.0, -118.0), None);
        // 1e-6 deg of latitude is 0.11 m: not yet a stretch.
        assert_eq!(t.update(34.000001, -118.0), None);
        // 1e-5 deg north (1.1 m): due north.
        let north = t.update(34.00001, -118.0).unwrap();
        assert!(north.abs() < 1e-6 || (north - 360.0).abs() < 1e-6, "{north}");
        // then 1 m due east
        let east = t.update(34.00001, -118.0 + 1.2e-5).unwrap();
        assert!((east - 90.0).abs() < 0.1, "{east}");
        // standing still keeps the last track
        assert_eq!(t.update(34.00001, -118.0 + 1.2e-5), Some(east));
        // moving south-west
        let sw = t.update(34.00001 - 1e-5, -118.0 + 1.2e-5 - 1.2e-5).unwrap();
        assert!((sw - 225.0).abs() < 1.0, "{sw}");
    }
}
