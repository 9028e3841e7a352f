//! The whole emulated robot at once: one world and its three devices on pseudo-terminals in one directory, the way
//! `locd-emu` serves it and `locd demo` runs it.

use crate::emu::gps_capture::{play, schedule, Pace};
use crate::emu::gps_pty::{GpsEmulator, GpsEmulatorHandle};
use crate::emu::gps_receiver::GpsReceiver;
use crate::emu::gyro_pty::{GyroEmulator, GyroEmulatorHandle};
use crate::emu::line::LineHandle;
use crate::emu::robot::{RobotEmulator, RobotEmulatorHandle, RobotEmulatorSettings, RobotModel};
use crate::pty::{PtyDevice, WriteLog};
use crate::scenario::Scenario;
use crate::world::{SharedWorld, World};
use anyhow::Context;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use tokio::task::JoinHandle;

/// What to emulate besides the scenario.
#[derive(Clone, Debug)]
pub struct RigOptions {
    pub robot_model: RobotModel,
    /// The world's seed; the scenario's when None.
    pub seed: Option<u64>,
    /// Where to write ground truth (JSON lines of `Truth` at 100 Hz).
    pub truth: Option<PathBuf>,
    pub gyro: bool,
    pub gps: bool,
    /// Hold a scripted scenario at its start until a client opens the robot, so the client sees the whole opening
    /// rest (the gyro bias window) however long it took to connect.
    pub wait_for_open: bool,
    /// The robot's SIP cycle; the emulator's default when None.
    pub sip_cycle: Option<Duration>,
    /// Keep every chunk each device writes with the instant its write returned ([`RigDevice::writes`]), for
    /// latency measurements.
    pub log_writes: bool,
    /// A real receiver's capture to play on the GPS link instead of the emulated receiver (`gps` is then ignored).
    pub gps_capture: Option<GpsCapture>,
}

/// A capture and how to play it ([`crate::emu::gps_capture`]).
#[derive(Clone, Debug)]
pub struct GpsCapture {
    pub bytes: Vec<u8>,
    pub pace: Pace,
    /// The line's rate for [`Pace::Baud`].
    pub baud: u32,
}

impl Default for RigOptions {
    fn default() -> Self {
        RigOptions {
            robot_model: RobotModel::Pionat,
            seed: None,
            truth: None,
            gyro: true,
            gps: true,
            wait_for_open: true,
            sip_cycle: None,
            log_writes: false,
            gps_capture: None,
        }
    }
}

/// One emulated device: its name, the link a client opens, and the pty behind it.
#[derive(Clone, Debug)]
pub struct RigDevice {
    pub name: &'static str,
    pub link: PathBuf,
    pub pts: String,
    /// Its writes, when [`RigOptions::log_writes`] is set.
    pub writes: Option<Arc<WriteLog>>,
}

/// A running emulated robot; [`Rig::stop`] closes its ptys and removes the links.
pub struct Rig {
    pub world: SharedWorld,
    pub robot: RobotEmulatorHandle,
    pub gyro: Option<GyroEmulatorHandle>,
    pub gps: Option<GpsEmulatorHandle>,
    pub devices: Vec<RigDevice>,
    scripted: bool,
    clock: JoinHandle<()>,
    tasks: Vec<JoinHandle<()>>,
}

fn create_device(
    dir: &Path,
    name: &'static str,
    log_writes: bool,
    devices: &mut Vec<RigDevice>,
) -> anyhow::Result<PtyDevice> {
    let mut dev = PtyDevice::create(dir, name).with_context(|| format!("creating the {name} pty"))?;
    let writes = log_writes.then(|| Arc::new(WriteLog::default()));
    if let Some(log) = &writes {
        dev.log_writes(log.clone());
    }
    devices.push(RigDevice {
        name,
        link: dev.link_path().to_path_buf(),
        pts: dev.pts_path().map(|p| p.display().to_string()).unwrap_or_default(),
        writes,
    });
    Ok(dev)
}

