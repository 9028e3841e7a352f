//! The Pioneer's sonar ring: Polaroid-style ultrasonic range finders fired one disc at a time, as the firmware
//! polls them.
//!
//! Each firing looks along the disc's axis over a cone (`cone_deg`, about 30 degrees) cast as a fan of rays against
//! the world's structures and people. Sound reflects specularly off smooth surfaces: a ray only brings an echo back
//! if it meets the surface within `max_incidence_deg` of the surface normal, so a wall seen at grazing incidence is
//! missed entirely and the disc reads its maximum range, as real sonar does along corridors. The nearest echo of
//! the fan is the reading, with noise growing with range; any echo may also be lost at random (`dropout`). Nothing
//! within `max_range_m` reads as the maximum range, which is what a Pioneer reports for no echo.
//!
//! Seeded, so a scenario replays identically.

use p2os::SonarPose;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::obstacles::{ObstacleField, Point};
use locd_types::Truth;

/// The sonar's settings: the `[sonar]` section of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SonarSettings {
    /// Full width of the beam, degrees.
    pub cone_deg: f64,
    /// Rays cast across the cone (odd keeps one on the axis).
    pub rays: usize,
    /// Longest range measured; the reading when nothing echoes, metres.
    pub max_range_m: f64,
    /// Largest angle between a ray and the surface normal that still echoes back, degrees.
    pub max_incidence_deg: f64,
    /// Range noise, 1-sigma: a constant part, metres ...
    pub noise_m: f64,
    /// ... plus a part proportional to the range.
    pub noise_fraction: f64,
    /// Chance that an echo is lost anyway (cross-talk, soft surfaces).
    pub dropout: f64,
    /// Time between two discs' firings, milliseconds (the CONFIG packet's sonar cycle).
    pub cycle_ms: u64,
}

impl Default for SonarSettings {
    fn default() -> Self {
        SonarSettings {
            cone_deg: 30.0,
            rays: 31,
            max_range_m: 5.0,
            max_incidence_deg: 20.0,
            noise_m: 0.01,
            noise_fraction: 0.01,
            dropout: 0.01,
            cycle_ms: 40,
        }
    }
}

/// One firing's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SonarEcho {
    /// Disc number.
    pub disc: u8,
    /// Measured range, metres (the maximum range when nothing echoed).
    pub range_m: f64,
}

/// Where a disc is in the local frame and where it points.
fn disc_in_world(pose: &SonarPose, truth: &Truth) -> (Point, f64) {
    let (s, c) = truth.theta.sin_cos();
    let forward = [-s, c];
    let left = [-c, -s];
    let (f, l) = (pose.x_mm / 1000.0, pose.y_mm / 1000.0);
    let origin = [
        truth.x + f * forward[0] + l * left[0],
        truth.y + f * forward[1] + l * left[1],
    ];
    (origin, truth.theta + pose.heading_deg.to_radians())
}

/// The range a disc would measure without noise or dropouts: the nearest echoing ray of its cone, if any.
pub fn geometric_range(
    settings: &SonarSettings,
    pose: &SonarPose,
    truth: &Truth,
    obstacles: &ObstacleField,
) -> Option<f64> {
    let (origin, axis) = disc_in_world(pose, truth);
    let half = settings.cone_deg.to_radians() / 2.0;
    let max_incidence = settings.max_incidence_deg.to_radians();
    let n = settings.rays.max(1);
    (0..n)
        .filter_map(|k| {
            let off = if n == 1 {
                0.0
            } else {
                -half + 2.0 * half * k as f64 / (n - 1) as f64
            };
            let a = axis + off;
            // The paper's frame: heading theta points along (-sin theta, cos theta).
            obstacles.cast(origin, [-a.sin(), a.cos()], settings.max_range_m, truth.t)
        })
        .filter(|hit| hit.incidence <= max_incidence)
        .map(|hit| hit.range)
        .reduce(f64::min)
}

/// A robot's sonar ring, firing its discs in turn.
#[derive(Clone, Debug)]
pub struct SonarRing {
    settings: SonarSettings,
    poses: Vec<SonarPose>,
    next: usize,
    rng: StdRng,
}

impl SonarRing {
    pub fn new(settings: SonarSettings, poses: &[SonarPose], seed: u64) -> SonarRing {
        SonarRing {
            settings,
            poses: poses.to_vec(),
            next: 0,
            rng: StdRng::seed_from_u64(seed),
        }
    }

    pub fn settings(&self) -> &SonarSettings {
        &self.settings
    }

    /// How many discs the ring has.
    pub fn discs(&self) -> usize {
        self.poses.len()
    }

