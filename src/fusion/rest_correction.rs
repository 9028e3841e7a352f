//! The stretch driven since the gyro bias was last measured at rest, integrated again once a rest measures it.
//!
//! A robot that drives off at once runs its gyro heading on a bias known only as well as the wheels' yaw rate on
//! straights tells it (about 0.2 deg/s after a few minutes in the emulated world, docs/estimator.md), and that
//! error, held for minutes, turns the heading by tens of degrees. The next rest measures the bias to a few
//! thousandths of a deg/s. The bias wanders slowly, so the rest's value is also the best estimate of the bias over
//! the stretch before it: every gyro step since the previous rest is turned by the difference between that value
//! and the one it used, and the pose and its covariance are integrated again over the same steps.
//!
//! Memory: the stretch is not kept step by step (at 100 Hz that is 90 000 steps for 900 s) but as one [`StepRun`]
//! per [`RUN_S`] of steps, whatever their rate: the run's displacement in the frame of its first heading, its turn,
//! and the sums that say how both move when the bias changes. A correction turns each run's start by the exact
//! correction accumulated before it, and its displacement inside the run by the first-order term: the heading
//! correction within one second is below a hundredth of a radian for any bias error under 0.5 deg/s, so what is
//! left is under a micrometre per run. The run's heading noise is added at its start, as for one step, which moves
//! the position covariance by a fraction of the run's own increment (the unit tests compare both with the
//! integration step by step).
//!
//! The integration again is a job of at most [`RUNS_PER_INPUT`] runs per measurement: the longest stretch, 900
//! runs, is one measurement's work of a few hundred microseconds. Steps taken meanwhile are kept, and once the job
//! has reached the rest they are integrated again from its end. A rest while a job runs is not corrected on its
//! own: its stretch is one job long and simply continues into the next one.
//!
//! Which poses it corrects: the global pose, while GPS has not anchored or turned it since the stretch began (once
//! GPS has, the GPS track is what corrects it), and the local pose only when asked (`gyro.rest_correction_local`):
//! the local pose is what ROS publishes as `odom`, which must stay continuous, and this correction moves it, once,
//! by metres.
//!
//! The stretch kept is at most `gyro.rest_correction_max_s` (plus the one run being filled) long: older runs are
//! folded into the stretch's start as they were integrated, and only the later ones are corrected. Deterministic
//! like the rest of the estimator: the same measurements give the same correction, bit for bit.

use super::config::PoseNoiseConfig;
use super::dead_reckoning::{turn_variance, CovariantPose, Step, StepHeading};
use nalgebra::{Matrix3, Vector3};
use std::collections::VecDeque;

/// Seconds of steps one [`StepRun`] holds: the stretch costs one run per second, driving or standing.
pub const RUN_S: f64 = 1.0;

/// Runs integrated again per measurement handled: more than the longest stretch (`rest_correction_max_s` is at
/// most 3600 s), about a microsecond of work each.
pub const RUNS_PER_INPUT: usize = 4000;

