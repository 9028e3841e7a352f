//! The estimator: measurements in, poses out. Pure: no I/O, no clock; the same input gives the same output bit for
//! bit, which is what makes `locd replay` and the daemon agree.
//!
//! Alignment of measurements in time. Every measurement carries the monotonic time it was received; they are
//! handled in arrival order and a measurement's rates apply to the interval that ends at it (as in equations 1-3,
//! where the rate of step k+1 moves the robot from k to k+1).
//! - With a trusted gyro (bias known, a sample within `gyro.timeout_s`), the filter steps on every gyro sample, the
//!   fastest sensor and the one that carries the heading: z = [vL, vR] of the latest SIP (held until the next one:
//!   the robot's controller holds its speeds over a SIP period) and the bias-corrected gyro rate; Q's wheel-speed
//!   entries are scaled by the step's dt (`PaperModel::step` says why the yaw rate's is not). Each step integrates
//!   the pose over the interval since the previous gyro sample with the filtered speeds and yaw rate. SIPs only
//!   refresh the held speeds.
//! - Without one (no gyro, gyro silent, or bias still being estimated), each SIP integrates the interval since the
//!   previous SIP with its calibrated speeds and equation 6's yaw rate (the heading source says which).
//! - A GPS fix is compared with the dead-reckoned pose extrapolated to the fix's time.
//! - A measurement older than the newest one already handled is used with a zero-length interval and counted as late.
//! - Intervals longer than `odometry.max_gap_s` (a device was lost) are integrated only over that long, and counted.
//! - While the wheels report standing still, the pose is held (zero-velocity update) and the gyro bias re-estimated.
//!   A gyro rate well above its noise is a turn all the same: a turn from rest starts before a SIP can say so.
//! - If SIPs stop while the gyro goes on, the heading keeps following the gyro and the position is held.

use super::config::{EstimatorConfig, EstimatorMode};
use super::dead_reckoning::{CovariantPose, Step, StepHeading};
use super::effective_axle::{EffectiveAxleEstimator, EffectiveAxleStatus};
use super::fused_global::{AxlePrior, BiasPrior, FixOutcome, FusedGlobal, FusedStatus};
use super::gps_switch::{DeadReckoningAt, GpsState, GpsStatus, GpsSwitch};
use super::gyro_bias::{GyroBiasEstimator, GyroBiasStatus};
use super::kalman::{LinearKalman, PaperModel, V_LEFT, V_RIGHT, YAW_RATE};
use super::odometry::{kinematic_step, CalibratedOdometry, Pose2, WheelRates};
use super::rest_correction::{RestBias, RestCorrection, RUNS_PER_INPUT};
use crate::landmarks::Landmark;
use crate::measurement::{GpsFix, GpsQuality, GyroRate, Measurement, Seconds, WheelSpeeds};
use crate::pose::{FixAge, HeadingSource, PlanarPose, Pose, PoseSource};
use nalgebra::{SMatrix, SVector};
use serde::Serialize;
use std::collections::VecDeque;

/// The filter's state and covariance, in its own units (mm/s, mm/s, rad/s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FilterState {
    /// [vL mm/s, vR mm/s, yaw rate rad/s]
    pub x: [f64; 3],
    /// row-major 3x3 covariance
    pub p: [f64; 9],
}

/// What the estimator reports besides the pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EstimatorStatus {
    pub heading_source: HeadingSource,
    pub gyro_bias: GyroBiasStatus,
    /// the effective axle learned while turning, for the odometry fallback
    pub effective_axle: EffectiveAxleStatus,
    pub gps: GpsStatus,
    /// metres travelled since start
    pub distance: f64,
    /// measurements handled
    pub measurements: u64,
    /// measurements refused for non-finite values
    pub rejected: u64,
    /// saturated gyro samples, not used
    pub saturated: u64,
    /// measurements older than one already handled
    pub late: u64,
    /// intervals longer than `odometry.max_gap_s`
    pub gaps: u64,
    /// filter updates refused (innovation covariance not positive definite)
    pub filter_rejects: u64,
    /// rests after which the stretch before them was integrated again with the bias they measured
    pub rest_corrections: u64,
    /// how far the last of those moved the pose it corrected (the local one with `gyro.rest_correction_local`, else
    /// the global one), metres
    pub rest_correction_m: f64,
    /// the filter, while it runs (trusted gyro)
    #[serde(skip_serializing_if = "Option::is_none")]
    pub filter: Option<FilterState>,
    /// `mode = "fuse"`: the fused global filter, once GPS has placed and aligned it
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fused: Option<FusedStatus>,
}

#[derive(Clone, Copy, Debug)]
struct HeldWheels {
    t: Seconds,
    rates: WheelRates,
    still: bool,
}

