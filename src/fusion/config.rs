//! Estimator configuration: the `[estimator]` table of the daemon's TOML config (or a file holding only it).
//!
//! Units follow the paper where the paper gives numbers: wheel speeds in mm/s, yaw rate in rad/s inside the filter.
//! Everything else is SI with the unit in the key's name where it is not obvious. Every field has a default, so an
//! empty table is a valid configuration for a nominal Pioneer AT with the paper's filter.

use serde::Deserialize;
use thiserror::Error;

/// A configuration value that is out of range, named by its key.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    #[error("estimator.{key}: {message}")]
    OutOfRange { key: &'static str, message: String },
    #[error("{0}")]
    Parse(String),
}

/// The whole estimator configuration.
#[derive(Clone, Debug, PartialEq, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    pub odometry: OdometryConfig,
    pub kalman: KalmanConfig,
    pub gyro: GyroConfig,
    pub gps: GpsConfig,
    pub pose_noise: PoseNoiseConfig,
    /// Geodetic origin and orientation of the local frame. Absent: taken from the first good fix, with the
    /// orientation aligned from the GPS track.
    pub datum: Option<DatumConfig>,
}

/// Calibrated odometry, paper section 2.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OdometryConfig {
    /// Encoder-to-true speed factor of the left wheel pair (paper's alpha; `locd calibrate alpha`). Default 1.
    pub alpha_left: f64,
    /// Encoder-to-true speed factor of the right wheel pair. Default 1.
    pub alpha_right: f64,
    /// Effective-axle factor, the paper's beta of equation 6 (`locd calibrate beta`), defined as the paper defines
    /// it, on encoder speeds: yaw rate = (vR_enc - vL_enc) / (beta * l), so an encoder-predicted 200 deg turn that
    /// is really 180 deg gives beta = 200/180. Default 1.
    pub beta: f64,
    /// Nominal axle length l, metres. Default 0.60 m: the Pioneer 1 AT firmware's own kinematic constant,
    /// 2 / DiffConvFactor = 600 mm (specs/p2os.md section 3); the turn the robot's odometry reports is computed with
    /// it, which is how the paper's "200 degrees predicted" was read. Use 0.588 m for a P2-AT/P3-AT. (The physical
    /// wheel separation, 0.40 m on the P3-AT chassis, is smaller; the skid-steer widening is beta's business.)
    pub axle_length_m: f64,
    /// Wheel speeds at or below this magnitude, mm/s, count as standing still (bias estimation, zero-rate update).
    /// Default 0.5 mm/s: a still Pioneer reports exactly 0.
    pub still_speed_mm_s: f64,
    /// While both wheels report standing still the heading is held (yaw rate taken as 0): a skid-steer robot cannot
    /// turn without its wheels turning. Default true.
    pub zero_rate_when_still: bool,
    /// A gap between measurements longer than this, seconds, is integrated only over this long (the device was
    /// lost; its last rates say nothing about the gap). Default 0.5 s.
    pub max_gap_s: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        OdometryConfig {
            alpha_left: 1.0,
            alpha_right: 1.0,
            beta: 1.0,
            axle_length_m: 0.60,
            still_speed_mm_s: 0.5,
            zero_rate_when_still: true,
            max_gap_s: 0.5,
        }
    }
}

