//! Estimator configuration: the `[estimator]` table of the daemon's TOML config (or a file holding only it).
//!
//! Units follow the paper where the paper gives numbers: wheel speeds in mm/s, yaw rate in rad/s inside the filter.
//! Everything else is SI with the unit in the key's name where it is not obvious. Every field has a default, so an
//! empty table is a valid configuration for a nominal Pioneer AT with the paper's filter.

use crate::validation::{parse_toml, Checker, ConfigError, Validate};
use locd_types::Datum;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The whole estimator configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// How GPS makes the global pose: `switch` (the paper's, section 4.2: anchored on every good fix, dead
    /// reckoning in between) or `fuse` (an EKF on the planar pose and the gyro bias, the fixes gated measurements;
    /// `fusion::fused_global`). Default `switch`.
    pub mode: EstimatorMode,
    pub odometry: OdometryConfig,
    pub kalman: KalmanConfig,
    pub gyro: GyroBiasConfig,
    pub gps: GpsSwitchConfig,
    pub pose_noise: PoseNoiseConfig,
    /// The effective axle learned from the gyro while turning, used by the odometry fallback when the gyro is lost
    /// (`fusion::effective_axle`).
    pub axle: EffectiveAxleConfig,
    /// Geodetic origin and orientation of the local frame. Absent: taken from the first good fix, with the
    /// orientation aligned from the GPS track.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub datum: Option<Datum>,
}

/// How GPS makes the global pose (`estimator.mode`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorMode {
    /// The paper's GPS switched in time; the filter is exactly the paper's.
    #[default]
    Switch,
    /// GPS positions fused in an EKF with the gyro bias in its state; the local pose is the same as in `switch`.
    Fuse,
}

/// Calibrated odometry, paper section 2.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
/// The paper's step is one SIP period, 0.1 s. We step the filter on every gyro sample, so Q's wheel-speed entries
/// are scaled by dt / `q_reference_step_s` (the speeds persist between steps and their change is a random walk,
/// whose variance grows with time, not with steps). Q's yaw-rate entry is not scaled: Phi predicts the yaw rate
/// afresh at every step from the wheels (equation 6), and its entry is the variance of that prediction's error at
/// any instant, which does not depend on how often the filter steps (see `PaperModel::step`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KalmanConfig {
    /// Diagonal of Q: [(mm/s)^2 per reference step, (mm/s)^2 per reference step, (rad/s)^2 per step]. Default the
    /// paper's [1.92, 1.92, 1e-4].
    pub q: [f64; 3],
    /// Diagonal of R: [(mm/s)^2, (mm/s)^2, (rad/s)^2]. Default the paper's [0.832, 0.832, 1e-6].
    pub r: [f64; 3],
    /// The step Q's wheel-speed entries are given for, seconds. Default 0.1 s (the paper's SIP period).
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GyroBiasConfig {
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
    /// 1-sigma of a configured `initial_bias_deg_s`, deg/s. Default 0.02.
    pub initial_bias_sigma_deg_s: f64,
    /// Use the gyro from its first sample, before any rest has measured the bias: the bias starts at 0 with
    /// `unknown_bias_sigma_deg_s` and is learned on straight stretches and at rests. Default true; false waits for
    /// the start-up window (heading from the wheels until then).
    pub trust_before_rest: bool,
    /// 1-sigma of the bias before anything observed it, deg/s. Default 1.0 (the QRS14's zero-rate output is
    /// specified to within a few deg/s; the paper measured 0.4).
    pub unknown_bias_sigma_deg_s: f64,
    /// How fast the bias wanders, deg/s per square root of second (its variance grows by the square of this per
    /// second). Default 0.001.
    pub bias_walk_deg_s_per_sqrt_s: f64,
    /// A straight stretch observes the bias: the gyro minus the wheels' yaw rate, averaged over this long, seconds.
    /// Default 10 s (the wheels' slip stays correlated for seconds; shorter means are not independent).
    pub straight_window_s: f64,
    /// 1-sigma of the wheels' yaw rate averaged over `straight_window_s` on a straight, deg/s: how far skid-steer
    /// slip leaves it from the truth. Default 1.2 (measured in the emulated world over seeds 1-3 of corridors:
    /// 1.4-1.7 deg/s per SIP, 0.8-1.3 over 20 s; docs/estimator.md).
    pub straight_yaw_sigma_deg_s: f64,
    /// A sample is on a straight while both the wheels' yaw rate and the bias-corrected gyro stay within this,
    /// deg/s, and the wheels move. Default 3.
    pub straight_max_rate_deg_s: f64,
    /// When a rest measures the bias, integrate the stretch driven since the previous rest again with it
    /// (`fusion::rest_correction`): the global pose moves once, while the robot stands, to where the measured bias
    /// says it drove (unless GPS has anchored or turned it since the stretch began: then the GPS track corrects it).
    /// Default true.
    pub rest_correction: bool,
    /// ... and move the local pose too. Default false: the local pose is ROS's `odom`, which must stay continuous
    /// (REP 105: no discrete jumps, so a controller following it never sees the robot leap metres while it
    /// stands); the global pose (ROS's `map`) is the one allowed to jump. Set it where nothing consumes the local
    /// pose as `odom` and there is no global frame (no datum, no GPS) to carry the correction.
    pub rest_correction_local: bool,
    /// The longest stretch kept for that, seconds; older steps stay as they were integrated. Default 900.
    pub rest_correction_max_s: f64,
    /// A gyro silent for longer than this, seconds, is no longer used for heading. Default 0.25 s (kept below
    /// `odometry.max_gap_s` so the switch to odometry loses none of the track).
    pub timeout_s: f64,
    /// A wheels sample older than this, seconds, says nothing about whether the robot stands still now. Default 0.5 s.
    pub wheels_timeout_s: f64,
}

