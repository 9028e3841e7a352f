//! Spawning one task per configured device, each with its status channel and the shared queue to the fusion task. Devices left out of the config get a fixed `disabled` status so every report lists all three.

use crate::clock::Clock;
use crate::config::Config;
use crate::devices::robot::MotionCommand;
use crate::devices::status::DeviceStatus;
use crate::devices::{gps, gyro, robot, DeviceBatch, DeviceContext, DeviceKind};
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

/// Motion commands queued for the robot before the task takes them.
const MOTION_QUEUE: usize = 16;

/// What the rest of the daemon keeps of the device tasks.
pub struct DeviceTasks {
    /// One per device kind, in [`DeviceKind::ALL`] order.
    pub statuses: Vec<watch::Receiver<DeviceStatus>>,
    /// The robot's command queue, when a robot is configured. Dropping it does not stop the robot task.
    pub robot_commands: Option<mpsc::Sender<MotionCommand>>,
}

pub fn spawn(
    config: &Config,
    clock: Clock,
    measurements: &mpsc::Sender<DeviceBatch>,
    record: bool,
    cancel: &CancellationToken,
    tracker: &TaskTracker,
) -> DeviceTasks {
    let context = |kind: DeviceKind, path: &std::path::Path| {
        let (status, rx) = watch::channel(DeviceStatus::new(kind, path.display().to_string()));
        let ctx = DeviceContext {
            clock,
            measurements: measurements.clone(),
            status,
            record,
            cancel: cancel.child_token(),
        };
        (ctx, rx)
    };
    let disabled = |kind| watch::channel(DeviceStatus::disabled(kind)).1;
    let mut statuses = Vec::new();
    let mut robot_commands = None;

    match &config.robot {
        Some(robot_config) => {
            let (ctx, rx) = context(DeviceKind::Robot, &robot_config.path);
            let (tx, commands) = mpsc::channel(MOTION_QUEUE);
            tracker.spawn(robot::run(robot_config.clone(), ctx, commands));
            robot_commands = Some(tx);
            statuses.push(rx);
        }
        None => statuses.push(disabled(DeviceKind::Robot)),
    }
    match &config.gyro {
        Some(gyro_config) => {
            let (ctx, rx) = context(DeviceKind::Gyro, &gyro_config.path);
            tracker.spawn(gyro::run(gyro_config.clone(), ctx));
            statuses.push(rx);
        }
        None => statuses.push(disabled(DeviceKind::Gyro)),
    }
    match &config.gps {
        Some(gps_config) => {
            let (ctx, rx) = context(DeviceKind::Gps, &gps_config.path);
            tracker.spawn(gps::run(gps_config.clone(), ctx));
            statuses.push(rx);
        }
        None => statuses.push(disabled(DeviceKind::Gps)),
    }
    DeviceTasks {
        statuses,
        robot_commands,
    }
}