/// The paper's Kalman filter (section 3). State and measurement [vL mm/s, vR mm/s, yaw rate rad/s].
///
/// The paper's numbers, read in the units its state implies (its Figure 3 gives speeds in mm/s, and Phi's third row
/// turns mm/s over mm of axle into rad/s):
/// - Q = diag(1.92 (mm/s)^2, 1.92 (mm/s)^2, 1e-4 (rad/s)^2): per step, a wheel speed may change by about 1.4 mm/s
///   and the yaw rate by 0.01 rad/s (0.57 deg/s) beyond what equation 4 predicts;
/// - R = diag(0.832 (mm/s)^2, 0.832 (mm/s)^2, 1e-6 (rad/s)^2): encoder speed noise 0.91 mm/s, gyro noise
///   0.001 rad/s (0.057 deg/s). The gyro is trusted 100 times more than the wheels' yaw rate prediction.
///
/// The paper's step is one SIP period, 0.1 s. We step the filter on every gyro sample, so Q is scaled by
/// dt / `q_reference_step_s` (the process noise is a random walk: its variance grows with time, not with steps).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KalmanConfig {
    /// Diagonal of Q per reference step: [(mm/s)^2, (mm/s)^2, (rad/s)^2]. Default the paper's [1.92, 1.92, 1e-4].
    pub q: [f64; 3],
    /// Diagonal of R: [(mm/s)^2, (mm/s)^2, (rad/s)^2]. Default the paper's [0.832, 0.832, 1e-6].
    pub r: [f64; 3],
    /// The step Q is given for, seconds. Default 0.1 s (the paper's SIP period).
    pub q_reference_step_s: f64,
    /// Diagonal of the initial covariance P0, same units as Q. Default equal to the paper's Q.
    pub p0: [f64; 3],
}

impl Default for KalmanConfig {
    fn default() -> Self {
        KalmanConfig {
            q: [1.92, 1.92, 1e-4],
            r: [0.832, 0.832, 1e-6],
            q_reference_step_s: 0.1,
            p0: [1.92, 1.92, 1e-4],
        }
    }
}

/// The gyro and its bias (issue 3, "Bias").
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GyroConfig {
    /// Use the gyro at all. Default true; false runs calibrated odometry only.
    pub enabled: bool,
    /// Length of the start-up bias window, seconds, during which the wheels must report standing still. Default 5 s.
    pub bias_window_s: f64,
    /// Samples in the first part of a still spell are skipped, seconds: the chassis still rocks after stopping and
    /// the SIP speeds lag the motion. Default 0.3 s.
    pub still_settle_s: f64,
    /// A still spell after start-up re-estimates the bias once it has lasted this long, seconds (zero-velocity
    /// update). Default 2 s.
    pub zupt_window_s: f64,
    /// The bias estimate of a still spell is mixed into the running bias with this weight in (0, 1]: 1 replaces it.
    /// Default 0.5.
    pub zupt_weight: f64,
    /// A bias known beforehand, deg/s (`locd calibrate gyro-bias`, as the paper measured its 0.4 deg/s): the gyro
    /// is trusted from the first sample and still stands refined by every still spell. Absent (the default): the
    /// start-up window estimates it.
    pub initial_bias_deg_s: Option<f64>,
    /// A gyro silent for longer than this, seconds, is no longer used for heading. Default 0.25 s (kept below
    /// `odometry.max_gap_s` so the switch to odometry loses none of the track).
    pub timeout_s: f64,
    /// A wheels sample older than this, seconds, says nothing about whether the robot stands still now. Default 0.5 s.
    pub wheels_timeout_s: f64,
}

impl Default for GyroConfig {
    fn default() -> Self {
        GyroConfig {
            enabled: true,
            bias_window_s: 5.0,
            still_settle_s: 0.3,
            zupt_window_s: 2.0,
            zupt_weight: 0.5,
            initial_bias_deg_s: None,
            timeout_s: 0.25,
            wheels_timeout_s: 0.5,
        }
    }
}

