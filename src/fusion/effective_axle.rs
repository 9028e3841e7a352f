//! The effective axle (the paper's beta times the nominal axle) learned online from the gyro while the robot turns.
//!
//! Equation 6 says the yaw rate is (vR - vL) / B, with B = alpha beta l on calibrated speeds. While the gyro is
//! trusted and the robot turns, the gyro's bias-corrected turn G over a spell and the wheels' speed difference
//! integrated over the same spell, D = sum (vR - vL) dt, observe k = 1 / B as G / D. One spell is one observation,
//! not one sample per gyro reading: what leaves G / D off the chassis's k is the turn's slip, which stays correlated
//! over a turn (the gyro's own noise, 0.06 deg/s, averages out within a spell), so counting samples would claim an
//! accuracy the data do not have. The observations are combined as a scalar Kalman filter on k, starting from the
//! configured beta, with each spell's variance
//!
//!   var(k_obs) = k^2 (turn_slip_sigma^2 + side_slip_sigma^2 (L^2 + R^2) / D^2) + var(bias) T^2 / D^2,
//!
//! L and R being each side's speed integrated over the spell. The first term is the turn's own slip (the chassis
//! skids more or less through this turn than on average); the second each side's slip, correlated over longer than a
//! turn, which puts side_slip L and side_slip R of error into D: small against D when turning in place (L = -R =
//! D / 2), but on an arc, where both sides roll forward and D is their small difference, the larger part; the third a
//! bias error held over the spell's T seconds, which turns G by bias T.
//!
//! Slip spells. A skid-steer robot's turn slip is a property of the chassis on its floor, and the effective axle is
//! exactly that; but a spell where one side spins (a loose patch, a wheel off the ground) or the robot is pushed
//! gives a ratio that says nothing about the chassis. Such a spell lies far outside what the usual slip makes: an
//! observation farther than `gate_sigmas` combined sigmas from the estimate is not used and is counted. A spell
//! whose wheels turn the other way from the gyro is always refused.
//!
//! What it is for: the local pose's odometry fallback when the gyro is lost uses the learned k instead of the
//! configured beta (once `min_turns` spells observed it); the paper's filter keeps the configured beta, so with the
//! gyro present nothing the estimator streams changes. Every spell this learner takes is also handed out
//! (`TurnSpellObservation`) for `mode = "fuse"`, whose filter carries k as a state beside the gyro bias and takes
//! the spell as a joint measurement of both (`fusion::fused_global`). The scalar learner stays for the local pose,
//! which is the same in both modes and must stay so in `switch` mode; it starts at power-up, where the fused filter
//! starts only on GPS, and gives the fused filter its prior.

use super::config::EffectiveAxleConfig;
use serde::Serialize;

/// What the estimator reports about the learned effective axle (STATUS `effective_axle`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EffectiveAxleStatus {
    /// The learned beta in the paper's definition (on encoder speeds), what `[estimator.odometry] beta` means.
    pub beta: f64,
    /// Its 1-sigma.
    pub beta_sigma: f64,
    /// The learned effective axle alpha beta l, metres (the divisor of equation 6 for calibrated speeds).
    pub axle_m: f64,
    /// Turning spells that observed it.
    pub turns: u32,
    /// Spells refused: outside the gate (slip unlike the usual) or wheels turning against the gyro.
    pub rejected: u32,
    /// Whether the odometry fallback uses it (enough turns, `axle.use_in_fallback`).
    pub in_use: bool,
}

/// A turning spell the learner took (inside its gate): what the gyro and the wheels said over it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TurnSpellObservation {
    /// the gyro's turn over the spell, rad, with the bias the samples were corrected by (which stays the same through
    /// a spell: the bias estimator moves it only at rests and on straights, both of which end a spell)
    pub turn: f64,
    /// the wheels' calibrated speed difference integrated over the spell, vR - vL, metres
    pub wheels_m: f64,
    /// the spell's duration, seconds
    pub duration_s: f64,
    /// the variance of the turn the wheels give through the true k from the chassis's slip alone, rad^2 (the turn's
    /// own slip and each side's): k^2 (turn_slip^2 D^2 + side_slip^2 (L^2 + R^2)), at the learner's k
    pub slip_var: f64,
}

