//! The lower-level obstacle-avoidance behaviour of the paper (section 4.2): from the sonar ring it slows the robot
//! when something is in the corridor ahead, stops it when that is close, and then bypasses the obstacle (turns away
//! and follows its edge) until the bearing to the waypoint is clear, overriding the controller's command meanwhile.
//!
//! The firmware fires one disc at a time, so the echoes are remembered (a disc is known by its pose), each for
//! `sonar_memory_s` after it was heard, as points of the dead-reckoning frame, whose pose is smooth: the points stay
//! where the obstacle is while the robot moves and turns between readings, and the layer avoids what it remembers. A
//! disc's next echo clears what its beam held nearer; its silence clears nothing, since a flat face echoes only near
//! its normal. An echo that may lie in the corridor ahead is kept until the robot could have come to its stop
//! distance at the slow speed, since a face met obliquely goes silent as the robot nears it. For the way ahead each
//! echo counts anywhere on its arc across the beam: a disc reports the nearest surface in its cone, not where in the
//! cone it is. The front of the sonar ring stands for the front of the body: distances ahead are measured from the
//! foremost disc.
//!
//! Echoes stored as fixed points describe a still world. Something that moves is recognised by its range rate: when a
//! disc reports an echo where its previous one, seen from where the disc is now, would be nearer than the robot's own
//! motion explains by more than `approach_speed_mps` per second, that thing is closing on the robot by itself (a
//! person walking into the path). The layer then yields: it stops and stands still, neither turning nor driving,
//! while that thing, followed from where it was seen at the speed it moved, is still on its way across the path
//! ahead within `yield_distance_m` (for at most `yield_hold_s` after it was last seen), so the person passes in
//! front instead of being met on a bypass that turns into their way. A sonar gives no bearing within its beam, so the
//! thing is followed at bearings across the whole beam, and the plan kept is the one safest wherever it is. Something
//! first heard by a disc beside a sector the ring does not cover has no range rate yet and may not be heard again in
//! time (a walker on a collision course keeps its bearing, and at the robot's pace that bearing can lie in the gap):
//! until its disc's next readings tell, it is followed as a walker crossing toward the path at a brisk pace. The
//! bearings at which a walker would have been heard by another disc (or by the same disc a cycle before), a
//! person's rounded body echoing from any side, are dropped. Stops are predicted at the firmware's braking, from the
//! speed the odometry measures; when standing would still leave a walker within the margin, the robot backs
//! straight out of their way while the corridor behind is clear.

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
    /// Something ahead closes on the robot faster than the robot's own motion explains: standing still for it to
    /// pass. `distance_m` from the front of the ring to its nearest such echo, `closing_mps` its fastest own
    /// closing speed.
    Yielding { distance_m: f64, closing_mps: f64 },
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
    /// The robot's dead-reckoned heading then, rad.
    theta: f64,
    /// How long it is remembered after it was heard, seconds ([`Avoidance::memory_for`]).
    hold_s: f64,
    /// Its range, metres, and its disc's axis in the dead-reckoning frame then, radians counter-clockwise from +y:
    /// the echo came from somewhere on the arc of that range across the beam.
    range_m: f64,
    axis_rad: f64,
}

/// Where a thing that closed on a disc may be and how it is taken to move: one bearing across the beam.
#[derive(Clone, Copy, Debug)]
struct Walker {
    /// In the dead-reckoning frame, metres.
    x: f64,
    y: f64,
    /// How it is taken to move, m/s in the dead-reckoning frame ([`walking_velocity`]).
    vx: f64,
    vy: f64,
}

/// Bearings across the beam at which a still echo may lie, in half cones from the disc's axis.
const ARC_ACROSS_BEAM: [f64; 7] = [-1.0, -2.0 / 3.0, -1.0 / 3.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0];

/// Bearings across the beam at which an approaching echo is followed, in half cones from the disc's axis.
const BEARINGS_ACROSS_BEAM: [f64; 5] = [-1.0, -0.5, 0.0, 0.5, 1.0];

/// An echo that closed on its disc faster than the robot's motion explains. A sonar measures range only: the thing
/// is somewhere on the arc of that range across the 30 degree beam, so it is followed at bearings across the whole
/// arc (at the beam's edge it may be a metre from the axis at 4 m, and crossing a second earlier or later).
#[derive(Clone, Debug)]
struct Approach {
    t: f64,
    /// The bearings that agree with what the other discs heard (or did not hear) just before.
    across: Vec<Walker>,
    /// Its own closing speed along the disc's line of sight, m/s.
    closing_mps: f64,
    /// Followed until then.
    until: f64,
}

/// What the walkers followed ask of the robot: whether to yield, and whether to back out of their way.
#[derive(Clone, Copy, Debug)]
struct Yield {
    /// From the ring's front to the nearest walker yielded to, metres, and the fastest such walker's closing speed.
    distance_m: f64,
    closing_mps: f64,
    yields: bool,
    /// A walker yielded to would pass a standing robot within the margin, and backing keeps them further away.
    wants_back: bool,
    /// Backing would bring some walker nearer than standing.
    against_back: bool,
}

/// The pace at which something first heard beside a blind sector is taken to walk toward the path, m/s: a brisk
/// walker. (With an `approach_speed_mps` above it, nothing at that pace counts as moving.)
const UNHEARD_WALK_MPS: f64 = 1.4;

/// A disc's latest reading: where it looked from and how far it saw (to the echo, or to the maximum range when it
/// heard nothing), in the dead-reckoning frame.
#[derive(Clone, Copy, Debug)]
struct View {
    disc: DiscPose,
    t: f64,
    origin: (f64, f64),
    /// The disc's axis, a unit vector.
    axis: (f64, f64),
    seen_to: f64,
}

/// How far inside another disc's beam, and nearer than its reading, a walker must have been for that reading to rule
/// the walker out, metres: the range noise and the walker's half width, so that a walker at the beam's edge is not.
const SEEN_MARGIN_M: f64 = 0.15;

/// The layer's memory of echoes and its state.
#[derive(Clone, Debug)]
pub struct Avoidance {
    echoes: Vec<Echo>,
    /// Each disc's latest reading.
    views: Vec<View>,
    /// The discs heard from so far.
    discs: Vec<DiscPose>,
    approaches: Vec<Approach>,
    front_x: f64,
    /// The rearmost disc: the back of the body.
    rear_x: f64,
    /// The time of the newest readings.
    t: f64,
    state: AvoidanceState,
    /// Set while yielding; the bypass state underneath it (`state`) resumes afterwards.
    yielding: Option<(f64, f64)>,
    /// Backing out of a walker's way while yielding.
    backing: bool,
    /// The dead-reckoned pose and time of the last readings, and the forward speed measured between the last two.
    last_pose: Option<(f64, PlanarPose)>,
    measured_mps: Option<f64>,
}