/// GPS switching in time (paper section 4.2) with hysteresis, gating and heading alignment.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GpsConfig {
    /// A fix of quality `good` with 1-sigma at or below this, metres, counts towards (re)gaining GPS. Default 2 m
    /// (the paper's receiver gives 0.8 m).
    pub good_sigma_m: f64,
    /// A fix with 1-sigma above this, metres, or of quality other than `good`, loses GPS at once. Between the two
    /// thresholds the current state is kept (hysteresis). Default 3 m.
    pub lost_sigma_m: f64,
    /// Fixes with fewer satellites than this (when the receiver reports them) are bad. Default 4.
    pub min_satellites: u8,
    /// Consecutive good fixes needed to switch back to GPS. Default 3.
    pub regain_fixes: u32,
    /// ... spanning at least this long, seconds. Default 1 s.
    pub regain_min_s: f64,
    /// No fix for this long, seconds, loses GPS (a receiver that stopped talking). Default 1.5 s.
    pub fix_timeout_s: f64,
    /// Gate on the distance between a fix and the predicted global position, in combined sigmas (fix sigma and the
    /// global position covariance). A fix outside is rejected as a multipath jump. Default 5.
    pub gate_sigmas: f64,
    /// Added to the gate, metres, for what the covariance does not model. Default 1 m.
    pub gate_margin_m: f64,
    /// After this many consecutive gated-out fixes of good quality that agree with each other (within the gate)
    /// the next one is accepted anyway (the track, not the receiver, is wrong). Default 20.
    pub reset_after_rejections: u32,
    /// Heading alignment from the GPS track (when the datum gives no bearing): the robot must cover at least this
    /// straight-line distance between two good fixes, metres. Default 10 m.
    pub align_min_distance_m: f64,
    /// ... while its dead-reckoned heading changes by no more than this, degrees. Default 10 deg.
    pub align_max_turn_deg: f64,
}

impl Default for GpsConfig {
    fn default() -> Self {
        GpsConfig {
            good_sigma_m: 2.0,
            lost_sigma_m: 3.0,
            min_satellites: 4,
            regain_fixes: 3,
            regain_min_s: 1.0,
            fix_timeout_s: 1.5,
            gate_sigmas: 5.0,
            gate_margin_m: 1.0,
            reset_after_rejections: 20,
            align_min_distance_m: 10.0,
            align_max_turn_deg: 10.0,
        }
    }
}

/// How fast the dead-reckoned pose's covariance grows (the filter's own P covers only the rates over one step; the
/// pose error is dominated by what calibration left, so it is modelled as random walks in distance and time).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseNoiseConfig {
    /// Along-track error per square root of distance, m/sqrt(m). Default 0.02 (20 cm after 100 m).
    pub distance_sigma_per_sqrt_m: f64,
    /// Heading random walk with the gyro, rad/sqrt(s). Default 0.002 (0.02 rad, 1.1 deg, after 100 s).
    pub gyro_heading_sigma_per_sqrt_s: f64,
    /// Heading random walk on odometry alone, per square root of distance, rad/sqrt(m). Default 0.02.
    pub odometry_heading_sigma_per_sqrt_m: f64,
    /// ... plus per square root of angle turned, rad/sqrt(rad): beta's residual. Default 0.05.
    pub odometry_heading_sigma_per_sqrt_rad: f64,
    /// Initial heading variance of a global frame whose bearing is unknown, rad^2. Default pi^2/3 (uniform).
    pub unaligned_heading_var: f64,
}

impl Default for PoseNoiseConfig {
    fn default() -> Self {
        PoseNoiseConfig {
            distance_sigma_per_sqrt_m: 0.02,
            gyro_heading_sigma_per_sqrt_s: 0.002,
            odometry_heading_sigma_per_sqrt_m: 0.02,
            odometry_heading_sigma_per_sqrt_rad: 0.05,
            unaligned_heading_var: std::f64::consts::PI * std::f64::consts::PI / 3.0,
        }
    }
}

/// The geodetic anchor of the local frame.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DatumConfig {
    /// WGS-84 latitude of the local origin, degrees.
    pub lat: f64,
    /// WGS-84 longitude of the local origin, degrees.
    pub lon: f64,
    /// Height of the origin above the WGS-84 ellipsoid, metres. Default 0.
    #[serde(default)]
    pub height: f64,
    /// Bearing of the local +y axis (the robot's heading at start), degrees clockwise from true north. Absent: the
    /// bearing is aligned from the GPS track.
    #[serde(default)]
    pub y_axis_bearing_deg: Option<f64>,
}