/// A turning spell being integrated.
#[derive(Clone, Copy, Debug)]
struct TurnSpell {
    start: f64,
    /// the gyro's bias-corrected turn, rad
    turn: f64,
    /// (vR - vL) dt summed, mm
    wheels: f64,
    /// vL dt and vR dt summed, mm
    left: f64,
    right: f64,
    /// sign of the turn
    sign: f64,
}

/// The online estimate of k = 1 / B, rad per mm of wheel-speed difference integrated.
#[derive(Clone, Debug)]
pub struct EffectiveAxleEstimator {
    cfg: EffectiveAxleConfig,
    /// alpha l, mm: B = alpha beta l, so beta = 1 / (k alpha l)
    alpha_l_mm: f64,
    k: f64,
    var: f64,
    spell: Option<TurnSpell>,
    turns: u32,
    rejected: u32,
}

impl EffectiveAxleEstimator {
    /// Starts at the configured effective axle `beta_l_mm` (alpha beta l), with `prior_sigma` relative 1-sigma.
    pub fn new(cfg: &EffectiveAxleConfig, alpha_l_mm: f64, beta_l_mm: f64) -> Self {
        let k = 1.0 / beta_l_mm;
        EffectiveAxleEstimator {
            cfg: cfg.clone(),
            alpha_l_mm,
            k,
            var: (cfg.prior_sigma * k).powi(2),
            spell: None,
            turns: 0,
            rejected: 0,
        }
    }

    /// One trusted gyro sample while the wheels move: the bias-corrected rate (rad/s), the held wheels' calibrated
    /// speeds (vL, vR, mm/s), the interval it covers (s) and the bias's variance ((rad/s)^2). `moving` false (a
    /// stop, a stale SIP, the gyro untrusted) ends any spell. A spell this sample ended and the learner took is
    /// returned.
    pub fn on_sample(
        &mut self,
        t: f64,
        rate: f64,
        wheels: (f64, f64),
        dt: f64,
        bias_var: f64,
        moving: bool,
    ) -> Option<TurnSpellObservation> {
        if !self.cfg.learn {
            return None;
        }
        let turning = moving && rate.abs() >= self.cfg.min_turn_rate_deg_s.to_radians();
        let same_turn = self
            .spell
            .is_some_and(|s| turning && s.sign == rate.signum() && t - s.start < self.cfg.max_spell_s);
        let ended = if same_turn { None } else { self.end_spell(t, bias_var) };
        if turning {
            let spell = self.spell.get_or_insert(TurnSpell {
                start: t,
                turn: 0.0,
                wheels: 0.0,
                left: 0.0,
                right: 0.0,
                sign: rate.signum(),
            });
            let (v_left, v_right) = wheels;
            spell.turn += rate * dt;
            spell.wheels += (v_right - v_left) * dt;
            spell.left += v_left * dt;
            spell.right += v_right * dt;
        }
        ended
    }

    fn end_spell(&mut self, t: f64, bias_var: f64) -> Option<TurnSpellObservation> {
        let spell = self.spell.take()?;
        if spell.turn.abs() < self.cfg.min_spell_turn_deg.to_radians() {
            return None;
        }
        if spell.wheels * spell.turn <= 0.0 {
            self.rejected += 1;
            tracing::debug!(
                turn_deg = spell.turn.to_degrees(),
                wheels_mm = spell.wheels,
                "turn with the wheels against the gyro; not used for the effective axle"
            );
            return None;
        }
        let z = spell.turn / spell.wheels;
        let held = (t - spell.start).max(0.0);
        let d2 = spell.wheels * spell.wheels;
        let sides = (spell.left * spell.left + spell.right * spell.right) / d2;
        let slip = self.k * self.k * (self.cfg.turn_slip_sigma.powi(2) + self.cfg.side_slip_sigma.powi(2) * sides);
        let r = slip + bias_var * held * held / d2;
        let innovation = z - self.k;
        if innovation * innovation > self.cfg.gate_sigmas.powi(2) * (self.var + r) {
            self.rejected += 1;
            tracing::debug!(
                observed_beta = self.beta_of(z),
                beta = self.beta_of(self.k),
                "turn slipping unlike the usual; not used for the effective axle"
            );
            return None;
        }
        let gain = self.var / (self.var + r);
        self.k += gain * innovation;
        self.var *= 1.0 - gain;
        self.turns += 1;
        tracing::debug!(
            observed_beta = self.beta_of(z),
            beta = self.beta_of(self.k),
            turns = self.turns,
            "effective axle observed on a turn"
        );
        Some(TurnSpellObservation {
            turn: spell.turn,
            wheels_m: spell.wheels * 1e-3,
            duration_s: held,
            slip_var: slip * d2,
        })
    }