impl Default for Avoidance {
    fn default() -> Self {
        Avoidance {
            echoes: Vec::new(),
            views: Vec::new(),
            discs: Vec::new(),
            approaches: Vec::new(),
            front_x: 0.0,
            rear_x: 0.0,
            t: 0.0,
            state: AvoidanceState::Clear,
            yielding: None,
            backing: false,
            last_pose: None,
            measured_mps: None,
        }
    }
}

/// How far ahead in time a walker's crossing is predicted, seconds: a walker in the robot's corridor who keeps
/// pace with it is in the way for this long.
const PREDICTION_HORIZON_S: f64 = 4.0;
/// Instants the prediction checks between a walker's entering and leaving the corridor.
const PREDICTION_STEPS: usize = 16;

/// How far the robot drives in a time from now, changing its speed from `v0` to `top` at `accel` (up or down).
struct Progress {
    v0: f64,
    top: f64,
    accel: f64,
}

impl Progress {
    fn distance(&self, t: f64) -> f64 {
        let change = self.top - self.v0;
        let ramp = (change.abs() / self.accel).clamp(0.0, t);
        self.v0 * ramp + 0.5 * change.signum() * self.accel * ramp * ramp + self.top * (t - ramp)
    }
}

/// The most the robot may have turned between a disc's two echoes for their ranges to be compared, radians.
const STEADY_HEADING_RAD: f64 = 3.0 * std::f64::consts::PI / 180.0;

/// How far a disc's new echo may lie from its previous one to count as the same thing having moved, metres: the
/// range noise and the beam's width at a few metres, plus what a person walks between two readings (below).
const SAME_THING_M: f64 = 0.3;

/// The fastest walk an echo is followed at, m/s: a brisk walker. A disc's new echo further from its previous one than
/// this allows is something else (an edge coming into the beam), not a range rate.
const FASTEST_WALK_MPS: f64 = 2.0;

/// How long a superseded echo is kept at least, seconds: long enough for the bypass to take the robot a body's width
/// aside at its speed (0.2 m/s).
const SUPERSEDED_MEMORY_S: f64 = 4.0;

/// The longest time between a disc's two echoes whose ranges are compared for a range rate, seconds: a P2-AT's ring
/// cycle (0.64 s) and some slack. Older echoes may be of something else.
const RANGE_RATE_SPAN_S: f64 = 1.0;

/// The edge of what is being followed, beside the body.
#[derive(Clone, Copy, Debug)]
struct Edge {
    /// From the centre line to the nearest echo, metres.
    distance_m: f64,
    /// The face's direction against the robot's heading, counter-clockwise, radians; when its echoes span enough of
    /// it to tell.
    direction_rad: Option<f64>,
}

/// Echoes this much farther out than the nearest one beside the body are taken to lie on the same face, metres.
const SAME_FACE_M: f64 = 0.3;
/// The least span along the body of a face's echoes that gives its direction, metres (the P2-AT's side discs stand
/// 0.29 m apart).
const MIN_FACE_SPAN_M: f64 = 0.2;
/// How steeply the robot approaches or leaves a face it follows, radians per metre off the follow distance ...
const FACE_APPROACH_PER_M: f64 = 1.0;
/// ... and at most (20 degrees): a side disc (30 degree cone) still hears a flat face its axis meets up to 35 degrees
/// off the normal, since sound comes back from within 20 degrees of it.
const MAX_FACE_APPROACH_RAD: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// Half the sonar beam's cone, radians: the emulated and the real Pioneer discs cover about 30 degrees.
const BEAM_HALF_ANGLE_RAD: f64 = 15.0 * std::f64::consts::PI / 180.0;

/// Something heard by disc `d` at `range_m` from the robot at `local`, put at each of [`BEARINGS_ACROSS_BEAM`]:
/// where it is in the dead-reckoning frame, moving at `velocity(where, how far left of the robot's centre line)`.
fn walkers_across_beam(
    local: &PlanarPose,
    d: DiscPose,
    range_m: f64,
    velocity: impl Fn((f64, f64), f64) -> (f64, f64),
) -> Vec<Walker> {
    let (f, l) = axes(local.theta);
    BEARINGS_ACROSS_BEAM
        .map(|k| {
            let a = d.theta_rad + k * BEAM_HALF_ANGLE_RAD;
            let (px, py) = (d.x_m + range_m * a.cos(), d.y_m + range_m * a.sin());
            let (x, y) = (local.x + px * f.0 + py * l.0, local.y + px * f.1 + py * l.1);
            let (vx, vy) = velocity((x, y), py);
            Walker { x, y, vx, vy }
        })
        .to_vec()
}

/// Whether a point at `offset` from a disc looking along `axis` (a unit vector) lies in its beam nearer than `range`
/// (less a margin for the range noise), so that the disc would have echoed from it.
fn in_beam(offset: (f64, f64), axis: (f64, f64), range: f64) -> bool {
    let along = offset.0 * axis.0 + offset.1 * axis.1;
    let across = (offset.0 * axis.1 - offset.1 * axis.0).abs();
    along > 0.0 && across <= along * BEAM_HALF_ANGLE_RAD.tan() && along.hypot(across) < range - 0.05
}

/// The walkers of `across` (one thing heard at time `t`, followed at bearings across its disc's beam) that agree with
/// the ring's latest readings before it: a walker that, walking back from where it is taken to be at the pace it is
/// taken to walk, would have been well inside another disc's beam, nearer than that disc then saw, is not there,
/// since a person's rounded body echoes from any side. A sonar gives no bearing within its beam, but the ring's
/// other beams, and the same beam a cycle before, say where the thing was not: on a P2-AT the front and rear 90
/// degree discs, 0.29 m apart on the same side, look along parallel axes, so a walker abeam or behind the front
/// disc's axis is also in the rear one's beam, and one that the rear disc did not hear is ahead of it, on the
/// blind gap's side. (A walker first heard at 75 to 78 degrees from the front 90 degree disc, at the edge of the
/// gap, was followed at every bearing of the beam; behind the centre a stopped robot is in their way, ahead of it a
/// moving one, and the layer drove on into them.) When no walker agrees (a lost echo), all are kept.
fn unheard_elsewhere(across: Vec<Walker>, views: &[View], t: f64) -> Vec<Walker> {
    let (s, c) = BEAM_HALF_ANGLE_RAD.sin_cos();
    let agreeing: Vec<Walker> = across
        .iter()
        .copied()
        .filter(|w| {
            !views.iter().any(|v| {
                let dt = t - v.t;
                if !(0.0..=RANGE_RATE_SPAN_S).contains(&dt) {
                    return false;
                }
                let offset = (w.x - w.vx * dt - v.origin.0, w.y - w.vy * dt - v.origin.1);
                let along = offset.0 * v.axis.0 + offset.1 * v.axis.1;
                let across = (offset.0 * v.axis.1 - offset.1 * v.axis.0).abs();
                // Inside the cone by the margin (its distance from the cone's edge), and nearer than the reading.
                along * s - across * c >= SEEN_MARGIN_M && along.hypot(across) <= v.seen_to - SEEN_MARGIN_M
            })
        })
        .collect();
    if agreeing.is_empty() {
        across
    } else {
        agreeing
    }
}

