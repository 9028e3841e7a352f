//! `locd demo [--scenario NAME]`: the whole system on one machine with nothing else installed. The emulated world
//! drives the Pioneer AT, the gyro board and the NovAtel receiver on pseudo-terminals in this process; the daemon runs
//! on them exactly as `locd run` would (same tasks, same socket protocol); a client on the socket shows the estimated
//! pose against ground truth, the GPS state and the devices' health; when the scenario ends, the paper's Table 1 is
//! computed on the very measurements the daemon handled, and the figures (map, signals, error) are written.

use super::output;
use crate::config::emulated::EmulatedConfig;
use crate::config::Config;
use crate::daemon::{self, RunOptions};
use crate::measurement::Measurement;
use crate::offline::eval::evaluate;
use anyhow::Context;
use hil_tests::rig::{Rig, RigOptions};
use hil_tests::scenario::Scenario;
use hil_tests::world::SharedWorld;
use locd_types::json_lines::read_truth;
use locd_types::{GpsQuality, Truth};
use serde_json::Value;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader, Lines};
use tokio::net::unix::{OwnedReadHalf, OwnedWriteHalf};
use tokio_util::sync::CancellationToken;

#[derive(Clone, Debug, clap::Args)]
pub struct DemoArgs {
    /// A built-in scenario (`locd-emu list`: square, triangle, loop, out-and-back, corridors, outdoor, figure5) or a
    /// file. A scenario without a scripted trajectory (figure5) is driven by the daemon along the route file beside it
    /// (`NAME-route.toml`).
    #[arg(long, default_value = "square")]
    pub scenario: String,
    #[cfg(feature = "plots")]
    #[command(flatten)]
    pub figures: crate::plot::figures::FigureArgs,
    /// Keep the run's files (device links, socket, truth, landmarks) in this directory instead of a temporary one.
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// The world's seed (default: the scenario's).
    #[arg(long)]
    pub seed: Option<u64>,
}

pub fn demo(args: DemoArgs) -> anyhow::Result<()> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?
        .block_on(run(args))
}

/// The daemon's config for the emulated devices in `dir`, calibrated as the scenario's robot really is (the state
/// after `locd calibrate`), with the scenario's datum so the global pose is in the truth's frame.
pub(super) fn demo_config<'a>(
    scenario: &Scenario,
    links: impl IntoIterator<Item = (&'a str, &'a Path)>,
    dir: &Path,
) -> Config {
    let robot = &scenario.robot;
    EmulatedConfig::new(Config::default(), dir)
        .links(links)
        .calibrated(robot.alpha_left, robot.alpha_right, robot.beta, robot.axle_m)
        .world_datum(scenario.datum)
        .build()
}

