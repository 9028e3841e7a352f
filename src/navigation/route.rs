//! Route files: the waypoints of a route in order, as `[[waypoint]]` tables of a TOML file.
//!
//! ```toml
//! [[waypoint]]
//! label = "building B"
//! lat = 34.019452        # WGS-84 degrees; with lon
//! lon = -118.289507
//! x = 0.0                # metres in the datum's local frame; with y
//! y = 100.0
//! tolerance_m = 1.0
//!
//! [[waypoint]]
//! mark = "door"          # a landmark marked earlier (`locd mark`), by its label
//! tolerance_m = 0.5
//! ```
//!
//! A waypoint gives lat/lon, x/y, or both (a missing one is derived through the datum when the waypoint becomes
//! active), or names a mark. Errors name the file, line and key, as for the daemon's config.

use super::waypoint::{LatLon, LocalPoint, MarkLookup, Waypoint};
use crate::landmarks::validate_label;
use crate::validation::{error_at, load_toml_text, parse_toml, Checker, ConfigError, Validate};
use serde::Deserialize;
use std::path::Path;

/// A route as its file writes it.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RouteFile {
    #[serde(default)]
    waypoint: Vec<WaypointEntry>,
}

/// One `[[waypoint]]` table.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct WaypointEntry {
    /// Absent for a mark: the mark's label.
    label: Option<String>,
    lat: Option<f64>,
    lon: Option<f64>,
    x: Option<f64>,
    y: Option<f64>,
    mark: Option<String>,
    tolerance_m: f64,
}

/// Largest arrival tolerance accepted, metres.
const MAX_TOLERANCE_M: f64 = 100.0;
/// Largest local coordinate accepted, metres: the local frame is a tangent plane, good for a few tens of km.
const MAX_LOCAL_M: f64 = 50_000.0;

impl Validate for RouteFile {
    fn validate(&self, check: &mut Checker) {
        check.require("waypoint", !self.waypoint.is_empty(), || {
            "a route needs at least one [[waypoint]]".into()
        });
        for (i, w) in self.waypoint.iter().enumerate() {
            check.nested(&format!("waypoint[{i}]"), w);
        }
    }
}

impl Validate for WaypointEntry {
    fn validate(&self, check: &mut Checker) {
        let pair = |a: Option<f64>, b: Option<f64>| a.is_some() == b.is_some();
        check.require(
            if self.lat.is_some() { "lat" } else { "lon" },
            pair(self.lat, self.lon),
            || "lat and lon go together".into(),
        );
        check.require(if self.x.is_some() { "x" } else { "y" }, pair(self.x, self.y), || {
            "x and y go together".into()
        });
        let has_position = self.lat.is_some() || self.lon.is_some() || self.x.is_some() || self.y.is_some();
        match &self.mark {
            Some(mark) => {
                check.require("mark", !has_position, || {
                    "a mark is its own position: give mark or coordinates, not both".into()
                });
                check.require("mark", validate_label(mark).is_ok(), || {
                    format!("{mark:?} is not a mark label")
                });
            }
            None => {
                check.require("tolerance_m", has_position, || {
                    "the waypoint has no position: give lat/lon, x/y or mark".into()
                });
                check.require("label", self.label.is_some(), || {
                    "a waypoint without a mark needs a label".into()
                });
            }
        }
        if let Some(label) = &self.label {
            check.require("label", validate_label(label).is_ok(), || {
                format!("{label:?}: {}", validate_label(label).unwrap_err())
            });
        }
        if let Some(lat) = self.lat {
            check.range("lat", lat, -90.0, 90.0, "degrees");
        }
        if let Some(lon) = self.lon {
            check.range("lon", lon, -180.0, 180.0, "degrees");
        }
        if let Some(x) = self.x {
            check.range("x", x, -MAX_LOCAL_M, MAX_LOCAL_M, "m");
        }
        if let Some(y) = self.y {
            check.range("y", y, -MAX_LOCAL_M, MAX_LOCAL_M, "m");
        }
        check.range("tolerance_m", self.tolerance_m, 0.01, MAX_TOLERANCE_M, "m");
    }
}

/// One waypoint of a route file: a position, or a mark still to be looked up.
#[derive(Clone, Debug, PartialEq)]
pub enum RouteEntry {
    Waypoint(Waypoint),
    Mark {
        /// The waypoint's own label, when the file gives one.
        label: Option<String>,
        mark: String,
        tolerance_m: f64,
    },
}

