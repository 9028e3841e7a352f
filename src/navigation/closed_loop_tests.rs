//! The navigator in a closed loop with a simulated robot: a kinematic unicycle integrating the commands, an
//! estimator stand-in whose global pose is GPS-anchored inside GPS windows and drifts by dead reckoning outside
//! them, and a sonar ring ranging disc obstacles (a person; a wall as a row of small discs) and flat-sided blocks (a
//! parked car) with a 30 degree cone, a few discs fired per step. A block's faces reflect sound specularly, as the
//! HIL world's sonar does: a ray echoes off a face only within 20 degrees of its normal, so a face seen obliquely, and
//! a corner seen across its diagonal, give no echo.

use super::avoidance::{AvoidanceState, DiscPose, SonarReading};
use super::config::NavigationConfig;
use super::navigator::{ControllerKind, NavEvent, NavInput, NavState, Navigator};
use super::safety::AbortReason;
use super::steering::VelocityCommand;
use super::waypoint::{LatLon, LocalPoint, Waypoint};
use crate::geodesy::{Datum, Geodetic, LocalFrame};
use crate::pose::{GlobalPose, PlanarPose, Pose, PoseSource};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

const DT: f64 = 0.1;
/// P2-AT body, metres: half its length and half its width.
const HALF_LENGTH: f64 = 0.313;
const HALF_WIDTH: f64 = 0.2525;
/// Estimate error inside GPS windows (uniform per axis), metres.
const GPS_NOISE_M: f64 = 0.2;
/// Dead-reckoning drift outside GPS windows, metres per metre travelled.
const DRIFT_PER_M: f64 = 0.02;
/// The largest angle between a ray and a block face's normal that still echoes back (the HIL world's sonar).
const MAX_INCIDENCE_DEG: f64 = 20.0;

/// The P2-AT's 16 sonar discs (specs/p2os.md section 3), metres and radians.
fn p2at_discs() -> Vec<DiscPose> {
    let front = [
        (147.0, 136.0, 90.0),
        (193.0, 119.0, 50.0),
        (227.0, 79.0, 30.0),
        (245.0, 27.0, 10.0),
    ];
    let rear = [
        (-144.0, -136.0, -90.0),
        (-189.0, -119.0, -130.0),
        (-223.0, -79.0, -150.0),
        (-241.0, -27.0, -170.0),
    ];
    let disc = |(x, y, th): (f64, f64, f64)| DiscPose {
        x_m: x / 1000.0,
        y_m: y / 1000.0,
        theta_rad: th.to_radians(),
    };
    let mirror = |(x, y, th): (f64, f64, f64)| (x, -y, -th);
    let mut discs: Vec<DiscPose> = front.iter().copied().map(disc).collect();
    discs.extend(front.iter().rev().copied().map(mirror).map(disc));
    discs.extend(rear.iter().copied().map(disc));
    discs.extend(rear.iter().rev().copied().map(mirror).map(disc));
    discs
}

/// A disc obstacle (a person, a post): centre and radius in the local frame, metres.
#[derive(Clone, Copy)]
struct Disc {
    x: f64,
    y: f64,
    r: f64,
    walk: Option<Walk>,
}

/// A walk along x.
#[derive(Clone, Copy)]
struct Walk {
    /// m/s
    vx: f64,
    /// When it starts, s (infinite: when the robot first comes within `start_within_m`).
    from: f64,
    /// How long it lasts, s.
    duration: f64,
    start_within_m: Option<f64>,
}

impl Walk {
    fn timed(vx: f64, from: f64, until: f64) -> Option<Walk> {
        Some(Walk {
            vx,
            from,
            duration: until - from,
            start_within_m: None,
        })
    }
}

/// A flat-sided obstacle (a parked car): its corners in the local frame, metres, in order around it.
type Block = Vec<(f64, f64)>;

fn cross(a: (f64, f64), b: (f64, f64)) -> f64 {
    a.0 * b.1 - a.1 * b.0
}

