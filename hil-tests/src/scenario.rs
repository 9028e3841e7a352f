//! A scenario: the robot's errors, the sensors' settings, where the world sits on the Earth, where GPS suffers, and
//! what the robot does. Scenario files are TOML (`hil-tests/scenarios/*.toml`, built into the binary so `locd-emu
//! --scenario NAME` works from anywhere).
//!
//! ```toml
//! name = "square"
//! description = "..."
//! seed = 1                      # default seed of the random processes
//!
//! [robot]                       # world::RobotSettings: axle_m, alpha_left, alpha_right, beta, quantization_mm_s,
//! beta = 1.1111                 # slip_sigma, slip_tau, turn_slip_sigma, turn_slip_tau, [robot.limits]
//!
//! [gyro]                        # emu::gyro_board::GyroBoardParams (sensor settings in [gyro.sensor])
//! [gps]                         # emu::gps_receiver::ReceiverSettings (error model in [gps.errors])
//!
//! [datum]                       # locd_types::Datum
//! lat = 34.018552
//! lon = -118.289507
//!
//! [[gps_zones]]                 # geo_frame::GpsZone
//! kind = "outage"
//! polygon = [[0, 6], [1, 6], [1, 9], [0, 9]]
//!
//! [[obstacles]]                 # obstacles::Structure: wall | building | vehicle
//! label = "building A"
//! kind = "building"
//! polygon = [[-10, -5], [10, -5], [10, -1], [-10, -1]]
//!
//! [[people]]                    # obstacles::Person: radius_m, speed_m_s, path, start_s,
//! label = "pedestrian"          # start_when_robot_within_m, walk = once | back_and_forth | loop
//! path = [[3, 20], [-3, 20]]
//! start_when_robot_within_m = 6
//!
//! [sonar]                       # sensors::sonar::SonarSettings: cone_deg, rays, max_range_m, max_incidence_deg,
//! noise_fraction = 0.01         # noise_m, noise_fraction, dropout, cycle_ms
//!
//! [trajectory]                  # absent: the robot moves only when a client commands it
//! limits = { accel = 0.3, rot_accel = 60 }
//! [[trajectory.segments]]
//! kind = "straight"             # straight {distance, speed} | turn {angle, rate} | arc {radius, angle, speed} |
//! distance = 2.0                # wait {seconds}
//! speed = 0.3
//!
//! [calibration]                 # only in calibration scenarios, see `CalibrationSettings`
//! kind = "tachometer"
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::emu::gps_receiver::ReceiverSettings;
use crate::emu::gyro_board::GyroBoardParams;
use crate::geo_frame::{GpsZone, GpsZoneKind};
use crate::obstacles::{ObstacleField, Person, Structure};
use crate::sensors::sonar::SonarSettings;
use crate::trajectory::Trajectory;
use crate::world::RobotSettings;
use locd_types::Datum;

/// Which calibration data a scenario produces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CalibrationSettings {
    /// The robot on a box, wheels in the air: each speed held for `hold_s` while a tachometer reads the true wheel
    /// surface speed once a second.
    Tachometer {
        /// True wheel surface speeds to hold, mm/s.
        speeds_mm_s: Vec<f64>,
        /// Seconds each speed is held.
        hold_s: f64,
        /// Relative 1-sigma error of a tachometer reading.
        #[serde(default = "default_tachometer_noise")]
        tachometer_noise: f64,
    },
    /// Every `turn` segment of the trajectory is one measured turn: the encoders' predicted angle next to the
    /// angle measured on the floor.
    Turns {
        /// 1-sigma error of a measured angle, degrees.
        #[serde(default = "default_turn_noise")]
        measurement_noise_deg: f64,
    },
    /// The robot stands still: the gyro record gives its bias.
    Stationary,
}

fn default_tachometer_noise() -> f64 {
    0.001
}

fn default_turn_noise() -> f64 {
    0.1
}

/// One scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Default seed of the world's random processes.
    #[serde(default = "default_seed")]
    pub seed: u64,
    #[serde(default)]
    pub robot: RobotSettings,
    /// The gyro board's and sensor's settings, kept as written and read by [`Scenario::gyro_board_params`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro: Option<toml::Value>,
    /// The GPS receiver's settings, kept as written and read by [`Scenario::gps_receiver_settings`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gps: Option<toml::Value>,
    #[serde(default)]
    pub datum: Datum,
    #[serde(default)]
    pub gps_zones: Vec<GpsZone>,
    /// Walls, buildings and vehicles.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<Structure>,
    /// People walking about.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub people: Vec<Person>,
    #[serde(default)]
    pub sonar: SonarSettings,
    /// The robot's true motion; `None` for a world that only moves on command.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trajectory: Option<Trajectory>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<CalibrationSettings>,
}

