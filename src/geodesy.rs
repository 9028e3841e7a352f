//! WGS-84 geodetic coordinates, Earth-centred Earth-fixed (ECEF) vectors, and the local metric frame of a datum.
//!
//! The local frame (the paper's dual representation, section 4.2) is a tangent plane at the datum's origin: +y points
//! at the datum's bearing (degrees clockwise from true north), +x 90 degrees clockwise from it, +z up along the
//! ellipsoid normal. For a bearing of 0 it is east-north-up. Conversions go through ECEF exactly, so they hold at any
//! distance; the local frame's x-y plane is flat, so far from the origin a point on the ground has a negative z.

use nalgebra::{Matrix3, Vector3};

/// WGS-84 semi-major axis, metres.
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS-84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// WGS-84 first eccentricity squared.
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A WGS-84 position: latitude and longitude in degrees, height above the ellipsoid in metres.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Geodetic {
    pub lat: f64,
    pub lon: f64,
    pub height: f64,
}

/// Geodetic to ECEF, metres.
pub fn geodetic_to_ecef(g: &Geodetic) -> Vector3<f64> {
    let (lat, lon) = (g.lat.to_radians(), g.lon.to_radians());
    let n = prime_vertical_radius(lat);
    Vector3::new(
        (n + g.height) * lat.cos() * lon.cos(),
        (n + g.height) * lat.cos() * lon.sin(),
        (n * (1.0 - WGS84_E2) + g.height) * lat.sin(),
    )
}

/// ECEF (metres) to geodetic by Bowring's formula (1976), applied twice. Each application takes the latitude from
/// the parametric latitude of the previous one without any trigonometry (tangents, sines and cosines come from square
/// roots), so the cost is a few square roots and two `atan2`. From 1 km below the surface to 100 km above it the
/// second application is at the limit of double precision (the tests compare it with a fixed-point iteration to
/// 1e-15 rad).
/// The daemon converts every pose it publishes, which is why this is not a loop to convergence.
pub fn ecef_to_geodetic(e: &Vector3<f64>) -> Geodetic {
    let b = WGS84_A * (1.0 - WGS84_F);
    // Second eccentricity squared.
    let ep2 = WGS84_E2 / (1.0 - WGS84_E2);
    let p = e.x.hypot(e.y);
    let lon = e.y.atan2(e.x);
    // tan(parametric latitude) = num / den; the first guess is that of a point on the ellipsoid.
    let (mut num, mut den) = (e.z * WGS84_A, p * b);
    let (mut lat_num, mut lat_den) = (e.z, p);
    for _ in 0..2 {
        let r = (num * num + den * den).sqrt();
        let (sin_u, cos_u) = if r > 0.0 { (num / r, den / r) } else { (0.0, 1.0) };
        lat_num = e.z + ep2 * b * sin_u * sin_u * sin_u;
        lat_den = p - WGS84_E2 * WGS84_A * cos_u * cos_u * cos_u;
        // tan(parametric latitude) = (1 - f) tan(latitude).
        num = (1.0 - WGS84_F) * lat_num;
        den = lat_den;
    }
    let lat = lat_num.atan2(lat_den);
    let r = (lat_num * lat_num + lat_den * lat_den).sqrt();
    let (sin_lat, cos_lat) = if r > 0.0 {
        (lat_num / r, lat_den / r)
    } else {
        (0.0, 1.0)
    };
    // This form of the height holds at the poles too (where p = 0).
    let h = p * cos_lat + e.z * sin_lat - WGS84_A * (1.0 - WGS84_E2 * sin_lat * sin_lat).sqrt();
    Geodetic {
        lat: lat.to_degrees(),
        lon: lon.to_degrees(),
        height: h,
    }
}

fn prime_vertical_radius(lat_rad: f64) -> f64 {
    WGS84_A / (1.0 - WGS84_E2 * lat_rad.sin().powi(2)).sqrt()
}

/// The datum: origin of the local frame and the bearing of its +y axis.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Datum {
    pub origin: Geodetic,
    /// Bearing of local +y, degrees clockwise from true north.
    pub y_axis_bearing_deg: f64,
}

