//! locd's poses, fixes, track and marks as Foxglove's well-known messages. Pure: values in, messages out.
//!
//! Frames: `local` is the dead-reckoning frame, `global` the GPS-anchored one (east, north, metres from the datum).
//! locd's heading `theta` is counter-clockwise from the +y axis; Foxglove (like ROS) takes a body's forward axis as
//! its x axis, so the orientation is a rotation about z by `theta + 90°`.

use crate::measurement::GpsFix;
use crate::pose::{GlobalPose, PlanarPose};
use crate::protocol::reply::MarkReport;
use foxglove::messages::{
    location_fix::PositionCovarianceType, Color, LocationFix, Pose, PoseInFrame, PosesInFrame, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3,
};
use std::time::SystemTime;

pub use crate::pose::{GLOBAL_FRAME, LOCAL_FRAME};

/// The Foxglove timestamp of a wall-clock instant (none before 1970 or after 2106).
pub fn timestamp(wall: Option<SystemTime>) -> Option<Timestamp> {
    let since = wall?.duration_since(SystemTime::UNIX_EPOCH).ok()?;
    Timestamp::new_checked(u32::try_from(since.as_secs()).ok()?, since.subsec_nanos())
}

/// The rotation about z that turns Foxglove's x axis to a locd heading.
pub fn orientation(theta: f64) -> Quaternion {
    let yaw = theta + std::f64::consts::FRAC_PI_2;
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (yaw / 2.0).sin(),
        w: (yaw / 2.0).cos(),
    }
}

/// A planar pose as a Foxglove pose (z = 0).
pub fn pose(p: &PlanarPose) -> Pose {
    Pose {
        position: Some(Vector3 { x: p.x, y: p.y, z: 0.0 }),
        orientation: Some(orientation(p.theta)),
    }
}

pub fn pose_in_frame(p: &PlanarPose, frame: &str, wall: Option<SystemTime>) -> PoseInFrame {
    PoseInFrame {
        timestamp: timestamp(wall),
        frame_id: frame.to_string(),
        pose: Some(pose(p)),
    }
}

/// The fused global position on the map, with its horizontal covariance turned from the datum's frame (+y at
/// `bearing_deg`, clockwise from north) to east-north ([`crate::geodesy::east_north_covariance`], approximated).
pub fn fused_location(g: &GlobalPose, bearing_deg: f64, wall: Option<SystemTime>) -> LocationFix {
    let c = crate::geodesy::east_north_covariance(&g.pose.cov, bearing_deg);
    LocationFix {
        timestamp: timestamp(wall),
        frame_id: GLOBAL_FRAME.to_string(),
        latitude: g.lat,
        longitude: g.lon,
        altitude: g.height.unwrap_or(0.0),
        position_covariance: c.to_vec(),
        position_covariance_type: PositionCovarianceType::Approximated as i32,
        // Clockwise from north, radians.
        heading: g.pose.theta.is_finite().then(|| {
            crate::navigation::goal::robot_bearing_rad(bearing_deg, g.pose.theta).rem_euclid(std::f64::consts::TAU)
        }),
        ..LocationFix::default()
    }
}

/// A receiver fix with the receiver's 1-sigma on each horizontal axis (and, not reported, on the vertical).
pub fn gps_location(fix: &GpsFix, wall: Option<SystemTime>) -> LocationFix {
    let variance = fix.sigma * fix.sigma;
    LocationFix {
        timestamp: timestamp(wall),
        frame_id: "gps".to_string(),
        latitude: fix.lat,
        longitude: fix.lon,
        altitude: fix.height.unwrap_or(0.0),
        position_covariance: vec![variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, variance],
        position_covariance_type: PositionCovarianceType::Approximated as i32,
        ..LocationFix::default()
    }
}

