//! `locd-emu`: the emulated world standalone. Live: the Pioneer AT and the gyro board on pseudo-terminals behind
//! symlinks in a directory, driven by one simulated world in real time. Offline: a scenario's measurement file,
//! ground truth and calibration data, written as fast as they can be computed.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use hil_tests::emu::gps_receiver::GpsReceiver;
use hil_tests::emu::gyro_pty::GyroEmulator;
use hil_tests::emu::robot::{RobotEmulator, RobotEmulatorSettings, RobotModel};
use hil_tests::offline;
use hil_tests::pty::PtyDevice;
use hil_tests::scenario::{Scenario, BUILTIN};
use hil_tests::world::{RobotSettings, SharedWorld, World};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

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
    /// Seed of the world's random processes (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Do not create DIR/gyro.
    #[arg(long)]
    no_gyro: bool,
    /// Do not create DIR/gps.
    #[arg(long)]
    no_gps: bool,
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
    offline::write_json_lines(&m_path, &measurements).with_context(|| format!("writing {}", m_path.display()))?;
    offline::write_json_lines(&t_path, &truth).with_context(|| format!("writing {}", t_path.display()))?;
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
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let scenario = cli.scenario.as_deref().map(Scenario::load).transpose()?;
    let seed = cli.seed.or(scenario.as_ref().map(|s| s.seed)).unwrap_or(1);
    let robot_settings = scenario
        .as_ref()
        .map(|s| s.robot)
        .unwrap_or_else(RobotSettings::default);
    let mut world = match scenario.as_ref().and_then(|s| s.trajectory.clone()) {
        Some(t) => World::scripted(robot_settings, t, seed),
        None => World::commanded(robot_settings, seed),
    };
    if let Some(path) = &cli.truth {
        world
            .record_truth(path)
            .with_context(|| format!("opening the truth file {}", path.display()))?;
    }
    let world = SharedWorld::new(world);
    let clock = world.spawn_realtime();
    let epoch = tokio::time::Instant::now();

    let robot_dev = PtyDevice::create(&dir, "robot").context("creating the robot pty")?;
    eprintln!(
        "robot ({}): {} -> {}",
        cli.robot_model.subclass(),
        robot_dev.link_path().display(),
        robot_dev
            .pts_path()
            .map(|p| p.display().to_string())
            .unwrap_or_default()
    );
    let settings = RobotEmulatorSettings {
        model: cli.robot_model,
        seed,
        ..RobotEmulatorSettings::default()
    };
    let (robot, robot_task) = RobotEmulator::new(settings, world.clone(), robot_dev).spawn();

    let gyro_task = if cli.no_gyro {
        None
    } else {
        let params = scenario
            .as_ref()
            .map(|s| s.gyro_board_params())
            .transpose()
            .map_err(anyhow::Error::msg)?
            .unwrap_or_default();
        let dev = PtyDevice::create(&dir, "gyro").context("creating the gyro pty")?;
        eprintln!(
            "gyro board: {} -> {}",
            dev.link_path().display(),
            dev.pts_path().map(|p| p.display().to_string()).unwrap_or_default()
        );
        // The board streams whether or not anyone reads the pty (bytes nobody takes are dropped and counted), so
        // a client that is absent or slow never stalls the board's clock.
        let (_gyro, gyro_task) = GyroEmulator::new(params, world.clone(), dev).spawn();
        Some(gyro_task)
    };

    let gps_task = if cli.no_gps {
        None
    } else {
        let settings = scenario
            .as_ref()
            .map(|s| s.gps_receiver_settings())
            .transpose()
            .map_err(anyhow::Error::msg)?
            .unwrap_or_default();
        let (datum, zones) = scenario
            .as_ref()
            .map(|s| (s.datum, s.gps_zones.clone()))
            .unwrap_or_default();
        let dev = PtyDevice::create(&dir, "gps").context("creating the GPS pty")?;
        eprintln!(
            "GPS receiver ({:?}): {} -> {}",
            settings.generation,
            dev.link_path().display(),
            dev.pts_path().map(|p| p.display().to_string()).unwrap_or_default()
        );
        let receiver = GpsReceiver::new(settings, datum, zones, seed ^ 0x6e55);
        Some(tokio::spawn(serve_gps(dev, receiver, epoch, world.clone())))
    };

    let scripted = scenario.as_ref().is_some_and(|s| s.trajectory.is_some());
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let mut status = tokio::time::interval(Duration::from_secs(10));
    loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break,
            _ = sigterm.recv() => break,
            _ = status.tick() => {
                let t = world.truth();
                let s = robot.stats();
                tracing::info!(
                    "t {:.1} s: x {:.2} y {:.2} m, heading {:.1} deg, {:.1} m travelled; robot: {} sessions, {} SIPs",
                    t.t, t.x, t.y, t.theta.to_degrees(), t.distance, s.sessions, s.sips_sent
                );
            }
            _ = tokio::time::sleep(Duration::from_millis(100)), if scripted => {
                if world.lock().finished() {
                    tracing::info!("scenario finished");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    break;
                }
            }
        }
    }
    // The tasks own the devices: once aborted and joined, the ptys are closed and the links removed.
    clock.abort();
    robot_task.abort();
    let _ = robot_task.await;
    for t in [gyro_task, gps_task].into_iter().flatten() {
        t.abort();
        let _ = t.await;
    }
    world.lock().flush_truth().context("flushing the truth file")?;
    Ok(())
}

/// Serves the sans-IO NovAtel receiver on its pty: commands in, answers and due logs out, logs made from the
/// world's truth at the world's time (seconds since `epoch`).
async fn serve_gps(dev: PtyDevice, mut receiver: GpsReceiver, epoch: tokio::time::Instant, world: SharedWorld) {
    let mut stream = dev.stream();
    let mut buf = [0u8; 256];
    loop {
        let now = epoch.elapsed().as_secs_f64();
        let out = receiver.poll(now, &world.truth());
        if !out.is_empty() {
            if let Err(e) = stream.write_all(&out).await {
                tracing::warn!("GPS pty write: {e}");
            }
        }
        // Nothing scheduled: the receiver only waits for commands.
        let next = receiver.next_due().unwrap_or(now + 1.0).max(now);
        let wake = epoch + Duration::from_secs_f64(next);
        tokio::select! {
            read = stream.read(&mut buf) => match read {
                Ok(n) => {
                    let answer = receiver.receive(&buf[..n]);
                    if let Err(e) = stream.write_all(&answer).await {
                        tracing::warn!("GPS pty write: {e}");
                    }
                }
                Err(e) => {
                    tracing::warn!("GPS pty read: {e}");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            },
            _ = tokio::time::sleep_until(wake) => {}
        }
    }
}