/// A local metric frame fixed by a datum.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalFrame {
    datum: Datum,
    origin_ecef: Vector3<f64>,
    /// Rows: local x, y, z axes expressed in ECEF.
    ecef_to_local: Matrix3<f64>,
    /// Columns: the same axes (the transpose, kept so a conversion does not transpose).
    local_to_ecef: Matrix3<f64>,
    /// Gaussian mean radius of curvature at the origin plus the origin's height, metres.
    mean_radius: f64,
}

impl LocalFrame {
    pub fn new(datum: Datum) -> Self {
        let (lat, lon) = (datum.origin.lat.to_radians(), datum.origin.lon.to_radians());
        let east = Vector3::new(-lon.sin(), lon.cos(), 0.0);
        let north = Vector3::new(-lat.sin() * lon.cos(), -lat.sin() * lon.sin(), lat.cos());
        let up = Vector3::new(lat.cos() * lon.cos(), lat.cos() * lon.sin(), lat.sin());
        let b = datum.y_axis_bearing_deg.to_radians();
        let y_axis = east * b.sin() + north * b.cos();
        let x_axis = east * b.cos() - north * b.sin();
        let ecef_to_local = Matrix3::from_rows(&[x_axis.transpose(), y_axis.transpose(), up.transpose()]);
        let w2 = 1.0 - WGS84_E2 * lat.sin().powi(2);
        LocalFrame {
            datum,
            origin_ecef: geodetic_to_ecef(&datum.origin),
            ecef_to_local,
            local_to_ecef: ecef_to_local.transpose(),
            mean_radius: WGS84_A * (1.0 - WGS84_E2).sqrt() / w2 + datum.origin.height,
        }
    }

    pub fn datum(&self) -> &Datum {
        &self.datum
    }

    /// Geodetic to local (x, y, z) metres.
    pub fn to_local(&self, g: &Geodetic) -> Vector3<f64> {
        self.ecef_to_local * (geodetic_to_ecef(g) - self.origin_ecef)
    }

    /// Local (x, y, z) metres to geodetic.
    pub fn to_geodetic(&self, local: &Vector3<f64>) -> Geodetic {
        ecef_to_geodetic(&(self.origin_ecef + self.local_to_ecef * local))
    }

    /// The geodetic position of the planar point (x, y) at the datum's height: the point of the plane dropped onto
    /// the surface at the datum's height. Latitude and longitude do not change along a point's own ellipsoid
    /// normal, so it is enough to find a point near that surface above or below (x, y): the plane falls away from
    /// the surface as d^2 / (2 R), with R the Gaussian mean radius at the origin, which puts the point within a few
    /// centimetres of the surface at 10 km, and the normal's tilt there (1.6e-3 rad) turns that into micrometres.
    pub fn to_geodetic_at_datum_height(&self, x: f64, y: f64) -> Geodetic {
        let r = self.mean_radius;
        let z = r - (r * r - x * x - y * y).max(0.0).sqrt();
        let g = self.to_geodetic(&Vector3::new(x, y, -z));
        Geodetic {
            lat: g.lat,
            lon: g.lon,
            height: self.datum.origin.height,
        }
    }
}

