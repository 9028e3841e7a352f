//! The GPS device task: a NovAtel receiver (OEM3 such as the paper's 3111RE, or OEM4 to OEM7), or any NMEA
//! receiver, on a serial port.
//!
//! It opens the port, optionally sets the receiver up (by default: everything off, then BESTPOS and BESTVEL in
//! binary at 10 Hz with NMEA GGA, RMC and GST as a fallback for receivers that refuse the binary logs), checks the
//! answer to every command and warns about each one refused, then hands every fix to the fusion task with a
//! quality verdict. A 0-byte read, an I/O error or silence (no valid frame for `silence_timeout_s`) marks the
//! receiver lost; it is reopened with backoff. Decoding lives in [`ingest::GpsIngest`], shared with replay.

pub mod ingest;

use std::path::PathBuf;
use std::time::Duration;

use novatel::command::{Command, CommandOutcome, Dialect, Trigger};
use serde::{Deserialize, Serialize};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use crate::devices::backoff::Backoff;
use crate::devices::port::open_serial;
use crate::devices::status::{wrong_device_message, DeviceState, DeviceStatus};
use crate::devices::{DeviceContext, DeviceKind};
use crate::measurement::Measurement;
use crate::validation::{Checker, Validate};
use ingest::{GpsEvent, GpsIngest, QualityThresholds};

/// Which command dialect the receiver speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GpsDialect {
    /// OEM4, OEMV, OEM6, OEM7: `LOG COM1 BESTPOSB ONTIME 0.1`, answered `<OK` / `<ERROR:...`.
    #[default]
    Oem4,
    /// OEM3 (MiLLennium, 3111RE): `log com1 posb ontime 0.1`, answered with the `Com1>` prompt.
    Oem3,
}

/// The `[gps]` section of the daemon's config.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpsConfig {
    /// Serial device. Default `/dev/ttyUSB2`.
    pub path: PathBuf,
    /// Baud rate. Default 115200.
    pub baud: u32,
    /// Send set-up commands on connect. Default true; false for a receiver already configured (or NMEA-only).
    pub setup: bool,
    /// Command dialect. Default `oem4`.
    pub dialect: GpsDialect,
    /// The receiver's name for the port we are on, used in the commands. Default `COM1`.
    pub port_name: String,
    /// Position rate of the default set-up, Hz (1 to 20). Default 10.
    pub rate_hz: f64,
    /// Set-up commands to send instead of the defaults, one line each.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub commands: Option<Vec<String>>,
    /// Fewer satellites than this and a fix is at best degraded. Default 5.
    pub min_satellites: u32,
    /// Largest horizontal 1-sigma of a good fix, metres. Default 2.0.
    pub max_sigma_good_m: f64,
    /// Largest horizontal 1-sigma of a degraded fix, metres; beyond, the fix counts as none. Default 10.0.
    pub max_sigma_degraded_m: f64,
    /// Metres of 1-sigma per unit of HDOP for fixes without a reported sigma (NMEA without GST). Default 1.0.
    pub sigma_per_hdop_m: f64,
    /// No valid frame for this long and the receiver counts as lost, seconds. Default 2.0.
    pub silence_timeout_s: f64,
    /// How long to wait for the answer to each set-up command, seconds. Default 1.0.
    pub command_timeout_s: f64,
    /// Times an unanswered set-up command is sent again before it counts as unanswered (a receiver still starting
    /// up hears nothing). Default 3.
    pub command_retries: u32,
}

impl Default for GpsConfig {
    fn default() -> Self {
        GpsConfig {
            path: PathBuf::from("/dev/ttyUSB2"),
            baud: 115_200,
            setup: true,
            dialect: GpsDialect::Oem4,
            port_name: "COM1".into(),
            rate_hz: 10.0,
            commands: None,
            min_satellites: 5,
            max_sigma_good_m: 2.0,
            max_sigma_degraded_m: 10.0,
            sigma_per_hdop_m: 1.0,
            silence_timeout_s: 2.0,
            command_timeout_s: 1.0,
            command_retries: 3,
        }
    }
}

