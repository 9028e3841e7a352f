//! The global pose of `estimator.mode = "fuse"`: an extended Kalman filter on the planar pose in the datum frame,
//! the gyro's bias and the receiver's slowly wandering error, predicted by the same dead-reckoning steps as the local
//! pose and corrected by the GPS fixes as measurements of its position.
//!
//! State [x m, y m, theta rad, b rad/s, ex m, ey m, slip, k rad/m]: k is the inverse of the effective axle (the
//! yaw rate per m/s of the wheels' calibrated speed difference, equation 6's 1 / (alpha beta l)); slip is the share of the wheels' distance both sides
//! lose or gain on the ground (the true distance is the calibrated one times 1 + slip), a first-order Gauss-Markov
//! process (`pose_noise.slip_sigma`, `pose_noise.slip_correlation_s`, as for the local pose's covariance): slip on a surface holds for metres, so the
//! along-track error of a stretch grows with its length, not with its root, until the slip decorrelates. A gyro step turned the local heading by `turn`, the gyro's rate
//! minus the bias the step used (`bias_used`) integrated over dt; here the turn is taken with the filter's own bias
//! instead, `turn + (bias_used - b) dt`, so the position's error through the heading is correlated with b and every
//! fix that pulls the position also learns the bias (while the robot moves: at rest the position says nothing of the
//! heading). A rest's measurement of the bias is a direct observation of b.
//!
//! The gyro against the wheels: over a stretch of T seconds the gyro's raw turn is b T plus the true turn, and the
//! wheels' is k D (D their speed difference integrated), up to their slip, so the raw turn measures b T + k D. On a
//! turn D is large and it observes k, with the correlation to b the bias's share of the turn puts there (the learner
//! of `fusion::effective_axle` decides what a turning spell is and which it refuses as slipping unlike the usual).
//! On a straight the wheels' difference is their slip, which k does not scale, so a straight observes b alone
//! (weakly). Steps on the wheels' heading (the gyro lost) turn by k times the wheels' difference, so on a turn the
//! heading's error, and through it the position's, is correlated with k, and the fixes that follow pull k as well.
//!
//! The receiver's error is not white: satellite geometry, the ionosphere and multipath make it wander over tens of
//! seconds (`gps.fuse_error_correlation_s`), with a small white part on top (`gps.fuse_white_sigma_m`). Fusing 10 fixes
//! a second as if independent would make the filter follow that wander while believing itself to centimetres. So
//! (ex, ey) is a first-order Gauss-Markov process of the fix's reported sigma, decaying by exp(-dt / tau), and a
//! fix measures position plus that error, z = (x + ex, y + ey) + white. While the robot moves, the dead reckoning's
//! track between fixes tells the wander from the motion; the longer the correlation, the more of it is averaged out.
//!
//! Fixes: the innovation (the fix minus the predicted x + e at the fix's time) against its covariance S is gated on
//! its Mahalanobis distance (`gps.fuse_gate_sigmas`); a fix outside is rejected and counted. Rejected fixes *agree*
//! while each lies within `gps.gate_sigmas` fix sigmas (times sqrt 2, plus `gps.gate_margin_m`) of the first one's
//! offset from the prediction: a filter that drifted puts every fix off by the same offset, multipath throws them
//! about by metres from one to the next, every second or so. Once a run of agreeing fixes has lasted
//! `gps.fuse_inflate_after_s`, the fixes' variance is inflated (`gps.fuse_inflation` times more of the fix's sigma²
//! per further fix, at most `gps.fuse_max_inflation` in all), so the drifted filter takes them in, with less
//! weight, rather than never; a fix inside the gate without inflation ends the run. After
//! `gps.reset_after_rejections` agreeing fixes outside the plain gate over at least `gps.fuse_reset_min_s` the
//! position re-anchors on the fix: the track, not the receiver, was wrong. Runs are measured in time as well as
//! fixes because a receiver giving 10 fixes a second repeats one reflection ten times.
//!
//! Pure: steps, fixes and rests in, the pose out; no time of its own.

use super::config::{GpsSwitchConfig, PoseNoiseConfig};
use super::dead_reckoning::{turn_variance, CovariantPose, Step, StepHeading};
use super::effective_axle::TurnSpellObservation;
use super::odometry::{kinematic_step, Pose2};
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};
use serde::Serialize;

const N: usize = 8;
type StateVector = SVector<f64, N>;
type StateMatrix = SMatrix<f64, N, N>;

/// What the fused filter reports (STATUS `fused`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FusedStatus {
    /// fixes used as measurements
    pub fixes_fused: u64,
    /// ... of which only with their variance inflated (a run of rejected fixes that agree with each other)
    pub fixes_fused_inflated: u64,
    /// fixes outside the Mahalanobis gate, not used
    pub fixes_rejected: u64,
    /// fixes outside the plain gate in a row now
    pub rejected_in_a_row: u32,
    /// the factor on the fix's sigma² the fixes' variance has now
    pub inflation: f64,
    /// re-anchorings on fixes that agreed with each other
    pub resets: u64,
    /// returns to the dead reckoning since the filter last followed GPS steadily, the fixes taken since having
    /// disagreed with it more than a fix the filter refused (a reflection taken after an outage)
    pub reverts: u64,
    /// the filter follows GPS: `gps.regain_fixes` fixes in a row inside its gate over `gps.regain_min_s`, none
    /// refused or unusable since (the pose's `source`)
    pub following_gps: bool,
    /// the filter's gyro bias, deg/s, and its 1-sigma
    pub bias_deg_s: f64,
    pub bias_sigma_deg_s: f64,
    /// 1-sigma of the fused heading, degrees
    pub heading_sigma_deg: f64,
    /// the filter's effective axle as the paper's beta (on encoder speeds, what `[estimator.odometry] beta`
    /// means), and its 1-sigma
    pub beta: f64,
    pub beta_sigma: f64,
    /// gyro-against-wheels stretches that observed b and k: turning spells and straights
    pub turns_observed: u64,
    pub straights_observed: u64,
}

/// The gyro bias the fused filter starts from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BiasPrior {
    /// rad/s, and its variance, (rad/s)^2
    pub bias: f64,
    pub var: f64,
    /// its random walk, (rad/s)^2 per second
    pub walk_var: f64,
}

/// The effective axle the fused filter starts from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxlePrior {
    /// k = 1 / (alpha beta l), rad per metre of the wheels' speed difference integrated, and its variance
    pub k: f64,
    pub var: f64,
    /// alpha l, metres (beta = 1 / (k alpha l)), for STATUS
    pub alpha_l_m: f64,
    /// the wheels' yaw rate from which a step on them is a turn, rad/s (`axle.min_turn_rate_deg_s`, what makes a
    /// turning spell)
    pub min_turn_rate: f64,
}

/// What one fix did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FixOutcome {
    Fused,
    /// outside the gate, but nearer the dead reckoning since the filter last followed GPS steadily than a fix
    /// taken since: the filter went back to that dead reckoning and took this fix
    Reverted {
        mahalanobis: f64,
    },
    /// fused with the fix's variance inflated: outside the plain gate, in a run of fixes that agree
    FusedInflated,
    Rejected {
        mahalanobis: f64,
    },
    /// the position re-anchored on the fix after a run of fixes outside the gate that agreed with each other
    Reset,
}

/// The fused filter.
#[derive(Clone, Debug)]
pub struct FusedGlobal {
    cfg: GpsSwitchConfig,
    x: StateVector,
    p: StateMatrix,
    /// bias random walk, (rad/s)^2 per second
    walk_var: f64,
    /// alpha l, metres
    alpha_l_m: f64,
    /// the wheels' yaw rate from which a step on them involves k, rad/s
    min_turn_rate: f64,
    /// the receiver's error's variance per axis, m^2: the last fix's sigma²
    error_var: f64,
    /// the time of the last fix seen, usable or not, seconds
    last_fix_t: Option<f64>,
    /// the first offset from the prediction in the current run of fixes outside the plain gate
    run_offset: Vector2<f64>,
    /// fixes outside the plain gate in a row that agree with `run_offset`
    agreeing: u32,
    /// the time of the run's first fix, seconds
    run_start: f64,
    /// the time of the last fix taken (inside the gate, inflated, reverted or re-anchored), seconds
    last_fused_t: Option<f64>,
    /// since when every fix has been taken inside the plain gate, none refused or unusable, seconds
    steady_since: Option<f64>,
    /// fixes taken inside the plain gate in a row (reverted and re-anchored ones too), and the first one's time
    regain_streak: u32,
    regain_start: f64,
    following: bool,
    /// the dead reckoning since the filter last followed GPS steadily, while fixes after a spell without them
    /// are on trial
    trial: Option<DeadReckoningTrial>,
    status: FusedStatus,
}

