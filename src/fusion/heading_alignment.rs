//! The rotation between the dead-reckoning frame and the datum frame, observed from the GPS track.
//!
//! Between two fixes that anchored the global pose, the GPS displacement is the dead-reckoned displacement turned by
//! that rotation, delta, up to both tracks' errors. A *stretch* runs from one anchored fix (its start) through the
//! following ones; at each, once the stretch is `gps.align_min_distance_m` long, the bearing of the GPS displacement
//! since the start minus the bearing of the dead-reckoned one observes delta. The observation's variance is the two
//! fixes' variances over the baseline's length squared (the error across the baseline turns its bearing), plus a
//! third of the heading variance the dead reckoning added along the stretch (the dead-reckoned displacement points
//! along the stretch's mean heading, delta is wanted at its end; for a random walk their difference has a third of
//! the walk's variance).
//!
//! All the observations of one stretch share its start, so they are not independent: the longest says all the
//! shorter ones do. Each fix therefore recomputes delta from the estimate the stretch started with and the current
//! observation alone, replacing what the previous fix of the stretch gave. The baseline grows and the observation's
//! variance falls as 1/length² until the dead reckoning's drift along the stretch outweighs what the length gains;
//! then the stretch closes, its estimate becomes the start of the next one, and the next stretch begins at that fix.
//! Consecutive stretches share only their joining fix, whose error enters the two with opposite signs.

use super::config::PoseNoiseConfig;
use super::dead_reckoning::{turn_variance, Step, StepHeading};
use super::odometry::heading_of;
use nalgebra::Vector2;
use p2os::odometry::wrap_angle;

/// Where an anchored fix put the robot, in both frames.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackPoint {
    /// The fix, in the datum frame, metres.
    pub gps: Vector2<f64>,
    /// The dead-reckoned position at the fix's time, in the dead-reckoning frame, metres.
    pub local: Vector2<f64>,
    /// The dead-reckoned heading at the fix's time, radians.
    pub theta: f64,
    /// The fix's 1-sigma per axis, metres.
    pub sigma: f64,
}

/// An estimate of the rotation from the dead-reckoning frame to the datum frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rotation {
    /// radians
    pub delta: f64,
    /// rad^2
    pub var: f64,
}

/// What one fix says about the rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HeadingUpdate {
    /// The stretch is still too short (or has just begun).
    None,
    /// The rotation from the stretch's start estimate and its observation at this fix; `observed` is the
    /// observation itself, over `baseline_m`.
    Estimate {
        rotation: Rotation,
        observed: Rotation,
        baseline_m: f64,
    },
    /// The observation lay farther than the gate from the stretch's start estimate.
    Rejected { innovation: f64, sigma: f64 },
}

#[derive(Clone, Copy, Debug)]
struct Stretch {
    start: TrackPoint,
    /// the rotation's estimate when the stretch began
    prior: Rotation,
    /// heading variance the dead reckoning added since, rad^2
    drift_var: f64,
    gyro_time: f64,
    /// the variance of the stretch's last observation, rad^2
    last_var: f64,
    rejected_in_a_row: u32,
}

/// The stretch being measured.
#[derive(Clone, Debug, Default)]
pub struct HeadingAlignment {
    stretch: Option<Stretch>,
}

/// Consecutive rejected observations after which the stretch starts again at the current fix: its start is the
/// likelier culprit (a fix off by multipath that still passed the position gate).
const REJECTIONS_BEFORE_RESTART: u32 = 3;

impl HeadingAlignment {
    /// One dead-reckoning step: the stretch's heading drift grows by what the step adds to the heading's variance.
    pub fn on_step(&mut self, step: &Step, noise: &PoseNoiseConfig) {
        if let Some(s) = &mut self.stretch {
            s.drift_var += turn_variance(step, noise, s.gyro_time);
            if step.heading == StepHeading::Gyro {
                s.gyro_time += step.dt;
            }
        }
    }

    /// GPS was lost: the next anchored fix starts a new stretch.
    pub fn restart(&mut self) {
        self.stretch = None;
    }

