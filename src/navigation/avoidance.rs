//! The lower-level obstacle-avoidance behaviour of the paper (section 4.2): from the sonar ring it slows the robot
//! when something is in the corridor ahead, stops it when that is close, and then bypasses the obstacle (turns away
//! and follows its edge) until the bearing to the waypoint is clear, overriding the controller's command meanwhile.
//!
//! The firmware fires one disc at a time, so one reading per disc is kept (the newest; a disc is known by its pose)
//! and forgotten after `sonar_memory_s`. Each echo is stored as a point of the dead-reckoning frame, whose pose is
//! smooth, so the points stay where the obstacle is while the robot moves and turns between readings. The front of
//! the sonar ring stands for the front of the body: distances ahead are measured from the foremost disc.

use super::config::{AvoidanceConfig, NavigationConfig};
use super::goal::GoalOffset;
use super::steering::VelocityCommand;
use crate::pose::PlanarPose;
use serde::{Deserialize, Serialize};

/// A sonar disc's pose on the robot: x forward, y left (metres), theta counter-clockwise from forward (radians).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiscPose {
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
}

/// One echo: the range a disc measured.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SonarReading {
    /// metres from the disc; at or beyond the configured maximum range: no echo
    pub range_m: f64,
    pub disc: DiscPose,
}

/// The side of the robot an obstacle is kept on while following its edge.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// +1 for left (counter-clockwise), -1 for right.
    fn sign(self) -> f64 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }
}

/// What the avoidance layer is doing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum AvoidanceState {
    /// Nothing close ahead: the controller's command passes.
    Clear,
    /// Something within the slow distance ahead: the speed is capped.
    Slowing { distance_m: f64 },
    /// Something within the stop distance ahead: no forward motion, turning in place away from it.
    Stopped { distance_m: f64, obstacle: Side },
    /// Following the obstacle's edge, kept on `obstacle`'s side, until the bearing to the waypoint is clear.
    Following {
        obstacle: Side,
        #[serde(skip_serializing_if = "Option::is_none")]
        edge_m: Option<f64>,
    },
}

/// Echoes kept at most: a Pioneer's ring has 16 discs at most, and a reading stream naming ever new disc poses must
/// not grow the memory without bound.
const MAX_ECHOES: usize = 64;

#[derive(Clone, Copy, Debug)]
struct Echo {
    disc: DiscPose,
    t: f64,
    /// In the dead-reckoning frame.
    x: f64,
    y: f64,
    /// Its disc has reported since, looking elsewhere: not a current echo, but the obstacle may still be there.
    superseded: bool,
}

/// The layer's memory of echoes and its state.
#[derive(Clone, Debug)]
pub struct Avoidance {
    echoes: Vec<Echo>,
    front_x: f64,
    state: AvoidanceState,
}

impl Default for Avoidance {
    fn default() -> Self {
        Avoidance {
            echoes: Vec::new(),
            front_x: 0.0,
            state: AvoidanceState::Clear,
        }
    }
}

/// Half the sonar beam's cone, radians: the emulated and the real Pioneer discs cover about 30 degrees.
const BEAM_HALF_ANGLE_RAD: f64 = 15.0 * std::f64::consts::PI / 180.0;

/// Whether a point at `offset` from a disc looking along `axis` (a unit vector) lies in its beam nearer than `range`
/// (less a margin for the range noise), so that the disc would have echoed from it.
fn in_beam(offset: (f64, f64), axis: (f64, f64), range: f64) -> bool {
    let along = offset.0 * axis.0 + offset.1 * axis.1;
    let across = (offset.0 * axis.1 - offset.1 * axis.0).abs();
    along > 0.0 && across <= along * BEAM_HALF_ANGLE_RAD.tan() && along.hypot(across) < range - 0.05
}

/// The robot's forward and left unit vectors in the dead-reckoning frame (theta 0 faces +y).
fn axes(theta: f64) -> ((f64, f64), (f64, f64)) {
    ((-theta.sin(), theta.cos()), (-theta.cos(), -theta.sin()))
}

impl Avoidance {
    pub fn state(&self) -> AvoidanceState {
        self.state
    }

    /// Forgets the bypass in progress (a new waypoint, a stop); the echoes stay.
    pub fn reset(&mut self) {
        self.state = AvoidanceState::Clear;
    }