/// The filter as dead reckoning alone carries it from the end of a spell without fixes (an outage, a degraded
/// stretch), beside the filter that takes the fixes after it: the one witness that does not depend on them.
///
/// After a spell the first usable fixes pin the filter's position plus wander, which the wander's 30 s correlation
/// then holds to a tenth of a metre: any later fix off by metres is refused as a step. Near tall buildings a
/// receiver reports reflections as good fixes (a nominal sigma, metres off for seconds), and when the first
/// fixes after the spell are one, the filter follows it and then refuses the true fixes when it ends, for as long as
/// its run takes to inflate (3 s and more; Figure 5 seed 18: 5.4 s after the truth cleared every zone). Both sets
/// of fixes are steps from each other; dead reckoning says which one the robot was at. So a refused fix nearer the
/// dead reckoning (in Mahalanobis distance, inside the gate) than the worst fix taken since the spell puts the
/// filter back on the dead reckoning and takes that fix. The trial ends once the fixes have been taken steadily
/// (none refused, none unusable) for `gps.fuse_reset_min_s`, the span the re-anchoring takes as longer than a
/// reflection lasts, or at a re-anchoring, which says the dead reckoning is what was wrong.
#[derive(Clone, Debug)]
struct DeadReckoningTrial {
    x: StateVector,
    p: StateMatrix,
    /// the largest Mahalanobis distance from this dead reckoning of a fix the filter took since
    worst_taken: f64,
}

const X: usize = 0;
const Y: usize = 1;
const THETA: usize = 2;
const BIAS: usize = 3;
const EX: usize = 4;
const EY: usize = 5;
const SLIP: usize = 6;
const AXLE: usize = 7;

impl FusedGlobal {
    /// Starts at `pose` (datum frame, with its covariance), anchored on a fix of 1-sigma `fix_sigma` at time `t`
    /// (s) on which GPS was regained, with the bias and the effective axle their learners know now.
    pub fn new(
        cfg: &GpsSwitchConfig,
        noise: &PoseNoiseConfig,
        pose: &CovariantPose,
        fix_sigma: f64,
        t: f64,
        bias: BiasPrior,
        axle: AxlePrior,
    ) -> Self {
        let mut p = StateMatrix::zeros();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(&pose.cov);
        p[(BIAS, BIAS)] = bias.var;
        p[(SLIP, SLIP)] = noise.slip_sigma.powi(2);
        p[(AXLE, AXLE)] = axle.var;
        let mut f = FusedGlobal {
            cfg: cfg.clone(),
            x: StateVector::from([
                pose.pose.x,
                pose.pose.y,
                pose.pose.theta,
                bias.bias,
                0.0,
                0.0,
                0.0,
                axle.k,
            ]),
            p,
            walk_var: bias.walk_var,
            alpha_l_m: axle.alpha_l_m,
            min_turn_rate: axle.min_turn_rate,
            error_var: fix_sigma * fix_sigma,
            last_fix_t: None,
            run_offset: Vector2::zeros(),
            agreeing: 0,
            run_start: 0.0,
            // The fix it starts on completed a regain: the filter follows GPS from it.
            last_fused_t: Some(t),
            steady_since: Some(t),
            regain_streak: cfg.regain_fixes,
            regain_start: t,
            following: true,
            trial: None,
            status: FusedStatus {
                inflation: 1.0,
                ..FusedStatus::default()
            },
        };
        f.anchor_position(Vector2::new(pose.pose.x, pose.pose.y));
        f
    }

    /// The position on a fix: the fix's error is the receiver's wander (of its variance) plus the white part, and
    /// the wander's estimate starts at 0, so the position's error and the wander's are the same but for the white
    /// part. Correlations with the heading and the bias are dropped.
    fn anchor_position(&mut self, position: Vector2<f64>) {
        let white = self.cfg.fuse_white_sigma_m.powi(2);
        self.x[X] = position.x;
        self.x[Y] = position.y;
        self.x[EX] = 0.0;
        self.x[EY] = 0.0;
        for k in 0..N {
            for i in [X, Y, EX, EY] {
                self.p[(i, k)] = 0.0;
                self.p[(k, i)] = 0.0;
            }
        }
        for (pos, err) in [(X, EX), (Y, EY)] {
            self.p[(pos, pos)] = self.error_var + white;
            self.p[(err, err)] = self.error_var;
            self.p[(pos, err)] = -self.error_var;
            self.p[(err, pos)] = -self.error_var;
        }
    }

    /// Ends the current run of fixes outside the gate. A re-anchoring takes the fixes' word over the track's
    /// because a drifted track puts *consecutive* fixes off by one offset. Fixes either side of an outage or of a
    /// degraded spell do not show that: over the gap the filter's error changed with its dead reckoning and the
    /// receiver's with its wander (`gps.fuse_error_correlation_s`), and near the buildings that hide the sky a
    /// receiver reports reflections as good fixes, each a few metres off in its own direction, so two of them a
    /// minute apart agree within the agreement radius by chance (a 6 m jump and another: one time in three).
    fn end_run(&mut self) {
        self.agreeing = 0;
        self.status.rejected_in_a_row = 0;
        self.status.inflation = 1.0;
    }

    /// The fused pose and its covariance over (x, y, theta).
    pub fn pose(&self) -> CovariantPose {
        CovariantPose {
            pose: Pose2 {
                x: self.x[X],
                y: self.x[Y],
                theta: self.x[THETA],
            },
            cov: self.p.fixed_view::<3, 3>(0, 0).into_owned(),
            gyro_time: 0.0,
            bias_var: 0.0,
            slip_cov: nalgebra::Vector3::zeros(),
        }
    }

    /// The filter's bias, rad/s.
    pub fn bias(&self) -> f64 {
        self.x[BIAS]
    }

    pub fn status(&self) -> FusedStatus {
        let k = self.x[AXLE];
        let beta = 1.0 / (k * self.alpha_l_m);
        FusedStatus {
            bias_deg_s: self.x[BIAS].to_degrees(),
            bias_sigma_deg_s: self.p[(BIAS, BIAS)].max(0.0).sqrt().to_degrees(),
            heading_sigma_deg: self.p[(THETA, THETA)].max(0.0).sqrt().to_degrees(),
            beta,
            // beta = 1 / (k alpha l): d beta / d k = -beta / k
            beta_sigma: beta * self.p[(AXLE, AXLE)].max(0.0).sqrt() / k.abs(),
            following_gps: self.following,
            ..self.status
        }
    }

    /// One dead-reckoning step. On a gyro step `gyro_turn` is the raw gyro rate less `bias_used` (rad/s)
    /// integrated over the step, which the filter takes with its own bias instead, `gyro_turn + (bias_used - b)
    /// dt`: not the step's turn, whose yaw rate the paper's filter mixed with the wheels', so that their slip, which
    /// the bias state does not model, would turn the fused heading too. On the wheels' heading (the gyro lost)
    /// the turn is the filter's own k times `wheels_m`, the wheels' calibrated speed difference integrated over the
    /// step (metres), not the step's turn, which took the local pose's axle.
    pub fn predict(&mut self, step: &Step, gyro_turn: f64, bias_used: f64, wheels_m: f64, noise: &PoseNoiseConfig) {
        self.with_trial(|f| f.predict_state(step, gyro_turn, bias_used, wheels_m, noise));
    }

    /// Runs `update` on the filter and on the trial's dead reckoning alike: a step, the gyro against the wheels and
    /// a rest are dead reckoning as much as the fixes' filter's.
    fn with_trial(&mut self, update: impl Fn(&mut Self)) {
        update(self);
        if let Some(mut trial) = self.trial.take() {
            std::mem::swap(&mut self.x, &mut trial.x);
            std::mem::swap(&mut self.p, &mut trial.p);
            update(self);
            std::mem::swap(&mut self.x, &mut trial.x);
            std::mem::swap(&mut self.p, &mut trial.p);
            self.trial = Some(trial);
        }
    }

