//! The `[navigation]` table: limits of the commanded motion, controller gains, obstacle avoidance distances and the
//! safety limits under which the robot may move. Every field has a default suited to a Pioneer AT at the paper's
//! walking pace (about 4 cm per 0.1 s step), so an empty table is a valid configuration.

use crate::validation::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// The whole navigation configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NavigationConfig {
    /// Top forward speed commanded, m/s. Default 0.4 (the paper's 4 cm per 0.1 s).
    pub max_speed_mps: f64,
    /// Largest increase of the forward speed, m/s^2. Default 0.3.
    pub max_accel_mps2: f64,
    /// Largest decrease of the forward speed, m/s^2, also when stopping for an obstacle or an abort. Default 0.8.
    pub max_decel_mps2: f64,
    /// Top turn rate commanded, rad/s. Default 0.8.
    pub max_turn_rate_rad_s: f64,
    /// Largest change of the turn rate, rad/s^2. Default 2.0.
    pub max_turn_accel_rad_s2: f64,
    /// Forward speed per metre of distance to the waypoint (the P gain on distance), 1/s. Default 0.5.
    pub distance_gain_per_s: f64,
    /// Turn rate per radian of heading error (the P gain on heading), 1/s. Default 1.5.
    pub heading_gain_per_s: f64,
    /// A heading error beyond this turns the robot in place, rad; below it the forward speed falls with the cosine
    /// of the error. Default 1.0.
    pub turn_in_place_rad: f64,
    /// Arrival tolerance of a waypoint given without one (GOTO), metres. Default 1.0.
    pub default_tolerance_m: f64,
    /// After GPS comes back from an outage, a waypoint reached on the GPS controller sooner than this is held:
    /// the robot stands on it (and steers back onto it should the pose move off) until GPS has been good this
    /// long, seconds. A receiver's error is correlated over tens of seconds and is largest after the degraded
    /// stretch around a shadow, while it still reports its nominal sigma, so the pose's uncertainty does not tell
    /// the first fixes from settled ones. Default 60: two of the receiver's 30 s correlation times. 0 arrives at
    /// once.
    pub gps_settle_s: f64,
    /// `[navigation.avoidance]`
    pub avoidance: AvoidanceConfig,
    /// `[navigation.safety]`
    pub safety: SafetyConfig,
}

impl Default for NavigationConfig {
    fn default() -> Self {
        NavigationConfig {
            max_speed_mps: 0.4,
            max_accel_mps2: 0.3,
            max_decel_mps2: 0.8,
            max_turn_rate_rad_s: 0.8,
            max_turn_accel_rad_s2: 2.0,
            distance_gain_per_s: 0.5,
            heading_gain_per_s: 1.5,
            turn_in_place_rad: 1.0,
            default_tolerance_m: 1.0,
            gps_settle_s: 60.0,
            avoidance: AvoidanceConfig::default(),
            safety: SafetyConfig::default(),
        }
    }
}

