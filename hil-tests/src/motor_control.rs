//! The Pioneer's motor controller: what the firmware does with VEL, MOVE, RVEL, VEL2, HEAD, DHEAD, STOP and ENABLE.
//!
//! It works, as the real firmware does, on what the encoders say: a VEL 300 setpoint means "make the encoders read
//! 300 mm/s", MOVE 1000 means "drive until the encoders have counted 1000 mm more", and HEAD servos the
//! encoder-integrated heading (the THPOS of the SIPs). The systematic errors of the world (alpha, beta, slip)
//! therefore show up in the true motion, exactly as on the paper's robot.

use serde::{Deserialize, Serialize};

/// A motion command, in the firmware's units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DriveCommand {
    /// Translational velocity, mm/s, forward positive (VEL).
    Vel(f64),
    /// Translate by a distance, mm, forward positive, then stop (MOVE: the firmware's position mode).
    Move(f64),
    /// Rotational velocity, deg/s, counter-clockwise positive (RVEL, ROTATE).
    RotVel(f64),
    /// Independent wheel speeds, mm/s (VEL2, already multiplied by the divisor).
    Vel2 { left: f64, right: f64 },
    /// Turn to an absolute odometry heading, degrees (HEAD).
    Head(f64),
    /// Turn by a relative angle from the current heading, degrees (DHEAD).
    DHead(f64),
    /// Decelerate both motions to zero, motors stay enabled (STOP).
    Stop,
    /// Stop at once, ignoring deceleration limits (ESTOP).
    EStop,
    /// Motors on or off (ENABLE).
    Enable(bool),
    /// Maximum translational speed, mm/s (SETV).
    SetMaxVel(f64),
    /// Translational acceleration (positive) or deceleration (negative), mm/s^2 (SETA).
    SetAccel(f64),
    /// Maximum rotational speed, deg/s (SETRV).
    SetMaxRotVel(f64),
    /// Rotational acceleration (positive) or deceleration (negative), deg/s^2 (SETRA).
    SetRotAccel(f64),
}

/// The controller's limits (FLASH defaults of a Pioneer AT, as ARIA's parameter files give them).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionLimits {
    /// mm/s
    pub max_vel: f64,
    /// mm/s^2
    pub accel: f64,
    /// mm/s^2
    pub decel: f64,
    /// deg/s
    pub max_rot_vel: f64,
    /// deg/s^2
    pub rot_accel: f64,
    /// deg/s^2
    pub rot_decel: f64,
}