/// Where a ray from `p` along the unit vector `d` first meets the polygon, and the cosine of its incidence there.
fn ray_block(p: (f64, f64), d: (f64, f64), block: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = block.len();
    (0..n)
        .filter_map(|k| {
            let (a, b) = (block[k], block[(k + 1) % n]);
            let e = (b.0 - a.0, b.1 - a.1);
            let denom = cross(d, e);
            if denom.abs() < 1e-12 {
                return None;
            }
            let w = (a.0 - p.0, a.1 - p.1);
            let (t, u) = (cross(w, e) / denom, cross(w, d) / denom);
            (t > 0.0 && (0.0..=1.0).contains(&u)).then(|| (t, denom.abs() / e.0.hypot(e.1)))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

fn segment_distance(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let e = (b.0 - a.0, b.1 - a.1);
    let u = (((p.0 - a.0) * e.0 + (p.1 - a.1) * e.1) / (e.0 * e.0 + e.1 * e.1)).clamp(0.0, 1.0);
    (p.0 - a.0 - u * e.0).hypot(p.1 - a.1 - u * e.1)
}

fn segments_cross(a: (f64, f64), b: (f64, f64), c: (f64, f64), d: (f64, f64)) -> bool {
    let side = |p: (f64, f64), q: (f64, f64), r: (f64, f64)| cross((q.0 - p.0, q.1 - p.1), (r.0 - p.0, r.1 - p.1));
    side(a, b, c) * side(a, b, d) < 0.0 && side(c, d, a) * side(c, d, b) < 0.0
}

fn inside(polygon: &[(f64, f64)], p: (f64, f64)) -> bool {
    let n = polygon.len();
    (0..n).fold(false, |inside, k| {
        let (a, b) = (polygon[k], polygon[(k + 1) % n]);
        if (a.1 > p.1) != (b.1 > p.1) && p.0 < a.0 + (p.1 - a.1) / (b.1 - a.1) * (b.0 - a.0) {
            !inside
        } else {
            inside
        }
    })
}

/// A polygon's side: its two ends.
type Segment = ((f64, f64), (f64, f64));

/// The distance between two polygons, 0 when they touch or overlap.
fn polygon_distance(a: &[(f64, f64)], b: &[(f64, f64)]) -> f64 {
    let edges = |p: &[(f64, f64)]| {
        let n = p.len();
        (0..n).map(|k| (p[k], p[(k + 1) % n])).collect::<Vec<Segment>>()
    };
    let (ea, eb) = (edges(a), edges(b));
    let overlap = a.iter().any(|&p| inside(b, p))
        || b.iter().any(|&p| inside(a, p))
        || ea
            .iter()
            .any(|&(p, q)| eb.iter().any(|&(r, s)| segments_cross(p, q, r, s)));
    if overlap {
        return 0.0;
    }
    let one_way = |pts: &[(f64, f64)], es: &[Segment]| {
        pts.iter()
            .flat_map(|&p| es.iter().map(move |&(q, r)| segment_distance(p, q, r)))
            .fold(f64::INFINITY, f64::min)
    };
    one_way(a, &eb).min(one_way(b, &ea))
}

struct World {
    frame: LocalFrame,
    truth: PlanarPose,
    /// Estimate error of the global pose, and the drift of the local (dead-reckoning) pose.
    global_error: (f64, f64),
    local_error: (f64, f64),
    /// A constant part of the GPS-anchored estimate's error: the receiver's slowly wandering error, which the GPS
    /// controller follows.
    gps_bias: (f64, f64),
    gps: bool,
    obstacles: Vec<Disc>,
    blocks: Vec<Block>,
    discs: Vec<DiscPose>,
    next_disc: usize,
    rng: StdRng,
    t: f64,
}

impl World {
    fn new(seed: u64, obstacles: Vec<Disc>) -> World {
        World {
            frame: LocalFrame::new(datum()),
            truth: PlanarPose::default(),
            global_error: (0.0, 0.0),
            local_error: (0.0, 0.0),
            gps_bias: (0.0, 0.0),
            gps: true,
            obstacles,
            blocks: Vec::new(),
            discs: p2at_discs(),
            next_disc: 0,
            rng: StdRng::seed_from_u64(seed),
            t: 0.0,
        }
    }

    fn step(&mut self, c: VelocityCommand) {
        let d = c.speed_mps * DT;
        self.truth.x -= d * self.truth.theta.sin();
        self.truth.y += d * self.truth.theta.cos();
        self.truth.theta += c.turn_rate_rad_s * DT;
        for o in &mut self.obstacles {
            if let Some(w) = &mut o.walk {
                let near = (o.x - self.truth.x).hypot(o.y - self.truth.y);
                if w.from.is_infinite() && w.start_within_m.is_some_and(|m| near <= m) {
                    w.from = self.t;
                }
                if self.t >= w.from && self.t < w.from + w.duration {
                    o.x += w.vx * DT;
                }
            }
        }
        self.local_error.0 += DRIFT_PER_M * d;
        if self.gps {
            self.global_error = (
                self.gps_bias.0 + self.rng.random_range(-GPS_NOISE_M..GPS_NOISE_M),
                self.gps_bias.1 + self.rng.random_range(-GPS_NOISE_M..GPS_NOISE_M),
            );
        } else {
            self.global_error.0 += DRIFT_PER_M * d;
            self.global_error.1 -= DRIFT_PER_M * d;
        }
        self.t += DT;
    }

    fn pose(&self, sigma_m: f64) -> Pose {
        let cov = [sigma_m * sigma_m, 0.0, 0.0, 0.0, sigma_m * sigma_m, 0.0, 0.0, 0.0, 1e-4];
        let global = PlanarPose {
            x: self.truth.x + self.global_error.0,
            y: self.truth.y + self.global_error.1,
            theta: self.truth.theta,
            cov,
        };
        let g = self.frame.to_geodetic_at_datum_height(global.x, global.y);
        Pose {
            t: self.t,
            local: PlanarPose {
                x: self.truth.x + self.local_error.0,
                y: self.truth.y + self.local_error.1,
                ..global
            },
            global: Some(GlobalPose {
                pose: global,
                lat: g.lat,
                lon: g.lon,
                height: None,
            }),
            source: if self.gps {
                PoseSource::Gps
            } else {
                PoseSource::DeadReckoning
            },
            ..Pose::default()
        }
    }

    /// Three discs fire per step; each ranges the obstacle over its 30 degree cone.
    fn sonar(&mut self) -> Vec<SonarReading> {
        let mut out = Vec::new();
        for _ in 0..3 {
            let disc = self.discs[self.next_disc];
            self.next_disc = (self.next_disc + 1) % self.discs.len();
            let range = self
                .obstacles
                .iter()
                .filter_map(|&o| self.range(disc, o))
                .chain(self.block_range(disc))
                .min_by(f64::total_cmp)
                .unwrap_or(5.0);
            let noise = self.rng.random_range(-0.01..0.01);
            out.push(SonarReading {
                range_m: range + noise,
                disc,
            });
        }
        out
    }

    /// The disc's echo off a disc obstacle. Sound comes back only along rays within MAX_INCIDENCE_DEG of the surface
    /// normal, as in the HIL world: for a disc, rays passing within r sin(20 degrees) of its centre. Of the cone's
    /// rays the one nearest the centre's direction echoes.
    fn range(&self, disc: DiscPose, o: Disc) -> Option<f64> {
        let th = self.truth.theta;
        let (f, l) = ((-th.sin(), th.cos()), (-th.cos(), -th.sin()));
        let px = self.truth.x + disc.x_m * f.0 + disc.y_m * l.0;
        let py = self.truth.y + disc.x_m * f.1 + disc.y_m * l.1;
        let (c, s) = (disc.theta_rad.cos(), disc.theta_rad.sin());
        let axis = (c * f.0 + s * l.0, c * f.1 + s * l.1);
        let (cx, cy) = (o.x - px, o.y - py);
        let centre = cx.hypot(cy);
        let off_axis = cross(axis, (cx, cy)).atan2(axis.0 * cx + axis.1 * cy).abs();
        let off_ray = (off_axis - 15f64.to_radians()).max(0.0);
        let miss = centre * off_ray.sin();
        (off_ray < std::f64::consts::FRAC_PI_2 && miss <= o.r * MAX_INCIDENCE_DEG.to_radians().sin())
            .then(|| centre * off_ray.cos() - (o.r * o.r - miss * miss).sqrt())
            .filter(|&r| r > 0.0 && r < 5.0)
    }

    /// The disc's echo off the blocks: the nearest face each ray meets echoes only near its normal.
    fn block_range(&self, disc: DiscPose) -> Option<f64> {
        let th = self.truth.theta;
        let (f, l) = ((-th.sin(), th.cos()), (-th.cos(), -th.sin()));
        let p = (
            self.truth.x + disc.x_m * f.0 + disc.y_m * l.0,
            self.truth.y + disc.x_m * f.1 + disc.y_m * l.1,
        );
        let max_incidence_cos = MAX_INCIDENCE_DEG.to_radians().cos();
        (-6..=6)
            .filter_map(|i| {
                let a = disc.theta_rad + (i as f64 * 2.5).to_radians();
                let d = (a.cos() * f.0 + a.sin() * l.0, a.cos() * f.1 + a.sin() * l.1);
                self.blocks
                    .iter()
                    .filter_map(|b| ray_block(p, d, b))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .filter(|&(_, cos_incidence)| cos_incidence >= max_incidence_cos)
                    .map(|(r, _)| r)
            })
            .min_by(f64::total_cmp)
            .filter(|&r| r < 5.0)
    }

    /// The body's rectangle in the local frame.
    fn body(&self) -> [(f64, f64); 4] {
        let th = self.truth.theta;
        let (f, l) = ((-th.sin(), th.cos()), (-th.cos(), -th.sin()));
        let at = |a: f64, b: f64| (self.truth.x + a * f.0 + b * l.0, self.truth.y + a * f.1 + b * l.1);
        [
            at(HALF_LENGTH, HALF_WIDTH),
            at(-HALF_LENGTH, HALF_WIDTH),
            at(-HALF_LENGTH, -HALF_WIDTH),
            at(HALF_LENGTH, -HALF_WIDTH),
        ]
    }

    /// Distance between the body's rectangle and the nearest obstacle or block, metres.
    fn nearest(&self) -> Option<f64> {
        let body = self.body();
        self.obstacles
            .iter()
            .map(|&o| self.clearance(o))
            .chain(self.blocks.iter().map(|b| polygon_distance(&body, b)))
            .min_by(f64::total_cmp)
    }

    /// Distance between the body's rectangle and the obstacle, metres.
    fn clearance(&self, o: Disc) -> f64 {
        let th = self.truth.theta;
        let (dx, dy) = (o.x - self.truth.x, o.y - self.truth.y);
        let (fx, ly) = (dx * -th.sin() + dy * th.cos(), dx * -th.cos() + dy * -th.sin());
        let ex = (fx.abs() - HALF_LENGTH).max(0.0);
        let ey = (ly.abs() - HALF_WIDTH).max(0.0);
        ex.hypot(ey) - o.r
    }
}

fn datum() -> Datum {
    Datum {
        origin: Geodetic {
            lat: 34.018552,
            lon: -118.289507,
            height: 60.0,
        },
        y_axis_bearing_deg: 20.0,
    }
}

fn local(label: &str, x: f64, y: f64, tolerance_m: f64) -> Waypoint {
    Waypoint {
        label: label.into(),
        geodetic: None,
        local: Some(LocalPoint { x, y }),
        tolerance_m,
    }
}

fn geodetic(label: &str, x: f64, y: f64, tolerance_m: f64) -> Waypoint {
    let g = LocalFrame::new(datum()).to_geodetic_at_datum_height(x, y);
    Waypoint {
        label: label.into(),
        geodetic: Some(LatLon { lat: g.lat, lon: g.lon }),
        local: None,
        tolerance_m,
    }
}

/// What a run saw.
struct Run {
    events: Vec<NavEvent>,
    commands: Vec<VelocityCommand>,
    /// Truth distance to the waypoint at each arrival.
    arrivals: Vec<(String, f64)>,
    min_clearance: f64,
    /// Clearance when the robot first stood still with the avoidance layer stopped.
    stop_clearance: Option<f64>,
    avoidance_states: Vec<AvoidanceState>,
    /// NAV's `settling_s` of the active waypoint after each update.
    settling: Vec<Option<f64>>,
    final_state: NavState,
}

fn run(route: Vec<Waypoint>, world: &mut World, gps_windows: &[(f64, f64)], max_t: f64) -> Run {
    run_with(&NavigationConfig::default(), route, world, gps_windows, max_t)
}

fn run_with(
    cfg: &NavigationConfig,
    route: Vec<Waypoint>,
    world: &mut World,
    gps_windows: &[(f64, f64)],
    max_t: f64,
) -> Run {
    let mut nav = Navigator::new(cfg.clone());
    let points: Vec<(String, LocalPoint)> = route
        .iter()
        .map(|w| (w.label.clone(), w.target(Some(&world.frame)).unwrap().local))
        .collect();
    nav.start(route).unwrap();
    let mut r = Run {
        events: Vec::new(),
        commands: Vec::new(),
        arrivals: Vec::new(),
        min_clearance: f64::INFINITY,
        stop_clearance: None,
        avoidance_states: Vec::new(),
        settling: Vec::new(),
        final_state: NavState::Idle,
    };
    while world.t < max_t {
        world.gps = gps_windows.iter().any(|&(a, b)| world.t >= a && world.t < b);
        let pose = world.pose(if world.gps { 0.3 } else { 0.5 });
        let sonar = world.sonar();
        let out = nav.update(&NavInput {
            t: world.t,
            pose: &pose,
            datum: Some(datum()),
            sonar: &sonar,
        });
        for e in &out.events {
            if let NavEvent::Arrived { label, .. } = e {
                let (_, p) = points.iter().find(|(l, _)| l == label).unwrap();
                let d = (world.truth.x - p.x).hypot(world.truth.y - p.y);
                r.arrivals.push((label.clone(), d));
            }
        }
        let done = out.events.iter().any(|e| matches!(e, NavEvent::RouteComplete { .. }));
        r.events.extend(out.events);
        r.commands.push(out.command);
        let status = nav.status();
        r.settling.push(status.waypoint.and_then(|w| w.settling_s));
        let state = status.avoidance;
        if r.avoidance_states.last() != Some(&state) {
            r.avoidance_states.push(state);
        }
        if let Some(clearance) = world.nearest() {
            r.min_clearance = r.min_clearance.min(clearance);
            if matches!(state, AvoidanceState::Stopped { .. }) && out.command.speed_mps == 0.0 {
                r.stop_clearance.get_or_insert(clearance);
            }
        }
        world.step(out.command);
        if done {
            break;
        }
    }
    r.final_state = nav.status().state;
    r
}

/// Every change of the command within the limits, and the command itself within them.
fn assert_limits_kept(commands: &[VelocityCommand], cfg: &NavigationConfig) {
    let eps = 1e-9;
    for (i, w) in commands.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let dv = b.speed_mps - a.speed_mps;
        assert!(
            dv <= cfg.max_accel_mps2 * DT + eps && -dv <= cfg.max_decel_mps2 * DT + eps,
            "step {i}: speed {a:?} -> {b:?}"
        );
        let dw = (b.turn_rate_rad_s - a.turn_rate_rad_s).abs();
        assert!(
            dw <= cfg.max_turn_accel_rad_s2 * DT + eps,
            "step {i}: turn {a:?} -> {b:?}"
        );
        // Backward only when the avoidance backs out of a walker's way, and no faster than it does.
        assert!(
            b.speed_mps >= -cfg.avoidance.back_off_speed_mps - eps && b.speed_mps <= cfg.max_speed_mps + eps,
            "{b:?}"
        );
        assert!(b.turn_rate_rad_s.abs() <= cfg.max_turn_rate_rad_s + eps, "{b:?}");
    }
}

#[test]
fn drives_a_route_through_gps_outages_switching_controllers_without_a_step() {
    let cfg = NavigationConfig::default();
    let mut errors = Vec::new();
    for seed in 1..=20 {
        let mut world = World::new(seed, Vec::new());
        // Out along +y, across, and back; GPS lost twice on the way (the paper's a-b and c-d).
        let route = vec![
            geodetic("B", 0.0, 40.0, 1.0),
            local("C", 15.0, 40.0, 1.0),
            Waypoint {
                local: Some(LocalPoint { x: 0.0, y: 0.0 }),
                ..geodetic("A", 0.0, 0.0, 1.0)
            },
        ];
        let r = run(route, &mut world, &[(0.0, 40.0), (70.0, 150.0), (190.0, 1e9)], 600.0);
        assert_eq!(r.final_state, NavState::Arrived, "seed {seed}: {:?}", r.events.last());
        let labels: Vec<&str> = r.arrivals.iter().map(|(l, _)| l.as_str()).collect();
        assert_eq!(labels, ["B", "C", "A"], "seed {seed}");
        for (label, d) in &r.arrivals {
            // Within the tolerance by the pose steered on; by the truth, the estimate's error on top: GPS noise, or
            // the drift of an outage of up to 40 m.
            assert!(
                *d <= 1.0 + 0.3 + 40.0 * DRIFT_PER_M * 2f64.sqrt(),
                "seed {seed}: {label} at {d} m"
            );
            errors.push(*d);
        }
        let switches: Vec<_> = r
            .events
            .iter()
            .filter_map(|e| match e {
                NavEvent::ControllerSwitch { t, to, x, y, lat, .. } => Some((*t, *to, *x, *y, lat.is_some())),
                _ => None,
            })
            .collect();
        let kinds: Vec<ControllerKind> = switches.iter().map(|s| s.1).collect();
        use ControllerKind::{DeadReckoning as Dr, Gps};
        assert_eq!(kinds, [Dr, Gps, Dr, Gps], "seed {seed}");
        for (t, _, x, y, has_lat) in &switches {
            assert!(
                [40.0, 70.0, 150.0, 190.0].iter().any(|w| (t - w).abs() < DT + 1e-9),
                "switch at {t}"
            );
            assert!(x.is_finite() && y.is_finite() && *has_lat);
        }
        assert_limits_kept(&r.commands, &cfg);
        // At least one switch happens while the robot drives at speed, where a step would show.
        let speed_at = |t: f64| r.commands[(t / DT).round() as usize].speed_mps;
        assert!(switches.iter().any(|s| speed_at(s.0) > 0.3), "seed {seed}");
    }
    errors.sort_by(f64::total_cmp);
    // docs/navigation.md quotes the spread over the 60 arrivals.
    let (min, median, max) = (errors[0], errors[errors.len() / 2], errors[errors.len() - 1]);
    assert!(min > 0.5 && median < 1.2 && max < 1.6, "{min} {median} {max}");
}

/// A waypoint reached on GPS fixes that came back from an outage less than `gps_settle_s` ago is held: the robot
/// stands on it and arrives once GPS has been good that long; with the settling off it arrives at once. A route
/// that never lost GPS arrives at once either way.
#[test]
fn a_waypoint_reached_soon_after_an_outage_waits_for_gps_to_settle() {
    let arrival = |settle_s: f64, windows: &[(f64, f64)]| {
        let cfg = NavigationConfig {
            gps_settle_s: settle_s,
            ..NavigationConfig::default()
        };
        let mut world = World::new(1, Vec::new());
        let r = run_with(&cfg, vec![geodetic("B", 0.0, 20.0, 1.0)], &mut world, windows, 300.0);
        assert_eq!(r.final_state, NavState::Arrived, "{:?}", r.events.last());
        let t = r
            .events
            .iter()
            .find_map(|e| match e {
                NavEvent::Arrived { t, .. } => Some(*t),
                _ => None,
            })
            .unwrap();
        (t, r.commands, r.settling)
    };
    let outage = [(0.0, 10.0), (30.0, 1e9)];
    let (at_once, _, settling) = arrival(0.0, &outage);
    assert!(at_once > 30.0 && at_once < 80.0, "arrived at {at_once} s");
    assert!(
        settling.iter().all(Option::is_none),
        "NAV said settling with gps_settle_s 0"
    );
    let (held, commands, settling) = arrival(60.0, &outage);
    assert!(
        (held - 90.0).abs() <= DT + 1e-9,
        "arrived at {held} s, GPS back at 30 s"
    );
    // Standing on the waypoint meanwhile.
    let reached = (at_once / DT).round() as usize + 20;
    assert!(commands[reached..(held / DT) as usize]
        .iter()
        .all(|c| c.speed_mps < 0.05));
    // NAV says so, with the time left to GPS's 60 s: what a client sees instead of a robot that stands.
    let held_steps = (held / DT) as usize - 1;
    for (step, left) in settling.iter().enumerate().take(held_steps).skip(reached) {
        let left = left.unwrap_or_else(|| panic!("no settling_s at {} s", step as f64 * DT));
        let expected = 90.0 - step as f64 * DT;
        assert!(
            (left - expected).abs() <= DT + 1e-9,
            "settling_s {left} at {} s",
            step as f64 * DT
        );
    }
    assert!(settling[..(at_once / DT) as usize - 20].iter().all(Option::is_none));
    let (never_lost, _, _) = arrival(60.0, &[(0.0, 1e9)]);
    assert!(never_lost < 80.0, "arrived at {never_lost} s without an outage");
}

#[test]
fn stops_before_a_person_in_the_path_goes_around_and_arrives() {
    let cfg = NavigationConfig::default();
    let mut stops = Vec::new();
    let mut passes = Vec::new();
    for seed in 1..=20 {
        // A person 0.3 m in radius on the line to B: standing there, slightly off the line so the bypass side
        // depends on the echoes, or stepping in from the left while the robot is about 3 m away.
        let off = 0.02 * (seed as f64 - 10.5);
        let standing = Disc {
            x: off,
            y: 12.0,
            r: 0.3,
            walk: None,
        };
        let stepping_in = Disc {
            x: off - 1.5,
            walk: Walk::timed(0.75, 20.0, 22.0),
            ..standing
        };
        for (case, person) in [("standing", standing), ("stepping in", stepping_in)] {
            let mut world = World::new(seed, vec![person]);
            let r = run(vec![local("B", 0.0, 25.0, 0.8)], &mut world, &[(0.0, 1e9)], 300.0);
            let what = format!("seed {seed}, {case}");
            assert_eq!(r.final_state, NavState::Arrived, "{what}: {:?}", r.avoidance_states);
            assert!(r.arrivals[0].1 <= 0.8 + 0.3, "{what}: {:?}", r.arrivals);
            let stop = r.stop_clearance.expect("the robot stopped for the person");
            assert!(stop >= 0.3, "{what}: stopped {stop} m from the person");
            assert!(
                r.min_clearance >= 0.3,
                "{what}: passed {} m from the person",
                r.min_clearance
            );
            stops.push(stop);
            passes.push(r.min_clearance);
            let kinds = state_kinds(&r.avoidance_states);
            let first = |k: &str| kinds.iter().position(|s| *s == k).unwrap_or(usize::MAX);
            assert!(first("stopped") < first("following"), "{what}: {kinds:?}");
            assert_eq!(kinds.last(), Some(&"clear"), "{what}");
            if case == "standing" {
                assert!(first("slowing") < first("stopped"), "{what}: {kinds:?}");
            }
            assert_limits_kept(&r.commands, &cfg);
        }
    }
    let spread = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (v[0], v[v.len() / 2], v[v.len() - 1])
    };
    // docs/navigation.md quotes these (min, median, max) over the 40 runs.
    let (stop, pass) = (spread(&mut stops), spread(&mut passes));
    println!("person in the path: stopped {stop:.2?} m, passed {pass:.2?} m from them (min, median, max)");
    assert!(stop.0 >= 0.3 && pass.0 >= 0.3, "stop {stop:?}, pass {pass:?}");
}

fn state_kinds(states: &[AvoidanceState]) -> Vec<&'static str> {
    states
        .iter()
        .map(|s| match s {
            AvoidanceState::Clear => "clear",
            AvoidanceState::Slowing { .. } => "slowing",
            AvoidanceState::Stopped { .. } => "stopped",
            AvoidanceState::Following { .. } => "following",
            AvoidanceState::Yielding { .. } => "yielding",
        })
        .collect()
}