/// The row-major 3x3 east-north-up covariance of a datum-frame (x, y) covariance whose +y points at `bearing_deg`
/// (clockwise from north). The height's variance is not estimated: it is given the larger horizontal variance, so a
/// consumer that draws or gates in three dimensions sees no false certainty (mark it "approximated").
pub fn east_north_covariance(cov: &[f64; 9], bearing_deg: f64) -> [f64; 9] {
    let (s, c) = bearing_deg.to_radians().sin_cos();
    // Columns: the datum's +x and +y axes in east-north.
    let r = [[c, s], [-s, c]];
    let p = [[cov[0], cov[1]], [cov[3], cov[4]]];
    let mut out = [0.0; 9];
    for i in 0..2 {
        for j in 0..2 {
            out[i * 3 + j] = (0..2)
                .flat_map(|k| (0..2).map(move |l| (k, l)))
                .map(|(k, l)| r[i][k] * p[k][l] * r[j][l])
                .sum();
        }
    }
    out[8] = out[0].max(out[4]);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Vincenty's inverse formula, written here independently of the ECEF path: geodesic distance (m) and forward
    /// azimuth (rad) between two points on the ellipsoid.
    fn vincenty(lat1: f64, lon1: f64, lat2: f64, lon2: f64) -> (f64, f64) {
        let (a, f) = (6_378_137.0_f64, 1.0 / 298.257_223_563);
        let b = a * (1.0 - f);
        let u1 = ((1.0 - f) * lat1.to_radians().tan()).atan();
        let u2 = ((1.0 - f) * lat2.to_radians().tan()).atan();
        let l = (lon2 - lon1).to_radians();
        let mut lambda = l;
        let (mut sin_s, mut cos_s, mut sigma, mut cos2a, mut cos2sm);
        loop {
            sin_s = ((u2.cos() * lambda.sin()).powi(2)
                + (u1.cos() * u2.sin() - u1.sin() * u2.cos() * lambda.cos()).powi(2))
            .sqrt();
            cos_s = u1.sin() * u2.sin() + u1.cos() * u2.cos() * lambda.cos();
            sigma = sin_s.atan2(cos_s);
            let sin_a = u1.cos() * u2.cos() * lambda.sin() / sin_s;
            cos2a = 1.0 - sin_a * sin_a;
            cos2sm = cos_s - 2.0 * u1.sin() * u2.sin() / cos2a;
            let c = f / 16.0 * cos2a * (4.0 + f * (4.0 - 3.0 * cos2a));
            let next =
                l + (1.0 - c) * f * sin_a * (sigma + c * sin_s * (cos2sm + c * cos_s * (-1.0 + 2.0 * cos2sm * cos2sm)));
            if (next - lambda).abs() < 1e-14 {
                lambda = next;
                break;
            }
            lambda = next;
        }
        let u_sq = cos2a * (a * a - b * b) / (b * b);
        let aa = 1.0 + u_sq / 16384.0 * (4096.0 + u_sq * (-768.0 + u_sq * (320.0 - 175.0 * u_sq)));
        let bb = u_sq / 1024.0 * (256.0 + u_sq * (-128.0 + u_sq * (74.0 - 47.0 * u_sq)));
        let ds = bb
            * sin_s
            * (cos2sm
                + bb / 4.0
                    * (cos_s * (-1.0 + 2.0 * cos2sm * cos2sm)
                        - bb / 6.0 * cos2sm * (-3.0 + 4.0 * sin_s * sin_s) * (-3.0 + 4.0 * cos2sm * cos2sm)));
        let s = b * aa * (sigma - ds);
        let az = (u2.cos() * lambda.sin()).atan2(u1.cos() * u2.sin() - u1.sin() * u2.cos() * lambda.cos());
        (s, az)
    }

    /// The fixed-point iteration on the latitude, run to 1e-15 rad: the reference for Bowring's formula.
    fn ecef_to_geodetic_iterated(e: &Vector3<f64>) -> Geodetic {
        let p = e.x.hypot(e.y);
        let mut lat = e.z.atan2(p * (1.0 - WGS84_E2));
        let height = |lat: f64| p * lat.cos() + e.z * lat.sin() - WGS84_A * (1.0 - WGS84_E2 * lat.sin().powi(2)).sqrt();
        for _ in 0..20 {
            let n = prime_vertical_radius(lat);
            let next = e.z.atan2(p * (1.0 - WGS84_E2 * n / (n + height(lat))));
            let done = (next - lat).abs() < 1e-15;
            lat = next;
            if done {
                break;
            }
        }
        Geodetic {
            lat: lat.to_degrees(),
            lon: e.y.atan2(e.x).to_degrees(),
            height: height(lat),
        }
    }

    #[test]
    fn bowring_equals_the_iteration_to_the_limit_of_double_precision() {
        let (mut worst_lat, mut worst_h) = (0.0f64, 0.0f64);
        for i in 0..=180 {
            let lat = -90.0 + i as f64;
            for lon in [-179.9, -118.289507, 0.0, 33.3, 180.0] {
                for h in [-1000.0, -10.0, 0.0, 60.0, 1000.0, 10_000.0, 100_000.0] {
                    let e = geodetic_to_ecef(&Geodetic { lat, lon, height: h });
                    let (fast, reference) = (ecef_to_geodetic(&e), ecef_to_geodetic_iterated(&e));
                    assert_eq!(fast.lon, reference.lon);
                    worst_lat = worst_lat.max((fast.lat - reference.lat).abs());
                    worst_h = worst_h.max((fast.height - reference.height).abs());
                }
            }
        }
        // A double near 90 degrees resolves 1.4e-14 deg (1.6 nm), a height of 6.4e6 m (an ECEF coordinate) 9.3e-10 m; one
        // application of the formula alone is 100 times worse.
        assert!(worst_lat < 5e-14, "latitude differs by up to {worst_lat} deg");
        assert!(worst_h < 1e-8, "height differs by up to {worst_h} m");
    }

    fn usc() -> Datum {
        Datum {
            origin: Geodetic {
                lat: 34.018552,
                lon: -118.289507,
                height: 0.0,
            },
            y_axis_bearing_deg: 0.0,
        }
    }

    #[test]
    fn ecef_of_points_known_by_hand() {
        let e = geodetic_to_ecef(&Geodetic {
            lat: 0.0,
            lon: 0.0,
            height: 0.0,
        });
        assert!((e - Vector3::new(WGS84_A, 0.0, 0.0)).norm() < 1e-9);
        let e = geodetic_to_ecef(&Geodetic {
            lat: 0.0,
            lon: 90.0,
            height: 100.0,
        });
        assert!((e - Vector3::new(0.0, WGS84_A + 100.0, 0.0)).norm() < 1e-8);
        // The pole is at the semi-minor axis b = a (1 - f) = 6 356 752.314 245 m.
        let e = geodetic_to_ecef(&Geodetic {
            lat: 90.0,
            lon: 0.0,
            height: 0.0,
        });
        assert!((e.z - 6_356_752.314_245).abs() < 1e-5 && e.x.abs() < 1e-6);
        // At 45 deg: N = a / sqrt(1 - e2/2), x = y-free = N cos45, z = N (1 - e2) sin45.
        let n = WGS84_A / (1.0 - WGS84_E2 / 2.0).sqrt();
        let e = geodetic_to_ecef(&Geodetic {
            lat: 45.0,
            lon: 0.0,
            height: 0.0,
        });
        assert!((e.x - n * 0.5f64.sqrt()).abs() < 1e-8 && (e.z - n * (1.0 - WGS84_E2) * 0.5f64.sqrt()).abs() < 1e-8);
    }

    #[test]
    fn ecef_round_trip_everywhere() {
        for lat in [-89.999, -60.0, -1.0, 0.0, 34.018552, 77.0, 90.0] {
            for lon in [-179.9, -118.289507, 0.0, 45.0, 180.0] {
                for h in [-100.0, 0.0, 60.0, 10_000.0] {
                    let g = Geodetic { lat, lon, height: h };
                    let back = ecef_to_geodetic(&geodetic_to_ecef(&g));
                    let d = (geodetic_to_ecef(&back) - geodetic_to_ecef(&g)).norm();
                    assert!(d < 1e-6, "{g:?} came back {back:?} ({d} m off)");
                }
            }
        }
    }

    #[test]
    fn local_distances_match_vincenty_to_a_millimetre_within_10_km() {
        let frame = LocalFrame::new(usc());
        let o = usc().origin;
        for (i, az_deg) in [0.0f64, 33.0, 90.0, 145.0, 180.0, 260.0, 315.0].iter().enumerate() {
            for dist in [1.0, 100.0, 1000.0, 5000.0, 10_000.0] {
                // A point in the tangent plane at this distance and bearing, put on the ellipsoid.
                let az = (*az_deg).to_radians();
                let (x, y) = (dist * az.sin(), dist * az.cos());
                let g = frame.to_geodetic_at_datum_height(x, y);
                assert!(g.height.abs() < 1e-6);
                // On the surface, the point lies below (x, y) of the plane to well within a millimetre.
                let back = frame.to_local(&g);
                assert!(
                    (back.x - x).hypot(back.y - y) < 1e-4,
                    "{dist} m at {az_deg}: ({}, {})",
                    back.x,
                    back.y
                );
                let (s, az_v) = vincenty(o.lat, o.lon, g.lat, g.lon);
                // The chord between two points on the ellipsoid is shorter than the geodesic by s^3 / (24 rho^2), rho
                // the normal-section radius of curvature along the azimuth (Euler's formula).
                let lat = o.lat.to_radians();
                let w = (1.0 - WGS84_E2 * lat.sin().powi(2)).sqrt();
                let m = WGS84_A * (1.0 - WGS84_E2) / w.powi(3);
                let n = WGS84_A / w;
                let rho = 1.0 / (az_v.cos().powi(2) / m + az_v.sin().powi(2) / n);
                let chord_from_vincenty = s - s.powi(3) / (24.0 * rho * rho);
                let chord_local = frame.to_local(&g).norm();
                assert!(
                    (chord_local - chord_from_vincenty).abs() < 1e-3,
                    "case {i}: {dist} m at {az_deg} deg: local chord {chord_local}, vincenty {chord_from_vincenty}"
                );
                if dist >= 100.0 {
                    let mut daz = az_v - az;
                    daz = (daz + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
                    // 1 mm across the line of sight at this distance (the geodesic's azimuth differs from the plane's
                    // by less than that within 10 km).
                    assert!(daz.abs() * dist < 5e-3, "azimuth off by {daz} rad at {dist} m");
                }
            }
        }
    }

    #[test]
    fn local_round_trip_to_a_micrometre_and_bearing_rotates_the_frame() {
        let north_up = LocalFrame::new(usc());
        let rotated = LocalFrame::new(Datum {
            y_axis_bearing_deg: 90.0,
            ..usc()
        });
        for (x, y, z) in [
            (0.0, 0.0, 0.0),
            (1.0, 2.0, 0.5),
            (-7000.0, 7000.0, -3.0),
            (9999.0, -1.0, 0.0),
        ] {
            let p = Vector3::new(x, y, z);
            let g = north_up.to_geodetic(&p);
            assert!((north_up.to_local(&g) - p).norm() < 1e-6);
            // With +y pointing east, the old +x (east) is the new +y and the old +y (north) is the new -x.
            let q = rotated.to_local(&g);
            assert!((q - Vector3::new(-y, x, z)).norm() < 1e-6, "{q:?}");
        }
        // Point a of the paper's Table 2, by its latitude and longitude, is 3.0 m south and 2.4 m west of o
        // (1e-6 deg of latitude is 0.1109 m there, of longitude 0.0923 m).
        let a = north_up.to_local(&Geodetic {
            lat: 34.018525,
            lon: -118.289533,
            height: 0.0,
        });
        assert!((a.y - (-2.994)).abs() < 0.01 && (a.x - (-2.400)).abs() < 0.01, "{a:?}");
    }

    #[test]
    fn covariance_turns_with_the_datum_bearing() {
        // 4 m^2 along the datum's y, 1 m^2 along x.
        let cov = [1.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 0.0];
        let north = east_north_covariance(&cov, 0.0);
        assert_eq!([north[0], north[1], north[3], north[4]], [1.0, 0.0, 0.0, 4.0]);
        // Datum +y pointing east: the 4 m^2 is east-west.
        let east = east_north_covariance(&cov, 90.0);
        assert!(
            (east[0] - 4.0).abs() < 1e-12 && (east[4] - 1.0).abs() < 1e-12,
            "{east:?}"
        );
        assert!(east[1].abs() < 1e-12 && east[3].abs() < 1e-12);
        // At 45 degrees the cross term appears, symmetric, and the trace is kept.
        let diagonal = east_north_covariance(&cov, 45.0);
        assert!(
            (diagonal[1] - diagonal[3]).abs() < 1e-12 && (diagonal[1] - 1.5).abs() < 1e-12,
            "{diagonal:?}"
        );
        assert!((diagonal[0] + diagonal[4] - 5.0).abs() < 1e-12);
        assert!(
            [2, 5, 6, 7].iter().all(|&i| diagonal[i] == 0.0),
            "up is not correlated: {diagonal:?}"
        );
        assert_eq!(
            diagonal[8],
            diagonal[0].max(diagonal[4]),
            "up takes the larger horizontal variance"
        );
        assert_eq!(east[8], east[0]);
    }
}
