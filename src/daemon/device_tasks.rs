//! Spawning one task per configured device, each with its status channel and the shared queue to the fusion task. Devices left out of the config get a fixed `disabled` status so every report lists all three.

use crate::clock::Clock;
use crate::config::Config;
use crate::devices::robot::{MotionCommand, RobotChannels, SonarRing};
use crate::devices::status::DeviceStatus;
use crate::devices::{gps, gyro, robot, DeviceBatch, DeviceContext, DeviceKind};
use std::future::Future;
use std::path::Path;
use std::sync::Arc;
use tokio::sync::{mpsc, watch, Notify};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

/// Motion commands queued for the robot before the task takes them.
const MOTION_QUEUE: usize = 16;

/// What the rest of the daemon keeps of the device tasks.
pub struct DeviceTasks {
    /// One per device kind, in [`DeviceKind::ALL`] order.
    pub statuses: Vec<watch::Receiver<DeviceStatus>>,
    /// Woken when any device's state changes (not for its counters): for the fusion task.
    pub state_changed: Arc<Notify>,
    /// The robot's command queue, when a robot is configured. Dropping it does not stop the robot task.
    pub robot_commands: Option<mpsc::Sender<MotionCommand>>,
    /// The robot's sonar, each disc's newest reading; empty while the sonar is off or no robot is configured.
    pub sonar: watch::Receiver<SonarRing>,
}

/// What every device task is started with.
struct Spawner<'a> {
    clock: Clock,
    measurements: &'a mpsc::Sender<DeviceBatch>,
    state_changed: Arc<Notify>,
    record: bool,
    cancel: &'a CancellationToken,
    tracker: &'a TaskTracker,
}

impl Spawner<'_> {
    /// Spawns `task` with its config `section` for the device `kind` (a fixed `disabled` status when the device is
    /// not configured).
    fn device<C: Clone, F>(
        &self,
        kind: DeviceKind,
        section: Option<&C>,
        path: fn(&C) -> &Path,
        task: impl FnOnce(C, DeviceContext) -> F,
    ) -> watch::Receiver<DeviceStatus>
    where
        F: Future<Output = ()> + Send + 'static,
    {
        let Some(section) = section else {
            return watch::channel(DeviceStatus::disabled(kind)).1;
        };
        let path = path(section);
        let (status, rx) = watch::channel(DeviceStatus::new(kind, path.display().to_string()));
        let ctx = DeviceContext {
            clock: self.clock,
            measurements: self.measurements.clone(),
            status,
            state_changed: self.state_changed.clone(),
            record: self.record,
            cancel: self.cancel.child_token(),
        };
        self.tracker.spawn(task(section.clone(), ctx));
        rx
    }
}

pub fn spawn(
    config: &Config,
    clock: Clock,
    measurements: &mpsc::Sender<DeviceBatch>,
    record: bool,
    cancel: &CancellationToken,
    tracker: &TaskTracker,
) -> DeviceTasks {
    let state_changed = Arc::new(Notify::new());
    let spawner = Spawner {
        clock,
        measurements,
        state_changed: state_changed.clone(),
        record,
        cancel,
        tracker,
    };
    let mut robot_commands = None;
    let mut sonar = watch::channel(SonarRing::default()).1;
    // Obstacle avoidance needs the sonar: a configured `[navigation]` switches it on.
    let robot_config = config.robot.clone().map(|mut r| {
        r.sonar |= config.navigation.is_some();
        r
    });
    let robot = spawner.device(
        DeviceKind::Robot,
        robot_config.as_ref(),
        |c| &c.path,
        |c, ctx| {
            let (tx, commands) = mpsc::channel(MOTION_QUEUE);
            robot_commands = Some(tx);
            let (channels, sonar_rx) = RobotChannels::new(commands);
            sonar = sonar_rx;
            robot::run(c, ctx, channels)
        },
    );
    let gyro = spawner.device(DeviceKind::Gyro, config.gyro.as_ref(), |c| &c.path, gyro::run);
    let gps = spawner.device(DeviceKind::Gps, config.gps.as_ref(), |c| &c.path, gps::run);
    DeviceTasks {
        statuses: vec![robot, gyro, gps],
        state_changed,
        robot_commands,
        sonar,
    }
}
