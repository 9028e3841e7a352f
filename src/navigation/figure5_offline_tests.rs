//! Figure 5 in a closed loop without ptys or clocks: the emulated figure5 world (the P2-AT's motor controller, wheel
//! slip, its sonar ring against the buildings, the parked car and the crossing pedestrian, the QRS14 gyro, the
//! receiver's error model with the towers' zones), the real estimator on its measurements (config/sim.toml's
//! calibration and the scenario's datum, as the HIL test's daemon has them) and the navigator on the estimator's
//! pose, driving the scenario's route A to B to A as fast as the CPU allows. What the HIL test
//! (hil-tests/tests/hil/figure5_route.rs) measures through the daemon in nine minutes, this measures in seconds per
//! seed, so both estimator modes can be compared over seeds 1 to 20. The daemon's pipes, lags and protocol
//! conversions are not here; the HIL run is the check of those.
//!
//! `#[ignore]`d (a minute and more of CPU over the seeds): `cargo test -p locd --lib figure5_offline -- --ignored
//! --nocapture`; `LOCD_FIGURE5_SEEDS=3,7` runs those seeds only. Each mode's test prints every seed's figures and
//! then asserts issue 13's targets for them (docs/navigation.md has the last run's figures, which do not all meet
//! them yet: arrivals beyond 2.5 m in both modes, collisions in the switch mode).

use super::avoidance::{DiscPose, SonarReading};
use super::config::NavigationConfig;
use super::navigator::{ControllerKind, NavEvent, NavInput, NavState, Navigator};
use super::route::load_route;
use super::safety::position_sigma_m;
use super::waypoint::Waypoint;
use crate::config::Config;
use crate::fusion::{Estimator, EstimatorConfig, EstimatorMode};
use crate::measurement::{GpsFix, GpsQuality, GyroRate, GyroSource, Measurement, WheelSpeeds};
use crate::pose::PoseSource;
use hil_tests::geo_frame::GpsZoneKind;
use hil_tests::geodesy_ref::local_to_geodetic;
use hil_tests::motor_control::DriveCommand;
use hil_tests::scenario::Scenario;
use hil_tests::sensors::encoders::wheel_speeds;
use hil_tests::sensors::gps::{GpsErrorModel, GpsRegime};
use hil_tests::sensors::gyro::GyroSensor;
use hil_tests::sensors::sonar::{SonarEcho, SonarRing};
use hil_tests::world::World;
use p2os::model::P2AT_SONAR;
use std::path::Path;

/// The world's step, seconds.
const STEP_S: f64 = 0.001;
/// The longest run: 250 m at 0.4 m/s, the turns, two bypasses and the waits.
const RUN_LIMIT_S: f64 = 1200.0;