/// The poses of a track, oldest first.
pub fn track(points: &[PlanarPose], frame: &str, wall: Option<SystemTime>) -> PosesInFrame {
    PosesInFrame {
        timestamp: timestamp(wall),
        frame_id: frame.to_string(),
        poses: points.iter().map(pose).collect(),
    }
}

/// Every mark as a labelled sphere at its local pose.
pub fn marks(marks: &[MarkReport], wall: Option<SystemTime>) -> SceneUpdate {
    let entities = marks
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let at = PlanarPose {
                x: m.local.x.unwrap_or(0.0),
                y: m.local.y.unwrap_or(0.0),
                theta: m.local.theta.unwrap_or(0.0),
                cov: [0.0; 9],
            };
            let colour = Color {
                r: 1.0,
                g: 0.6,
                b: 0.0,
                a: 1.0,
            };
            SceneEntity {
                timestamp: timestamp(wall),
                frame_id: LOCAL_FRAME.to_string(),
                id: format!("mark {i}"),
                spheres: vec![SpherePrimitive {
                    pose: Some(pose(&at)),
                    size: Some(Vector3 { x: 0.3, y: 0.3, z: 0.3 }),
                    color: Some(colour),
                }],
                texts: vec![TextPrimitive {
                    pose: Some(pose(&at)),
                    billboard: true,
                    font_size: 14.0,
                    scale_invariant: true,
                    color: Some(colour),
                    text: m.label.clone(),
                }],
                ..SceneEntity::default()
            }
        })
        .collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heading_turns_foxglove_x_to_the_robots_forward() {
        // theta 0 faces +y: Foxglove's x axis turned by 90 degrees.
        let q = orientation(0.0);
        let yaw = 2.0 * q.z.atan2(q.w);
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let q = orientation(-std::f64::consts::FRAC_PI_2);
        assert!(q.z.abs() < 1e-12 && (q.w - 1.0).abs() < 1e-12, "{q:?}");
    }

    #[test]
    fn locations_carry_the_covariance_east_north() {
        let mut cov = [0.0; 9];
        cov[0] = 4.0;
        cov[1] = 0.5;
        cov[3] = 0.5;
        cov[4] = 1.0;
        let g = GlobalPose {
            pose: PlanarPose {
                theta: std::f64::consts::FRAC_PI_2,
                cov,
                ..PlanarPose::default()
            },
            lat: 34.0,
            lon: -118.0,
            height: Some(60.0),
        };
        let fix = fused_location(
            &g,
            0.0,
            Some(SystemTime::UNIX_EPOCH + std::time::Duration::from_millis(1500)),
        );
        assert_eq!((fix.latitude, fix.longitude, fix.altitude), (34.0, -118.0, 60.0));
        assert_eq!(
            fix.position_covariance,
            vec![4.0, 0.5, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 4.0]
        );
        // Facing west (90 degrees counter-clockwise from north) is 270 degrees clockwise.
        assert!((fix.heading.unwrap() - 1.5 * std::f64::consts::PI).abs() < 1e-12);
        assert_eq!(fix.timestamp, Some(Timestamp::new(1, 500_000_000)));
        // A datum whose +y points east: the 4 m^2 along its x is north-south, and facing its +y (theta 0) is east.
        let g_east = GlobalPose {
            pose: PlanarPose { theta: 0.0, ..g.pose },
            ..g
        };
        let east = fused_location(&g_east, 90.0, None);
        assert!(
            (east.position_covariance[0] - 1.0).abs() < 1e-12,
            "{:?}",
            east.position_covariance
        );
        assert!(
            (east.position_covariance[4] - 4.0).abs() < 1e-12,
            "{:?}",
            east.position_covariance
        );
        assert!((east.heading.unwrap() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let gps: GpsFix = serde_json::from_str(r#"{"t":1.0,"lat":34.0,"lon":-118.0,"sigma":0.8}"#).unwrap();
        assert_eq!(gps_location(&gps, None).position_covariance[0], 0.8 * 0.8);
    }
}