impl Rig {
    /// Starts the world and its devices in `dir` on the current tokio runtime. Without a scenario the robot only
    /// moves when a client commands it.
    pub fn start(dir: &Path, scenario: Option<&Scenario>, options: RigOptions) -> anyhow::Result<Rig> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let seed = options.seed.or(scenario.map(|s| s.seed)).unwrap_or(1);
        let robot_settings = scenario.map(|s| s.robot).unwrap_or_default();
        let trajectory = scenario.and_then(|s| s.trajectory.clone());
        let scripted = trajectory.is_some();
        let mut world = match trajectory {
            Some(t) => World::scripted(robot_settings, t, seed),
            None => World::commanded(robot_settings, seed),
        };
        world.set_footprint(options.robot_model.footprint());
        if let Some(s) = scenario {
            world.set_obstacles(s.obstacle_field());
        }
        if let Some(path) = &options.truth {
            world
                .record_truth(path)
                .with_context(|| format!("opening the truth file {}", path.display()))?;
        }
        let world = SharedWorld::new(world);
        let mut devices = Vec::new();
        let mut tasks = Vec::new();

        let robot_dev = create_device(dir, "robot", options.log_writes, &mut devices)?;
        let defaults = RobotEmulatorSettings::default();
        let settings = RobotEmulatorSettings {
            model: options.robot_model,
            seed,
            sip_cycle: options.sip_cycle.unwrap_or(defaults.sip_cycle),
            sonar: scenario.map(|s| s.sonar.clone()).unwrap_or_default(),
            ..defaults
        };
        let (robot, robot_task) = RobotEmulator::new(settings, world.clone(), robot_dev).spawn();
        tasks.push(robot_task);

        let gyro = if options.gyro {
            let params = scenario
                .map(|s| s.gyro_board_params())
                .transpose()
                .map_err(anyhow::Error::msg)?;
            let dev = create_device(dir, "gyro", options.log_writes, &mut devices)?;
            let (handle, task) = GyroEmulator::new(params.unwrap_or_default(), world.clone(), dev).spawn();
            tasks.push(task);
            Some(handle)
        } else {
            None
        };

        let gps = if let Some(capture) = &options.gps_capture {
            let dev = create_device(dir, "gps", options.log_writes, &mut devices)?;
            let writes = schedule(&capture.bytes, capture.pace, capture.baud);
            let (bytes, span) = (capture.bytes.len(), writes.last().map(|w| w.at).unwrap_or_default());
            tasks.push(tokio::spawn(async move {
                tracing::info!("gps: playing a capture of {bytes} bytes over {span:.1?}");
                match play(&dev, &writes).await {
                    Ok(()) => tracing::info!("gps: capture played"),
                    Err(e) => tracing::warn!("gps: playing the capture: {e}"),
                }
                // The link stays until the rig stops, silent, as a receiver that has stopped logging.
                std::future::pending::<()>().await;
                drop(dev);
            }));
            None
        } else if options.gps {
            let settings = scenario
                .map(|s| s.gps_receiver_settings())
                .transpose()
                .map_err(anyhow::Error::msg)?;
            let (datum, zones) = scenario.map(|s| (s.datum, s.gps_zones.clone())).unwrap_or_default();
            let receiver = GpsReceiver::new(settings.unwrap_or_default(), datum, zones, seed ^ 0x6e55);
            let dev = create_device(dir, "gps", options.log_writes, &mut devices)?;
            let (handle, task) = GpsEmulator::new(receiver, world.clone(), dev).spawn();
            tasks.push(task);
            Some(handle)
        } else {
            None
        };

        if scripted && options.wait_for_open {
            world.lock().hold_script();
            let (robot, world) = (robot.clone(), world.clone());
            tasks.push(tokio::spawn(async move {
                while robot.stats().sessions == 0 {
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
                world.lock().start_script();
                tracing::info!("robot opened: the scenario starts");
            }));
        }
        let clock = world.spawn_realtime();
        Ok(Rig {
            world,
            robot,
            gyro,
            gps,
            devices,
            scripted,
            clock,
            tasks,
        })
    }

    /// The serial line of device `name` (`robot`, `gyro`, `gps`), if emulated.
    pub fn line(&self, name: &str) -> Option<&LineHandle> {
        match name {
            "robot" => Some(self.robot.line()),
            "gyro" => self.gyro.as_ref().map(|g| g.line()),
            "gps" => self.gps.as_ref().map(|g| g.line()),
            _ => None,
        }
    }

    /// Whether a scripted scenario has played to its end.
    pub fn finished(&self) -> bool {
        self.scripted && self.world.lock().finished()
    }

    /// Stops the world and every device (the ptys close, the links go) and flushes the truth file.
    pub async fn stop(self) -> anyhow::Result<()> {
        self.clock.abort();
        for task in self.tasks {
            task.abort();
            let _ = task.await;
        }
        self.world.lock().flush_truth().context("flushing the truth file")
    }
}