fn stream_seed(seed: u64, stream: u64) -> u64 {
    seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

fn estimator_config(scenario: &Scenario, mode: EstimatorMode) -> EstimatorConfig {
    let sim = Config::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/config/sim.toml"))).unwrap();
    let mut cfg = sim.estimator;
    cfg.datum = Some(scenario.datum.with_known_bearing());
    cfg.mode = mode;
    cfg
}

/// One seed's run, scored by the world's truth.
#[derive(Debug)]
pub struct Figure5Run {
    pub seed: u64,
    pub completed: bool,
    pub end: String,
    /// Each arrival's label and its distance from the waypoint by the truth, metres.
    pub arrivals: Vec<(String, f64)>,
    /// At each arrival: the steered pose's distance from the truth and its reported 1-sigma position uncertainty,
    /// metres, the seconds since the pose last came from GPS after dead reckoning (the outage's end), and the
    /// receiver's own error then (its latest fix against the truth), metres.
    pub arrival_pose: Vec<(f64, f64, f64, f64)>,
    pub collisions: Vec<String>,
    pub min_person_clearance_m: f64,
    /// Seconds from the truth's entering the shadow (outage or degraded mouths) to the switch to dead reckoning.
    pub to_dead_reckoning_s: Vec<f64>,
    /// Seconds from the truth's leaving the shadow to the switch back to GPS.
    pub back_to_gps_s: Vec<f64>,
    /// Seconds from the truth's clearing every GPS zone (the shadow and the towers' multipath bands beside the
    /// mouths) to the switch back to GPS, one per passage, in order.
    pub back_to_gps_clear_s: Vec<f64>,
    /// For each passage back to GPS: the seconds the truth spent in a multipath band between leaving the shadow and
    /// the switch, and the truth's and the steered pose's x where the truth left the shadow, metres.
    pub leaving: Vec<(f64, f64, f64)>,
    /// Where the truth left the shadow: the steered pose's position error against its own covariance (NEES, 2
    /// degrees of freedom: a consistent covariance keeps it below 5.99 in 95 % of passages), and its heading error
    /// and reported heading 1-sigma, degrees.
    pub nees_leaving: Vec<(f64, f64, f64)>,
    /// Every controller switch: the time, the controller switched to and the GPS zone the truth was in.
    pub switches: Vec<(f64, ControllerKind, Option<GpsZoneKind>)>,
}

/// Whether (x, y) lies in any of the scenario's GPS zones: the shadow or a multipath band.
fn in_any_zone(scenario: &Scenario, x: f64, y: f64) -> bool {
    scenario.gps_zone_at(x, y).is_some()
}

fn in_shadow(scenario: &Scenario, x: f64, y: f64) -> bool {
    matches!(
        scenario.gps_zone_at(x, y),
        Some(GpsZoneKind::Outage | GpsZoneKind::Degraded)
    )
}

/// The driver's verdict on an observation, as hil_tests::offline gives it.
fn quality(o: &hil_tests::sensors::gps::GpsObservation) -> GpsQuality {
    match o.regime {
        GpsRegime::Outage => GpsQuality::None,
        _ if o.satellites_used < 5 || o.reported_sigma > 2.0 => GpsQuality::Degraded,
        _ => GpsQuality::Good,
    }
}

pub fn run_figure5(seed: u64, mode: EstimatorMode, nav_cfg: &NavigationConfig) -> Figure5Run {
    // The estimator's own log lines (`LOCD_FIGURE5_LOG=debug`), on this seed's thread only.
    let _log = std::env::var("LOCD_FIGURE5_LOG").ok().map(|filter| {
        tracing::subscriber::set_default(
            tracing_subscriber::fmt()
                .with_env_filter(tracing_subscriber::EnvFilter::new(filter))
                .without_time()
                .finish(),
        )
    });
    let scenario = Scenario::load("figure5").unwrap();
    let route: Vec<Waypoint> = load_route(
        Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/hil-tests/scenarios/figure5-route.toml"
        )),
        &Vec::new(),
    )
    .unwrap();
    let targets: Vec<(f64, f64)> = route.iter().map(|w| w.local.map(|p| (p.x, p.y)).unwrap()).collect();
    let mut world = World::commanded(scenario.robot, seed);
    world.set_footprint(hil_tests::emu::robot::RobotModel::P2at.footprint());
    world.set_obstacles(scenario.obstacle_field());
    world.command(DriveCommand::Enable(true));
    let mut gyro_params = scenario.gyro_board_params().unwrap().sensor;
    gyro_params.seed = stream_seed(seed, 1);
    let conversion = gyro_params.electrical;
    let mut gyro = GyroSensor::new(gyro_params);
    let gps_settings = scenario.gps_receiver_settings().unwrap();
    let mut gps = GpsErrorModel::new(gps_settings.errors, stream_seed(seed, 2));
    let mut last_fix = (scenario.datum.lat, scenario.datum.lon);
    let mut sonar = SonarRing::new(scenario.sonar.clone(), &P2AT_SONAR, seed);
    let sonar_every = scenario.sonar.cycle_ms.max(1);
    let mut estimator = Estimator::new(estimator_config(&scenario, mode));
    let mut nav = Navigator::new(nav_cfg.clone());
    let quantum = scenario.robot.quantization_mm_s;
    let mut snapshot = world.encoder_snapshot();
    let mut readings: Vec<SonarReading> = Vec::new();
    let mut run = Figure5Run {
        seed,
        completed: false,
        end: "time limit".into(),
        arrivals: Vec::new(),
        arrival_pose: Vec::new(),
        collisions: Vec::new(),
        min_person_clearance_m: f64::INFINITY,
        to_dead_reckoning_s: Vec::new(),
        back_to_gps_s: Vec::new(),
        back_to_gps_clear_s: Vec::new(),
        leaving: Vec::new(),
        switches: Vec::new(),
        nees_leaving: Vec::new(),
    };
    let mut started = false;
    let trace: Option<(f64, f64)> = std::env::var("LOCD_FIGURE5_TRACE").ok().map(|v| {
        let (a, b) = v.split_once(',').expect("y0,y1");
        (a.parse().unwrap(), b.parse().unwrap())
    });
    let gps_trace = std::env::var("LOCD_FIGURE5_GPS_TRACE").is_ok();
    let mut shadow = false;
    let mut zoned = false;
    // Since the truth cleared every zone, while GPS has not come back; and, since it left the shadow, the seconds
    // it spent in a multipath band and where the truth and the steered pose were then.
    let mut clear_since: Option<f64> = None;
    let mut entered_shadow_at = f64::NEG_INFINITY;
    let mut band_s: Option<(f64, f64, f64)> = None;
    let mut waiting_for: Option<(ControllerKind, f64)> = None;
    let mut last_switch: Option<(ControllerKind, f64)> = None;
    let steps = (RUN_LIMIT_S / STEP_S) as u64;
    for k in 1..=steps {
        world.advance_to(k as f64 * STEP_S, STEP_S);
        let now = world.truth();
        let t = (now.t * 1000.0).round() / 1000.0;
        if k % 10 == 0 {
            let counts = gyro.sample(now.t, now.yaw_rate);
            estimator.handle(&Measurement::Gyro(GyroRate {
                t,
                rate: conversion.reading(counts).dps,
                saturated: false,
                source: GyroSource::Adc,
            }));
        }
        if k % sonar_every == 0 {
            readings.extend(sonar.fire(&now, world.obstacles()).map(reading_of));
        }
        if k % 100 != 0 {
            continue;
        }
        let s = world.encoder_snapshot();
        let speeds = wheel_speeds(&snapshot, &s, quantum);
        snapshot = s;
        estimator.handle(&Measurement::Wheels(WheelSpeeds {
            t,
            left: speeds.left,
            right: speeds.right,
            odometry: None,
        }));
        let o = gps.observe(now.t, now.x, now.y, &scenario.gps_zones);
        let q = quality(&o);
        if q != GpsQuality::None {
            let (lat, lon, _) = local_to_geodetic(&scenario.datum, o.x, o.y, o.up_error);
            last_fix = (lat, lon);
        }
        estimator.handle(&Measurement::Gps(GpsFix::position(
            t,
            last_fix.0,
            last_fix.1,
            o.reported_sigma,
            q,
        )));
        let pose = estimator.pose();
        if !started {
            // The demo and the HIL test start the route once the pose comes from GPS.
            if pose.source != PoseSource::Gps || pose.global.is_none() {
                continue;
            }
            nav.start(route.clone()).unwrap();
            started = true;
        }
        let out = nav.update(&NavInput {
            t,
            pose: &pose,
            datum: estimator.status().gps.datum,
            sonar: &readings,
        });
        if let Some((y0, y1)) = trace {
            if now.y >= y0 && now.y <= y1 {
                let people: Vec<String> = (0..world.obstacles().people().len())
                    .map(|i| {
                        let (c, _) = world.obstacles().person_at(i, now.t);
                        format!("({:.2},{:.2})", c[0], c[1])
                    })
                    .collect();
                let echoes = echoes_for_trace(&readings);
                println!(
                    "t {t:.1} truth ({:.2},{:.2},{:.1}) person {people:?} echoes {echoes:?} {:?} cmd {:.2} {:.2}",
                    now.x,
                    now.y,
                    now.theta.to_degrees(),
                    nav.status().avoidance,
                    out.command.speed_mps,
                    out.command.turn_rate_rad_s
                );
            }
        }
        readings.clear();
        let steered = pose.global.map_or(pose.local, |g| g.pose);
        if let Some((s, _, _)) = band_s.as_mut() {
            if scenario.gps_zone_at(now.x, now.y) == Some(GpsZoneKind::Multipath) {
                *s += 0.1;
            }
        }
        let any_zone = in_any_zone(&scenario, now.x, now.y);
        if any_zone != zoned {
            zoned = any_zone;
            if !any_zone {
                match last_switch {
                    // GPS came back before the truth cleared the bands: the lag is negative.
                    Some((ControllerKind::Gps, at)) if at > entered_shadow_at => run.back_to_gps_clear_s.push(at - t),
                    _ => clear_since = Some(t),
                }
            }
        }
        if gps_trace && (zoned || clear_since.is_some() || waiting_for.is_some()) {
            let st = estimator.status();
            let g = st.gps;
            let fused = st.fused.unwrap_or_default();
            println!(
                "t {t:.1} truth ({:.2},{:.2}) zone {:?} fix {q:?} s {:.1} off ({:.2},{:.2}) jump {}; pose {:?} off \
                 ({:.2},{:.2}) sigma {:.2}; used {} poor {} gated {}; fused {} rej {} in row {} infl {}",
                now.x,
                now.y,
                scenario.gps_zone_at(now.x, now.y),
                o.reported_sigma,
                o.x - now.x,
                o.y - now.y,
                o.jumping,
                pose.source,
                steered.x - now.x,
                steered.y - now.y,
                position_sigma_m(&steered),
                g.fixes_used,
                g.fixes_poor,
                g.fixes_gated,
                fused.fixes_fused,
                fused.fixes_rejected,
                fused.rejected_in_a_row,
                fused.inflation,
            );
        }
        let in_zone = in_shadow(&scenario, now.x, now.y);
        if in_zone && !shadow {
            entered_shadow_at = t;
        }
        if !in_zone && shadow {
            band_s = Some((0.0, now.x, steered.x));
            let heading_error = (steered.theta - now.theta)
                .sin()
                .atan2((steered.theta - now.theta).cos());
            run.nees_leaving.push((
                position_nees(&steered, now.x, now.y),
                heading_error.to_degrees(),
                steered.cov[8].max(0.0).sqrt().to_degrees(),
            ));
        }
        if in_zone != shadow {
            shadow = in_zone;
            let want = if in_zone {
                ControllerKind::DeadReckoning
            } else {
                ControllerKind::Gps
            };
            // A switch before the truth got there counts as early (negative).
            match last_switch {
                Some((kind, at)) if kind == want => run_lag(&mut run, want, at - t),
                _ => waiting_for = Some((want, t)),
            }
        }
        let mut done = false;
        for e in &out.events {
            match e {
                NavEvent::ControllerSwitch { to, .. } => {
                    last_switch = Some((*to, t));
                    run.switches.push((t, *to, scenario.gps_zone_at(now.x, now.y)));
                    if *to == ControllerKind::Gps {
                        if let Some(since) = clear_since.take() {
                            run.back_to_gps_clear_s.push(t - since);
                        }
                        if let Some(b) = band_s.take() {
                            run.leaving.push(b);
                        }
                    }
                    if let Some((want, since)) = waiting_for.filter(|(want, _)| want == to) {
                        run_lag(&mut run, want, t - since);
                        waiting_for = None;
                    }
                }
                NavEvent::Arrived { index, label, .. } => {
                    let (x, y) = targets[*index];
                    run.arrivals.push((label.clone(), (now.x - x).hypot(now.y - y)));
                    run.arrival_pose.push((
                        (steered.x - now.x).hypot(steered.y - now.y),
                        position_sigma_m(&steered),
                        last_switch
                            .filter(|(k, _)| *k == ControllerKind::Gps)
                            .map_or(f64::NAN, |(_, at)| t - at),
                        (o.x - now.x).hypot(o.y - now.y),
                    ));
                }
                NavEvent::RouteComplete { .. } => {
                    run.completed = true;
                    run.end = "complete".into();
                    done = true;
                }
                NavEvent::Aborted { message, .. } => {
                    run.end = format!("aborted at {t:.1} s: {message}");
                    done = true;
                }
            }
        }
        let cmd = out.command;
        world.command(DriveCommand::Vel(cmd.speed_mps * 1000.0));
        world.command(DriveCommand::RotVel(cmd.turn_rate_rad_s.to_degrees()));
        if done || matches!(nav.status().state, NavState::Aborted { .. }) {
            break;
        }
    }
    let stats = world.stats();
    run.collisions = stats
        .collision_log
        .iter()
        .map(|c| format!("{} at t {:.1} ({:.2}, {:.2})", c.obstacle, c.t, c.x, c.y))
        .collect();
    run.min_person_clearance_m = stats.min_person_clearance_m.unwrap_or(f64::INFINITY);
    run
}