/// Figure 5's crossing pedestrian: a walker (0.25 m in radius, 1.2 m/s) who waits 8.4 m left of the robot's line and
/// starts across it when the robot is 3.3 to 5.2 m short of their way (over the seeds), so that a robot driving on at its top speed
/// would have them cross its path 0.5 to 2.4 m ahead of its centre. (A walker who starts 2.2 to 2.8 m ahead is on a
/// collision course at a constant bearing of 72 degrees, between the P2-AT's 50 and 90 degree discs, and is not seen
/// before contact by sonar at all: docs/navigation.md.)
fn crossing_walker(seed: u64) -> Disc {
    Disc {
        x: -8.4,
        y: 12.0,
        r: 0.25,
        walk: Some(Walk {
            vx: 1.2,
            from: f64::INFINITY,
            duration: 16.4 / 1.2,
            start_within_m: Some(8.4f64.hypot(3.3 + 0.1 * (seed as f64 - 1.0))),
        }),
    }
}

#[test]
fn yields_to_a_person_crossing_the_path_and_arrives() {
    let cfg = NavigationConfig::default();
    let mut passes = Vec::new();
    for seed in 1..=20 {
        let mut world = World::new(seed, vec![crossing_walker(seed)]);
        let r = run(vec![local("B", 0.0, 25.0, 0.8)], &mut world, &[(0.0, 1e9)], 300.0);
        let what = format!("seed {seed}");
        let kinds = state_kinds(&r.avoidance_states);
        assert_eq!(r.final_state, NavState::Arrived, "{what}: {kinds:?}");
        assert!(
            r.min_clearance >= 0.3,
            "{what}: the walker passed {:.2} m from the robot; {kinds:?}",
            r.min_clearance
        );
        assert!(kinds.contains(&"yielding"), "{what}: {kinds:?}");
        assert_limits_kept(&r.commands, &cfg);
        passes.push(r.min_clearance);
    }
    passes.sort_by(f64::total_cmp);
    // docs/navigation.md quotes these over the 20 seeds.
    println!(
        "crossing walker: closest {:.2} / {:.2} / {:.2} m (min / median / max)",
        passes[0], passes[10], passes[19]
    );
}

