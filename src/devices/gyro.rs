//! The gyro's device task: the serial ADC board carrying the QRS14 (protocol: the `gyro_adc` crate docs).
//!
//! Per connection: `STOP` (the board may still be streaming from a previous run), `ID?` (identity into the status),
//! `RATE`, `CH`, `START`, each reply checked, each command retried on timeout; then every frame becomes one raw
//! yaw-rate [`Measurement::Gyro`] (bias not removed: the estimator owns it), timed on the daemon clock through the
//! board clock. A 0-byte read, an I/O error or no frame for `silence_timeout_s` means the board is lost: the
//! supervisor reopens the port. The set-up is the sans-IO [`gyro_adc::Setup`]; the session only reads, writes,
//! sleeps until its timeout and forwards.
//!
//! The per-chunk decoding is [`GyroIngest`], pure and clock-free, so replaying a raw recording gives the very
//! samples the live task produced.

mod ingest;
mod session;
#[cfg(test)]
mod tests;

pub use ingest::{GyroIngest, IngestEvent};
pub use session::GyroLost;

use crate::devices::port::{check_port, serial_opener};
use crate::devices::supervisor::supervise;
use crate::devices::DeviceContext;
use crate::validation::{Checker, Validate};
use gyro_adc::command::RATE_RANGE_HZ;
use gyro_adc::{Conversion, MAX_CHANNELS};
use serde::{Deserialize, Serialize};
use std::future::Future;
use std::io;
use std::path::PathBuf;
use tokio::io::{AsyncRead, AsyncWrite};

/// The `[gyro]` section of the daemon's config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GyroConfig {
    /// Serial device of the ADC board. Default `/dev/ttyUSB1`.
    pub path: PathBuf,
    /// Default 115200.
    pub baud: u32,
    /// Sample rate commanded with `RATE`, Hz (10 to 1000). Default 100.
    pub rate_hz: u16,
    /// Channels per frame commanded with `CH` (1 to 8). Default 1.
    pub channels: u8,
    /// The channel the gyro is wired to (below `channels`). Default 0.
    pub channel: u8,
    /// Counts to deg/s: ADC bits and reference, the sensor's zero level, sensitivity, sign and range. Defaults: the
    /// spec's QRS14 on a 12-bit, 5 V ADC.
    pub conversion: Conversion,
    /// How long to wait for each reply during set-up, seconds. Default 0.5.
    pub reply_timeout_s: f64,
    /// Extra attempts for each set-up command before giving up on the connection. Default 3.
    pub retries: u32,
    /// No frame for this long while streaming means the board is lost, seconds. Default 0.5.
    pub silence_timeout_s: f64,
}

impl Default for GyroConfig {
    fn default() -> Self {
        GyroConfig {
            path: PathBuf::from("/dev/ttyUSB1"),
            baud: 115_200,
            rate_hz: 100,
            channels: 1,
            channel: 0,
            conversion: Conversion::default(),
            reply_timeout_s: 0.5,
            retries: 3,
            silence_timeout_s: 0.5,
        }
    }
}

impl Validate for GyroConfig {
    fn validate(&self, check: &mut Checker) {
        check_port(check, &self.path, self.baud, 50);
        check.range(
            "rate_hz",
            self.rate_hz,
            *RATE_RANGE_HZ.start(),
            *RATE_RANGE_HZ.end(),
            "Hz",
        );
        check.range("channels", self.channels, 1, MAX_CHANNELS as u8, "channels");
        check.require("channel", self.channel < self.channels, || {
            format!("{} must be below channels ({})", self.channel, self.channels)
        });
        check.positive("reply_timeout_s", self.reply_timeout_s, "seconds");
        check.positive("silence_timeout_s", self.silence_timeout_s, "seconds");
        if let Err(e) = self.conversion.validate() {
            check.require("conversion", false, || e.0);
        }
    }
}

impl GyroConfig {
    /// The section's problems in one line (`key: problem; ...`), for a task started with an unchecked config.
    pub fn problems(&self) -> Option<String> {
        let mut check = Checker::default();
        self.validate(&mut check);
        let all: Vec<String> = check.problems().iter().map(|(k, m)| format!("gyro.{k}: {m}")).collect();
        (!all.is_empty()).then(|| all.join("; "))
    }
}

/// The task: opens the configured port, runs connections, reconnects with backoff until cancelled.
pub async fn run(config: GyroConfig, ctx: DeviceContext) {
    let open = serial_opener(config.path.clone(), config.baud);
    run_with(config, ctx, open).await
}

/// [`run`] with the port opener as a parameter, so tests can hand it in-memory streams. A `NotFound` error means
/// the board is absent.
async fn run_with<S, O, F>(config: GyroConfig, ctx: DeviceContext, open: O)
where
    S: AsyncRead + AsyncWrite + Unpin,
    O: FnMut() -> F,
    F: Future<Output = io::Result<S>>,
{
    ctx.status.send_modify(|s| s.path = config.path.display().to_string());
    supervise(&ctx, config.problems(), open, &mut session::Gyro::new(&config)).await
}