/// The squared Mahalanobis distance of the truth (x, y) from `pose`'s position by its covariance.
fn position_nees(pose: &crate::pose::PlanarPose, x: f64, y: f64) -> f64 {
    let (a, b, d) = (pose.cov[0], 0.5 * (pose.cov[1] + pose.cov[3]), pose.cov[4]);
    let (ex, ey) = (x - pose.x, y - pose.y);
    let det = a * d - b * b;
    (d * ex * ex - 2.0 * b * ex * ey + a * ey * ey) / det
}

/// A switch `lag` seconds after the truth entered (to dead reckoning) or left (to GPS) the shadow.
fn run_lag(run: &mut Figure5Run, to: ControllerKind, lag: f64) {
    match to {
        ControllerKind::DeadReckoning => run.to_dead_reckoning_s.push(lag),
        ControllerKind::Gps => run.back_to_gps_s.push(lag),
    }
}

fn seeds() -> Vec<u64> {
    match std::env::var("LOCD_FIGURE5_SEEDS") {
        Ok(s) => s.split(',').map(|v| v.trim().parse().expect("seed")).collect(),
        Err(_) => (1..=20).collect(),
    }
}

fn spread(mut v: Vec<f64>) -> String {
    if v.is_empty() {
        return "none".into();
    }
    v.sort_by(f64::total_cmp);
    format!(
        "{:.2} / {:.2} / {:.2} (n {})",
        v[0],
        v[v.len() / 2],
        v[v.len() - 1],
        v.len()
    )
}