impl Default for GyroBiasConfig {
    fn default() -> Self {
        GyroBiasConfig {
            enabled: true,
            bias_window_s: 5.0,
            still_settle_s: 0.3,
            zupt_window_s: 2.0,
            zupt_weight: 0.5,
            initial_bias_deg_s: None,
            initial_bias_sigma_deg_s: 0.02,
            trust_before_rest: true,
            unknown_bias_sigma_deg_s: 1.0,
            bias_walk_deg_s_per_sqrt_s: 0.001,
            straight_window_s: 10.0,
            straight_yaw_sigma_deg_s: 1.2,
            straight_max_rate_deg_s: 3.0,
            rest_correction: true,
            rest_correction_local: false,
            rest_correction_max_s: 900.0,
            timeout_s: 0.25,
            wheels_timeout_s: 0.5,
        }
    }
}

/// The effective axle learned online (`[estimator.axle]`): the gyro's turn against the wheels' speed difference
/// over each turning spell observes alpha beta l; the odometry fallback uses it when the gyro is lost. The paper's
/// filter keeps the configured `odometry.beta`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EffectiveAxleConfig {
    /// Learn it at all. Default true.
    pub learn: bool,
    /// The odometry fallback (gyro lost or silent) takes its yaw rate from the learned axle instead of
    /// `odometry.beta` once `min_turns` spells observed it. Default true.
    pub use_in_fallback: bool,
    /// A gyro sample belongs to a turning spell while its bias-corrected rate is at least this, deg/s, the wheels
    /// move and a SIP is fresh. Default 10 (well above the wheels' slip on straights, 1.5 deg/s in the emulated
    /// world, and the bias's uncertainty).
    pub min_turn_rate_deg_s: f64,
    /// A spell observes the axle only if the gyro turned at least this much over it, degrees. Default 20.
    pub min_spell_turn_deg: f64,
    /// A longer turn (spinning in place) is cut into spells of at most this long, seconds. Default 10.
    pub max_spell_s: f64,
    /// Relative 1-sigma of one spell's ratio from the turn's slip. Default 0.05 (the emulated world's turn slip,
    /// 5 %; the paper's robot scattered about as much between its calibration turns).
    pub turn_slip_sigma: f64,
    /// Relative 1-sigma of each side's own slip, correlated over longer than a turn: it errs the speed difference by
    /// this times each side's speed, which on an arc (both sides rolling forward) is most of the error. Default
    /// 0.035 (the emulated world's per-side slip).
    pub side_slip_sigma: f64,
    /// Relative 1-sigma of the configured beta before any turn observed it. Default 0.2.
    pub prior_sigma: f64,
    /// A spell farther than this many combined sigmas from the estimate slipped unlike the usual (a spinning side, a
    /// push) and is refused, counted. Default 4.
    pub gate_sigmas: f64,
    /// Spells needed before the fallback uses the learned axle. Default 3.
    pub min_turns: u32,
}

