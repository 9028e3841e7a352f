//! Calibrated odometry (paper section 2) and the kinematics of equations 1-4.
//!
//! The frame is the paper's: the origin is the robot's start, the robot starts facing +y, and theta is the angle
//! between the axle and the x axis, counter-clockwise positive, so the robot moves along (-sin theta, cos theta).
//! With a datum bearing of b (local +y at b degrees clockwise from north), local x points to bearing b + 90 deg: the
//! frame is right-handed with z up, and for b = 0 it is east-north-up.

use super::config::OdometryConfig;

/// Encoder speeds turned into true wheel speeds and the yaw rate equation 6 gives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibratedOdometry {
    alpha_left: f64,
    alpha_right: f64,
    beta: f64,
    axle_mm: f64,
}

/// Calibrated wheel speeds, mm/s, and the yaw rate they imply, rad/s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WheelRates {
    pub v_left: f64,
    pub v_right: f64,
    pub yaw_rate: f64,
}

impl WheelRates {
    /// Speed of the axle centre, mm/s (equation 4's v_tot).
    pub fn v_total(&self) -> f64 {
        0.5 * (self.v_left + self.v_right)
    }
}

impl CalibratedOdometry {
    pub fn new(cfg: &OdometryConfig) -> Self {
        CalibratedOdometry {
            alpha_left: cfg.alpha_left,
            alpha_right: cfg.alpha_right,
            beta: cfg.beta,
            axle_mm: cfg.axle_length_m * 1000.0,
        }
    }

    /// The divisor of the yaw rate for calibrated (true) wheel speeds, in mm: the paper's beta * l is for encoder
    /// speeds (equation 6), and calibrated speeds are alpha times those, so the effective axle is alpha * beta * l
    /// (with the mean alpha when the sides differ). This is the "beta l" of the filter's Phi, whose state holds
    /// calibrated speeds.
    pub fn beta_l_mm(&self) -> f64 {
        0.5 * (self.alpha_left + self.alpha_right) * self.beta * self.axle_mm
    }

    /// alpha l, mm (mean alpha): the effective axle is beta times this.
    pub fn alpha_l_mm(&self) -> f64 {
        0.5 * (self.alpha_left + self.alpha_right) * self.axle_mm
    }

    /// Applies alpha to raw encoder speeds (mm/s), and equation 6 for the yaw rate. With equal alphas the yaw rate
    /// is exactly the paper's (vR_enc - vL_enc) / (beta l).
    pub fn rates(&self, left_mm_s: f64, right_mm_s: f64) -> WheelRates {
        let v_left = self.alpha_left * left_mm_s;
        let v_right = self.alpha_right * right_mm_s;
        WheelRates {
            v_left,
            v_right,
            yaw_rate: (v_right - v_left) / self.beta_l_mm(),
        }
    }
}

/// A planar position and heading in the paper's frame: metres, radians (unwrapped).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// One step of equations 1-3: heading first, then position along the new heading.
///
/// `distance` is v_tot * dt in metres, `turn` is theta-dot * dt in radians.
pub fn kinematic_step(p: Pose2, distance: f64, turn: f64) -> Pose2 {
    let theta = p.theta + turn;
    Pose2 {
        x: p.x - distance * theta.sin(),
        y: p.y + distance * theta.cos(),
        theta,
    }
}

/// The heading (paper's theta) of a displacement: 0 along +y, counter-clockwise positive.
pub fn heading_of(dx: f64, dy: f64) -> f64 {
    (-dx).atan2(dy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equation_6_with_calibration() {
        let cfg = OdometryConfig {
            alpha_left: 1.1,
            alpha_right: 1.2,
            beta: 1.5,
            axle_length_m: 0.4,
            ..Default::default()
        };
        let odo = CalibratedOdometry::new(&cfg);
        let r = odo.rates(100.0, 200.0);
        assert!((r.v_left - 110.0).abs() < 1e-12);
        assert!((r.v_right - 240.0).abs() < 1e-12);
        assert!((r.yaw_rate - 130.0 / (1.15 * 600.0)).abs() < 1e-12);
        assert!((r.v_total() - 175.0).abs() < 1e-12);
        // Equal alphas: the paper's equation 6 on encoder speeds, whatever alpha is.
        let cfg = OdometryConfig {
            alpha_left: 1.2,
            alpha_right: 1.2,
            beta: 200.0 / 180.0,
            axle_length_m: 0.6,
            ..Default::default()
        };
        let r = CalibratedOdometry::new(&cfg).rates(-100.0, 100.0);
        assert!((r.yaw_rate - 200.0 / (600.0 * 200.0 / 180.0)).abs() < 1e-12);
    }

    #[test]
    fn start_facing_plus_y_and_turning_left_moves_to_minus_x() {
        let p = kinematic_step(Pose2::default(), 1.0, 0.0);
        assert_eq!((p.x, p.y), (0.0, 1.0));
        let p = kinematic_step(Pose2::default(), 1.0, std::f64::consts::FRAC_PI_2);
        assert!((p.x + 1.0).abs() < 1e-12 && p.y.abs() < 1e-12);
        assert!((heading_of(-1.0, 0.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!(heading_of(0.0, 1.0).abs() < 1e-12);
    }
}
