//! `locd demo` on a scenario whose robot moves only on command (figure5): the daemon, configured to navigate and to
//! take motion requests from this user, drives the scenario's route while the view prints the pose against the
//! truth, the navigator's state and its events (controller switches with where they happened, arrivals scored by the
//! truth, aborts); at the end the route figure shows truth, estimate, waypoints, switch points, structures, the
//! pedestrian's path and the GPS shadow.

use super::demo::{demo_config, render, watch_table};
use super::output;
use crate::config::Config;
use crate::daemon::{self, RunOptions};
use crate::fusion::EstimatorMode;
use crate::navigation::{parse_route_entries, NavigationConfig, RouteEntry};
use crate::server::control::ControlConfig;
use anyhow::Context;
use hil_tests::emu::robot::RobotModel;
use hil_tests::geo_frame::GpsZoneKind;
use hil_tests::obstacles::StructureKind;
use hil_tests::rig::{Rig, RigOptions};
use hil_tests::scenario::Scenario;
use hil_tests::world::SharedWorld;
use locd_types::json_lines::read_truth;
use serde_json::{json, Value};
use std::io::Write;
use std::path::{Path, PathBuf};
use tokio::io::AsyncWriteExt;
use tokio_util::sync::CancellationToken;

/// What the view saw of the route.
#[derive(Debug, Default)]
pub struct Drive {
    /// The global pose steered on, (x, y).
    pub estimate: Vec<(f64, f64)>,
    /// Where each switch was reported, and whether it was to dead reckoning.
    pub switches: Vec<(f64, f64, bool)>,
    /// (label, distance by the truth, distance by the daemon)
    pub arrivals: Vec<(String, f64, f64)>,
    /// The route's last event.
    pub end: String,
    pub completed: bool,
}

/// The navigation demo: `route` (a route file's text, from `origin`) driven on `scenario`.
pub async fn run(
    scenario: &Scenario,
    route: &str,
    origin: &Path,
    seed: Option<u64>,
    dir: &Path,
    #[cfg(feature = "plots")] figures: &crate::plot::figures::FigureArgs,
) -> anyhow::Result<()> {
    let entries = parse_route_entries(route, origin)?;
    writeln!(
        output::stdout(),
        "the daemon drives the route {} ({} waypoints) when GPS is good; about {:.0} minutes; Ctrl-C ends it early",
        origin.display(),
        entries.len(),
        route_minutes(&entries)
    )?;
    let truth_path = dir.join("truth.jsonl");
    let rig = Rig::start(
        dir,
        Some(scenario),
        RigOptions {
            truth: Some(truth_path.clone()),
            robot_model: RobotModel::P2at,
            seed,
            ..RigOptions::default()
        },
    )?;
    let links = rig.devices.iter().map(|d| (d.name, d.link.as_path()));
    let config = navigation_config(demo_config(scenario, links, dir));
    let stop = CancellationToken::new();
    let daemon = tokio::spawn(daemon::run_until(config.clone(), RunOptions::default(), stop.clone()));
    let driven = drive(&config.server.socket, &rig.world, scenario, &entries, &daemon).await;
    let stats = rig.world.stats();
    stop.cancel();
    let daemon_result = daemon.await.context("the daemon task")?;
    rig.stop().await?;
    daemon_result?;
    let driven = driven?;

    let truth = read_truth(&std::fs::read_to_string(&truth_path)?)?;
    let by_truth: Vec<f64> = driven.arrivals.iter().map(|a| a.1).collect();
    writeln!(
        output::stdout(),
        "\nroute {}: {}",
        if driven.completed { "complete" } else { "NOT complete" },
        driven.end
    )?;
    if let Some((lo, median, hi)) = min_median_max(&by_truth) {
        writeln!(
            output::stdout(),
            "arrivals by the truth: {lo:.2} / {median:.2} / {hi:.2} m (min / median / max of {})",
            by_truth.len()
        )?;
    }
    writeln!(
        output::stdout(),
        "collisions {}, closest to a person {:.2?} m, to anything {:.2?} m",
        stats.collisions,
        stats.min_person_clearance_m,
        stats.min_clearance_m
    )?;
    #[cfg(feature = "plots")]
    {
        let figure = route_figure(scenario, &entries, &truth, &driven, &stats);
        let mut paths = figures.plot.clone();
        let prefix = figures
            .figures
            .clone()
            .unwrap_or_else(|| PathBuf::from(format!("locd-demo-{}", scenario.name)));
        let stem = prefix
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        for ext in ["svg", "png"] {
            paths.push(prefix.with_file_name(format!("{stem}-route.{ext}")));
        }
        let figure = crate::plot::route::RouteFigure {
            title: figures.title.clone().unwrap_or(figure.title.clone()),
            ..figure
        };
        for p in paths {
            crate::plot::save(&figure, &p)?;
            writeln!(output::stdout(), "figure: {}", p.display())?;
        }
    }
    #[cfg(not(feature = "plots"))]
    let _ = truth;
    if !driven.completed {
        anyhow::bail!("the route did not complete: {}", driven.end);
    }
    Ok(())
}