    /// One fix that anchored the global pose, with the rotation's current estimate (of infinite variance when
    /// nothing is known of it: the first estimate is then the observation, ungated). `max_turn`, radians: a stretch
    /// whose dead-reckoned heading changed by more starts again at this fix (the first alignment, which no prior
    /// can check, takes straight stretches only; later ones take turns and all). `gate_sigmas`: an observation
    /// farther than this many combined sigmas from the stretch's start estimate is rejected.
    pub fn on_fix(
        &mut self,
        here: TrackPoint,
        current: Rotation,
        min_distance_m: f64,
        max_turn: Option<f64>,
        gate_sigmas: f64,
    ) -> HeadingUpdate {
        let Some(s) = &mut self.stretch else {
            self.begin(here, current);
            return HeadingUpdate::None;
        };
        if max_turn.is_some_and(|max| (here.theta - s.start.theta).abs() > max) {
            self.begin(here, current);
            return HeadingUpdate::None;
        }
        let d_gps = here.gps - s.start.gps;
        let d_local = here.local - s.start.local;
        if d_gps.norm() < min_distance_m || d_local.norm() < 0.5 * min_distance_m {
            return HeadingUpdate::None;
        }
        let observed = Rotation {
            delta: wrap_angle(heading_of(d_gps.x, d_gps.y) - heading_of(d_local.x, d_local.y)),
            var: (s.start.sigma.powi(2) + here.sigma.powi(2)) / d_gps.norm_squared() + s.drift_var / 3.0,
        };
        if s.prior.var.is_infinite() {
            // Nothing known before this stretch: the observation is the estimate, and the next stretch starts from
            // it here.
            self.begin(here, observed);
            return HeadingUpdate::Estimate {
                rotation: observed,
                observed,
                baseline_m: d_gps.norm(),
            };
        }
        let prior_var = s.prior.var + s.drift_var;
        let innovation = wrap_angle(observed.delta - s.prior.delta);
        let total = prior_var + observed.var;
        if innovation * innovation > gate_sigmas * gate_sigmas * total {
            s.rejected_in_a_row += 1;
            let sigma = total.sqrt();
            if s.rejected_in_a_row >= REJECTIONS_BEFORE_RESTART {
                self.begin(here, current);
            }
            return HeadingUpdate::Rejected { innovation, sigma };
        }
        s.rejected_in_a_row = 0;
        let gain = prior_var / total;
        let rotation = Rotation {
            delta: s.prior.delta + gain * innovation,
            var: (1.0 - gain) * prior_var,
        };
        // The longer baseline no longer pays for the drift along it: this stretch has said what it can.
        let closes = observed.var >= s.last_var;
        s.last_var = observed.var;
        if closes {
            self.begin(here, rotation);
        }
        HeadingUpdate::Estimate {
            rotation,
            observed,
            baseline_m: d_gps.norm(),
        }
    }