/// Consecutive integration steps folded into one: what they did to the pose and how that changes with the bias.
///
/// In the frame of the heading before the run's first step (the convention of `kinematic_step`: heading 0 along
/// +y), step k turns the heading to phi_k and moves d_k along u(phi_k) = (-sin phi_k, cos phi_k). A bias b in place
/// of the used b_k turns it by delta_k = b tau_k - B_k instead, with tau_k the gyro seconds and B_k the sum of
/// b_j dt_j up to and including step k; to first order the displacement then moves by
/// sum d_k delta_k (cos phi_k, sin phi_k) = b `p_per_bias` - `p_per_used_bias`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct StepRun {
    /// end times of the first and the last step, s
    t_first: f64,
    t_last: f64,
    /// displacement, m, and turn, rad, as taken
    p: [f64; 2],
    turn: f64,
    /// seconds of gyro steps, and the sum of their bias times duration, rad
    gyro_dt: f64,
    used_bias_turn: f64,
    /// m per rad/s, and m
    p_per_bias: [f64; 2],
    p_per_used_bias: [f64; 2],
    /// sum of the steps' along-track variance times u u^T: xx, xy, yy, m^2
    distance_var: [f64; 3],
    /// heading variance from the steps' random walk (not the bias), rad^2
    turn_var: f64,
    /// As taken, with the steps' own bias variances v_k: the covariance c of the heading's error with the bias's
    /// (`CovariantPose::gyro_time` times its bias variance) goes through the run as an affine map, c to
    /// `c_scale` c plus `c_add` (an update of the bias scales it, each gyro step of g_k seconds adds v_k g_k), and
    /// the held-bias heading variance the run adds, the sum of 2 c g_k and v_k g_k^2, is `held_c` c plus
    /// `held_free` for the c it started with (after its first step's variance, `first_var`, was taken in).
    /// `last_var` is the last gyro step's.
    c_scale: f64,
    c_add: f64,
    held_c: f64,
    held_free: f64,
    first_var: f64,
    last_var: f64,
    /// With e_k = tau_k^2 - tau_(k-1)^2: with a rest's bias variance, linear in the step's time t_k and falling
    /// towards the rest, a pose whose bias error has acted for T seconds before the run gets sum v_k (2 T g_k +
    /// e_k) (`turn_variance`; sums of t g and t e).
    t_g: f64,
    t_e: f64,
    /// seconds the run lasted, s (the shared slip's decay over it)
    dt: f64,
    /// gyro steps in the run
    gyro_steps: u32,
}

impl StepRun {
    fn new(t: f64) -> Self {
        StepRun {
            t_first: t,
            t_last: t,
            p: [0.0; 2],
            turn: 0.0,
            gyro_dt: 0.0,
            used_bias_turn: 0.0,
            p_per_bias: [0.0; 2],
            p_per_used_bias: [0.0; 2],
            distance_var: [0.0; 3],
            turn_var: 0.0,
            c_scale: 1.0,
            c_add: 0.0,
            held_c: 0.0,
            held_free: 0.0,
            first_var: 0.0,
            last_var: 0.0,
            t_g: 0.0,
            t_e: 0.0,
            dt: 0.0,
            gyro_steps: 0,
        }
    }

    /// One step ending at `t`, whose gyro rate (if any) was corrected by `bias`, rad/s.
    fn add(&mut self, t: f64, step: &Step, bias: f64, noise: &PoseNoiseConfig) {
        self.t_last = t;
        self.dt += step.dt.max(0.0);
        self.turn += step.turn;
        if step.heading == StepHeading::Gyro {
            let g = step.dt;
            let e = (self.gyro_dt + g).powi(2) - self.gyro_dt.powi(2);
            self.gyro_dt += g;
            self.used_bias_turn += bias * g;
            let v = step.bias_var;
            if self.gyro_steps == 0 {
                self.first_var = v;
            } else if v < self.last_var {
                let r = v / self.last_var;
                self.c_scale *= r;
                self.c_add *= r;
            }
            self.held_c += 2.0 * self.c_scale * g;
            self.held_free += (2.0 * self.c_add + v * g) * g;
            self.c_add += v * g;
            self.last_var = v;
            self.t_g += t * g;
            self.t_e += t * e;
            self.gyro_steps += 1;
        }
        let d = step.distance;
        let (s, c) = self.turn.sin_cos();
        self.p[0] -= d * s;
        self.p[1] += d * c;
        self.p_per_bias[0] += d * self.gyro_dt * c;
        self.p_per_bias[1] += d * self.gyro_dt * s;
        self.p_per_used_bias[0] += d * self.used_bias_turn * c;
        self.p_per_used_bias[1] += d * self.used_bias_turn * s;
        let var_d = noise.distance_sigma_per_sqrt_m.powi(2) * d.abs();
        self.distance_var[0] += var_d * s * s;
        self.distance_var[1] -= var_d * s * c;
        self.distance_var[2] += var_d * c * c;
        // The random-walk part alone: with no bias variance the held-bias term is zero.
        self.turn_var += turn_variance(&Step { bias_var: 0.0, ..*step }, noise, 0.0);
    }

