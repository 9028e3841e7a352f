//! Raw-byte recording of every device (`locd run --record DIR`).
//!
//! Device tasks hold a [`RecordTap`] and call [`RecordTap::record`] with every chunk they read; the recorder task
//! writes the chunks with their monotonic timestamps. A disabled tap costs one branch.

use crate::devices::DeviceKind;
use crate::measurement::Seconds;
use tokio::sync::mpsc;

/// One chunk of bytes as read from a device.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedChunk {
    pub device: DeviceKind,
    pub t: Seconds,
    pub bytes: Vec<u8>,
}

#[derive(Clone, Debug)]
pub struct RecordTap {
    device: DeviceKind,
    tx: Option<mpsc::UnboundedSender<RecordedChunk>>,
}

impl RecordTap {
    pub fn disabled(device: DeviceKind) -> Self {
        RecordTap { device, tx: None }
    }

    pub fn new(device: DeviceKind, tx: mpsc::UnboundedSender<RecordedChunk>) -> Self {
        RecordTap { device, tx: Some(tx) }
    }

    pub fn record(&self, t: Seconds, bytes: &[u8]) {
        if let Some(tx) = &self.tx {
            // The recorder only goes away at shutdown, after the device tasks; nothing to do if it already has.
            let _ = tx.send(RecordedChunk {
                device: self.device,
                t,
                bytes: bytes.to_vec(),
            });
        }
    }
}