/// The robot's forward and left unit vectors in the dead-reckoning frame (theta 0 faces +y).
fn axes(theta: f64) -> ((f64, f64), (f64, f64)) {
    ((-theta.sin(), theta.cos()), (-theta.cos(), -theta.sin()))
}

impl Avoidance {
    pub fn state(&self) -> AvoidanceState {
        match self.yielding {
            Some((distance_m, closing_mps)) => AvoidanceState::Yielding {
                distance_m,
                closing_mps,
            },
            None => self.state,
        }
    }

    /// Forgets the bypass in progress (a new waypoint, a stop); the echoes stay.
    pub fn reset(&mut self) {
        self.state = AvoidanceState::Clear;
        self.yielding = None;
        self.backing = false;
    }

    /// Takes in `readings` taken at `local` (the dead-reckoned pose) at time `t`.
    pub fn observe(&mut self, t: f64, local: &PlanarPose, readings: &[SonarReading], cfg: &AvoidanceConfig) {
        if let Some((t0, p0)) = self.last_pose.filter(|(t0, _)| t > *t0) {
            // The robot's own speed, as its odometry measures it: the firmware brakes and accelerates at its own rates,
            // so the speed commanded is not the speed driven.
            let (f0, _) = axes(p0.theta);
            self.measured_mps = Some(((local.x - p0.x) * f0.0 + (local.y - p0.y) * f0.1) / (t - t0));
        }
        self.last_pose = Some((t, *local));
        self.t = t;
        let (f, l) = axes(local.theta);
        for r in readings {
            let d = r.disc;
            if ![d.x_m, d.y_m, d.theta_rad].iter().all(|v| v.is_finite()) {
                continue;
            }
            if !self.discs.contains(&d) && self.discs.len() < MAX_ECHOES {
                self.discs.push(d);
            }
            self.front_x = self.front_x.max(d.x_m);
            self.rear_x = self.rear_x.min(d.x_m);
            let echo = r.range_m.is_finite() && r.range_m >= 0.0 && r.range_m < cfg.sonar_max_range_m;
            // The disc's view now: what it remembers nearer than this inside its beam is gone. An echo it took
            // looking elsewhere (before the robot turned) is kept, superseded, until it is too old: the obstacle
            // the robot turned away from is still there, and the bypass must not end through it.
            let seen_to = if echo { r.range_m } else { cfg.sonar_max_range_m };
            let origin = (local.x + d.x_m * f.0 + d.y_m * l.0, local.y + d.x_m * f.1 + d.y_m * l.1);
            let (c, s) = (d.theta_rad.cos(), d.theta_rad.sin());
            let axis = (c * f.0 + s * l.0, c * f.1 + s * l.1);
            let previous = self
                .echoes
                .iter()
                .filter(|e| e.disc == d && !e.superseded)
                .max_by(|a, b| a.t.total_cmp(&b.t))
                .copied();
            let view = View {
                disc: d,
                t,
                origin,
                axis,
                seen_to,
            };
            let views_before = self.views.clone();
            self.views.retain(|v| v.disc != d);
            if self.views.len() < MAX_ECHOES {
                self.views.push(view);
            }
            if !echo {
                // Silence is no proof of free space: sound off a flat face comes back only near its normal, so a
                // face the disc heard a moment ago goes silent as the robot comes nearer or turns. What the disc
                // echoed stays until it is too old or a farther echo shows its beam clear.
                continue;
            }
            self.echoes
                .retain(|e| e.disc != d || !in_beam((e.x - origin.0, e.y - origin.1), axis, seen_to));
            for e in self.echoes.iter_mut().filter(|e| e.disc == d) {
                e.superseded = true;
            }
            let (px, py) = (
                d.x_m + r.range_m * d.theta_rad.cos(),
                d.y_m + r.range_m * d.theta_rad.sin(),
            );
            let mut echo = Echo {
                disc: d,
                t,
                x: local.x + px * f.0 + py * l.0,
                y: local.y + px * f.1 + py * l.1,
                superseded: false,
                theta: local.theta,
                hold_s: self.memory_for(d, r.range_m, cfg),
                range_m: r.range_m,
                axis_rad: local.theta + d.theta_rad,
            };
            let closing = previous.and_then(|p| own_closing_speed(&p, &echo, origin, axis, r.range_m, cfg));
            if closing.is_none()
                && UNHEARD_WALK_MPS > cfg.approach_speed_mps
                && self.borders_blind_sector(d)
                && !self.heard_near(&echo)
            {
                // Something heard for the first time by a disc beside a sector the ring does not cover gives no
                // range rate yet, and a walker on a collision course keeps its bearing there (72 degrees for a
                // 1.2 m/s walker and a 0.4 m/s robot, between the 50 and 90 degree beams): it may not be heard
                // again before it is too late. So it is taken to be a walker crossing square toward the path at a
                // brisk pace until the next readings tell.
                let across = walkers_across_beam(local, d, r.range_m, |_, across_m| {
                    let toward = -across_m.signum() * UNHEARD_WALK_MPS;
                    (toward * l.0, toward * l.1)
                });
                let across = unheard_elsewhere(across, &views_before, t);
                self.approaches.push(Approach {
                    t,
                    across,
                    closing_mps: UNHEARD_WALK_MPS,
                    until: t + RANGE_RATE_SPAN_S,
                });
            }
            if let Some(closing_mps) = closing {
                // Something that moves does not stay where it was heard.
                echo.hold_s = cfg.sonar_memory_s;
                let across = walkers_across_beam(local, d, r.range_m, |at, _| walking_velocity(local, at, closing_mps));
                let across = unheard_elsewhere(across, &views_before, t);
                self.approaches.push(Approach {
                    t,
                    across,
                    closing_mps,
                    until: t + cfg.yield_hold_s,
                });
            }
            self.echoes.push(echo);
        }
        self.approaches.retain(|a| a.t <= t && t <= a.until);
        if self.approaches.len() > MAX_ECHOES {
            self.approaches.drain(..self.approaches.len() - MAX_ECHOES);
        }
        self.echoes.retain(|e| {
            let memory = if e.superseded {
                SUPERSEDED_MEMORY_S.max(e.hold_s)
            } else {
                e.hold_s
            };
            t - e.t <= memory && e.t <= t
        });
        if self.echoes.len() > MAX_ECHOES {
            // Echoes are pushed in time order: the oldest go.
            self.echoes.drain(..self.echoes.len() - MAX_ECHOES);
        }
    }