/// The localization estimator of the paper, with the bias, switching and frame handling around it.
#[derive(Clone, Debug)]
pub struct Estimator {
    cfg: EstimatorConfig,
    odometry: CalibratedOdometry,
    model: PaperModel,
    filter: Option<LinearKalman<3>>,
    bias: GyroBiasEstimator,
    axle: EffectiveAxleEstimator,
    gps: GpsSwitch,
    local: CovariantPose,
    /// time the pose was integrated to
    t_pose: Option<Seconds>,
    /// newest measurement time
    t_latest: Seconds,
    wheels: Option<HeldWheels>,
    /// SIPs handled while the heading came from the gyro and newer than its last sample: periods no step has
    /// integrated yet. Should the gyro time out, each integrates its own period (`on_wheels`).
    uncovered: VecDeque<HeldWheels>,
    last_gyro: Option<Seconds>,
    heading_source: HeadingSource,
    /// speeds of the last integration step: axle centre mm/s, yaw rad/s
    v_total: f64,
    yaw_rate: f64,
    distance: f64,
    measurements: u64,
    rejected: u64,
    saturated: u64,
    late: u64,
    gaps: u64,
    filter_rejects: u64,
    rest_correction: RestCorrection,
    /// the bias estimator's rest count when last looked at
    rests_seen: u32,
    rest_corrections: u64,
    rest_correction_m: f64,
    /// `mode = "fuse"`: the global pose's filter, from the first good fix once the heading is aligned
    fused: Option<FusedGlobal>,
    /// `mode = "fuse"`: time and distance travelled at the last fix the fused filter took
    fused_fix: Option<(f64, f64)>,
}

impl Estimator {
    pub fn new(cfg: EstimatorConfig) -> Self {
        let odometry = CalibratedOdometry::new(&cfg.odometry);
        let mut est = Estimator {
            model: PaperModel::new(odometry.beta_l_mm(), cfg.kalman.q, cfg.kalman.r),
            odometry,
            filter: None,
            bias: GyroBiasEstimator::new(&cfg.gyro),
            axle: EffectiveAxleEstimator::new(&cfg.axle, odometry.alpha_l_mm(), odometry.beta_l_mm()),
            gps: GpsSwitch::new(&cfg.gps, &cfg.pose_noise, cfg.datum.as_ref()),
            local: CovariantPose::default(),
            t_pose: None,
            t_latest: 0.0,
            wheels: None,
            uncovered: VecDeque::with_capacity(MAX_UNCOVERED_SIPS),
            last_gyro: None,
            heading_source: HeadingSource::Odometry,
            v_total: 0.0,
            yaw_rate: 0.0,
            distance: 0.0,
            measurements: 0,
            rejected: 0,
            saturated: 0,
            late: 0,
            gaps: 0,
            filter_rejects: 0,
            rest_correction: RestCorrection::default(),
            rests_seen: 0,
            rest_corrections: 0,
            rest_correction_m: 0.0,
            fused: None,
            fused_fix: None,
            cfg,
        };
        est.rest_correction.start(&est.local, Some(est.gps.dead_reckoned()));
        est
    }

    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// Handles one measurement.
    pub fn handle(&mut self, m: &Measurement) {
        if !finite(m) {
            self.rejected += 1;
            tracing::warn!(?m, "measurement with non-finite values rejected");
            return;
        }
        self.measurements += 1;
        let t = m.t();
        if self.measurements > 1 && t < self.t_latest {
            self.late += 1;
        }
        self.t_latest = self.t_latest.max(t);
        self.gps.on_time(self.t_latest);
        match m {
            Measurement::Wheels(w) => self.on_wheels(w),
            Measurement::Gyro(g) => self.on_gyro(g),
            Measurement::Gps(f) => self.on_fix(f),
        }
        self.continue_rest_correction();
    }

    fn on_wheels(&mut self, w: &WheelSpeeds) {
        let still_limit = self.cfg.odometry.still_speed_mm_s;
        let rates = self.odometry.rates(w.left, w.right);
        let still = w.left.abs() <= still_limit && w.right.abs() <= still_limit;
        let held = HeldWheels { t: w.t, rates, still };
        self.wheels = Some(held);
        self.refresh_heading_source(w.t);
        if self.heading_source == HeadingSource::Gyro {
            // The gyro's steps will integrate this SIP's period, unless the gyro goes silent first.
            if self.uncovered.len() == MAX_UNCOVERED_SIPS {
                self.uncovered.pop_front();
            }
            self.uncovered.push_back(held);
            return;
        }
        // The gyro silent since before the SIPs that came while it was still trusted: a SIP's speeds are its own
        // period's means, so each integrates its own period. This SIP's yaw rate held over the whole time since the
        // last gyro sample (up to three periods) would turn the pose, on a turn's ramp, by a degree or two more or
        // less than the robot turned.
        while let Some(earlier) = self.uncovered.pop_front() {
            if self.t_pose.is_some_and(|t0| earlier.t > t0) && earlier.t < w.t {
                self.odometry_step(earlier);
            }
        }
        self.odometry_step(held);
    }

    /// One SIP's period integrated with its calibrated speeds and equation 6 (or the learned axle).
    fn odometry_step(&mut self, held: HeldWheels) {
        let rates = held.rates;
        let (v, yaw, heading) = if held.still && self.cfg.odometry.zero_rate_when_still {
            (0.0, 0.0, StepHeading::Still)
        } else {
            // The gyro lost (or not yet trusted): the axle it taught while turning, once it has, else beta.
            let yaw = self
                .axle
                .fallback_gain()
                .map_or(rates.yaw_rate, |k| (rates.v_right - rates.v_left) * k);
            (rates.v_total(), yaw, StepHeading::Odometry)
        };
        // The fused filter turns by its own axle: the wheels' speed difference, m/s.
        let wheels = (rates.v_right - rates.v_left) * 1e-3;
        self.integrate_to(held.t, v, yaw, heading, FusedRates { gyro: 0.0, wheels });
    }

