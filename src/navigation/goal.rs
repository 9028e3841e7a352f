//! Where the active waypoint lies from the robot, as both controllers see it: a distance and a heading error.

use p2os::odometry::wrap_angle;
use serde::Serialize;

/// The waypoint seen from the robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GoalOffset {
    /// metres
    pub distance_m: f64,
    /// The turn that faces the robot to the waypoint, radians in (-pi, pi], counter-clockwise positive.
    pub heading_error_rad: f64,
    /// Bearing of the waypoint from the robot, degrees clockwise from true north in [0, 360), where the frame's
    /// orientation is known.
    pub bearing_deg: f64,
}

/// The compass bearing of the direction the robot faces, radians clockwise from north: the local frame's +y has
/// bearing `y_axis_bearing_deg` and the heading theta is counter-clockwise from +y.
pub fn robot_bearing_rad(y_axis_bearing_deg: f64, theta: f64) -> f64 {
    y_axis_bearing_deg.to_radians() - theta
}

/// The offset of a goal `east_m`, `north_m` away from a robot facing compass bearing `robot_bearing` (radians).
pub fn offset_from_east_north(east_m: f64, north_m: f64, robot_bearing: f64) -> GoalOffset {
    let goal_bearing = east_m.atan2(north_m);
    GoalOffset {
        distance_m: east_m.hypot(north_m),
        // Turning counter-clockwise lowers the compass bearing.
        heading_error_rad: wrap_angle(robot_bearing - goal_bearing),
        bearing_deg: goal_bearing.to_degrees().rem_euclid(360.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn heading_error_turns_toward_the_goal() {
        // Facing north, a goal due east is a quarter turn clockwise (negative).
        let o = offset_from_east_north(10.0, 0.0, 0.0);
        assert!((o.heading_error_rad + PI / 2.0).abs() < 1e-12 && (o.bearing_deg - 90.0).abs() < 1e-12);
        // Facing east, a goal due north is a quarter turn counter-clockwise.
        let o = offset_from_east_north(0.0, 5.0, PI / 2.0);
        assert!((o.heading_error_rad - PI / 2.0).abs() < 1e-12 && (o.distance_m - 5.0).abs() < 1e-12);
        assert!((robot_bearing_rad(90.0, PI / 2.0)).abs() < 1e-12);
    }
}