fn default_seed() -> u64 {
    1
}

/// A scenario that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("no scenario named {0:?} (built in: {list}) and no such file", list = builtin_names().join(", "))]
    Unknown(String),
    #[error("reading {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Parse {
        path: String,
        #[source]
        source: Box<toml::de::Error>,
    },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

/// The scenario files shipped with the crate, by name.
pub const BUILTIN: &[(&str, &str)] = &[
    ("square", include_str!("../scenarios/square.toml")),
    ("triangle", include_str!("../scenarios/triangle.toml")),
    ("loop", include_str!("../scenarios/loop.toml")),
    ("out-and-back", include_str!("../scenarios/out-and-back.toml")),
    ("corridors", include_str!("../scenarios/corridors.toml")),
    ("outdoor", include_str!("../scenarios/outdoor.toml")),
    ("figure5", include_str!("../scenarios/figure5.toml")),
    ("tachometer-bench", include_str!("../scenarios/tachometer-bench.toml")),
    ("measured-turns", include_str!("../scenarios/measured-turns.toml")),
    ("stationary", include_str!("../scenarios/stationary.toml")),
];

/// The route files beside the built-in scenarios that the robot drives on command (`NAME-route.toml`), by the
/// scenario's name.
pub const BUILTIN_ROUTES: &[(&str, &str)] = &[("figure5", include_str!("../scenarios/figure5-route.toml"))];

/// The route to drive in the scenario `name_or_path` names: the file `NAME-route.toml` beside a scenario file, or a
/// built-in scenario's; the text and where it came from. None when there is none.
pub fn route_beside(name_or_path: &str) -> Option<(String, std::path::PathBuf)> {
    let path = Path::new(name_or_path);
    if path.exists() {
        let stem = path.file_stem()?.to_string_lossy();
        let route = path.with_file_name(format!("{stem}-route.toml"));
        return std::fs::read_to_string(&route).ok().map(|text| (text, route));
    }
    BUILTIN_ROUTES
        .iter()
        .find(|(n, _)| *n == name_or_path)
        .map(|(n, text)| (text.to_string(), format!("hil-tests/scenarios/{n}-route.toml").into()))
}

/// Names of the built-in scenarios.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(n, _)| *n).collect()
}

