//! A scripted trajectory: the robot's TRUE motion as a list of segments, each starting and ending at rest with
//! trapezoidal speed profiles (the robot accelerates at a bounded rate, it does not jump to speed).

use serde::{Deserialize, Serialize};

/// One piece of a scripted trajectory. Angles are true angles (what a protractor on the floor measures),
/// counter-clockwise positive.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Segment {
    /// Drive straight for `distance` metres at up to `speed` m/s (a negative distance backs up).
    Straight { distance: f64, speed: f64 },
    /// Turn in place by `angle` degrees at up to `rate` deg/s.
    Turn { angle: f64, rate: f64 },
    /// Drive along a circular arc of `radius` metres, turning by `angle` degrees (positive = to the left), at up to
    /// `speed` m/s.
    Arc { radius: f64, angle: f64, speed: f64 },
    /// Stand still for `seconds`.
    Wait { seconds: f64 },
}

/// Accelerations the scripted robot respects.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProfileLimits {
    /// m/s^2
    pub accel: f64,
    /// deg/s^2
    pub rot_accel: f64,
}

impl Default for ProfileLimits {
    /// Gentle values within a Pioneer AT's defaults (ARIA: 300 mm/s^2, 100 deg/s^2).
    fn default() -> Self {
        ProfileLimits {
            accel: 0.3,
            rot_accel: 60.0,
        }
    }
}

/// A trapezoidal (or, when too short to reach the peak, triangular) rate profile covering `length` at up to
/// `peak`, accelerating and braking at `accel`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Trapezoid {
    peak: f64,
    accel: f64,
    ramp: f64,
    total: f64,
}

impl Trapezoid {
    fn new(length: f64, peak: f64, accel: f64) -> Trapezoid {
        let length = length.abs();
        let peak = peak.abs().max(1e-9);
        let accel = accel.abs().max(1e-9);
        if length == 0.0 {
            return Trapezoid {
                peak,
                accel,
                ramp: 0.0,
                total: 0.0,
            };
        }
        let ramp_full = peak / accel;
        if accel * ramp_full * ramp_full >= length {
            // Triangular: never reaches the peak.
            let ramp = (length / accel).sqrt();
            Trapezoid {
                peak: accel * ramp,
                accel,
                ramp,
                total: 2.0 * ramp,
            }
        } else {
            let cruise = (length - accel * ramp_full * ramp_full) / peak;
            Trapezoid {
                peak,
                accel,
                ramp: ramp_full,
                total: 2.0 * ramp_full + cruise,
            }
        }
    }

    /// Rate magnitude at time `tau` into the profile.
    fn rate(&self, tau: f64) -> f64 {
        if tau <= 0.0 || tau >= self.total {
            0.0
        } else if tau < self.ramp {
            self.accel * tau
        } else if tau > self.total - self.ramp {
            self.accel * (self.total - tau)
        } else {
            self.peak
        }
    }

    /// Covered length (magnitude) at time `tau` into the profile, exact for the piecewise-linear rate.
    fn covered(&self, tau: f64) -> f64 {
        let tau = tau.clamp(0.0, self.total);
        let r = self.ramp;
        if tau < r {
            0.5 * self.accel * tau * tau
        } else if tau <= self.total - r {
            0.5 * self.accel * r * r + self.peak * (tau - r)
        } else {
            let rest = self.total - tau;
            let whole = self.accel * r * r + self.peak * (self.total - 2.0 * r);
            whole - 0.5 * self.accel * rest * rest
        }
    }
}

impl Segment {
    fn profile(&self, limits: &ProfileLimits) -> (Trapezoid, f64) {
        match *self {
            Segment::Straight { distance, speed } => (Trapezoid::new(distance, speed, limits.accel), distance.signum()),
            Segment::Turn { angle, rate } => (Trapezoid::new(angle, rate, limits.rot_accel), angle.signum()),
            Segment::Arc { radius, angle, speed } => {
                let length = radius.abs() * angle.to_radians().abs();
                (Trapezoid::new(length, speed, limits.accel), 1.0)
            }
            Segment::Wait { seconds } => (
                Trapezoid {
                    peak: 0.0,
                    accel: 0.0,
                    ramp: 0.0,
                    total: seconds.max(0.0),
                },
                0.0,
            ),
        }
    }

    /// How long the segment takes under `limits`, seconds.
    pub fn duration(&self, limits: &ProfileLimits) -> f64 {
        self.profile(limits).0.total
    }

