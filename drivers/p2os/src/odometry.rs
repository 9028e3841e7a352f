//! Odometry from the SIP's raw position and heading, unwrapped as ARIA does.
//!
//! XPOS and YPOS are 15-bit counters that wrap (every 2.29 m on a pionat, 43 m on a p2at), so position is
//! integrated from per-SIP differences. The difference of the 15-bit values is taken modulo 2^15 into
//! -16384..16383; this equals ARIA's correction (subtract or add 0x8000 beyond ±0x1000) for every step ARIA can
//! follow, and stays unambiguous up to four times that step. The first SIP only sets the baseline: position starts
//! at 0, 0 in the robot's odometric frame, and the heading is the robot's own.

use crate::model::ModelParams;
use std::f64::consts::PI;

/// A position from the odometry, in the robot's odometric frame.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct OdometryPose {
    /// mm since the baseline SIP, along the robot's x axis.
    pub x: f64,
    /// mm since the baseline SIP, along the robot's y axis.
    pub y: f64,
    /// The robot's heading, radians in (-π, π], counter-clockwise positive.
    pub theta: f64,
    /// Total rotation since the baseline, radians, not wrapped (so two full turns are 4π).
    pub turned: f64,
}

/// Integrates SIP positions.
#[derive(Clone, Debug)]
pub struct Odometry {
    dist_conv: f64,
    angle_conv: f64,
    last: Option<(u16, u16, i16)>,
    pose: OdometryPose,
}

const MASK15: u16 = 0x7FFF;

/// Difference of two 15-bit counters, taken the short way round.
fn delta15(new: u16, old: u16) -> i32 {
    let d = i32::from(new & MASK15) - i32::from(old & MASK15);
    (d + 0x4000).rem_euclid(0x8000) - 0x4000
}

/// `a` wrapped into (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w == -PI {
        PI
    } else {
        w
    }
}

impl Odometry {
    pub fn new(model: &ModelParams) -> Self {
        Odometry {
            dist_conv: model.dist_conv,
            angle_conv: model.angle_conv,
            last: None,
            pose: OdometryPose::default(),
        }
    }

    /// Feeds one SIP's XPOS, YPOS and THPOS; returns the pose after it.
    pub fn update(&mut self, x: u16, y: u16, th: i16) -> OdometryPose {
        let theta = wrap_angle(f64::from(th) * self.angle_conv);
        match self.last {
            None => {
                self.pose = OdometryPose {
                    x: 0.0,
                    y: 0.0,
                    theta,
                    turned: 0.0,
                }
            }
            Some((lx, ly, lth)) => {
                self.pose.x += f64::from(delta15(x, lx)) * self.dist_conv;
                self.pose.y += f64::from(delta15(y, ly)) * self.dist_conv;
                self.pose.turned += wrap_angle(f64::from(i32::from(th) - i32::from(lth)) * self.angle_conv);
                self.pose.theta = theta;
            }
        }
        self.last = Some((x, y, th));
        self.pose
    }

    /// The pose after the last update.
    pub fn pose(&self) -> OdometryPose {
        self.pose
    }

    /// Forgets the baseline (a new session): the next SIP sets it again.
    pub fn reset(&mut self) {
        self.last = None;
        self.pose = OdometryPose::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delta_short_way_round() {
        assert_eq!(delta15(5, 32760), 13);
        assert_eq!(delta15(32760, 5), -13);
        assert_eq!(delta15(0x8005, 0x0003), 2, "bit 15 is ignored");
        assert_eq!(delta15(4096, 0), 4096);
        assert_eq!(delta15(0, 4096), -4096);
    }

    #[test]
    fn wrap_angle_range() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
    }
}