impl Default for EffectiveAxleConfig {
    fn default() -> Self {
        EffectiveAxleConfig {
            learn: true,
            use_in_fallback: true,
            min_turn_rate_deg_s: 10.0,
            min_spell_turn_deg: 20.0,
            max_spell_s: 10.0,
            turn_slip_sigma: 0.05,
            side_slip_sigma: 0.035,
            prior_sigma: 0.2,
            gate_sigmas: 4.0,
            min_turns: 3,
        }
    }
}

/// GPS switching in time (paper section 4.2) with hysteresis, gating and heading alignment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GpsSwitchConfig {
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
    /// No fix for this long, seconds, loses GPS (a receiver that stopped talking). Default 1.5 s. In `mode =
    /// "fuse"` such a silence also ends a run of fixes outside the gate, as a degraded fix does.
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
    /// ... while its dead-reckoned heading changes by no more than this, degrees. Default 10 deg. (Once aligned,
    /// every stretch of `align_min_distance_m` between good fixes refines the alignment, turns and all.)
    pub align_max_turn_deg: f64,
    /// A stretch's observation of the alignment farther from the estimate than this many combined sigmas is not
    /// used (a fix off by multipath, but inside the position gate). Default 3.
    pub heading_gate_sigmas: f64,
    /// 1-sigma of a configured `datum.y_axis_bearing_deg`, degrees: how well the robot's heading at start was set
    /// against it. The GPS track refines it like any other. Default 2 (a start heading set by eye along a
    /// landmark).
    pub bearing_sigma_deg: f64,
    /// `mode = "fuse"`: a fix whose Mahalanobis distance from the fused filter's prediction (the innovation
    /// against its covariance, fix and state together) exceeds this is rejected. Default 5.
    pub fuse_gate_sigmas: f64,
    /// `mode = "fuse"`: once rejected fixes that agree with each other (the filter, not the receiver, is off) have
    /// gone on this long, seconds, each further one inflates the fixes' variance by `fuse_inflation` (so a filter
    /// that drifted takes the fixes back in, with less weight); a fix inside the plain gate ends it. Default 3.
    pub fuse_inflate_after_s: f64,
    /// ... by this factor per rejection, > 1. Default 2.
    pub fuse_inflation: f64,
    /// ... up to this factor in all. Default 16 (the fix's sigma times 4).
    pub fuse_max_inflation: f64,
    /// `mode = "fuse"`: the re-anchoring after `reset_after_rejections` agreeing fixes also needs them to span at
    /// least this long, seconds (multipath repeats one reflection over the fixes of a second or so). Default 10.
    pub fuse_reset_min_s: f64,
    /// `mode = "fuse"`: correlation time of the receiver's position error, seconds: the fixes' error is modelled
    /// as wandering with this time constant (its size the reported sigma) plus `fuse_white_sigma_m`. Default 30
    /// (single-frequency and SBAS receivers' errors, from satellite geometry, the ionosphere and multipath, stay
    /// correlated over tens of seconds to minutes; the shorter end lets the filter trust the fixes more).
    pub fuse_error_correlation_s: f64,
    /// `mode = "fuse"`: the white part of a fix's error per axis, metres (epoch-to-epoch noise). Default 0.1.
    pub fuse_white_sigma_m: f64,
    /// `mode = "fuse"`: the gyro's angle random walk, rad/sqrt(s): the heading noise of the raw gyro rate less the
    /// fused bias, which is what the fused filter integrates (the local pose integrates the paper's filter's yaw
    /// rate, which mixes in the wheels' and their slip, `pose_noise.gyro_heading_sigma_per_sqrt_s`). The white
    /// noise of one sample at rest (`locd calibrate gyro-bias`'s spread, deg/s) times the square root of the sample
    /// period, in radians. Default 0.002 (as the local pose's, for a gyro not measured).
    pub fuse_gyro_heading_sigma_per_sqrt_s: f64,
    /// `mode = "fuse"`: the gyro's scale-factor uncertainty as heading noise per square root of the angle turned,
    /// rad/sqrt(rad) (a scale error s puts s times every turn on the heading; the GPS track between turns takes it
    /// out again). Default 0.005 (a rate gyro's scale factor is good to 0.1-1 %).
    pub fuse_gyro_scale_sigma_per_sqrt_rad: f64,
}