    fn predict_state(&mut self, step: &Step, gyro_turn: f64, bias_used: f64, wheels_m: f64, noise: &PoseNoiseConfig) {
        let gyro = step.heading == StepHeading::Gyro;
        let odometry = step.heading == StepHeading::Odometry;
        let turn = if gyro {
            gyro_turn + (bias_used - self.x[BIAS]) * step.dt
        } else if odometry {
            self.x[AXLE] * wheels_m
        } else {
            step.turn
        };
        let here = Pose2 {
            x: self.x[X],
            y: self.x[Y],
            theta: self.x[THETA],
        };
        // The wheels' distance is the ground's but for the slip both sides share, d (1 + slip).
        let measured = step.distance;
        let d = measured * (1.0 + self.x[SLIP]);
        let next = kinematic_step(here, d, turn);
        let (s, c) = next.theta.sin_cos();
        let dt = step.dt.max(0.0);
        // x' = x - d sin(theta'), y' = y + d cos(theta'), theta' = theta + turn(b, k); d theta' / d b = -dt (gyro),
        // d theta' / d k = the wheels' difference (odometry), on a turn. Below a turn's rate the wheels' difference
        // is their slip, not a turn the axle scales (the reason no straight observes k): there the best k would be
        // 0 (the robot goes straight whatever the wheels say), and fixes explaining the slip's heading through k
        // would drive k there (the emulated beta to 1.4-2.2 over 600 s with the gyro lost, against the world's
        // 1.11; docs/experiments.md). Its part there, D^2 var(k), is far below the slip's.
        let db = if gyro { -dt } else { 0.0 };
        let turning = odometry && step.dt > 0.0 && (turn / step.dt).abs() >= self.min_turn_rate;
        let dk = if turning { wheels_m } else { 0.0 };
        let decay = (-dt / self.cfg.fuse_error_correlation_s).exp();
        let slip_decay = (-dt / noise.slip_correlation_s).exp();
        let mut f = StateMatrix::identity();
        f[(X, THETA)] = -d * c;
        f[(Y, THETA)] = -d * s;
        f[(X, BIAS)] = -d * c * db;
        f[(Y, BIAS)] = -d * s * db;
        f[(THETA, BIAS)] = db;
        f[(X, AXLE)] = -d * c * dk;
        f[(Y, AXLE)] = -d * s * dk;
        f[(THETA, AXLE)] = dk;
        f[(EX, EX)] = decay;
        f[(EY, EY)] = decay;
        f[(X, SLIP)] = -measured * s;
        f[(Y, SLIP)] = measured * c;
        f[(SLIP, SLIP)] = slip_decay;
        // Noise in (distance, turn): the bias's part of the turn's error is in the state, so none held over time;
        // on the gyro what is left is its angle random walk and its scale factor's uncertainty. On the wheels the
        // axle's part is in the state too; the odometry heading noise stands for the slip of each turn and
        // straight, which k does not explain.
        let var_distance = noise.distance_sigma_per_sqrt_m.powi(2) * d.abs();
        let var_turn = if gyro {
            self.cfg.fuse_gyro_heading_sigma_per_sqrt_s.powi(2) * dt
                + self.cfg.fuse_gyro_scale_sigma_per_sqrt_rad.powi(2) * turn.abs()
        } else {
            turn_variance(
                &Step {
                    bias_var: 0.0,
                    turn,
                    ..*step
                },
                noise,
                0.0,
            )
        };
        let mut q = StateMatrix::zeros();
        let g = [(-s, -d * c), (c, -d * s), (0.0, 1.0)];
        for (i, gi) in g.iter().enumerate() {
            for (j, gj) in g.iter().enumerate() {
                q[(i, j)] = gi.0 * gj.0 * var_distance + gi.1 * gj.1 * var_turn;
            }
        }
        q[(BIAS, BIAS)] = self.walk_var * dt;
        let wander = self.error_var * (1.0 - decay * decay);
        q[(EX, EX)] = wander;
        q[(EY, EY)] = wander;
        q[(SLIP, SLIP)] = noise.slip_sigma.powi(2) * (1.0 - slip_decay * slip_decay);
        let p = f * self.p * f.transpose() + q;
        self.p = (p + p.transpose()) * 0.5;
        self.x = StateVector::from([
            next.x,
            next.y,
            next.theta,
            self.x[BIAS],
            decay * self.x[EX],
            decay * self.x[EY],
            slip_decay * self.x[SLIP],
            self.x[AXLE],
        ]);
    }

    /// The gyro against the wheels over a stretch of `duration_s`: the gyro's raw turn `raw_turn` (rad, the bias not
    /// taken off) measures b T + k D, D = `wheels_m` (the wheels' calibrated speed difference integrated, metres),
    /// with variance `var` (rad^2) from the wheels' slip. A turning spell (`turning`) observes k with it; on a
    /// straight the wheels' difference is their slip, not a turn k scales, so it observes b alone: taken as a
    /// measurement of k too, every straight would say k is 0 (the robot goes straight whatever the wheels say),
    /// which puts the emulated beta 5 % high after one turn and a few minutes of straights.
    fn observe_gyro_against_wheels(&mut self, raw_turn: f64, duration_s: f64, wheels_m: f64, var: f64, turning: bool) {
        self.with_trial(|f| f.observe_gyro_against_wheels_state(raw_turn, duration_s, wheels_m, var, turning));
    }

    fn observe_gyro_against_wheels_state(
        &mut self,
        raw_turn: f64,
        duration_s: f64,
        wheels_m: f64,
        var: f64,
        turning: bool,
    ) {
        let mut h = StateVector::zeros();
        h[BIAS] = duration_s;
        if turning {
            h[AXLE] = wheels_m;
        }
        let ph: StateVector = self.p * h;
        let s = h.dot(&ph) + var;
        if !(s > 0.0 && s.is_finite()) {
            return;
        }
        let k: StateVector = ph / s;
        let innovation = raw_turn - self.x[BIAS] * duration_s - self.x[AXLE] * wheels_m;
        self.x += k * innovation;
        let i_kh = StateMatrix::identity() - k * h.transpose();
        let p = i_kh * self.p * i_kh.transpose() + k * k.transpose() * var;
        self.p = (p + p.transpose()) * 0.5;
    }

    /// A turning spell the effective axle's learner took, `bias_used` (rad/s) the bias its turn was corrected by.
    pub fn observe_turn_spell(&mut self, spell: &TurnSpellObservation, bias_used: f64) {
        self.observe_gyro_against_wheels(
            spell.turn + bias_used * spell.duration_s,
            spell.duration_s,
            spell.wheels_m,
            spell.slip_var,
            true,
        );
        self.status.turns_observed += 1;
    }

    /// A straight that observed the bias: mean raw rate `rate` (rad/s), mean wheels' speed difference `wheels`
    /// (m/s), variance `var` of the wheels' mean yaw rate ((rad/s)^2), over `duration_s`.
    pub fn observe_straight(&mut self, rate: f64, wheels: f64, duration_s: f64, var: f64) {
        self.observe_gyro_against_wheels(
            rate * duration_s,
            duration_s,
            wheels * duration_s,
            var * duration_s * duration_s,
            false,
        );
        self.status.straights_observed += 1;
    }

    /// A rest measured the bias: `bias` rad/s of variance `var`.
    pub fn observe_bias(&mut self, bias: f64, var: f64) {
        self.with_trial(|f| f.observe_bias_state(bias, var));
    }

    fn observe_bias_state(&mut self, bias: f64, var: f64) {
        let s = self.p[(BIAS, BIAS)] + var;
        if !(s > 0.0 && s.is_finite()) {
            return;
        }
        let k: StateVector = self.p.column(BIAS) / s;
        self.x += k * (bias - self.x[BIAS]);
        let mut i_kh = StateMatrix::identity();
        for r in 0..N {
            i_kh[(r, BIAS)] -= k[r];
        }
        let p = i_kh * self.p * i_kh.transpose() + k * k.transpose() * var;
        self.p = (p + p.transpose()) * 0.5;
    }

    /// A fix the filter does not use (degraded: poor quality, a sigma above `gps.lost_sigma_m` or too few
    /// satellites) at time `t`. It does not touch the wander: a receiver's error in a degraded spell comes from the
    /// satellites the buildings hide and the reflections they make, which are gone once it sees the open sky
    /// again, so the usable fixes after the spell are as good as any, and taking them at their sigma pulls the
    /// dead-reckoned position back at once.
    pub fn on_unusable_fix(&mut self, t: f64) {
        self.last_fix_t = Some(t);
        // The receiver said its own solution is poor: the fixes outside the gate before it and after it are not one
        // row (`end_run`).
        self.end_run();
        self.unsteady(t);
    }

    /// The receiver reported no solution: the pose is dead reckoning from here, and nothing else changes.
    pub fn on_no_solution(&mut self, t: f64) {
        self.unsteady(t);
    }

    /// Whether the filter follows GPS at time `t` (s): it took `gps.regain_fixes` fixes in a row inside its gate
    /// over `gps.regain_min_s`, has refused none and seen no unusable fix since, and took one within
    /// `gps.fix_timeout_s`. The same hysteresis as the paper's switch, on what this filter does with the fixes:
    /// a fix it refuses is one the pose did not take, whatever the receiver's sigma said.
    pub fn following_gps(&self, t: f64) -> bool {
        self.following && self.last_fused_t.is_some_and(|last| t - last <= self.cfg.fix_timeout_s)
    }