impl Scenario {
    /// Parses scenario text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: origin.to_string(),
            source: Box::new(e),
        })?;
        scenario.validate().map_err(|message| ScenarioError::Invalid {
            path: origin.to_string(),
            message,
        })?;
        Ok(scenario)
    }

    /// A built-in scenario by name, or a scenario file by path (a path is tried first if it exists).
    pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        let path = Path::new(name_or_path);
        if path.exists() {
            let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
                path: name_or_path.to_string(),
                source,
            })?;
            return Scenario::parse(&text, name_or_path);
        }
        BUILTIN
            .iter()
            .find(|(n, _)| *n == name_or_path)
            .map(|(n, text)| Scenario::parse(text, &format!("built-in scenario {n}")))
            .unwrap_or_else(|| Err(ScenarioError::Unknown(name_or_path.to_string())))
    }

    /// The gyro board and sensor settings of the `[gyro]` section (defaults where absent).
    pub fn gyro_board_params(&self) -> Result<GyroBoardParams, String> {
        match &self.gyro {
            None => Ok(GyroBoardParams::default()),
            Some(v) => v
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| format!("[gyro]: {e}")),
        }
    }

    /// The GPS receiver's settings of the `[gps]` section (defaults where absent).
    pub fn gps_receiver_settings(&self) -> Result<ReceiverSettings, String> {
        match &self.gps {
            None => Ok(ReceiverSettings::default()),
            Some(v) => v.clone().try_into().map_err(|e: toml::de::Error| format!("[gps]: {e}")),
        }
    }

    /// The world's obstacles, people at the start of their walks.
    pub fn obstacle_field(&self) -> ObstacleField {
        ObstacleField::new(self.obstacles.clone(), self.people.clone())
    }

    /// Whether GPS is lost (outage), poor (degraded) or misled (multipath) at a local point; outage wins where zones
    /// overlap, then degraded.
    pub fn gps_zone_at(&self, x: f64, y: f64) -> Option<GpsZoneKind> {
        let mut found = None;
        for z in self.gps_zones.iter().filter(|z| z.contains(x, y)) {
            match z.kind {
                GpsZoneKind::Outage => return Some(GpsZoneKind::Outage),
                GpsZoneKind::Degraded => found = Some(GpsZoneKind::Degraded),
                GpsZoneKind::Multipath => {
                    found.get_or_insert(GpsZoneKind::Multipath);
                }
            }
        }
        found
    }

    /// Seconds the scenario runs: the trajectory's duration, or for a tachometer bench the holds.
    pub fn duration(&self) -> Option<f64> {
        if let Some(CalibrationSettings::Tachometer {
            speeds_mm_s, hold_s, ..
        }) = &self.calibration
        {
            return Some(speeds_mm_s.len() as f64 * hold_s);
        }
        self.trajectory.as_ref().map(|t| t.duration())
    }

    fn validate_obstacles(&self) -> Result<(), String> {
        let finite = |points: &[[f64; 2]]| points.iter().flatten().all(|v| v.is_finite());
        for (i, o) in self.obstacles.iter().enumerate() {
            let key = format!("obstacles[{i}] ({:?})", o.label);
            if o.polygon.len() < 3 {
                return Err(format!("{key}.polygon needs at least 3 vertices"));
            }
            if !finite(&o.polygon) {
                return Err(format!("{key}.polygon has a coordinate that is not a number"));
            }
        }
        for (i, p) in self.people.iter().enumerate() {
            let key = format!("people[{i}] ({:?})", p.label);
            if p.path.is_empty() || !finite(&p.path) {
                return Err(format!("{key}.path needs at least one point of numbers"));
            }
            if !(p.radius_m.is_finite() && p.radius_m > 0.0) {
                return Err(format!("{key}.radius_m must be a positive number, not {}", p.radius_m));
            }
            if !(p.speed_m_s.is_finite() && p.speed_m_s >= 0.0) {
                return Err(format!("{key}.speed_m_s must be zero or positive, not {}", p.speed_m_s));
            }
            if let Some(r) = p.start_when_robot_within_m.filter(|r| !(r.is_finite() && *r > 0.0)) {
                return Err(format!(
                    "{key}.start_when_robot_within_m must be a positive number, not {r}"
                ));
            }
            if let Some(t) = p.start_s.filter(|t| !(t.is_finite() && *t >= 0.0)) {
                return Err(format!("{key}.start_s must be zero or positive, not {t}"));
            }
        }
        if let Some(f) = self.robot.footprint {
            if !(f.length_m > 0.0 && f.width_m > 0.0) {
                return Err("robot.footprint length_m and width_m must be positive".into());
            }
        }
        Ok(())
    }

    fn validate(&self) -> Result<(), String> {
        self.gyro_board_params()?;
        self.gps_receiver_settings()?;
        let r = &self.robot;
        let positive = [
            ("robot.axle_m", r.axle_m),
            ("robot.alpha_left", r.alpha_left),
            ("robot.alpha_right", r.alpha_right),
            ("robot.beta", r.beta),
            ("robot.slip_tau", r.slip_tau),
            ("robot.turn_slip_tau", r.turn_slip_tau),
            ("sonar.cone_deg", self.sonar.cone_deg),
            ("sonar.max_range_m", self.sonar.max_range_m),
            ("sonar.max_incidence_deg", self.sonar.max_incidence_deg),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{key} must be a positive number, not {v}"));
            }
        }
        let non_negative = [
            ("robot.quantization_mm_s", r.quantization_mm_s),
            ("robot.slip_sigma", r.slip_sigma),
            ("robot.turn_slip_sigma", r.turn_slip_sigma),
            ("sonar.noise_m", self.sonar.noise_m),
            ("sonar.noise_fraction", self.sonar.noise_fraction),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{key} must be zero or positive, not {v}"));
            }
        }
        if !(-90.0..=90.0).contains(&self.datum.lat) || !(-180.0..=180.0).contains(&self.datum.lon) {
            return Err(format!(
                "datum {}, {} is not a latitude and longitude",
                self.datum.lat, self.datum.lon
            ));
        }
        for (i, z) in self.gps_zones.iter().enumerate() {
            if z.polygon.len() < 3 {
                return Err(format!("gps_zones[{i}] needs at least 3 vertices"));
            }
        }
        self.validate_obstacles()?;
        if !(0.0..=1.0).contains(&self.sonar.dropout) {
            return Err(format!(
                "sonar.dropout must be within 0 to 1, not {}",
                self.sonar.dropout
            ));
        }
        if self.sonar.rays == 0 || self.sonar.cycle_ms == 0 {
            return Err("sonar.rays and sonar.cycle_ms must be at least 1".into());
        }
        if let Some(t) = &self.trajectory {
            use crate::trajectory::Segment;
            for (i, s) in t.segments.iter().enumerate() {
                let ok = match *s {
                    Segment::Straight { distance, speed } => distance.is_finite() && speed > 0.0,
                    Segment::Turn { angle, rate } => angle.is_finite() && rate > 0.0,
                    Segment::Arc { radius, angle, speed } => radius > 0.0 && angle.is_finite() && speed > 0.0,
                    Segment::Wait { seconds } => seconds >= 0.0,
                };
                if !ok {
                    return Err(format!(
                        "trajectory segment {i} ({s:?}) has a non-positive speed, rate or radius"
                    ));
                }
            }
            if !(t.limits.accel > 0.0 && t.limits.rot_accel > 0.0) {
                return Err("trajectory.limits must be positive".into());
            }
        }
        match &self.calibration {
            Some(CalibrationSettings::Tachometer {
                speeds_mm_s, hold_s, ..
            }) if speeds_mm_s.is_empty() || *hold_s < 1.0 => {
                Err("a tachometer bench needs speeds and holds of at least 1 s".into())
            }
            Some(CalibrationSettings::Turns { .. }) if self.trajectory.is_none() => {
                Err("measured turns need a trajectory with turn segments".into())
            }
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const WITH_OBSTACLES: &str = r#"
name = "t"
[robot.footprint]
length_m = 0.6
width_m = 0.5
[[obstacles]]
label = "car"
kind = "vehicle"
polygon = [[1, 1], [3, 1], [3, 2], [1, 2]]
[[people]]
label = "walker"
path = [[0, 5], [4, 5]]
start_when_robot_within_m = 3
walk = "back_and_forth"
[sonar]
dropout = 0.05
"#;

    #[test]
    fn obstacles_people_and_sonar_are_read() {
        let s = Scenario::parse(WITH_OBSTACLES, "t.toml").unwrap();
        assert_eq!(s.obstacles[0].kind, crate::obstacles::StructureKind::Vehicle);
        assert_eq!(s.people[0].radius_m, 0.25, "default radius");
        assert_eq!(s.people[0].walk, crate::obstacles::Walk::BackAndForth);
        assert_eq!(s.sonar.dropout, 0.05);
        assert_eq!(s.sonar.cone_deg, 30.0, "defaults for the rest");
        assert_eq!(s.robot.footprint.unwrap().length_m, 0.6);
        assert_eq!(s.obstacle_field().len(), 2);
    }

    #[test]
    fn bad_obstacles_are_errors_naming_the_key() {
        let err = |text: &str| Scenario::parse(text, "t.toml").unwrap_err().to_string();
        let e = err(&WITH_OBSTACLES
            .replace("[3, 2], [1, 2]", "[3, 2]")
            .replace("[1, 1], ", ""));
        assert!(
            e.contains("obstacles[0] (\"car\").polygon needs at least 3 vertices"),
            "{e}"
        );
        let e = err(&WITH_OBSTACLES.replace("start_when_robot_within_m = 3", "start_when_robot_within_m = -3"));
        assert!(e.contains("people[0] (\"walker\").start_when_robot_within_m"), "{e}");
        let e = err(&WITH_OBSTACLES.replace("walk = \"back_and_forth\"", "walk = \"run\""));
        assert!(e.contains("walk") && e.contains("run"), "{e}");
        let e = err(&WITH_OBSTACLES.replace("kind = \"vehicle\"", "kind = \"vehicle\"\nheight = 2"));
        assert!(e.contains("height"), "{e}");
        let e = err(&WITH_OBSTACLES.replace("dropout = 0.05", "dropout = 2"));
        assert!(e.contains("sonar.dropout"), "{e}");
    }
}