/// `[navigation.avoidance]`: the sonar layer under the controllers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AvoidanceConfig {
    /// Something in the corridor ahead closer than this slows the robot, metres from the front of the sonar ring.
    /// Default 1.2.
    pub slow_distance_m: f64,
    /// Something in the corridor ahead closer than this stops the robot and starts the bypass, metres. Default 0.6:
    /// the ring's front is 7 cm behind a P2-AT's bumper, a disc fires about every half second, and what remains
    /// keeps 0.3 m between the body and an obstacle.
    pub stop_distance_m: f64,
    /// Forward speed at the stop distance; it rises linearly to the top speed at the slow distance, m/s. Default 0.15.
    pub slow_speed_mps: f64,
    /// Half the width of the corridor searched ahead: half the robot's width and a margin, metres. Default 0.4
    /// (a P2-AT is 0.505 m wide).
    pub corridor_half_width_m: f64,
    /// Forward speed while following an obstacle's edge, m/s. Default 0.2.
    pub bypass_speed_mps: f64,
    /// Distance kept between the robot's centre line and the obstacle's edge while following it, metres. Default 0.7
    /// (a P2-AT's side is 0.25 m from its centre line).
    pub follow_distance_m: f64,
    /// The bearing to the waypoint counts as clear when nothing lies in the corridor along it this far (or to the
    /// waypoint, if nearer), metres. Default 2.0.
    pub clear_distance_m: f64,
    /// Echoes at or beyond this range are no echo, metres. Default 4.3 (ARIA's SonarMaxRange for a P2-AT).
    pub sonar_max_range_m: f64,
    /// A disc's echo is forgotten this long after it was heard, unless an echo from farther out through the same
    /// beam clears it sooner, seconds. Silence does not clear it: sound off a flat face comes back only near the
    /// face's normal, so a car's side heard from 1.3 m goes silent as the robot comes nearer, and the robot must
    /// still stop for it. Default 3.0; it must cover a whole ring cycle (0.64 s) at least. An echo that may lie in
    /// the corridor ahead is kept longer, until the robot could have come from there to the stop distance at the
    /// slow speed (at most (slow_distance_m - stop_distance_m) / slow_speed_mps more).
    pub sonar_memory_s: f64,
    /// An echo whose range shrinks faster than the robot's own motion explains by more than this is something moving
    /// toward the robot, m/s. Default 0.6: over a P2-AT's ring cycle of 0.64 s that is 0.38 m, about eight times the
    /// noise of the difference of two ranges at 2 m and above what a cone sliding along an oblique wall shows (up to
    /// 0.55 m/s in the closed-loop tests); a walker crossing at 1.2 m/s closes faster than that from 30 degrees off
    /// the bow outward.
    pub approach_speed_mps: f64,
    /// The robot stands still while such an echo lies within this distance of the ring's front, ahead of it, metres.
    /// Default 4.0, nearly the sonar's range: a walker crossing at 1.2 m/s toward a point of the path the robot would
    /// reach at the same time is first seen about 4 m away, 45 degrees aside, two and a half seconds before; standing
    /// still at once (a stop takes 0.27 m from the top speed at the firmware's braking) lets them pass ahead.
    pub yield_distance_m: f64,
    /// How long an approaching echo is followed after it was seen (where it walks on at the speed it moved, until it
    /// has crossed the path), seconds. Default 3.0: a walker crossing the beams is seen now and then, and crosses
    /// the robot's corridor in about a second.
    pub yield_hold_s: f64,
    /// The deceleration the robot brakes at, m/s^2, with which the layer predicts where a stop for a walker ends.
    /// Default 0.3: a Pioneer's firmware slows at its TransDecel (300 mm/s^2 in a P2-AT's FLASH; locd sends no
    /// SETA) however fast the commanded speed falls, so a stop from 0.4 m/s takes 0.27 m and 1.3 s, not the 0.1 m
    /// that `max_decel_mps2` allows. The prediction takes the smaller of the two.
    pub braking_mps2: f64,
    /// While yielding, the robot backs out of a walker's way at this speed when standing would leave the walker
    /// within 0.3 m of its body and backing keeps them further away, with the corridor behind clear, m/s. Default
    /// 0.15 (the slow speed): a walker on a collision course first heard 2 to 3.5 m away crosses within a body's
    /// length of a robot that stops then, wherever it stops. 0: never back.
    pub back_off_speed_mps: f64,
}

impl Default for AvoidanceConfig {
    fn default() -> Self {
        AvoidanceConfig {
            slow_distance_m: 1.2,
            stop_distance_m: 0.6,
            slow_speed_mps: 0.15,
            corridor_half_width_m: 0.4,
            bypass_speed_mps: 0.2,
            follow_distance_m: 0.7,
            clear_distance_m: 2.0,
            sonar_max_range_m: 4.3,
            sonar_memory_s: 3.0,
            approach_speed_mps: 0.6,
            yield_distance_m: 4.0,
            yield_hold_s: 3.0,
            braking_mps2: 0.3,
            back_off_speed_mps: 0.3,
        }
    }
}