    /// A fix refused, unusable or missing: the pose is on dead reckoning, the regain and the steady stretch start
    /// again.
    fn unsteady(&mut self, t: f64) {
        if self.following {
            tracing::info!(t, "the fused filter is off GPS: the pose is dead reckoning");
        }
        self.following = false;
        self.regain_streak = 0;
        self.steady_since = None;
    }

    /// A fix taken at `t`: inside the plain gate (`plain`: toward the regain and the trial's end), or not;
    /// `from_witness` its Mahalanobis distance from the trial's dead reckoning while one runs.
    ///
    /// While a trial runs, only fixes within `WITNESS_SIGMAS` of its dead reckoning count toward the regain: the
    /// filter takes fixes up to its gate's 5 sigmas, and after a spell a reflection of 5 or 6 m lies there when the
    /// dead reckoning's sigma is above a metre; it is taken (nothing else says it is one) but the pose does not
    /// claim GPS on it, which is what the controller steers by. Without the rule Figure 5's offline loop switched
    /// to GPS inside the corridor's degraded mouths 9 times over 20 seeds, each time on a reflection.
    fn took(&mut self, t: f64, plain: bool, from_witness: Option<f64>) {
        self.last_fused_t = Some(t);
        if !plain {
            self.unsteady(t);
            return;
        }
        if from_witness.is_some_and(|m| m > WITNESS_SIGMAS) {
            if !self.following {
                self.regain_streak = 0;
            }
        } else {
            if self.regain_streak == 0 {
                self.regain_start = t;
            }
            self.regain_streak += 1;
            if !self.following
                && self.regain_streak >= self.cfg.regain_fixes
                && t - self.regain_start >= self.cfg.regain_min_s
            {
                tracing::info!(
                    t,
                    fixes = self.regain_streak,
                    "the fused filter follows GPS: the pose is on it"
                );
                self.following = true;
            }
        }
        let since = *self.steady_since.get_or_insert(t);
        if t - since >= self.cfg.fuse_reset_min_s {
            self.trial = None;
        }
    }

    /// After a spell without fixes taken, the dead reckoning from here on is the witness for the fixes that
    /// follow (`DeadReckoningTrial`); a trial already running keeps its older witness, since no fix has been
    /// taken steadily since it began.
    fn start_trial(&mut self) {
        if self.trial.is_none() {
            self.trial = Some(DeadReckoningTrial {
                x: self.x,
                p: self.p,
                worst_taken: 0.0,
            });
        }
    }

    /// Notes how far from the trial's dead reckoning a fix being taken lies, and returns it (Mahalanobis).
    fn note_taken(&mut self, position: Vector2<f64>, since_fix: Vector2<f64>, r: f64) -> Option<f64> {
        let trial = self.trial.as_mut()?;
        let m = mahalanobis(
            &(position - predicted_fix(&trial.x, since_fix)),
            &innovation_cov(&trial.p, r),
        );
        trial.worst_taken = trial.worst_taken.max(m);
        Some(m)
    }

    /// A fix at time `t` (seconds) at `position` (datum frame, metres) of 1-sigma `sigma` per axis, taken
    /// `since_fix` (datum frame, metres) before where the filter stands now (the dead reckoning between the fix's
    /// time and now).
    pub fn on_fix(&mut self, t: f64, position: Vector2<f64>, sigma: f64, since_fix: Vector2<f64>) -> FixOutcome {
        self.error_var = sigma * sigma;
        if self.last_fix_t.is_none_or(|last| t - last > self.cfg.fix_timeout_s) {
            // The receiver was silent (an outage): the fixes outside the gate before and after are not one row.
            self.end_run();
        }
        self.last_fix_t = Some(t);
        // No fix taken for longer than the receiver's timeout: whatever comes now follows a spell of dead reckoning.
        let after_spell = self.last_fused_t.is_none_or(|last| t - last > self.cfg.fix_timeout_s);
        if after_spell {
            if self.following {
                tracing::info!(
                    t,
                    silent_s = self.last_fused_t.map_or(f64::NAN, |last| t - last),
                    "no fix taken for longer than the fix timeout: the pose was dead reckoning"
                );
                self.following = false;
            }
            self.unsteady(t);
        }
        let white = self.cfg.fuse_white_sigma_m.powi(2);
        let innovation = position - predicted_fix(&self.x, since_fix);
        let plain = mahalanobis(&innovation, &innovation_cov(&self.p, white));
        if plain <= self.cfg.fuse_gate_sigmas {
            if after_spell {
                self.start_trial();
            }
            let from_witness = self.note_taken(position, since_fix, white);
            self.update_position(innovation, white);
            self.status.fixes_fused += 1;
            self.end_run();
            self.took(t, true, from_witness);
            return FixOutcome::Fused;
        }
        // Outside the plain gate: a step from the fixes the filter took. If those lay farther from the dead
        // reckoning than this one does, they were the step.
        if let Some(trial) = &mut self.trial {
            let from_dead_reckoning = position - predicted_fix(&trial.x, since_fix);
            let m = mahalanobis(&from_dead_reckoning, &innovation_cov(&trial.p, white));
            if m <= self.cfg.fuse_gate_sigmas && m < trial.worst_taken {
                trial.worst_taken = m;
                self.x = trial.x;
                self.p = trial.p;
                self.update_position(from_dead_reckoning, white);
                self.status.fixes_fused += 1;
                self.status.reverts += 1;
                self.end_run();
                // The fixes steady from this one on, the regain's streak goes on: each was taken when it came.
                self.steady_since = Some(t);
                self.took(t, true, Some(m));
                return FixOutcome::Reverted { mahalanobis: plain };
            }
        }
        // Part of a run of fixes that agree with each other, or not.
        self.status.rejected_in_a_row += 1;
        let agree = self.cfg.gate_sigmas * std::f64::consts::SQRT_2 * sigma + self.cfg.gate_margin_m;
        if self.agreeing == 0 || (innovation - self.run_offset).norm() > agree {
            self.run_offset = innovation;
            self.run_start = t;
            self.agreeing = 0;
            self.status.inflation = 1.0;
        }
        self.agreeing += 1;
        let run_s = t - self.run_start;
        if self.agreeing > self.cfg.reset_after_rejections && run_s >= self.cfg.fuse_reset_min_s {
            // The track is what is wrong: the position moves onto the fix; the heading and the bias keep what
            // they know, and the dead reckoning is no witness any more.
            self.anchor_position(position + since_fix);
            self.status.resets += 1;
            self.end_run();
            self.trial = None;
            self.steady_since = Some(t);
            self.took(t, true, None);
            return FixOutcome::Reset;
        }
        // Only fixes that agree with each other say the filter drifted; multipath's do not, and inflating for them
        // would let them in.
        if run_s >= self.cfg.fuse_inflate_after_s {
            self.status.inflation =
                (self.status.inflation * self.cfg.fuse_inflation).min(self.cfg.fuse_max_inflation.max(1.0));
        }
        if self.status.inflation > 1.0 {
            let r = white + (self.status.inflation - 1.0) * self.error_var;
            if mahalanobis(&innovation, &innovation_cov(&self.p, r)) <= self.cfg.fuse_gate_sigmas {
                if after_spell {
                    self.start_trial();
                }
                self.note_taken(position, since_fix, white);
                self.update_position(innovation, r);
                self.status.fixes_fused += 1;
                self.status.fixes_fused_inflated += 1;
                self.took(t, false, None);
                return FixOutcome::FusedInflated;
            }
        }
        self.status.fixes_rejected += 1;
        self.unsteady(t);
        FixOutcome::Rejected { mahalanobis: plain }
    }

    /// The Kalman update with H = [I2 0 I2] (position plus the receiver's wander), white variance `r` per axis;
    /// Joseph form.
    fn update_position(&mut self, innovation: Vector2<f64>, r: f64) {
        let mut h = SMatrix::<f64, 2, N>::zeros();
        h[(0, X)] = 1.0;
        h[(0, EX)] = 1.0;
        h[(1, Y)] = 1.0;
        h[(1, EY)] = 1.0;
        let rm = Matrix2::identity() * r;
        let s = h * self.p * h.transpose() + rm;
        let Some(s_inv) = s.try_inverse() else { return };
        let k = self.p * h.transpose() * s_inv;
        self.x += k * innovation;
        let i_kh = StateMatrix::identity() - k * h;
        let p = i_kh * self.p * i_kh.transpose() + k * rm * k.transpose();
        self.p = (p + p.transpose()) * 0.5;
    }
}