impl Default for GpsSwitchConfig {
    fn default() -> Self {
        GpsSwitchConfig {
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
            heading_gate_sigmas: 3.0,
            bearing_sigma_deg: 2.0,
            fuse_gate_sigmas: 5.0,
            fuse_inflate_after_s: 3.0,
            fuse_reset_min_s: 10.0,
            fuse_inflation: 2.0,
            fuse_max_inflation: 16.0,
            fuse_error_correlation_s: 30.0,
            fuse_white_sigma_m: 0.1,
            fuse_gyro_heading_sigma_per_sqrt_s: 0.002,
            fuse_gyro_scale_sigma_per_sqrt_rad: 0.005,
        }
    }
}

/// How fast the dead-reckoned pose's covariance grows (the filter's own P covers only the rates over one step; the
/// pose error is dominated by what calibration left, so it is modelled as random walks in distance and time).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
    /// 1-sigma of the slip both wheel pairs share (the ground's distance over the calibrated wheels', less one), a
    /// fraction, correlated over `slip_correlation_s`: its along-track error grows with a stretch's length, not its
    /// root, until the slip decorrelates, on top of `distance_sigma_per_sqrt_m`. Default 0 (not modelled).
    pub slip_sigma: f64,
    /// ... its correlation time, seconds. Default 10.
    pub slip_correlation_s: f64,
}

impl Default for PoseNoiseConfig {
    fn default() -> Self {
        PoseNoiseConfig {
            distance_sigma_per_sqrt_m: 0.02,
            gyro_heading_sigma_per_sqrt_s: 0.002,
            odometry_heading_sigma_per_sqrt_m: 0.02,
            odometry_heading_sigma_per_sqrt_rad: 0.05,
            unaligned_heading_var: std::f64::consts::PI * std::f64::consts::PI / 3.0,
            slip_sigma: 0.0,
            slip_correlation_s: 10.0,
        }
    }
}

/// A TOML document holding the estimator's settings: a daemon config, whose `[estimator]` table they are (its other
/// sections are the daemon's business and not looked at), or a file holding only them.
#[derive(Deserialize)]
struct DaemonConfigDocument {
    #[serde(default)]
    estimator: EstimatorConfig,
}

impl Validate for DaemonConfigDocument {
    fn validate(&self, check: &mut Checker) {
        check.nested("estimator", &self.estimator);
    }
}