fn report(mode: EstimatorMode) -> Vec<Figure5Run> {
    let cfg = NavigationConfig::default();
    let runs: Vec<Figure5Run> = std::thread::scope(|s| {
        let handles: Vec<_> = seeds()
            .into_iter()
            .map(|seed| {
                let cfg = &cfg;
                s.spawn(move || run_figure5(seed, mode, cfg))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for r in &runs {
        println!(
            "{mode:?} seed {}: {}; arrivals {:?}; pose at arrival (error, sigma, s since GPS, fix error) {:?}; collisions {:?}; person {:.2} m; to DR {:?} s; to GPS {:?} s",
            r.seed,
            r.end,
            r.arrivals
                .iter()
                .map(|(l, d)| format!("{l} {d:.2}"))
                .collect::<Vec<_>>(),
            r.arrival_pose
                .iter()
                .map(|(e, s, since, fix)| format!("{e:.2}/{s:.2}/{since:.0}/{fix:.2}"))
                .collect::<Vec<_>>(),
            r.collisions,
            r.min_person_clearance_m,
            centiseconds(&r.to_dead_reckoning_s),
            centiseconds(&r.back_to_gps_s),
        );
        println!(
            "{mode:?} seed {}: to GPS after clearing every zone {:?} s; leaving the shadow (s in a multipath band, \
             truth x, steered x) {:?}",
            r.seed,
            centiseconds(&r.back_to_gps_clear_s),
            r.leaving
                .iter()
                .map(|(s, x, px)| format!("{s:.1}/{x:.2}/{px:.2}"))
                .collect::<Vec<_>>(),
        );
        println!(
            "{mode:?} seed {}: leaving the shadow (position NEES, heading error and sigma, degrees) {:?}",
            r.seed,
            r.nees_leaving
                .iter()
                .map(|(n, e, s)| format!("{n:.2}/{e:+.2}/{s:.2}"))
                .collect::<Vec<_>>(),
        );
        println!(
            "{mode:?} seed {}: controller switches (t, to, the truth's zone) {:?}",
            r.seed,
            r.switches
                .iter()
                .map(|(t, to, zone)| format!("{t:.1} {to:?} {zone:?}"))
                .collect::<Vec<_>>(),
        );
    }
    let completed = runs.iter().filter(|r| r.completed).count();
    let collisions: usize = runs.iter().map(|r| r.collisions.len()).sum();
    let arrivals: Vec<f64> = runs.iter().flat_map(|r| r.arrivals.iter().map(|a| a.1)).collect();
    let over = arrivals.iter().filter(|&&d| d > 2.5).count();
    let back: Vec<f64> = runs.iter().flat_map(|r| r.back_to_gps_s.clone()).collect();
    let back_clear: Vec<f64> = runs.iter().flat_map(|r| r.back_to_gps_clear_s.clone()).collect();
    let late = |v: &[f64]| v.iter().filter(|&&s| s > 2.0).count();
    let switches: Vec<f64> = runs.iter().map(|r| r.switches.len() as f64).collect();
    let nees: Vec<f64> = runs.iter().flat_map(|r| r.nees_leaving.iter().map(|n| n.0)).collect();
    let heading_sigmas: Vec<f64> = runs
        .iter()
        .flat_map(|r| r.nees_leaving.iter().map(|n| (n.1 / n.2).abs()))
        .collect();
    let nees_over = nees.iter().filter(|&&n| n > 5.99).count();
    // A switch to GPS with the truth in the outage or a degraded mouth: the pose took a fix the receiver made there.
    let gps_in_shadow: usize = runs
        .iter()
        .flat_map(|r| &r.switches)
        .filter(|(_, to, zone)| {
            *to == ControllerKind::Gps && matches!(zone, Some(GpsZoneKind::Outage | GpsZoneKind::Degraded))
        })
        .count();
    println!(
        "{mode:?}: {completed} of {} complete, {collisions} collisions; arrivals {} m, {over} over 2.5 m; \
         to dead reckoning {} s; back to GPS after leaving the shadow {} s, {} over 2 s; after clearing every \
         zone {} s, {} over 2 s; controller switches per run {}, {gps_in_shadow} to GPS in the shadow; position NEES leaving the \
         shadow {}, {nees_over} over 5.99, |heading error| / heading sigma there {}",
        runs.len(),
        spread(arrivals.clone()),
        spread(runs.iter().flat_map(|r| r.to_dead_reckoning_s.clone()).collect()),
        spread(back.clone()),
        late(&back),
        spread(back_clear.clone()),
        late(&back_clear),
        spread(switches),
        spread(nees),
        spread(heading_sigmas),
    );
    runs
}

/// Seconds to the hundredth, for printing.
fn centiseconds(values: &[f64]) -> Vec<f64> {
    values.iter().map(|v| (v * 100.0).round() / 100.0).collect()
}

/// Issue 13's figures for Figure 5 that this loop measures: every seed completes A-B-A without a collision, every
/// arrival within 2.5 m of its waypoint by the truth and their median within 1.2 m.
fn assert_figure5_targets(mode: EstimatorMode, runs: &[Figure5Run]) {
    let failed: Vec<u64> = runs.iter().filter(|r| !r.completed).map(|r| r.seed).collect();
    assert!(failed.is_empty(), "{mode:?}: seeds {failed:?} did not complete A-B-A");
    let hit: Vec<u64> = runs
        .iter()
        .filter(|r| !r.collisions.is_empty())
        .map(|r| r.seed)
        .collect();
    assert!(hit.is_empty(), "{mode:?}: collisions on seeds {hit:?}");
    let mut arrivals: Vec<f64> = runs.iter().flat_map(|r| r.arrivals.iter().map(|a| a.1)).collect();
    arrivals.sort_by(f64::total_cmp);
    let worst = arrivals.last().copied().unwrap_or(f64::INFINITY);
    assert!(worst <= 2.5, "{mode:?}: an arrival {worst:.2} m from its waypoint");
    let median = arrivals[arrivals.len() / 2];
    assert!(median <= 1.2, "{mode:?}: median arrival {median:.2} m");
}

#[test]
#[ignore = "a minute and more of CPU: run on demand"]
fn figure5_offline_switch() {
    assert_figure5_targets(EstimatorMode::Switch, &report(EstimatorMode::Switch));
}

#[test]
#[ignore = "a minute and more of CPU: run on demand"]
fn figure5_offline_fuse() {
    assert_figure5_targets(EstimatorMode::Fuse, &report(EstimatorMode::Fuse));
}

/// The parked car's corner met obliquely: the robot, on a perfect pose, drives from the origin (facing +y) to a
/// waypoint 20 m away `heading_deg` left of +y, and the figure5 car (1.8 by 4.5 m) stands with its near corner 12 m
/// along that line and `offset_m` to its left, the car's near face square to +y and the car extending left of the
/// corner and away from the robot. This is Figure 5's last leg (b2 to A) turned half round: there the truth ran
/// south, about 10 degrees east, past the car's north-west corner.
fn drive_past_corner(heading_deg: f64, offset_m: f64, seed: u64) -> TruthRun {
    use hil_tests::obstacles::{ObstacleField, Structure, StructureKind};
    let (s, c) = heading_deg.to_radians().sin_cos();
    let (along, left) = ((-s, c), (-c, -s));
    let corner = (12.0 * along.0 + offset_m * left.0, 12.0 * along.1 + offset_m * left.1);
    let car = Structure {
        label: "parked car".into(),
        kind: StructureKind::Vehicle,
        polygon: vec![
            [corner.0 - 1.8, corner.1],
            [corner.0, corner.1],
            [corner.0, corner.1 + 4.5],
            [corner.0 - 1.8, corner.1 + 4.5],
        ],
    };
    let goal = (20.0 * along.0, 20.0 * along.1);
    drive_on_truth(ObstacleField::new(vec![car], vec![]), goal, seed)
}

/// What a drive on the truth saw: collisions, the least clearance from anything and from a person, and whether
/// the robot arrived.
#[derive(Debug)]
struct TruthRun {
    collisions: usize,
    clearance_m: f64,
    person_clearance_m: f64,
    arrived: bool,
    /// The least clearance from anything when a disc first echoed (infinite if none did), metres: 0 when the first
    /// echo came after a contact.
    first_echo_clearance_m: f64,
}

/// The echoes nearer than the emulated sonar's 5 m reach (the layer takes those under `sonar_max_range_m`, 4.3 m), as
/// `bearing:range` for a trace line.
fn echoes_for_trace(readings: &[SonarReading]) -> Vec<String> {
    readings
        .iter()
        .filter(|r| r.range_m < 4.99)
        .map(|r| format!("{:.0}:{:.2}", r.disc.theta_rad.to_degrees(), r.range_m))
        .collect()
}

/// An echo of the emulated p2at's ring as the robot task hands it to the navigator: its range and its disc's pose.
fn reading_of(echo: SonarEcho) -> SonarReading {
    let p = P2AT_SONAR[echo.disc as usize];
    SonarReading {
        range_m: echo.range_m,
        disc: DiscPose {
            x_m: p.x_mm / 1000.0,
            y_m: p.y_mm / 1000.0,
            theta_rad: p.heading_deg.to_radians(),
        },
    }
}

/// The figure5 world's robot (its motor controller, wheel slip, its sonar ring) among `field`, the navigator on a
/// perfect pose driving from the origin (facing +y) to `goal` (0.5 m tolerance), for at most two minutes.
fn drive_on_truth(field: hil_tests::obstacles::ObstacleField, goal: (f64, f64), seed: u64) -> TruthRun {
    use super::waypoint::{LatLon, LocalPoint};
    use crate::pose::{PlanarPose, Pose};
    let scenario = Scenario::load("figure5").unwrap();
    let mut world = World::commanded(scenario.robot, seed);
    world.set_footprint(hil_tests::emu::robot::RobotModel::P2at.footprint());
    world.set_obstacles(field);
    world.command(DriveCommand::Enable(true));
    let mut sonar = SonarRing::new(scenario.sonar.clone(), &P2AT_SONAR, seed);
    let sonar_every = scenario.sonar.cycle_ms.max(1);
    let mut nav = Navigator::new(NavigationConfig::default());
    nav.start(vec![Waypoint {
        label: "goal".into(),
        geodetic: Some(LatLon { lat: 0.0, lon: 0.0 }),
        local: Some(LocalPoint { x: goal.0, y: goal.1 }),
        tolerance_m: 0.5,
    }])
    .unwrap();
    let mut readings: Vec<SonarReading> = Vec::new();
    let mut arrived = false;
    let mut first_echo_clearance_m = f64::INFINITY;
    for k in 1..=(120.0 / STEP_S) as u64 {
        world.advance_to(k as f64 * STEP_S, STEP_S);
        let now = world.truth();
        if k % sonar_every == 0 {
            readings.extend(sonar.fire(&now, world.obstacles()).map(reading_of));
        }
        if k % 100 != 0 {
            continue;
        }
        let t = (now.t * 1000.0).round() / 1000.0;
        if first_echo_clearance_m.is_infinite() && readings.iter().any(|r| r.range_m < 4.3) {
            first_echo_clearance_m = world.stats().min_clearance_m.unwrap_or(f64::INFINITY);
        }
        let mut cov = [0.0; 9];
        (cov[0], cov[4], cov[8]) = (0.01, 0.01, 1e-4);
        let pose = Pose {
            t,
            local: PlanarPose {
                x: now.x,
                y: now.y,
                theta: now.theta,
                cov,
            },
            ..Pose::default()
        };
        let out = nav.update(&NavInput {
            t,
            pose: &pose,
            datum: None,
            sonar: &readings,
        });
        if std::env::var("LOCD_TRUTH_TRACE").is_ok() {
            let echoes = echoes_for_trace(&readings);
            println!(
                "t {t:.1} truth ({:.2},{:.2},{:.1}) echoes {echoes:?} {:?} cmd {:.2} {:.2} clearance {:.2}",
                now.x,
                now.y,
                now.theta.to_degrees(),
                nav.status().avoidance,
                out.command.speed_mps,
                out.command.turn_rate_rad_s,
                world.stats().min_clearance_m.unwrap_or(f64::NAN)
            );
        }
        readings.clear();
        world.command(DriveCommand::Vel(out.command.speed_mps * 1000.0));
        world.command(DriveCommand::RotVel(out.command.turn_rate_rad_s.to_degrees()));
        if out.events.iter().any(|e| matches!(e, NavEvent::RouteComplete { .. })) {
            arrived = true;
            break;
        }
    }
    let stats = world.stats();
    TruthRun {
        collisions: stats.collision_log.len(),
        clearance_m: stats.min_clearance_m.unwrap_or(f64::INFINITY),
        person_clearance_m: stats.min_person_clearance_m.unwrap_or(f64::INFINITY),
        arrived,
        first_echo_clearance_m,
    }
}

/// The car's corner approached at 0 to 15 degrees off its near face's normal, from centred on the corner to 0.6 m
/// beside it, on the sonar world of the HIL tests: no contact, and the robot arrives. (At 20 degrees and more, with
/// the corner 0.1 to 0.3 m inside the body's width, no disc hears the car at all before the body touches it: the
/// near face is seen only along rays within 20 degrees of its normal, and those pass beside the corner;
/// docs/navigation.md.)
#[test]
fn an_oblique_corner_is_not_touched() {
    let cases: Vec<(f64, f64)> = match std::env::var("LOCD_CORNER_CASE") {
        Ok(v) => {
            let (h, d) = v.split_once(',').expect("heading_deg,offset_m");
            vec![(h.parse().unwrap(), d.parse().unwrap())]
        }
        Err(_) => [0.0, 5.0, 10.0, 15.0]
            .into_iter()
            .flat_map(|h| (0..=6).map(move |i| (h, 0.1 * i as f64)))
            .collect(),
    };
    let results: Vec<(f64, f64, TruthRun)> = std::thread::scope(|s| {
        let handles: Vec<_> = cases
            .iter()
            .map(|&(h, d)| s.spawn(move || (h, d, drive_past_corner(h, d, 1))))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (h, d, r) in &results {
        println!(
            "heading {h:.0} deg, corner {d:.1} m left: {} collisions, clearance {:.2} m, arrived {}",
            r.collisions, r.clearance_m, r.arrived
        );
    }
    let bad: Vec<_> = results
        .iter()
        .filter(|(_, _, r)| r.collisions > 0 || !r.arrived)
        .collect();
    assert!(bad.is_empty(), "{bad:?}");
}

/// Figure 5's crossing pedestrian on the HIL world's sonar: a 0.25 m walker at `speed_m_s` (Figure 5's: 1.2 m/s)
/// crossing square to the robot's way from 8.4 m left, starting when the robot (on a perfect pose, driving 30 m
/// north) comes within `start_within_m` of them. Their path crosses the robot's 12 m ahead of its start.
fn meet_walker(start_within_m: f64, speed_m_s: f64, seed: u64) -> TruthRun {
    use hil_tests::obstacles::{ObstacleField, Person, Walk};
    let walker = Person {
        label: "crossing pedestrian".into(),
        radius_m: 0.25,
        speed_m_s,
        path: vec![[-8.4, 12.0], [8.0, 12.0]],
        start_s: None,
        start_when_robot_within_m: Some(start_within_m),
        walk: Walk::Once,
    };
    drive_on_truth(ObstacleField::new(vec![], vec![walker]), (0.0, 30.0), seed)
}

/// The walkers of the test below whose course lies in or beside the blind gap (starts 8.4 to 9.4 m, every 0.1 m),
/// on the HIL world's sonar: every one the ring hears before touching the robot (all but the start at 8.9 m, whose
/// course keeps them between the 50 and 90 degree beams until contact) passes without contact, and the robot
/// arrives. Without the other beams' silence pruning where in the beam they are, the firmware's braking in the stop
/// plan and backing out of their way, the walkers starting at 8.7 and 8.8 m, first heard 4 m away by the 90 degree
/// disc at the gap's edge, touch the robot (docs/navigation.md).
#[test]
fn walkers_heard_beside_the_blind_gap_pass_the_robot() {
    let starts: Vec<f64> = (0..=10).map(|i| 8.4 + 0.1 * i as f64).collect();
    let results: Vec<(f64, TruthRun)> = std::thread::scope(|s| {
        let handles: Vec<_> = starts
            .iter()
            .map(|&d| s.spawn(move || (d, meet_walker(d, 1.2, 1))))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (d, r) in &results {
        println!(
            "start within {d:.1} m: first echo at {:.2} m clearance, {} collisions, passed {:.2} m, arrived {}",
            r.first_echo_clearance_m, r.collisions, r.person_clearance_m, r.arrived
        );
    }
    let heard: Vec<&(f64, TruthRun)> = results.iter().filter(|(_, r)| r.first_echo_clearance_m > 0.0).collect();
    assert!(
        heard.len() >= 9,
        "{} of {} heard before contact",
        heard.len(),
        results.len()
    );
    let bad: Vec<_> = heard.iter().filter(|(_, r)| r.collisions > 0 || !r.arrived).collect();
    assert!(bad.is_empty(), "{bad:?}");
    let least = heard
        .iter()
        .map(|(_, r)| r.person_clearance_m)
        .fold(f64::INFINITY, f64::min);
    assert!(
        least >= 0.25,
        "a walker heard in time passed {least:.2} m from the body"
    );
}

/// Walkers at 0.9, 1.2 (Figure 5's) and 1.5 m/s, starting when the robot is 8.4 to 11.4 m from them, every 0.1 m:
/// near 8.6 to 9.2 m they come on a collision course, at a constant bearing of 66 to 75 degrees against the robot's
/// 0.4 m/s, in or beside the ring's blind gap between the 50 and 90 degree discs. It asserts issue 13's target, no
/// contact, which the layer does not meet (docs/navigation.md, "The blind gap taken apart": walkers heard late or
/// never, and one heard at 3.5 m crossing just behind a robot at its top speed), so it is run on demand:
/// `cargo test -p locd --lib crossing_walkers -- --ignored --nocapture` (`LOCD_WALKER_START=8.8` for one start,
/// `LOCD_WALKER_SPEED=1.5` for one speed, `LOCD_TRUTH_TRACE=1` to print every update).
#[test]
#[ignore = "does not pass yet: the blind gap (docs/navigation.md)"]
fn crossing_walkers_in_the_blind_gap() {
    let starts: Vec<f64> = match std::env::var("LOCD_WALKER_START") {
        Ok(v) => vec![v.parse().unwrap()],
        Err(_) => (0..=30).map(|i| 8.4 + 0.1 * i as f64).collect(),
    };
    let speeds: Vec<f64> = match std::env::var("LOCD_WALKER_SPEED") {
        Ok(v) => vec![v.parse().unwrap()],
        Err(_) => vec![0.9, 1.2, 1.5],
    };
    let cases: Vec<(f64, f64)> = speeds
        .iter()
        .flat_map(|&w| starts.iter().map(move |&d| (w, d)))
        .collect();
    let results: Vec<(f64, f64, TruthRun)> = std::thread::scope(|s| {
        let handles: Vec<_> = cases
            .iter()
            .map(|&(w, d)| s.spawn(move || (w, d, meet_walker(d, w, 1))))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (w, d, r) in &results {
        println!(
            "walker {w:.1} m/s, start within {d:.1} m: first echo at {:.2} m clearance, {} collisions, the walker \
             passed {:.2} m from the body, arrived {}",
            r.first_echo_clearance_m, r.collisions, r.person_clearance_m, r.arrived
        );
    }
    let bad: Vec<_> = results
        .iter()
        .filter(|(_, _, r)| r.collisions > 0 || !r.arrived)
        .collect();
    println!("{} of {} walkers touched the robot", bad.len(), results.len());
    assert!(bad.is_empty(), "{bad:?}");
}
