//! Motion commands from the daemon, turned into P2OS commands and re-sent every 500 ms as ARIA does, so a lost
//! packet costs at most half a second and the robot never acts on a stale setpoint for long.

use p2os::{Command, ModelParams, Time};
use std::time::Duration;

/// What the rest of the daemon asks the robot to do. The latest command stays in force until the next one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MotionCommand {
    /// Translational (mm/s, forward positive) and rotational (deg/s, counter-clockwise positive) velocity.
    Velocity { mm_s: f64, deg_s: f64 },
    /// Independent wheel speeds, mm/s (sent as VEL2, in steps of the model's Vel2Divisor).
    Wheels { left_mm_s: f64, right_mm_s: f64 },
    /// Stop now (STOP) and hold zero velocity.
    Stop,
}

/// How often the current command is repeated.
pub(super) const RESEND: Duration = Duration::from_millis(500);

/// The command in force and when it last went out.
#[derive(Debug, Default)]
pub(super) struct Motion {
    current: Option<MotionCommand>,
    fresh: bool,
    last_sent: Option<Time>,
}

/// `v` rounded into ±`limit` (no limit when the model gives none), non-finite as zero.
fn clamp(v: f64, limit: f64) -> i16 {
    if !v.is_finite() {
        return 0;
    }
    let limit = if limit > 0.0 { limit.min(32767.0) } else { 32767.0 };
    v.clamp(-limit, limit).round() as i16
}

/// VEL2's per-wheel byte: ±127 units (ARIA allows 128, which wraps to -128 on the wire).
fn vel2_unit(mm_s: f64, model: &ModelParams) -> i8 {
    if !mm_s.is_finite() {
        return 0;
    }
    let limited = if model.max_vel > 0.0 {
        mm_s.clamp(-model.max_vel, model.max_vel)
    } else {
        mm_s
    };
    (limited / model.vel2_divisor).round().clamp(-127.0, 127.0) as i8
}

impl MotionCommand {
    /// The P2OS commands for this motion; `first` adds STOP for [`MotionCommand::Stop`] the first time.
    pub(super) fn commands(&self, model: &ModelParams, first: bool) -> Vec<Command> {
        match *self {
            MotionCommand::Velocity { mm_s, deg_s } => {
                vec![
                    Command::Vel(clamp(mm_s, model.max_vel)),
                    Command::RotVel(clamp(deg_s, model.max_rot_vel)),
                ]
            }
            MotionCommand::Wheels { left_mm_s, right_mm_s } => vec![Command::Vel2 {
                left: vel2_unit(left_mm_s, model),
                right: vel2_unit(right_mm_s, model),
            }],
            MotionCommand::Stop => {
                let mut v = if first { vec![Command::Stop] } else { Vec::new() };
                v.extend([Command::Vel(0), Command::RotVel(0)]);
                v
            }
        }
    }
}

impl Motion {
    pub(super) fn set(&mut self, cmd: MotionCommand) {
        self.current = Some(cmd);
        self.fresh = true;
    }

    /// A new session: the command in force goes out again at once.
    pub(super) fn session_started(&mut self) {
        self.fresh = self.current.is_some();
    }

    /// When [`poll`](Motion::poll) has something to send.
    pub(super) fn deadline(&self) -> Option<Time> {
        self.current?;
        if self.fresh {
            return Some(Time::ZERO);
        }
        self.last_sent.map(|t| t + RESEND)
    }

    /// The commands due at `now`.
    pub(super) fn poll(&mut self, now: Time, model: &ModelParams) -> Vec<Command> {
        let Some(cmd) = self.current else { return Vec::new() };
        let due = self.fresh || self.last_sent.is_none_or(|t| now >= t + RESEND);
        if !due {
            return Vec::new();
        }
        let first = self.fresh;
        self.fresh = false;
        self.last_sent = Some(now);
        cmd.commands(model, first)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p2at() -> ModelParams {
        ModelParams::lookup("p2at").unwrap()
    }

    #[test]
    fn velocity_is_rounded_and_limited_by_the_model() {
        let m = p2at();
        let cmds = MotionCommand::Velocity {
            mm_s: 250.4,
            deg_s: -1000.0,
        }
        .commands(&m, true);
        assert_eq!(cmds, vec![Command::Vel(250), Command::RotVel(-300)]);
        let cmds = MotionCommand::Velocity {
            mm_s: f64::NAN,
            deg_s: 5.6,
        }
        .commands(&m, true);
        assert_eq!(cmds, vec![Command::Vel(0), Command::RotVel(6)]);
    }

    #[test]
    fn wheels_go_as_vel2_in_divisor_units() {
        let m = p2at();
        let cmds = MotionCommand::Wheels {
            left_mm_s: -200.0,
            right_mm_s: 5000.0,
        }
        .commands(&m, true);
        assert_eq!(cmds, vec![Command::Vel2 { left: -10, right: 60 }]);
        let pionat = ModelParams::lookup("pionat").unwrap();
        let cmds = MotionCommand::Wheels {
            left_mm_s: 2000.0,
            right_mm_s: 100.0,
        }
        .commands(&pionat, true);
        assert_eq!(cmds, vec![Command::Vel2 { left: 125, right: 25 }]);
    }

    #[test]
    fn resent_every_500_ms_and_stop_sends_stop_once() {
        let m = p2at();
        let ms = Duration::from_millis;
        let mut motion = Motion::default();
        assert_eq!(motion.deadline(), None);
        motion.set(MotionCommand::Stop);
        assert_eq!(motion.deadline(), Some(Time::ZERO));
        assert_eq!(
            motion.poll(ms(100), &m),
            vec![Command::Stop, Command::Vel(0), Command::RotVel(0)]
        );
        assert_eq!(motion.deadline(), Some(ms(600)));
        assert!(motion.poll(ms(599), &m).is_empty());
        assert_eq!(motion.poll(ms(600), &m), vec![Command::Vel(0), Command::RotVel(0)]);
        motion.set(MotionCommand::Velocity {
            mm_s: 100.0,
            deg_s: 0.0,
        });
        assert_eq!(motion.poll(ms(610), &m), vec![Command::Vel(100), Command::RotVel(0)]);
        motion.session_started();
        assert_eq!(motion.poll(ms(620), &m).len(), 2, "re-sent at once in a new session");
    }
}
