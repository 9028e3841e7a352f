//! The device tasks: one per serial device, each the only owner of its port.
//!
//! A task opens its port, runs the device's handshake or set-up, feeds every chunk it reads into the device's sans-IO
//! codec, stamps what comes out with the daemon clock, sends it to the fusion task as [`crate::measurement::Measurement`]s,
//! keeps its [`status::DeviceStatus`] current, records raw bytes through a [`crate::recorder::RecordTap`], and on any
//! loss reopens with [`backoff::Backoff`].

pub mod backoff;
pub mod gps;
pub mod gyro;
pub mod port;
pub mod robot;
pub mod status;

use serde::{Deserialize, Serialize};

/// The three devices of the paper's robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeviceKind {
    Robot,
    Gyro,
    Gps,
}

impl DeviceKind {
    pub const ALL: [DeviceKind; 3] = [DeviceKind::Robot, DeviceKind::Gyro, DeviceKind::Gps];

    pub fn name(self) -> &'static str {
        match self {
            DeviceKind::Robot => "robot",
            DeviceKind::Gyro => "gyro",
            DeviceKind::Gps => "gps",
        }
    }
}

impl std::fmt::Display for DeviceKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

use crate::clock::Clock;
use crate::measurement::Measurement;
use crate::recorder::RecordTap;
use status::DeviceStatus;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

/// What every device task is handed by the daemon. Each task's own settings come as its own config struct
/// (`devices::robot::RobotConfig`, ...), which the daemon's config file embeds as a section.
pub struct DeviceContext {
    pub clock: Clock,
    /// To the fusion task. Bounded: a task waits rather than drops when fusion is momentarily behind.
    pub measurements: mpsc::Sender<Measurement>,
    pub status: watch::Sender<DeviceStatus>,
    pub record: RecordTap,
    /// Cancelled at shutdown: the task finishes its device's goodbye (the robot: stop and CLOSE) and returns.
    pub cancel: CancellationToken,
}