    /// The learned k, rad per mm of wheel-speed difference integrated, and its variance.
    pub fn gain(&self) -> (f64, f64) {
        (self.k, self.var)
    }

    fn beta_of(&self, k: f64) -> f64 {
        1.0 / (k * self.alpha_l_mm)
    }

    /// The learned yaw rate per mm/s of vR - vL (rad/mm) once `min_turns` spells observed it and the fallback is
    /// to use it.
    pub fn fallback_gain(&self) -> Option<f64> {
        (self.cfg.use_in_fallback && self.turns >= self.cfg.min_turns).then_some(self.k)
    }

    pub fn status(&self) -> EffectiveAxleStatus {
        let beta = self.beta_of(self.k);
        EffectiveAxleStatus {
            beta,
            // beta = 1 / (k alpha l): d beta / d k = -beta / k
            beta_sigma: beta * self.var.sqrt() / self.k,
            axle_m: 1e-3 / self.k,
            turns: self.turns,
            rejected: self.rejected,
            in_use: self.fallback_gain().is_some(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    const ALPHA_L: f64 = 600.0;

    /// Turns of 45 to 180 degrees at 30 deg/s, each with its own slip (relative, `slip` 1-sigma) against the
    /// chassis's true effective axle, 100 Hz samples with 0.06 deg/s gyro noise, straights between them.
    fn learn(true_beta: f64, slip: f64, turns: usize, seed: u64) -> EffectiveAxleEstimator {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let slip_of = Normal::new(0.0, slip).unwrap();
        let noise = Normal::new(0.0, 0.06f64.to_radians()).unwrap();
        // The turns' slip is all this test draws: the sides' own slip is left out of the reported sigma.
        let cfg = EffectiveAxleConfig {
            side_slip_sigma: 1e-9,
            ..EffectiveAxleConfig::default()
        };
        let mut est = EffectiveAxleEstimator::new(&cfg, ALPHA_L, ALPHA_L);
        let (dt, mut t) = (0.01, 0.0);
        for i in 0..turns {
            let rate = 30f64.to_radians() * if i % 2 == 0 { 1.0 } else { -1.0 };
            let angle = (45.0 + 135.0 * (i % 4) as f64 / 3.0).to_radians();
            // The wheels report the turn the chassis's effective axle gives, off by this turn's slip.
            let half = 0.5 * rate * true_beta * ALPHA_L * (1.0 + slip_of.sample(&mut rng));
            for _ in 0..(angle / rate.abs() / dt) as usize {
                est.on_sample(t, rate + noise.sample(&mut rng), (-half, half), dt, 1e-8, true);
                t += dt;
            }
            for _ in 0..300 {
                est.on_sample(t, noise.sample(&mut rng), (300.0, 300.0), dt, 1e-8, true);
                t += dt;
            }
        }
        est
    }

    #[test]
    fn a_known_axle_is_recovered_within_its_reported_uncertainty() {
        // beta 1.2 against a configured 1, over seeds 1-20: the error within 3 reported sigmas on every seed, and
        // the reported sigma consistent with the spread of the errors (their rms within a factor of 2 of it).
        let true_beta = 1.2;
        let mut sum_sq = 0.0;
        let mut sigma = 0.0;
        for seed in 1..=20 {
            let s = learn(true_beta, 0.05, 20, seed).status();
            // A 4-sigma slip is refused as the gate means to (seed 9 draws one, a 21 % slip).
            assert!(s.turns + s.rejected == 20 && s.rejected <= 1, "seed {seed}: {s:?}");
            assert!(s.in_use);
            assert!((s.beta - true_beta).abs() < 3.0 * s.beta_sigma, "seed {seed}: {s:?}");
            assert!(s.beta_sigma < 0.02 && s.beta_sigma > 0.005, "seed {seed}: {s:?}");
            sum_sq += (s.beta - true_beta).powi(2);
            sigma = s.beta_sigma;
        }
        let rms = (sum_sq / 20.0).sqrt();
        assert!(
            rms < 2.0 * sigma && rms > 0.5 * sigma,
            "rms {rms} against sigma {sigma}"
        );
    }

    #[test]
    fn a_spinning_wheel_spell_is_refused_and_counted() {
        let mut est = learn(1.1, 0.02, 10, 3);
        let before = est.status();
        // One side spins: the wheels report three times the turn the gyro sees.
        let (dt, rate) = (0.01, 30f64.to_radians());
        let t0 = 1000.0;
        for i in 0..300 {
            let half = 1.5 * rate * 1.1 * ALPHA_L;
            est.on_sample(t0 + i as f64 * dt, rate, (-half, half), dt, 1e-8, true);
        }
        est.on_sample(t0 + 3.0, 0.0, (0.0, 0.0), dt, 1e-8, true);
        // And one whose wheels turn the other way.
        for i in 0..300 {
            let half = 0.5 * rate * 1.1 * ALPHA_L;
            est.on_sample(t0 + 10.0 + i as f64 * dt, rate, (half, -half), dt, 1e-8, true);
        }
        est.on_sample(t0 + 13.0, 0.0, (0.0, 0.0), dt, 1e-8, false);
        let after = est.status();
        assert_eq!(after.rejected, before.rejected + 2);
        assert_eq!(after.turns, before.turns);
        assert_eq!(after.beta, before.beta);
    }

    #[test]
    fn nothing_is_learned_below_the_turn_rate_or_before_min_turns() {
        let cfg = EffectiveAxleConfig::default();
        let mut est = EffectiveAxleEstimator::new(&cfg, ALPHA_L, ALPHA_L);
        let rate = (cfg.min_turn_rate_deg_s * 0.9).to_radians();
        for i in 0..2000 {
            let half = 0.5 * rate * 1.3 * ALPHA_L;
            est.on_sample(i as f64 * 0.01, rate, (-half, half), 0.01, 0.0, true);
        }
        est.on_sample(20.0, 0.0, (0.0, 0.0), 0.01, 0.0, true);
        assert_eq!(est.status().turns, 0);
        assert_eq!(est.status().beta, 1.0);
        assert!(est.fallback_gain().is_none());
        let est = learn(1.2, 0.05, cfg.min_turns as usize - 1, 1);
        assert!(est.fallback_gain().is_none());
        assert!(!est.status().in_use);
    }

    #[test]
    fn a_spell_taken_is_handed_out_with_what_the_gyro_and_the_wheels_said() {
        let cfg = EffectiveAxleConfig::default();
        let mut est = EffectiveAxleEstimator::new(&cfg, ALPHA_L, 1.1 * ALPHA_L);
        // 3 s at 30 deg/s in place, the wheels saying the turn beta 1.1 gives; the sample that ends it hands it out.
        let (dt, rate) = (0.01, 30f64.to_radians());
        let half = 0.5 * rate * 1.1 * ALPHA_L;
        for i in 0..300 {
            assert_eq!(est.on_sample(i as f64 * dt, rate, (-half, half), dt, 0.0, true), None);
        }
        let spell = est.on_sample(3.0, 0.0, (300.0, 300.0), dt, 0.0, true).unwrap();
        assert!((spell.turn - rate * 3.0).abs() < 1e-9, "{spell:?}");
        assert!((spell.wheels_m - 2.0 * half * 3.0 * 1e-3).abs() < 1e-9, "{spell:?}");
        assert!((spell.duration_s - 3.0).abs() < 1e-9, "{spell:?}");
        // In place, L = -R = D / 2: the turn's slip and half the sides' share, of the turn the wheels give.
        let k = 1.0 / (1.1 * ALPHA_L);
        let wheels_turn = k * 2.0 * half * 3.0;
        let expected = wheels_turn.powi(2) * (cfg.turn_slip_sigma.powi(2) + 0.5 * cfg.side_slip_sigma.powi(2));
        assert!(
            (spell.slip_var - expected).abs() < 1e-9 * expected,
            "{spell:?} vs {expected}"
        );
        // A spell whose wheels turn against the gyro is refused and not handed out.
        for i in 0..300 {
            est.on_sample(10.0 + i as f64 * dt, rate, (half, -half), dt, 0.0, true);
        }
        assert_eq!(est.on_sample(13.0, 0.0, (0.0, 0.0), dt, 0.0, false), None);
        assert_eq!(est.status().rejected, 1);
    }
}
