//! `locd-emu`: the emulated world standalone. Live: the Pioneer AT, the gyro board and the GPS receiver on pseudo-terminals behind
//! symlinks in a directory, driven by one simulated world in real time. Offline: a scenario's measurement file,
//! ground truth and calibration data, written as fast as they can be computed.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use hil_tests::emu::gps_capture::Pace;
use hil_tests::emu::robot::RobotModel;
use hil_tests::offline;
use hil_tests::rig::{GpsCapture, Rig, RigOptions};
use hil_tests::scenario::{Scenario, BUILTIN};
use locd_types::json_lines::write_json_lines;

#[derive(Parser, Debug)]
#[command(
    name = "locd-emu",
    version,
    about = "The emulated robot world of locd: device emulators on ptys"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
    /// Directory for the device links (DIR/robot, DIR/gyro); created if missing.
    #[arg(long, value_name = "DIR")]
    link_dir: Option<PathBuf>,
    /// A built-in scenario name or a scenario file. Without one the robot only moves when a client commands it.
    #[arg(long, value_name = "NAME|FILE")]
    scenario: Option<String>,
    /// What the robot says it is in its SYNC2 reply.
    #[arg(long, default_value = "pionat", value_name = "pionat|p2at")]
    robot_model: RobotModel,
    /// Write ground truth (JSON lines, 100 Hz) to this file.
    #[arg(long, value_name = "FILE")]
    truth: Option<PathBuf>,
    /// Write the world's collision counts and clearances (JSON, `WorldStats`) to this file, every second and at exit.
    #[arg(long, value_name = "FILE")]
    stats: Option<PathBuf>,
    /// Seed of the world's random processes (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Do not create DIR/gyro.
    #[arg(long)]
    no_gyro: bool,
    /// Do not create DIR/gps.
    #[arg(long)]
    no_gps: bool,
    /// Start a scripted scenario at once instead of when a client first opens the robot.
    #[arg(long)]
    no_wait: bool,
    /// Play a real receiver's capture (NovAtel binary or ASCII logs, NMEA) on DIR/gps instead of the emulated
    /// receiver, once, as gpsfake does; the link then stays silent.
    #[arg(long, value_name = "CAPTURE")]
    gps_capture: Option<PathBuf>,
    /// How the capture is paced: at the line's rate (`--gps-baud`), or at the receiver's own epoch times.
    #[arg(long, value_enum, default_value = "baud", requires = "gps_capture")]
    pace: Pace,
    /// The line rate of `--pace baud`.
    #[arg(long, default_value_t = 115_200, requires = "gps_capture")]
    gps_baud: u32,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run a scenario offline: OUT/measurements.jsonl and OUT/truth.jsonl, plus for a calibration scenario the file
    /// `locd calibrate` reads (tachometer.txt, turns.txt or stationary.jsonl).
    Offline {
        #[arg(long, value_name = "NAME|FILE")]
        scenario: String,
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        #[arg(long)]
        seed: Option<u64>,
    },
    /// List the built-in scenarios.
    List,
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match &cli.command {
        Some(Cmd::List) => {
            for (name, _) in BUILTIN {
                let s = Scenario::load(name)?;
                println!("{name:18} {}", s.description);
            }
            Ok(())
        }
        Some(Cmd::Offline { scenario, out, seed }) => run_offline(scenario, out, *seed),
        None => {
            let Some(dir) = cli.link_dir.clone() else {
                bail!("--link-dir DIR is required to run the live emulators (or use the `offline` subcommand)");
            };
            tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()?
                .block_on(run_live(cli, dir))
        }
    }
}

fn run_offline(name: &str, out: &Path, seed: Option<u64>) -> Result<()> {
    let scenario = Scenario::load(name)?;
    let seed = seed.unwrap_or(scenario.seed);
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let (measurements, truth) = offline::generate(&scenario, seed);
    let m_path = out.join("measurements.jsonl");
    let t_path = out.join("truth.jsonl");
    write_json_lines(&m_path, &measurements).with_context(|| format!("writing {}", m_path.display()))?;
    write_json_lines(&t_path, &truth).with_context(|| format!("writing {}", t_path.display()))?;
    eprintln!(
        "{}: {} measurements -> {}, {} truth rows -> {}",
        scenario.name,
        measurements.len(),
        m_path.display(),
        truth.len(),
        t_path.display()
    );
    if let Some(data) = offline::calibration_data(&scenario, seed) {
        let path = out.join(data.file_name());
        data.write(&path)
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("{}: calibration data -> {}", scenario.name, path.display());
    }
    Ok(())
}

async fn run_live(cli: Cli, dir: PathBuf) -> Result<()> {
    let scenario = cli.scenario.as_deref().map(Scenario::load).transpose()?;
    let options = RigOptions {
        robot_model: cli.robot_model,
        seed: cli.seed,
        truth: cli.truth.clone(),
        gyro: !cli.no_gyro,
        gps: !cli.no_gps,
        wait_for_open: !cli.no_wait,
        gps_capture: match &cli.gps_capture {
            Some(path) => Some(GpsCapture {
                bytes: std::fs::read(path).with_context(|| format!("reading {}", path.display()))?,
                pace: cli.pace,
                baud: cli.gps_baud,
            }),
            None => None,
        },
        ..RigOptions::default()
    };
    let rig = Rig::start(&dir, scenario.as_ref(), options)?;
    for d in &rig.devices {
        eprintln!("{}: {} -> {}", d.name, d.link.display(), d.pts);
    }
    if scenario.as_ref().is_some_and(|s| s.trajectory.is_some()) && !cli.no_wait {
        eprintln!("the scenario starts when a client opens the robot");
    }

    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let mut status = tokio::time::interval(Duration::from_secs(10));
    let mut stats_tick = tokio::time::interval(Duration::from_secs(1));
    loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break,
            _ = sigterm.recv() => break,
            _ = status.tick() => {
                let t = rig.world.truth();
                let s = rig.robot.stats();
                let w = rig.world.stats();
                let nearest = w.min_clearance_m.map_or(String::new(), |c| format!(", nearest approach {c:.2} m"));
                tracing::info!(
                    "t {:.1} s: x {:.2} y {:.2} m, heading {:.1} deg, {:.1} m travelled; robot: {} sessions, {} SIPs; \
                     {} collisions{nearest}",
                    t.t, t.x, t.y, t.theta.to_degrees(), t.distance, s.sessions, s.sips_sent, w.collisions
                );
            }
            _ = stats_tick.tick(), if cli.stats.is_some() => write_stats(&rig, cli.stats.as_deref()),
            _ = tokio::time::sleep(Duration::from_millis(100)) => {
                if rig.finished() {
                    tracing::info!("scenario finished");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    break;
                }
            }
        }
    }
    write_stats(&rig, cli.stats.as_deref());
    let w = rig.world.stats();
    tracing::info!("world: {} collisions", w.collisions);
    rig.stop().await
}

/// Replaces the stats file (through a temporary file, so a reader never sees half of it).
fn write_stats(rig: &Rig, path: Option<&Path>) {
    let Some(path) = path else { return };
    let tmp = path.with_extension("tmp");
    let result = serde_json::to_vec(&rig.world.stats())
        .map_err(std::io::Error::other)
        .and_then(|json| std::fs::write(&tmp, json))
        .and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = result {
        tracing::warn!("writing {}: {e}", path.display());
    }
}