async fn run(args: DemoArgs) -> anyhow::Result<()> {
    let scenario = Scenario::load(&args.scenario).map_err(|e| anyhow::anyhow!("{e}"))?;
    let route = hil_tests::scenario::route_beside(&args.scenario);
    if scenario.trajectory.is_none() && route.is_none() {
        anyhow::bail!(
            "scenario {} has no scripted trajectory to drive and no route file beside it",
            scenario.name
        );
    }
    let dir = match &args.dir {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("locd-demo-{}", std::process::id())),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    writeln!(
        output::stdout(),
        "locd demo: scenario {}: {}",
        scenario.name,
        scenario.description
    )?;
    if let (None, Some((text, origin))) = (&scenario.trajectory, &route) {
        let driven = super::demo_route::run(
            &scenario,
            text,
            origin,
            args.seed,
            &dir,
            #[cfg(feature = "plots")]
            &args.figures,
        )
        .await;
        if args.dir.is_none() {
            let _ = std::fs::remove_dir_all(&dir);
        }
        return driven;
    }
    if let Some(d) = scenario.duration() {
        writeln!(output::stdout(), "about {d:.0} s of real time; Ctrl-C ends it early")?;
    }

    let truth_path = dir.join("truth.jsonl");
    let rig = Rig::start(
        &dir,
        Some(&scenario),
        RigOptions {
            truth: Some(truth_path.clone()),
            seed: args.seed,
            ..RigOptions::default()
        },
    )?;

    let links = rig.devices.iter().map(|d| (d.name, d.link.as_path()));
    let config = demo_config(&scenario, links, &dir);
    let (log_tx, mut log_rx) = tokio::sync::mpsc::unbounded_channel();
    let stop = CancellationToken::new();
    let options = RunOptions {
        measurement_log: Some(log_tx),
        ..RunOptions::default()
    };
    let daemon = tokio::spawn(daemon::run_until(config.clone(), options, stop.clone()));

    let viewed = view(&config.server.socket, &rig.world, &daemon).await;
    stop.cancel();
    let daemon_result = daemon.await.context("the daemon task")?;
    rig.stop().await?;
    daemon_result?;
    viewed?;

    let mut measurements = vec![];
    while let Ok(m) = log_rx.try_recv() {
        measurements.push(m);
    }
    let truth_text = std::fs::read_to_string(&truth_path)?;
    let truth: Vec<Truth> = read_truth(&truth_text)?;
    writeln!(
        output::stdout(),
        "\n{} measurements handled by the daemon; the paper's three techniques scored on them",
        measurements.len()
    )?;
    // Table 1 is about dead reckoning: score it without the GPS fixes (the datum still puts every pose in the
    // truth's frame). When the receiver had a solution at some point (the outdoor run), the run with GPS is scored too.
    let dead_reckoning: Vec<Measurement> = measurements
        .iter()
        .filter(|m| !matches!(m, Measurement::Gps(_)))
        .cloned()
        .collect();
    let table1 = evaluate(&config.estimator, &dead_reckoning, truth.clone(), 1.0)?;
    writeln!(output::stdout(), "\nTable 1, dead reckoning (GPS fixes left out):")?;
    print_table1(&table1.table())?;
    writeln!(
        output::stdout(),
        "paper's Table 1 (Pioneer AT, indoor runs): simple odometry ~20 %, calibrated ~15 %, Kalman filter 2.6 %"
    )?;
    let fixes = gps_fixes(&measurements);
    let plotted = if fixes == 0 {
        // Scored with GPS, the run would be the table above again.
        writeln!(output::stdout(), "\nno GPS fix in this run")?;
        table1
    } else {
        let with_gps = evaluate(&config.estimator, &measurements, truth, 1.0)?;
        writeln!(
            output::stdout(),
            "\nwith GPS ({fixes} fixes; switched in while good, dead reckoning through the outages):"
        )?;
        print_table1(&with_gps.table())?;
        with_gps
    };
    #[cfg(feature = "plots")]
    {
        let mut figures = args.figures.clone();
        if !figures.any() {
            figures.figures = Some(PathBuf::from("locd-demo"));
        }
        let used = if scenario.gps_zones.is_empty() {
            &dead_reckoning
        } else {
            &measurements
        };
        let extras = crate::plot::figures::Extras {
            waypoints: waypoints(&scenario, &plotted.truth),
        };
        for path in crate::plot::figures::write(&figures, &scenario.name, &plotted, &config.estimator, used, &extras)? {
            writeln!(output::stdout(), "figure: {}", path.display())?;
        }
    }
    if args.dir.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok(())
}

/// The fixes with a position (good or degraded) among `measurements`.
fn gps_fixes(measurements: &[Measurement]) -> usize {
    measurements
        .iter()
        .filter(|m| matches!(m, Measurement::Gps(fix) if fix.quality != GpsQuality::None))
        .count()
}

/// Where the scripted trajectory's straights and arcs end, on the truth: the corners the robot was sent to.
#[cfg(feature = "plots")]
fn waypoints(scenario: &Scenario, truth: &[Truth]) -> Vec<(f64, f64)> {
    use hil_tests::trajectory::Segment;
    let Some(trajectory) = &scenario.trajectory else {
        return Vec::new();
    };
    let mut t = 0.0;
    let mut points = Vec::new();
    for segment in &trajectory.segments {
        t += segment.duration(&trajectory.limits);
        if matches!(segment, Segment::Straight { .. } | Segment::Arc { .. }) {
            points.push(crate::offline::eval::truth_at(truth, t));
        }
    }
    points
}

/// Table 1 without the error-over-time rows (those are in the plot).
fn print_table1(table: &str) -> std::io::Result<()> {
    for line in table.lines().take_while(|l| !l.is_empty()) {
        writeln!(output::stdout(), "  {line}")?;
    }
    Ok(())
}

/// The daemon's socket, once the daemon started beside the demo serves it (it binds it after opening its devices).
pub(super) async fn connect_when_served(
    socket: &Path,
    daemon: &tokio::task::JoinHandle<Result<(), daemon::RunError>>,
) -> anyhow::Result<tokio::net::UnixStream> {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        match tokio::net::UnixStream::connect(socket).await {
            Ok(s) => return Ok(s),
            Err(_) if daemon.is_finished() => anyhow::bail!("the daemon stopped before serving"),
            Err(e) if tokio::time::Instant::now() > deadline => {
                return Err(e).with_context(|| format!("connecting to {}", socket.display()))
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(20)).await,
        }
    }
}

