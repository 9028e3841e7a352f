//! The proportional steering law both controllers share: the turn rate follows the heading error, the forward speed
//! follows the distance, falls with the cosine of the heading error, and stays low enough to stop at the waypoint
//! within the deceleration limit.

use super::config::NavigationConfig;
use super::goal::GoalOffset;
use serde::Serialize;

/// A velocity command: forward speed and turn rate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct VelocityCommand {
    /// m/s, forward positive
    pub speed_mps: f64,
    /// rad/s, counter-clockwise positive
    pub turn_rate_rad_s: f64,
}

impl VelocityCommand {
    pub const STOP: VelocityCommand = VelocityCommand {
        speed_mps: 0.0,
        turn_rate_rad_s: 0.0,
    };
}

/// The command that drives toward `goal`.
pub fn steer(goal: &GoalOffset, cfg: &NavigationConfig) -> VelocityCommand {
    let e = goal.heading_error_rad;
    let turn_rate = (cfg.heading_gain_per_s * e).clamp(-cfg.max_turn_rate_rad_s, cfg.max_turn_rate_rad_s);
    let speed = if e.abs() > cfg.turn_in_place_rad {
        0.0
    } else {
        let d = goal.distance_m.max(0.0);
        cfg.max_speed_mps
            .min(cfg.distance_gain_per_s * d)
            .min((2.0 * cfg.max_decel_mps2 * d).sqrt())
            * e.cos()
    };
    VelocityCommand {
        speed_mps: speed,
        turn_rate_rad_s: turn_rate,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn goal(distance_m: f64, heading_error_rad: f64) -> GoalOffset {
        GoalOffset {
            distance_m,
            heading_error_rad,
            bearing_deg: 0.0,
        }
    }

    #[test]
    fn proportional_and_within_the_limits() {
        let cfg = NavigationConfig::default();
        let far = steer(&goal(50.0, 0.0), &cfg);
        assert_eq!(
            far,
            VelocityCommand {
                speed_mps: 0.4,
                turn_rate_rad_s: 0.0
            }
        );
        let near = steer(&goal(0.4, 0.1), &cfg);
        assert!((near.speed_mps - 0.2 * 0.1f64.cos()).abs() < 1e-12, "{near:?}");
        assert!((near.turn_rate_rad_s - 0.15).abs() < 1e-12, "{near:?}");
        let behind = steer(&goal(10.0, -2.5), &cfg);
        assert_eq!(
            behind,
            VelocityCommand {
                speed_mps: 0.0,
                turn_rate_rad_s: -0.8
            }
        );
    }
}