    /// Takes in `readings` taken at `local` (the dead-reckoned pose) at time `t`.
    pub fn observe(&mut self, t: f64, local: &PlanarPose, readings: &[SonarReading], cfg: &AvoidanceConfig) {
        let (f, l) = axes(local.theta);
        for r in readings {
            let d = r.disc;
            if ![d.x_m, d.y_m, d.theta_rad].iter().all(|v| v.is_finite()) {
                continue;
            }
            self.front_x = self.front_x.max(d.x_m);
            let echo = r.range_m.is_finite() && r.range_m >= 0.0 && r.range_m < cfg.sonar_max_range_m;
            // The disc's view now: what it remembers nearer than this inside its beam is gone. An echo it took
            // looking elsewhere (before the robot turned) is kept, superseded, until it is too old: the obstacle
            // the robot turned away from is still there, and the bypass must not end through it.
            let seen_to = if echo { r.range_m } else { cfg.sonar_max_range_m };
            let origin = (local.x + d.x_m * f.0 + d.y_m * l.0, local.y + d.x_m * f.1 + d.y_m * l.1);
            let (c, s) = (d.theta_rad.cos(), d.theta_rad.sin());
            let axis = (c * f.0 + s * l.0, c * f.1 + s * l.1);
            self.echoes
                .retain(|e| e.disc != d || !in_beam((e.x - origin.0, e.y - origin.1), axis, seen_to));
            for e in self.echoes.iter_mut().filter(|e| e.disc == d) {
                e.superseded = true;
            }
            if !echo {
                continue;
            }
            let (px, py) = (
                d.x_m + r.range_m * d.theta_rad.cos(),
                d.y_m + r.range_m * d.theta_rad.sin(),
            );
            self.echoes.push(Echo {
                disc: d,
                t,
                x: local.x + px * f.0 + py * l.0,
                y: local.y + px * f.1 + py * l.1,
                superseded: false,
            });
        }
        self.echoes.retain(|e| t - e.t <= cfg.sonar_memory_s && e.t <= t);
        if self.echoes.len() > MAX_ECHOES {
            // Echoes are pushed in time order: the oldest go.
            self.echoes.drain(..self.echoes.len() - MAX_ECHOES);
        }
    }

