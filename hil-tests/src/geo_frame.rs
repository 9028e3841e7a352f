//! How the emulated world's local frame sits on the Earth, and where GPS suffers: set by the scenario, read by the
//! GPS emulator. The conversion code belongs to the GPS emulator and is independent of the daemon's geodesy, so the
//! one can check the other.

use serde::{Deserialize, Serialize};

/// The geodetic origin of the local frame and the frame's orientation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Datum {
    /// WGS-84 latitude of the local origin, degrees.
    pub lat: f64,
    /// WGS-84 longitude of the local origin, degrees.
    pub lon: f64,
    /// Height of the local origin above the WGS-84 ellipsoid, metres.
    #[serde(default)]
    pub height: f64,
    /// Direction of the local +y axis (the robot's heading at start), degrees clockwise from true north.
    #[serde(default)]
    pub y_axis_bearing_deg: f64,
}

impl Default for Datum {
    /// Point o of the paper's Table 2 (USC campus), local +y due north.
    fn default() -> Self {
        Datum {
            lat: 34.018552,
            lon: -118.289507,
            height: 60.0,
            y_axis_bearing_deg: 0.0,
        }
    }
}

/// What a zone does to the receiver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GpsZoneKind {
    /// Fewer satellites, multipath jumps of several metres, growing reported errors.
    Degraded,
    /// No fix at all, as between tall buildings.
    Outage,
    /// Reflections only: the reported position steps by ten to thirty metres every second or so, while the
    /// receiver reports its nominal sigma and satellite count (it cannot tell).
    Multipath,
}

/// A polygon in the local frame (metres) where GPS reception is affected.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpsZone {
    pub kind: GpsZoneKind,
    /// Vertices (x, y) in metres, in order; the polygon closes itself.
    pub polygon: Vec<[f64; 2]>,
}

impl GpsZone {
    /// Whether a local point lies inside the polygon (even-odd rule).
    pub fn contains(&self, x: f64, y: f64) -> bool {
        crate::obstacles::contains(&self.polygon, [x, y])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_zone_contains_its_inside_only() {
        let z = GpsZone {
            kind: GpsZoneKind::Outage,
            polygon: vec![[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]],
        };
        assert!(z.contains(1.0, 1.0));
        assert!(!z.contains(3.0, 1.0));
        assert!(!z.contains(1.0, -0.1));
    }
}