/// The same walker against the layer without its range rates (an approach speed no walker reaches): the robot comes
/// within 0.3 m of them on some seeds, so the test above is one that can fail.
#[test]
fn without_range_rates_the_crossing_person_walks_into_the_robot() {
    let mut cfg = NavigationConfig::default();
    cfg.avoidance.approach_speed_mps = 5.0;
    let hits = (1..=20)
        .filter(|&seed| {
            let mut world = World::new(seed, vec![crossing_walker(seed)]);
            run_with(&cfg, vec![local("B", 0.0, 25.0, 0.8)], &mut world, &[(0.0, 1e9)], 300.0).min_clearance < 0.3
        })
        .count();
    assert!(hits >= 2, "{hits} of 20 seeds came within 0.3 m");
}

#[test]
fn follows_a_wall_across_the_path_around_its_end_and_arrives() {
    let cfg = NavigationConfig::default();
    let mut passes = Vec::new();
    for seed in 1..=10 {
        // A 5 m wall (a row of 0.1 m discs) across the line to B, its left end 2 m left of the line; the waypoint is
        // 6 m behind it.
        let shift = 0.05 * seed as f64;
        let wall: Vec<Disc> = (0..=50)
            .map(|i| Disc {
                x: -2.0 - shift + 0.1 * i as f64,
                y: 12.0,
                r: 0.1,
                walk: None,
            })
            .collect();
        let mut world = World::new(seed, wall);
        let r = run(vec![local("B", 0.0, 18.0, 0.8)], &mut world, &[(0.0, 1e9)], 300.0);
        let what = format!("seed {seed}");
        assert_eq!(
            r.final_state,
            NavState::Arrived,
            "{what}: {:?}",
            r.avoidance_states.last()
        );
        assert!(
            r.min_clearance >= 0.3,
            "{what}: passed {} m from the wall",
            r.min_clearance
        );
        assert!(
            r.avoidance_states
                .iter()
                .any(|s| matches!(s, AvoidanceState::Following { .. })),
            "{what}"
        );
        assert_limits_kept(&r.commands, &cfg);
        passes.push(r.min_clearance);
    }
    passes.sort_by(f64::total_cmp);
    println!(
        "wall: closest {:.2} / {:.2} / {:.2} m (min / median / max)",
        passes[0], passes[5], passes[9]
    );
}

