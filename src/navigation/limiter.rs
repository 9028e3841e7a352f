//! Rate limits on the commanded velocities: whatever the layers above ask for (a controller switch, an obstacle, an
//! abort), the command the robot gets changes by at most the configured acceleration, deceleration and turn
//! acceleration per second and stays within the top speed and turn rate, so it never steps.

use super::config::NavigationConfig;
use super::steering::VelocityCommand;

/// The last command sent and when.
#[derive(Clone, Debug, Default)]
pub struct VelocityLimiter {
    last: VelocityCommand,
    last_t: Option<f64>,
}

impl VelocityLimiter {
    /// The command at time `t` closest to `wanted` that the limits allow.
    pub fn apply(&mut self, t: f64, wanted: VelocityCommand, cfg: &NavigationConfig) -> VelocityCommand {
        // Time that runs backwards (a replay's seek) allows no change at all.
        let dt = self.last_t.map_or(0.0, |last| (t - last).max(0.0));
        self.last_t = Some(self.last_t.map_or(t, |last| last.max(t)));
        // Backward only as fast as the avoidance backs out of a walker's way.
        let speed_wanted = finite_or_zero(wanted.speed_mps).clamp(-cfg.avoidance.back_off_speed_mps, cfg.max_speed_mps);
        let turn_wanted =
            finite_or_zero(wanted.turn_rate_rad_s).clamp(-cfg.max_turn_rate_rad_s, cfg.max_turn_rate_rad_s);
        let speed = self.last.speed_mps;
        let speed = speed_wanted.clamp(speed - cfg.max_decel_mps2 * dt, speed + cfg.max_accel_mps2 * dt);
        let turn = self.last.turn_rate_rad_s;
        let turn_step = cfg.max_turn_accel_rad_s2 * dt;
        let turn = turn_wanted.clamp(turn - turn_step, turn + turn_step);
        self.last = VelocityCommand {
            speed_mps: speed,
            turn_rate_rad_s: turn,
        };
        self.last
    }

    /// The last command sent.
    pub fn last(&self) -> VelocityCommand {
        self.last
    }
}

fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_become_ramps_within_the_limits() {
        let cfg = NavigationConfig::default();
        let mut l = VelocityLimiter::default();
        let go = VelocityCommand {
            speed_mps: 5.0,
            turn_rate_rad_s: -5.0,
        };
        assert_eq!(l.apply(10.0, go, &cfg), VelocityCommand::STOP);
        let c = l.apply(10.1, go, &cfg);
        assert!(
            (c.speed_mps - 0.03).abs() < 1e-12 && (c.turn_rate_rad_s + 0.2).abs() < 1e-12,
            "{c:?}"
        );
        for i in 2..100 {
            l.apply(10.0 + 0.1 * i as f64, go, &cfg);
        }
        assert_eq!(
            l.last(),
            VelocityCommand {
                speed_mps: 0.4,
                turn_rate_rad_s: -0.8
            }
        );
        let c = l.apply(20.0, VelocityCommand::STOP, &cfg);
        assert!(
            (c.speed_mps - 0.32).abs() < 1e-9 && (c.turn_rate_rad_s + 0.6).abs() < 1e-9,
            "{c:?}"
        );
        // Time going backwards and non-finite wishes change nothing.
        assert_eq!(l.apply(5.0, go, &cfg), c);
        let nan = VelocityCommand {
            speed_mps: f64::NAN,
            turn_rate_rad_s: f64::INFINITY,
        };
        let c2 = l.apply(20.1, nan, &cfg);
        assert!(
            (c2.speed_mps - 0.24).abs() < 1e-9 && (c2.turn_rate_rad_s + 0.4).abs() < 1e-9,
            "{c2:?}"
        );
    }
}
