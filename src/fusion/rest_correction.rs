//! The stretch driven since the gyro bias was last measured at rest, integrated again once a rest measures it.
//!
//! A robot that drives off at once runs its gyro heading on a bias known only as well as the wheels' yaw rate on
//! straights tells it (about 0.2 deg/s after a few minutes in the emulated world, docs/estimator.md), and that
//! error, held for minutes, turns the heading by tens of degrees. The next rest measures the bias to a few
//! thousandths of a deg/s. The bias wanders slowly, so the rest's value is also the best estimate of the bias over
//! the stretch before it: every gyro step since the previous rest is turned by the difference between that value
//! and the one it used, and the pose and its covariance are integrated again over the same steps.
//!
//! The stretch can hold 900 s of 100 Hz steps, too many for one turn of the fusion task, so the integration again is
//! a job of at most [`STEPS_PER_INPUT`] steps per measurement: 90 000 steps take 45 measurements, under half a
//! second of gyro samples, while the robot still stands. Steps taken meanwhile are kept, and once the job has
//! reached the rest they are integrated again from its end (there are as many of them as measurements the job
//! took). A rest while a job runs is not corrected on its own: its stretch is one job long and simply continues
//! into the next one.
//!
//! Which poses it corrects: the global pose, while GPS has not anchored or turned it since the stretch began (once
//! GPS has, the GPS track is what corrects it), and the local pose only when asked (`gyro.rest_correction_local`):
//! the local pose is what ROS publishes as `odom`, which must stay continuous, and this correction moves it, once,
//! by metres.
//!
//! The stretch kept is at most `gyro.rest_correction_max_s` long: older steps are folded into the stretch's start
//! as they were integrated, and only the later ones are corrected. Deterministic like the rest of the estimator:
//! the same measurements give the same correction, bit for bit.

use super::config::PoseNoiseConfig;
use super::dead_reckoning::{CovariantPose, Step, StepHeading};
use std::collections::VecDeque;

/// Steps integrated again per measurement handled: about 0.1 ms of work, and 900 s of 100 Hz steps in 45
/// measurements.
pub const STEPS_PER_INPUT: usize = 2000;

/// One integration step as it was taken.
#[derive(Clone, Copy, Debug, PartialEq)]
struct TakenStep {
    /// the step's end, seconds
    t: f64,
    step: Step,
    /// the bias the step's gyro rate was corrected with, rad/s (0 without the gyro)
    bias: f64,
}

/// What a rest measured: the bias (rad/s) and its variance ((rad/s)^2) at time `t`, and how fast the bias wanders
/// ((rad/s)^2 per second).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RestBias {
    pub bias: f64,
    pub bias_var: f64,
    pub walk_var: f64,
    pub t: f64,
}

/// The poses the stretch was integrated again into, moved on by the steps taken since the rest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corrected {
    /// the local pose, when the correction was asked to move it
    pub local: Option<CovariantPose>,
    /// the global pose, when GPS has not touched it since the stretch began
    pub global: Option<CovariantPose>,
    /// gyro steps whose turn was corrected
    pub steps: usize,
}

/// A stretch being integrated again.
#[derive(Clone, Debug)]
struct Job {
    rest: RestBias,
    /// the stretch's steps not yet integrated again, oldest first
    steps: VecDeque<TakenStep>,
    local: Option<CovariantPose>,
    /// with the GPS switch's revision of the global pose it started from
    global: Option<(CovariantPose, u64)>,
    corrected: usize,
}

/// The steps since the last rest, and the poses they started from.
#[derive(Clone, Debug, Default)]
pub struct RestCorrection {
    local_start: CovariantPose,
    /// The global pose at the stretch's start, while GPS has not touched it since (`revision` unchanged).
    global_start: Option<(CovariantPose, u64)>,
    steps: VecDeque<TakenStep>,
    job: Option<Job>,
}

impl RestCorrection {
    /// Starts a stretch at these poses (`global` with the GPS switch's revision of it).
    pub fn start(&mut self, local: &CovariantPose, global: Option<(&CovariantPose, u64)>) {
        self.local_start = *local;
        self.global_start = global.map(|(g, revision)| (*g, revision));
        self.steps.clear();
    }

