//! What the Pioneer's wheel encoders tell the outside world: quantized wheel speeds averaged over a report
//! interval, and the firmware's own dead-reckoned odometry in P2OS platform units (15-bit x/y counters that wrap,
//! signed heading counter).

use serde::{Deserialize, Serialize};

/// Conversion factors of one robot model: what one platform unit of each SIP field is worth (ARIA's
/// DistConvFactor, AngleConvFactor and VelConvFactor).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlatformUnits {
    /// mm per position unit.
    pub dist_mm: f64,
    /// radians per heading unit.
    pub angle_rad: f64,
    /// mm/s per wheel velocity unit.
    pub vel_mm_s: f64,
}

impl PlatformUnits {
    /// Pioneer 1 AT (PSOS), `pionat` (ARIA's factors).
    pub const PIONAT: PlatformUnits = PlatformUnits {
        dist_mm: 0.07,
        angle_rad: 0.0061359,
        vel_mm_s: 2.5332,
    };
    /// Pioneer 2 AT, `p2at` (ARIA's factors).
    pub const P2AT: PlatformUnits = PlatformUnits {
        dist_mm: 1.32,
        angle_rad: 0.001534,
        vel_mm_s: 1.0,
    };

    /// The factors of a model of the P2OS crate's table, so the emulator and a client agree to the last digit.
    pub fn from_model(model: &p2os::model::ModelParams) -> PlatformUnits {
        PlatformUnits {
            dist_mm: model.dist_conv,
            angle_rad: model.angle_conv,
            vel_mm_s: model.vel_conv,
        }
    }

    /// Heading units in one full turn.
    pub fn angle_units_per_turn(&self) -> i64 {
        (std::f64::consts::TAU / self.angle_rad).round() as i64
    }
}

/// The odometry fields of a SIP, in platform units, as the firmware puts them on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RawOdometry {
    /// XPOS: 15 meaningful bits, wraps at 0x8000.
    pub x: u16,
    /// YPOS: 15 meaningful bits, wraps at 0x8000.
    pub y: u16,
    /// THPOS: signed, kept within half a turn either side of zero.
    pub theta: i16,
}

/// The firmware's dead reckoning from its encoders, in its own frame (x forward at start or at the last SETO,
/// theta counter-clockwise from that x axis). Unlike the paper's frame, this is the frame of the robot's SIPs.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct FirmwareOdometry {
    /// Cumulative encoder distance of each side since start (never reset), mm.
    left_mm: f64,
    right_mm: f64,
    /// Pose since the last SETO: mm, mm, radians (unwrapped).
    x_mm: f64,
    y_mm: f64,
    theta: f64,
    /// The firmware's axle length (its kinematic constant), mm.
    axle_mm: f64,
}

impl FirmwareOdometry {
    /// Odometry at the origin, for a firmware that believes its axle is `axle_mm` long.
    pub fn new(axle_mm: f64) -> FirmwareOdometry {
        FirmwareOdometry {
            axle_mm,
            ..Default::default()
        }
    }

    /// Adds the encoder distances (mm, per side, forward positive) of one short step.
    pub fn integrate(&mut self, left_mm: f64, right_mm: f64) {
        self.left_mm += left_mm;
        self.right_mm += right_mm;
        let dtheta = (right_mm - left_mm) / self.axle_mm;
        let mid = self.theta + dtheta / 2.0;
        let d = (left_mm + right_mm) / 2.0;
        self.x_mm += d * mid.cos();
        self.y_mm += d * mid.sin();
        self.theta += dtheta;
    }

    /// SETO: the current pose becomes the origin.
    pub fn reset(&mut self) {
        self.x_mm = 0.0;
        self.y_mm = 0.0;
        self.theta = 0.0;
    }

    /// Encoder-integrated heading since the last SETO, radians, unwrapped.
    pub fn heading(&self) -> f64 {
        self.theta
    }

    /// Pose since the last SETO: x mm, y mm, heading radians (unwrapped).
    pub fn pose(&self) -> (f64, f64, f64) {
        (self.x_mm, self.y_mm, self.theta)
    }

    /// Cumulative encoder distance per side since start, mm (what the wheel speed reports are differences of).
    pub fn distances(&self) -> (f64, f64) {
        (self.left_mm, self.right_mm)
    }