/// The entries of the route file `text` (read from `file`), marks left unresolved: `locd route` hands them to the
/// daemon, which looks them up in its landmark store.
pub fn parse_route_entries(text: &str, file: &Path) -> Result<Vec<RouteEntry>, ConfigError> {
    let route: RouteFile = parse_toml(text, file)?;
    Ok(route
        .waypoint
        .into_iter()
        .map(|w| match (w.mark, w.lat.zip(w.lon), w.x.zip(w.y)) {
            (Some(mark), _, _) => RouteEntry::Mark {
                label: w.label,
                mark,
                tolerance_m: w.tolerance_m,
            },
            (None, geodetic, local) => RouteEntry::Waypoint(Waypoint {
                label: w.label.unwrap_or_default(),
                geodetic: geodetic.map(|(lat, lon)| LatLon { lat, lon }),
                local: local.map(|(x, y)| LocalPoint { x, y }),
                tolerance_m: w.tolerance_m,
            }),
        })
        .collect())
}

/// The waypoints of the route file `text` (read from `file`), marks looked up in `marks`.
pub fn parse_route(text: &str, file: &Path, marks: &dyn MarkLookup) -> Result<Vec<Waypoint>, ConfigError> {
    parse_route_entries(text, file)?
        .into_iter()
        .enumerate()
        .map(|(i, entry)| match entry {
            RouteEntry::Waypoint(w) => Ok(w),
            RouteEntry::Mark {
                label,
                mark,
                tolerance_m,
            } => match marks.mark(&mark) {
                Some(found) => Ok(Waypoint {
                    label: label.unwrap_or_else(|| mark.clone()),
                    ..Waypoint::at_mark(&found, tolerance_m)
                }),
                None => Err(error_at(
                    text,
                    file,
                    &format!("waypoint[{i}].mark"),
                    format!("there is no mark {mark:?}"),
                )),
            },
        })
        .collect()
}

/// Reads the route file `path` and [`parse_route`]s it.
pub fn load_route(path: &Path, marks: &dyn MarkLookup) -> Result<Vec<Waypoint>, ConfigError> {
    parse_route(&load_toml_text(path)?, path, marks)
}