/// Minutes the route takes at the default top speed, with a fifth more for turns and stops.
fn route_minutes(entries: &[RouteEntry]) -> f64 {
    let points: Vec<(f64, f64)> = entries
        .iter()
        .filter_map(|e| match e {
            RouteEntry::Waypoint(w) => w.local.map(|l| (l.x, l.y)),
            RouteEntry::Mark { .. } => None,
        })
        .collect();
    let length: f64 = points
        .windows(2)
        .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
        .sum();
    1.2 * length / NavigationConfig::default().max_speed_mps / 60.0
}

/// The demo's config with `[navigation]` at its defaults and motion requests allowed to this user.
fn navigation_config(mut config: Config) -> Config {
    config.navigation = Some(NavigationConfig::default());
    // GPS fused rather than switched: docs/navigation.md, "Figure 5 through the daemon".
    config.estimator.mode = EstimatorMode::Fuse;
    config.control = ControlConfig {
        allowed_uids: vec![rustix::process::getuid().as_raw()],
        allowed_groups: Vec::new(),
    };
    config
}

fn route_request(entries: &[RouteEntry]) -> String {
    let waypoints: Vec<Value> = entries.iter().map(super::nav::entry_json).collect();
    format!("?ROUTE={}\n", json!({ "waypoints": waypoints }))
}

/// Where the truth is, in GPS terms.
fn zone_name(scenario: &Scenario, x: f64, y: f64) -> &'static str {
    match scenario.gps_zone_at(x, y) {
        Some(GpsZoneKind::Outage) => "in the outage",
        Some(GpsZoneKind::Degraded) => "in a degraded mouth",
        Some(GpsZoneKind::Multipath) => "in multipath",
        None => "in open sky",
    }
}

/// Waits for GPS, starts the route on the same connection (the route lasts while it stays open), then prints the
/// pose once a second and every navigation event until the route ends or Ctrl-C.
async fn drive(
    socket: &Path,
    world: &SharedWorld,
    scenario: &Scenario,
    entries: &[RouteEntry],
    daemon: &tokio::task::JoinHandle<Result<(), daemon::RunError>>,
) -> anyhow::Result<Drive> {
    let (mut lines, mut write) = watch_table(
        socket,
        daemon,
        r#"{"enable":true,"pose":true,"nav":true,"rate":5}"#,
        "navigation",
    )
    .await?;
    let mut d = Drive::default();
    let mut started = false;
    let mut last_print = f64::NEG_INFINITY;
    let mut nav = String::from("waiting for GPS");
    loop {
        let line = tokio::select! {
            _ = tokio::signal::ctrl_c() => {
                d.end = "interrupted".into();
                return Ok(d);
            }
            line = lines.next_line() => line?,
        };
        let Some(line) = line else {
            anyhow::bail!("the daemon closed the connection")
        };
        let v: Value = serde_json::from_str(&line)?;
        match v["class"].as_str() {
            Some("POSE") => {
                if let Some(g) = v.get("global") {
                    if let (Some(x), Some(y)) = (g["x"].as_f64(), g["y"].as_f64()) {
                        if started {
                            d.estimate.push((x, y));
                        }
                    }
                }
                if !started && v["source"] == "gps" {
                    write.write_all(route_request(entries).as_bytes()).await?;
                    started = true;
                }
                let t = v["t"].as_f64().unwrap_or(f64::NAN);
                // A pose without a time is printed too.
                if t.is_nan() || t - last_print >= 1.0 {
                    if t.is_finite() {
                        last_print = t;
                    }
                    writeln!(output::stdout(), "{}  {nav}", render(&v, &world.truth()))?;
                }
            }
            Some("NAV") => match v["event"].as_str() {
                None => nav = super::nav::format_nav(&v),
                Some(event) => {
                    let truth = world.truth();
                    let text = match event {
                        "controller_switch" => {
                            let (x, y) = (v["x"].as_f64().unwrap_or(f64::NAN), v["y"].as_f64().unwrap_or(f64::NAN));
                            d.switches.push((x, y, v["to"] == "dead_reckoning"));
                            format!(
                                "controller {} -> {} at ({x:.2}, {y:.2}); truth ({:.2}, {:.2}), {}",
                                v["from"].as_str().unwrap_or("?"),
                                v["to"].as_str().unwrap_or("?"),
                                truth.x,
                                truth.y,
                                zone_name(scenario, truth.x, truth.y)
                            )
                        }
                        "arrived" => {
                            let label = v["label"].as_str().unwrap_or("?").to_string();
                            let index = v["index"].as_u64().unwrap_or(0) as usize;
                            let target = match entries.get(index) {
                                Some(RouteEntry::Waypoint(w)) => w.local.map(|l| (l.x, l.y)),
                                _ => None,
                            };
                            let by_truth = target.map_or(f64::NAN, |(x, y)| (truth.x - x).hypot(truth.y - y));
                            let reported = v["distance_m"].as_f64().unwrap_or(f64::NAN);
                            d.arrivals.push((label.clone(), by_truth, reported));
                            format!(
                                "arrived at {label} ({index}) on {}: {reported:.2} m by the daemon's pose, \
                                 {by_truth:.2} m by the truth",
                                v["controller"].as_str().unwrap_or("?")
                            )
                        }
                        "route_complete" => {
                            d.completed = true;
                            d.end = "route complete".into();
                            "route complete".into()
                        }
                        "aborted" => {
                            d.end = format!("aborted: {}", v["message"].as_str().unwrap_or("?"));
                            d.end.clone()
                        }
                        other => other.to_string(),
                    };
                    writeln!(output::stdout(), "  >> {text}")?;
                    if matches!(event, "route_complete" | "aborted") {
                        return Ok(d);
                    }
                }
            },
            Some("ERROR") => anyhow::bail!("the daemon refused: {}", v["message"].as_str().unwrap_or("?")),
            _ => {}
        }
    }
}

