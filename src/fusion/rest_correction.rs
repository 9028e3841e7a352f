//! The stretch driven since the gyro bias was last measured at rest, integrated again once a rest measures it.
//!
//! A robot that drives off at once runs its gyro heading on a bias known only as well as the wheels' yaw rate on
//! straights tells it (about 0.2 deg/s after a few minutes in the emulated world, docs/estimator.md), and that
//! error, held for minutes, turns the heading by tens of degrees. The next rest measures the bias to a few
//! thousandths of a deg/s. The bias wanders slowly, so the rest's value is also the best estimate of the bias over
//! the stretch before it: every gyro step since the previous rest is turned by the difference between that value
//! and the one it used, and the pose and its covariance are integrated again over the same steps. The robot stands
//! still meanwhile, so the pose moves once, at rest, to where the corrected heading says the robot drove.
//!
//! The stretch kept is at most `gyro.rest_correction_max_s` long: older steps are folded into the stretch's start
//! as they were integrated, and only the later ones are corrected. Deterministic like the rest of the estimator:
//! the same measurements give the same correction, bit for bit.

use super::config::PoseNoiseConfig;
use super::dead_reckoning::{CovariantPose, Step, StepHeading};
use std::collections::VecDeque;

/// One integration step as it was taken.
#[derive(Clone, Copy, Debug, PartialEq)]
struct TakenStep {
    /// the step's end, seconds
    t: f64,
    step: Step,
    /// the bias the step's gyro rate was corrected with, rad/s (0 without the gyro)
    bias: f64,
}

/// The steps since the last rest, and the poses they started from.
#[derive(Clone, Debug, Default)]
pub struct RestCorrection {
    local_start: CovariantPose,
    /// The global pose at the stretch's start, while GPS has not touched it since (`revision` unchanged).
    global_start: Option<(CovariantPose, u64)>,
    steps: VecDeque<TakenStep>,
}

impl RestCorrection {
    /// Starts a stretch at these poses (`global` with the GPS switch's revision of it).
    pub fn start(&mut self, local: &CovariantPose, global: Option<(&CovariantPose, u64)>) {
        self.local_start = *local;
        self.global_start = global.map(|(g, revision)| (*g, revision));
        self.steps.clear();
    }

    /// One step just integrated, at time `t`, with the bias its gyro rate was corrected by (rad/s). Steps older
    /// than `max_s` before `t` are folded into the start.
    pub fn on_step(&mut self, t: f64, step: &Step, bias: f64, max_s: f64, noise: &PoseNoiseConfig) {
        self.steps.push_back(TakenStep { t, step: *step, bias });
        while let Some(old) = self.steps.front().copied() {
            if t - old.t <= max_s {
                break;
            }
            self.steps.pop_front();
            self.local_start.advance(&old.step, noise);
            if let Some((g, _)) = &mut self.global_start {
                g.advance(&old.step, noise);
            }
        }
    }

    /// Steps held.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// The stretch integrated again with the bias `bias` (rad/s) measured at a rest at time `t_rest`, whose
    /// variance is `bias_var` ((rad/s)^2) and which wanders by `walk_var` ((rad/s)^2 per second): each gyro step's
    /// turn is corrected by the difference between the bias it used and this one, and its bias variance is this
    /// one's plus the walk between the step and the rest. Returns the corrected local pose and, when GPS has not
    /// touched the global pose since the stretch began (`revision`), the corrected global pose.
    pub fn corrected(
        &self,
        bias: f64,
        bias_var: f64,
        walk_var: f64,
        t_rest: f64,
        revision: u64,
        noise: &PoseNoiseConfig,
    ) -> (CovariantPose, Option<CovariantPose>, usize) {
        let mut local = self.local_start;
        let mut global = self.global_start.filter(|&(_, r)| r == revision).map(|(g, _)| g);
        let mut corrected = 0;
        for taken in &self.steps {
            let mut step = taken.step;
            if step.heading == StepHeading::Gyro {
                step.turn -= (bias - taken.bias) * step.dt;
                step.bias_var = bias_var + walk_var * (t_rest - taken.t).max(0.0);
                corrected += 1;
            }
            local.advance(&step, noise);
            if let Some(g) = &mut global {
                g.advance(&step, noise);
            }
        }
        (local, global, corrected)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gyro_step(turn: f64) -> Step {
        Step {
            distance: 0.004,
            turn,
            dt: 0.01,
            heading: StepHeading::Gyro,
            bias_var: 1e-4,
        }
    }

    #[test]
    fn a_stretch_driven_on_a_wrong_bias_is_turned_back_by_the_difference() {
        let noise = PoseNoiseConfig::default();
        let mut c = RestCorrection::default();
        let mut pose = CovariantPose::default();
        c.start(&pose, None);
        // 100 s straight ahead by the truth, integrated with a bias 0.01 rad/s too low: the heading turned by
        // 0.01 rad/s.
        for k in 0..10_000 {
            let step = gyro_step(0.01 * 0.01);
            pose.advance(&step, &noise);
            c.on_step(k as f64 * 0.01, &step, 0.02, 1000.0, &noise);
        }
        assert!((pose.pose.theta - 1.0).abs() < 1e-9);
        let (local, global, steps) = c.corrected(0.03, 1e-8, 0.0, 100.0, 0, &noise);
        assert_eq!((global, steps), (None, 10_000));
        assert!(local.pose.theta.abs() < 1e-9, "{}", local.pose.theta);
        assert!(
            local.pose.x.abs() < 1e-9 && (local.pose.y - 40.0).abs() < 1e-9,
            "{:?}",
            local.pose
        );
        // The heading's variance is the corrected bias's, far below what the wrong one gave.
        assert!(
            local.cov[(2, 2)] < 0.01 * pose.cov[(2, 2)],
            "{} vs {}",
            local.cov[(2, 2)],
            pose.cov[(2, 2)]
        );
    }

    #[test]
    fn steps_beyond_the_kept_stretch_stay_as_they_were() {
        let noise = PoseNoiseConfig::default();
        let mut c = RestCorrection::default();
        let mut pose = CovariantPose::default();
        let global = CovariantPose::default();
        c.start(&pose, Some((&global, 3)));
        for k in 0..2_000 {
            let step = gyro_step(0.0);
            pose.advance(&step, &noise);
            c.on_step(k as f64 * 0.01, &step, 0.0, 10.0, &noise);
        }
        // 10 s kept: the steps whose end lies within 10 s of the last's (1000 or 1001, as the times round).
        assert!((1_000..=1_001).contains(&c.len()), "{}", c.len());
        let (local, g, steps) = c.corrected(0.0, 1e-4, 0.0, 20.0, 3, &noise);
        assert_eq!(steps, c.len());
        assert_eq!(local.pose, pose.pose);
        assert_eq!(g.unwrap().pose, pose.pose);
        // GPS touched the global pose since: it is left alone.
        assert_eq!(c.corrected(0.0, 1e-4, 0.0, 20.0, 4, &noise).1, None);
        // A correction now turns the last 10 s only: 0.1 rad/s over them.
        let (local, ..) = c.corrected(-0.1, 1e-8, 0.0, 20.0, 3, &noise);
        assert!((local.pose.theta - 1.0).abs() < 0.011, "{}", local.pose.theta);
    }
}
