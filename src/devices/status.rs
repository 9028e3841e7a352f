//! What each device task publishes about itself, read by `?STATUS;`, `?DEVICES;` and the pose's health flags.

use crate::devices::DeviceKind;
use crate::measurement::Seconds;
use serde::Serialize;
use std::collections::BTreeMap;

/// Bytes without a single valid frame after which a device task says its port may hold another kind of device.
pub const WRONG_DEVICE_BYTES: u64 = 64;

/// The status message of a port that gave `bytes_in` bytes and not one `expected` (`frames` is 0), once that is
/// enough bytes to say so; `None` otherwise.
pub fn wrong_device_message(bytes_in: u64, frames: u64, expected: &str) -> Option<String> {
    (frames == 0 && bytes_in >= WRONG_DEVICE_BYTES).then(|| {
        format!(
            "{bytes_in} bytes and not one {expected}: is another kind of device on this port (or the wrong baud rate)?"
        )
    })
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DeviceState {
    /// Not configured in this run.
    Disabled,
    /// Configured, but the port could not be opened yet (not plugged in).
    #[default]
    Absent,
    /// Port open, handshake or set-up under way.
    Connecting,
    /// Delivering measurements.
    Connected,
    /// Was connected, then went silent or vanished; reconnecting.
    Lost,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeviceStatus {
    pub device: DeviceKind,
    pub path: String,
    pub state: DeviceState,
    /// Identity as the device reported it (robot name/class/subclass, board id, receiver type...).
    pub identity: BTreeMap<String, String>,
    /// Frames decoded and accepted since start.
    pub frames: u64,
    /// Frames rejected (bad checksum, malformed, wrong kind) since start.
    pub rejects: u64,
    /// Frames known lost (sequence gaps) since start.
    pub lost: u64,
    /// Successful (re)connections after the first.
    pub reconnects: u64,
    /// Daemon time of the last accepted frame.
    pub last_frame: Option<Seconds>,
    /// Measured frame rate over the last few seconds, Hz.
    pub rate_hz: f64,
    /// The last problem worth telling an operator, if any.
    pub message: Option<String>,
    /// Device-specific counters by name (the GPS: messages and rejects per kind of frame).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub counts: BTreeMap<String, u64>,
}

impl DeviceStatus {
    pub fn new(device: DeviceKind, path: impl Into<String>) -> Self {
        DeviceStatus {
            device,
            path: path.into(),
            state: DeviceState::Absent,
            identity: BTreeMap::new(),
            frames: 0,
            rejects: 0,
            lost: 0,
            reconnects: 0,
            last_frame: None,
            rate_hz: 0.0,
            message: None,
            counts: BTreeMap::new(),
        }
    }

    pub fn disabled(device: DeviceKind) -> Self {
        DeviceStatus {
            state: DeviceState::Disabled,
            ..DeviceStatus::new(device, "")
        }
    }
}
