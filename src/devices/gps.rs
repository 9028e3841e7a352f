//! The GPS device task: a NovAtel receiver (OEM3 such as the paper's 3111RE, or OEM4 to OEM7), or any NMEA
//! receiver, on a serial port.
//!
//! It opens the port, optionally sets the receiver up (by default: everything off, then BESTPOS and BESTVEL in
//! binary at 10 Hz with NMEA GGA, RMC and GST as a fallback for receivers that refuse the binary logs), checks the
//! answer to every command and warns about each one refused, then hands every fix to the fusion task with a
//! quality verdict. A 0-byte read, an I/O error or silence (no valid frame for `silence_timeout_s`) marks the
//! receiver lost; the supervisor reopens it. The frame and reject counts are published as they change. The set-up is the sans-IO [`novatel::setup::Setup`]; decoding lives in
//! [`ingest::GpsIngest`], shared with replay.

pub mod ingest;

use std::future::Future;
use std::io;
use std::path::PathBuf;

use novatel::command::{Command, Dialect, Trigger};
use novatel::setup::{Setup, SetupConfig, SetupEvent};
use serde::{Deserialize, Serialize};
use tokio::io::{AsyncRead, AsyncWrite};

use crate::devices::port::{check_port, serial_opener};
use crate::devices::status::wrong_device_message;
use crate::devices::supervisor::{self, supervise, Counts, DeviceSession, Link, LinkError, SessionEnd};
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
    /// No valid frame for this long and the receiver counts as lost (as "no data yet" if it never sent a byte),
    /// seconds; until its first frame, each set-up command also gives it `command_timeout_s`. Default 2.0.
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

/// A configured set-up command that is no command.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{line:?}: {reason}")]
pub struct BadCommand {
    pub line: String,
    /// What the command parser says is wrong.
    pub reason: String,
}

impl GpsConfig {
    /// The set-up commands: the configured ones, or the defaults for the dialect.
    pub fn setup_commands(&self) -> Result<Vec<Command>, BadCommand> {
        if let Some(lines) = &self.commands {
            return lines
                .iter()
                .map(|l| {
                    Command::parse(l).map_err(|reason| BadCommand {
                        line: l.clone(),
                        reason,
                    })
                })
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
        GpsIngest::new(self.thresholds())
    }
}

impl Validate for GpsConfig {
    fn validate(&self, check: &mut Checker) {
        check_port(check, &self.path, self.baud, 50);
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
            check.require("commands", false, || e.to_string());
        }
    }
}

/// Runs the GPS device until shutdown: open, set up, stream fixes, and on any loss reopen with backoff.
pub async fn run(config: GpsConfig, ctx: DeviceContext) {
    let open = serial_opener(config.path.clone(), config.baud);
    run_with(config, ctx, open).await
}

/// [`run`] over whatever `open` opens (the serial port, an in-memory pipe in tests). A `NotFound` error means the
/// receiver is absent.
pub async fn run_with<S, O, F>(config: GpsConfig, ctx: DeviceContext, open: O)
where
    S: AsyncRead + AsyncWrite + Unpin,
    O: FnMut() -> F,
    F: Future<Output = io::Result<S>>,
{
    supervise(&ctx, config.problems(), open, &mut Gps { config: &config }).await
}

/// The receiver's side of the supervised task.
struct Gps<'a> {
    config: &'a GpsConfig,
}