impl GpsConfig {
    /// The set-up commands: the configured ones, or the defaults for the dialect.
    pub fn setup_commands(&self) -> Result<Vec<Command>, String> {
        if let Some(lines) = &self.commands {
            return lines
                .iter()
                .map(|l| Command::parse(l).map_err(|e| format!("{l:?}: {e}")))
                .collect();
        }
        let port = Some(self.port_name.clone());
        let period = 1.0 / self.rate_hz.clamp(1.0, 20.0);
        let log = |message: &str| Command::Log {
            port: port.clone(),
            message: message.into(),
            trigger: Trigger::OnTime(period),
        };
        let mut out = vec![Command::UnlogAll { port: port.clone() }];
        match self.dialect {
            GpsDialect::Oem4 => out.extend([log("BESTPOSB"), log("BESTVELB")]),
            GpsDialect::Oem3 => out.push(log("POSB")),
        }
        out.extend([log("GPGGA"), log("GPRMC"), log("GPGST")]);
        Ok(out)
    }

    /// The section's problems in one line (`gps.key: problem; ...`), for a task started with an unchecked config.
    pub fn problems(&self) -> Option<String> {
        let mut check = Checker::default();
        self.validate(&mut check);
        let all: Vec<String> = check.problems().iter().map(|(k, m)| format!("gps.{k}: {m}")).collect();
        (!all.is_empty()).then(|| all.join("; "))
    }

    fn thresholds(&self) -> QualityThresholds {
        QualityThresholds {
            min_satellites: self.min_satellites,
            max_sigma_good: self.max_sigma_good_m,
            max_sigma_degraded: self.max_sigma_degraded_m,
            sigma_per_hdop: self.sigma_per_hdop_m,
        }
    }

    fn command_dialect(&self) -> Dialect {
        match self.dialect {
            GpsDialect::Oem4 => Dialect::Oem4,
            GpsDialect::Oem3 => Dialect::Oem3,
        }
    }

    /// A decoder with this config's thresholds.
    pub fn ingest(&self) -> GpsIngest {
        GpsIngest::new(self.thresholds(), self.command_dialect(), self.command_timeout_s)
    }
}

impl Validate for GpsConfig {
    fn validate(&self, check: &mut Checker) {
        check.require("path", !self.path.as_os_str().is_empty(), || "must not be empty".into());
        check.range("baud", self.baud, 50, 4_000_000, "baud");
        check.range("rate_hz", self.rate_hz, 1.0, 20.0, "Hz");
        check.range("min_satellites", self.min_satellites, 0, 64, "satellites");
        check.positive("max_sigma_good_m", self.max_sigma_good_m, "metres");
        check.positive("max_sigma_degraded_m", self.max_sigma_degraded_m, "metres");
        check.require(
            "max_sigma_good_m",
            self.max_sigma_good_m <= self.max_sigma_degraded_m,
            || {
                format!(
                    "{} must not exceed max_sigma_degraded_m ({})",
                    self.max_sigma_good_m, self.max_sigma_degraded_m
                )
            },
        );
        check.positive("sigma_per_hdop_m", self.sigma_per_hdop_m, "metres");
        check.positive("silence_timeout_s", self.silence_timeout_s, "seconds");
        check.positive("command_timeout_s", self.command_timeout_s, "seconds");
        check.require(
            "port_name",
            !self.port_name.is_empty() && self.port_name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_'),
            || format!("{:?} is not a receiver port name (COM1, USB1, ...)", self.port_name),
        );
        if let Err(e) = self.setup_commands() {
            check.require("commands", false, || e);
        }
    }
}

/// Why a session with the receiver ended.
#[derive(Debug)]
pub enum SessionEnd {
    /// Shutdown was requested.
    Cancelled,
    /// The port returned end of file (the device went away).
    Closed,
    /// A read or write failed.
    Io(std::io::Error),
    /// No valid frame within the silence timeout.
    Silent,
    /// The fusion task is gone.
    FusionGone,
}