impl EstimatorConfig {
    /// Parses a TOML document: its `[estimator]` table if it has one (the daemon's config), else the whole document
    /// (a file holding only the estimator's settings).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let table: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        let cfg: EstimatorConfig = match table.get("estimator") {
            Some(v) => v
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| ConfigError::Parse(e.to_string()))?,
            None => toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value's range; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn positive(key: &'static str, v: f64) -> Result<(), ConfigError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::OutOfRange {
                    key,
                    message: format!("must be a finite number > 0, got {v}"),
                })
            }
        }
        fn non_negative(key: &'static str, v: f64) -> Result<(), ConfigError> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(ConfigError::OutOfRange {
                    key,
                    message: format!("must be a finite number >= 0, got {v}"),
                })
            }
        }
        let o = &self.odometry;
        positive("odometry.alpha_left", o.alpha_left)?;
        positive("odometry.alpha_right", o.alpha_right)?;
        positive("odometry.beta", o.beta)?;
        positive("odometry.axle_length_m", o.axle_length_m)?;
        non_negative("odometry.still_speed_mm_s", o.still_speed_mm_s)?;
        positive("odometry.max_gap_s", o.max_gap_s)?;
        let k = &self.kalman;
        for v in k.q {
            non_negative("kalman.q", v)?;
        }
        for v in k.r {
            positive("kalman.r", v)?;
        }
        for v in k.p0 {
            positive("kalman.p0", v)?;
        }
        positive("kalman.q_reference_step_s", k.q_reference_step_s)?;
        let g = &self.gyro;
        positive("gyro.bias_window_s", g.bias_window_s)?;
        non_negative("gyro.still_settle_s", g.still_settle_s)?;
        positive("gyro.zupt_window_s", g.zupt_window_s)?;
        if !(g.zupt_weight > 0.0 && g.zupt_weight <= 1.0) {
            return Err(ConfigError::OutOfRange {
                key: "gyro.zupt_weight",
                message: format!("must be in (0, 1], got {}", g.zupt_weight),
            });
        }
        if let Some(b) = g.initial_bias_deg_s {
            if !(b.is_finite() && b.abs() <= 64.0) {
                return Err(ConfigError::OutOfRange {
                    key: "gyro.initial_bias_deg_s",
                    message: format!("must be within the sensor's +-64 deg/s, got {b}"),
                });
            }
        }
        positive("gyro.timeout_s", g.timeout_s)?;
        positive("gyro.wheels_timeout_s", g.wheels_timeout_s)?;
        let s = &self.gps;
        positive("gps.good_sigma_m", s.good_sigma_m)?;
        positive("gps.lost_sigma_m", s.lost_sigma_m)?;
        if s.lost_sigma_m < s.good_sigma_m {
            return Err(ConfigError::OutOfRange {
                key: "gps.lost_sigma_m",
                message: format!(
                    "must be >= gps.good_sigma_m ({}), got {}",
                    s.good_sigma_m, s.lost_sigma_m
                ),
            });
        }
        if s.regain_fixes == 0 {
            return Err(ConfigError::OutOfRange {
                key: "gps.regain_fixes",
                message: "must be >= 1".into(),
            });
        }
        non_negative("gps.regain_min_s", s.regain_min_s)?;
        positive("gps.fix_timeout_s", s.fix_timeout_s)?;
        positive("gps.gate_sigmas", s.gate_sigmas)?;
        non_negative("gps.gate_margin_m", s.gate_margin_m)?;
        positive("gps.align_min_distance_m", s.align_min_distance_m)?;
        positive("gps.align_max_turn_deg", s.align_max_turn_deg)?;
        let n = &self.pose_noise;
        non_negative("pose_noise.distance_sigma_per_sqrt_m", n.distance_sigma_per_sqrt_m)?;
        non_negative(
            "pose_noise.gyro_heading_sigma_per_sqrt_s",
            n.gyro_heading_sigma_per_sqrt_s,
        )?;
        non_negative(
            "pose_noise.odometry_heading_sigma_per_sqrt_m",
            n.odometry_heading_sigma_per_sqrt_m,
        )?;
        non_negative(
            "pose_noise.odometry_heading_sigma_per_sqrt_rad",
            n.odometry_heading_sigma_per_sqrt_rad,
        )?;
        positive("pose_noise.unaligned_heading_var", n.unaligned_heading_var)?;
        if let Some(d) = &self.datum {
            if !(d.lat.is_finite() && d.lat.abs() <= 90.0) {
                return Err(ConfigError::OutOfRange {
                    key: "datum.lat",
                    message: format!("must be in [-90, 90], got {}", d.lat),
                });
            }
            if !(d.lon.is_finite() && d.lon.abs() <= 180.0) {
                return Err(ConfigError::OutOfRange {
                    key: "datum.lon",
                    message: format!("must be in [-180, 180], got {}", d.lon),
                });
            }
            if !d.height.is_finite() {
                return Err(ConfigError::OutOfRange {
                    key: "datum.height",
                    message: "must be finite".into(),
                });
            }
            if let Some(b) = d.y_axis_bearing_deg {
                if !b.is_finite() {
                    return Err(ConfigError::OutOfRange {
                        key: "datum.y_axis_bearing_deg",
                        message: "must be finite".into(),
                    });
                }
            }
        }
        Ok(())
    }
}