    /// One step just integrated, at time `t`, with the bias its gyro rate was corrected by (rad/s). Steps older
    /// than `max_s` before `t` are folded into the start (not while a job runs: the start is the job's result).
    pub fn on_step(&mut self, t: f64, step: &Step, bias: f64, max_s: f64, noise: &PoseNoiseConfig) {
        self.steps.push_back(TakenStep { t, step: *step, bias });
        if self.job.is_some() {
            return;
        }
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

    /// Steps held in the current stretch.
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// Whether a stretch is being integrated again.
    pub fn running(&self) -> bool {
        self.job.is_some()
    }

    /// A rest measured the bias: the stretch since the previous rest becomes a job that [`RestCorrection::advance`]
    /// works through, correcting the local pose if `correct_local` and the global one if GPS has not touched it
    /// since the stretch began (`global_now`'s revision is the stretch start's), and a new stretch starts at the
    /// poses now (`local_now`, `global_now`), the corrected ones replacing them once the job is done. Returns false
    /// (and does nothing) while a job runs, or when there is nothing to correct.
    pub fn on_rest(
        &mut self,
        rest: RestBias,
        correct_local: bool,
        local_now: &CovariantPose,
        global_now: (&CovariantPose, u64),
    ) -> bool {
        if self.job.is_some() {
            return false;
        }
        let (_, revision) = global_now;
        let global = self.global_start.filter(|&(_, r)| r == revision);
        let job = Job {
            rest,
            steps: std::mem::take(&mut self.steps),
            local: correct_local.then_some(self.local_start),
            global,
            corrected: 0,
        };
        self.start(local_now, Some(global_now));
        let worth = !job.steps.is_empty() && (job.local.is_some() || job.global.is_some());
        if worth {
            self.job = Some(job);
        }
        worth
    }

    /// Works on the job for at most `budget` steps. `revision` is the GPS switch's revision of the global pose now:
    /// a global pose GPS has changed since the job's stretch began is left to GPS. Returns the corrected poses, moved
    /// on by the steps taken since the rest, once the job is done.
    pub fn advance(&mut self, budget: usize, revision: u64, noise: &PoseNoiseConfig) -> Option<Corrected> {
        let job = self.job.as_mut()?;
        if job.global.is_some_and(|(_, r)| r != revision) {
            job.global = None;
        }
        if job.local.is_none() && job.global.is_none() {
            self.job = None;
            return None;
        }
        for _ in 0..budget {
            let Some(taken) = job.steps.pop_front() else { break };
            let mut step = taken.step;
            if step.heading == StepHeading::Gyro {
                step.turn -= (job.rest.bias - taken.bias) * step.dt;
                step.bias_var = job.rest.bias_var + job.rest.walk_var * (job.rest.t - taken.t).max(0.0);
                job.corrected += 1;
            }
            if let Some(l) = &mut job.local {
                l.advance(&step, noise);
            }
            if let Some((g, _)) = &mut job.global {
                g.advance(&step, noise);
            }
        }
        if !job.steps.is_empty() {
            return None;
        }
        let job = self.job.take().expect("job checked above");
        let since_rest = |start: &CovariantPose| {
            let mut pose = *start;
            pose.restart_bias_time();
            let at_rest = pose;
            for taken in &self.steps {
                pose.advance(&taken.step, noise);
            }
            (at_rest, pose)
        };
        let local = job.local.map(|l| since_rest(&l));
        let global = job.global.map(|(g, r)| (since_rest(&g), r));
        if let Some((at_rest, _)) = local {
            self.local_start = at_rest;
        }
        if let Some(((at_rest, _), r)) = global {
            self.global_start = Some((at_rest, r));
        }
        Some(Corrected {
            local: local.map(|(_, now)| now),
            global: global.map(|((_, now), _)| now),
            steps: job.corrected,
        })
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

    fn rest(bias: f64, t: f64) -> RestBias {
        RestBias {
            bias,
            bias_var: 1e-8,
            walk_var: 0.0,
            t,
        }
    }

    /// Runs the job to its end, counting the calls it took.
    fn finish(c: &mut RestCorrection, revision: u64, noise: &PoseNoiseConfig) -> (Option<Corrected>, usize) {
        let mut calls = 0;
        while c.running() {
            calls += 1;
            if let Some(done) = c.advance(STEPS_PER_INPUT, revision, noise) {
                return (Some(done), calls);
            }
        }
        (None, calls)
    }

    #[test]
    fn a_stretch_driven_on_a_wrong_bias_is_turned_back_a_bounded_number_of_steps_per_call() {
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
        assert!(c.on_rest(rest(0.03, 100.0), true, &pose, (&pose, 0)));
        // One call does at most STEPS_PER_INPUT steps: 10 000 steps take five.
        assert_eq!(c.advance(STEPS_PER_INPUT, 0, &noise), None);
        let (done, calls) = finish(&mut c, 0, &noise);
        assert_eq!(calls, 4);
        let done = done.unwrap();
        // The global pose started without GPS (None): only the local one was asked for.
        assert_eq!((done.global, done.steps), (None, 10_000));
        let local = done.local.unwrap();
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
    fn the_local_pose_is_left_alone_unless_asked_and_steps_taken_during_the_job_follow_the_corrected_end() {
        let noise = PoseNoiseConfig::default();
        let mut c = RestCorrection::default();
        let mut pose = CovariantPose::default();
        c.start(&pose, Some((&pose, 7)));
        for k in 0..5_000 {
            let step = gyro_step(0.01 * 0.01);
            pose.advance(&step, &noise);
            c.on_step(k as f64 * 0.01, &step, 0.0, 1000.0, &noise);
        }
        assert!(c.on_rest(rest(0.01, 50.0), false, &pose, (&pose, 7)));
        // A rest while the job runs is not corrected on its own.
        assert!(!c.on_rest(rest(0.01, 50.0), false, &pose, (&pose, 7)));
        // Two steps straight ahead (by the corrected heading) while the job runs.
        let ahead = Step {
            turn: 0.0,
            distance: 1.0,
            ..gyro_step(0.0)
        };
        let mut done = None;
        for k in 0..2 {
            pose.advance(&ahead, &noise);
            c.on_step(50.0 + 0.01 * (k + 1) as f64, &ahead, 0.01, 1000.0, &noise);
            done = c.advance(STEPS_PER_INPUT, 7, &noise);
        }
        let rest_left = c.advance(STEPS_PER_INPUT, 7, &noise).or(done).unwrap();
        assert_eq!(rest_left.local, None);
        let global = rest_left.global.unwrap();
        // Heading 0 after the correction, so the two metres went along +y.
        assert!(global.pose.theta.abs() < 1e-9, "{}", global.pose.theta);
        assert!(
            (global.pose.y - 22.0).abs() < 1e-6 && global.pose.x.abs() < 1e-9,
            "{:?}",
            global.pose
        );
    }

    #[test]
    fn a_global_pose_gps_changed_meanwhile_is_left_to_gps() {
        let noise = PoseNoiseConfig::default();
        let mut c = RestCorrection::default();
        let pose = CovariantPose::default();
        c.start(&pose, Some((&pose, 3)));
        for k in 0..3_000 {
            c.on_step(k as f64 * 0.01, &gyro_step(0.0), 0.0, 1000.0, &noise);
        }
        // GPS anchored the pose before the rest: no job.
        assert!(!c.on_rest(rest(0.1, 30.0), false, &pose, (&pose, 4)));
        for k in 0..3_000 {
            c.on_step(30.0 + k as f64 * 0.01, &gyro_step(0.0), 0.0, 1000.0, &noise);
        }
        // ... or while the job runs: it stops.
        assert!(c.on_rest(rest(0.1, 60.0), false, &pose, (&pose, 4)));
        assert_eq!(c.advance(STEPS_PER_INPUT, 5, &noise), None);
        assert!(!c.running());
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
        let kept = c.len();
        assert!((1_000..=1_001).contains(&kept), "{kept}");
        // A correction now turns the last 10 s only: 0.1 rad/s over them.
        assert!(c.on_rest(rest(-0.1, 20.0), true, &pose, (&pose, 3)));
        let (done, _) = finish(&mut c, 3, &noise);
        let done = done.unwrap();
        assert_eq!(done.steps, kept);
        let (local, global) = (done.local.unwrap(), done.global.unwrap());
        assert_eq!(local.pose, global.pose);
        assert!((local.pose.theta - 1.0).abs() < 0.011, "{}", local.pose.theta);
    }
}