/// Figure 5's parked car (1.8 by 4.5 m, its south-west corner at (1.0, 14.0)) across the way from A (0, 0) to a1
/// (3, 30), a block whose faces echo only near their normals. The GPS controller follows the receiver's slowly
/// wandering error, so over the seeds the robot meets the car up to 0.8 m either side of the line (a constant
/// offset of the estimate from -0.76 to +0.76 m east).
fn past_the_parked_car(cfg: &NavigationConfig, seed: u64) -> Run {
    let mut world = World::new(seed, Vec::new());
    world.blocks = vec![vec![(1.0, 14.0), (2.8, 14.0), (2.8, 18.5), (1.0, 18.5)]];
    world.gps_bias = (0.08 * (seed as f64 - 10.5), 0.0);
    run_with(cfg, vec![local("a1", 3.0, 30.0, 0.5)], &mut world, &[(0.0, 1e9)], 300.0)
}

#[test]
fn goes_around_the_parked_car_and_arrives() {
    let cfg = NavigationConfig::default();
    let mut passes = Vec::new();
    for seed in 1..=20 {
        let r = past_the_parked_car(&cfg, seed);
        let kinds = state_kinds(&r.avoidance_states);
        let what = format!("seed {seed}");
        assert_eq!(r.final_state, NavState::Arrived, "{what}: {kinds:?}");
        assert!(
            r.min_clearance >= 0.3,
            "{what}: passed {:.2} m from the car; {kinds:?}",
            r.min_clearance
        );
        assert_limits_kept(&r.commands, &cfg);
        passes.push(r.min_clearance);
    }
    passes.sort_by(f64::total_cmp);
    // docs/navigation.md quotes these over the 20 seeds.
    println!(
        "parked car: closest {:.2} / {:.2} / {:.2} m (min / median / max)",
        passes[0], passes[10], passes[19]
    );
}