/// Reads the route file `path` and [`parse_route_entries`]s it.
pub fn load_route_entries(path: &Path) -> Result<Vec<RouteEntry>, ConfigError> {
    parse_route_entries(&load_toml_text(path)?, path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::landmarks::Landmark;
    use crate::pose::{PlanarPose, PoseSource};

    fn no_marks() -> Vec<Landmark> {
        Vec::new()
    }

    fn parse(text: &str) -> Result<Vec<Waypoint>, ConfigError> {
        let marks = vec![Landmark {
            label: "door".into(),
            t: 0.0,
            time: None,
            local: PlanarPose {
                x: 7.0,
                y: -2.0,
                ..PlanarPose::default()
            },
            global: None,
            source: PoseSource::DeadReckoning,
        }];
        parse_route(text, Path::new("route.toml"), &marks)
    }

    #[test]
    fn a_good_route_in_order_with_both_representations_and_a_mark() {
        let text =
            "[[waypoint]]\nlabel = \"A\"\nlat = 34.0185\nlon = -118.2895\nx = 0.0\ny = 0.0\ntolerance_m = 1.0\n\n\
                    [[waypoint]]\nlabel = \"b\"\nx = 10.0\ny = 120.5\ntolerance_m = 2.0\n\n\
                    [[waypoint]]\nlabel = \"gps only\"\nlat = 34.02\nlon = -118.29\ntolerance_m = 1.5\n\n\
                    [[waypoint]]\nmark = \"door\"\ntolerance_m = 0.5\n";
        let route = parse(text).unwrap();
        assert_eq!(route.len(), 4);
        assert_eq!(route[0].label, "A");
        assert_eq!(
            route[0].geodetic,
            Some(LatLon {
                lat: 34.0185,
                lon: -118.2895
            })
        );
        assert_eq!(route[0].local, Some(LocalPoint { x: 0.0, y: 0.0 }));
        assert_eq!(
            (route[1].geodetic, route[1].local),
            (None, Some(LocalPoint { x: 10.0, y: 120.5 }))
        );
        assert_eq!((route[2].local, route[2].tolerance_m), (None, 1.5));
        assert_eq!(route[3].label, "door");
        assert_eq!(
            (route[3].local, route[3].tolerance_m),
            (Some(LocalPoint { x: 7.0, y: -2.0 }), 0.5)
        );
    }

    #[test]
    fn entries_keep_marks_for_the_daemon_to_look_up() {
        let text = "[[waypoint]]\nlabel = \"A\"\nx = 1.0\ny = 2.0\ntolerance_m = 1.0\n\n\
                    [[waypoint]]\nmark = \"window\"\nlabel = \"w\"\ntolerance_m = 0.5\n";
        let entries = parse_route_entries(text, Path::new("route.toml")).unwrap();
        assert_eq!(entries.len(), 2);
        assert!(
            matches!(&entries[0], RouteEntry::Waypoint(w) if w.label == "A"),
            "{entries:?}"
        );
        assert_eq!(
            entries[1],
            RouteEntry::Mark {
                label: Some("w".into()),
                mark: "window".into(),
                tolerance_m: 0.5
            }
        );
        // The same file checked against a store without that mark.
        assert!(parse(text).unwrap_err().message.contains("there is no mark \"window\""));
    }

    fn err(text: &str) -> ConfigError {
        parse(text).unwrap_err()
    }

    #[test]
    fn bad_route_files_name_file_line_and_key() {
        let one = "[[waypoint]]\nlabel = \"A\"\nx = 1.0\ny = 2.0\ntolerance_m = 1.0\n\n";
        let e = err(&format!(
            "{one}[[waypoint]]\nlabel = \"B\"\nlat = 95.0\nlon = 0.0\ntolerance_m = 1.0\n"
        ));
        assert_eq!((e.line, e.key.as_deref()), (Some(9), Some("waypoint[1].lat")), "{e}");
        assert!(
            e.to_string()
                .starts_with("route.toml:9:1: waypoint[1].lat: 95 is out of range"),
            "{e}"
        );
        let e = err(&format!(
            "{one}[[waypoint]]\nlabel = \"B\"\nlat = 34.0\ntolerance_m = 1.0\n"
        ));
        assert_eq!((e.line, e.key.as_deref()), (Some(9), Some("waypoint[1].lat")), "{e}");
        assert!(e.message.contains("lat and lon go together"), "{e}");
        let e = err(&format!(
            "{one}[[waypoint]]\nlabel = \"B\"\nx = 1.0\ny = 2.0\ntolerance = 1.0\n"
        ));
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(11), Some("waypoint.tolerance")),
            "{e}"
        );
        assert!(e.message.contains("unknown field"), "{e}");
        let e = err(&format!(
            "{one}[[waypoint]]\nlabel = \"B\"\nx = \"north\"\ny = 2.0\ntolerance_m = 1.0\n"
        ));
        assert_eq!(e.line, Some(9), "{e}");
        assert!(e.message.contains("invalid type"), "{e}");
        let e = err(&format!("{one}[[waypoint]]\nlabel = \"B\"\ntolerance_m = 1.0\n"));
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(9), Some("waypoint[1].tolerance_m")),
            "{e}"
        );
        assert!(e.message.contains("no position"), "{e}");
        let e = err(&format!(
            "{one}[[waypoint]]\nlabel = \"B\"\nx = 1.0\ny = 2.0\ntolerance_m = 0.0\n"
        ));
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(11), Some("waypoint[1].tolerance_m")),
            "{e}"
        );
        let e = err(&format!("{one}[[waypoint]]\nmark = \"window\"\ntolerance_m = 1.0\n"));
        assert_eq!((e.line, e.key.as_deref()), (Some(8), Some("waypoint[1].mark")), "{e}");
        assert!(e.message.contains("there is no mark \"window\""), "{e}");
        let e = err(&format!(
            "{one}[[waypoint]]\nmark = \"door\"\nx = 1.0\ny = 2.0\ntolerance_m = 1.0\n"
        ));
        assert_eq!((e.line, e.key.as_deref()), (Some(8), Some("waypoint[1].mark")), "{e}");
        let e = err("[[waypoint]]\nx = 1.0\ny = 2.0\ntolerance_m = 1.0\n");
        assert_eq!((e.line, e.key.as_deref()), (Some(1), Some("waypoint[0].label")), "{e}");
        let e = err("");
        assert_eq!(e.key.as_deref(), Some("waypoint"), "{e}");
        let e = err("[[waypoint]\n");
        assert_eq!(e.line, Some(1), "{e}");
        let e = load_route(Path::new("/nonexistent/route.toml"), &no_marks()).unwrap_err();
        assert!(e.to_string().starts_with("/nonexistent/route.toml: cannot read"), "{e}");
        let e = load_route_entries(Path::new("/nonexistent/route.toml")).unwrap_err();
        assert!(e.to_string().starts_with("/nonexistent/route.toml: cannot read"), "{e}");
    }
}