    fn on_gyro(&mut self, g: &GyroRate) {
        if !self.cfg.gyro.enabled {
            return;
        }
        if g.saturated {
            self.saturated += 1;
            return;
        }
        let still = self.still_at(g.t);
        self.bias.on_sample(g.t, g.rate, still);
        if self.bias.rest_observations() != self.rests_seen {
            self.rests_seen = self.bias.rest_observations();
            self.correct_at_rest(g.t);
        }
        if let (Some(false), Some(held)) = (still, self.wheels) {
            let straight = self
                .bias
                .on_moving_sample(g.t, g.rate, held.rates.yaw_rate.to_degrees());
            if let (Some(straight), Some(fused)) = (straight, &mut self.fused) {
                // The wheels' yaw rate took the configured axle: its speed difference is that over k.
                let wheels = straight.wheels_yaw_deg_s.to_radians() * self.odometry.beta_l_mm() * 1e-3;
                fused.observe_straight(
                    straight.rate_deg_s.to_radians(),
                    wheels,
                    straight.duration_s,
                    straight.var * (std::f64::consts::PI / 180.0).powi(2),
                );
            }
        }
        let previous_gyro = self.last_gyro.replace(g.t);
        // The gyro's step to this sample covers the SIP periods that ended by it.
        while self.uncovered.front().is_some_and(|h| h.t <= g.t) {
            self.uncovered.pop_front();
        }
        self.refresh_heading_source(g.t);
        if self.heading_source != HeadingSource::Gyro {
            return;
        }
        let bias = self.bias.bias().expect("gyro is trusted only with a known bias");
        let held = self.wheels.map(|h| h.rates).unwrap_or(WheelRates {
            v_left: 0.0,
            v_right: 0.0,
            yaw_rate: 0.0,
        });
        let wheels_fresh = self.wheels.is_some_and(|h| g.t - h.t <= self.cfg.gyro.wheels_timeout_s);
        // Learning the axle only reads the gyro and the wheels: nothing below depends on it but the fused filter,
        // which takes every spell the learner takes as a measurement of its own bias and axle.
        let spell = self.axle.on_sample(
            g.t,
            (g.rate - bias).to_radians(),
            (held.v_left, held.v_right),
            previous_gyro.map_or(0.0, |t0| (g.t - t0).clamp(0.0, self.cfg.gyro.timeout_s)),
            self.bias_var_rad(),
            wheels_fresh && still == Some(false),
        );
        if let (Some(spell), Some(fused)) = (spell, &mut self.fused) {
            fused.observe_turn_spell(&spell, bias.to_radians());
        }
        let z = SVector::<f64, 3>::new(held.v_left, held.v_right, (g.rate - bias).to_radians());
        let p0 = SMatrix::from_diagonal(&SVector::from(self.cfg.kalman.p0));
        let filter = self.filter.get_or_insert_with(|| {
            LinearKalman::new(SVector::<f64, 3>::new(held.v_left, held.v_right, held.yaw_rate), p0)
        });
        let dt = self
            .t_pose
            .map_or(0.0, |t0| (g.t - t0).clamp(0.0, self.cfg.odometry.max_gap_s));
        if self
            .model
            .step(filter, &z, dt / self.cfg.kalman.q_reference_step_s)
            .is_err()
        {
            self.filter_rejects += 1;
            tracing::warn!(
                t = g.t,
                "filter update refused: innovation covariance not positive definite"
            );
        }
        let x = filter.x;
        let held_still = still == Some(true) && self.cfg.odometry.zero_rate_when_still && !self.gyro_turns(z[YAW_RATE]);
        let (v, yaw, heading) = if held_still {
            (0.0, 0.0, StepHeading::Still)
        } else {
            let v = if wheels_fresh {
                0.5 * (x[V_LEFT] + x[V_RIGHT])
            } else {
                0.0
            };
            (v, x[YAW_RATE], StepHeading::Gyro)
        };
        let rates = FusedRates {
            gyro: (g.rate - bias).to_radians(),
            wheels: 0.0,
        };
        self.integrate_to(g.t, v, yaw, heading, rates);
    }

    /// Whether a bias-corrected gyro rate (rad/s) is a turn rather than the gyro's noise and its bias's
    /// uncertainty: a turn from rest starts before the next SIP can say the wheels moved, and holding the heading
    /// until it does would drop the first period's turn, always in the turn's direction.
    fn gyro_turns(&self, rate: f64) -> bool {
        let measured_noise = self.bias.status().spread_deg_s.map_or(0.0, f64::to_radians);
        let noise_var = measured_noise.powi(2).max(self.cfg.kalman.r[YAW_RATE]);
        rate.abs() > GYRO_TURN_SIGMAS * (noise_var + self.bias_var_rad()).sqrt()
    }

    /// Variance of the gyro bias, (rad/s)^2.
    fn bias_var_rad(&self) -> f64 {
        self.bias.variance() * (std::f64::consts::PI / 180.0).powi(2)
    }