impl EstimatorConfig {
    /// Parses a TOML document: its `[estimator]` table if it has one (the daemon's config), else the whole document
    /// (a file holding only the estimator's settings). Errors name `file`, the line and the key as written.
    pub fn parse(text: &str, file: &Path) -> Result<Self, ConfigError> {
        let daemon_config = toml::from_str::<toml::Table>(text).is_ok_and(|t| t.contains_key("estimator"));
        if daemon_config {
            parse_toml::<DaemonConfigDocument>(text, file).map(|d| d.estimator)
        } else {
            parse_toml(text, file)
        }
    }

    /// Reads `path` and [`EstimatorConfig::parse`]s it.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::unreadable(path, &e))?;
        EstimatorConfig::parse(&text, path)
    }
}

/// `value` must be finite and above zero.
fn positive(check: &mut Checker, key: &str, value: f64) {
    check.require(key, value.is_finite() && value > 0.0, || {
        format!("must be a finite number > 0, got {value}")
    });
}

/// `value` must be finite and not below zero.
fn non_negative(check: &mut Checker, key: &str, value: f64) {
    check.require(key, value.is_finite() && value >= 0.0, || {
        format!("must be a finite number >= 0, got {value}")
    });
}

impl Validate for EstimatorConfig {
    fn validate(&self, check: &mut Checker) {
        check.nested("odometry", &self.odometry);
        check.nested("kalman", &self.kalman);
        check.nested("gyro", &self.gyro);
        check.nested("gps", &self.gps);
        check.nested("pose_noise", &self.pose_noise);
        check.nested("axle", &self.axle);
        if let Some(datum) = &self.datum {
            check.section("datum", |check| validate_datum(datum, check));
        }
    }
}

impl Validate for OdometryConfig {
    fn validate(&self, check: &mut Checker) {
        positive(check, "alpha_left", self.alpha_left);
        positive(check, "alpha_right", self.alpha_right);
        positive(check, "beta", self.beta);
        positive(check, "axle_length_m", self.axle_length_m);
        non_negative(check, "still_speed_mm_s", self.still_speed_mm_s);
        positive(check, "max_gap_s", self.max_gap_s);
    }
}

impl Validate for KalmanConfig {
    fn validate(&self, check: &mut Checker) {
        for v in self.q {
            non_negative(check, "q", v);
        }
        for v in self.r {
            positive(check, "r", v);
        }
        for v in self.p0 {
            positive(check, "p0", v);
        }
        positive(check, "q_reference_step_s", self.q_reference_step_s);
    }
}

impl Validate for GyroBiasConfig {
    fn validate(&self, check: &mut Checker) {
        positive(check, "bias_window_s", self.bias_window_s);
        non_negative(check, "still_settle_s", self.still_settle_s);
        positive(check, "zupt_window_s", self.zupt_window_s);
        check.require("zupt_weight", self.zupt_weight > 0.0 && self.zupt_weight <= 1.0, || {
            format!("must be in (0, 1], got {}", self.zupt_weight)
        });
        if let Some(b) = self.initial_bias_deg_s {
            check.require("initial_bias_deg_s", b.is_finite() && b.abs() <= 64.0, || {
                format!("must be within the sensor's +-64 deg/s, got {b}")
            });
        }
        positive(check, "initial_bias_sigma_deg_s", self.initial_bias_sigma_deg_s);
        positive(check, "unknown_bias_sigma_deg_s", self.unknown_bias_sigma_deg_s);
        non_negative(check, "bias_walk_deg_s_per_sqrt_s", self.bias_walk_deg_s_per_sqrt_s);
        positive(check, "straight_window_s", self.straight_window_s);
        positive(check, "straight_yaw_sigma_deg_s", self.straight_yaw_sigma_deg_s);
        positive(check, "straight_max_rate_deg_s", self.straight_max_rate_deg_s);
        check.range("rest_correction_max_s", self.rest_correction_max_s, 0.0, 3600.0, "s");
        positive(check, "timeout_s", self.timeout_s);
        positive(check, "wheels_timeout_s", self.wheels_timeout_s);
    }
}

