//! The gyro's bias: estimated at start-up while the wheels report standing still, re-estimated whenever the robot
//! stands still again (zero-velocity update), so slow drift is tracked without a restart.
//!
//! The paper measured its 0.4 deg/s once and held it constant; the QRS14's bias wanders with temperature, and the
//! robot stands still often enough to follow it. Samples within `still_settle_s` of either end of a still spell are
//! not used: the chassis rocks after stopping, and a SIP reports the start of motion up to one SIP period after the
//! gyro already sees it.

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
    /// The bias is known; the gyro can be trusted.
    Known,
}

/// What the estimator reports about the bias.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GyroBiasStatus {
    pub state: GyroBiasState,
    /// deg/s, present once known
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bias_deg_s: Option<f64>,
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

/// The bias estimator. Feed it every raw gyro sample with whether the robot stands still right now.
#[derive(Clone, Debug)]
pub struct GyroBiasEstimator {
    cfg: GyroBiasConfig,
    state: GyroBiasState,
    bias: Option<f64>,
    spread: Option<f64>,
    samples: u64,
    restarts: u32,
    zupt_updates: u32,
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
            bias: cfg.initial_bias_deg_s,
            spread: None,
            samples: 0,
            restarts: 0,
            zupt_updates: 0,
            spell: None,
        }
    }

    /// The bias in deg/s, once known.
    pub fn bias(&self) -> Option<f64> {
        self.bias
    }

    pub fn status(&self) -> GyroBiasStatus {
        GyroBiasStatus {
            state: self.state,
            bias_deg_s: self.bias,
            spread_deg_s: self.spread,
            samples: self.samples,
            restarts: self.restarts,
            zupt_updates: self.zupt_updates,
        }
    }

    /// One raw sample (deg/s) at time t; `still` is whether the wheels report standing still (None: unknown, as
    /// before the first SIP or when SIPs stopped).
    pub fn on_sample(&mut self, t: f64, rate_deg_s: f64, still: Option<bool>) {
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
                    self.bias = Some(spell.mean());
                    self.spread = Some(spell.spread());
                    self.samples = spell.n;
                    spell.n_at_last_update = spell.n;
                    self.state = GyroBiasState::Known;
                    tracing::info!(
                        bias_deg_s = spell.mean(),
                        spread_deg_s = spell.spread(),
                        samples = spell.n,
                        "gyro bias estimated; gyro trusted"
                    );
                }
            }
            GyroBiasState::Known => {
                // A long still spell updates once per window, each time from all its samples so far.
                let window = self.cfg.zupt_window_s;
                let per_window = spell.n as f64 / span.max(1e-9) * window;
                if span >= window && spell.n > 0 && (spell.n - spell.n_at_last_update) as f64 >= per_window {
                    let w = self.cfg.zupt_weight;
                    let old = self.bias.unwrap_or(spell.mean());
                    let new = (1.0 - w) * old + w * spell.mean();
                    spell.n_at_last_update = spell.n;
                    self.bias = Some(new);
                    self.spread = Some(spell.spread());
                    self.samples = spell.n;
                    self.zupt_updates += 1;
                    tracing::debug!(bias_deg_s = new, previous = old, "gyro bias re-estimated while still");
                }
            }
        }
    }

    fn end_spell(&mut self, t: f64) {
        if self.spell.take().is_some() && self.state == GyroBiasState::Estimating {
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
        let mut est = GyroBiasEstimator::new(&cfg());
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
}