    /// A rest has just measured the bias: the stretch since the previous rest becomes a job integrating it again
    /// with that bias (`rest_correction`), worked through a bounded number of steps per measurement
    /// (`continue_rest_correction`), and the next stretch starts here.
    fn correct_at_rest(&mut self, t: Seconds) {
        let Some(bias) = self.bias.bias() else { return };
        if !self.cfg.gyro.rest_correction {
            return;
        }
        let deg = std::f64::consts::PI / 180.0;
        let rest = RestBias {
            bias: bias * deg,
            bias_var: self.bias_var_rad(),
            walk_var: (self.cfg.gyro.bias_walk_deg_s_per_sqrt_s * deg).powi(2),
            t,
        };
        if let Some(fused) = &mut self.fused {
            fused.observe_bias(rest.bias, rest.bias_var);
        }
        let started = self.rest_correction.on_rest(
            rest,
            self.cfg.gyro.rest_correction_local,
            &self.local,
            self.gps.dead_reckoned(),
        );
        if !started {
            tracing::debug!(
                t,
                "gyro bias measured at rest; nothing of the stretch before it to integrate again"
            );
        }
    }

    /// Works on a rest correction for at most `rest_correction::RUNS_PER_INPUT` runs of steps, and once it is done moves
    /// the poses it corrected.
    fn continue_rest_correction(&mut self) {
        let (_, revision) = self.gps.dead_reckoned();
        let Some(done) = self
            .rest_correction
            .advance(RUNS_PER_INPUT, revision, &self.cfg.pose_noise)
        else {
            return;
        };
        if done.steps == 0 {
            return;
        }
        let mut moved = 0.0;
        if let Some(global) = done.global {
            let (before, _) = self.gps.dead_reckoned();
            moved = (global.pose.x - before.pose.x).hypot(global.pose.y - before.pose.y);
            self.gps.replace_dead_reckoned(global);
        }
        if let Some(local) = done.local {
            moved = (local.pose.x - self.local.pose.x).hypot(local.pose.y - self.local.pose.y);
            self.local = local;
        }
        self.rest_corrections += 1;
        self.rest_correction_m = moved;
        tracing::info!(
            t = self.t_latest,
            steps = done.steps,
            moved_m = moved,
            local = done.local.is_some(),
            global = done.global.is_some(),
            "the stretch before the last rest integrated again with the bias the rest measured"
        );
    }

    fn on_fix(&mut self, f: &GpsFix) {
        let dt = self.t_pose.map_or(0.0, |t0| {
            let max = self.cfg.odometry.max_gap_s;
            (f.t - t0).clamp(-max, max)
        });
        let at_fix = kinematic_step(self.local.pose, self.v_total * 1e-3 * dt, self.yaw_rate * dt);
        let dr = DeadReckoningAt {
            now: self.local.pose,
            at_fix,
            distance: self.distance,
        };
        self.gps.on_fix(f, &dr);
        if self.cfg.mode == EstimatorMode::Fuse {
            self.fuse_fix(f, &dr);
        }
    }

    /// `mode = "fuse"`: the fix as a measurement of the fused filter, which starts on the first fix that anchors an
    /// aligned global pose.
    fn fuse_fix(&mut self, f: &GpsFix, dr: &DeadReckoningAt) {
        if self.fused.is_none() {
            let (global, _) = self.gps.dead_reckoned();
            if self.gps.state() == GpsState::Good && self.gps.status().heading_aligned {
                // The bias the gyro steps will have used: the filter's own starts there, as uncertain.
                let bias = BiasPrior {
                    bias: self.bias.bias().map_or(0.0, f64::to_radians),
                    var: self.bias_var_rad(),
                    walk_var: (self.cfg.gyro.bias_walk_deg_s_per_sqrt_s.to_radians()).powi(2),
                };
                // The axle as the learner knows it now (the configured one before any turn): rad/mm to rad/m.
                let (k, var) = self.axle.gain();
                let axle = AxlePrior {
                    k: k * 1e3,
                    var: var * 1e6,
                    alpha_l_m: self.odometry.alpha_l_mm() * 1e-3,
                    min_turn_rate: self.cfg.axle.min_turn_rate_deg_s.to_radians(),
                };
                self.fused = Some(FusedGlobal::new(
                    &self.cfg.gps,
                    &self.cfg.pose_noise,
                    global,
                    f.sigma,
                    f.t,
                    bias,
                    axle,
                ));
                self.fused_fix = Some((f.t, dr.distance));
                tracing::info!(t = f.t, "fused global filter started on an anchored, aligned fix");
            }
            return;
        }
        let Some(position) = self.gps.usable_fix_position(f) else {
            // A fix with a solution says the receiver is there but poor; one without says only that the pose is on
            // dead reckoning now.
            if let Some(fused) = self.fused.as_mut() {
                if f.quality == GpsQuality::None {
                    fused.on_no_solution(f.t);
                } else {
                    fused.on_unusable_fix(f.t);
                }
            }
            return;
        };
        let Some(fused) = &mut self.fused else { return };
        // The dead reckoning between the fix's time and now, turned into the datum frame by the fused heading.
        let turn = fused.pose().pose.theta - dr.now.theta;
        let since_fix =
            nalgebra::Rotation2::new(turn) * nalgebra::Vector2::new(dr.now.x - dr.at_fix.x, dr.now.y - dr.at_fix.y);
        let outcome = fused.on_fix(f.t, position, f.sigma, since_fix);
        if !matches!(outcome, FixOutcome::Rejected { .. }) {
            self.fused_fix = Some((f.t, dr.distance));
        }
        match outcome {
            FixOutcome::Fused | FixOutcome::FusedInflated => {}
            FixOutcome::Reverted { mahalanobis } => tracing::info!(
                t = f.t,
                mahalanobis,
                "GPS fix nearer the dead reckoning than the fixes taken since the outage; back on the dead reckoning \
                 and on this fix"
            ),
            FixOutcome::Rejected { mahalanobis } => {
                tracing::debug!(
                    t = f.t,
                    mahalanobis,
                    "GPS fix outside the fused filter's gate; not used"
                )
            }
            FixOutcome::Reset => tracing::warn!(
                t = f.t,
                "GPS fixes agreed with each other outside the fused filter's gate for too long; re-anchored on them"
            ),
        }
    }