    /// How long an echo at `range_m` from disc `d` is remembered. `sonar_memory_s`, or, for an echo that may lie
    /// in the corridor ahead (anywhere on its arc across the beam), long enough for the robot to come from there to
    /// the stop distance at the slow speed (at most the slowing band's worth): a flat face echoes only near its
    /// normal, so the discs stop hearing a face met obliquely as the robot nears it, and the robot that slowed for
    /// it must not forget it before it is close enough to stop. (A car's corner 1.6 m ahead was forgotten after 3 s
    /// at 0.6 m, when the robot sped up again and drove into it.)
    fn memory_for(&self, d: DiscPose, range_m: f64, a: &AvoidanceConfig) -> f64 {
        let from_front = ARC_ACROSS_BEAM
            .iter()
            .map(|k| {
                let b = d.theta_rad + k * BEAM_HALF_ANGLE_RAD;
                (d.x_m + range_m * b.cos(), d.y_m + range_m * b.sin())
            })
            .filter(|&(x, y)| x > self.front_x && y.abs() <= a.corridor_half_width_m)
            .map(|(x, _)| x - self.front_x)
            .min_by(f64::total_cmp);
        let Some(from_front) = from_front else {
            return a.sonar_memory_s;
        };
        let slowest = a.slow_speed_mps.max(0.01);
        let band = (a.slow_distance_m - a.stop_distance_m) / slowest;
        a.sonar_memory_s + ((from_front - a.stop_distance_m) / slowest).clamp(0.0, band)
    }

    /// Whether disc `d`'s beam has no neighbouring beam on one side among the discs heard from: the ring does not
    /// cover the bearings there (a P2-AT's 50 and 90 degree beams leave 65 to 75 degrees uncovered).
    fn borders_blind_sector(&self, d: DiscPose) -> bool {
        let reach = 2.0 * BEAM_HALF_ANGLE_RAD + 1e-3;
        let beside = |side: f64| {
            self.discs.iter().any(|o| {
                let off = (o.theta_rad - d.theta_rad)
                    .sin()
                    .atan2((o.theta_rad - d.theta_rad).cos())
                    * side;
                off > 1e-6 && off <= reach
            })
        };
        !(beside(1.0) && beside(-1.0))
    }

