//! The geodetic anchor of the paper's local frame: where its origin is on the Earth and which way its +y axis points.
//!
//! The estimator reads it from `[estimator.datum]`; a scenario of the emulated world sets it in `[datum]`.

use serde::{Deserialize, Serialize};

/// The geodetic origin of the local frame and the frame's orientation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Datum {
    /// WGS-84 latitude of the local origin, degrees.
    pub lat: f64,
    /// WGS-84 longitude of the local origin, degrees.
    pub lon: f64,
    /// Height of the origin above the WGS-84 ellipsoid, metres. Default 0.
    #[serde(default)]
    pub height: f64,
    /// Bearing of the local +y axis (the robot's heading at start), degrees clockwise from true north. Absent: not
    /// known beforehand, and the estimator aligns it from the GPS track.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y_axis_bearing_deg: Option<f64>,
}

impl Datum {
    /// The bearing of local +y, degrees; due north where the datum gives none. The emulated world's frame always
    /// has a bearing, and a scenario that names none points its +y north.
    pub fn bearing_deg_or_north(&self) -> f64 {
        self.y_axis_bearing_deg.unwrap_or(0.0)
    }

    /// The same anchor with its bearing stated: what a daemon told the emulated world's frame is given.
    pub fn with_known_bearing(self) -> Datum {
        Datum {
            y_axis_bearing_deg: Some(self.bearing_deg_or_north()),
            ..self
        }
    }
}

impl Default for Datum {
    /// Point o of the paper's Table 2 (USC campus), local +y due north.
    fn default() -> Self {
        Datum {
            lat: 34.018552,
            lon: -118.289507,
            height: 60.0,
            y_axis_bearing_deg: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_datum_without_bearing_reads_and_writes_without_one() {
        let d: Datum = serde_json::from_str(r#"{"lat":1.5,"lon":-2.0}"#).unwrap();
        assert_eq!((d.height, d.y_axis_bearing_deg), (0.0, None));
        assert_eq!(d.bearing_deg_or_north(), 0.0);
        assert_eq!(
            serde_json::to_string(&d).unwrap(),
            r#"{"lat":1.5,"lon":-2.0,"height":0.0}"#
        );
        let known = Datum {
            y_axis_bearing_deg: Some(30.0),
            ..d
        };
        assert_eq!(known.with_known_bearing(), known);
        assert_eq!(d.with_known_bearing().y_axis_bearing_deg, Some(0.0));
    }
}