    /// Whether the wheels report standing still at time t (None: no recent SIP to tell).
    fn still_at(&self, t: Seconds) -> Option<bool> {
        self.wheels
            .filter(|h| t - h.t <= self.cfg.gyro.wheels_timeout_s)
            .map(|h| h.still)
    }

    fn refresh_heading_source(&mut self, t: Seconds) {
        let gyro_live = self.cfg.gyro.enabled && self.last_gyro.is_some_and(|tg| t - tg <= self.cfg.gyro.timeout_s);
        let source = match (gyro_live, self.bias.bias()) {
            (false, _) => HeadingSource::Odometry,
            (true, None) => HeadingSource::GyroBiasPending,
            (true, Some(_)) => HeadingSource::Gyro,
        };
        if source != self.heading_source {
            match source {
                HeadingSource::Gyro => tracing::info!(t, "heading from the Kalman filter with the gyro"),
                HeadingSource::GyroBiasPending => {
                    tracing::info!(t, "gyro bias pending; heading from calibrated odometry")
                }
                HeadingSource::Odometry if self.cfg.gyro.enabled && self.last_gyro.is_some() => {
                    tracing::warn!(t, "gyro silent; heading from calibrated odometry")
                }
                HeadingSource::Odometry => {}
            }
            if source != HeadingSource::Gyro {
                self.filter = None;
            }
            self.heading_source = source;
        }
    }

    /// One step to `t` at `v_mm_s` and `yaw_rate` (the paper's filter's, or the wheels'); `fused` what the fused
    /// filter integrates instead of the yaw rate.
    fn integrate_to(&mut self, t: Seconds, v_mm_s: f64, yaw_rate: f64, heading: StepHeading, fused: FusedRates) {
        self.v_total = v_mm_s;
        self.yaw_rate = yaw_rate;
        let Some(t0) = self.t_pose else {
            self.t_pose = Some(t);
            return;
        };
        let mut dt = (t - t0).max(0.0);
        if dt > self.cfg.odometry.max_gap_s {
            self.gaps += 1;
            tracing::warn!(gap_s = dt, "measurement gap; integrating only the first part");
            dt = self.cfg.odometry.max_gap_s;
        }
        let bias_var = if heading == StepHeading::Gyro {
            self.bias_var_rad()
        } else {
            0.0
        };
        let step = Step {
            distance: v_mm_s * 1e-3 * dt,
            turn: yaw_rate * dt,
            dt,
            heading,
            bias_var,
        };
        self.local.advance(&step, &self.cfg.pose_noise);
        self.gps.on_step(&step);
        let bias = match (heading, self.bias.bias()) {
            (StepHeading::Gyro, Some(b)) => b.to_radians(),
            _ => 0.0,
        };
        if let Some(filter) = &mut self.fused {
            filter.predict(&step, fused.gyro * dt, bias, fused.wheels * dt, &self.cfg.pose_noise);
        }
        if self.cfg.gyro.rest_correction {
            self.rest_correction.on_step(
                t0.max(t),
                &step,
                bias,
                self.cfg.gyro.rest_correction_max_s,
                &self.cfg.pose_noise,
            );
        }
        self.distance += step.distance.abs();
        self.t_pose = Some(t0.max(t));
    }

    /// The latest pose: local (dead reckoning, smooth) and global (anchored to GPS), with source and fix age.
    pub fn pose(&self) -> Pose {
        let local = PlanarPose {
            x: self.local.pose.x,
            y: self.local.pose.y,
            theta: self.local.pose.theta,
            cov: self.local.cov_array(),
        };
        Pose {
            t: self.t_latest,
            local,
            global: match &self.fused {
                Some(fused) => self.gps.global_of(&fused.pose()),
                None => self.gps.global(&self.local),
            },
            // In `fuse` mode the global pose is the fused filter's, so GPS is its source while that filter follows
            // the fixes, not while the switch's own anchor would.
            source: if self
                .fused
                .as_ref()
                .map_or(self.gps.state() == GpsState::Good, |f| f.following_gps(self.t_latest))
            {
                PoseSource::Gps
            } else {
                PoseSource::DeadReckoning
            },
            heading_source: self.heading_source,
            // The fix the global pose last took: the fused filter's in `fuse` mode.
            since_good_fix: match &self.fused {
                Some(_) => self.fused_fix,
                None => self.gps.last_good(),
            }
            .map(|(t, d)| FixAge {
                seconds: self.t_latest - t,
                metres: self.distance - d,
            }),
            speed: self.v_total * 1e-3,
            yaw_rate: self.yaw_rate,
            distance: self.distance,
        }
    }