#[test]
fn a_stale_or_uncertain_pose_aborts_and_the_robot_decelerates_to_a_stop() {
    let cfg = NavigationConfig::default();
    for (case, sigma_after, freeze) in [("uncertain", 3.5, false), ("stale", 0.3, true)] {
        let mut world = World::new(1, Vec::new());
        let mut nav = Navigator::new(cfg.clone());
        nav.start(vec![local("far", 0.0, 100.0, 1.0)]).unwrap();
        let mut frozen = None;
        let mut commands = Vec::new();
        let mut aborted = None;
        while world.t < 30.0 {
            // From step 100 (10 s) on.
            let late = commands.len() >= 100;
            let mut pose = world.pose(if late { sigma_after } else { 0.3 });
            if late && freeze {
                pose = frozen.get_or_insert(pose).clone();
            }
            let out = nav.update(&NavInput {
                t: world.t,
                pose: &pose,
                datum: Some(datum()),
                sonar: &[],
            });
            for e in out.events {
                if let NavEvent::Aborted { t, reason, message } = e {
                    aborted.get_or_insert((t, reason, message));
                }
            }
            commands.push(out.command);
            world.step(out.command);
        }
        let (t, reason, message) = aborted.unwrap_or_else(|| panic!("{case}: no abort"));
        match case {
            "uncertain" => {
                assert!((t - 10.0).abs() < 1e-6, "{case} at {t}");
                assert_eq!(
                    reason,
                    AbortReason::PositionUncertain {
                        sigma_m: 3.5,
                        limit_m: 3.0
                    }
                );
            }
            _ => {
                // The first update more than max_pose_age_s after the last pose.
                assert!(t > 10.5 && t < 10.6 + 1e-6, "{case} at {t}");
                assert!(matches!(reason, AbortReason::PoseStale { .. }), "{reason:?}");
            }
        }
        assert!(message.contains("limit"), "{message}");
        assert!(commands[90].speed_mps > 0.39, "{case}: moving before");
        assert_eq!(*commands.last().unwrap(), VelocityCommand::STOP, "{case}");
        assert_limits_kept(&commands, &cfg);
        assert!(matches!(nav.status().state, NavState::Aborted { .. }));
        assert_eq!(nav.status().controller, None);
    }
}