impl Validate for GpsSwitchConfig {
    fn validate(&self, check: &mut Checker) {
        positive(check, "good_sigma_m", self.good_sigma_m);
        positive(check, "lost_sigma_m", self.lost_sigma_m);
        check.require("lost_sigma_m", self.lost_sigma_m >= self.good_sigma_m, || {
            format!(
                "must be >= gps.good_sigma_m ({}), got {}",
                self.good_sigma_m, self.lost_sigma_m
            )
        });
        check.require("regain_fixes", self.regain_fixes >= 1, || "must be >= 1".into());
        non_negative(check, "regain_min_s", self.regain_min_s);
        positive(check, "fix_timeout_s", self.fix_timeout_s);
        positive(check, "gate_sigmas", self.gate_sigmas);
        non_negative(check, "gate_margin_m", self.gate_margin_m);
        positive(check, "align_min_distance_m", self.align_min_distance_m);
        positive(check, "align_max_turn_deg", self.align_max_turn_deg);
        positive(check, "heading_gate_sigmas", self.heading_gate_sigmas);
        non_negative(check, "bearing_sigma_deg", self.bearing_sigma_deg);
        positive(check, "fuse_gate_sigmas", self.fuse_gate_sigmas);
        check.require(
            "fuse_inflation",
            self.fuse_inflation.is_finite() && self.fuse_inflation > 1.0,
            || format!("must be a finite number > 1, got {}", self.fuse_inflation),
        );
        check.require(
            "fuse_max_inflation",
            self.fuse_max_inflation.is_finite() && self.fuse_max_inflation >= 1.0,
            || format!("must be a finite number >= 1, got {}", self.fuse_max_inflation),
        );
        positive(check, "fuse_error_correlation_s", self.fuse_error_correlation_s);
        non_negative(check, "fuse_inflate_after_s", self.fuse_inflate_after_s);
        non_negative(check, "fuse_reset_min_s", self.fuse_reset_min_s);
        positive(check, "fuse_white_sigma_m", self.fuse_white_sigma_m);
        non_negative(
            check,
            "fuse_gyro_heading_sigma_per_sqrt_s",
            self.fuse_gyro_heading_sigma_per_sqrt_s,
        );
        non_negative(
            check,
            "fuse_gyro_scale_sigma_per_sqrt_rad",
            self.fuse_gyro_scale_sigma_per_sqrt_rad,
        );
    }
}

impl Validate for EffectiveAxleConfig {
    fn validate(&self, check: &mut Checker) {
        positive(check, "min_turn_rate_deg_s", self.min_turn_rate_deg_s);
        positive(check, "min_spell_turn_deg", self.min_spell_turn_deg);
        positive(check, "max_spell_s", self.max_spell_s);
        positive(check, "turn_slip_sigma", self.turn_slip_sigma);
        positive(check, "side_slip_sigma", self.side_slip_sigma);
        positive(check, "prior_sigma", self.prior_sigma);
        positive(check, "gate_sigmas", self.gate_sigmas);
    }
}

impl Validate for PoseNoiseConfig {
    fn validate(&self, check: &mut Checker) {
        non_negative(check, "distance_sigma_per_sqrt_m", self.distance_sigma_per_sqrt_m);
        non_negative(check, "slip_sigma", self.slip_sigma);
        positive(check, "slip_correlation_s", self.slip_correlation_s);
        non_negative(
            check,
            "gyro_heading_sigma_per_sqrt_s",
            self.gyro_heading_sigma_per_sqrt_s,
        );
        non_negative(
            check,
            "odometry_heading_sigma_per_sqrt_m",
            self.odometry_heading_sigma_per_sqrt_m,
        );
        non_negative(
            check,
            "odometry_heading_sigma_per_sqrt_rad",
            self.odometry_heading_sigma_per_sqrt_rad,
        );
        positive(check, "unaligned_heading_var", self.unaligned_heading_var);
    }
}