    /// The filter's state and covariance while it runs.
    pub fn filter_state(&self) -> Option<FilterState> {
        self.filter.as_ref().map(|f| FilterState {
            x: [f.x[0], f.x[1], f.x[2]],
            p: std::array::from_fn(|i| f.p[(i / 3, i % 3)]),
        })
    }

    pub fn status(&self) -> EstimatorStatus {
        EstimatorStatus {
            heading_source: self.heading_source,
            gyro_bias: self.bias.status(),
            effective_axle: self.axle.status(),
            gps: self.gps.status(),
            distance: self.distance,
            measurements: self.measurements,
            rejected: self.rejected,
            saturated: self.saturated,
            late: self.late,
            gaps: self.gaps,
            filter_rejects: self.filter_rejects,
            rest_corrections: self.rest_corrections,
            rest_correction_m: self.rest_correction_m,
            filter: self.filter_state(),
            fused: self.fused.as_ref().map(FusedGlobal::status),
        }
    }

    /// A landmark at the current pose, in both representations.
    pub fn mark(&self, label: &str) -> Landmark {
        let pose = self.pose();
        Landmark {
            label: label.to_owned(),
            t: pose.t,
            time: None,
            local: pose.local,
            global: pose.global,
            source: pose.source,
        }
    }

    /// The dead-reckoned pose without covariance (for tests and evaluation).
    pub fn local_pose(&self) -> Pose2 {
        self.local.pose
    }
}

/// The SIPs kept for the gyro's silence before its time-out (`Estimator::uncovered`): 0.25 s at 10 Hz is three;
/// more is room for a faster SIP rate or a longer `gyro.timeout_s`, and past it the oldest is dropped (the next one
/// then integrates the longer interval).
const MAX_UNCOVERED_SIPS: usize = 16;

/// A gyro rate this many sigmas of its noise and bias uncertainty from zero is a turn, even while the latest SIP
/// says the wheels stand still: a standing robot's gyro gets that far once in millions of samples.
const GYRO_TURN_SIGMAS: f64 = 5.0;

/// What the fused filter turns by on a step: the raw gyro rate less the bias the step used (rad/s, gyro steps), or the
/// wheels' calibrated speed difference (m/s, odometry steps), which it turns by its own axle.
#[derive(Clone, Copy, Debug)]
struct FusedRates {
    gyro: f64,
    wheels: f64,
}