    /// Fires the next disc with the robot at `truth` among `obstacles`; None for a ring without discs.
    pub fn fire(&mut self, truth: &Truth, obstacles: &ObstacleField) -> Option<SonarEcho> {
        let disc = self.next;
        let pose = *self.poses.get(disc)?;
        self.next = (disc + 1) % self.poses.len();
        let s = &self.settings;
        let range = geometric_range(s, &pose, truth, obstacles);
        // Both draws are made every firing, so one disc's geometry does not shift the others' noise.
        let lost = self.rng.random::<f64>() < s.dropout;
        let w: f64 = StandardNormal.sample(&mut self.rng);
        let range_m = match range {
            Some(r) if !lost => (r + w * (s.noise_m + s.noise_fraction * r)).clamp(0.0, s.max_range_m),
            _ => s.max_range_m,
        };
        Some(SonarEcho {
            disc: disc as u8,
            range_m,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::obstacles::{Person, Structure, StructureKind, Walk};
    use p2os::model::P2AT_SONAR;

    fn wall_ahead(distance: f64) -> ObstacleField {
        ObstacleField::new(
            vec![Structure {
                label: "wall".into(),
                kind: StructureKind::Wall,
                polygon: vec![
                    [-20.0, distance],
                    [20.0, distance],
                    [20.0, distance + 0.2],
                    [-20.0, distance + 0.2],
                ],
            }],
            vec![],
        )
    }

    #[test]
    fn a_wall_ahead_echoes_on_the_front_discs_and_is_missed_at_grazing_incidence() {
        let s = SonarSettings::default();
        let truth = Truth::default();
        let field = wall_ahead(3.0);
        let ranges: Vec<Option<f64>> = P2AT_SONAR
            .iter()
            .map(|p| geometric_range(&s, p, &truth, &field))
            .collect();
        // Disc 3 sits 0.245 m ahead, pointing 10 degrees left: the wall's normal (straight ahead) is within its
        // cone, so the head-on echo is the perpendicular distance.
        assert!((ranges[3].unwrap() - (3.0 - 0.245)).abs() < 1e-9, "{ranges:?}");
        assert!((ranges[4].unwrap() - (3.0 - 0.245)).abs() < 1e-9);
        // 30 degrees off: the nearest ray is 15 degrees off the normal, within 20.
        let d2 = ranges[2].unwrap();
        assert!((d2 - (3.0 - 0.227) / 15f64.to_radians().cos()).abs() < 0.01, "{d2}");
        // 50 and 90 degrees off, and the rear: no echo.
        for disc in [0, 1, 6, 7, 8, 11, 12, 15] {
            assert_eq!(ranges[disc], None, "disc {disc}");
        }
        // Beyond 5 m nothing echoes.
        assert_eq!(geometric_range(&s, &P2AT_SONAR[3], &truth, &wall_ahead(5.5)), None);
    }

    #[test]
    fn a_person_is_seen_from_any_side_and_the_ring_fires_in_turn() {
        let s = SonarSettings {
            dropout: 0.0,
            ..SonarSettings::default()
        };
        let person = Person {
            label: "p".into(),
            radius_m: 0.25,
            speed_m_s: 1.0,
            path: vec![[-2.0, 0.0]],
            start_s: None,
            start_when_robot_within_m: None,
            walk: Walk::Once,
        };
        // Facing +y, the person 2 m to the left (-x): disc 0 at (0.147 forward, 0.136 left) points straight at it.
        let field = ObstacleField::new(vec![], vec![person]);
        let truth = Truth::default();
        let r0 = geometric_range(&s, &P2AT_SONAR[0], &truth, &field).unwrap();
        let expected = (2.0f64 - 0.136).hypot(0.147) - 0.25;
        assert!((r0 - expected).abs() < 0.01, "{r0} vs {expected}");
        let mut ring = SonarRing::new(s.clone(), &P2AT_SONAR, 7);
        let echoes: Vec<SonarEcho> = (0..17).map(|_| ring.fire(&truth, &field).unwrap()).collect();
        let discs: Vec<u8> = echoes.iter().map(|e| e.disc).collect();
        assert_eq!(discs, (0..16).chain(0..1).collect::<Vec<u8>>());
        assert!((echoes[0].range_m - r0).abs() < 0.1, "{:?}", echoes[0]);
        assert_eq!(echoes[8].range_m, s.max_range_m, "a rear disc sees nothing");
        // Same seed, same readings.
        let mut again = SonarRing::new(s, &P2AT_SONAR, 7);
        assert_eq!(again.fire(&truth, &field), Some(echoes[0]));
    }

    #[test]
    fn range_noise_is_about_one_percent_and_dropouts_read_the_maximum() {
        let s = SonarSettings {
            dropout: 0.1,
            ..SonarSettings::default()
        };
        let poses = [P2AT_SONAR[3]];
        let mut ring = SonarRing::new(s.clone(), &poses, 3);
        let field = wall_ahead(3.0);
        let truth = Truth::default();
        let readings: Vec<f64> = (0..2000).map(|_| ring.fire(&truth, &field).unwrap().range_m).collect();
        let lost = readings.iter().filter(|r| **r == s.max_range_m).count();
        assert!((150..250).contains(&lost), "{lost} dropouts in 2000");
        let echoes: Vec<f64> = readings.into_iter().filter(|r| *r < s.max_range_m).collect();
        let mean = echoes.iter().sum::<f64>() / echoes.len() as f64;
        let sd = (echoes.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / echoes.len() as f64).sqrt();
        let truth_range = 3.0 - 0.245;
        assert!((mean - truth_range).abs() < 0.005, "mean {mean}");
        let expected_sd = 0.01 + 0.01 * truth_range;
        assert!((sd - expected_sd).abs() < 0.1 * expected_sd, "sd {sd} vs {expected_sd}");
    }
}
