//! The gyro's bias as a state with its variance: observed at start-up while the wheels report standing still,
//! whenever the robot stands still again (zero-velocity update), and on straight stretches from the wheels' yaw
//! rate, so the gyro can be used from its first sample and slow drift is tracked without a restart.
//!
//! The paper measured its 0.4 deg/s once and held it constant; the QRS14's bias wanders with temperature. A rest
//! measures it to a few thousandths of a deg/s within seconds. Driving straight, the gyro minus the wheels' yaw
//! rate is the bias plus whatever skid-steer slip makes the wheels report: a weak observation (about 1 deg/s over
//! 10 s in the emulated world), but one that needs no rest. Samples within `still_settle_s` of either end of a
//! still spell are not used: the chassis rocks after stopping, and a SIP reports the start of motion up to one SIP
//! period after the gyro already sees it.

use super::config::GyroBiasConfig;
use serde::Serialize;
use std::collections::VecDeque;

/// Where the bias estimate stands.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GyroBiasState {
    /// No estimate yet, and the robot is not (known to be) standing still.
    WaitingForStill,
    /// The start-up window is running.
    Estimating,
    /// A rest (or the configuration) has measured the bias.
    Known,
}

/// What the estimator reports about the bias.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GyroBiasStatus {
    pub state: GyroBiasState,
    /// deg/s, present once the gyro is used (known, or `trust_before_rest`)
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bias_deg_s: Option<f64>,
    /// 1-sigma of the bias estimate, deg/s
    pub sigma_deg_s: f64,
    /// straight stretches that observed the bias
    pub straight_updates: u32,
    /// standard deviation of the samples of the last estimate, deg/s
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spread_deg_s: Option<f64>,
    /// samples behind the current estimate
    pub samples: u64,
    /// start-up windows abandoned because the robot moved
    pub restarts: u32,
    /// zero-velocity re-estimates since start-up
    pub zupt_updates: u32,
}

#[derive(Clone, Debug, Default)]
struct StillSpell {
    start: f64,
    /// samples not yet known to be clear of the spell's end
    pending: VecDeque<(f64, f64)>,
    n: u64,
    sum: f64,
    sum_sq: f64,
    /// samples at the last zero-velocity update of this spell
    n_at_last_update: u64,
}

impl StillSpell {
    fn mean(&self) -> f64 {
        self.sum / self.n as f64
    }

    fn spread(&self) -> f64 {
        if self.n < 2 {
            return 0.0;
        }
        let m = self.mean();
        ((self.sum_sq - self.n as f64 * m * m) / (self.n - 1) as f64)
            .max(0.0)
            .sqrt()
    }
}

/// A straight stretch being averaged: the gyro minus the wheels' yaw rate, deg/s.
#[derive(Clone, Copy, Debug)]
struct StraightWindow {
    start: f64,
    n: u64,
    sum: f64,
    /// the wheels' yaw rate summed, deg/s
    wheels_sum: f64,
}

/// A straight stretch that observed the bias: what the gyro and the wheels said over it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StraightObservation {
    /// the raw gyro rate averaged over the stretch, deg/s
    pub rate_deg_s: f64,
    /// the wheels' yaw rate (through the configured beta) averaged over the stretch, deg/s
    pub wheels_yaw_deg_s: f64,
    /// the stretch's duration, seconds
    pub duration_s: f64,
    /// the variance of the wheels' averaged yaw rate from their slip, (deg/s)^2 (`straight_yaw_sigma_deg_s`^2)
    pub var: f64,
}

/// The bias estimator. Feed it every raw gyro sample with whether the robot stands still right now, and, while it
/// moves, the wheels' yaw rate.
#[derive(Clone, Debug)]
pub struct GyroBiasEstimator {
    cfg: GyroBiasConfig,
    state: GyroBiasState,
    /// deg/s
    mean: f64,
    /// (deg/s)^2
    var: f64,
    /// time of the last sample, for the bias's random walk
    t_last: Option<f64>,
    straight: Option<StraightWindow>,
    straight_updates: u32,
    spread: Option<f64>,
    samples: u64,
    restarts: u32,
    zupt_updates: u32,
    /// rests that observed the bias (start-up window, cut-short start-up rest, zero-velocity update)
    rests: u32,
    spell: Option<StillSpell>,
}

