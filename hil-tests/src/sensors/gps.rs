//! What the emulated GPS receiver measures: the true position plus the errors a real receiver makes.
//!
//! - Nominal: per-axis error of `sigma_m` (the paper's 0.8 m 1-sigma), time-correlated as real GPS is (multipath,
//!   atmosphere and orbit errors wander over tens of seconds): a first-order Gauss-Markov process per axis with
//!   correlation time `correlation_s`, plus a small white part. The receiver reports a sigma close to the truth.
//! - In a degraded zone: fewer satellites, a larger wandering error, multipath jumps of several metres that last a
//!   few seconds (some reported with a nominal-looking sigma, as real receivers do), and reported errors that grow
//!   the longer the receiver stays in the zone. The zone's part of the error is a wandering process of its own, on
//!   top of the nominal one: it comes from the satellites the buildings hide and the reflections they make, so it is
//!   where the antenna is, not when. Out of the zone the receiver tracks the open sky again within its reacquisition
//!   time, and that part dies away over `degraded_recovery_s`, while the nominal error (atmosphere, orbits) wanders on
//!   unbroken.
//! - In an outage zone: no solution at all.
//! - In a multipath zone: the position steps by 10 to 30 m every second, reported with the nominal sigma and
//!   satellite count.
//!
//! Seeded, so a run is reproducible.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::geo_frame::{GpsZone, GpsZoneKind};

/// Error model parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpsErrorSettings {
    /// Nominal horizontal 1-sigma per axis, metres (the paper's 0.8 m).
    pub sigma_m: f64,
    /// Correlation time of the wandering error, seconds.
    pub correlation_s: f64,
    /// White (uncorrelated) part per axis, metres.
    pub white_m: f64,
    /// Vertical 1-sigma, metres.
    pub vertical_sigma_m: f64,
    /// Satellites used in a nominal solution.
    pub satellites: u8,
    /// Satellites used inside a degraded zone.
    pub degraded_satellites: u8,
    /// Per-axis wandering sigma inside a degraded zone, metres (the nominal error and the zone's together).
    pub degraded_sigma_m: f64,
    /// How fast the zone's part of the error dies away once the receiver is out of the zone, seconds (a first-order
    /// decay: reacquiring the hidden satellites, which a receiver's datasheet puts under a second or two).
    pub degraded_recovery_s: f64,
    /// Chance per second, inside a degraded zone, that a multipath jump starts.
    pub jump_rate_per_s: f64,
    /// Size of a multipath jump, metres (direction random).
    pub jump_m: f64,
    /// How long a jump lasts, seconds.
    pub jump_duration_s: f64,
    /// Share of jumps the receiver reports with its nominal sigma and satellite count (it does not know).
    pub hidden_jump_share: f64,
    /// Growth of the reported sigma per second spent in a degraded zone, metres per second.
    pub degraded_sigma_growth_m_per_s: f64,
    /// Largest reported sigma, metres.
    pub max_reported_sigma_m: f64,
    /// In a multipath zone: the smallest and largest step of the reported position, metres (direction random).
    pub multipath_min_m: f64,
    pub multipath_max_m: f64,
    /// In a multipath zone: how long each step holds, seconds.
    pub multipath_step_s: f64,
}

impl Default for GpsErrorSettings {
    fn default() -> Self {
        GpsErrorSettings {
            sigma_m: 0.8,
            correlation_s: 30.0,
            white_m: 0.05,
            vertical_sigma_m: 1.5,
            satellites: 9,
            degraded_satellites: 4,
            degraded_sigma_m: 2.5,
            degraded_recovery_s: 1.0,
            jump_rate_per_s: 0.1,
            jump_m: 6.0,
            jump_duration_s: 3.0,
            hidden_jump_share: 0.5,
            degraded_sigma_growth_m_per_s: 0.5,
            max_reported_sigma_m: 15.0,
            multipath_min_m: 10.0,
            multipath_max_m: 30.0,
            multipath_step_s: 1.0,
        }
    }
}

/// Which regime produced an observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GpsRegime {
    Nominal,
    Degraded,
    Outage,
    /// Reflected signals only, reported as nominal.
    Multipath,
}

