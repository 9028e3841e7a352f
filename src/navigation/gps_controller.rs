//! The paper's GPS controller: a P controller on the differences in latitude and longitude between the robot's
//! latest good global position and the waypoint. The differences are turned into metres north and east with the
//! ellipsoid's radii of curvature at the mid latitude (the meridian radius for latitude, the prime-vertical radius
//! times the cosine of the latitude for longitude), which holds to millimetres over the few hundred metres between
//! waypoints; the controller never needs the local frame's origin, only the robot's compass heading.

use super::goal::{offset_from_east_north, GoalOffset};
use super::waypoint::LatLon;
use crate::geodesy::{WGS84_A, WGS84_E2};
use p2os::odometry::wrap_angle;

/// The waypoint `goal` seen from a robot at `robot` facing compass bearing `robot_bearing` (radians clockwise from
/// north).
pub fn gps_offset(robot: LatLon, robot_bearing: f64, goal: LatLon) -> GoalOffset {
    let mid_lat = ((robot.lat + goal.lat) / 2.0).to_radians();
    let w2 = 1.0 - WGS84_E2 * mid_lat.sin().powi(2);
    let meridian = WGS84_A * (1.0 - WGS84_E2) / w2.powf(1.5);
    let prime_vertical = WGS84_A / w2.sqrt();
    let north = (goal.lat - robot.lat).to_radians() * meridian;
    // Across the antimeridian the short way round is the difference wrapped into (-180, 180].
    let dlon = wrap_angle((goal.lon - robot.lon).to_radians());
    let east = dlon * prime_vertical * mid_lat.cos();
    offset_from_east_north(east, north, robot_bearing)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geodesy::{Datum, Geodetic, LocalFrame};
    use nalgebra::Vector3;

    #[test]
    fn degrees_become_the_metres_of_the_exact_local_frame() {
        let o = LatLon {
            lat: 34.018552,
            lon: -118.289507,
        };
        let frame = LocalFrame::new(Datum {
            origin: Geodetic {
                lat: o.lat,
                lon: o.lon,
                height: 0.0,
            },
            y_axis_bearing_deg: 0.0,
        });
        for (east, north) in [(0.0, 150.0), (120.0, 0.0), (-80.0, 60.0), (300.0, -400.0)] {
            let g = frame.to_geodetic_at_datum_height(east, north);
            let offset = gps_offset(o, 0.0, LatLon { lat: g.lat, lon: g.lon });
            let exact = Vector3::new(east, north, 0.0f64).norm();
            // 500 m away the tangent plane and the ellipsoid differ by millimetres.
            assert!((offset.distance_m - exact).abs() < 0.01, "{east},{north}: {offset:?}");
            let bearing = f64::atan2(east, north).to_degrees().rem_euclid(360.0);
            assert!((offset.bearing_deg - bearing).abs() < 1e-3, "{offset:?}");
        }
        // 1e-6 degree of latitude is 0.1109 m at this latitude, of longitude 0.0923 m (the paper's Table 2 site).
        let d = gps_offset(
            o,
            0.0,
            LatLon {
                lat: o.lat + 1e-5,
                lon: o.lon,
            },
        );
        assert!((d.distance_m - 1.109).abs() < 0.001, "{d:?}");
        let d = gps_offset(
            o,
            0.0,
            LatLon {
                lat: o.lat,
                lon: o.lon + 1e-5,
            },
        );
        assert!((d.distance_m - 0.923).abs() < 0.001, "{d:?}");
    }
}