/// Runs the GPS device until shutdown: open, set up, stream fixes, and on any loss reopen with backoff.
pub async fn run(config: GpsConfig, ctx: DeviceContext) {
    let path = config.path.display().to_string();
    let mut status = DeviceStatus::new(DeviceKind::Gps, path.clone());
    let mut backoff = Backoff::default();
    let mut connected_before = false;
    if let Some(e) = config.problems() {
        tracing::error!("gps: {e}; not starting");
        status.message = Some(e);
        ctx.status.send_replace(status);
        return;
    }
    loop {
        if ctx.cancel.is_cancelled() {
            return;
        }
        match open_serial(&config.path, config.baud) {
            Ok(port) => {
                status.state = DeviceState::Connecting;
                if connected_before {
                    status.reconnects += 1;
                }
                connected_before = true;
                ctx.status.send_replace(status.clone());
                // Fresh decoders for every connection; the recording says so, for replay.
                let mut ingest = config.ingest();
                let end = match ctx.start_session(DeviceKind::Gps, ctx.clock.now()).await {
                    Ok(()) => session(port, &config, &ctx, &mut ingest, &mut status).await,
                    Err(_) => SessionEnd::FusionGone,
                };
                match &end {
                    SessionEnd::Cancelled | SessionEnd::FusionGone => {
                        status.state = DeviceState::Lost;
                        ctx.status.send_replace(status);
                        return;
                    }
                    other => {
                        tracing::warn!("gps {path}: receiver lost ({other:?}); reconnecting");
                        status.message = Some(format!("lost: {other:?}"));
                    }
                }
                if ingest.fixes() > 0 {
                    backoff.reset();
                }
                status.state = DeviceState::Lost;
                ctx.status.send_replace(status.clone());
            }
            Err(e) => {
                if !e.is_missing() {
                    tracing::warn!("gps: {e}");
                }
                if status.state != DeviceState::Lost {
                    status.state = DeviceState::Absent;
                }
                status.message = Some(e.to_string());
                ctx.status.send_replace(status.clone());
            }
        }
        tokio::select! {
            _ = ctx.cancel.cancelled() => return,
            _ = tokio::time::sleep(backoff.next_delay()) => {}
        }
    }
}