impl Default for MotionLimits {
    fn default() -> Self {
        MotionLimits {
            max_vel: 500.0,
            accel: 300.0,
            decel: 300.0,
            max_rot_vel: 100.0,
            rot_accel: 100.0,
            rot_decel: 100.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Translation {
    /// Velocity setpoint, mm/s.
    Velocity(f64),
    /// Target of the encoder-integrated travel, mm (a MOVE resolved against the travel when it arrived).
    Position(f64),
    /// A MOVE not yet resolved against the travel, mm.
    Relative(f64),
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Rotation {
    Velocity(f64),
    /// Target odometry heading, radians (unwrapped, in the same branch as the heading it was set from).
    Heading(f64),
    /// A DHEAD not yet resolved against the current heading, degrees.
    Relative(f64),
    /// A HEAD not yet resolved against the current heading, degrees in the odometry frame.
    Absolute(f64),
}

/// Setpoints and current (encoder-level) velocities of the two motions.
#[derive(Clone, Debug)]
pub struct MotorController {
    limits: MotionLimits,
    /// The firmware's axle length, mm: how it turns a rotation into wheel speeds.
    axle_mm: f64,
    enabled: bool,
    /// Set by the emulator's watchdog: motors brake to zero but setpoints are kept, and resume on the next packet.
    watchdog_stopped: bool,
    translation: Translation,
    rotation: Rotation,
    vel: f64,
    rot_vel: f64,
    /// Signed travel of the axle centre by the encoders, mm: what a MOVE counts.
    travel: f64,
}

/// A MOVE is done within this of its target, mm: the firmware's servo deadband.
const POSITION_DEADBAND: f64 = 0.5;

impl MotorController {
    /// A controller with motors disabled (as after connecting) and zero setpoints.
    pub fn new(limits: MotionLimits, axle_mm: f64) -> MotorController {
        MotorController {
            limits,
            axle_mm,
            enabled: false,
            watchdog_stopped: false,
            translation: Translation::Velocity(0.0),
            rotation: Rotation::Velocity(0.0),
            vel: 0.0,
            rot_vel: 0.0,
            travel: 0.0,
        }
    }

    /// Whether the motors are enabled.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Whether the robot is moving (encoder-level speeds not zero): SIP type 0x33 rather than 0x32.
    pub fn moving(&self) -> bool {
        self.vel.abs() > 1e-6 || self.rot_vel.abs() > 1e-6
    }

    /// Whether a MOVE is still under way.
    pub fn moving_to_position(&self) -> bool {
        !matches!(self.translation, Translation::Velocity(_))
    }

    /// Applies a command.
    pub fn command(&mut self, cmd: DriveCommand) {
        match cmd {
            DriveCommand::Vel(v) => self.translation = Translation::Velocity(v),
            DriveCommand::Move(mm) => self.translation = Translation::Relative(mm),
            DriveCommand::RotVel(w) => self.rotation = Rotation::Velocity(w),
            DriveCommand::Vel2 { left, right } => {
                self.translation = Translation::Velocity((left + right) / 2.0);
                self.rotation = Rotation::Velocity(((right - left) / self.axle_mm).to_degrees());
            }
            DriveCommand::Head(deg) => self.rotation = Rotation::Absolute(deg),
            DriveCommand::DHead(deg) => self.rotation = Rotation::Relative(deg),
            DriveCommand::Stop => {
                self.translation = Translation::Velocity(0.0);
                self.rotation = Rotation::Velocity(0.0);
            }
            DriveCommand::EStop => {
                self.translation = Translation::Velocity(0.0);
                self.rotation = Rotation::Velocity(0.0);
                self.vel = 0.0;
                self.rot_vel = 0.0;
            }
            DriveCommand::Enable(on) => {
                self.enabled = on;
                if !on {
                    self.vel = 0.0;
                    self.rot_vel = 0.0;
                }
            }
            DriveCommand::SetMaxVel(v) => self.limits.max_vel = v.abs(),
            DriveCommand::SetAccel(a) if a >= 0.0 => self.limits.accel = a,
            DriveCommand::SetAccel(a) => self.limits.decel = -a,
            DriveCommand::SetMaxRotVel(w) => self.limits.max_rot_vel = w.abs(),
            DriveCommand::SetRotAccel(a) if a >= 0.0 => self.limits.rot_accel = a,
            DriveCommand::SetRotAccel(a) => self.limits.rot_decel = -a,
        }
    }

    /// The watchdog expired (true) or a client packet arrived again (false).
    pub fn set_watchdog_stopped(&mut self, stopped: bool) {
        self.watchdog_stopped = stopped;
    }

    /// Whether the watchdog is holding the robot.
    pub fn watchdog_stopped(&self) -> bool {
        self.watchdog_stopped
    }

    /// Moves the current velocities toward their setpoints over `dt` seconds, given the current encoder-integrated
    /// heading (radians, unwrapped), and returns the encoder-level wheel speeds (left, right), mm/s.
    pub fn update(&mut self, dt: f64, heading: f64) -> (f64, f64) {
        // Resolve heading targets in the unwrapped branch of the current heading.
        match self.rotation {
            Rotation::Relative(deg) => self.rotation = Rotation::Heading(heading + deg.to_radians()),
            Rotation::Absolute(deg) => {
                // The short way round, in the branch of the unwrapped current heading.
                self.rotation = Rotation::Heading(heading + wrap_pi(deg.to_radians() - heading));
            }
            _ => {}
        }
        if let Translation::Relative(mm) = self.translation {
            self.translation = Translation::Position(self.travel + mm);
        }
        let l = self.limits;
        if let Translation::Position(target) = self.translation {
            if (target - self.travel).abs() <= POSITION_DEADBAND && self.vel.abs() <= l.decel * dt + 1e-9 {
                // Arrived: the firmware holds the position with a zero velocity setpoint.
                self.translation = Translation::Velocity(0.0);
            }
        }
        let (v_target, w_target) = if !self.enabled || self.watchdog_stopped {
            (0.0, 0.0)
        } else {
            let v = match self.translation {
                Translation::Velocity(v) => v.clamp(-l.max_vel, l.max_vel),
                Translation::Position(target) => servo_rate(target - self.travel, l.max_vel, l.decel, dt),
                Translation::Relative(_) => 0.0,
            };
            let w = match self.rotation {
                Rotation::Velocity(w) => w.clamp(-l.max_rot_vel, l.max_rot_vel),
                Rotation::Heading(target) => {
                    servo_rate((target - heading).to_degrees(), l.max_rot_vel, l.rot_decel, dt)
                }
                Rotation::Relative(_) | Rotation::Absolute(_) => 0.0,
            };
            (v, w)
        };
        if !self.enabled {
            self.vel = 0.0;
            self.rot_vel = 0.0;
        } else {
            self.vel = ramp(self.vel, v_target, l.accel, l.decel, dt);
            self.rot_vel = ramp(self.rot_vel, w_target, l.rot_accel, l.rot_decel, dt);
        }
        self.travel += self.vel * dt;
        let half = self.rot_vel.to_radians() * self.axle_mm / 2.0;
        (self.vel - half, self.vel + half)
    }
}

/// The rate that servos a position error `err` to zero: the fastest from which slowing by `decel * dt` each step
/// still stops on the target (the discrete braking curve, so the ramp that follows keeps the deceleration limit),
/// and at most `max`.
fn servo_rate(err: f64, max: f64, decel: f64, dt: f64) -> f64 {
    let step = decel * dt;
    if step <= 0.0 {
        return 0.0;
    }
    // Stopping from n steps of `step` covers step * dt * n (n + 1) / 2.
    let n = ((0.25 + 2.0 * err.abs() / (step * dt)).sqrt() - 0.5).max(0.0);
    err.signum() * (step * n).min(max)
}

fn wrap_pi(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    (a + std::f64::consts::PI).rem_euclid(tau) - std::f64::consts::PI
}

/// Moves `current` toward `target`, speeding up by at most `accel * dt` and slowing down by at most `decel * dt`.
fn ramp(current: f64, target: f64, accel: f64, decel: f64, dt: f64) -> f64 {
    let speeding_up = target.abs() > current.abs() && target.signum() * current.signum() >= 0.0;
    let step = if speeding_up { accel } else { decel } * dt;
    if (target - current).abs() <= step {
        target
    } else {
        current + step * (target - current).signum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(c: &mut MotorController, secs: f64, heading: &mut f64) -> (f64, f64) {
        let dt = 0.001;
        let mut out = (0.0, 0.0);
        for _ in 0..(secs / dt).round() as usize {
            out = c.update(dt, *heading);
            *heading += (out.1 - out.0) / c.axle_mm * dt;
        }
        out
    }

    #[test]
    fn vel_ramps_at_the_acceleration_limit() {
        let mut c = MotorController::new(MotionLimits::default(), 600.0);
        c.command(DriveCommand::Enable(true));
        c.command(DriveCommand::Vel(300.0));
        let mut h = 0.0;
        let (l, r) = run(&mut c, 0.5, &mut h);
        assert!((l - 150.0).abs() < 1.0 && (r - 150.0).abs() < 1.0, "{l} {r}");
        let (l, _) = run(&mut c, 1.0, &mut h);
        assert!((l - 300.0).abs() < 1e-9);
    }

    #[test]
    fn disabled_motors_do_not_move() {
        let mut c = MotorController::new(MotionLimits::default(), 600.0);
        c.command(DriveCommand::Vel(300.0));
        let mut h = 0.0;
        assert_eq!(run(&mut c, 1.0, &mut h), (0.0, 0.0));
    }

    #[test]
    fn dhead_and_head_reach_their_targets() {
        let mut c = MotorController::new(MotionLimits::default(), 600.0);
        c.command(DriveCommand::Enable(true));
        let mut h = 0.0;
        c.command(DriveCommand::DHead(90.0));
        run(&mut c, 5.0, &mut h);
        assert!((h.to_degrees() - 90.0).abs() < 0.5, "{}", h.to_degrees());
        c.command(DriveCommand::Head(-90.0));
        run(&mut c, 6.0, &mut h);
        assert!((h.to_degrees() + 90.0).abs() < 0.5, "{}", h.to_degrees());
        // Absolute headings take the short way round: from -90 to 170 is -100 degrees, through 180.
        c.command(DriveCommand::Head(170.0));
        run(&mut c, 6.0, &mut h);
        assert!((h.to_degrees() + 190.0).abs() < 0.5, "{}", h.to_degrees());
    }

    #[test]
    fn move_travels_its_distance_within_the_limits_and_stops() {
        let mut c = MotorController::new(MotionLimits::default(), 600.0);
        c.command(DriveCommand::Enable(true));
        c.command(DriveCommand::SetMaxVel(400.0));
        c.command(DriveCommand::Move(1000.0));
        let (dt, mut h) = (0.001, 0.0);
        let (mut travelled, mut top, mut prev, mut max_step) = (0.0, 0.0f64, 0.0, 0.0f64);
        for _ in 0..6000 {
            let (l, r) = c.update(dt, h);
            let v = (l + r) / 2.0;
            h += (r - l) / 600.0 * dt;
            travelled += v * dt;
            top = top.max(v);
            max_step = max_step.max((v - prev).abs());
            prev = v;
        }
        assert!((travelled - 1000.0).abs() < 1.0, "travelled {travelled} mm");
        assert!((top - 400.0).abs() < 1e-9, "top speed {top}");
        // 300 mm/s^2 is 0.3 mm/s per millisecond.
        assert!(max_step <= 0.3 + 1e-6, "largest speed step {max_step} mm/s in 1 ms");
        assert!(!c.moving() && !c.moving_to_position());
        // Backwards, and a VEL replaces a MOVE under way.
        c.command(DriveCommand::Move(-200.0));
        run(&mut c, 0.5, &mut h);
        assert!(c.moving_to_position() && c.moving());
        c.command(DriveCommand::Vel(0.0));
        run(&mut c, 2.0, &mut h);
        assert!(!c.moving_to_position() && !c.moving());
    }

    #[test]
    fn watchdog_brakes_and_resumes_the_setpoints() {
        let mut c = MotorController::new(MotionLimits::default(), 600.0);
        c.command(DriveCommand::Enable(true));
        c.command(DriveCommand::Vel(200.0));
        let mut h = 0.0;
        run(&mut c, 2.0, &mut h);
        c.set_watchdog_stopped(true);
        assert_eq!(run(&mut c, 1.0, &mut h), (0.0, 0.0));
        assert!(!c.moving());
        c.set_watchdog_stopped(false);
        let (l, _) = run(&mut c, 2.0, &mut h);
        assert!((l - 200.0).abs() < 1e-9);
    }
}
