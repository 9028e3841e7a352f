//! One connection to the board, from an open port to its loss or the daemon's shutdown: the set-up, then streaming.

use super::ingest::{GyroIngest, IngestEvent};
use super::GyroConfig;
use crate::devices::supervisor::{self, Counts, DeviceSession, Link, LinkError, SessionEnd};
use crate::devices::DeviceKind;
use crate::measurement::{Measurement, Seconds};
use gyro_adc::{Command, Identity, Setup, SetupConfig, SetupError, SetupEvent};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite};

/// How long the goodbye (STOP) may take at shutdown.
const GOODBYE_TIMEOUT: Duration = Duration::from_millis(200);

/// Why a connection to the board was lost.
#[derive(Debug, thiserror::Error)]
pub enum GyroLost {
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The set-up failed: no reply, or a setting the board refused.
    #[error(transparent)]
    Setup(#[from] SetupError),
}

/// The gyro's side of the supervised task.
pub(super) struct Gyro<'a> {
    config: &'a GyroConfig,
}

impl<'a> Gyro<'a> {
    pub(super) fn new(config: &'a GyroConfig) -> Self {
        Gyro { config }
    }
}

impl<S: AsyncRead + AsyncWrite + Unpin> DeviceSession<S> for Gyro<'_> {
    type Lost = GyroLost;
    const KIND: DeviceKind = DeviceKind::Gyro;
    // The board may have been reset between connections: a fresh decoder and board clock each time.
    const FRESH_DECODERS: bool = true;

    /// One connection on an open stream: set-up, then streaming until loss or shutdown.
    async fn run_session(&mut self, io: S, link: &mut Link<'_>) -> SessionEnd<GyroLost> {
        let config = self.config;
        let mut session = Session {
            io,
            config,
            ingest: GyroIngest::new(config.conversion, config.channel),
            events: Vec::new(),
            buf: vec![0u8; 4096],
            bad_lines_logged: 0,
        };
        let end = match session.set_up(link).await {
            Ok(identity) => {
                session.publish_identity(link, &identity);
                session.stream(link).await
            }
            Err(end) => end,
        };
        if matches!(end, SessionEnd::Shutdown) {
            session.say_goodbye().await;
        }
        end
    }
}

/// The setup's clock: daemon time as a duration.
fn time(t: Seconds) -> Duration {
    Duration::from_secs_f64(t.max(0.0))
}

struct Session<'a, S> {
    io: S,
    config: &'a GyroConfig,
    ingest: GyroIngest,
    events: Vec<IngestEvent>,
    buf: Vec<u8>,
    bad_lines_logged: u32,
}