impl<S: AsyncRead + AsyncWrite + Unpin> DeviceSession<S> for Gps<'_> {
    type Lost = LinkError;
    const KIND: DeviceKind = DeviceKind::Gps;
    const FRESH_DECODERS: bool = true;

    /// One session on an open port (any byte stream, so tests can use an in-memory pipe): set-up (the sans-IO
    /// [`Setup`]), then fixes until the receiver is lost or shutdown.
    async fn run_session(&mut self, mut io: S, link: &mut Link<'_>) -> SessionEnd<LinkError> {
        let config = self.config;
        let silence = config.silence_timeout_s.max(0.05);
        let mut ingest = config.ingest();
        let mut buf = vec![0u8; 4096];
        let commands = if config.setup {
            config.setup_commands().unwrap_or_default()
        } else {
            Vec::new()
        };
        let dialect = config.command_dialect();
        let setup_config = SetupConfig {
            dialect,
            answer_timeout: config.command_timeout_s,
            retries: config.command_retries,
        };
        let mut setup = Setup::new(commands, setup_config);
        let line = |c: &Command| c.encode(dialect).trim().to_string();
        // Bytes read this session, for telling a stranger on the port.
        let mut bytes_in = 0u64;
        let mut refused = Vec::new();
        let mut last_alive = link.now();
        let mut published = None;
        loop {
            if let Some(command) = setup.poll_transmit(link.now()) {
                if let Err(e) = supervisor::write(&mut io, command.as_bytes()).await {
                    return SessionEnd::Lost(e);
                }
                // A receiver still starting up hears nothing and says nothing: until its first frame, each command
                // gives it the command timeout too. Once it has talked, only its frames keep it alive, so one that
                // stops while commands are still being sent again is lost after the silence timeout all the same.
                if ingest.frames() == 0 {
                    last_alive = link.now();
                }
            }
            let wait = if setup.is_waiting() {
                silence.min(config.command_timeout_s.max(0.01))
            } else {
                silence
            };
            let read = link.read(&mut io, &mut buf, Some(link.now() + wait)).await;
            let now = link.now();
            // Bytes of this read (none when the read timed out), delivered with the fixes decoded from them.
            let mut read_len = 0;
            let events = match read {
                Err(end) => return end,
                Ok(None) => {
                    if setup.poll_timeout().is_some_and(|t| t <= now) {
                        setup.handle_timeout(now);
                    }
                    if now >= last_alive + silence {
                        // Not a byte this session: nothing was lost, the receiver has not spoken yet.
                        let reason = if bytes_in == 0 {
                            LinkError::NoData(silence)
                        } else {
                            LinkError::Silent(silence)
                        };
                        return SessionEnd::Lost(reason);
                    }
                    Vec::new()
                }
                Ok(Some(n)) => {
                    read_len = n;
                    bytes_in += n as u64;
                    let frames_before = ingest.frames();
                    let events = ingest.push(now, &buf[..n]);
                    if ingest.frames() > frames_before {
                        last_alive = now;
                    }
                    setup.handle_timeout(now);
                    events
                }
            };
            let mut fixes = Vec::new();
            for event in events {
                match event {
                    GpsEvent::Fix(fix) => {
                        link.frame_at(fix.t);
                        if !link.is_connected() {
                            // A problem of an earlier session is over; refusals of this one stay.
                            let message = (!refused.is_empty()).then(|| refused.join("; "));
                            link.connected(|s| s.message = message);
                            tracing::info!("gps {}: receiving fixes", config.path.display());
                        }
                        fixes.push(Measurement::Gps(fix));
                    }
                    GpsEvent::Answer(message) => setup.handle_message(&message, now),
                }
            }
            let mut answered = false;
            while let Some(event) = setup.poll_event() {
                match event {
                    SetupEvent::Resending { command, attempt } => {
                        tracing::debug!(
                            "gps: no answer to `{}` (attempt {attempt}); sending it again",
                            line(&command)
                        );
                    }
                    SetupEvent::Accepted(command) => tracing::debug!("gps: {} accepted", line(&command)),
                    SetupEvent::Refused { command, reason } => {
                        tracing::warn!("gps: receiver refused `{}`: {reason}", line(&command));
                        refused.push(format!("`{}` refused: {reason}", line(&command)));
                        answered = true;
                    }
                    SetupEvent::Unanswered(command) => {
                        tracing::warn!("gps: no answer to `{}`", line(&command));
                        refused.push(format!("`{}` unanswered", line(&command)));
                        answered = true;
                    }
                }
            }
            if answered && setup.is_finished() {
                let message = refused.join("; ");
                link.ctx.status.send_modify(|s| s.message = Some(message));
            }
            // The fusion task turns a fix into a pose as soon as this task waits for its next read, which costs no
            // system call (the port knows it is drained), so nothing here yields to it first.
            if link.deliver(now, &buf[..read_len], fixes).await.is_err() {
                return SessionEnd::Shutdown;
            }
            // Published whenever they change, so `?STATUS;` always has the true counts, also once the port goes
            // quiet (the watch only wakes the fusion task when a device's state changes).
            let counts = Counts {
                frames: ingest.frames(),
                rejects: ingest.rejects(),
                lost: 0,
            };
            let stranger = wrong_device_message(bytes_in, ingest.frames(), "NovAtel or NMEA frame");
            if published != Some(counts) || stranger.is_some() && read_len > 0 {
                published = Some(counts);
                link.publish(counts, |s| {
                    ingest.update_counts(&mut s.counts);
                    if s.identity != *ingest.identity() {
                        s.identity = ingest.identity().clone();
                    }
                    if stranger.is_some() {
                        s.message = stranger;
                    }
                });
            }
        }
    }
}

#[cfg(test)]
mod tests;