/// `[navigation.safety]`: when the robot must not move.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// A pose older than this stops the robot and aborts the route, seconds. Default 0.5.
    pub max_pose_age_s: f64,
    /// A 1-sigma position uncertainty (the semi-major axis of the pose covariance's position ellipse) above this
    /// stops the robot and aborts the route, metres. Default 3.0.
    pub max_position_sigma_m: f64,
    /// A 1-sigma heading uncertainty above this stops the robot and aborts the route, degrees. Default 30: a global
    /// frame whose bearing is neither configured nor yet aligned from the GPS track is far above it, and steering in
    /// it would drive the wrong way.
    pub max_heading_sigma_deg: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            max_pose_age_s: 0.5,
            max_position_sigma_m: 3.0,
            max_heading_sigma_deg: 30.0,
        }
    }
}

impl Validate for NavigationConfig {
    fn validate(&self, check: &mut Checker) {
        check.range("max_speed_mps", self.max_speed_mps, 0.01, 2.0, "m/s");
        check.range("max_accel_mps2", self.max_accel_mps2, 0.01, 5.0, "m/s^2");
        check.range("max_decel_mps2", self.max_decel_mps2, 0.01, 5.0, "m/s^2");
        check.range("max_turn_rate_rad_s", self.max_turn_rate_rad_s, 0.01, 6.0, "rad/s");
        check.range(
            "max_turn_accel_rad_s2",
            self.max_turn_accel_rad_s2,
            0.01,
            20.0,
            "rad/s^2",
        );
        check.range("distance_gain_per_s", self.distance_gain_per_s, 0.01, 10.0, "1/s");
        check.range("heading_gain_per_s", self.heading_gain_per_s, 0.01, 20.0, "1/s");
        check.range(
            "turn_in_place_rad",
            self.turn_in_place_rad,
            0.05,
            std::f64::consts::PI,
            "rad",
        );
        check.range("default_tolerance_m", self.default_tolerance_m, 0.05, 100.0, "m");
        check.range("gps_settle_s", self.gps_settle_s, 0.0, 600.0, "s");
        check.nested("avoidance", &self.avoidance);
        check.nested("safety", &self.safety);
        let a = &self.avoidance;
        check.require(
            "avoidance.slow_speed_mps",
            a.slow_speed_mps <= self.max_speed_mps,
            || {
                format!(
                    "{} m/s is above max_speed_mps ({} m/s)",
                    a.slow_speed_mps, self.max_speed_mps
                )
            },
        );
        check.require(
            "avoidance.bypass_speed_mps",
            a.bypass_speed_mps <= self.max_speed_mps,
            || {
                format!(
                    "{} m/s is above max_speed_mps ({} m/s)",
                    a.bypass_speed_mps, self.max_speed_mps
                )
            },
        );
    }
}

impl Validate for AvoidanceConfig {
    fn validate(&self, check: &mut Checker) {
        check.range("stop_distance_m", self.stop_distance_m, 0.05, 5.0, "m");
        check.range("slow_distance_m", self.slow_distance_m, 0.05, 5.0, "m");
        check.require("stop_distance_m", self.stop_distance_m < self.slow_distance_m, || {
            format!(
                "{} m must be less than slow_distance_m ({} m)",
                self.stop_distance_m, self.slow_distance_m
            )
        });
        check.range("slow_speed_mps", self.slow_speed_mps, 0.01, 2.0, "m/s");
        check.range("corridor_half_width_m", self.corridor_half_width_m, 0.05, 3.0, "m");
        check.range("bypass_speed_mps", self.bypass_speed_mps, 0.01, 2.0, "m/s");
        check.range("follow_distance_m", self.follow_distance_m, 0.05, 5.0, "m");
        check.range("clear_distance_m", self.clear_distance_m, 0.1, 10.0, "m");
        check.range("sonar_max_range_m", self.sonar_max_range_m, 0.5, 10.0, "m");
        check.require(
            "sonar_max_range_m",
            self.sonar_max_range_m > self.slow_distance_m,
            || {
                format!(
                    "{} m must be greater than slow_distance_m ({} m)",
                    self.sonar_max_range_m, self.slow_distance_m
                )
            },
        );
        check.range("sonar_memory_s", self.sonar_memory_s, 0.05, 10.0, "s");
        check.range("approach_speed_mps", self.approach_speed_mps, 0.05, 5.0, "m/s");
        check.range("yield_distance_m", self.yield_distance_m, 0.0, 10.0, "m");
        check.range("yield_hold_s", self.yield_hold_s, 0.0, 10.0, "s");
        check.range("braking_mps2", self.braking_mps2, 0.01, 5.0, "m/s^2");
        check.range("back_off_speed_mps", self.back_off_speed_mps, 0.0, 1.0, "m/s");
    }
}

