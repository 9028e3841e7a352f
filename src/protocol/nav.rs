//! The navigation requests and replies: `?GOTO={...}`, `?ROUTE={"waypoints":[...]}`, `?STOP;` and `?NAV;`.

use super::reply::MarkReport;
use crate::navigation::{LatLon, LocalPoint, NavEvent, NavStatus, Waypoint};
use serde::{Deserialize, Serialize};

/// One waypoint as a request gives it: `lat`/`lon`, `x`/`y` (metres in the datum's local frame), both, or a `mark`
/// (a landmark's label, resolved through the landmark store).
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
    /// A landmark by its label: the waypoint is where it was marked.
    #[serde(default)]
    pub mark: Option<String>,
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
    #[error("waypoint {index}: give lat and lon together, x and y together, and at least one pair, or a mark")]
    Position { index: usize },
    #[error("waypoint {index}: a mark is its own position: give mark or coordinates, not both")]
    MarkAndPosition { index: usize },
    #[error("waypoint {index}: there is no mark {label:?} (?MARKS; lists the stored ones)")]
    NoMark { index: usize, label: String },
    #[error("waypoint {index}: mark {label:?} has no position")]
    MarkWithoutPosition { index: usize, label: String },
}

impl WaypointRequest {
    /// The waypoint, labelled `wp<index>` (or with the mark's label) when the request gives no label, a mark looked
    /// up in `marks` (the store's, oldest first). Ranges are the navigator's to check.
    pub fn waypoint(
        &self,
        index: usize,
        default_tolerance_m: f64,
        marks: &[MarkReport],
    ) -> Result<Waypoint, WaypointRequestError> {
        let pair = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => Ok(Some((a, b))),
            (None, None) => Ok(None),
            _ => Err(WaypointRequestError::Position { index }),
        };
        let geodetic = pair(self.lat, self.lon)?.map(|(lat, lon)| LatLon { lat, lon });
        let local = pair(self.x, self.y)?.map(|(x, y)| LocalPoint { x, y });
        let tolerance_m = self.tolerance_m.unwrap_or(default_tolerance_m);
        if let Some(label) = &self.mark {
            if geodetic.is_some() || local.is_some() {
                return Err(WaypointRequestError::MarkAndPosition { index });
            }
            let mark = marks
                .iter()
                .rev()
                .find(|m| &m.label == label)
                .ok_or_else(|| WaypointRequestError::NoMark {
                    index,
                    label: label.clone(),
                })?;
            let waypoint =
                mark_waypoint(mark, tolerance_m).ok_or_else(|| WaypointRequestError::MarkWithoutPosition {
                    index,
                    label: label.clone(),
                })?;
            return Ok(Waypoint {
                label: self.label.clone().unwrap_or(waypoint.label.clone()),
                ..waypoint
            });
        }
        if geodetic.is_none() && local.is_none() {
            return Err(WaypointRequestError::Position { index });
        }
        Ok(Waypoint {
            label: self.label.clone().unwrap_or_else(|| format!("wp{index}")),
            geodetic,
            local,
            tolerance_m,
        })
    }
}

/// The waypoint at a stored mark, as `Waypoint::at_mark` makes it from a landmark: both representations from the
/// global pose when the mark has one with WGS-84, otherwise the dead-reckoned position.
fn mark_waypoint(mark: &MarkReport, tolerance_m: f64) -> Option<Waypoint> {
    let global = mark.global.as_ref().and_then(|g| {
        let (lat, lon, x, y) = (g.lat?, g.lon?, g.local.x?, g.local.y?);
        Some((LatLon { lat, lon }, LocalPoint { x, y }))
    });
    let (geodetic, local) = match global {
        Some((geodetic, local)) => (Some(geodetic), local),
        None => (
            None,
            LocalPoint {
                x: mark.local.x?,
                y: mark.local.y?,
            },
        ),
    };
    Some(Waypoint {
        label: mark.label.clone(),
        geodetic,
        local: Some(local),
        tolerance_m,
    })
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
        let w = g.waypoint.waypoint(0, 1.0, &[]).unwrap();
        assert_eq!(w.geodetic, Some(LatLon { lat: 34.0, lon: -118.0 }));
        assert_eq!((w.local, w.tolerance_m, w.label.as_str()), (None, 1.0, "wp0"));
        let g = goto(r#"{"x":3,"y":4,"tolerance_m":0.5,"label":"door","detached":true}"#);
        assert!(g.detached);
        let w = g.waypoint.waypoint(0, 1.0, &[]).unwrap();
        assert_eq!((w.local, w.tolerance_m), (Some(LocalPoint { x: 3.0, y: 4.0 }), 0.5));
        assert_eq!(
            goto(r#"{"x":3}"#).waypoint.waypoint(2, 1.0, &[]),
            Err(WaypointRequestError::Position { index: 2 })
        );
        assert!(goto("{}").waypoint.waypoint(0, 1.0, &[]).is_err());
        assert!(serde_json::from_str::<RouteRequest>(r#"{"waypoints":[{"x":1,"y":2,"z":3}]}"#).is_err());
    }

    #[test]
    fn a_mark_is_resolved_through_the_stored_marks() {
        use crate::landmarks::Landmark;
        use crate::pose::{GlobalPose, PlanarPose, PoseSource};
        let local = PlanarPose {
            x: 3.0,
            y: 4.0,
            ..PlanarPose::default()
        };
        let dead_reckoned = Landmark {
            label: "door".into(),
            t: 1.0,
            time: None,
            local,
            global: None,
            source: PoseSource::DeadReckoning,
        };
        let anchored = Landmark {
            label: "gate".into(),
            global: Some(GlobalPose {
                pose: PlanarPose {
                    x: 5.0,
                    y: 6.0,
                    ..local
                },
                lat: 34.1,
                lon: -118.1,
                height: None,
            }),
            source: PoseSource::Gps,
            ..dead_reckoned.clone()
        };
        let marks: Vec<MarkReport> = [&dead_reckoned, &anchored].map(MarkReport::from).into();
        let w = goto(r#"{"mark":"door"}"#).waypoint.waypoint(0, 1.0, &marks).unwrap();
        assert_eq!(
            (w.label.as_str(), w.geodetic, w.local, w.tolerance_m),
            ("door", None, Some(LocalPoint { x: 3.0, y: 4.0 }), 1.0)
        );
        let w = goto(r#"{"mark":"gate","label":"out","tolerance_m":0.5}"#)
            .waypoint
            .waypoint(0, 1.0, &marks)
            .unwrap();
        assert_eq!(
            (w.label.as_str(), w.geodetic, w.local, w.tolerance_m),
            (
                "out",
                Some(LatLon { lat: 34.1, lon: -118.1 }),
                Some(LocalPoint { x: 5.0, y: 6.0 }),
                0.5
            )
        );
        let missing = goto(r#"{"mark":"window"}"#)
            .waypoint
            .waypoint(1, 1.0, &marks)
            .unwrap_err();
        assert_eq!(
            missing.to_string(),
            "waypoint 1: there is no mark \"window\" (?MARKS; lists the stored ones)"
        );
        assert_eq!(
            goto(r#"{"mark":"door","x":1,"y":2}"#).waypoint.waypoint(0, 1.0, &marks),
            Err(WaypointRequestError::MarkAndPosition { index: 0 })
        );
    }
}