    fn begin(&mut self, start: TrackPoint, prior: Rotation) {
        self.stretch = Some(Stretch {
            start,
            prior,
            drift_var: 0.0,
            gyro_time: 0.0,
            last_var: f64::INFINITY,
            rejected_in_a_row: 0,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation2;

    fn point(gps: Vector2<f64>, local: Vector2<f64>) -> TrackPoint {
        TrackPoint {
            gps,
            local,
            theta: 0.0,
            sigma: 0.8,
        }
    }

    const NONE_KNOWN: Rotation = Rotation {
        delta: 0.0,
        var: f64::INFINITY,
    };

    fn gyro_step() -> Step {
        Step {
            distance: 0.04,
            turn: 0.0,
            dt: 0.1,
            heading: StepHeading::Gyro,
            bias_var: 0.0,
        }
    }

    #[test]
    fn a_stretch_observes_the_rotation_with_the_fixes_variance_over_its_length() {
        let delta = 0.3;
        let turn = Rotation2::new(delta);
        let mut a = HeadingAlignment::default();
        let local = |y: f64| Vector2::new(0.0, y);
        let fix = |a: &mut HeadingAlignment, y: f64, current| {
            a.on_fix(point(turn * local(y), local(y)), current, 10.0, None, 3.0)
        };
        assert_eq!(fix(&mut a, 0.0, NONE_KNOWN), HeadingUpdate::None);
        // Too short yet.
        assert_eq!(fix(&mut a, 6.0, NONE_KNOWN), HeadingUpdate::None);
        let noise = PoseNoiseConfig::default();
        for _ in 0..200 {
            a.on_step(&gyro_step(), &noise);
        }
        let HeadingUpdate::Estimate {
            rotation,
            observed,
            baseline_m,
        } = fix(&mut a, 20.0, NONE_KNOWN)
        else {
            panic!()
        };
        assert!((observed.delta - delta).abs() < 1e-12, "{observed:?}");
        assert!((baseline_m - 20.0).abs() < 1e-12);
        let drift = noise.gyro_heading_sigma_per_sqrt_s.powi(2) * 20.0;
        assert!(
            (observed.var - (2.0 * 0.64 / 400.0 + drift / 3.0)).abs() < 1e-12,
            "{}",
            observed.var
        );
        // Nothing known before: the estimate is the observation.
        assert_eq!(rotation, observed);
        // The next stretch starts there, from that estimate: 10 m on, an estimate from it and the new observation;
        // 20 m on, from the same start, a longer baseline and a smaller variance, replacing the last estimate.
        let HeadingUpdate::Estimate {
            rotation: r30,
            observed: o30,
            ..
        } = fix(&mut a, 30.0, rotation)
        else {
            panic!()
        };
        assert!((o30.var - 2.0 * 0.64 / 100.0).abs() < 1e-12, "{}", o30.var);
        assert!((r30.var - rotation.var * o30.var / (rotation.var + o30.var)).abs() < 1e-12);
        let HeadingUpdate::Estimate {
            rotation: r40,
            observed: o40,
            ..
        } = fix(&mut a, 40.0, r30)
        else {
            panic!()
        };
        assert!(o40.var < o30.var && r40.var < r30.var, "{o40:?} {r40:?}");
        assert!((r40.var - rotation.var * o40.var / (rotation.var + o40.var)).abs() < 1e-12);
    }

    #[test]
    fn the_stretch_closes_when_its_drift_outweighs_its_length() {
        let mut a = HeadingAlignment::default();
        let noise = PoseNoiseConfig::default();
        let mut y = 0.0;
        let mut closed_at = None;
        let known = Rotation { delta: 0.0, var: 1e-3 };
        a.on_fix(point(Vector2::zeros(), Vector2::zeros()), known, 10.0, None, 3.0);
        for k in 0..2000 {
            for _ in 0..10 {
                a.on_step(&gyro_step(), &noise);
            }
            y += 0.4;
            let before = a.stretch.unwrap().start;
            a.on_fix(
                point(Vector2::new(0.0, y), Vector2::new(0.0, y)),
                known,
                10.0,
                None,
                3.0,
            );
            if a.stretch.unwrap().start != before {
                closed_at = Some(k);
                break;
            }
        }
        // 4 sigma^2 / d^3 against the gyro walk's 0.002^2 rad^2/s at 0.4 m/s, a third of it: about 90 m.
        let d = 0.4 * (closed_at.unwrap() + 1) as f64;
        assert!((60.0..130.0).contains(&d), "closed after {d} m");
    }

    #[test]
    fn an_observation_outside_the_gate_is_rejected_and_three_restart_the_stretch() {
        let mut a = HeadingAlignment::default();
        let known = Rotation { delta: 0.0, var: 1e-4 };
        a.on_fix(point(Vector2::zeros(), Vector2::zeros()), known, 10.0, None, 3.0);
        // The GPS track 20 degrees off the dead-reckoned one: far outside 3 sigma of a 0.6 degree estimate.
        let off = Rotation2::new(20f64.to_radians());
        for k in 1..=3 {
            let y = 10.0 + k as f64;
            let u = a.on_fix(
                point(off * Vector2::new(0.0, y), Vector2::new(0.0, y)),
                known,
                10.0,
                None,
                3.0,
            );
            assert!(matches!(u, HeadingUpdate::Rejected { .. }), "{u:?}");
        }
        assert_eq!(a.stretch.unwrap().start.local, Vector2::new(0.0, 13.0));
    }

    #[test]
    fn the_first_alignment_takes_straight_stretches_only() {
        let mut a = HeadingAlignment::default();
        let max_turn = Some(10f64.to_radians());
        a.on_fix(
            point(Vector2::zeros(), Vector2::zeros()),
            NONE_KNOWN,
            10.0,
            max_turn,
            3.0,
        );
        let turned = TrackPoint {
            theta: 0.5,
            ..point(Vector2::new(0.0, 15.0), Vector2::new(0.0, 15.0))
        };
        // The turn restarts the stretch at the turned fix ...
        assert_eq!(a.on_fix(turned, NONE_KNOWN, 10.0, max_turn, 3.0), HeadingUpdate::None);
        let on = TrackPoint {
            theta: 0.5,
            ..point(Vector2::new(0.0, 27.0), Vector2::new(0.0, 27.0))
        };
        // ... so 12 m later it observes, from there.
        let HeadingUpdate::Estimate { baseline_m, .. } = a.on_fix(on, NONE_KNOWN, 10.0, max_turn, 3.0) else {
            panic!()
        };
        assert!((baseline_m - 12.0).abs() < 1e-12);
        // A stretch with a turn in it still observes the rotation once the frame is aligned.
        let mut a = HeadingAlignment::default();
        a.on_fix(point(Vector2::zeros(), Vector2::zeros()), NONE_KNOWN, 10.0, None, 3.0);
        assert!(matches!(
            a.on_fix(turned, NONE_KNOWN, 10.0, None, 3.0),
            HeadingUpdate::Estimate { .. }
        ));
    }
}
