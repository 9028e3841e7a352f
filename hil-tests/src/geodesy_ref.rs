//! The GPS emulator's own conversion between the world's local frame and WGS-84, written independently of the
//! daemon's geodesy so each can check the other. It goes through ECEF exactly: local (x, y, up) to east-north-up
//! by the datum's rotation, ENU to ECEF about the datum origin, ECEF to geodetic by fixed-point iteration on the
//! latitude (converged to well below a micrometre).
//!
//! The local frame is the paper's: +y along the robot's heading at start, `y_axis_bearing_deg` clockwise from true
//! north; +x 90 degrees clockwise of +y (to the robot's right at start); up along the ellipsoid normal at the origin.

use locd_types::Datum;

/// WGS-84 semi-major axis, metres.
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS-84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;

fn e2() -> f64 {
    WGS84_F * (2.0 - WGS84_F)
}

/// Geodetic (degrees, degrees, metres above the ellipsoid) to Earth-centred Earth-fixed metres.
pub fn geodetic_to_ecef(lat_deg: f64, lon_deg: f64, height: f64) -> [f64; 3] {
    let (lat, lon) = (lat_deg.to_radians(), lon_deg.to_radians());
    let n = WGS84_A / (1.0 - e2() * lat.sin().powi(2)).sqrt();
    [
        (n + height) * lat.cos() * lon.cos(),
        (n + height) * lat.cos() * lon.sin(),
        (n * (1.0 - e2()) + height) * lat.sin(),
    ]
}

/// ECEF metres to geodetic (degrees, degrees, metres above the ellipsoid).
pub fn ecef_to_geodetic(p: [f64; 3]) -> (f64, f64, f64) {
    let [x, y, z] = p;
    let lon = y.atan2(x);
    let r = x.hypot(y);
    // Fixed point on tan(lat) = (z + e2 N sin(lat)) / r; converges geometrically for terrestrial heights.
    let mut lat = z.atan2(r * (1.0 - e2()));
    for _ in 0..20 {
        let n = WGS84_A / (1.0 - e2() * lat.sin().powi(2)).sqrt();
        let next = (z + e2() * n * lat.sin()).atan2(r);
        let done = (next - lat).abs() < 1e-15;
        lat = next;
        if done {
            break;
        }
    }
    let n = WGS84_A / (1.0 - e2() * lat.sin().powi(2)).sqrt();
    let height = if lat.cos().abs() > 1e-6 {
        r / lat.cos() - n
    } else {
        z.abs() - n * (1.0 - e2())
    };
    (lat.to_degrees(), lon.to_degrees(), height)
}

/// Unit vectors (in ECEF) of east, north and up at a geodetic point.
fn enu_axes(lat_deg: f64, lon_deg: f64) -> [[f64; 3]; 3] {
    let (lat, lon) = (lat_deg.to_radians(), lon_deg.to_radians());
    let (sl, cl, so, co) = (lat.sin(), lat.cos(), lon.sin(), lon.cos());
    [[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]]
}

/// East and north components of the local x and y unit vectors.
fn local_axes(datum: &Datum) -> ([f64; 2], [f64; 2]) {
    let b = datum.bearing_deg_or_north().to_radians();
    // +y points along the bearing; +x is 90 degrees clockwise of it.
    ([b.cos(), -b.sin()], [b.sin(), b.cos()])
}

/// Local frame (metres; `up` relative to the datum's height) to WGS-84 (degrees, degrees, ellipsoidal metres).
pub fn local_to_geodetic(datum: &Datum, x: f64, y: f64, up: f64) -> (f64, f64, f64) {
    let (xa, ya) = local_axes(datum);
    let east = x * xa[0] + y * ya[0];
    let north = x * xa[1] + y * ya[1];
    let o = geodetic_to_ecef(datum.lat, datum.lon, datum.height);
    let [e, n, u] = enu_axes(datum.lat, datum.lon);
    let p = [0, 1, 2].map(|i| o[i] + east * e[i] + north * n[i] + up * u[i]);
    ecef_to_geodetic(p)
}

/// WGS-84 to the local frame: (x, y, up) in metres.
pub fn geodetic_to_local(datum: &Datum, lat: f64, lon: f64, height: f64) -> (f64, f64, f64) {
    let o = geodetic_to_ecef(datum.lat, datum.lon, datum.height);
    let p = geodetic_to_ecef(lat, lon, height);
    let d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
    let [e, n, u] = enu_axes(datum.lat, datum.lon);
    let dot = |a: [f64; 3]| a[0] * d[0] + a[1] * d[1] + a[2] * d[2];
    let (east, north, up) = (dot(e), dot(n), dot(u));
    let (xa, ya) = local_axes(datum);
    (east * xa[0] + north * xa[1], east * ya[0] + north * ya[1], up)
}

/// Bearing (degrees clockwise from true north, 0..360) of the local direction (dx, dy).
pub fn local_bearing(datum: &Datum, dx: f64, dy: f64) -> f64 {
    (datum.bearing_deg_or_north() + dx.atan2(dy).to_degrees()).rem_euclid(360.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ecef_of_known_points() {
        // The equator at the prime meridian, and the north pole.
        let p = geodetic_to_ecef(0.0, 0.0, 0.0);
        assert!((p[0] - WGS84_A).abs() < 1e-6 && p[1].abs() < 1e-6 && p[2].abs() < 1e-6);
        let b = WGS84_A * (1.0 - WGS84_F);
        let q = geodetic_to_ecef(90.0, 0.0, 0.0);
        assert!((q[2] - b).abs() < 1e-6);
    }

    #[test]
    fn round_trip_within_10_km_to_a_tenth_of_a_millimetre() {
        let datum = Datum {
            y_axis_bearing_deg: Some(30.0),
            ..Datum::default()
        };
        for &(x, y, up) in &[
            (0.0, 0.0, 0.0),
            (10_000.0, -3_000.0, 12.0),
            (-7_071.0, 7_071.0, -5.0),
            (1.0, 2.0, 0.5),
        ] {
            let (lat, lon, h) = local_to_geodetic(&datum, x, y, up);
            let (x2, y2, up2) = geodetic_to_local(&datum, lat, lon, h);
            assert!(
                (x - x2).abs() < 1e-4 && (y - y2).abs() < 1e-4 && (up - up2).abs() < 1e-4,
                "{x} {y} {up}"
            );
        }
    }

    #[test]
    fn axes_follow_the_bearing() {
        // With +y due east, a step along +y moves east (longitude grows) and +x points south.
        let datum = Datum {
            y_axis_bearing_deg: Some(90.0),
            ..Datum::default()
        };
        let (lat, lon, _) = local_to_geodetic(&datum, 0.0, 100.0, 0.0);
        assert!(lon > datum.lon && (lat - datum.lat).abs() < 1e-6);
        let (lat, _, _) = local_to_geodetic(&datum, 100.0, 0.0, 0.0);
        assert!(lat < datum.lat);
        // 100 m north is about 100 / 110 900 degrees of latitude at 34 degrees.
        let north = Datum::default();
        let (lat, _, _) = local_to_geodetic(&north, 0.0, 100.0, 0.0);
        assert!(((lat - north.lat) * 110_900.0 - 100.0).abs() < 0.5);
        assert!((local_bearing(&datum, 1.0, 0.0) - 180.0).abs() < 1e-9);
    }
}