/// One session on an open port (any byte stream, so tests can use an in-memory pipe): set-up, then fixes until the
/// receiver is lost or shutdown. Counters accumulate in `status` (the caller's, across sessions).
pub async fn session<S: AsyncRead + AsyncWrite + Unpin>(
    mut io: S,
    config: &GpsConfig,
    ctx: &DeviceContext,
    ingest: &mut GpsIngest,
    status: &mut DeviceStatus,
) -> SessionEnd {
    let base = (status.frames, status.rejects);
    let silence = Duration::from_secs_f64(config.silence_timeout_s.max(0.05));
    let mut buf = vec![0u8; 4096];
    let mut rate = RateMeter::default();
    let mut pending: std::collections::VecDeque<Command> = if config.setup {
        config.setup_commands().unwrap_or_default().into()
    } else {
        Default::default()
    };
    // Bytes read this session, for telling a stranger on the port.
    let mut bytes_in = 0u64;
    // Attempts of the command in flight (one at a time).
    let mut attempts = 0u32;
    let mut refused = Vec::new();
    let mut last_alive = tokio::time::Instant::now();
    let mut last_status = tokio::time::Instant::now();
    loop {
        // One command at a time: send the next once the previous one is answered.
        if ingest.commands_outstanding() == 0 {
            if let Some(c) = pending.pop_front() {
                attempts += 1;
                if let Err(e) = io.write_all(c.encode(config.command_dialect()).as_bytes()).await {
                    return SessionEnd::Io(e);
                }
                ingest.command_sent(c, ctx.clock.now());
                // The receiver is quiet while it is being set up: give it the command timeout too.
                last_alive = tokio::time::Instant::now();
            }
        }
        let wait = if ingest.commands_outstanding() > 0 {
            silence.min(Duration::from_secs_f64(config.command_timeout_s.max(0.01)))
        } else {
            silence
        };
        let deadline = last_alive + silence.max(wait);
        let read = tokio::select! {
            _ = ctx.cancel.cancelled() => return SessionEnd::Cancelled,
            r = tokio::time::timeout(wait, io.read(&mut buf)) => r,
        };
        let now = ctx.clock.now();
        // Bytes of this read (none when the read timed out), delivered with the fixes decoded from them.
        let mut read_len = 0;
        let events = match read {
            Err(_) => {
                let events = ingest.expire(now);
                if events.is_empty() && tokio::time::Instant::now() >= deadline {
                    return SessionEnd::Silent;
                }
                events
            }
            Ok(Ok(0)) => return SessionEnd::Closed,
            Ok(Err(e)) => return SessionEnd::Io(e),
            Ok(Ok(n)) => {
                read_len = n;
                bytes_in += n as u64;
                let frames_before = ingest.frames();
                let events = ingest.push(now, &buf[..n]);
                if ingest.frames() > frames_before {
                    last_alive = tokio::time::Instant::now();
                }
                events
            }
        };
        let mut fixes = Vec::new();
        for event in events {
            match event {
                GpsEvent::Fix(fix) => {
                    rate.add(fix.t);
                    if status.state != DeviceState::Connected {
                        status.state = DeviceState::Connected;
                        // A problem of an earlier session is over; refusals of this one stay.
                        status.message = (!refused.is_empty()).then(|| refused.join("; "));
                        tracing::info!("gps {}: receiving fixes", status.path);
                    }
                    status.last_frame = Some(fix.t);
                    fixes.push(Measurement::Gps(fix));
                }
                GpsEvent::Answer(command, outcome) => {
                    let line = command.encode(config.command_dialect());
                    if outcome == CommandOutcome::NoAnswer && attempts <= config.command_retries {
                        tracing::debug!(
                            "gps: no answer to `{}` (attempt {attempts}); sending it again",
                            line.trim()
                        );
                        pending.push_front(command);
                        continue;
                    }
                    attempts = 0;
                    match outcome {
                        CommandOutcome::Accepted => tracing::debug!("gps: {} accepted", line.trim()),
                        CommandOutcome::Rejected(why) => {
                            tracing::warn!("gps: receiver refused `{}`: {why}", line.trim());
                            refused.push(format!("`{}` refused: {why}", line.trim()));
                        }
                        CommandOutcome::NoAnswer => {
                            tracing::warn!("gps: no answer to `{}`", line.trim());
                            refused.push(format!("`{}` unanswered", line.trim()));
                        }
                    }
                    if pending.is_empty() && ingest.commands_outstanding() == 0 && !refused.is_empty() {
                        status.message = Some(refused.join("; "));
                    }
                }
            }
        }
        let delivered_fix = !fixes.is_empty();
        if ctx
            .deliver(DeviceKind::Gps, now, &buf[..read_len], fixes)
            .await
            .is_err()
        {
            return SessionEnd::FusionGone;
        }
        if delivered_fix {
            // Let the fusion task and the clients' writers turn the fix into a pose on the wire before this task
            // sets up its next read (the daemon runs on one thread; the read finds the port drained anyway).
            tokio::task::yield_now().await;
        }
        if last_status.elapsed() >= Duration::from_millis(200) || status.frames == base.0 {
            last_status = tokio::time::Instant::now();
            status.frames = base.0 + ingest.frames();
            status.rejects = base.1 + ingest.rejects();
            status.rate_hz = rate.hz();
            status.counts = ingest.counts();
            status.identity = ingest.identity().clone();
            if let Some(message) = wrong_device_message(bytes_in, ingest.frames(), "NovAtel or NMEA frame") {
                status.message = Some(message);
            }
            ctx.status.send_replace(status.clone());
        }
    }
}

/// Fix rate over the last few seconds.
#[derive(Debug, Default)]
struct RateMeter {
    times: std::collections::VecDeque<f64>,
}

impl RateMeter {
    const WINDOW: f64 = 3.0;

    fn add(&mut self, t: f64) {
        self.times.push_back(t);
        while self.times.front().is_some_and(|f| t - f > Self::WINDOW) {
            self.times.pop_front();
        }
    }

    fn hz(&self) -> f64 {
        match (self.times.front(), self.times.back()) {
            (Some(a), Some(b)) if b > a => (self.times.len() - 1) as f64 / (b - a),
            _ => 0.0,
        }
    }
}

#[cfg(test)]
mod tests;