fn finite(m: &Measurement) -> bool {
    match m {
        Measurement::Wheels(w) => w.t.is_finite() && w.left.is_finite() && w.right.is_finite(),
        Measurement::Gyro(g) => g.t.is_finite() && g.rate.is_finite(),
        // The GPS switch checks the fix's own values and counts them.
        Measurement::Gps(f) => f.t.is_finite(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geodesy::{Geodetic, LocalFrame};
    use crate::measurement::GyroSource;

    /// A robot whose true beta is `TRUE_BETA` (alpha 1, l 0.6 m), driven by segments of a speed (m/s) and a yaw rate
    /// ramping between two values (rad/s): its wheels at 10 Hz reporting what the encoders counted over the period
    /// (no slip), its gyro at 100 Hz reading 0.3 deg/s above the truth while `gyro` says, GPS fixes at the truth at
    /// 2 Hz while `gps` says.
    struct Drive {
        frame: LocalFrame,
        truth: Pose2,
        k: u64,
        /// distance and turn since the last SIP
        counted: (f64, f64),
        out: Vec<Measurement>,
        /// no gyro sample after this time
        gyro_until: f64,
    }

    const TRUE_BETA: f64 = 200.0 / 180.0;

    /// Where the drives' local frames are anchored.
    const ORIGIN: Geodetic = Geodetic {
        lat: 34.018552,
        lon: -118.289507,
        height: 60.0,
    };

    impl Drive {
        /// A drive at [`ORIGIN`] with local +y north.
        fn north_up() -> Self {
            Drive {
                frame: LocalFrame::new(crate::geodesy::Datum {
                    origin: ORIGIN,
                    y_axis_bearing_deg: 0.0,
                }),
                truth: Pose2::default(),
                k: 0,
                counted: (0.0, 0.0),
                out: Vec::new(),
                gyro_until: f64::INFINITY,
            }
        }

        fn segment(&mut self, seconds: f64, speed: f64, yaw: (f64, f64), gyro: bool, gps: bool) {
            let n = (seconds * 100.0).round() as usize;
            for i in 0..n {
                self.k += 1;
                let t = self.k as f64 * 0.01;
                let yaw_rate = yaw.0 + (yaw.1 - yaw.0) * (i as f64 + 0.5) / n as f64;
                self.truth = kinematic_step(self.truth, speed * 0.01, yaw_rate * 0.01);
                self.counted.0 += speed * 0.01;
                self.counted.1 += yaw_rate * 0.01;
                if gyro && t <= self.gyro_until + 1e-9 {
                    self.out.push(Measurement::Gyro(GyroRate {
                        t,
                        rate: yaw_rate.to_degrees() + 0.3,
                        saturated: false,
                        source: GyroSource::Adc,
                    }));
                }
                if self.k.is_multiple_of(10) {
                    let (distance, turn) = std::mem::take(&mut self.counted);
                    let half = 0.5 * turn / 0.1 * TRUE_BETA * 600.0;
                    self.out.push(Measurement::Wheels(WheelSpeeds {
                        t,
                        left: distance / 0.1 * 1e3 - half,
                        right: distance / 0.1 * 1e3 + half,
                        odometry: None,
                    }));
                }
                if gps && self.k.is_multiple_of(50) {
                    let fix = self.fix_at(t, self.truth.x, self.truth.y);
                    self.out.push(fix);
                }
            }
        }

        /// A good fix at local (x, y) with the nominal sigma of 0.8 m.
        fn fix_at(&self, t: f64, x: f64, y: f64) -> Measurement {
            let p: Geodetic = self.frame.to_geodetic_at_datum_height(x, y);
            Measurement::Gps(GpsFix {
                t,
                lat: p.lat,
                lon: p.lon,
                sigma: 0.8,
                quality: GpsQuality::Good,
                height: Some(p.height),
                satellites: Some(8),
                speed: None,
                track: None,
                gps_time: None,
                receiver: None,
            })
        }

        /// An estimator configured by `cfg` after every measurement of the drive.
        fn estimate(&self, cfg: EstimatorConfig) -> Estimator {
            let mut est = Estimator::new(cfg);
            for m in &self.out {
                est.handle(m);
            }
            est
        }

        /// A quarter turn to the left in place: 0.5 s speeding up to 30 deg/s, 2.5 s at it, 0.5 s slowing down.
        fn quarter_turn(&mut self, gyro: bool, gps: bool) {
            let rate = 30f64.to_radians();
            self.segment(0.5, 0.0, (0.0, rate), gyro, gps);
            self.segment(2.5, 0.0, (rate, rate), gyro, gps);
            self.segment(0.5, 0.0, (rate, 0.0), gyro, gps);
        }
    }

    /// `mode = "fuse"`, beta configured 10 % short of the world's, the local fallback told not to use the learned
    /// axle: rests, drives and three quarter turns with the gyro and GPS, then the gyro and GPS lost for three more.
    /// Returns the estimator and the truth.
    fn gyro_lost_after_turns(learn: bool) -> (Estimator, Pose2) {
        let mut cfg = EstimatorConfig {
            mode: EstimatorMode::Fuse,
            ..EstimatorConfig::default()
        };
        cfg.odometry.alpha_left = 1.0;
        cfg.odometry.alpha_right = 1.0;
        cfg.odometry.beta = 1.0;
        cfg.odometry.axle_length_m = 0.6;
        cfg.axle.learn = learn;
        cfg.axle.use_in_fallback = false;
        let origin = ORIGIN;
        cfg.datum = Some(locd_types::Datum {
            lat: origin.lat,
            lon: origin.lon,
            height: origin.height,
            y_axis_bearing_deg: Some(0.0),
        });
        let mut drive = Drive::north_up();
        drive.segment(6.0, 0.0, (0.0, 0.0), true, true);
        drive.segment(4.0, 0.5, (0.0, 0.0), true, true);
        for _ in 0..3 {
            drive.quarter_turn(true, true);
            drive.segment(2.0, 0.5, (0.0, 0.0), true, true);
        }
        // Lost on a straight, so that every turn on the wheels is one the fused filter's axle alone turns.
        drive.segment(2.0, 0.5, (0.0, 0.0), false, false);
        for _ in 0..3 {
            drive.quarter_turn(false, false);
            drive.segment(2.0, 0.5, (0.0, 0.0), false, false);
        }
        let est = drive.estimate(cfg);
        (est, drive.truth)
    }

    #[test]
    fn in_fuse_mode_the_source_is_the_fused_filters_and_a_fix_it_refuses_is_dead_reckoning() {
        let origin = ORIGIN;
        let mut drive = Drive::north_up();
        drive.segment(6.0, 0.0, (0.0, 0.0), true, true);
        drive.segment(10.0, 0.5, (0.0, 0.0), true, true);
        // A reflection 4 m east with the nominal sigma: inside the switch's gate (5 sigmas plus a metre), far
        // outside the fused filter's, which has followed the fixes.
        // A quarter of a second after the last fix, the robot 0.125 m further north at 0.5 m/s.
        let t = drive.k as f64 * 0.01 + 0.25;
        let reflection = drive.fix_at(t, drive.truth.x + 4.0, drive.truth.y + 0.125);
        let run = |mode: EstimatorMode| {
            let cfg = EstimatorConfig {
                mode,
                datum: Some(locd_types::Datum {
                    lat: origin.lat,
                    lon: origin.lon,
                    height: origin.height,
                    y_axis_bearing_deg: Some(0.0),
                }),
                ..EstimatorConfig::default()
            };
            let mut est = drive.estimate(cfg);
            let before = est.pose();
            est.handle(&reflection);
            (before, est.pose(), est.status())
        };
        let (before, after, status) = run(EstimatorMode::Fuse);
        assert_eq!(before.source, PoseSource::Gps);
        assert!(
            status.fused.is_some_and(|f| f.fixes_rejected == 1 && !f.following_gps),
            "{status:?}"
        );
        assert_eq!(status.gps.state, GpsState::Good, "the switch took it");
        assert_eq!(after.source, PoseSource::DeadReckoning);
        // The last fix the pose took is the one before the reflection.
        let age = after.since_good_fix.expect("a fix was taken");
        assert!((age.seconds - 0.25).abs() < 1e-6, "{age:?}");
        // The paper's switch anchors on it and stays on GPS.
        let (_, after, _) = run(EstimatorMode::Switch);
        assert_eq!(after.source, PoseSource::Gps);
        assert!(
            after.since_good_fix.is_some_and(|a| a.seconds.abs() < 1e-9),
            "{after:?}"
        );
    }

    #[test]
    fn with_the_gyro_lost_the_fused_heading_turns_by_the_fused_filters_own_axle() {
        let (est, truth) = gyro_lost_after_turns(true);
        let s = est.status();
        assert_eq!(s.heading_source, HeadingSource::Odometry);
        let fused = s.fused.expect("the fused filter started on GPS");
        assert_eq!(fused.turns_observed, 3, "{fused:?}");
        // Within 1 % (a spell counts the held SIP's speeds of the period before, as the scalar learner does).
        assert!((fused.beta - TRUE_BETA).abs() < 0.012, "{fused:?}");
        assert!(fused.beta_sigma < 0.04, "{fused:?}");
        // The local pose's fallback keeps the configured beta (told so): three quarter turns overturned by 11 %.
        let local_error = (est.local_pose().theta - truth.theta).to_degrees();
        assert!((local_error - 30.0).abs() < 1.0, "{local_error}");
        // The fused heading turned by the axle it learned: off by that 1 % of the 270 degrees.
        let global = est.pose().global.unwrap().pose;
        let fused_error = (global.theta - truth.theta).to_degrees();
        let expected = 270.0 * (fused.beta / TRUE_BETA - 1.0);
        assert!((fused_error + expected).abs() < 0.3, "{fused_error} vs {expected}");
        assert!(fused_error.abs() < 4.0, "{fused_error}");
        // Without learning, the fused filter's axle is the configured one, and its heading as far off as the local.
        let (est, truth) = gyro_lost_after_turns(false);
        let unlearned = (est.pose().global.unwrap().pose.theta - truth.theta).to_degrees();
        assert!((unlearned - 30.0).abs() < 1.0, "{unlearned}");
        let fused = est.status().fused.unwrap();
        assert_eq!((fused.turns_observed, fused.beta), (0, 1.0));
    }

    #[test]
    fn a_turn_from_rest_keeps_what_the_gyro_measured_before_the_next_sip_says_the_wheels_moved() {
        let mut cfg = EstimatorConfig::default();
        cfg.odometry.alpha_left = 1.0;
        cfg.odometry.alpha_right = 1.0;
        cfg.odometry.beta = TRUE_BETA;
        cfg.odometry.axle_length_m = 0.6;
        let mut drive = Drive::north_up();
        // A rest long enough to measure the bias, then quarter turns in place from rest, each on the SIPs' grid: the
        // first 0.1 s of each ramp (0.3 degrees at 60 deg/s^2) comes before any SIP says the wheels moved.
        drive.segment(6.0, 0.0, (0.0, 0.0), true, false);
        for _ in 0..4 {
            drive.quarter_turn(true, false);
            drive.segment(1.0, 0.0, (0.0, 0.0), true, false);
        }
        let est = drive.estimate(cfg);
        assert_eq!(est.status().heading_source, HeadingSource::Gyro);
        let error = (est.local_pose().theta - drive.truth.theta).to_degrees();
        assert!(
            error.abs() < 0.05,
            "four turns from rest: heading {error:.3} degrees off"
        );
    }

    /// The estimator's heading error, degrees, after a drive into a quarter turn in place (no rest before it) whose
    /// gyro falls silent for good at `lost` seconds; wheels exact (beta configured as the world's), gyro at 100 Hz.
    fn heading_error_with_the_gyro_lost_at(lost: f64) -> f64 {
        let mut cfg = EstimatorConfig::default();
        cfg.odometry.alpha_left = 1.0;
        cfg.odometry.alpha_right = 1.0;
        cfg.odometry.beta = TRUE_BETA;
        cfg.odometry.axle_length_m = 0.6;
        cfg.gyro.initial_bias_deg_s = Some(0.3);
        let mut drive = Drive::north_up();
        drive.gyro_until = lost;
        drive.segment(2.0, 0.5, (0.0, 0.0), true, false);
        drive.quarter_turn(true, false);
        drive.segment(1.0, 0.0, (0.0, 0.0), true, false);
        let est = drive.estimate(cfg);
        assert_eq!(est.status().heading_source == HeadingSource::Gyro, lost > 6.5);
        (est.local_pose().theta - drive.truth.theta).to_degrees()
    }

    #[test]
    fn with_the_gyro_lost_anywhere_in_a_turn_the_heading_turns_as_the_robot_did() {
        // The turn runs from 2 s to 5.5 s: 0.5 s speeding up, 2.5 s at 30 deg/s, 0.5 s slowing down. Losses on and off the
        // SIPs' 0.1 s grid, before, through and after it, and none.
        for i in 0..56 {
            let lost = 1.9 + 0.07 * f64::from(i);
            let error = heading_error_with_the_gyro_lost_at(lost);
            // The SIP after a loss between two SIPs says its whole period's mean rate for the part of it after the
            // loss: on the turn's 60 deg/s^2 ramps, under 0.1 degrees. The whole gap since the last sample
            // integrated at the speeds of the SIP that finds the gyro timed out is up to 2.1 degrees off either way.
            assert!(
                error.abs() < 0.12,
                "gyro lost at {lost:.2} s: heading {error:.3} degrees off"
            );
        }
        assert!(heading_error_with_the_gyro_lost_at(100.0).abs() < 0.05);
    }
}
