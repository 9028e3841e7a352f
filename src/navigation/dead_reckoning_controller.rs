//! The paper's back-up controller: where GPS is poor, steer on the estimator's dead-reckoned pose in the datum's
//! local frame and the waypoint's metric coordinates (delta x, delta y).

use super::goal::{offset_from_east_north, robot_bearing_rad, GoalOffset};
use super::waypoint::LocalPoint;

/// The waypoint `goal` seen from a robot at (`x`, `y`) with heading `theta` in a local frame whose +y has compass
/// bearing `y_axis_bearing_deg`.
pub fn local_offset(x: f64, y: f64, theta: f64, y_axis_bearing_deg: f64, goal: LocalPoint) -> GoalOffset {
    let (dx, dy) = (goal.x - x, goal.y - y);
    // The frame's axes turned to east and north, so both controllers report compass bearings.
    let b = y_axis_bearing_deg.to_radians();
    let east = dx * b.cos() + dy * b.sin();
    let north = -dx * b.sin() + dy * b.cos();
    offset_from_east_north(east, north, robot_bearing_rad(y_axis_bearing_deg, theta))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn the_offset_is_the_same_whatever_the_frame_bearing() {
        // Facing +y (theta 0), a goal at +x is a quarter turn clockwise, whatever way the frame points.
        for bearing in [0.0, 30.0, 200.0] {
            let o = local_offset(1.0, 1.0, 0.0, bearing, LocalPoint { x: 4.0, y: 1.0 });
            assert!((o.distance_m - 3.0).abs() < 1e-12);
            assert!((o.heading_error_rad + PI / 2.0).abs() < 1e-12, "{bearing}: {o:?}");
            assert!(
                (o.bearing_deg - (bearing + 90.0).rem_euclid(360.0)).abs() < 1e-9,
                "{o:?}"
            );
        }
        // Facing -x (theta pi/2), a goal behind-left at -y is a quarter turn counter-clockwise.
        let o = local_offset(0.0, 0.0, PI / 2.0, 0.0, LocalPoint { x: 0.0, y: -2.0 });
        assert!((o.heading_error_rad - PI / 2.0).abs() < 1e-12, "{o:?}");
    }
}