fn min_median_max(values: &[f64]) -> Option<(f64, f64, f64)> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    Some((v[0], median, v[n - 1]))
}

/// The route figure of a drive on `scenario`.
#[cfg(feature = "plots")]
pub fn route_figure(
    scenario: &Scenario,
    entries: &[RouteEntry],
    truth: &[locd_types::Truth],
    driven: &Drive,
    stats: &hil_tests::world::WorldStats,
) -> crate::plot::route::RouteFigure {
    use crate::plot::route::{Area, AreaKind, RouteFigure, SwitchPoint};
    let polygon = |p: &[[f64; 2]]| p.iter().map(|v| (v[0], v[1])).collect::<Vec<_>>();
    let mut areas: Vec<Area> = scenario
        .gps_zones
        .iter()
        .map(|z| Area {
            kind: match z.kind {
                GpsZoneKind::Outage => AreaKind::GpsOutage,
                GpsZoneKind::Degraded => AreaKind::GpsDegraded,
                GpsZoneKind::Multipath => AreaKind::GpsMultipath,
            },
            label: None,
            polygon: polygon(&z.polygon),
        })
        .collect();
    areas.extend(scenario.obstacles.iter().map(|o| Area {
        kind: match o.kind {
            StructureKind::Vehicle => AreaKind::Vehicle,
            StructureKind::Building | StructureKind::Wall => AreaKind::Structure,
        },
        label: Some(o.label.clone()),
        polygon: polygon(&o.polygon),
    }));
    let mut waypoints: Vec<(String, f64, f64)> = Vec::new();
    for e in entries {
        if let RouteEntry::Waypoint(w) = e {
            if let Some(l) = w.local {
                if !waypoints.iter().any(|p| p.0 == w.label) {
                    waypoints.push((w.label.clone(), l.x, l.y));
                }
            }
        }
    }
    let by_truth: Vec<f64> = driven.arrivals.iter().map(|a| a.1).collect();
    let mut notes = Vec::new();
    if let Some((lo, median, hi)) = min_median_max(&by_truth) {
        notes.push(format!("arrivals by the truth: {lo:.2} / {median:.2} / {hi:.2} m"));
        notes.push(format!("(min / median / max of {})", by_truth.len()));
    }
    notes.push(format!(
        "{}; {} collision{}",
        if driven.completed {
            "route complete"
        } else {
            driven.end.as_str()
        },
        stats.collisions,
        if stats.collisions == 1 { "" } else { "s" }
    ));
    if let Some(c) = stats.min_person_clearance_m {
        notes.push(format!("closest to the pedestrian: {c:.2} m"));
    }
    RouteFigure {
        title: format!(
            "{}: the daemon drives the route, truth against the estimate",
            scenario.name
        ),
        truth: crate::plot::style::thinned(truth, 4000).map(|t| (t.x, t.y)).collect(),
        estimate: driven.estimate.clone(),
        waypoints,
        switches: driven
            .switches
            .iter()
            .map(|&(x, y, to_dead_reckoning)| SwitchPoint {
                x,
                y,
                to_dead_reckoning,
            })
            .collect(),
        areas,
        walks: scenario.people.iter().map(|p| polygon(&p.path)).collect(),
        collisions: stats.collision_log.iter().map(|c| (c.x, c.y)).collect(),
        notes,
    }
}