/// The datum's ranges (`[estimator.datum]`; the type is shared with the emulated world, which checks its own).
fn validate_datum(d: &Datum, check: &mut Checker) {
    check.require("lat", d.lat.is_finite() && d.lat.abs() <= 90.0, || {
        format!("must be in [-90, 90], got {}", d.lat)
    });
    check.require("lon", d.lon.is_finite() && d.lon.abs() <= 180.0, || {
        format!("must be in [-180, 180], got {}", d.lon)
    });
    check.require("height", d.height.is_finite(), || "must be finite".into());
    if let Some(b) = d.y_axis_bearing_deg {
        check.require("y_axis_bearing_deg", b.is_finite(), || "must be finite".into());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<EstimatorConfig, ConfigError> {
        EstimatorConfig::parse(text, Path::new("test.toml"))
    }

    #[test]
    fn empty_document_gives_the_papers_filter() {
        let cfg = parse("").unwrap();
        assert_eq!(cfg.kalman.q, [1.92, 1.92, 1e-4]);
        assert_eq!(cfg.kalman.r, [0.832, 0.832, 1e-6]);
        assert_eq!(cfg.gyro.bias_window_s, 5.0);
        assert_eq!(cfg.datum, None);
    }

    #[test]
    fn the_documented_example_file_holds_exactly_the_defaults() {
        let cfg = parse(include_str!("../../config/estimator.toml")).unwrap();
        assert_eq!(cfg, EstimatorConfig::default());
    }

    #[test]
    fn estimator_table_of_a_daemon_config_is_used() {
        let text = "[robot]\nport = \"/dev/ttyS0\"\n[estimator.odometry]\nbeta = 1.11\n[estimator.datum]\nlat = 34.0\nlon = -118.0\n";
        let cfg = parse(text).unwrap();
        assert_eq!(cfg.odometry.beta, 1.11);
        assert_eq!(cfg.datum.unwrap().y_axis_bearing_deg, None);
    }

    #[test]
    fn unknown_keys_and_bad_ranges_are_errors_naming_file_line_and_key() {
        let e = parse("[odometry]\nbetta = 1.0\n").unwrap_err();
        assert_eq!((e.line, e.key.as_deref()), (Some(2), Some("odometry.betta")), "{e}");
        let e = parse("[odometry]\nbeta = -1.0\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "test.toml:2:1: odometry.beta: must be a finite number > 0, got -1"
        );
        let e = parse("[robot]\n[estimator.odometry]\n\nbeta = -1.0\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "test.toml:4:1: estimator.odometry.beta: must be a finite number > 0, got -1"
        );
        let e = parse("[gps]\ngood_sigma_m = 5.0\nlost_sigma_m = 3.0\n").unwrap_err();
        assert!(
            e.to_string().starts_with("test.toml:3:1: gps.lost_sigma_m: must be >="),
            "{e}"
        );
        let e = parse("[estimator.datum]\nlat = 91.0\nlon = 0.0\n").unwrap_err();
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(2), Some("estimator.datum.lat")),
            "{e}"
        );
        let mut check = Checker::default();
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

    #[test]
    fn every_problem_is_reported_not_only_the_first() {
        let mut check = Checker::default();
        let bad = EstimatorConfig {
            gyro: GyroBiasConfig {
                zupt_weight: 0.0,
                initial_bias_deg_s: Some(70.0),
                ..Default::default()
            },
            ..Default::default()
        };
        bad.validate(&mut check);
        let keys: Vec<_> = check.problems().iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(keys, ["gyro.zupt_weight", "gyro.initial_bias_deg_s"]);
    }

    #[test]
    fn serializes_to_toml_that_parses_back_to_the_same_config() {
        let cfg = EstimatorConfig {
            datum: Some(Datum {
                y_axis_bearing_deg: Some(12.5),
                ..Datum::default()
            }),
            ..Default::default()
        };
        assert_eq!(parse(&toml::to_string(&cfg).unwrap()).unwrap(), cfg);
    }
}