    /// Whether a remembered echo could be of the same thing as `echo` (before it is added), so that it is not new:
    /// one near it, or one heard within the last range-rate span no farther from it than a brisk walker goes in
    /// between (a walker heard by one disc and then by its neighbour, or by the other disc at the same angle).
    fn heard_near(&self, echo: &Echo) -> bool {
        self.echoes.iter().any(|e| {
            let apart = (e.x - echo.x).hypot(e.y - echo.y);
            let since = echo.t - e.t;
            apart <= 2.0 * SAME_THING_M
                || ((0.0..=RANGE_RATE_SPAN_S).contains(&since) && apart <= SAME_THING_M + FASTEST_WALK_MPS * since)
        })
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

    /// The nearest echo in the corridor straight ahead, measured from the front of the ring, with the lateral offset
    /// of that echo on its disc's axis, taking each echo anywhere on its arc across the beam. A disc reports the
    /// nearest surface inside its cone, not where in the cone it lies: sound off a flat face comes back from the part
    /// of the cone nearest the face's normal, which for a face met obliquely lies toward the robot's centre line from
    /// the disc's axis. (A car's corner met at 15 degrees was last heard 2.15 m away by the 10 degree disc; on the
    /// axis that echo lay just outside the corridor, and the robot drove into the corner inside its width.) The
    /// offset is the axis's, the middle of where the thing may be, not that of the arc's point in the corridor: that
    /// point is often the arc's end on the far side of the centre line, and turning away from it turns toward the
    /// rest of the arc. (Figure 5's car heard by the -10 degree disc, the arc's point in the corridor 0.26 m left and
    /// its axis 0.42 m right at the car's corner: the robot turned right, toward the car.)
    fn nearest_ahead(&self, local: &PlanarPose, half_width: f64) -> Option<(f64, f64)> {
        let (f, l) = axes(local.theta);
        let (x0, y0) = (local.x, local.y);
        self.echoes
            .iter()
            .filter(|e| !e.superseded)
            .flat_map(|e| {
                let disc = (e.x + e.range_m * e.axis_rad.sin(), e.y - e.range_m * e.axis_rad.cos());
                let axis_left = (e.x - x0) * l.0 + (e.y - y0) * l.1;
                ARC_ACROSS_BEAM.iter().map(move |k| {
                    let a = e.axis_rad + k * BEAM_HALF_ANGLE_RAD;
                    let (dx, dy) = (disc.0 - e.range_m * a.sin() - x0, disc.1 + e.range_m * a.cos() - y0);
                    (dx * f.0 + dy * f.1, dx * l.0 + dy * l.1, axis_left)
                })
            })
            .filter(|&(x, y, _)| x > 0.0 && y.abs() <= half_width)
            .map(|(x, _, axis_left)| ((x - self.front_x).max(0.0), axis_left))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// The edge beside the body on `side`, from the current echoes there, or the superseded ones when there are
    /// none: sound reflects off a flat face specularly, so a disc that looks at a face obliquely hears nothing
    /// although the face is still there.
    fn edge(&self, local: &PlanarPose, side: Side, reach: f64) -> Option<Edge> {
        self.edge_within(local, side, -reach, self.front_x + reach)
    }

    /// The edge on `side` from the echoes between `from` and `to` along the body (forward, metres).
    fn edge_within(&self, local: &PlanarPose, side: Side, from: f64, to: f64) -> Option<Edge> {
        let beside = |superseded| -> Vec<(f64, f64)> {
            self.points(local, superseded)
                .filter(|&(x, y)| x > from && x < to && y * side.sign() > 0.0)
                .collect()
        };
        let mut points = beside(false);
        if points.is_empty() {
            points = beside(true);
        }
        let distance_m = points.iter().map(|&(_, y)| y.abs()).min_by(f64::total_cmp)?;
        // The face's direction: the least-squares line through the echoes of the face nearest the body.
        let face: Vec<(f64, f64)> = points
            .into_iter()
            .filter(|&(_, y)| y.abs() <= distance_m + SAME_FACE_M)
            .collect();
        let (lo, hi) = face
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(x, _)| {
                (lo.min(x), hi.max(x))
            });
        let direction_rad = (hi - lo >= MIN_FACE_SPAN_M).then(|| {
            let n = face.len() as f64;
            let (mx, my) = face
                .iter()
                .fold((0.0, 0.0), |(sx, sy), &(x, y)| (sx + x / n, sy + y / n));
            let (sxy, sxx) = face.iter().fold((0.0, 0.0), |(sxy, sxx), &(x, y)| {
                (sxy + (x - mx) * (y - my), sxx + (x - mx) * (x - mx))
            });
            sxy.atan2(sxx)
        });
        Some(Edge {
            distance_m,
            direction_rad,
        })
    }

    /// Whether the robot should stand still for something that closed on it by itself: its distance from the ring's
    /// front and the fastest closing speed among such things. Each approaching echo is followed from where it was
    /// seen, walking on as it was taken to move, for `yield_hold_s`: a walker crossing the beams is seen only now and
    /// then. Two plans are weighed against each walker: driving on (from `speed_mps`, accelerating to the
    /// controller's `wanted_mps`) and stopping (decelerating at the limit). Each gives the least distance along the
    /// path between the walker and the body while the walker is within the corridor; the robot stops when driving on
    /// comes within the margin and stopping keeps the walker further away. A walker who will cross in front of a
    /// stopped robot is let pass; one who will cross abeam or behind is not stopped for, since stopping would put the
    /// robot in their way.
    fn approaching(
        &self,
        local: &PlanarPose,
        speed_mps: f64,
        wanted_mps: f64,
        cfg: &NavigationConfig,
    ) -> Option<Yield> {
        let a = &cfg.avoidance;
        let (f, l) = axes(local.theta);
        // The speed driven: the odometry's once it has measured one (the firmware lags the command), else the command's.
        let v0 = self.measured_mps.filter(|v| v.is_finite()).unwrap_or(speed_mps);
        let drive_on = Progress {
            v0,
            top: wanted_mps.max(v0),
            accel: cfg.max_accel_mps2,
        };
        // The robot brakes at its firmware's rate, whatever the limiter allows the command.
        let braking = cfg.max_decel_mps2.min(a.braking_mps2);
        let stop = Progress {
            v0,
            top: 0.0,
            accel: braking,
        };
        let back_off = Progress {
            v0,
            top: -a.back_off_speed_mps,
            accel: braking,
        };
        // Backing needs the corridor behind clear for what it covers over the prediction and the stop distance.
        let may_back = a.back_off_speed_mps > 0.0
            && self
                .nearest_in_corridor(local, std::f64::consts::PI, a.corridor_half_width_m, true)
                .is_none_or(|(d, _)| d > a.stop_distance_m + a.back_off_speed_mps * PREDICTION_HORIZON_S);
        let half_width = a.corridor_half_width_m + SAME_THING_M;
        self.approaches
            .iter()
            .map(|p| {
                let since = (self.t - p.t).max(0.0);
                // Each bearing across the beam: the least separation driving on and stopping, and the distance.
                let across = p.across.iter().filter_map(|w| {
                    let (dx, dy) = (w.x + w.vx * since - local.x, w.y + w.vy * since - local.y);
                    let (ahead, left) = (dx * f.0 + dy * f.1, dx * l.0 + dy * l.1);
                    let distance = (ahead - self.front_x).max(0.0).hypot(left);
                    if distance > a.yield_distance_m {
                        return None;
                    }
                    // Behind the centre it is no reason to stop, but it still counts against stopping.
                    let distance = if ahead > 0.0 { distance } else { f64::INFINITY };
                    let (v_ahead, v_left) = (w.vx * f.0 + w.vy * f.1, w.vx * l.0 + w.vy * l.1);
                    // While it is within the corridor (widened by the margin), as it walks on.
                    let (t0, t1) = if v_left * left < 0.0 {
                        (
                            ((left.abs() - half_width) / v_left.abs()).max(0.0),
                            (left.abs() + half_width) / v_left.abs(),
                        )
                    } else if left.abs() <= half_width {
                        (0.0, f64::INFINITY)
                    } else {
                        return Some((f64::INFINITY, f64::INFINITY, f64::INFINITY, distance));
                    };
                    let t1 = t1.min(t0 + PREDICTION_HORIZON_S);
                    let separation = |plan: &Progress| {
                        (0..=PREDICTION_STEPS)
                            .map(|i| {
                                let t = t0 + (t1 - t0).max(0.0) * i as f64 / PREDICTION_STEPS as f64;
                                let relative = ahead + v_ahead * t - plan.distance(t);
                                (self.rear_x - relative).max(relative - self.front_x).max(0.0)
                            })
                            .fold(f64::INFINITY, f64::min)
                    };
                    let backing = if may_back { separation(&back_off) } else { 0.0 };
                    Some((separation(&drive_on), separation(&stop), backing, distance))
                });
                // The plan that keeps the walker furthest away wherever on the arc they are.
                let (driving, stopping, backing, distance) = across.fold(
                    (f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY),
                    |(d, s, b, r), (d1, s1, b1, r1)| (d.min(d1), s.min(s1), b.min(b1), r.min(r1)),
                );
                let yields = driving < SAME_THING_M && stopping.max(backing) > driving && distance.is_finite();
                Yield {
                    distance_m: if yields { distance } else { f64::INFINITY },
                    closing_mps: if yields { p.closing_mps } else { 0.0 },
                    yields,
                    // Backing out of the way when standing would leave the walker within the margin.
                    wants_back: yields && stopping < SAME_THING_M && backing > stopping,
                    // Backing would bring this one nearer than standing does.
                    against_back: backing < stopping.min(SAME_THING_M),
                }
            })
            .reduce(|y0, y1| Yield {
                distance_m: y0.distance_m.min(y1.distance_m),
                closing_mps: y0.closing_mps.max(y1.closing_mps),
                yields: y0.yields || y1.yields,
                wants_back: y0.wants_back || y1.wants_back,
                against_back: y0.against_back || y1.against_back,
            })
            .filter(|y| y.yields)
    }

    /// The command after avoidance: `wanted` is the controller's, `goal` where the waypoint lies, `speed_mps` the
    /// forward speed commanded now.
    pub fn command(
        &mut self,
        local: &PlanarPose,
        goal: &GoalOffset,
        wanted: VelocityCommand,
        speed_mps: f64,
        cfg: &NavigationConfig,
    ) -> VelocityCommand {
        let yielding = self.approaching(local, speed_mps, wanted.speed_mps, cfg);
        self.yielding = yielding.map(|y| (y.distance_m, y.closing_mps));
        self.backing = yielding.is_some_and(|y| y.wants_back && !y.against_back);
        let command = self.static_command(local, goal, wanted, cfg);
        match yielding {
            Some(_) if self.backing => VelocityCommand {
                speed_mps: -cfg.avoidance.back_off_speed_mps,
                turn_rate_rad_s: 0.0,
            },
            Some(_) => VelocityCommand::STOP,
            None => command,
        }
    }

    /// The command for a still world: slow, stop, bypass.
    fn static_command(
        &mut self,
        local: &PlanarPose,
        goal: &GoalOffset,
        wanted: VelocityCommand,
        cfg: &NavigationConfig,
    ) -> VelocityCommand {
        let a = &cfg.avoidance;
        let ahead = self.nearest_ahead(local, a.corridor_half_width_m);
        let ahead_m = ahead.map_or(f64::INFINITY, |(d, _)| d);
        let bypassing = match self.state {
            AvoidanceState::Stopped { obstacle, .. } | AvoidanceState::Following { obstacle, .. } => Some(obstacle),
            AvoidanceState::Clear | AvoidanceState::Slowing { .. } | AvoidanceState::Yielding { .. } => None,
        };
        let bypassing = bypassing.filter(|&side| {
            // The bypass ends when the waypoint's bearing is clear and turning to it does not cut across the edge
            // being followed: a waypoint on the obstacle's side waits until that edge is no longer beside the body.
            // Sound reflects off a flat face specularly, so the part of a face ahead of the body, seen obliquely,
            // gives no echo and the bearing looks clear through it; only the part abeam echoes.
            let toward_edge =
                goal.heading_error_rad * side.sign() > 0.0 && self.edge(local, side, a.follow_distance_m).is_some();
            !(self.goal_bearing_clear(local, goal, a) && ahead_m >= a.stop_distance_m && !toward_edge)
        });
        // A face beside the body nearer than the follow distance, on the side the waypoint lies: the controller would
        // turn into it, and the part of it ahead gives no echo (above). Follow it instead.
        let captured = bypassing
            .is_none()
            .then(|| self.edge_toward_goal(local, goal, a))
            .flatten();
        if let Some(obstacle) = captured {
            self.state = AvoidanceState::Following { obstacle, edge_m: None };
        }
        let bypassing = bypassing.or(captured);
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
            AvoidanceState::Clear | AvoidanceState::Yielding { .. } => wanted,
            AvoidanceState::Slowing { .. } => VelocityCommand {
                speed_mps: slow_cap(wanted.speed_mps),
                ..wanted
            },
            AvoidanceState::Stopped { obstacle, .. } => VelocityCommand {
                speed_mps: 0.0,
                turn_rate_rad_s: -obstacle.sign() * cfg.max_turn_rate_rad_s,
            },
            AvoidanceState::Following { obstacle, .. } => {
                let edge = self.edge(local, obstacle, a.follow_distance_m);
                self.state = AvoidanceState::Following {
                    obstacle,
                    edge_m: edge.map(|e| e.distance_m),
                };
                let turn = match edge {
                    // Along the face, approaching it when too far from it and leaving it when too near, at an angle
                    // small enough for the discs beside to keep hearing it. Steering on the distance alone weaves
                    // (nothing damps the heading), and a weaving robot swings its rear corner into the face.
                    Some(Edge {
                        distance_m: d,
                        direction_rad: Some(face),
                    }) => {
                        let approach = (FACE_APPROACH_PER_M * (d - a.follow_distance_m))
                            .clamp(-MAX_FACE_APPROACH_RAD, MAX_FACE_APPROACH_RAD);
                        cfg.heading_gain_per_s * (face + obstacle.sign() * approach)
                    }
                    // One echo, no direction: toward the edge when too far from it, away when too near.
                    Some(Edge { distance_m: d, .. }) => {
                        obstacle.sign() * cfg.heading_gain_per_s * (d - a.follow_distance_m)
                    }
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

    /// The side on which a face lies abeam, between the ring's rear and front, nearer than the follow distance while
    /// the waypoint lies on that side too. (Something ahead is the corridor's business: slow, stop, turn away.)
    fn edge_toward_goal(&self, local: &PlanarPose, goal: &GoalOffset, a: &AvoidanceConfig) -> Option<Side> {
        [Side::Left, Side::Right].into_iter().find(|&side| {
            goal.heading_error_rad * side.sign() > 0.0
                && self
                    .edge_within(local, side, self.rear_x, self.front_x)
                    .is_some_and(|e| e.distance_m < a.follow_distance_m)
        })
    }

    fn goal_bearing_clear(&self, local: &PlanarPose, goal: &GoalOffset, a: &AvoidanceConfig) -> bool {
        let reach = a.clear_distance_m.min(goal.distance_m);
        // Superseded echoes count: an obstacle turned away from still blocks the way back to the waypoint.
        self.nearest_in_corridor(local, goal.heading_error_rad, a.corridor_half_width_m, true)
            .is_none_or(|(d, _)| d > reach)
    }
}

/// How a thing closing on the robot at `closing_mps` by itself, seen at `echo` from the robot at `local`, is taken to
/// move. A sonar measures range only: the echo is the nearest point of the thing inside a 30 degree cone and slides
/// along its surface with the beam as the robot moves, so the motion across the beam is not observed. Off the
/// robot's bow the thing is taken to be crossing the path square to it, as a pedestrian crosses a way, at the
/// lateral speed whose component along the line of sight is the closing speed (at most a brisk walk); within the
/// front disc's half cone of the bow, to be coming straight at the robot.
fn walking_velocity(local: &PlanarPose, at: (f64, f64), closing_mps: f64) -> (f64, f64) {
    let (f, l) = axes(local.theta);
    let (dx, dy) = (at.0 - local.x, at.1 - local.y);
    let (ahead, left) = (dx * f.0 + dy * f.1, dx * l.0 + dy * l.1);
    let range = ahead.hypot(left).max(1e-9);
    let sin_bearing = left.abs() / range;
    if sin_bearing < BEAM_HALF_ANGLE_RAD.sin() {
        return (-closing_mps * dx / range, -closing_mps * dy / range);
    }
    let lateral = (closing_mps / sin_bearing).min(FASTEST_WALK_MPS);
    let toward = -left.signum() * lateral;
    (toward * l.0, toward * l.1)
}

/// The speed at which the thing behind `new` (a disc's echo at `range_m`, the disc at `origin` looking along `axis`)
/// closed on the disc by itself since `previous`, that disc's last echo, when it is above the configured approach
/// speed. The previous echo, a fixed point of the dead-reckoning frame, is where a still thing would be: seen from
/// the disc now it lies at a range the robot's own motion explains, and the new range is that much shorter only if
/// the thing came nearer. Only when the robot kept its heading in between (within [`STEADY_HEADING_RAD`]), the
/// previous echo is still inside the beam and the new one near enough to it to be the same thing.
fn own_closing_speed(
    previous: &Echo,
    new: &Echo,
    origin: (f64, f64),
    axis: (f64, f64),
    range_m: f64,
    cfg: &AvoidanceConfig,
) -> Option<f64> {
    let dt = new.t - previous.t;
    if !(dt > 0.0 && dt <= RANGE_RATE_SPAN_S) {
        return None;
    }
    // A turning robot sweeps its beams over the surfaces around it, and a nearer part of the same wall or car comes
    // into the cone: only a disc that kept its direction compares like with like.
    let turned = (new.theta - previous.theta).sin().abs();
    if turned > STEADY_HEADING_RAD.sin() {
        return None;
    }
    let offset = (previous.x - origin.0, previous.y - origin.1);
    if !in_beam(offset, axis, f64::INFINITY) {
        return None;
    }
    let moved = (new.x - previous.x).hypot(new.y - previous.y);
    if moved > SAME_THING_M + FASTEST_WALK_MPS * dt {
        return None;
    }
    let closing = (offset.0.hypot(offset.1) - range_m) / dt;
    (closing > cfg.approach_speed_mps).then_some(closing)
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

    /// A layer that has heard from every disc of a P2-AT's ring (silent readings), so it knows which beams have
    /// neighbours.
    fn knowing_the_ring() -> Avoidance {
        let mut av = Avoidance::default();
        let silent: Vec<SonarReading> = p2os::model::P2AT_SONAR
            .iter()
            .map(|p| SonarReading {
                range_m: 5.0,
                disc: DiscPose {
                    x_m: p.x_mm / 1000.0,
                    y_m: p.y_mm / 1000.0,
                    theta_rad: p.heading_deg.to_radians(),
                },
            })
            .collect();
        av.observe(
            0.0,
            &PlanarPose::default(),
            &silent,
            &NavigationConfig::default().avoidance,
        );
        av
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
        let mut av = knowing_the_ring();
        let at = PlanarPose::default();
        let reading = |range_m| SonarReading {
            range_m,
            disc: front_disc(),
        };
        av.observe(0.0, &at, &[reading(3.0)], &cfg.avoidance);
        assert_eq!(av.command(&at, &ahead(10.0), GO, 0.0, &cfg), GO);
        assert_eq!(av.state(), AvoidanceState::Clear);
        // 0.9 m from the ring's front on the disc's axis, between stop and slow distances. The echo may lie anywhere
        // on its arc across the beam: its nearest point inside the corridor is 20 degrees off the bow (10 off the
        // axis), 0.86 m out.
        let range = 0.9 / 10f64.to_radians().cos();
        av.observe(0.1, &at, &[reading(range)], &cfg.avoidance);
        let c = av.command(&at, &ahead(10.0), GO, 0.0, &cfg);
        let nearest = range * 20f64.to_radians().cos();
        assert!(
            matches!(av.state(), AvoidanceState::Slowing { distance_m } if (distance_m - nearest).abs() < 1e-9),
            "{:?}",
            av.state()
        );
        let capped = 0.15 + (0.4 - 0.15) * (nearest - 0.6) / (1.2 - 0.6);
        assert!((c.speed_mps - capped).abs() < 1e-9, "{c:?} {:?}", av.state());
        // 0.3 m: stop, and the echo is left of centre, so turn right.
        av.observe(0.2, &at, &[reading(0.3)], &cfg.avoidance);
        let c = av.command(&at, &ahead(10.0), GO, 0.0, &cfg);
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
        let c = av.command(&turned, &goal_left, GO, 0.0, &cfg);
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
        assert_eq!(av.command(&past, &goal_left, GO, 0.0, &cfg), GO);
        assert_eq!(av.state(), AvoidanceState::Clear);
        // A no-echo reading from the same disc keeps its point (a flat face is silent off its normal) ...
        av.reset();
        av.observe(0.3, &at, &[reading(0.3)], &cfg.avoidance);
        av.observe(0.4, &at, &[reading(5.0)], &cfg.avoidance);
        assert_eq!(av.command(&at, &ahead(10.0), GO, 0.0, &cfg).speed_mps, 0.0);
        // ... an echo beyond it shows the beam clear ...
        av.reset();
        av.observe(0.5, &at, &[reading(3.0)], &cfg.avoidance);
        assert_eq!(av.command(&at, &ahead(10.0), GO, 0.0, &cfg), GO);
        // ... and old points are forgotten anyway.
        av.observe(0.6, &at, &[reading(0.3)], &cfg.avoidance);
        av.observe(0.7, &at, &[reading(5.0)], &cfg.avoidance);
        av.observe(0.7 + cfg.avoidance.sonar_memory_s + 0.1, &at, &[], &cfg.avoidance);
        av.reset();
        assert_eq!(av.command(&at, &ahead(10.0), GO, 0.0, &cfg), GO);
    }

    /// Figure 5's parked car on seed 17, simplified: the -10 degree disc hears the car's near face 2.58 m out on its
    /// axis, 0.5 m right of the centre line, and then nothing more (the face is met obliquely). The robot drives 2 m on
    /// and has turned 3 degrees right: the nearest point of that echo's arc inside the corridor is now the arc's left
    /// end, 0.24 m left of the centre line, within the stop distance. The rest of the arc, and its axis, lie right:
    /// the robot turns left, keeping the car on its right.
    #[test]
    fn a_stop_turns_away_from_the_side_the_echo_was_heard_on() {
        let cfg = NavigationConfig::default();
        let mut av = knowing_the_ring();
        let right_front = DiscPose {
            x_m: 0.245,
            y_m: -0.027,
            theta_rad: (-10f64).to_radians(),
        };
        av.observe(
            0.1,
            &PlanarPose::default(),
            &[SonarReading {
                range_m: 2.58,
                disc: right_front,
            }],
            &cfg.avoidance,
        );
        let on = PlanarPose {
            y: 2.0,
            theta: (-3f64).to_radians(),
            ..PlanarPose::default()
        };
        let c = av.command(&on, &ahead(10.0), GO, 0.0, &cfg);
        assert!(
            matches!(
                av.state(),
                AvoidanceState::Stopped { distance_m, obstacle: Side::Right } if distance_m < cfg.avoidance.stop_distance_m
            ),
            "{:?}",
            av.state()
        );
        assert_eq!(
            c,
            VelocityCommand {
                speed_mps: 0.0,
                turn_rate_rad_s: cfg.max_turn_rate_rad_s
            }
        );
    }

    #[test]
    fn echoes_stay_in_place_while_the_robot_moves() {
        let cfg = NavigationConfig::default();
        let mut av = knowing_the_ring();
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
        // 1.2 m further along +y the echo's arc is 0.8 m ahead of the ring on the axis; its nearest point inside the
        // corridor (0.4 m half-width) is 10 degrees off the axis.
        let moved = PlanarPose {
            y: 1.2,
            ..PlanarPose::default()
        };
        av.command(&moved, &ahead(10.0), GO, 0.0, &cfg);
        let nearest = 2.0 * 10f64.to_radians().cos() - 1.2;
        assert!(
            matches!(av.state(), AvoidanceState::Slowing { distance_m } if (distance_m - nearest).abs() < 1e-9),
            "{:?}",
            av.state()
        );
    }

    /// The P2-AT's discs at 10 and -10, -30 and 50 degrees (specs/p2os.md section 3).
    fn disc(x_mm: f64, y_mm: f64, deg: f64) -> DiscPose {
        DiscPose {
            x_m: x_mm / 1000.0,
            y_m: y_mm / 1000.0,
            theta_rad: deg.to_radians(),
        }
    }

    /// The robot driving along +y under the layer at 10 Hz, its speed changed within the navigation limits, for
    /// `duration` seconds (or until it first stands still, with `end_at_rest`); `echo` gives each reading of the discs fired at that step
    /// (time, robot y) and `clearance` the body's distance from the obstacle then. Returns the least clearance and
    /// whether the layer stopped the robot. (The robot does not turn: what follows a stop is not looked at.)
    fn drive(
        discs: &[DiscPose],
        mut echo: impl FnMut(f64, f64, DiscPose) -> f64,
        mut clearance: impl FnMut(f64, f64) -> f64,
        duration: f64,
        end_at_rest: bool,
    ) -> (f64, bool) {
        let cfg = NavigationConfig::default();
        let mut av = knowing_the_ring();
        let (mut y, mut speed, mut t) = (0.0, 0.4, 0.0);
        let mut least = f64::INFINITY;
        let mut stopped = false;
        let mut next = 0;
        while !(stopped && end_at_rest) && t < duration {
            let at = PlanarPose {
                y,
                ..PlanarPose::default()
            };
            // One of these discs every third step: each fires about once a ring cycle, as on the P2-AT.
            let readings: Vec<SonarReading> = if ((t * 10.0f64).round() as usize).is_multiple_of(3) {
                let d = discs[next % discs.len()];
                next += 1;
                vec![SonarReading {
                    range_m: echo(t, y, d),
                    disc: d,
                }]
            } else {
                Vec::new()
            };
            av.observe(t, &at, &readings, &cfg.avoidance);
            let c = av.command(&at, &ahead(30.0 - y), GO, speed, &cfg);
            speed = c
                .speed_mps
                .clamp(speed - cfg.max_decel_mps2 * 0.1, speed + cfg.max_accel_mps2 * 0.1);
            stopped |= speed == 0.0;
            y += speed * 0.1;
            t += 0.1;
            least = least.min(clearance(t, y));
        }
        (least, stopped)
    }

    /// Figure 5's parked car, its south face 3 m ahead and just right of the robot's centre line (its corner 0.1 m
    /// inside the body's width): the front discs hear the face until they are 1.25 m from it, and then nothing, as
    /// sound off a flat face comes back only near its normal. The layer stops for the face it no longer hears (it
    /// drove into it when silence cleared the echoes, and when they were forgotten after a second).
    #[test]
    fn a_face_that_goes_silent_as_the_robot_nears_it_still_stops_the_robot() {
        let face_y = 3.0;
        let discs = [
            disc(245.0, -27.0, -10.0),
            disc(227.0, -79.0, -30.0),
            disc(245.0, 27.0, 10.0),
        ];
        let (least, stopped) = drive(
            &discs,
            |_, y, d| {
                let range = (face_y - y - d.x_m) / d.theta_rad.cos();
                if d.theta_rad < 0.0 && range > 1.25 {
                    range
                } else {
                    5.0
                }
            },
            |_, y| face_y - (y + 0.313),
            20.0,
            true,
        );
        assert!(stopped, "never stopped");
        assert!(least >= 0.3, "came within {least:.2} m of the face");
    }

    /// Figure 5's crossing pedestrian as the HIL world showed it on seeds 8, 13 and 18 (seed 8's geometry): a 0.25 m
    /// walker crossing from the left at 1.2 m/s, who starts 3.8 m left and 1.75 m ahead of a robot driving at
    /// 0.4 m/s, on a course to touch its front. The 50 degree disc hears them at the edge of its cone (where the
    /// sound comes back from their centre line), 15 degrees from its axis: placed on the axis, the echo said they
    /// would cross a metre ahead, and the robot drove on into them. Followed across the beam, it yields.
    #[test]
    fn a_walker_heard_at_the_edge_of_a_beam_is_yielded_to() {
        let discs = [
            disc(193.0, 119.0, 50.0),
            disc(147.0, 136.0, 90.0),
            disc(245.0, 27.0, 10.0),
        ];
        let walker = |t: f64| (-3.76 + 1.2 * t, 1.75);
        let (least, stopped) = drive(
            &discs,
            |t, y, d| {
                // The disc in the world (theta 0 faces +y, left is -x), and the walker's centre from it.
                let (wx, wy) = walker(t);
                let (dx, dy) = (wx + d.y_m, wy - (y + d.x_m));
                let bearing = (-dx).atan2(dy);
                if (bearing - d.theta_rad).abs() <= BEAM_HALF_ANGLE_RAD {
                    dx.hypot(dy) - 0.25
                } else {
                    5.0
                }
            },
            |t, y| {
                let (wx, wy) = walker(t);
                let (ex, ey) = ((wx.abs() - 0.2525).max(0.0), ((wy - y).abs() - 0.313).max(0.0));
                ex.hypot(ey) - 0.25
            },
            // Until the walker is past the robot's right side.
            (3.76 + 0.25 + 0.2525) / 1.2,
            false,
        );
        assert!(stopped, "never stopped");
        assert!(least >= 0.3, "the walker passed {least:.2} m from the body");
    }
}