#[test]
fn stop_aborts_bad_waypoints_are_refused_and_a_missing_datum_aborts() {
    let cfg = NavigationConfig::default();
    let mut nav = Navigator::new(cfg);
    assert!(nav.start(vec![]).is_err());
    let mut bad = local("x", 1.0, 2.0, 0.0);
    assert_eq!(
        nav.start(vec![local("ok", 0.0, 1.0, 1.0), bad.clone()])
            .unwrap_err()
            .to_string(),
        "waypoint 1: tolerance_m 0 must be a positive number of metres"
    );
    bad.tolerance_m = 1.0;
    bad.local = Some(LocalPoint { x: f64::NAN, y: 0.0 });
    assert!(nav.start(vec![bad]).is_err());
    let world = World::new(1, Vec::new());
    let pose = world.pose(0.3);
    nav.start(vec![geodetic("g", 0.0, 10.0, 1.0)]).unwrap();
    let input = NavInput {
        t: 0.0,
        pose: &pose,
        datum: Some(datum()),
        sonar: &[],
    };
    assert!(nav.update(&input).events.is_empty());
    assert_eq!(nav.status().state, NavState::Driving);
    let w = nav.status().waypoint.unwrap();
    assert!(
        (w.distance_m.unwrap() - 10.0).abs() < 0.5 && (w.bearing_deg.unwrap() - 20.0).abs() < 3.0,
        "{w:?}"
    );
    nav.stop(0.1);
    let out = nav.update(&NavInput { t: 0.1, ..input });
    assert!(matches!(
        &out.events[..],
        [NavEvent::Aborted {
            reason: AbortReason::Stopped,
            ..
        }]
    ));
    // A waypoint given by latitude and longitude only, on a run without a datum: nothing to steer on, abort.
    let mut nav = Navigator::new(NavigationConfig::default());
    nav.start(vec![geodetic("g", 0.0, 10.0, 1.0)]).unwrap();
    let no_datum = Pose {
        global: None,
        ..pose.clone()
    };
    let out = nav.update(&NavInput {
        t: 0.0,
        pose: &no_datum,
        datum: None,
        sonar: &[],
    });
    assert!(
        matches!(
            &out.events[..],
            [NavEvent::Aborted {
                reason: AbortReason::NoTarget { .. },
                ..
            }]
        ),
        "{:?}",
        out.events
    );
    let json = serde_json::to_value(nav.status()).unwrap();
    assert_eq!(json["state"], "aborted");
    assert_eq!(json["reason"]["kind"], "no_target");
    assert_eq!(json["avoidance"]["state"], "clear");
}