impl GyroBiasEstimator {
    pub fn new(cfg: &GyroBiasConfig) -> Self {
        GyroBiasEstimator {
            cfg: cfg.clone(),
            state: if cfg.initial_bias_deg_s.is_some() {
                GyroBiasState::Known
            } else {
                GyroBiasState::WaitingForStill
            },
            mean: cfg.initial_bias_deg_s.unwrap_or(0.0),
            var: match cfg.initial_bias_deg_s {
                Some(_) => cfg.initial_bias_sigma_deg_s.powi(2),
                None => cfg.unknown_bias_sigma_deg_s.powi(2),
            },
            t_last: None,
            straight: None,
            straight_updates: 0,
            spread: None,
            samples: 0,
            restarts: 0,
            zupt_updates: 0,
            rests: 0,
            spell: None,
        }
    }

    /// The bias in deg/s, when the gyro is to be used: once a rest measured it, or at once with
    /// `trust_before_rest`.
    pub fn bias(&self) -> Option<f64> {
        (self.state == GyroBiasState::Known || self.cfg.trust_before_rest).then_some(self.mean)
    }

    /// The bias estimate's variance, (deg/s)^2.
    pub fn variance(&self) -> f64 {
        self.var
    }

    /// Rests that observed the bias so far: the count goes up when a rest has just measured it.
    pub fn rest_observations(&self) -> u32 {
        self.rests
    }

    /// One raw sample (deg/s) at time t while the wheels move, with the wheels' yaw rate (deg/s, calibrated, from
    /// a fresh SIP). Call after [`GyroBiasEstimator::on_sample`] for the same sample. A straight stretch of
    /// `straight_window_s` observes the bias by its mean of gyro minus wheels; the stretch is returned when it does.
    pub fn on_moving_sample(&mut self, t: f64, rate_deg_s: f64, wheels_yaw_deg_s: f64) -> Option<StraightObservation> {
        let limit = self.cfg.straight_max_rate_deg_s;
        if wheels_yaw_deg_s.abs() > limit || (rate_deg_s - self.mean).abs() > limit {
            self.straight = None;
            return None;
        }
        let window = self.straight.get_or_insert(StraightWindow {
            start: t,
            n: 0,
            sum: 0.0,
            wheels_sum: 0.0,
        });
        window.n += 1;
        window.sum += rate_deg_s - wheels_yaw_deg_s;
        window.wheels_sum += wheels_yaw_deg_s;
        if t - window.start >= self.cfg.straight_window_s {
            let n = window.n as f64;
            let z = window.sum / n;
            let wheels = window.wheels_sum / n;
            let duration_s = t - window.start;
            self.straight = None;
            observe(
                &mut self.mean,
                &mut self.var,
                z,
                self.cfg.straight_yaw_sigma_deg_s.powi(2),
            );
            self.straight_updates += 1;
            tracing::debug!(observed = z, bias_deg_s = self.mean, "gyro bias observed on a straight");
            return Some(StraightObservation {
                rate_deg_s: z + wheels,
                wheels_yaw_deg_s: wheels,
                duration_s,
                var: self.cfg.straight_yaw_sigma_deg_s.powi(2),
            });
        }
        None
    }

    pub fn status(&self) -> GyroBiasStatus {
        GyroBiasStatus {
            state: self.state,
            bias_deg_s: self.bias(),
            sigma_deg_s: self.var.sqrt(),
            straight_updates: self.straight_updates,
            spread_deg_s: self.spread,
            samples: self.samples,
            restarts: self.restarts,
            zupt_updates: self.zupt_updates,
        }
    }

