//! Where GPS suffers in the emulated world: zones of the local frame, set by the scenario, read by the GPS emulator.
//! How the frame sits on the Earth is the scenario's [`locd_types::Datum`]; the conversion code belongs to the GPS
//! emulator ([`crate::geodesy_ref`]) and is independent of the daemon's geodesy, so the one can check the other.

use serde::{Deserialize, Serialize};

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