    /// Advances `pose` over the run: as its steps were taken (`rest` None), or with every gyro step's bias the
    /// rest's and its bias variance the rest's plus the walk between the step and the rest.
    fn replay(&self, pose: &mut CovariantPose, rest: Option<&RestBias>, noise: &PoseNoiseConfig) {
        let held_time = pose.gyro_time;
        let gyro = self.gyro_steps > 0;
        let (p, turn, held) = match rest {
            None => {
                // What `CovariantPose::advance` does with the first step's variance, then the run's affine map.
                let before = if pose.bias_var > 0.0 {
                    pose.bias_var
                } else {
                    self.first_var
                };
                let mut c = held_time * before;
                if gyro && self.first_var < before {
                    c *= self.first_var / before;
                }
                let held = self.held_c * c + self.held_free;
                if gyro {
                    let c_end = self.c_scale * c + self.c_add;
                    pose.gyro_time = if self.last_var > 0.0 {
                        c_end / self.last_var
                    } else {
                        held_time + self.gyro_dt
                    };
                    pose.bias_var = self.last_var;
                }
                (self.p, self.turn, held)
            }
            Some(r) => {
                let p = [
                    self.p[0] + r.bias * self.p_per_bias[0] - self.p_per_used_bias[0],
                    self.p[1] + r.bias * self.p_per_bias[1] - self.p_per_used_bias[1],
                ];
                let turn = self.turn - (r.bias * self.gyro_dt - self.used_bias_turn);
                // sum (v_r + w (t_r - t_k)) (2 T g_k + e_k), the steps all before the rest
                let at_rest = r.bias_var + r.walk_var * r.t;
                let held = at_rest * (2.0 * held_time * self.gyro_dt + self.gyro_dt.powi(2))
                    - r.walk_var * (2.0 * held_time * self.t_g + self.t_e);
                // The variance falls towards the rest: the covariance scales with it, the time goes on.
                if gyro {
                    pose.gyro_time += self.gyro_dt;
                    pose.bias_var = r.bias_var + r.walk_var * (r.t - self.t_last);
                }
                (p, turn, held.max(0.0))
            }
        };
        let (s, c) = pose.pose.theta.sin_cos();
        let dx = c * p[0] - s * p[1];
        let dy = s * p[0] + c * p[1];
        let f = Matrix3::new(1.0, 0.0, -dy, 0.0, 1.0, dx, 0.0, 0.0, 1.0);
        let [xx, xy, yy] = self.distance_var;
        // The along-track variance, turned from the run's frame into the pose's.
        let distance = Matrix3::new(
            c * c * xx - 2.0 * s * c * xy + s * s * yy,
            s * c * (xx - yy) + (c * c - s * s) * xy,
            0.0,
            s * c * (xx - yy) + (c * c - s * s) * xy,
            s * s * xx + 2.0 * s * c * xy + c * c * yy,
            0.0,
            0.0,
            0.0,
            0.0,
        );
        let lever = Vector3::new(-dy, dx, 1.0);
        let mut cov = f * pose.cov * f.transpose() + distance + lever * lever.transpose() * (self.turn_var + held);
        let slip_var = noise.slip_sigma.powi(2);
        if slip_var > 0.0 {
            // The shared slip as `CovariantPose::advance` carries it, the run taken as one step: within a second
            // the slip (correlated over `slip_correlation_s`) is the same for all of it.
            let moved = Vector3::new(dx, dy, 0.0);
            let carried = f * pose.slip_cov;
            cov += carried * moved.transpose() + moved * carried.transpose() + moved * moved.transpose() * slip_var;
            pose.slip_cov = (carried + moved * slip_var) * (-self.dt / noise.slip_correlation_s).exp();
        }
        pose.cov = (cov + cov.transpose()) * 0.5;
        pose.pose.x += dx;
        pose.pose.y += dy;
        pose.pose.theta += turn;
    }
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
    /// the stretch's runs not yet integrated again, oldest first
    runs: VecDeque<StepRun>,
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
    runs: VecDeque<StepRun>,
    job: Option<Job>,
}

impl RestCorrection {
    /// Starts a stretch at these poses (`global` with the GPS switch's revision of it).
    pub fn start(&mut self, local: &CovariantPose, global: Option<(&CovariantPose, u64)>) {
        self.local_start = *local;
        self.global_start = global.map(|(g, revision)| (*g, revision));
        self.runs.clear();
    }