    /// One raw sample (deg/s) at time t; `still` is whether the wheels report standing still (None: unknown, as
    /// before the first SIP or when SIPs stopped).
    pub fn on_sample(&mut self, t: f64, rate_deg_s: f64, still: Option<bool>) {
        if let Some(t0) = self.t_last {
            self.var += self.cfg.bias_walk_deg_s_per_sqrt_s.powi(2) * (t - t0).max(0.0);
        }
        self.t_last = Some(self.t_last.map_or(t, |t0| t0.max(t)));
        if still != Some(false) {
            self.straight = None;
        }
        if still != Some(true) {
            self.end_spell(t);
            return;
        }
        let settle = self.cfg.still_settle_s;
        let spell = self.spell.get_or_insert_with(|| StillSpell {
            start: t,
            ..Default::default()
        });
        if t - spell.start >= settle {
            spell.pending.push_back((t, rate_deg_s));
        }
        while let Some(&(ts, r)) = spell.pending.front() {
            if ts > t - settle {
                break;
            }
            spell.pending.pop_front();
            spell.n += 1;
            spell.sum += r;
            spell.sum_sq += r * r;
        }
        // Seconds of samples the spell holds, measured from its first usable sample.
        let span = t - spell.start - 2.0 * settle;
        match self.state {
            GyroBiasState::WaitingForStill | GyroBiasState::Estimating => {
                self.state = GyroBiasState::Estimating;
                if span >= self.cfg.bias_window_s && spell.n > 0 {
                    let (mean, spread, n) = (spell.mean(), spell.spread(), spell.n);
                    observe(&mut self.mean, &mut self.var, mean, spread * spread / n as f64);
                    self.spread = Some(spread);
                    self.samples = spell.n;
                    spell.n_at_last_update = spell.n;
                    self.state = GyroBiasState::Known;
                    self.rests += 1;
                    tracing::info!(
                        bias_deg_s = self.mean,
                        spread_deg_s = spread,
                        samples = n,
                        "gyro bias measured at rest"
                    );
                }
            }
            GyroBiasState::Known => {
                // A long still spell updates once per window, each time from all its samples so far.
                let window = self.cfg.zupt_window_s;
                let per_window = spell.n as f64 / span.max(1e-9) * window;
                if span >= window && spell.n > 0 && (spell.n - spell.n_at_last_update) as f64 >= per_window {
                    let w = self.cfg.zupt_weight;
                    let old = self.mean;
                    let new = (1.0 - w) * old + w * spell.mean();
                    spell.n_at_last_update = spell.n;
                    self.mean = new;
                    let spread = spell.spread();
                    self.var = (1.0 - w).powi(2) * self.var + w * w * spread * spread / spell.n as f64;
                    self.spread = Some(spread);
                    self.samples = spell.n;
                    self.zupt_updates += 1;
                    self.rests += 1;
                    tracing::debug!(bias_deg_s = new, previous = old, "gyro bias re-estimated while still");
                }
            }
        }
    }

    fn end_spell(&mut self, t: f64) {
        let Some(spell) = self.spell.take() else { return };
        if self.state == GyroBiasState::Estimating {
            // A rest too short for the window still measures the bias far better than driving does: its samples
            // are an observation like the window's, once there are enough of them to trust their spread.
            if spell.n >= MIN_REST_SAMPLES {
                let spread = spell.spread();
                observe(
                    &mut self.mean,
                    &mut self.var,
                    spell.mean(),
                    spread * spread / spell.n as f64,
                );
                self.spread = Some(spread);
                self.samples = spell.n;
                self.rests += 1;
            }
            self.restarts += 1;
            self.state = GyroBiasState::WaitingForStill;
            tracing::warn!(
                t,
                restarts = self.restarts,
                "robot moved during the gyro bias window; starting it again"
            );
        }
    }
}

/// Samples an interrupted start-up rest needs before it counts as an observation of the bias: fewer, and their
/// spread (the observation's variance) is itself too uncertain to weigh them by.
const MIN_REST_SAMPLES: u64 = 30;