mod any_input {
    use super::*;
    use proptest::prelude::*;

    fn value() -> impl Strategy<Value = f64> {
        prop_oneof![-200.0..200.0f64, any::<f64>()]
    }

    /// Time step; global pose x, y, theta, x variance and age; GPS or not; sonar readings (range, disc y, theta).
    type Step = (f64, (f64, f64, f64, f64, f64), bool, Vec<(f64, f64, f64)>);

    fn step() -> impl Strategy<Value = Step> {
        (
            -0.1..0.5f64,
            (value(), value(), value(), 0.0..10.0f64, 0.0..0.6f64),
            any::<bool>(),
            proptest::collection::vec((value(), -0.3..0.3f64, value()), 0..6),
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn any_pose_and_sonar_give_a_command_within_the_limits(steps in proptest::collection::vec(step(), 1..150)) {
            let cfg = NavigationConfig::default();
            let mut nav = Navigator::new(cfg.clone());
            nav.start(vec![local("B", 0.0, 20.0, 1.0), geodetic("A", 3.0, 0.0, 1.0)]).unwrap();
            let world = World::new(1, Vec::new());
            let (mut t, mut last, mut last_t) = (0.0, VelocityCommand::STOP, None::<f64>);
            for (dt, (x, y, theta, var, lag), gps, readings) in steps {
                t += dt;
                let mut pose = world.pose(0.3);
                pose.t = t - lag;
                let g = pose.global.as_mut().unwrap();
                g.pose.x = x;
                g.pose.y = y;
                g.pose.theta = theta;
                g.pose.cov[0] = var;
                pose.local = g.pose;
                pose.source = if gps { PoseSource::Gps } else { PoseSource::DeadReckoning };
                let sonar: Vec<SonarReading> = readings
                    .iter()
                    .map(|&(range_m, y_m, theta_rad)| SonarReading {
                        range_m,
                        disc: DiscPose { x_m: 0.2, y_m, theta_rad },
                    })
                    .collect();
                let c = nav.update(&NavInput { t, pose: &pose, datum: Some(datum()), sonar: &sonar }).command;
                let elapsed = last_t.map_or(0.0, |l| (t - l).max(0.0));
                last_t = Some(last_t.map_or(t, |l| l.max(t)));
                prop_assert!(c.speed_mps >= -cfg.avoidance.back_off_speed_mps && c.speed_mps <= cfg.max_speed_mps, "{c:?}");
                prop_assert!(c.turn_rate_rad_s.abs() <= cfg.max_turn_rate_rad_s, "{c:?}");
                let dv = c.speed_mps - last.speed_mps;
                prop_assert!(dv <= cfg.max_accel_mps2 * elapsed + 1e-9 && -dv <= cfg.max_decel_mps2 * elapsed + 1e-9);
                let dw = (c.turn_rate_rad_s - last.turn_rate_rad_s).abs();
                prop_assert!(dw <= cfg.max_turn_accel_rad_s2 * elapsed + 1e-9);
                last = c;
                // An abort ends a route; start again, so every step exercises driving.
                if matches!(nav.status().state, NavState::Aborted { .. }) {
                    nav.start(vec![local("B", 0.0, 20.0, 1.0)]).unwrap();
                }
            }
        }
    }
}