    /// The true forward speed (m/s) and yaw rate (rad/s) at time `tau` into the segment.
    pub fn rates_at(&self, tau: f64, limits: &ProfileLimits) -> (f64, f64) {
        let (p, sign) = self.profile(limits);
        match *self {
            Segment::Straight { .. } => (sign * p.rate(tau), 0.0),
            Segment::Turn { .. } => (0.0, sign * p.rate(tau).to_radians()),
            Segment::Arc { radius, angle, .. } => {
                let v = p.rate(tau);
                let w = if radius.abs() > 0.0 { v / radius.abs() } else { 0.0 };
                (v, angle.signum() * w)
            }
            Segment::Wait { .. } => (0.0, 0.0),
        }
    }

    /// Mean forward speed (m/s) and yaw rate (rad/s) over `[tau0, tau1]`: exact increments, so integrating a step
    /// with them lands on the segment's end values regardless of step size.
    pub fn mean_rates(&self, tau0: f64, tau1: f64, limits: &ProfileLimits) -> (f64, f64) {
        let dt = tau1 - tau0;
        if dt <= 0.0 {
            return self.rates_at(tau0, limits);
        }
        let (p, sign) = self.profile(limits);
        let d = (p.covered(tau1) - p.covered(tau0)) / dt;
        match *self {
            Segment::Straight { .. } => (sign * d, 0.0),
            Segment::Turn { .. } => (0.0, sign * d.to_radians()),
            Segment::Arc { radius, angle, .. } => {
                let w = if radius.abs() > 0.0 { d / radius.abs() } else { 0.0 };
                (d, angle.signum() * w)
            }
            Segment::Wait { .. } => (0.0, 0.0),
        }
    }
}

/// Segments run one after another from t = 0.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    pub segments: Vec<Segment>,
    #[serde(default)]
    pub limits: ProfileLimits,
}

impl Trajectory {
    /// Total duration, seconds.
    pub fn duration(&self) -> f64 {
        self.segments.iter().map(|s| s.duration(&self.limits)).sum()
    }

    /// Mean true forward speed (m/s) and yaw rate (rad/s) over `[t0, t1]`, splitting across segment boundaries.
    /// Zero after the end.
    pub fn mean_rates(&self, t0: f64, t1: f64) -> (f64, f64) {
        let dt = t1 - t0;
        if dt <= 0.0 {
            return (0.0, 0.0);
        }
        let mut start = 0.0;
        let (mut dist, mut turn) = (0.0, 0.0);
        for seg in &self.segments {
            let end = start + seg.duration(&self.limits);
            let a = t0.max(start);
            let b = t1.min(end);
            if b > a {
                let (v, w) = seg.mean_rates(a - start, b - start, &self.limits);
                dist += v * (b - a);
                turn += w * (b - a);
            }
            if end >= t1 {
                break;
            }
            start = end;
        }
        (dist / dt, turn / dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_covers_its_length() {
        for (len, peak, acc) in [(2.0, 0.3, 0.3), (0.05, 0.3, 0.3), (90.0, 30.0, 60.0)] {
            let p = Trapezoid::new(len, peak, acc);
            assert!((p.covered(p.total) - len).abs() < 1e-9, "{len}");
            assert!(p.rate(p.total / 2.0) <= peak + 1e-12);
        }
    }

    #[test]
    fn mean_rates_integrate_to_segment_totals() {
        let t = Trajectory {
            segments: vec![
                Segment::Straight {
                    distance: 2.0,
                    speed: 0.3,
                },
                Segment::Turn {
                    angle: 90.0,
                    rate: 30.0,
                },
                Segment::Wait { seconds: 1.0 },
                Segment::Arc {
                    radius: 1.0,
                    angle: -90.0,
                    speed: 0.2,
                },
            ],
            limits: ProfileLimits::default(),
        };
        let dt = 0.037;
        let (mut d, mut th) = (0.0, 0.0);
        let mut tt = 0.0;
        while tt < t.duration() + 1.0 {
            let (v, w) = t.mean_rates(tt, tt + dt);
            d += v * dt;
            th += w * dt;
            tt += dt;
        }
        assert!((d - (2.0 + std::f64::consts::FRAC_PI_2)).abs() < 1e-9, "{d}");
        assert!(th.abs() < 1e-9, "{th}");
    }
}