impl<S: AsyncRead + AsyncWrite + Unpin> Session<'_, S> {
    /// Runs [`Setup`]: writes its commands, hands it the replies read and its wake-ups, until it ends.
    async fn set_up(&mut self, link: &Link<'_>) -> Result<Identity, SessionEnd<GyroLost>> {
        let config = SetupConfig {
            rate_hz: self.config.rate_hz,
            channels: self.config.channels,
            reply_timeout: Duration::from_secs_f64(self.config.reply_timeout_s),
            retries: self.config.retries,
        };
        let mut setup = Setup::new(config, time(link.now()));
        loop {
            while let Some(event) = setup.poll_event() {
                match event {
                    SetupEvent::Resending { command, attempt } => {
                        tracing::debug!(device = "gyro", "no reply to `{command}`, attempt {attempt}");
                    }
                    SetupEvent::Starting => self.ingest.forget_sequence(),
                    SetupEvent::Done(identity) => return Ok(identity),
                    SetupEvent::Failed(e) => return Err(SessionEnd::Lost(e.into())),
                }
            }
            while let Some(command) = setup.poll_transmit() {
                if let Err(e) = supervisor::write(&mut self.io, &command.to_bytes()).await {
                    return Err(SessionEnd::Lost(e.into()));
                }
            }
            let until = setup.poll_timeout().map(|t| t.as_secs_f64());
            let Some(n) = link
                .read(&mut self.io, &mut self.buf, until)
                .await
                .map_err(SessionEnd::widen)?
            else {
                setup.handle_timeout(time(link.now()));
                continue;
            };
            let t = link.now();
            self.decode(n, t);
            // Set-up replies are no measurements, but a recording holds every byte.
            link.deliver(t, &self.buf[..n], Vec::new()).await?;
            for event in std::mem::take(&mut self.events) {
                if let IngestEvent::Reply(reply) = event {
                    setup.handle_reply(reply, time(t));
                }
            }
        }
    }

    fn publish_identity(&self, link: &mut Link<'_>, id: &Identity) {
        let c = &self.config.conversion;
        let vref_mv = (c.vref_v * 1000.0).round() as u32;
        let mismatch = (id.bits != c.bits || id.vref_mv != vref_mv).then(|| {
            format!(
                "board reports a {}-bit ADC on {} mV but the conversion is configured for {} bits on {} mV",
                id.bits, id.vref_mv, c.bits, vref_mv
            )
        });
        tracing::info!(
            device = "gyro",
            model = %id.model,
            bits = id.bits,
            vref_mv = id.vref_mv,
            channels = id.channels,
            "ADC board identified, streaming at {} Hz",
            self.config.rate_hz
        );
        if let Some(m) = &mismatch {
            tracing::warn!(device = "gyro", "{m}");
        }
        link.connected(|s| {
            s.identity.clear();
            s.identity.insert("model".into(), id.model.clone());
            s.identity.insert("bits".into(), id.bits.to_string());
            s.identity.insert("vref_mv".into(), id.vref_mv.to_string());
            s.identity.insert("channels".into(), id.channels.to_string());
            s.message = mismatch;
        });
    }

    async fn stream(&mut self, link: &mut Link<'_>) -> SessionEnd<GyroLost> {
        let silence = self.config.silence_timeout_s;
        let mut silent_at = link.now() + silence;
        let mut reported_overruns = 0;
        let mut next_overrun_warning = 1;
        loop {
            let n = match link.read(&mut self.io, &mut self.buf, Some(silent_at)).await {
                Ok(Some(n)) => n,
                Ok(None) => return SessionEnd::Lost(LinkError::Silent(silence).into()),
                Err(end) => return end.widen(),
            };
            let t = link.now();
            self.decode(n, t);
            let mut rates = Vec::new();
            for event in std::mem::take(&mut self.events) {
                match event {
                    IngestEvent::Rate(rate) => {
                        link.frame_at(rate.t);
                        rates.push(Measurement::Gyro(rate));
                    }
                    IngestEvent::Reply(r) => tracing::debug!(device = "gyro", "unexpected reply `{r}` while streaming"),
                    IngestEvent::BadLine(_) => {}
                }
            }
            let sampled = !rates.is_empty();
            if link.deliver(t, &self.buf[..n], rates).await.is_err() {
                return SessionEnd::Shutdown;
            }
            if sampled {
                silent_at = link.now() + silence;
            }
            let overruns = self.ingest.decoder_stats().overruns;
            let overran = (overruns > reported_overruns).then(|| {
                reported_overruns = overruns;
                let m = format!("the board overran {overruns} times this connection (samples skipped: rate too high?)");
                // A board that keeps overrunning would flood the log: 1st, 2nd, 4th, 8th... time only.
                if overruns >= next_overrun_warning {
                    next_overrun_warning = overruns * 2;
                    tracing::warn!(device = "gyro", "{m}");
                }
                m
            });
            let counts = Counts {
                frames: self.ingest.frames(),
                rejects: self.ingest.rejects(),
                lost: self.ingest.lost(),
            };
            link.publish(counts, |s| {
                if overran.is_some() {
                    s.message = overran;
                }
            });
        }
    }

    /// Best effort on shutdown: leave the board quiet for the next client.
    async fn say_goodbye(&mut self) {
        let _ = tokio::time::timeout(
            GOODBYE_TIMEOUT,
            supervisor::write(&mut self.io, &Command::Stop.to_bytes()),
        )
        .await;
    }

    fn decode(&mut self, n: usize, t: Seconds) {
        self.events.clear();
        self.ingest.push(t, &self.buf[..n], &mut self.events);
        for event in &self.events {
            if let IngestEvent::BadLine(line) = event {
                // Noise on the line can produce many; the count is in the status, the log shows the first few.
                if self.bad_lines_logged < 5 {
                    self.bad_lines_logged += 1;
                    tracing::warn!(device = "gyro", "unexpected line from the board: {line:?}");
                }
            }
        }
    }
}