/// So the daemon's config can hold `[estimator]` as a section: range problems reported against their dotted key.
impl crate::config::Validate for EstimatorConfig {
    fn validate(&self, check: &mut crate::config::Checker) {
        match EstimatorConfig::validate(self) {
            Ok(()) => {}
            Err(ConfigError::OutOfRange { key, message }) => check.require(key, false, || message),
            Err(e) => check.require("", false, || e.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_document_gives_the_papers_filter() {
        let cfg = EstimatorConfig::from_toml_str("").unwrap();
        assert_eq!(cfg.kalman.q, [1.92, 1.92, 1e-4]);
        assert_eq!(cfg.kalman.r, [0.832, 0.832, 1e-6]);
        assert_eq!(cfg.gyro.bias_window_s, 5.0);
        assert_eq!(cfg.datum, None);
    }

    #[test]
    fn the_documented_example_file_holds_exactly_the_defaults() {
        let cfg = EstimatorConfig::from_toml_str(include_str!("../../config/estimator.toml")).unwrap();
        assert_eq!(cfg, EstimatorConfig::default());
    }

    #[test]
    fn estimator_table_of_a_daemon_config_is_used() {
        let text = "[robot]\nport = \"/dev/ttyS0\"\n[estimator.odometry]\nbeta = 1.11\n[estimator.datum]\nlat = 34.0\nlon = -118.0\n";
        let cfg = EstimatorConfig::from_toml_str(text).unwrap();
        assert_eq!(cfg.odometry.beta, 1.11);
        assert_eq!(cfg.datum.unwrap().y_axis_bearing_deg, None);
    }

    #[test]
    fn unknown_keys_and_bad_ranges_are_errors_naming_the_key() {
        let e = EstimatorConfig::from_toml_str("[odometry]\nbetta = 1.0\n").unwrap_err();
        assert!(e.to_string().contains("betta"), "{e}");
        let e = EstimatorConfig::from_toml_str("[odometry]\nbeta = -1.0\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "estimator.odometry.beta: must be a finite number > 0, got -1"
        );
        let e = EstimatorConfig::from_toml_str("[gps]\ngood_sigma_m = 5.0\nlost_sigma_m = 3.0\n").unwrap_err();
        assert!(e.to_string().starts_with("estimator.gps.lost_sigma_m"), "{e}");
        let mut check = crate::config::Checker::default();
        let bad = EstimatorConfig {
            odometry: OdometryConfig {
                axle_length_m: 0.0,
                ..Default::default()
            },
            ..Default::default()
        };
        check.nested("estimator", &bad);
        assert_eq!(check.problems()[0].0, "estimator.odometry.axle_length_m");
    }
}