/// How near the trial's dead reckoning a fix must lie to count toward the regain, Mahalanobis: 99 % of a
/// consistent two-dimensional innovation lies within 3.03.
const WITNESS_SIGMAS: f64 = 3.03;

/// Where a filter of state `x` puts a fix taken `since_fix` before now: its position plus the receiver's wander.
fn predicted_fix(x: &StateVector, since_fix: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(x[X] + x[EX], x[Y] + x[EY]) - since_fix
}

/// The innovation's covariance of a filter of covariance `p` for a fix of white variance `r` per axis.
fn innovation_cov(p: &StateMatrix, r: f64) -> Matrix2<f64> {
    let pick = |a: usize, b: usize| p[(a, b)];
    let sxx = pick(X, X) + 2.0 * pick(X, EX) + pick(EX, EX);
    let syy = pick(Y, Y) + 2.0 * pick(Y, EY) + pick(EY, EY);
    let sxy = pick(X, Y) + pick(X, EY) + pick(EX, Y) + pick(EX, EY);
    Matrix2::new(sxx + r, sxy, sxy, syy + r)
}

/// The Mahalanobis distance of `innovation` against `s` (infinite when `s` is not positive definite).
fn mahalanobis(innovation: &Vector2<f64>, s: &Matrix2<f64>) -> f64 {
    s.cholesky()
        .map(|c| innovation.dot(&c.solve(innovation)).max(0.0).sqrt())
        .unwrap_or(f64::INFINITY)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// alpha l 0.636 m, beta 1.12 (k 1 / 0.712 rad/m), 5 % 1-sigma.
    fn test_axle() -> AxlePrior {
        let k = 1.0 / (1.12 * 0.636);
        AxlePrior {
            k,
            var: (0.05 * k).powi(2),
            alpha_l_m: 0.636,
            min_turn_rate: 10f64.to_radians(),
        }
    }

    fn start(cfg: &GpsSwitchConfig, bias: f64, bias_sigma: f64) -> FusedGlobal {
        start_walking(cfg, bias, bias_sigma, 1e-12)
    }

    fn start_walking(cfg: &GpsSwitchConfig, bias: f64, bias_sigma: f64, walk_var: f64) -> FusedGlobal {
        start_noisy(cfg, &PoseNoiseConfig::default(), bias, bias_sigma, walk_var)
    }

    fn start_noisy(
        cfg: &GpsSwitchConfig,
        noise: &PoseNoiseConfig,
        bias: f64,
        bias_sigma: f64,
        walk_var: f64,
    ) -> FusedGlobal {
        let bias = BiasPrior {
            bias,
            var: bias_sigma * bias_sigma,
            walk_var,
        };
        start_from(cfg, noise, bias, test_axle())
    }

    /// At the origin, 0.8 m per axis, anchored on a fix of 0.8 m.
    fn start_from(cfg: &GpsSwitchConfig, noise: &PoseNoiseConfig, bias: BiasPrior, axle: AxlePrior) -> FusedGlobal {
        let pose = CovariantPose {
            cov: nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(0.64, 0.64, 1e-4)),
            ..CovariantPose::default()
        };
        FusedGlobal::new(cfg, noise, &pose, 0.8, 0.0, bias, axle)
    }

    /// A 100 Hz gyro step at 0.5 m/s, with the turn the gyro gave minus `bias_used`.
    fn step(turn: f64) -> Step {
        Step {
            distance: 0.005,
            turn,
            dt: 0.01,
            heading: StepHeading::Gyro,
            bias_var: 0.0,
        }
    }

    #[test]
    fn a_multipath_fix_is_rejected_and_counted_and_does_not_move_the_pose() {
        let cfg = GpsSwitchConfig::default();
        let noise = PoseNoiseConfig::default();
        let mut f = start(&cfg, 0.0, 1e-3);
        for k in 0..400 {
            f.predict(&step(0.0), 0.0, 0.0, 0.0, &noise);
            if k % 40 == 39 {
                let y = f.pose().pose.y;
                assert_eq!(
                    f.on_fix(k as f64 * 0.01, Vector2::new(0.0, y), 0.8, Vector2::zeros()),
                    FixOutcome::Fused
                );
            }
        }
        let before = f.pose();
        let outcome = f.on_fix(4.0, Vector2::new(15.0, before.pose.y), 0.8, Vector2::zeros());
        assert!(
            matches!(outcome, FixOutcome::Rejected { mahalanobis } if mahalanobis > 5.0),
            "{outcome:?}"
        );
        assert_eq!(f.pose().pose, before.pose);
        assert_eq!((f.status().fixes_rejected, f.status().fixes_fused), (1, 10));
        // Multipath fixes thrown about never make a run that re-anchors, however long it lasts; the inflation
        // stays capped.
        // (Ten fixes a second, the reflection changing every second, as in the emulated multipath zone.)
        for k in 0..600 {
            let off = if (k / 10) % 2 == 0 { 15.0 } else { -12.0 };
            let y = f.pose().pose.y;
            let outcome = f.on_fix(4.1 + 0.1 * k as f64, Vector2::new(off, y), 0.8, Vector2::zeros());
            assert!(matches!(outcome, FixOutcome::Rejected { .. }), "{k}: {outcome:?}");
        }
        assert_eq!(f.status().resets, 0);
        assert_eq!(f.status().inflation, 1.0);
        assert_eq!(f.status().fixes_fused, 10);
        assert!(f.pose().pose.x.abs() < 1e-9, "{:?}", f.pose().pose);
    }

    #[test]
    fn degraded_fixes_leave_the_filter_as_it_was_so_the_first_good_fix_after_them_is_taken_at_its_sigma() {
        let cfg = GpsSwitchConfig::default();
        let plain = start(&cfg, 0.0, 1e-3);
        let mut after_degraded = plain.clone();
        // 5 s of degraded fixes at 10 Hz.
        for k in 0..50 {
            after_degraded.on_unusable_fix(0.1 * k as f64);
        }
        assert_eq!(after_degraded.p, plain.p);
        assert_eq!(after_degraded.x, plain.x);
        let fix = Vector2::new(0.1, 0.0);
        let (mut a, mut b) = (plain.clone(), after_degraded.clone());
        assert_eq!(a.on_fix(5.0, fix, 0.8, Vector2::zeros()), FixOutcome::Fused);
        assert_eq!(b.on_fix(5.0, fix, 0.8, Vector2::zeros()), FixOutcome::Fused);
        assert_eq!(a.pose().pose.x, b.pose().pose.x);
        assert!(b.pose().pose.x > 0.0);
    }

    /// Figure 5's a2 (seed 4) in small: the robot stands in a corridor's mouth, where the receiver reports
    /// reflections as good fixes, through an outage; fixes at 10 Hz.
    #[test]
    fn reflections_either_side_of_an_outage_do_not_re_anchor_the_position() {
        let cfg = GpsSwitchConfig::default();
        let noise = PoseNoiseConfig::default();
        let mut f = start(&cfg, 0.0, 1e-3);
        let standing = Step {
            distance: 0.0,
            turn: 0.0,
            dt: 0.01,
            heading: StepHeading::Gyro,
            bias_var: 0.0,
        };
        let mut t = 0.0;
        // `seconds` standing at the origin, a fix at the end of every 0.1 s.
        let mut stand = |f: &mut FusedGlobal, seconds: f64, fix: &mut dyn FnMut(&mut FusedGlobal, f64)| {
            for _ in 0..(seconds * 10.0).round() as usize {
                for _ in 0..10 {
                    f.predict(&standing, 0.0, 0.0, 0.0, &noise);
                }
                t += 0.1;
                fix(f, t);
            }
        };
        let mut outcomes = Vec::new();
        let good = |f: &mut FusedGlobal, t: f64, at: Vector2<f64>, outcomes: &mut Vec<FixOutcome>| {
            outcomes.push(f.on_fix(t, at, 0.8, Vector2::zeros()));
        };
        // The receiver's own wander, a few tenths of a metre.
        let wander = |t: f64| Vector2::new(0.3 * (t / 7.0).sin(), 0.3 * (t / 11.0).cos());
        stand(&mut f, 20.0, &mut |f, t| good(f, t, wander(t), &mut outcomes));
        assert!(outcomes.iter().all(|o| *o == FixOutcome::Fused), "{outcomes:?}");
        // A reflection 6 m off for 3 s, reported good: rejected, and a run of fixes that agree with each other.
        let reflection = Vector2::new(3.0, 5.2);
        outcomes.clear();
        stand(&mut f, 3.0, &mut |f, t| good(f, t, reflection, &mut outcomes));
        assert!(
            outcomes.iter().all(|o| matches!(o, FixOutcome::Rejected { .. })),
            "{outcomes:?}"
        );
        // 10 s of degraded fixes, 42 s without a fix, 5 s of degraded fixes again.
        stand(&mut f, 10.0, &mut |f, t| f.on_unusable_fix(t));
        stand(&mut f, 42.0, &mut |_, _| {});
        stand(&mut f, 5.0, &mut |f, t| f.on_unusable_fix(t));
        // Another reflection for 3 s, 3 m from the first one (within the agreement radius, 6.7 m), then 3 s of
        // degraded fixes and a minute of the receiver's true fixes.
        outcomes.clear();
        stand(&mut f, 3.0, &mut |f, t| {
            good(f, t, Vector2::new(5.2, 3.0), &mut outcomes)
        });
        assert!(!outcomes.contains(&FixOutcome::Reset), "{outcomes:?}");
        stand(&mut f, 3.0, &mut |f, t| f.on_unusable_fix(t));
        outcomes.clear();
        stand(&mut f, 60.0, &mut |f, t| good(f, t, wander(t), &mut outcomes));
        assert_eq!(f.status().resets, 0, "{outcomes:?}");
        // Within a fix's sigma of the truth (the origin), and so by its own covariance as well.
        let pose = f.pose();
        let error = Vector2::new(pose.pose.x, pose.pose.y);
        assert!(error.norm() < 0.5, "{:?}", pose.pose);
        let cov = pose.cov.fixed_view::<2, 2>(0, 0).into_owned();
        let nees = error.dot(&cov.cholesky().unwrap().solve(&error));
        assert!(nees < 9.0, "{nees} {:?} {cov}", pose.pose);
    }

    #[test]
    fn fixes_that_agree_with_each_other_are_taken_in_inflated_then_re_anchor_the_position() {
        let cfg = GpsSwitchConfig::default();
        let noise = PoseNoiseConfig::default();
        let outcomes = |offset: f64| {
            let mut f = start(&cfg, 0.0, 1e-3);
            let mut outcomes = Vec::new();
            // Fixes at 2.5 Hz, as the receiver gives them.
            for k in 0..40 {
                f.predict(&step(0.0), 0.0, 0.0, 0.0, &noise);
                let y = f.pose().pose.y;
                outcomes.push(f.on_fix(0.4 * k as f64, Vector2::new(offset, y), 0.8, Vector2::zeros()));
            }
            (outcomes, f)
        };
        // 6 m off, the filter sure of itself: rejected, then (after 3 s) taken in with their variance inflated
        // (with little weight), and after `reset_after_rejections` fixes over at least 10 s the position
        // re-anchors on them: at the 26th fix (10 s at 2.5 Hz).
        let (near, f) = outcomes(6.0);
        let first_inflated = near.iter().position(|o| *o == FixOutcome::FusedInflated).unwrap();
        assert!((9..=11).contains(&first_inflated), "{near:?}");
        assert!(near[..first_inflated]
            .iter()
            .all(|o| matches!(o, FixOutcome::Rejected { .. })));
        assert_eq!(near.iter().position(|o| *o == FixOutcome::Reset), Some(25), "{near:?}");
        assert!((f.pose().pose.x - 6.0).abs() < 0.5, "{:?}", f.pose().pose);
        // 40 m off: never inside even the inflated gate; the reset all the same.
        let (far, f) = outcomes(40.0);
        assert!(!far.contains(&FixOutcome::FusedInflated), "{far:?}");
        assert_eq!(far.iter().position(|o| *o == FixOutcome::Reset), Some(25), "{far:?}");
        assert!((f.pose().pose.x - 40.0).abs() < 0.5, "{:?}", f.pose().pose);
        assert_eq!(f.status().resets, 1);
    }

    /// What a test does with each fix of a drive: the filter, the fix's time and the truth then.
    type FixAt<'a> = &'a mut dyn FnMut(&mut FusedGlobal, f64, Vector2<f64>);

    /// Drives `steps` 100 Hz steps at 0.5 m/s along +y from `t` (s); with `fix`, a fix every 0.1 s at the truth
    /// offset by what it returns. Returns the time at the end.
    fn drive(f: &mut FusedGlobal, t: f64, steps: usize, mut fix: Option<FixAt>) -> f64 {
        let noise = PoseNoiseConfig::default();
        let mut t = t;
        for k in 1..=steps {
            f.predict(&step(0.0), 0.0, 0.0, 0.0, &noise);
            t += 0.01;
            if k % 10 == 0 {
                if let Some(fix) = fix.as_mut() {
                    fix(f, t, Vector2::new(0.0, 0.5 * t));
                }
            }
        }
        t
    }

    #[test]
    fn a_reflection_taken_after_an_outage_gives_way_to_the_fixes_that_agree_with_the_dead_reckoning() {
        let cfg = GpsSwitchConfig::default();
        let mut f = start(&cfg, 0.0, 1e-3);
        let mut at_truth = |f: &mut FusedGlobal, t: f64, truth: Vector2<f64>| {
            assert_eq!(f.on_fix(t, truth, 0.8, Vector2::zeros()), FixOutcome::Fused);
        };
        let t = drive(&mut f, 0.0, 1000, Some(&mut at_truth));
        assert!(f.following_gps(t));
        // 60 s without fixes: the robot goes on by dead reckoning alone.
        let t = drive(&mut f, t, 6000, None);
        assert!(!f.following_gps(t));
        // The first fixes after it are a reflection 4 sigmas east (the innovation's), reported with the nominal
        // sigma: inside the gate of a filter that dead-reckoned for a minute, so taken, but too far from the dead
        // reckoning to claim GPS on.
        let jump = 4.0 * innovation_cov(&f.p, cfg.fuse_white_sigma_m.powi(2))[(0, 0)].sqrt();
        assert!(jump > 4.0, "{jump}");
        let mut outcomes = Vec::new();
        let mut reflection = |f: &mut FusedGlobal, t: f64, truth: Vector2<f64>| {
            outcomes.push(f.on_fix(t, truth + Vector2::new(jump, 0.0), 0.8, Vector2::zeros()));
        };
        let t = drive(&mut f, t, 200, Some(&mut reflection));
        assert!(outcomes.iter().all(|o| *o == FixOutcome::Fused), "{outcomes:?}");
        assert!(f.pose().pose.x > 0.5 * jump, "{jump}: {:?}", f.pose().pose);
        assert!(!f.following_gps(t), "GPS claimed on a reflection");
        // It ends: the first true fix is a step the filter would refuse, but it lies nearer the dead reckoning
        // than the reflection did, so the filter goes back to the dead reckoning and takes it.
        let mut outcomes = Vec::new();
        let mut true_fixes = |f: &mut FusedGlobal, t: f64, truth: Vector2<f64>| {
            outcomes.push(f.on_fix(t, truth + Vector2::new(0.2, 0.0), 0.8, Vector2::zeros()));
        };
        let t = drive(&mut f, t, 150, Some(&mut true_fixes));
        assert!(
            matches!(outcomes[0], FixOutcome::Reverted { mahalanobis } if mahalanobis > 5.0),
            "{outcomes:?}"
        );
        assert!(outcomes[1..].iter().all(|o| *o == FixOutcome::Fused), "{outcomes:?}");
        assert!(f.pose().pose.x.abs() < 0.5, "{:?}", f.pose().pose);
        assert!((f.pose().pose.y - 0.5 * t).abs() < 0.5, "{:?} at {t}", f.pose().pose);
        assert_eq!(f.status().reverts, 1);
        // Fifteen fixes over 1.4 s: GPS again.
        assert!(f.following_gps(t));
        assert!(f.status().following_gps);
    }

    #[test]
    fn gps_is_followed_after_a_regain_and_not_past_a_refused_an_unusable_or_a_missing_fix() {
        let cfg = GpsSwitchConfig::default();
        let mut f = start(&cfg, 0.0, 1e-3);
        let mut at_truth = |f: &mut FusedGlobal, t: f64, truth: Vector2<f64>| {
            f.on_fix(t, truth, 0.8, Vector2::zeros());
        };
        let t = drive(&mut f, 0.0, 200, Some(&mut at_truth));
        // Anchored on a regain, the filter follows GPS from the start; silence longer than the fix timeout ends it.
        assert!(f.following_gps(t));
        assert!(!f.following_gps(t + cfg.fix_timeout_s + 0.1));
        // A reflection the filter refuses: the pose is dead reckoning at that fix.
        let y = f.pose().pose.y;
        assert!(matches!(
            f.on_fix(t + 0.05, Vector2::new(15.0, y), 0.8, Vector2::zeros()),
            FixOutcome::Rejected { .. }
        ));
        assert!(!f.following_gps(t + 0.05));
        // Fixes inside the gate again: GPS once `regain_fixes` of them span `regain_min_s`, not before.
        let mut followed = Vec::new();
        let mut regain = |f: &mut FusedGlobal, t: f64, truth: Vector2<f64>| {
            assert_eq!(f.on_fix(t, truth, 0.8, Vector2::zeros()), FixOutcome::Fused);
            followed.push(f.following_gps(t));
        };
        let t = drive(&mut f, t, 150, Some(&mut regain));
        // The 11th fix is 1 s after the first, give or take the rounding of the times.
        let first = followed.iter().position(|&g| g).expect("GPS regained");
        assert!((10..=11).contains(&first), "{followed:?}");
        assert!(followed[first..].iter().all(|&g| g), "{followed:?}");
        // Without a gap there was no spell, so nothing was on trial and nothing went back.
        assert_eq!(f.status().reverts, 0);
        f.on_unusable_fix(t + 0.1);
        assert!(!f.following_gps(t + 0.1));
        let t = drive(&mut f, t + 0.1, 150, Some(&mut at_truth));
        assert!(f.following_gps(t));
        f.on_no_solution(t);
        assert!(!f.following_gps(t));
    }

    #[test]
    fn an_outage_is_bridged_by_the_gyro_and_the_fixes_are_taken_back() {
        let cfg = GpsSwitchConfig::default();
        let noise = PoseNoiseConfig::default();
        let mut f = start(&cfg, 0.0, 1e-3);
        // 60 s straight without fixes, then a fix where the truth is (y = 30 m).
        for _ in 0..6000 {
            f.predict(&step(0.0), 0.0, 0.0, 0.0, &noise);
        }
        let sigma_before = f.pose().cov[(0, 0)].sqrt();
        assert!(sigma_before > 0.8, "{sigma_before}");
        assert_eq!(
            f.on_fix(60.0, Vector2::new(0.3, 30.2), 0.8, Vector2::zeros()),
            FixOutcome::Fused
        );
        let after = f.pose();
        assert!(after.cov[(0, 0)].sqrt() < sigma_before);
        assert!(
            (after.pose.y - 30.0).abs() < 0.3 && after.pose.x.abs() < 0.3,
            "{:?}",
            after.pose
        );
    }

    #[test]
    fn the_heading_integrates_the_raw_gyro_and_its_noise_is_the_gyros() {
        let cfg = GpsSwitchConfig {
            fuse_gyro_heading_sigma_per_sqrt_s: 1e-4,
            fuse_gyro_scale_sigma_per_sqrt_rad: 0.004,
            ..GpsSwitchConfig::default()
        };
        let noise = PoseNoiseConfig::default();
        let mut f = start_walking(&cfg, 0.0, 0.0, 0.0);
        let theta0_var = f.pose().cov[(2, 2)];
        // 100 s straight: the paper's filter's yaw rate carries 0.02 rad/s of the wheels' slip on every step, the
        // gyro's none; then a 90 degree turn at 0.3 rad/s.
        for _ in 0..10_000 {
            f.predict(&step(0.02 * 0.01), 0.0, 0.0, 0.0, &noise);
        }
        assert!(f.pose().pose.theta.abs() < 1e-12, "{:?}", f.pose().pose);
        let straight_var = f.pose().cov[(2, 2)] - theta0_var;
        assert!((straight_var - 1e-8 * 100.0).abs() < 1e-12, "{straight_var}");
        let quarter = std::f64::consts::FRAC_PI_2;
        let steps = (quarter / 0.003).round() as usize;
        for _ in 0..steps {
            f.predict(&step(0.0), 0.003, 0.0, 0.0, &noise);
        }
        let turned = 0.003 * steps as f64;
        assert!((f.pose().pose.theta - turned).abs() < 1e-9, "{:?}", f.pose().pose);
        // The turn adds the scale factor's share, 0.004^2 per radian, beside the random walk over its 5.2 s.
        let turn_var = f.pose().cov[(2, 2)] - theta0_var - straight_var;
        let expected = 0.004f64.powi(2) * turned + 1e-8 * 0.01 * steps as f64;
        assert!(
            (turn_var - expected).abs() < 1e-3 * expected,
            "{turn_var} vs {expected}"
        );
    }

    #[test]
    fn slip_shared_by_both_sides_grows_the_along_track_error_as_a_gauss_markov_process() {
        let (sigma, tau) = (0.025, 10.0);
        let cfg = GpsSwitchConfig::default();
        let noise = PoseNoiseConfig {
            distance_sigma_per_sqrt_m: 0.0,
            slip_sigma: sigma,
            slip_correlation_s: tau,
            ..PoseNoiseConfig::default()
        };
        let drive = |noise: &PoseNoiseConfig| {
            let mut f = start_noisy(&cfg, noise, 0.0, 0.0, 0.0);
            let along0 = f.pose().cov[(1, 1)];
            for _ in 0..6000 {
                f.predict(&step(0.0), 0.0, 0.0, 0.0, noise);
            }
            (f.pose().cov[(1, 1)] - along0, f.pose().cov[(0, 0)])
        };
        // 60 s at 0.5 m/s along +y: the integral of a Gauss-Markov speed error, 2 sigma^2 tau^2 (T/tau - 1 +
        // exp(-T/tau)) v^2, where a random walk per root metre would give sigma^2 d.
        let (along, across) = drive(&noise);
        let (t, v) = (60.0f64, 0.5);
        let expected = 2.0 * sigma * sigma * tau * tau * (t / tau - 1.0 + (-t / tau).exp()) * v * v;
        assert!((along - expected).abs() < 0.01 * expected, "{along} vs {expected}");
        // Across the track nothing: the slip moves the robot along its heading only.
        let (no_slip_along, no_slip_across) = drive(&PoseNoiseConfig {
            slip_sigma: 0.0,
            ..noise.clone()
        });
        assert!(no_slip_along.abs() < 1e-12, "{no_slip_along}");
        assert!((across - no_slip_across).abs() < 1e-12, "{across} vs {no_slip_across}");
    }

    #[test]
    fn the_bias_is_learned_from_the_fixes_while_driving() {
        let cfg = GpsSwitchConfig::default();
        let noise = PoseNoiseConfig::default();
        // The gyro reads 0.4 deg/s too high and nothing has told the filter: it starts at 0 with 1 deg/s sigma.
        let true_bias = 0.4f64.to_radians();
        let mut f = start(&cfg, 0.0, 1f64.to_radians());
        let mut truth = Pose2::default();
        // Straight, at 0.5 m/s, for 300 s, fixes at 1 Hz exact to well within their stated sigma (a fixed
        // sequence of offsets below 0.5 m).
        for k in 0..30_000 {
            truth = kinematic_step(truth, 0.005, 0.0);
            f.predict(&step(true_bias * 0.01), true_bias * 0.01, 0.0, 0.0, &noise);
            if k % 100 == 99 {
                let e = 0.1 * ((k / 100) as f64 * 1.7).sin();
                let fix = Vector2::new(truth.x + e, truth.y - 0.5 * e);
                f.on_fix(k as f64 * 0.01, fix, 0.8, Vector2::zeros());
            }
        }
        let learned = f.status().bias_deg_s;
        assert!((learned - 0.4).abs() < 0.05, "{learned}");
        assert!(f.status().bias_sigma_deg_s < 0.1, "{}", f.status().bias_sigma_deg_s);
        // A rest's measurement takes over.
        f.observe_bias(0.41f64.to_radians(), 0.003f64.to_radians().powi(2));
        assert!(
            (f.status().bias_deg_s - 0.41).abs() < 0.005,
            "{}",
            f.status().bias_deg_s
        );
    }

    /// Starts with the effective axle at `beta` (the paper's definition, alpha l 0.636 m) of relative 1-sigma
    /// `relative_sigma`, the bias at 0 of 1-sigma `bias_sigma` (rad/s).
    fn start_with_axle(beta: f64, relative_sigma: f64, bias_sigma: f64) -> FusedGlobal {
        let k = 1.0 / (beta * 0.636);
        let bias = BiasPrior {
            bias: 0.0,
            var: bias_sigma * bias_sigma,
            walk_var: 1e-12,
        };
        let axle = AxlePrior {
            k,
            var: (relative_sigma * k).powi(2),
            alpha_l_m: 0.636,
            min_turn_rate: 10f64.to_radians(),
        };
        start_from(&GpsSwitchConfig::default(), &PoseNoiseConfig::default(), bias, axle)
    }

    /// A 10 Hz step on the wheels' heading: `wheels_m` of speed difference over it, `distance` along the track;
    /// `local_turn` is what the local pose turned by (its own axle), which the fused filter does not take.
    fn wheels_step(distance: f64, local_turn: f64) -> Step {
        Step {
            distance,
            turn: local_turn,
            dt: 0.1,
            heading: StepHeading::Odometry,
            bias_var: 0.0,
        }
    }

    /// A 10 Hz gyro step of `distance`, the gyro's turn over it `turn`.
    fn slow_step(distance: f64, turn: f64) -> Step {
        Step {
            distance,
            turn,
            dt: 0.1,
            heading: StepHeading::Gyro,
            bias_var: 0.0,
        }
    }

    /// Ten 90 degree turns in place at 30 deg/s, alternately left and right, each its own slip (a fixed sequence
    /// within 5 %), with a straight of 10 s between them whose wheels' differential slip is up to 1 deg/s; the gyro
    /// reads `true_bias` (rad/s) more than the truth and the bias it was corrected by is 0. The world's beta is
    /// `true_beta`.
    fn turn_and_go(f: &mut FusedGlobal, true_beta: f64, true_bias: f64) {
        let noise = PoseNoiseConfig::default();
        let k_true = 1.0 / (true_beta * 0.636);
        let rate = 30f64.to_radians();
        for i in 0..10 {
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            let steps = 30;
            let mut spell_turn = 0.0;
            for _ in 0..steps {
                let raw = (sign * rate + true_bias) * 0.1;
                spell_turn += raw;
                f.predict(&slow_step(0.0, raw), raw, 0.0, 0.0, &noise);
            }
            let slip = 0.05 * (1.7 * i as f64).sin();
            let true_turn = sign * rate * 0.1 * steps as f64;
            let wheels_m = true_turn / k_true * (1.0 + slip);
            let spell = TurnSpellObservation {
                turn: spell_turn,
                wheels_m,
                duration_s: 3.0,
                slip_var: (0.05 * true_turn).powi(2),
            };
            f.observe_turn_spell(&spell, 0.0);
            for _ in 0..100 {
                f.predict(&slow_step(0.05, true_bias * 0.1), true_bias * 0.1, 0.0, 0.0, &noise);
            }
            let wheels_yaw = 1f64.to_radians() * (2.3 * i as f64).cos();
            f.observe_straight(true_bias, wheels_yaw / k_true, 10.0, 1.2f64.to_radians().powi(2));
        }
    }

    #[test]
    fn the_axle_is_learned_from_turns_against_the_gyro_from_a_wrong_start() {
        // The configured beta 1.12, 7 % short of the world's 1.2; the gyro's bias 0.3 deg/s unknown to the filter.
        let mut f = start_with_axle(1.12, 0.2, 0.5f64.to_radians());
        let before = f.status();
        turn_and_go(&mut f, 1.2, 0.3f64.to_radians());
        let s = f.status();
        assert_eq!((s.turns_observed, s.straights_observed), (10, 10));
        assert!((s.beta - 1.2).abs() < 0.02, "{s:?}");
        assert!((s.beta - 1.2).abs() < 3.0 * s.beta_sigma, "{s:?}");
        // Ten spells of 5 % slip: about 5 % / sqrt(10) of beta.
        assert!(s.beta_sigma > 0.01 && s.beta_sigma < 0.03, "{s:?}");
        assert!(before.beta_sigma > 0.2, "{before:?}");
        // The bias: the straights and the turns' sum say it was 0.3 deg/s, only roughly (the wheels' slip).
        assert!(s.bias_sigma_deg_s < 0.45, "{s:?}");
        assert!((s.bias_deg_s - 0.3).abs() < 3.0 * s.bias_sigma_deg_s, "{s:?}");
    }

    #[test]
    fn the_axle_stays_put_on_straights() {
        let mut f = start_with_axle(1.12, 0.2, 0.5f64.to_radians());
        turn_and_go(&mut f, 1.2, 0.3f64.to_radians());
        let learned = f.status();
        let noise = PoseNoiseConfig::default();
        let k_true = 1.0 / (1.2 * 0.636);
        // 300 s of straights, each 10 s its own differential slip up to 1 deg/s, and a rest's bias measurement.
        for i in 0..30 {
            let raw = 0.3f64.to_radians() * 0.1;
            for _ in 0..100 {
                f.predict(&slow_step(0.05, raw), raw, 0.0, 0.0, &noise);
            }
            let wheels_yaw = 1f64.to_radians() * (0.9 * i as f64).sin();
            f.observe_straight(
                0.3f64.to_radians(),
                wheels_yaw / k_true,
                10.0,
                1.2f64.to_radians().powi(2),
            );
        }
        f.observe_bias(0.3f64.to_radians(), 0.003f64.to_radians().powi(2));
        let s = f.status();
        assert_eq!(s.straights_observed, learned.straights_observed + 30);
        assert!((s.bias_deg_s - 0.3).abs() < 0.01, "{s:?}");
        // The straights do not observe beta (the wheels' difference is near 0 there): what moved the bias (by a
        // third of its sigma here) moves beta only through the correlation the turns left between them, by a small
        // part of beta's sigma, and beta's variance freezes (no walk: it is the chassis on its floor).
        assert!(
            (s.beta - learned.beta).abs() < 0.25 * learned.beta_sigma,
            "{s:?} vs {learned:?}"
        );
        assert!(
            (s.beta_sigma - learned.beta_sigma).abs() < 0.02 * learned.beta_sigma,
            "{s:?} vs {learned:?}"
        );
    }

    #[test]
    fn with_the_gyro_lost_the_heading_turns_by_the_filters_axle_with_its_variance() {
        // The filter has learned beta 1.2 (to 2 %); the local pose still turns by the configured 1.12.
        let turn = |sigma: f64| {
            let mut f = start_with_axle(1.2, sigma, 1e-3);
            let noise = PoseNoiseConfig::default();
            let k_learned = 1.0 / (1.2 * 0.636);
            let k_configured = 1.0 / (1.12 * 0.636);
            // A quarter turn in place on the wheels, 3 s of 10 Hz SIPs: the learned axle says pi / 2.
            let wheels_m = std::f64::consts::FRAC_PI_2 / k_learned / 30.0;
            for _ in 0..30 {
                f.predict(&wheels_step(0.0, k_configured * wheels_m), 0.0, 0.0, wheels_m, &noise);
            }
            (f, 30.0 * wheels_m)
        };
        let (f, wheels_m) = turn(0.02);
        let theta = f.pose().pose.theta;
        assert!((theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{theta}");
        // The axle's variance is in the heading's: (sum of D)^2 var(k) beside the turn's own noise.
        let k_var = f.p[(AXLE, AXLE)];
        let (certain, _) = turn(0.0);
        let from_axle = f.pose().cov[(2, 2)] - certain.pose().cov[(2, 2)];
        let expected = wheels_m * wheels_m * k_var;
        assert!(
            (from_axle - expected).abs() < 1e-9 * expected,
            "{from_axle} vs {expected}"
        );
        // 2 % of a quarter turn: 1.8 degrees.
        assert!(
            (expected.sqrt().to_degrees() - 1.8).abs() < 0.01,
            "{}",
            expected.sqrt().to_degrees()
        );
    }

    #[test]
    fn with_the_gyro_lost_fixes_after_turns_on_the_wheels_correct_the_axle() {
        // The filter's beta 1.12 with 10 %, the world's 1.2; a square driven on the wheels alone (8 m legs at
        // 0.5 m/s, quarter turns in place to the left), a fix at the truth every second.
        let mut f = start_with_axle(1.12, 0.1, 1e-3);
        let noise = PoseNoiseConfig::default();
        let k_true = 1.0 / (1.2 * 0.636);
        let mut truth = Pose2::default();
        let mut t = 0.0;
        let fix = |f: &mut FusedGlobal, truth: &Pose2, t: f64| {
            f.on_fix(t, Vector2::new(truth.x, truth.y), 0.8, Vector2::zeros());
        };
        for _ in 0..8 {
            for k in 0..160 {
                truth = kinematic_step(truth, 0.05, 0.0);
                f.predict(&wheels_step(0.05, 0.0), 0.0, 0.0, 0.0, &noise);
                t += 0.1;
                if k % 10 == 9 {
                    fix(&mut f, &truth, t);
                }
            }
            let wheels_m = std::f64::consts::FRAC_PI_2 / k_true / 30.0;
            for _ in 0..30 {
                truth = kinematic_step(truth, 0.0, k_true * wheels_m);
                f.predict(&wheels_step(0.0, 0.0), 0.0, 0.0, wheels_m, &noise);
                t += 0.1;
            }
        }
        let s = f.status();
        assert!((s.beta - 1.2).abs() < 0.04, "{s:?}");
        assert!(s.beta_sigma < 0.06, "{s:?}");
        assert!((s.beta - 1.2).abs() < 3.0 * s.beta_sigma, "{s:?}");
    }
}