/// One epoch's measurement, in the local frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GpsObservation {
    pub regime: GpsRegime,
    /// Measured local position, metres (meaningless in an outage).
    pub x: f64,
    pub y: f64,
    /// Vertical error, metres.
    pub up_error: f64,
    /// Per-axis 1-sigma the receiver reports, metres.
    pub reported_sigma: f64,
    pub reported_height_sigma: f64,
    pub satellites_used: u8,
    pub satellites_tracked: u8,
    /// A multipath jump is under way.
    pub jumping: bool,
}

#[derive(Clone, Copy, Debug, Default)]
struct GaussMarkov {
    value: f64,
}

impl GaussMarkov {
    fn step(&mut self, sigma: f64, tau: f64, dt: f64, rng: &mut StdRng) -> f64 {
        let phi = (-dt / tau.max(1e-6)).exp();
        let w: f64 = StandardNormal.sample(rng);
        self.value = phi * self.value + sigma * (1.0 - phi * phi).sqrt() * w;
        self.value
    }
}

/// The seeded error generator.
pub struct GpsErrorModel {
    settings: GpsErrorSettings,
    rng: StdRng,
    east: GaussMarkov,
    north: GaussMarkov,
    up: GaussMarkov,
    /// The degraded zone's part of the horizontal error, east and north.
    zone_east: GaussMarkov,
    zone_north: GaussMarkov,
    last_t: Option<f64>,
    degraded_since: Option<f64>,
    jump: Option<Jump>,
}

#[derive(Clone, Copy, Debug)]
struct Jump {
    dx: f64,
    dy: f64,
    until: f64,
    hidden: bool,
}

impl GpsErrorModel {
    pub fn new(settings: GpsErrorSettings, seed: u64) -> Self {
        let mut model = GpsErrorModel {
            settings,
            rng: StdRng::seed_from_u64(seed),
            east: GaussMarkov::default(),
            north: GaussMarkov::default(),
            up: GaussMarkov::default(),
            zone_east: GaussMarkov::default(),
            zone_north: GaussMarkov::default(),
            last_t: None,
            degraded_since: None,
            jump: None,
        };
        // Start in the stationary distribution rather than at zero error.
        let s = model.settings.sigma_m;
        model.east.value = s * model.normal();
        model.north.value = s * model.normal();
        model.up.value = model.settings.vertical_sigma_m * model.normal();
        model
    }

    pub fn settings(&self) -> &GpsErrorSettings {
        &self.settings
    }

    fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    /// The receiver's measurement at time `t` (seconds, increasing) of the true local position (`x`, `y`).
    pub fn observe(&mut self, t: f64, x: f64, y: f64, zones: &[GpsZone]) -> GpsObservation {
        let dt = self.last_t.map_or(0.0, |last| (t - last).max(0.0));
        self.last_t = Some(t);
        let kind = zones.iter().find(|z| z.contains(x, y)).map(|z| z.kind);
        let regime = match kind {
            None => GpsRegime::Nominal,
            Some(GpsZoneKind::Degraded) => GpsRegime::Degraded,
            Some(GpsZoneKind::Outage) => GpsRegime::Outage,
            Some(GpsZoneKind::Multipath) => GpsRegime::Multipath,
        };
        let s = self.settings.clone();
        let (ex, ey, eu) = (
            self.east.step(s.sigma_m, s.correlation_s, dt, &mut self.rng),
            self.north.step(s.sigma_m, s.correlation_s, dt, &mut self.rng),
            self.up.step(s.vertical_sigma_m, s.correlation_s, dt, &mut self.rng),
        );
        let (wx, wy) = (s.white_m * self.normal(), s.white_m * self.normal());
        // The two parts are independent, so the zone's sigma is what the degraded one adds to the nominal one.
        let (zx, zy) = if regime == GpsRegime::Degraded {
            let zone_sigma = (s.degraded_sigma_m.powi(2) - s.sigma_m.powi(2)).max(0.0).sqrt();
            (
                self.zone_east.step(zone_sigma, s.correlation_s, dt, &mut self.rng),
                self.zone_north.step(zone_sigma, s.correlation_s, dt, &mut self.rng),
            )
        } else {
            // No draw: where there never was a degraded zone the error is the nominal one, sample for sample.
            let decay = (-dt / s.degraded_recovery_s.max(1e-6)).exp();
            self.zone_east.value *= decay;
            self.zone_north.value *= decay;
            (self.zone_east.value, self.zone_north.value)
        };

        if regime == GpsRegime::Degraded {
            self.degraded_since.get_or_insert(t);
            if self.jump.is_some_and(|j| t >= j.until) {
                self.jump = None;
            }
            if self.jump.is_none() && self.rng.random::<f64>() < s.jump_rate_per_s * dt {
                let dir: f64 = self.rng.random::<f64>() * std::f64::consts::TAU;
                let hidden = self.rng.random::<f64>() < s.hidden_jump_share;
                self.jump = Some(Jump {
                    dx: s.jump_m * dir.cos(),
                    dy: s.jump_m * dir.sin(),
                    until: t + s.jump_duration_s,
                    hidden,
                });
            }
        } else if regime == GpsRegime::Multipath {
            self.degraded_since = None;
            if self.jump.is_none_or(|j| t >= j.until) {
                let dir: f64 = self.rng.random::<f64>() * std::f64::consts::TAU;
                let size =
                    s.multipath_min_m + self.rng.random::<f64>() * (s.multipath_max_m - s.multipath_min_m).max(0.0);
                self.jump = Some(Jump {
                    dx: size * dir.cos(),
                    dy: size * dir.sin(),
                    until: t + s.multipath_step_s,
                    hidden: true,
                });
            }
        } else {
            self.degraded_since = None;
            self.jump = None;
        }
        let (jx, jy) = self.jump.map_or((0.0, 0.0), |j| (j.dx, j.dy));
        let hidden_jump = self.jump.is_some_and(|j| j.hidden);
        let time_degraded = self.degraded_since.map_or(0.0, |since| t - since);
        let (reported_sigma, satellites_used) = match regime {
            GpsRegime::Degraded if !hidden_jump => (
                (s.degraded_sigma_m + s.degraded_sigma_growth_m_per_s * time_degraded).min(s.max_reported_sigma_m),
                s.degraded_satellites,
            ),
            GpsRegime::Outage => (s.max_reported_sigma_m, 0),
            _ => (s.sigma_m, s.satellites),
        };
        GpsObservation {
            regime,
            x: x + ex + zx + wx + jx,
            y: y + ey + zy + wy + jy,
            up_error: eu,
            reported_sigma,
            reported_height_sigma: reported_sigma * s.vertical_sigma_m / s.sigma_m.max(1e-9),
            satellites_used,
            satellites_tracked: satellites_used.max(s.satellites) + 2,
            jumping: self.jump.is_some(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zone(kind: GpsZoneKind) -> GpsZone {
        GpsZone {
            kind,
            polygon: vec![[10.0, -5.0], [20.0, -5.0], [20.0, 5.0], [10.0, 5.0]],
        }
    }

    #[test]
    fn nominal_error_has_the_papers_sigma_and_is_correlated() {
        let mut m = GpsErrorModel::new(GpsErrorSettings::default(), 7);
        let errs: Vec<(f64, f64)> = (0..200_000)
            .map(|i| {
                let o = m.observe(i as f64 * 0.1, 0.0, 0.0, &[]);
                (o.x, o.y)
            })
            .collect();
        let rms = (errs.iter().map(|(x, y)| x * x + y * y).sum::<f64>() / (2.0 * errs.len() as f64)).sqrt();
        assert!((rms - 0.8).abs() < 0.1, "rms {rms}");
        // Consecutive epochs 0.1 s apart are nearly the same error; 5 minutes apart nearly independent.
        let lag = |k: usize| {
            let n = errs.len() - k;
            (0..n).map(|i| errs[i].0 * errs[i + k].0).sum::<f64>() / n as f64 / (rms * rms)
        };
        assert!(lag(1) > 0.95, "lag 0.1 s {}", lag(1));
        assert!(lag(3000) < 0.2, "lag 300 s {}", lag(3000));
    }

    #[test]
    fn multipath_zone_steps_the_position_with_a_nominal_report() {
        let z = [zone(GpsZoneKind::Multipath)];
        let mut m = GpsErrorModel::new(GpsErrorSettings::default(), 4);
        let obs: Vec<_> = (0..50).map(|i| m.observe(i as f64 * 0.1, 15.0, 0.0, &z)).collect();
        for o in &obs {
            let off = (o.x - 15.0).hypot(o.y);
            assert!((7.0..33.0).contains(&off), "offset {off}");
            assert_eq!(
                (o.regime, o.satellites_used, o.reported_sigma),
                (GpsRegime::Multipath, 9, 0.8)
            );
        }
        let steps = obs
            .windows(2)
            .filter(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y) > 1.0)
            .count();
        assert!((3..=5).contains(&steps), "{steps} steps in 5 s");
    }

    #[test]
    fn outage_zone_has_no_solution_and_degraded_zone_grows_its_errors() {
        let mut m = GpsErrorModel::new(GpsErrorSettings::default(), 1);
        let o = m.observe(0.0, 15.0, 0.0, &[zone(GpsZoneKind::Outage)]);
        assert_eq!(o.regime, GpsRegime::Outage);
        assert_eq!(o.satellites_used, 0);
        let z = [zone(GpsZoneKind::Degraded)];
        let mut m = GpsErrorModel::new(GpsErrorSettings::default(), 2);
        let obs: Vec<_> = (0..600).map(|i| m.observe(i as f64 * 0.1, 15.0, 0.0, &z)).collect();
        assert!(obs.iter().all(|o| o.regime == GpsRegime::Degraded));
        let visible: Vec<_> = obs.iter().filter(|o| o.satellites_used == 4).collect();
        assert!(visible.last().unwrap().reported_sigma > visible[0].reported_sigma + 5.0);
        assert!(obs.iter().any(|o| o.jumping), "no multipath jump in 60 s");
        let worst = obs.iter().map(|o| (o.x - 15.0).hypot(o.y)).fold(0.0, f64::max);
        assert!(worst > 4.0, "largest error {worst}");
        // Leaving the zone restores the nominal report.
        let o = m.observe(60.1, 0.0, 0.0, &z);
        assert_eq!(
            (o.regime, o.satellites_used, o.reported_sigma),
            (GpsRegime::Nominal, 9, 0.8)
        );
    }

    #[test]
    fn the_degraded_zones_error_is_the_zones_and_dies_away_once_out_of_it() {
        let z = [zone(GpsZoneKind::Degraded)];
        let (mut inside, mut after_3_s, mut nominal_moved) = (Vec::new(), Vec::new(), Vec::new());
        for seed in 0..200 {
            let mut m = GpsErrorModel::new(GpsErrorSettings::default(), seed);
            let mut t = 0.0;
            for _ in 0..600 {
                m.observe(t, 15.0, 0.0, &z);
                t += 0.1;
            }
            inside.push((m.zone_east.value, m.zone_north.value));
            let (e0, n0) = (m.east.value, m.north.value);
            for _ in 0..30 {
                let o = m.observe(t, 0.0, 0.0, &z);
                assert_eq!(o.regime, GpsRegime::Nominal);
                t += 0.1;
            }
            after_3_s.push((m.zone_east.value, m.zone_north.value));
            nominal_moved.push((m.east.value - e0, m.north.value - n0));
        }
        let rms = |v: &[(f64, f64)]| (v.iter().map(|(x, y)| x * x + y * y).sum::<f64>() / (2 * v.len()) as f64).sqrt();
        // After 60 s the zone's part is near its stationary sigma: sqrt(2.5^2 - 0.8^2) = 2.37 m per axis, less
        // the 1 - exp(-4) of the variance it has not yet grown into.
        assert!(
            (1.9..2.8).contains(&rms(&inside)),
            "zone part in the zone {}",
            rms(&inside)
        );
        // The nominal error goes on from where it was: over 3 s, a tenth of its correlation time, it moves by
        // 0.8 sqrt(1 - exp(-0.2)) = 0.34 m per axis.
        let moved = rms(&nominal_moved);
        assert!((0.27..0.42).contains(&moved), "nominal error moved {moved}");
        // 3 s out, exp(-3) of it is left.
        let ratio = rms(&after_3_s) / rms(&inside);
        assert!((ratio - (-3.0f64).exp()).abs() < 0.01, "left after 3 s: {ratio}");
    }
}
