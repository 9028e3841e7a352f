//! Waypoints in the paper's dual representation (section 4.2): a location given by its latitude and longitude, by
//! its metric coordinates in the datum's local frame, or both. Where GPS is good the GPS controller steers on the
//! first; where it is lost the dead-reckoning controller steers on the second. A waypoint given in one
//! representation gets the other through the datum; one given in both keeps both as written, since the paper's two
//! representations come from different sources (a GPS survey and a map) and need not agree to the centimetre.

use crate::geodesy::{Geodetic, LocalFrame};
use crate::landmarks::Landmark;
use serde::{Deserialize, Serialize};

/// WGS-84 latitude and longitude, degrees.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatLon {
    pub lat: f64,
    pub lon: f64,
}

/// A point of the datum's local frame, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocalPoint {
    pub x: f64,
    pub y: f64,
}

/// One destination or intermediate location of a route.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Waypoint {
    pub label: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub geodetic: Option<LatLon>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub local: Option<LocalPoint>,
    /// The robot has arrived once it is this close, metres.
    pub tolerance_m: f64,
}

/// A waypoint with both representations, ready to steer on.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Target {
    pub label: String,
    pub geodetic: LatLon,
    pub local: LocalPoint,
    pub tolerance_m: f64,
}

/// Why a waypoint cannot be steered on.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum WaypointError {
    #[error("waypoint {0:?} has neither a geodetic nor a local position")]
    NoPosition(String),
    #[error("waypoint {0:?} is given in one representation only and there is no datum yet to derive the other")]
    NoDatum(String),
}

impl Waypoint {
    /// The waypoint at a landmark's marked position: its WGS-84 and datum-frame position when the mark has a
    /// global pose, otherwise its dead-reckoned position (the local frame of a run without a datum).
    pub fn at_mark(mark: &Landmark, tolerance_m: f64) -> Waypoint {
        let (geodetic, local) = match &mark.global {
            Some(g) => (
                Some(LatLon { lat: g.lat, lon: g.lon }),
                LocalPoint {
                    x: g.pose.x,
                    y: g.pose.y,
                },
            ),
            None => (
                None,
                LocalPoint {
                    x: mark.local.x,
                    y: mark.local.y,
                },
            ),
        };
        Waypoint {
            label: mark.label.clone(),
            geodetic,
            local: Some(local),
            tolerance_m,
        }
    }

    /// Both representations, the missing one derived through `frame` (the estimator's datum frame).
    pub fn target(&self, frame: Option<&LocalFrame>) -> Result<Target, WaypointError> {
        let derive = || frame.ok_or_else(|| WaypointError::NoDatum(self.label.clone()));
        let (geodetic, local) = match (self.geodetic, self.local) {
            (Some(g), Some(l)) => (g, l),
            (Some(g), None) => {
                let frame = derive()?;
                let p = frame.to_local(&Geodetic {
                    lat: g.lat,
                    lon: g.lon,
                    height: frame.datum().origin.height,
                });
                (g, LocalPoint { x: p.x, y: p.y })
            }
            (None, Some(l)) => {
                let g = derive()?.to_geodetic_at_datum_height(l.x, l.y);
                (LatLon { lat: g.lat, lon: g.lon }, l)
            }
            (None, None) => return Err(WaypointError::NoPosition(self.label.clone())),
        };
        Ok(Target {
            label: self.label.clone(),
            geodetic,
            local,
            tolerance_m: self.tolerance_m,
        })
    }
}

/// Where a labelled landmark is: the daemon answers from its landmark store, a test from a list.
pub trait MarkLookup {
    fn mark(&self, label: &str) -> Option<Landmark>;
}

impl<F: Fn(&str) -> Option<Landmark>> MarkLookup for F {
    fn mark(&self, label: &str) -> Option<Landmark> {
        self(label)
    }
}

impl MarkLookup for Vec<Landmark> {
    fn mark(&self, label: &str) -> Option<Landmark> {
        self.iter().find(|m| m.label == label).cloned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geodesy::Datum;
    use crate::pose::{GlobalPose, PlanarPose, PoseSource};

    fn frame() -> LocalFrame {
        LocalFrame::new(Datum {
            origin: Geodetic {
                lat: 34.018552,
                lon: -118.289507,
                height: 60.0,
            },
            y_axis_bearing_deg: 30.0,
        })
    }

    fn waypoint(geodetic: Option<LatLon>, local: Option<LocalPoint>) -> Waypoint {
        Waypoint {
            label: "p".into(),
            geodetic,
            local,
            tolerance_m: 1.0,
        }
    }

    #[test]
    fn the_missing_representation_is_derived_through_the_datum() {
        let f = frame();
        let from_local = waypoint(None, Some(LocalPoint { x: 40.0, y: -120.0 }))
            .target(Some(&f))
            .unwrap();
        let back = f.to_local(&Geodetic {
            lat: from_local.geodetic.lat,
            lon: from_local.geodetic.lon,
            height: 60.0,
        });
        assert!(
            (back.x - 40.0).abs() < 0.01 && (back.y + 120.0).abs() < 0.01,
            "{back:?}"
        );
        let from_geodetic = waypoint(Some(from_local.geodetic), None).target(Some(&f)).unwrap();
        assert!((from_geodetic.local.x - 40.0).abs() < 0.01, "{from_geodetic:?}");
        assert!((from_geodetic.local.y + 120.0).abs() < 0.01, "{from_geodetic:?}");
        // Both given: both kept, even where they disagree.
        let both = waypoint(
            Some(LatLon { lat: 34.0, lon: -118.0 }),
            Some(LocalPoint { x: 1.0, y: 2.0 }),
        );
        let t = both.target(None).unwrap();
        assert_eq!((t.geodetic.lat, t.local.y), (34.0, 2.0));
    }

    #[test]
    fn without_a_datum_or_a_position_there_is_no_target() {
        let w = waypoint(None, Some(LocalPoint { x: 1.0, y: 2.0 }));
        assert_eq!(w.target(None), Err(WaypointError::NoDatum("p".into())));
        assert_eq!(
            waypoint(None, None).target(Some(&frame())),
            Err(WaypointError::NoPosition("p".into()))
        );
    }

    #[test]
    fn a_mark_is_a_waypoint_at_its_position() {
        let local = PlanarPose {
            x: 3.0,
            y: 4.0,
            ..PlanarPose::default()
        };
        let mut mark = Landmark {
            label: "mine".into(),
            t: 1.0,
            time: None,
            local,
            global: None,
            source: PoseSource::DeadReckoning,
        };
        let w = vec![mark.clone()]
            .mark("mine")
            .map(|m| Waypoint::at_mark(&m, 0.5))
            .unwrap();
        assert_eq!(
            (w.geodetic, w.local, w.tolerance_m),
            (None, Some(LocalPoint { x: 3.0, y: 4.0 }), 0.5)
        );
        mark.global = Some(GlobalPose {
            pose: PlanarPose {
                x: 5.0,
                y: 6.0,
                ..local
            },
            lat: 34.1,
            lon: -118.1,
            height: None,
        });
        let lookup = |label: &str| (label == "mine").then(|| mark.clone());
        let w = Waypoint::at_mark(&lookup.mark("mine").unwrap(), 0.5);
        assert_eq!(w.geodetic, Some(LatLon { lat: 34.1, lon: -118.1 }));
        assert_eq!(w.local, Some(LocalPoint { x: 5.0, y: 6.0 }));
        assert!(lookup.mark("other").is_none());
    }
}