/// Watches the daemon's poses until the scenario ends (or Ctrl-C), printing one line a second.
async fn view(
    socket: &Path,
    world: &SharedWorld,
    daemon: &tokio::task::JoinHandle<Result<(), daemon::RunError>>,
) -> anyhow::Result<()> {
    let (mut lines, _write) = watch_table(socket, daemon, r#"{"enable":true,"pose":true,"rate":1}"#, "devices").await?;
    let mut finished = tokio::time::interval(Duration::from_millis(200));
    loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => return Ok(()),
            _ = finished.tick() => {
                if world.lock().finished() {
                    return Ok(());
                }
            }
            line = lines.next_line() => {
                let Some(line) = line? else { anyhow::bail!("the daemon closed the connection") };
                let v: Value = serde_json::from_str(&line)?;
                if v["class"] == "POSE" {
                    writeln!(output::stdout(), "{}", render(&v, &world.truth()))?;
                }
            }
        }
    }
}

/// The watching connection of the live table (`?WATCH=` with `watch`), once its header is printed; the table's last
/// column is `last_column`.
pub(super) async fn watch_table(
    socket: &Path,
    daemon: &tokio::task::JoinHandle<Result<(), daemon::RunError>>,
    watch: &str,
    last_column: &str,
) -> anyhow::Result<(Lines<BufReader<OwnedReadHalf>>, OwnedWriteHalf)> {
    let stream = connect_when_served(socket, daemon).await?;
    let (read, mut write) = stream.into_split();
    write.write_all(format!("?WATCH={watch}\n").as_bytes()).await?;
    writeln!(
        output::stdout(),
        "{:>6}  {:>27}  {:>27}  {:>7}  {:<34} {last_column}",
        "t s",
        "estimate x, y m, heading",
        "truth x, y m, heading",
        "error m",
        "position from"
    )?;
    Ok((BufReader::new(read).lines(), write))
}

pub(super) fn render(pose: &Value, truth: &Truth) -> String {
    let scored = pose.get("global").unwrap_or(&pose["local"]);
    let x = scored["x"].as_f64().unwrap_or(f64::NAN);
    let y = scored["y"].as_f64().unwrap_or(f64::NAN);
    let theta = scored["theta"].as_f64().unwrap_or(f64::NAN);
    let error = (x - truth.x).hypot(y - truth.y);
    let source = match (pose["source"].as_str(), pose.get("since_good_fix")) {
        (Some("gps"), _) => "GPS".to_string(),
        (_, Some(age)) => format!(
            "dead reckoning, fix {:.0} s / {:.1} m ago",
            age["seconds"].as_f64().unwrap_or(f64::NAN),
            age["metres"].as_f64().unwrap_or(f64::NAN)
        ),
        _ => "dead reckoning (no fix yet)".to_string(),
    };
    let heading = pose["heading_source"].as_str().unwrap_or("?");
    let devices = pose["devices"]
        .as_object()
        .map(|m| {
            m.iter()
                .map(|(k, s)| format!("{k} {}", s.as_str().unwrap_or("?")))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default();
    format!(
        "{:>6.1}  {:>8.2} {:>8.2} {:>8.1}°  {:>8.2} {:>8.2} {:>8.1}°  {:>7.2}  {:<34} {devices} (heading: {heading})",
        pose["t"].as_f64().unwrap_or(f64::NAN),
        x,
        y,
        theta.to_degrees(),
        truth.x,
        truth.y,
        truth.theta.to_degrees(),
        error,
        source
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::validation::{Checker, Validate};

    #[test]
    fn demo_config_is_calibrated_and_valid() {
        let scenario = Scenario::load("triangle").unwrap();
        let dir = Path::new("/tmp/x");
        let (robot, gyro, gps) = (dir.join("robot"), dir.join("gyro"), dir.join("gps"));
        let links = [
            ("robot", robot.as_path()),
            ("gyro", gyro.as_path()),
            ("gps", gps.as_path()),
        ];
        let config = demo_config(&scenario, links, dir);
        assert_eq!(config.estimator.odometry.beta, scenario.robot.beta);
        assert_eq!(config.estimator.odometry.alpha_left, scenario.robot.alpha_left);
        assert_eq!(config.robot.as_ref().unwrap().path, dir.join("robot"));
        assert_eq!(config.estimator.datum.unwrap().lat, scenario.datum.lat);
        let mut check = Checker::default();
        config.validate(&mut check);
        assert!(check.problems().is_empty(), "{:?}", check.problems());
    }
}
