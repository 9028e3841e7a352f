//! Which device a measurement, a status or a recorded chunk belongs to: shared by the device tasks, the recorder,
//! the protocol and replay, so none of them needs another's module for it.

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