    /// The remembered echoes in the robot's frame at `local`: (forward, left) metres; the superseded ones too
    /// with `superseded`.
    fn points(&self, local: &PlanarPose, superseded: bool) -> impl Iterator<Item = (f64, f64)> + '_ {
        let (f, l) = axes(local.theta);
        let (x0, y0) = (local.x, local.y);
        self.echoes
            .iter()
            .filter(move |e| superseded || !e.superseded)
            .map(move |e| {
                let (dx, dy) = (e.x - x0, e.y - y0);
                (dx * f.0 + dy * f.1, dx * l.0 + dy * l.1)
            })
    }

    /// The nearest echo in the corridor along `direction` (radians counter-clockwise from forward), measured from
    /// the front of the ring, with its lateral offset from the corridor's centre line.
    fn nearest_in_corridor(
        &self,
        local: &PlanarPose,
        direction: f64,
        half_width: f64,
        superseded: bool,
    ) -> Option<(f64, f64)> {
        let (c, s) = (direction.cos(), direction.sin());
        self.points(local, superseded)
            .map(|(x, y)| (x * c + y * s, -x * s + y * c))
            .filter(|&(x, y)| x > 0.0 && y.abs() <= half_width)
            .map(|(x, y)| ((x - self.front_x).max(0.0), y))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// The nearest echo beside the body on `side`: its lateral distance from the centre line.
    fn edge_distance(&self, local: &PlanarPose, side: Side, reach: f64) -> Option<f64> {
        self.points(local, false)
            .filter(|&(x, y)| x > -reach && x < self.front_x + reach && y * side.sign() > 0.0)
            .map(|(_, y)| y.abs())
            .min_by(f64::total_cmp)
    }

    /// The command after avoidance: `wanted` is the controller's, `goal` where the waypoint lies.
    pub fn command(
        &mut self,
        local: &PlanarPose,
        goal: &GoalOffset,
        wanted: VelocityCommand,
        cfg: &NavigationConfig,
    ) -> VelocityCommand {
        let a = &cfg.avoidance;
        let ahead = self.nearest_in_corridor(local, 0.0, a.corridor_half_width_m, false);
        let ahead_m = ahead.map_or(f64::INFINITY, |(d, _)| d);
        let bypassing = match self.state {
            AvoidanceState::Stopped { obstacle, .. } | AvoidanceState::Following { obstacle, .. } => Some(obstacle),
            AvoidanceState::Clear | AvoidanceState::Slowing { .. } => None,
        };
        let bypassing = bypassing.filter(|_| {
            // The bypass ends when the waypoint's bearing is clear.
            !(self.goal_bearing_clear(local, goal, a) && ahead_m >= a.stop_distance_m)
        });
        if bypassing.is_none() {
            self.state = AvoidanceState::Clear;
        }
        if ahead_m < a.stop_distance_m {
            let obstacle = bypassing.unwrap_or_else(|| {
                let lateral = ahead.map_or(0.0, |(_, y)| y);
                if lateral > 0.05 || (lateral >= -0.05 && goal.heading_error_rad < 0.0) {
                    Side::Left
                } else {
                    Side::Right
                }
            });
            self.state = AvoidanceState::Stopped {
                distance_m: ahead_m,
                obstacle,
            };
        } else if let AvoidanceState::Stopped { obstacle, .. } = self.state {
            // Turning stops once the way ahead is clear beyond the slow distance, so following does not stop again.
            self.state = if ahead_m >= a.slow_distance_m {
                AvoidanceState::Following { obstacle, edge_m: None }
            } else {
                AvoidanceState::Stopped {
                    distance_m: ahead_m,
                    obstacle,
                }
            };
        } else if bypassing.is_none() {
            self.state = if ahead_m < a.slow_distance_m {
                AvoidanceState::Slowing { distance_m: ahead_m }
            } else {
                AvoidanceState::Clear
            };
        }
        let slow_cap = |speed: f64| {
            let span = a.slow_distance_m - a.stop_distance_m;
            let frac = ((ahead_m - a.stop_distance_m) / span).clamp(0.0, 1.0);
            speed.min(a.slow_speed_mps + (cfg.max_speed_mps - a.slow_speed_mps) * frac)
        };
        match self.state {
            AvoidanceState::Clear => wanted,
            AvoidanceState::Slowing { .. } => VelocityCommand {
                speed_mps: slow_cap(wanted.speed_mps),
                ..wanted
            },
            AvoidanceState::Stopped { obstacle, .. } => VelocityCommand {
                speed_mps: 0.0,
                turn_rate_rad_s: -obstacle.sign() * cfg.max_turn_rate_rad_s,
            },
            AvoidanceState::Following { obstacle, .. } => {
                let edge = self.edge_distance(local, obstacle, a.follow_distance_m);
                self.state = AvoidanceState::Following { obstacle, edge_m: edge };
                let turn = match edge {
                    // Toward the edge when too far from it, away when too near.
                    Some(d) => obstacle.sign() * cfg.heading_gain_per_s * (d - a.follow_distance_m),
                    // Past a corner: wrap around it on a circle of the follow distance.
                    None => obstacle.sign() * a.bypass_speed_mps / a.follow_distance_m,
                };
                VelocityCommand {
                    speed_mps: slow_cap(a.bypass_speed_mps),
                    turn_rate_rad_s: turn.clamp(-cfg.max_turn_rate_rad_s, cfg.max_turn_rate_rad_s),
                }
            }
        }
    }

    fn goal_bearing_clear(&self, local: &PlanarPose, goal: &GoalOffset, a: &AvoidanceConfig) -> bool {
        let reach = a.clear_distance_m.min(goal.distance_m);
        // Superseded echoes count: an obstacle turned away from still blocks the way back to the waypoint.
        self.nearest_in_corridor(local, goal.heading_error_rad, a.corridor_half_width_m, true)
            .is_none_or(|(d, _)| d > reach)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn front_disc() -> DiscPose {
        DiscPose {
            x_m: 0.245,
            y_m: 0.027,
            theta_rad: 10f64.to_radians(),
        }
    }

    fn ahead(distance_m: f64) -> GoalOffset {
        GoalOffset {
            distance_m,
            heading_error_rad: 0.0,
            bearing_deg: 0.0,
        }
    }

    const GO: VelocityCommand = VelocityCommand {
        speed_mps: 0.4,
        turn_rate_rad_s: 0.0,
    };

    #[test]
    fn a_state_without_an_edge_has_no_null() {
        let state = AvoidanceState::Following {
            obstacle: Side::Left,
            edge_m: None,
        };
        assert_eq!(
            serde_json::to_string(&state).unwrap(),
            r#"{"state":"following","obstacle":"left"}"#
        );
    }

    #[test]
    fn slows_then_stops_then_turns_away_then_follows_and_leaves_when_the_goal_is_clear() {
        let cfg = NavigationConfig::default();
        let mut av = Avoidance::default();
        let at = PlanarPose::default();
        let reading = |range_m| SonarReading {
            range_m,
            disc: front_disc(),
        };
        av.observe(0.0, &at, &[reading(3.0)], &cfg.avoidance);
        assert_eq!(av.command(&at, &ahead(10.0), GO, &cfg), GO);
        assert_eq!(av.state(), AvoidanceState::Clear);
        // 0.9 m from the ring's front: half-way between stop and slow distances.
        av.observe(0.1, &at, &[reading(0.9 / 10f64.to_radians().cos())], &cfg.avoidance);
        let c = av.command(&at, &ahead(10.0), GO, &cfg);
        assert!((c.speed_mps - 0.275).abs() < 0.01, "{c:?} {:?}", av.state());
        assert!(matches!(av.state(), AvoidanceState::Slowing { distance_m } if (distance_m - 0.9).abs() < 0.01));
        // 0.3 m: stop, and the echo is left of centre, so turn right.
        av.observe(0.2, &at, &[reading(0.3)], &cfg.avoidance);
        let c = av.command(&at, &ahead(10.0), GO, &cfg);
        assert_eq!(
            c,
            VelocityCommand {
                speed_mps: 0.0,
                turn_rate_rad_s: -0.8
            }
        );
        assert!(matches!(
            av.state(),
            AvoidanceState::Stopped {
                obstacle: Side::Left,
                ..
            }
        ));
        // Turned 90 degrees right (theta -pi/2): the echo point is now on the left, the goal too (still +y).
        let turned = PlanarPose { theta: -PI / 2.0, ..at };
        let goal_left = GoalOffset {
            heading_error_rad: PI / 2.0,
            ..ahead(10.0)
        };
        let c = av.command(&turned, &goal_left, GO, &cfg);
        assert!(
            matches!(
                av.state(),
                AvoidanceState::Following {
                    obstacle: Side::Left,
                    edge_m: Some(_)
                }
            ),
            "{:?}",
            av.state()
        );
        assert!((c.speed_mps - 0.2).abs() < 1e-12, "{c:?}");
        // The echo is about 0.54 m left of the centre line, nearer than the follow distance: turn away (right).
        assert!(c.turn_rate_rad_s < 0.0, "{c:?}");
        // Past the obstacle (its echo behind), the goal's bearing is clear: the controller's command passes again.
        let past = PlanarPose { x: 2.0, ..turned };
        assert_eq!(av.command(&past, &goal_left, GO, &cfg), GO);
        assert_eq!(av.state(), AvoidanceState::Clear);
        // A no-echo reading from the same disc forgets its point; old points are forgotten anyway.
        av.observe(0.3, &at, &[reading(0.3)], &cfg.avoidance);
        av.observe(0.4, &at, &[reading(5.0)], &cfg.avoidance);
        assert_eq!(av.command(&at, &ahead(10.0), GO, &cfg), GO);
        av.observe(0.5, &at, &[reading(0.3)], &cfg.avoidance);
        av.observe(2.0, &at, &[], &cfg.avoidance);
        assert_eq!(av.command(&at, &ahead(10.0), GO, &cfg), GO);
    }

    #[test]
    fn echoes_stay_in_place_while_the_robot_moves() {
        let cfg = NavigationConfig::default();
        let mut av = Avoidance::default();
        let straight = DiscPose {
            x_m: 0.25,
            y_m: 0.0,
            theta_rad: 0.0,
        };
        av.observe(
            0.0,
            &PlanarPose::default(),
            &[SonarReading {
                range_m: 2.0,
                disc: straight,
            }],
            &cfg.avoidance,
        );
        // 1.2 m further along +y the obstacle is 0.8 m ahead of the ring.
        let moved = PlanarPose {
            y: 1.2,
            ..PlanarPose::default()
        };
        av.command(&moved, &ahead(10.0), GO, &cfg);
        assert!(
            matches!(av.state(), AvoidanceState::Slowing { distance_m } if (distance_m - 0.8).abs() < 1e-9),
            "{:?}",
            av.state()
        );
    }
}
