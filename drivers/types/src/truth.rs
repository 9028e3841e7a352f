//! Ground truth: the true state of the emulated robot at one instant, in the paper's local frame.
//!
//! The frame: origin at the robot's start, the robot initially facing +y; theta is the angle between the axle and
//! the x axis, 0 at start, counter-clockwise positive; so the robot's forward direction is (-sin theta, cos theta).

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
pub struct Truth {
    /// seconds since the world started
    pub t: f64,
    /// metres
    pub x: f64,
    /// metres
    pub y: f64,
    /// radians, unwrapped (keeps counting past +-pi)
    pub theta: f64,
    /// true ground speed of the left wheel pair, m/s
    pub v_left: f64,
    /// true ground speed of the right wheel pair, m/s
    pub v_right: f64,
    /// forward speed of the axle centre, m/s
    pub speed: f64,
    /// true yaw rate, rad/s, counter-clockwise positive
    pub yaw_rate: f64,
    /// metres travelled since start
    pub distance: f64,
}
