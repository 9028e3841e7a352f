//! The navigation requests and replies: `?GOTO={...}`, `?ROUTE={"waypoints":[...]}`, `?STOP;` and `?NAV;`.

use crate::navigation::{LatLon, LocalPoint, NavEvent, NavStatus, Waypoint};
use serde::{Deserialize, Serialize};

/// One waypoint as a request gives it: `lat`/`lon`, `x`/`y` (metres in the datum's local frame) or both.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaypointRequest {
    #[serde(default)]
    pub label: Option<String>,
    #[serde(default)]
    pub lat: Option<f64>,
    #[serde(default)]
    pub lon: Option<f64>,
    #[serde(default)]
    pub x: Option<f64>,
    #[serde(default)]
    pub y: Option<f64>,
    /// Arrival tolerance, metres; `[navigation] default_tolerance_m` when absent.
    #[serde(default)]
    pub tolerance_m: Option<f64>,
}

/// The argument of `?GOTO=`: one waypoint, and whether it runs after the client disconnects.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct GotoRequest {
    #[serde(flatten)]
    pub waypoint: WaypointRequest,
    #[serde(default)]
    pub detached: bool,
}

/// The argument of `?ROUTE=`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RouteRequest {
    pub waypoints: Vec<WaypointRequest>,
    #[serde(default)]
    pub detached: bool,
}

/// Why a waypoint of a request cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum WaypointRequestError {
    #[error("waypoint {index}: give lat and lon together, x and y together, and at least one pair")]
    Position { index: usize },
}

impl WaypointRequest {
    /// The waypoint, labelled `wp<index>` when the request gives no label. Ranges are the navigator's to check.
    pub fn waypoint(&self, index: usize, default_tolerance_m: f64) -> Result<Waypoint, WaypointRequestError> {
        let pair = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => Ok(Some((a, b))),
            (None, None) => Ok(None),
            _ => Err(WaypointRequestError::Position { index }),
        };
        let geodetic = pair(self.lat, self.lon)?.map(|(lat, lon)| LatLon { lat, lon });
        let local = pair(self.x, self.y)?.map(|(x, y)| LocalPoint { x, y });
        if geodetic.is_none() && local.is_none() {
            return Err(WaypointRequestError::Position { index });
        }
        Ok(Waypoint {
            label: self.label.clone().unwrap_or_else(|| format!("wp{index}")),
            geodetic,
            local,
            tolerance_m: self.tolerance_m.unwrap_or(default_tolerance_m),
        })
    }
}

/// `?NAV;` and the NAV objects of a watch: the navigator's status.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NavReply {
    #[serde(flatten)]
    pub status: NavStatus,
}

/// A navigation event streamed to watchers.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NavEventReply {
    #[serde(flatten)]
    pub event: NavEvent,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goto(json: &str) -> GotoRequest {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn a_goto_gives_one_waypoint_in_either_representation() {
        let g = goto(r#"{"lat":34.0,"lon":-118.0}"#);
        let w = g.waypoint.waypoint(0, 1.0).unwrap();
        assert_eq!(w.geodetic, Some(LatLon { lat: 34.0, lon: -118.0 }));
        assert_eq!((w.local, w.tolerance_m, w.label.as_str()), (None, 1.0, "wp0"));
        let g = goto(r#"{"x":3,"y":4,"tolerance_m":0.5,"label":"door","detached":true}"#);
        assert!(g.detached);
        let w = g.waypoint.waypoint(0, 1.0).unwrap();
        assert_eq!((w.local, w.tolerance_m), (Some(LocalPoint { x: 3.0, y: 4.0 }), 0.5));
        assert_eq!(
            goto(r#"{"x":3}"#).waypoint.waypoint(2, 1.0),
            Err(WaypointRequestError::Position { index: 2 })
        );
        assert!(goto("{}").waypoint.waypoint(0, 1.0).is_err());
        assert!(serde_json::from_str::<RouteRequest>(r#"{"waypoints":[{"x":1,"y":2,"z":3}]}"#).is_err());
    }
}
