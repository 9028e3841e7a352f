//! Opening a serial device the way every device task needs it: raw 8N1, no flow control, O_NOCTTY, exclusive.
//!
//! serialport's open passes O_NOCTTY (so a vanished pty cannot SIGHUP the daemon), sets raw mode, and takes TIOCEXCL
//! plus an flock, so a second daemon on the same port fails with a clear error instead of sharing it.
//! Modem lines are never touched: they fail with ENOTTY on ptys and most USB adapters ignore them. The open port is
//! read and written as a [`SerialPort`] (one read per readiness event, `devices::serial_port`).

use crate::devices::serial_port::SerialPort;
use crate::validation::Checker;
use std::io;
use std::path::{Path, PathBuf};
use tokio_serial::{DataBits, FlowControl, Parity, StopBits};

#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("{path}: no such device (not plugged in?)")]
    Missing { path: String },
    #[error("{path}: {source}")]
    Open { path: String, source: tokio_serial::Error },
}

impl OpenError {
    /// The device is absent rather than failing: worth a quieter log line while we wait for it.
    pub fn is_missing(&self) -> bool {
        matches!(self, OpenError::Missing { .. })
    }
}

/// For connectors that speak `io::Result`: an absent device is `NotFound`, anything else `Other`, message kept.
impl From<OpenError> for std::io::Error {
    fn from(e: OpenError) -> std::io::Error {
        let kind = if e.is_missing() {
            std::io::ErrorKind::NotFound
        } else {
            std::io::ErrorKind::Other
        };
        std::io::Error::new(kind, e.to_string())
    }
}

/// Opens `path` raw 8N1 at `baud`, exclusively; an absent path is [`OpenError::Missing`]. Must be called on a tokio
/// runtime (the port is registered with its reactor).
pub fn open_serial(path: &Path, baud: u32) -> Result<SerialPort, OpenError> {
    let shown = path.display().to_string();
    if !path.exists() {
        return Err(OpenError::Missing { path: shown });
    }
    let tty = tokio_serial::new(shown.clone(), baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .open_native()
        .map_err(|source| OpenError::Open {
            path: shown.clone(),
            source,
        })?;
    SerialPort::from_tty(tty).map_err(|e| OpenError::Open {
        path: shown,
        source: e.into(),
    })
}

/// A device task's opener for the serial port `path`: [`open_serial`], an absent port as `io::ErrorKind::NotFound`.
pub fn serial_opener(path: PathBuf, baud: u32) -> impl FnMut() -> std::future::Ready<io::Result<SerialPort>> {
    move || std::future::ready(open_serial(&path, baud).map_err(io::Error::from))
}

/// Checks a device section's `path` (not empty) and `baud` (from `lowest_baud` up to 4 Mbaud).
pub fn check_port(check: &mut Checker, path: &Path, baud: u32, lowest_baud: u32) {
    check.require("path", !path.as_os_str().is_empty(), || "must not be empty".into());
    check.range("baud", baud, lowest_baud, 4_000_000, "baud");
}