    /// The SIP's XPOS, YPOS and THPOS.
    pub fn raw(&self, units: &PlatformUnits) -> RawOdometry {
        let wrap15 = |mm: f64| ((mm / units.dist_mm).round() as i64).rem_euclid(0x8000) as u16;
        let turn = units.angle_units_per_turn();
        let th = ((self.theta / units.angle_rad).round() as i64 + turn / 2).rem_euclid(turn) - turn / 2;
        RawOdometry {
            x: wrap15(self.x_mm),
            y: wrap15(self.y_mm),
            theta: th as i16,
        }
    }

    /// ENCODER packet counts (left, right): cumulative encoder distance in position units, as signed 32-bit
    /// counters that wrap.
    pub fn ticks(&self, units: &PlatformUnits) -> (i32, i32) {
        let t = |mm: f64| (mm / units.dist_mm).round() as i64 as i32;
        (t(self.left_mm), t(self.right_mm))
    }
}

/// A snapshot of the cumulative encoder distances, the start of a speed report interval.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct EncoderSnapshot {
    /// seconds
    pub t: f64,
    /// mm
    pub left_mm: f64,
    /// mm
    pub right_mm: f64,
}

/// Wheel speeds as the encoders report them: mean over the interval, quantized.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WheelReport {
    /// mm/s
    pub left: f64,
    /// mm/s
    pub right: f64,
}

/// Mean speeds between two snapshots, rounded to a multiple of `quantum` mm/s (no rounding when `quantum` is 0).
pub fn wheel_speeds(from: &EncoderSnapshot, to: &EncoderSnapshot, quantum: f64) -> WheelReport {
    let dt = to.t - from.t;
    if dt <= 0.0 {
        return WheelReport { left: 0.0, right: 0.0 };
    }
    let q = |v: f64| {
        if quantum > 0.0 {
            (v / quantum).round() * quantum
        } else {
            v
        }
    };
    WheelReport {
        left: q((to.left_mm - from.left_mm) / dt),
        right: q((to.right_mm - from.right_mm) / dt),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn position_counters_wrap_at_15_bits() {
        let mut o = FirmwareOdometry::new(600.0);
        // Straight ahead 2.5 m on a pionat: 2500 / 0.07 = 35714 units, past the 32768 wrap.
        for _ in 0..2500 {
            o.integrate(1.0, 1.0);
        }
        let raw = o.raw(&PlatformUnits::PIONAT);
        assert_eq!(raw.x, (35714 - 32768) as u16);
        assert_eq!(raw.y, 0);
        // Backwards past zero wraps to the top of the range.
        let mut o = FirmwareOdometry::new(600.0);
        o.integrate(-7.0, -7.0);
        assert_eq!(o.raw(&PlatformUnits::PIONAT).x, 32768 - 100);
    }

    #[test]
    fn heading_counter_stays_within_half_a_turn() {
        let mut o = FirmwareOdometry::new(600.0);
        // Turn in place by 270 degrees CCW: the counter reads -90 degrees.
        let arc = 270f64.to_radians() * 300.0;
        for _ in 0..1000 {
            o.integrate(-arc / 1000.0, arc / 1000.0);
        }
        assert!((o.heading().to_degrees() - 270.0).abs() < 1e-9);
        assert_eq!(o.raw(&PlatformUnits::P2AT).theta, -1024);
        assert_eq!(o.raw(&PlatformUnits::PIONAT).theta, -256);
    }

    #[test]
    fn speeds_are_interval_means_rounded_to_the_quantum() {
        let a = EncoderSnapshot {
            t: 1.0,
            left_mm: 0.0,
            right_mm: 0.0,
        };
        let b = EncoderSnapshot {
            t: 1.1,
            left_mm: 15.2,
            right_mm: -3.0,
        };
        let r = wheel_speeds(&a, &b, 2.5332);
        assert!((r.left - 60.0 * 2.5332).abs() < 1e-9, "{}", r.left);
        assert!((r.right + 12.0 * 2.5332).abs() < 1e-9, "{}", r.right);
        let exact = wheel_speeds(&a, &b, 0.0);
        assert!((exact.left - 152.0).abs() < 1e-9);
    }
}