impl Validate for SafetyConfig {
    fn validate(&self, check: &mut Checker) {
        check.range("max_pose_age_s", self.max_pose_age_s, 0.01, 10.0, "s");
        check.range("max_position_sigma_m", self.max_position_sigma_m, 0.01, 1000.0, "m");
        check.range(
            "max_heading_sigma_deg",
            self.max_heading_sigma_deg,
            0.1,
            180.0,
            "degrees",
        );
    }
}

impl NavigationConfig {
    /// The same configuration with the top speed and turn rate capped at what the robot model allows (mm/s and
    /// deg/s, as [`p2os::model::ModelParams`] gives them).
    pub fn within_model(&self, model: &p2os::model::ModelParams) -> NavigationConfig {
        NavigationConfig {
            max_speed_mps: self.max_speed_mps.min(model.max_vel / 1000.0),
            max_turn_rate_rad_s: self.max_turn_rate_rad_s.min(model.max_rot_vel.to_radians()),
            ..self.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::validation::parse_toml;
    use std::path::Path;

    #[test]
    fn an_empty_table_is_the_defaults_and_bad_values_name_their_key() {
        let c: NavigationConfig = parse_toml("", Path::new("n.toml")).unwrap();
        assert_eq!(c, NavigationConfig::default());
        let e = parse_toml::<NavigationConfig>(
            "max_speed_mps = 0.3\n[avoidance]\nstop_distance_m = 1.5\n",
            Path::new("n.toml"),
        )
        .unwrap_err();
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(3), Some("avoidance.stop_distance_m")),
            "{e}"
        );
        let e =
            parse_toml::<NavigationConfig>("[safety]\nmax_position_sigma_m = -1\n", Path::new("n.toml")).unwrap_err();
        assert_eq!(
            (e.line, e.key.as_deref()),
            (Some(2), Some("safety.max_position_sigma_m")),
            "{e}"
        );
        let e = parse_toml::<NavigationConfig>("max_speed_mps = 0.1\n", Path::new("n.toml")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("avoidance.slow_speed_mps"), "{e}");
    }

    #[test]
    fn the_robot_model_caps_speed_and_turn_rate() {
        let fast = NavigationConfig {
            max_speed_mps: 1.5,
            max_turn_rate_rad_s: 3.0,
            ..NavigationConfig::default()
        };
        let pionat = p2os::model::ModelParams::lookup("pionat").unwrap();
        let capped = fast.within_model(&pionat);
        assert!((capped.max_speed_mps - 0.5).abs() < 1e-12);
        assert!((capped.max_turn_rate_rad_s - 100f64.to_radians()).abs() < 1e-12);
        assert_eq!(
            NavigationConfig::default().within_model(&pionat),
            NavigationConfig::default()
        );
    }

    #[test]
    fn the_shipped_configs_document_the_defaults() {
        for file in ["config/locd.toml", "config/sim.toml"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
            let text = std::fs::read_to_string(&path).unwrap();
            let start = text
                .find("# [navigation]\n")
                .unwrap_or_else(|| panic!("{file} documents [navigation]"));
            let uncommented: String = text[start..]
                .lines()
                .map(|l| l.strip_prefix("# ").or_else(|| l.strip_prefix('#')).unwrap_or(l))
                // Tables and keys; the prose between them stays out.
                .filter(|l| {
                    let key = l.split_once('=').map(|(k, _)| k.trim());
                    l.starts_with('[')
                        || key
                            .is_some_and(|k| !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'))
                })
                .map(|l| format!("{l}\n"))
                .collect();
            let config: crate::config::Config = parse_toml(&uncommented, &path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(config.navigation, Some(NavigationConfig::default()), "{file}");
            assert_eq!(
                (config.control.allowed_uids, config.control.allowed_groups),
                (vec![1000], vec!["robot".to_string()]),
                "{file} documents [control]"
            );
        }
    }
}