/// A scalar Kalman update of an estimate (`mean`, `var`) with an observation `z` of variance `r`.
fn observe(mean: &mut f64, var: &mut f64, z: f64, r: f64) {
    let k = if *var + r > 0.0 { *var / (*var + r) } else { 1.0 };
    *mean += k * (z - *mean);
    *var *= 1.0 - k;
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn cfg() -> GyroBiasConfig {
        GyroBiasConfig::default()
    }

    #[test]
    fn papers_bias_with_noise_comes_out_within_a_hundredth_of_a_degree_per_second() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.1).unwrap();
        let mut est = GyroBiasEstimator::new(&cfg());
        let mut t = 0.0;
        while est.status().state != GyroBiasState::Known {
            let raw: f64 = 0.4 + noise.sample(&mut rng);
            // 12-bit ADC quantisation (0.031 deg/s per count), as on the QRS14 board.
            let q = (raw / 0.031).round() * 0.031;
            est.on_sample(t, q, Some(true));
            t += 0.01;
            assert!(t < 6.0, "bias not known after 6 s of standing still");
        }
        let b = est.bias().unwrap();
        assert!((b - 0.4).abs() < 0.01, "bias {b}");
        assert!(t >= 5.0, "the window is 5 s, done at {t}");
    }

    #[test]
    fn moving_during_the_window_restarts_it_and_says_so() {
        let mut est = GyroBiasEstimator::new(&GyroBiasConfig {
            trust_before_rest: false,
            ..cfg()
        });
        let mut t = 0.0;
        for _ in 0..300 {
            est.on_sample(t, 0.4, Some(true));
            t += 0.01;
        }
        assert_eq!(est.status().state, GyroBiasState::Estimating);
        // The robot is pushed: the gyro sees 10 deg/s and the wheels move.
        est.on_sample(t, 10.0, Some(false));
        assert_eq!(est.status().state, GyroBiasState::WaitingForStill);
        assert_eq!(est.status().restarts, 1);
        assert_eq!(est.bias(), None);
        for _ in 0..570 {
            t += 0.01;
            est.on_sample(t, 0.4, Some(true));
        }
        assert_eq!(est.status().state, GyroBiasState::Known);
        assert!((est.bias().unwrap() - 0.4).abs() < 1e-12);
    }

    #[test]
    fn a_configured_bias_is_trusted_at_once_and_refined_while_still() {
        let mut est = GyroBiasEstimator::new(&GyroBiasConfig {
            initial_bias_deg_s: Some(0.35),
            ..cfg()
        });
        assert_eq!(est.status().state, GyroBiasState::Known);
        assert_eq!(est.bias(), Some(0.35));
        for k in 0..400 {
            est.on_sample(k as f64 * 0.01, 0.41, Some(true));
        }
        assert_eq!(est.status().zupt_updates, 1);
        assert!((est.bias().unwrap() - 0.38).abs() < 1e-9, "{:?}", est.bias());
    }

    #[test]
    fn unknown_stillness_never_starts_the_window() {
        let mut est = GyroBiasEstimator::new(&cfg());
        for k in 0..1000 {
            est.on_sample(k as f64 * 0.01, 0.4, None);
        }
        assert_eq!(est.status().state, GyroBiasState::WaitingForStill);
        assert_eq!(est.status().restarts, 0);
    }

    #[test]
    fn drift_is_tracked_by_zero_velocity_updates() {
        let mut est = GyroBiasEstimator::new(&cfg());
        let mut t = 0.0;
        let mut bias = 0.4;
        for _cycle in 0..6 {
            // 4 s standing, then 10 s driving while the bias drifts up by 0.05 deg/s.
            let stop = t + 6.0;
            while t < stop {
                est.on_sample(t, bias, Some(true));
                t += 0.01;
            }
            let go = t + 10.0;
            while t < go {
                est.on_sample(t, bias + 5.0, Some(false));
                t += 0.01;
            }
            bias += 0.05;
        }
        let stop = t + 30.0;
        while t < stop {
            est.on_sample(t, bias, Some(true));
            t += 0.01;
        }
        assert!(est.status().zupt_updates >= 5);
        assert!(
            (est.bias().unwrap() - bias).abs() < 0.002,
            "{} vs {}",
            est.bias().unwrap(),
            bias
        );
    }

    #[test]
    fn trusted_before_any_rest_the_bias_starts_at_zero_with_its_prior_and_its_variance_walks() {
        let mut est = GyroBiasEstimator::new(&cfg());
        assert_eq!(est.bias(), Some(0.0));
        assert_eq!(est.status().state, GyroBiasState::WaitingForStill);
        assert_eq!(est.status().sigma_deg_s, 1.0);
        for k in 0..=1000 {
            est.on_sample(k as f64 * 0.01, 0.4, Some(false));
        }
        // 10 s of wander at 0.001 deg/s/sqrt(s): variance 1 + 1e-5.
        assert!((est.variance() - (1.0 + 1e-5)).abs() < 1e-12, "{}", est.variance());
    }

    /// Drives straight for `windows` windows of 10 s with the gyro reading 0.4 deg/s plus noise and the wheels'
    /// yaw rate off by a slip error drawn per window with sigma 1.2 deg/s (what the config assumes).
    fn drive_straight(est: &mut GyroBiasEstimator, windows: usize, wheels_yaw_offset: f64, seed: u64) {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let slip = Normal::new(0.0, 1.2).unwrap();
        let noise = Normal::new(0.0, 0.05).unwrap();
        let mut t = 0.0;
        for _ in 0..windows {
            let wheels: f64 = wheels_yaw_offset + slip.sample(&mut rng);
            for _ in 0..1002 {
                let gyro = 0.4 + wheels_yaw_offset + noise.sample(&mut rng);
                est.on_sample(t, gyro, Some(false));
                est.on_moving_sample(t, gyro, wheels);
                t += 0.01;
            }
            // A moment of turning ends the straight; the next one starts afresh.
            est.on_sample(t, 20.4, Some(false));
            est.on_moving_sample(t, 20.4, 20.0);
            t += 0.01;
        }
    }

    #[test]
    fn straight_stretches_observe_the_bias_with_the_wheels_slip_as_noise() {
        let mut est = GyroBiasEstimator::new(&cfg());
        drive_straight(&mut est, 36, 0.0, 3);
        let status = est.status();
        assert_eq!(status.straight_updates, 36);
        // 36 observations of sigma 1.2 on a prior of 1: sigma 1 / sqrt(1 + 36 / 1.44) = 0.196.
        assert!((status.sigma_deg_s - 0.196).abs() < 0.002, "{status:?}");
        let b = est.bias().unwrap();
        assert!((b - 0.4).abs() < 3.0 * status.sigma_deg_s, "{b}");
        assert_eq!(status.state, GyroBiasState::WaitingForStill);
    }

    #[test]
    fn turns_do_not_observe_the_bias() {
        let mut est = GyroBiasEstimator::new(&cfg());
        // Turning at 20 deg/s: the gyro and the wheels both see it.
        drive_straight(&mut est, 5, 20.0, 4);
        assert_eq!(est.status().straight_updates, 0);
        assert_eq!(est.bias(), Some(0.0));
    }

    #[test]
    fn a_rest_after_driving_replaces_the_straights_estimate_by_its_much_better_one() {
        let mut est = GyroBiasEstimator::new(&cfg());
        drive_straight(&mut est, 10, 0.0, 5);
        let t0 = 200.0;
        for k in 0..600 {
            est.on_sample(t0 + k as f64 * 0.01, 0.41, Some(true));
        }
        assert_eq!(est.status().state, GyroBiasState::Known);
        // The rest's samples all read 0.41: its variance is 0, so it takes over entirely.
        assert!((est.bias().unwrap() - 0.41).abs() < 1e-12, "{:?}", est.bias());
        assert!(est.status().sigma_deg_s < 1e-3);
    }

    #[test]
    fn a_rest_cut_short_before_the_window_still_observes_the_bias() {
        let mut est = GyroBiasEstimator::new(&cfg());
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let noise = Normal::new(0.0, 0.05).unwrap();
        // 3 s still (2.4 s of usable samples), then driving off: the 5 s window never completes.
        let mut t = 0.0;
        while t < 3.0 {
            est.on_sample(t, 0.4 + noise.sample(&mut rng), Some(true));
            t += 0.01;
        }
        est.on_sample(t, 0.4, Some(false));
        let status = est.status();
        assert_eq!(status.state, GyroBiasState::WaitingForStill);
        assert_eq!(status.restarts, 1);
        assert!((est.bias().unwrap() - 0.4).abs() < 0.015, "{:?}", est.bias());
        // About 0.05 / sqrt(240) deg/s.
        assert!(status.sigma_deg_s > 0.002 && status.sigma_deg_s < 0.005, "{status:?}");
    }
}