    /// One step just integrated, ending at time `t`, with the bias its gyro rate was corrected by (rad/s). Runs
    /// whose last step is older than `max_s` before `t` are folded into the start (not while a job runs: the start
    /// is the job's result).
    pub fn on_step(&mut self, t: f64, step: &Step, bias: f64, max_s: f64, noise: &PoseNoiseConfig) {
        match self.runs.back_mut() {
            Some(run) if t - run.t_first < RUN_S => run.add(t, step, bias, noise),
            _ => {
                let mut run = StepRun::new(t);
                run.add(t, step, bias, noise);
                self.runs.push_back(run);
            }
        }
        if self.job.is_some() {
            return;
        }
        while let Some(old) = self.runs.front() {
            if t - old.t_last <= max_s {
                break;
            }
            old.replay(&mut self.local_start, None, noise);
            if let Some((g, _)) = &mut self.global_start {
                old.replay(g, None, noise);
            }
            self.runs.pop_front();
        }
    }

    /// Runs held in the current stretch (one per [`RUN_S`] of steps).
    pub fn len(&self) -> usize {
        self.runs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.runs.is_empty()
    }

    /// Bytes the stretch and a running job hold on the heap.
    pub fn held_bytes(&self) -> usize {
        let runs = self.runs.capacity() + self.job.as_ref().map_or(0, |j| j.runs.capacity());
        runs * std::mem::size_of::<StepRun>()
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
            runs: std::mem::take(&mut self.runs),
            local: correct_local.then_some(self.local_start),
            global,
            corrected: 0,
        };
        self.start(local_now, Some(global_now));
        let worth = !job.runs.is_empty() && (job.local.is_some() || job.global.is_some());
        if worth {
            self.job = Some(job);
        }
        worth
    }

    /// Works on the job for at most `budget` runs. `revision` is the GPS switch's revision of the global pose now:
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
            let Some(run) = job.runs.pop_front() else { break };
            job.corrected += run.gyro_steps as usize;
            if let Some(l) = &mut job.local {
                run.replay(l, Some(&job.rest), noise);
            }
            if let Some((g, _)) = &mut job.global {
                run.replay(g, Some(&job.rest), noise);
            }
        }
        if !job.runs.is_empty() {
            return None;
        }
        let job = self.job.take().expect("job checked above");
        let since_rest = |start: &CovariantPose| {
            let mut pose = *start;
            pose.restart_bias_time();
            let at_rest = pose;
            for run in &self.runs {
                run.replay(&mut pose, None, noise);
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

    /// Runs the job to its end, `budget` runs per call, counting the calls it took.
    fn finish(c: &mut RestCorrection, budget: usize, revision: u64) -> (Option<Corrected>, usize) {
        let mut calls = 0;
        while c.running() {
            calls += 1;
            if let Some(done) = c.advance(budget, revision, &PoseNoiseConfig::default()) {
                return (Some(done), calls);
            }
        }
        (None, calls)
    }

    #[test]
    fn a_stretch_driven_on_a_wrong_bias_is_turned_back_a_bounded_number_of_runs_per_call() {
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
        // One run per second of steps.
        assert_eq!(c.len(), 100);
        assert!(c.on_rest(rest(0.03, 100.0), true, &pose, (&pose, 0)));
        // One call does at most its budget of runs: 100 runs take five calls of 20.
        assert_eq!(c.advance(20, 0, &PoseNoiseConfig::default()), None);
        let (done, calls) = finish(&mut c, 20, 0);
        assert_eq!(calls, 4);
        let done = done.unwrap();
        // The global pose started without GPS (None): only the local one was asked for.
        assert_eq!((done.global, done.steps), (None, 10_000));
        let local = done.local.unwrap();
        assert!(local.pose.theta.abs() < 1e-9, "{}", local.pose.theta);
        // Within a run the correction's turn is taken to first order: with 0.01 rad/s over 1 s runs the second
        // order leaves d (0.01 tau)^2 / 2 per step, 0.7 mm over the 40 m.
        assert!(
            local.pose.x.abs() < 1e-5 && (local.pose.y - 40.0).abs() < 1e-3,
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
        // Two steps straight ahead (by the corrected heading) while the job runs, 10 runs per call.
        let ahead = Step {
            turn: 0.0,
            distance: 1.0,
            ..gyro_step(0.0)
        };
        let mut done = None;
        for k in 0..2 {
            pose.advance(&ahead, &noise);
            c.on_step(50.0 + 0.01 * (k + 1) as f64, &ahead, 0.01, 1000.0, &noise);
            done = c.advance(10, 7, &PoseNoiseConfig::default());
            assert_eq!(done, None);
        }
        let (rest_left, _) = finish(&mut c, 10, 7);
        let rest_left = rest_left.or(done).unwrap();
        assert_eq!(rest_left.local, None);
        let global = rest_left.global.unwrap();
        // Heading 0 after the correction, so the two metres went along +y.
        assert!(global.pose.theta.abs() < 1e-9, "{}", global.pose.theta);
        assert!(
            (global.pose.y - 22.0).abs() < 1e-3 && global.pose.x.abs() < 1e-5,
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
        assert_eq!(c.advance(RUNS_PER_INPUT, 5, &PoseNoiseConfig::default()), None);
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
        // 10 s kept: the runs whose last step lies within 10 s of the newest, plus the one being filled.
        let kept = c.len();
        assert!((10..=11).contains(&kept), "{kept}");
        // A correction now turns the last 10-11 s only: 0.1 rad/s over them.
        assert!(c.on_rest(rest(-0.1, 20.0), true, &pose, (&pose, 3)));
        let (done, _) = finish(&mut c, RUNS_PER_INPUT, 3);
        let done = done.unwrap();
        assert!((1_000..=1_100).contains(&done.steps), "{}", done.steps);
        let (local, global) = (done.local.unwrap(), done.global.unwrap());
        assert_eq!(local.pose, global.pose);
        assert!(
            (local.pose.theta - 0.001 * done.steps as f64).abs() < 1e-9,
            "{}",
            local.pose.theta
        );
    }

    #[test]
    fn the_stretch_holds_a_bounded_number_of_bytes_whatever_the_step_rate() {
        let noise = PoseNoiseConfig::default();
        let mut c = RestCorrection::default();
        let pose = CovariantPose::default();
        c.start(&pose, Some((&pose, 0)));
        // 1000 s at 100 Hz without a rest, 900 s kept.
        let mut peak = 0;
        for k in 0..100_000 {
            c.on_step(k as f64 * 0.01, &gyro_step(1e-4), 1e-3, 900.0, &noise);
            peak = peak.max(c.held_bytes());
        }
        assert!((900..=901).contains(&c.len()), "{}", c.len());
        // One run of at most 200 bytes per second kept, and the deque's capacity at most twice what it holds:
        // under 0.36 MB, against 5.8 MB for 64-byte steps at 100 Hz.
        assert!(std::mem::size_of::<StepRun>() <= 200);
        assert!(peak <= 2 * 901 * 200, "{peak}");
        // A job and the new stretch together stay within the same bound.
        assert!(c.on_rest(rest(0.0, 1000.0), false, &pose, (&pose, 0)));
        for k in 0..1000 {
            c.on_step(1000.0 + k as f64 * 0.01, &gyro_step(1e-4), 0.0, 900.0, &noise);
            if k % 100 == 0 {
                c.advance(RUNS_PER_INPUT / 8, 0, &noise);
            }
            peak = peak.max(c.held_bytes());
        }
        assert!(peak <= 2 * 901 * 200, "{peak}");
    }

    /// The integration again step by step, as the runs stand for: each gyro step's turn corrected by the rest's
    /// bias minus the one it used, its bias variance the rest's plus the walk up to the rest.
    fn step_by_step(start: &CovariantPose, taken: &[(f64, Step, f64)], rest: &RestBias) -> CovariantPose {
        let noise = PoseNoiseConfig::default();
        let mut pose = *start;
        for &(t, step, bias) in taken {
            let mut step = step;
            if step.heading == StepHeading::Gyro {
                step.turn -= (rest.bias - bias) * step.dt;
                step.bias_var = rest.bias_var + rest.walk_var * (rest.t - t);
            }
            pose.advance(&step, &noise);
        }
        pose
    }

    #[test]
    fn runs_give_the_step_by_step_correction_within_a_millimetre_and_a_percent_of_the_covariance() {
        let noise = PoseNoiseConfig::default();
        let mut start = CovariantPose::default();
        start.pose.theta = 0.7;
        start.cov = Matrix3::from_diagonal(&Vector3::new(0.01, 0.02, 1e-4));
        start.gyro_time = 40.0;
        // 300 s at 100 Hz: straights, arcs and turns on the spot, the used bias changed every 10 s (as the
        // straights' observations move it), with stretches on the wheels' heading and at rest between.
        let mut taken = Vec::new();
        let mut pose = start;
        let mut c = RestCorrection::default();
        c.start(&start, Some((&start, 1)));
        for k in 0..30_000 {
            let t = 500.0 + k as f64 * 0.01;
            let phase = (k / 1500) % 4;
            let heading = match (k / 7000) % 3 {
                0 | 1 => StepHeading::Gyro,
                _ if phase == 3 => StepHeading::Still,
                _ => StepHeading::Odometry,
            };
            let (v, yaw) = match (phase, heading) {
                (_, StepHeading::Still) => (0.0, 0.0),
                (0, _) => (0.4, 0.0),
                (1, _) => (0.3, 0.2),
                (2, _) => (0.0, -0.5),
                _ => (0.4, -0.05),
            };
            let bias = 0.006 + 0.001 * ((k / 1000) % 5) as f64;
            let step = Step {
                distance: v * 0.01,
                turn: yaw * 0.01,
                dt: 0.01,
                heading,
                bias_var: 1e-5 * (1.0 + 0.001 * k as f64),
            };
            pose.advance(&step, &noise);
            taken.push((t, step, bias));
            c.on_step(t, &step, bias, 900.0, &noise);
        }
        // The rest finds the bias 0.3 deg/s above the last one used: the correction turns the heading by 1.3 rad.
        let rest = RestBias {
            bias: 0.0153,
            bias_var: 1e-9,
            walk_var: 3e-10,
            t: 800.0,
        };
        assert!(c.on_rest(rest, true, &pose, (&pose, 1)));
        let (done, calls) = finish(&mut c, RUNS_PER_INPUT, 1);
        assert_eq!(calls, 1);
        let done = done.unwrap();
        let exact = step_by_step(&start, &taken, &rest);
        let runs = done.local.unwrap();
        assert_eq!(runs, done.global.unwrap());
        assert!((runs.pose.theta - pose.pose.theta).abs() > 1.0);
        let off = (runs.pose.x - exact.pose.x).hypot(runs.pose.y - exact.pose.y);
        assert!(off < 1e-3, "{off} m: {:?} vs {:?}", runs.pose, exact.pose);
        assert!((runs.pose.theta - exact.pose.theta).abs() < 1e-9);
        // The rest restarts the time a bias error has acted.
        assert_eq!(runs.gyro_time, 0.0);
        let relative = (runs.cov - exact.cov).norm() / exact.cov.norm();
        assert!(relative < 0.01, "{relative}: {} vs {}", runs.cov, exact.cov);
        // Folding runs as taken reproduces the integration as it went, within the same bounds.
        let mut folded = RestCorrection::default();
        folded.start(&start, None);
        for (t, step, bias) in &taken {
            folded.on_step(*t, step, *bias, 0.0, &noise);
        }
        let kept: Vec<_> = folded.runs.iter().copied().collect();
        let mut as_taken = folded.local_start;
        for run in &kept {
            run.replay(&mut as_taken, None, &noise);
        }
        let off = (as_taken.pose.x - pose.pose.x).hypot(as_taken.pose.y - pose.pose.y);
        assert!(off < 1e-9, "{off}");
        assert!((as_taken.pose.theta - pose.pose.theta).abs() < 1e-9);
        let relative = (as_taken.cov - pose.cov).norm() / pose.cov.norm();
        assert!(relative < 0.01, "{relative}");
    }
}
