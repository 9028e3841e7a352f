//! The gyro's device task: the serial ADC board carrying the QRS14 (protocol: the `gyro_adc` crate docs).
//!
//! Per connection: `STOP` (the board may still be streaming from a previous run), `ID?` (identity into the status),
//! `RATE`, `CH`, `START`, each reply checked, each command retried on timeout; then every frame becomes one raw
//! yaw-rate [`Measurement::Gyro`] (bias not removed: the estimator owns it), timed on the daemon clock through the
//! board clock. A 0-byte read, an I/O error or no frame for `silence_timeout_s` means the board is lost: the task
//! reopens with backoff.
//!
//! The per-chunk decoding is [`GyroIngest`], pure and clock-free, so replaying a raw recording gives the very
//! samples the live task produced.

use crate::devices::backoff::Backoff;
use crate::devices::port::{open_serial, OpenError};
use crate::devices::status::DeviceState;
use crate::devices::{DeviceContext, DeviceKind};
use crate::measurement::{GyroRate, GyroSource, Measurement, Seconds};
use crate::validation::{Checker, Validate};
use gyro_adc::command::RATE_RANGE_HZ;
use gyro_adc::{BoardClock, Command, Conversion, Decoder, DecoderStats, Event, Identity, Reply, MAX_CHANNELS};
use serde::{Deserialize, Serialize};
use std::future::Future;
use std::path::PathBuf;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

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
        check.require("path", !self.path.as_os_str().is_empty(), || "must not be empty".into());
        check.range("baud", self.baud, 50, 4_000_000, "baud");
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

/// What one chunk of board bytes yields.
#[derive(Clone, Debug, PartialEq)]
pub enum IngestEvent {
    Rate(GyroRate),
    Reply(Reply),
    /// A text line that is no reply (logged by the task, counted as a reject).
    BadLine(String),
}

/// Bytes from the board to yaw-rate samples: decoding, board-clock timing and conversion, with no I/O and no clock
/// (the receipt time is passed in), shared by the live task and the replay of raw recordings.
#[derive(Clone, Debug)]
pub struct GyroIngest {
    decoder: Decoder,
    clock: BoardClock,
    conversion: Conversion,
    channel: usize,
    missing_channel: u64,
    events: Vec<Event>,
}

impl GyroIngest {
    pub fn new(conversion: Conversion, channel: u8) -> Self {
        GyroIngest {
            decoder: Decoder::new(),
            clock: BoardClock::default(),
            conversion,
            channel: usize::from(channel),
            missing_channel: 0,
            events: Vec::new(),
        }
    }

    /// Decodes one chunk read at daemon time `t`; its samples, replies and bad lines are appended to `out`.
    pub fn push(&mut self, t: Seconds, bytes: &[u8], out: &mut Vec<IngestEvent>) {
        self.events.clear();
        self.decoder.push(bytes, &mut self.events);
        for event in self.events.drain(..) {
            match event {
                Event::Frame { frame, .. } => {
                    let sample_t = self.clock.map(frame.board_time_us, t);
                    let Some(counts) = frame.channel(self.channel) else {
                        self.missing_channel += 1;
                        continue;
                    };
                    let reading = self.conversion.reading(counts);
                    // The frame's flag covers all its channels, so it speaks for the gyro only when alone.
                    let flagged = frame.samples().len() == 1 && frame.flags.saturated();
                    out.push(IngestEvent::Rate(GyroRate {
                        t: sample_t,
                        rate: reading.dps,
                        saturated: reading.saturated || flagged,
                        source: GyroSource::Adc,
                    }));
                }
                Event::Reply(r) => out.push(IngestEvent::Reply(r)),
                Event::BadLine(l) => out.push(IngestEvent::BadLine(l)),
            }
        }
    }

    /// The board restarts its sequence numbers at `START`.
    pub fn forget_sequence(&mut self) {
        self.decoder.forget_sequence();
    }

    pub fn decoder_stats(&self) -> DecoderStats {
        self.decoder.stats()
    }

    /// Frames accepted.
    pub fn frames(&self) -> u64 {
        self.decoder.stats().frames
    }

    /// Frames and lines rejected, including frames without the configured channel.
    pub fn rejects(&self) -> u64 {
        self.decoder.stats().rejects() + self.missing_channel
    }

    /// Frames the sequence numbers show lost.
    pub fn lost(&self) -> u64 {
        self.decoder.stats().lost_frames
    }

    /// Host seconds per board second, as estimated (diagnostics).
    pub fn host_per_board(&self) -> f64 {
        self.clock.host_per_board()
    }
}

/// Why a connection ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SessionEnd {
    /// Shutdown (cancelled, or the estimator is gone).
    Shutdown,
    /// The board vanished, stopped answering, or went silent.
    Lost(String),
    /// The board refused a set-up command (a configuration the board cannot do).
    Refused(String),
}

/// Counters carried across connections, so the status reports totals since start.
#[derive(Clone, Copy, Debug, Default)]
struct Totals {
    frames: u64,
    rejects: u64,
    lost: u64,
    sessions_streamed: u64,
}

/// The task: opens the configured port, runs connections, reconnects with backoff until cancelled.
pub async fn run(config: GyroConfig, ctx: DeviceContext) {
    let open_config = config.clone();
    run_with(config, ctx, move || {
        let (path, baud) = (open_config.path.clone(), open_config.baud);
        async move { open_serial(&path, baud) }
    })
    .await
}

/// [`run`] with the port opener as a parameter, so tests can hand it in-memory streams.
async fn run_with<S, F, Fut>(config: GyroConfig, ctx: DeviceContext, mut open: F)
where
    S: AsyncRead + AsyncWrite + Unpin,
    F: FnMut() -> Fut,
    Fut: Future<Output = Result<S, OpenError>>,
{
    ctx.status.send_modify(|s| s.path = config.path.display().to_string());
    if let Some(e) = config.problems() {
        tracing::error!(device = "gyro", "{e}");
        ctx.status.send_modify(|s| {
            s.state = DeviceState::Disabled;
            s.message = Some(e);
        });
        return;
    }
    let mut backoff = Backoff::default();
    let mut totals = Totals::default();
    while !ctx.cancel.is_cancelled() {
        match open().await {
            Ok(port) => {
                let streamed_before = totals.sessions_streamed;
                let end = run_session(port, &config, &ctx, &mut totals).await;
                if totals.sessions_streamed > streamed_before {
                    backoff.reset();
                }
                let message = match end {
                    SessionEnd::Shutdown => return,
                    SessionEnd::Lost(m) => m,
                    SessionEnd::Refused(m) => m,
                };
                tracing::warn!(device = "gyro", "{message}; reconnecting");
                // A board that never streamed was not lost: it is still being connected to.
                let ever_streamed = totals.sessions_streamed > 0;
                ctx.status.send_modify(|s| {
                    s.state = if ever_streamed {
                        DeviceState::Lost
                    } else {
                        DeviceState::Connecting
                    };
                    s.message = Some(message);
                    s.rate_hz = 0.0;
                });
            }
            Err(e) => {
                if e.is_missing() {
                    tracing::debug!(device = "gyro", "{e}");
                } else {
                    tracing::warn!(device = "gyro", "{e}");
                }
                ctx.status.send_modify(|s| {
                    if s.state != DeviceState::Lost {
                        s.state = DeviceState::Absent;
                    }
                    s.message = Some(e.to_string());
                });
            }
        }
        tokio::select! {
            _ = ctx.cancel.cancelled() => return,
            _ = tokio::time::sleep(backoff.next_delay()) => {}
        }
    }
}

/// The daemon time now. Read through tokio's clock, which is the system's monotonic clock in the daemon and the
/// simulated one in tests that pause time, so in-process tests can run minutes of board time in a moment.
fn now(ctx: &DeviceContext) -> Seconds {
    ctx.clock.at(tokio::time::Instant::now().into_std())
}

enum Read {
    Data(usize, Seconds),
    Timeout,
    End(SessionEnd),
}

struct Session<'a, S> {
    io: S,
    config: &'a GyroConfig,
    ctx: &'a DeviceContext,
    ingest: GyroIngest,
    events: Vec<IngestEvent>,
    buf: Vec<u8>,
    bad_lines_logged: u32,
}

/// One connection on an open stream: set-up, then streaming until loss or shutdown. Counts into `totals`.
async fn run_session<S>(io: S, config: &GyroConfig, ctx: &DeviceContext, totals: &mut Totals) -> SessionEnd
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    ctx.status.send_modify(|s| {
        s.state = DeviceState::Connecting;
        s.message = None;
    });
    // Fresh decoders and board clock for every connection (the board may have been reset); the recording says so.
    if ctx.start_session(DeviceKind::Gyro, ctx.clock.now()).await.is_err() {
        return SessionEnd::Shutdown;
    }
    let mut session = Session {
        io,
        config,
        ctx,
        ingest: GyroIngest::new(config.conversion, config.channel),
        events: Vec::new(),
        buf: vec![0u8; 4096],
        bad_lines_logged: 0,
    };
    let end = match session.set_up().await {
        Ok(identity) => {
            totals.sessions_streamed += 1;
            session.publish_identity(&identity, totals.sessions_streamed > 1);
            session.stream(totals).await
        }
        Err(end) => end,
    };
    totals.frames += session.ingest.frames();
    totals.rejects += session.ingest.rejects();
    totals.lost += session.ingest.lost();
    if end == SessionEnd::Shutdown {
        session.say_goodbye().await;
    }
    end
}

impl<S: AsyncRead + AsyncWrite + Unpin> Session<'_, S> {
    async fn set_up(&mut self) -> Result<Identity, SessionEnd> {
        self.command(Command::Stop).await?;
        let identity = match self.command(Command::Identify).await? {
            Reply::Identity(id) => id,
            other => return Err(SessionEnd::Lost(format!("`ID?` answered with `{other}`"))),
        };
        self.command(Command::SetRate(self.config.rate_hz)).await?;
        self.command(Command::SetChannels(self.config.channels)).await?;
        // Frames of the new stream restart at sequence 0; nothing of the old stream follows the STOP's reply.
        self.ingest.forget_sequence();
        self.command(Command::Start).await?;
        Ok(identity)
    }

    fn publish_identity(&self, id: &Identity, reconnect: bool) {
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
        self.ctx.status.send_modify(|s| {
            s.state = DeviceState::Connected;
            s.identity.clear();
            s.identity.insert("model".into(), id.model.clone());
            s.identity.insert("bits".into(), id.bits.to_string());
            s.identity.insert("vref_mv".into(), id.vref_mv.to_string());
            s.identity.insert("channels".into(), id.channels.to_string());
            if reconnect {
                s.reconnects += 1;
            }
            s.message = mismatch;
        });
    }

    /// Sends `cmd` and waits for its reply, resending on timeout. `ERR` ends the connection as refused; replies of
    /// the wrong kind (late answers to an earlier attempt) are skipped.
    async fn command(&mut self, cmd: Command) -> Result<Reply, SessionEnd> {
        let timeout = Duration::from_secs_f64(self.config.reply_timeout_s);
        for attempt in 0..=self.config.retries {
            if attempt > 0 {
                tracing::debug!(device = "gyro", "no reply to `{cmd}`, attempt {}", attempt + 1);
            }
            if let Err(e) = self.io.write_all(&cmd.to_bytes()).await {
                return Err(SessionEnd::Lost(format!("writing `{cmd}`: {e}")));
            }
            let deadline = tokio::time::Instant::now() + timeout;
            loop {
                match self.read(deadline).await {
                    Read::Data(n, t) => {
                        self.decode(n, t);
                        // Set-up replies are no measurements, but a recording holds every byte.
                        if self
                            .ctx
                            .deliver(DeviceKind::Gyro, t, &self.buf[..n], Vec::new())
                            .await
                            .is_err()
                        {
                            return Err(SessionEnd::Shutdown);
                        }
                        for event in std::mem::take(&mut self.events) {
                            if let IngestEvent::Reply(reply) = event {
                                match (&cmd, reply) {
                                    (_, Reply::Err(reason)) => {
                                        return Err(SessionEnd::Refused(format!("board refused `{cmd}`: {reason}")));
                                    }
                                    (Command::Identify, r @ Reply::Identity(_)) => return Ok(r),
                                    (Command::Identify, _) | (_, Reply::Identity(_)) => {}
                                    (_, r @ Reply::Ok) => return Ok(r),
                                }
                            }
                        }
                    }
                    Read::Timeout => break,
                    Read::End(end) => return Err(end),
                }
            }
        }
        Err(SessionEnd::Lost(format!(
            "no reply to `{cmd}` after {} attempts of {} s",
            self.config.retries + 1,
            self.config.reply_timeout_s
        )))
    }

    async fn stream(&mut self, totals: &Totals) -> SessionEnd {
        let silence = Duration::from_secs_f64(self.config.silence_timeout_s);
        let mut deadline = tokio::time::Instant::now() + silence;
        let mut rate_window: Option<(Seconds, u64)> = None;
        let mut reported_overruns = 0;
        let mut next_overrun_warning = 1;
        loop {
            let (n, t) = match self.read(deadline).await {
                Read::Data(n, t) => (n, t),
                Read::Timeout => {
                    return SessionEnd::Lost(format!("no frame for {} s", self.config.silence_timeout_s));
                }
                Read::End(end) => return end,
            };
            self.decode(n, t);
            let mut last_sample = None;
            let mut rates = Vec::new();
            for event in std::mem::take(&mut self.events) {
                match event {
                    IngestEvent::Rate(rate) => {
                        last_sample = Some(rate.t);
                        rates.push(Measurement::Gyro(rate));
                    }
                    IngestEvent::Reply(r) => tracing::debug!(device = "gyro", "unexpected reply `{r}` while streaming"),
                    IngestEvent::BadLine(_) => {}
                }
            }
            if self
                .ctx
                .deliver(DeviceKind::Gyro, t, &self.buf[..n], rates)
                .await
                .is_err()
            {
                return SessionEnd::Shutdown;
            }
            if last_sample.is_some() {
                deadline = tokio::time::Instant::now() + silence;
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
            let frames = self.ingest.frames();
            let window = *rate_window.get_or_insert((t, frames));
            let measured_rate = (t - window.0 >= 2.0).then(|| {
                rate_window = Some((t, frames));
                (frames - window.1) as f64 / (t - window.0)
            });
            self.ctx.status.send_modify(|s| {
                s.frames = totals.frames + frames;
                s.rejects = totals.rejects + self.ingest.rejects();
                s.lost = totals.lost + self.ingest.lost();
                if last_sample.is_some() {
                    s.last_frame = last_sample;
                }
                if let Some(r) = measured_rate {
                    s.rate_hz = r;
                }
                if overran.is_some() {
                    s.message = overran;
                }
            });
        }
    }

    /// Best effort on shutdown: leave the board quiet for the next client.
    async fn say_goodbye(&mut self) {
        let _ = tokio::time::timeout(Duration::from_millis(200), self.io.write_all(&Command::Stop.to_bytes())).await;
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

    async fn read(&mut self, deadline: tokio::time::Instant) -> Read {
        tokio::select! {
            _ = self.ctx.cancel.cancelled() => Read::End(SessionEnd::Shutdown),
            _ = tokio::time::sleep_until(deadline) => Read::Timeout,
            r = self.io.read(&mut self.buf) => match r {
                Ok(0) => Read::End(SessionEnd::Lost("the port closed (0-byte read)".into())),
                Ok(n) => Read::Data(n, now(self.ctx)),
                Err(e) => Read::End(SessionEnd::Lost(format!("reading: {e}"))),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::Clock;
    use crate::devices::status::DeviceStatus;
    use crate::devices::DeviceKind;
    use hil_tests::emu::gyro_board::{GyroBoard, GyroBoardParams};
    use hil_tests::emu::gyro_serve::serve_gyro_board;
    use hil_tests::emu::line::{LineFaultInjector, SharedLineFaults};
    use locd_types::Truth;
    use std::sync::{Arc, Mutex};
    use tokio::sync::{mpsc, watch};
    use tokio::time::Instant;
    use tokio_util::sync::CancellationToken;

    struct Rig {
        ctx: DeviceContext,
        measurements: mpsc::Receiver<Measurement>,
        recorded: mpsc::UnboundedReceiver<crate::recorder::RecordedChunk>,
        status: watch::Receiver<DeviceStatus>,
        cancel: CancellationToken,
    }

    fn rig(clock: Clock) -> Rig {
        let (tx, batches) = mpsc::channel(1024);
        let (measurements, recorded) = crate::devices::split_batches(batches);
        let (status_tx, status) = watch::channel(DeviceStatus::new(DeviceKind::Gyro, ""));
        let cancel = CancellationToken::new();
        let ctx = DeviceContext {
            clock,
            measurements: tx,
            status: status_tx,
            record: false,
            cancel: cancel.clone(),
        };
        Rig {
            ctx,
            measurements,
            recorded,
            status,
            cancel,
        }
    }

    /// Simulated time: minutes of board time run in a moment. The daemon clock is made before the runtime, so
    /// tokio's paused clock never reads before the daemon's start.
    fn paused_runtime() -> tokio::runtime::Runtime {
        tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .start_paused(true)
            .build()
            .unwrap()
    }

    fn at_rest(t: f64) -> Truth {
        Truth { t, ..Truth::default() }
    }

    type ServedBoard = (Arc<Mutex<GyroBoard>>, tokio::task::JoinHandle<()>);

    /// A board served on one end of an in-memory pipe, through a line-fault injector; the other end is the
    /// driver's port.
    fn board_on_faulty_pipe(
        params: GyroBoardParams,
    ) -> (
        tokio::io::DuplexStream,
        Arc<Mutex<GyroBoard>>,
        SharedLineFaults,
        tokio::task::JoinHandle<()>,
    ) {
        let (driver_end, board_end) = tokio::io::duplex(4096);
        let board = Arc::new(Mutex::new(GyroBoard::new(params)));
        let line = LineFaultInjector::shared(9);
        let (served, faults) = (board.clone(), line.clone());
        let task = tokio::spawn(async move {
            let _ = serve_gyro_board(board_end, served, faults, Instant::now(), at_rest).await;
        });
        (driver_end, board, line, task)
    }

    /// [`board_on_faulty_pipe`] for tests that need no line faults.
    fn board_on_pipe(
        params: GyroBoardParams,
    ) -> (
        tokio::io::DuplexStream,
        Arc<Mutex<GyroBoard>>,
        tokio::task::JoinHandle<()>,
    ) {
        let (port, board, _, task) = board_on_faulty_pipe(params);
        (port, board, task)
    }

    fn gyro(m: Measurement) -> GyroRate {
        match m {
            Measurement::Gyro(g) => g,
            other => panic!("not a gyro sample: {other:?}"),
        }
    }

    #[test]
    fn streams_100_hz_for_a_minute_with_none_lost() {
        let clock = Clock::new();
        paused_runtime().block_on(async {
            let (port, board, _board_task) = board_on_pipe(GyroBoardParams::default());
            let mut rig = rig(clock);
            let ctx = rig.ctx;
            let session = tokio::spawn(async move {
                let mut totals = Totals::default();
                let end = run_session(port, &GyroConfig::default(), &ctx, &mut totals).await;
                (end, totals)
            });
            let mut samples = Vec::new();
            while let Some(m) = rig.measurements.recv().await {
                let g = gyro(m);
                if samples.first().is_some_and(|f: &GyroRate| g.t - f.t >= 60.0) {
                    break;
                }
                samples.push(g);
            }
            let status = rig.status.borrow().clone();
            rig.cancel.cancel();
            let (end, totals) = session.await.unwrap();
            assert_eq!(end, SessionEnd::Shutdown);
            assert!(
                !board.lock().unwrap().is_streaming(),
                "the driver stops the board at shutdown"
            );

            // The board's crystal is 40 ppm fast: 6000.24 samples in 60 s of daemon time.
            assert!((6000..=6001).contains(&samples.len()), "{} samples", samples.len());
            assert_eq!(status.state, DeviceState::Connected);
            assert_eq!(
                status.identity.get("model").map(String::as_str),
                Some("locd-emu QRS14 ADC12")
            );
            assert_eq!(status.identity.get("bits").map(String::as_str), Some("12"));
            assert_eq!((status.lost, status.rejects), (0, 0));
            assert!(status.frames >= 6000);
            assert!((status.rate_hz - 100.0).abs() < 1.0, "rate {}", status.rate_hz);
            assert_eq!((totals.lost, totals.rejects), (0, 0));

            // Times follow the board's sample clock, not the jittered arrivals (up to several ms late).
            let expected = 0.01 / (1.0 + 40e-6);
            let spacing: Vec<f64> = samples.windows(2).map(|w| w[1].t - w[0].t).collect();
            // The test runtime's timers tick in whole milliseconds, like USB frames: when the board's sample phase
            // drifts across a tick, a faster arrival steps the mapping down by up to 1 ms, once in a while.
            let deviations: Vec<f64> = spacing[300..].iter().map(|s| (s - expected).abs()).collect();
            let smooth = deviations.iter().filter(|&&d| d < 50e-6).count();
            let worst = deviations.iter().cloned().fold(0.0, f64::max);
            assert!(
                smooth as f64 >= 0.995 * deviations.len() as f64,
                "{smooth} of {} smooth",
                deviations.len()
            );
            assert!(worst < 1.1e-3, "worst spacing error {:.1} us", worst * 1e6);
            let mut sorted = spacing.clone();
            sorted.sort_by(f64::total_cmp);
            let median = sorted[sorted.len() / 2];
            assert!((median - expected).abs() < 2e-8, "median spacing {median}");

            // At rest the raw rate is the sensor's bias: the driver converts counts to deg/s correctly.
            let true_bias = board.lock().unwrap().sensor().true_bias_dps();
            let mean_rate = samples.iter().map(|s| s.rate).sum::<f64>() / samples.len() as f64;
            assert!(
                (mean_rate - true_bias).abs() < 0.01,
                "mean {mean_rate} vs bias {true_bias}"
            );
            assert!(samples.iter().all(|s| !s.saturated && s.source == GyroSource::Adc));
        });
    }

    #[test]
    fn dropped_and_corrupted_frames_are_counted() {
        let clock = Clock::new();
        paused_runtime().block_on(async {
            let (port, board, line, _board_task) = board_on_faulty_pipe(GyroBoardParams::default());
            {
                let mut b = board.lock().unwrap();
                let f = b.faults_mut();
                f.drop_probability = 0.01;
                f.corrupt_probability = 0.03;
            }
            line.lock().unwrap().set(|f| f.garbage_probability = 0.05);
            let mut rig = rig(clock);
            let ctx = rig.ctx;
            let config = GyroConfig::default();
            let session = tokio::spawn(async move { run_session(port, &config, &ctx, &mut Totals::default()).await });
            let mut count = 0u64;
            let mut first = None;
            while let Some(m) = rig.measurements.recv().await {
                let g = gyro(m);
                let t0 = *first.get_or_insert(g.t);
                count += 1;
                if g.t - t0 >= 30.0 {
                    break;
                }
            }
            // Quiet the line and let what is on the wire arrive, so both sides have seen the same frames.
            line.lock().unwrap().set(|f| f.silent = true);
            let mut measurements = rig.measurements;
            tokio::spawn(async move { while measurements.recv().await.is_some() {} });
            tokio::time::sleep(Duration::from_millis(100)).await;
            let status = rig.status.borrow().clone();
            let b = board.lock().unwrap().stats();
            let l = line.lock().unwrap().stats();
            rig.cancel.cancel();
            session.await.unwrap();
            assert!(
                b.frames_dropped > 10 && b.frames_corrupted > 40 && l.garbage_bursts > 80,
                "{b:?} {l:?}"
            );
            // The frames silenced at the end never reached the driver.
            let silenced = b.frames_sent - status.frames - b.frames_corrupted;
            assert!(
                silenced <= 12,
                "{silenced} frames swallowed by the silence: {b:?} {l:?}"
            );
            assert_eq!(status.lost, b.frames_dropped + b.frames_corrupted, "{status:?} {b:?}");
            eprintln!(
                "faults: {b:?}; driver: frames {} rejects {} lost {}",
                status.frames, status.rejects, status.lost
            );
            // Each corrupted frame is one rejected candidate, unless the flip hit its sync (then it is junk bytes);
            // a stray sync pattern in the noise or in a rejected frame's bytes, or a noise burst that happens to
            // be a terminated line, adds one now and then. Noise never costs a frame.
            assert!(status.rejects > b.frames_corrupted / 2, "{status:?}");
            assert!(
                status.rejects <= b.frames_corrupted + l.garbage_bursts / 10,
                "{status:?}"
            );
            assert!(count >= status.frames - 5, "every accepted frame became a sample");
            assert_eq!(status.state, DeviceState::Connected);
        });
    }

    #[test]
    fn board_overruns_are_reported_but_are_not_lost_frames() {
        let clock = Clock::new();
        paused_runtime().block_on(async {
            let (port, board, _board_task) = board_on_pipe(GyroBoardParams::default());
            board.lock().unwrap().faults_mut().overrun_probability = 0.05;
            let mut rig = rig(clock);
            let ctx = rig.ctx;
            let session =
                tokio::spawn(
                    async move { run_session(port, &GyroConfig::default(), &ctx, &mut Totals::default()).await },
                );
            for _ in 0..500 {
                rig.measurements.recv().await.unwrap();
            }
            let status = rig.status.borrow().clone();
            let skipped = board.lock().unwrap().stats().overruns;
            rig.cancel.cancel();
            session.await.unwrap();
            assert!(skipped > 10, "{skipped}");
            assert_eq!(status.lost, 0);
            let message = status.message.unwrap_or_default();
            assert!(message.starts_with("the board overran"), "{message}");
        });
    }

    #[test]
    fn replaying_the_recorded_chunks_gives_the_live_samples_bit_for_bit() {
        let clock = Clock::new();
        paused_runtime().block_on(async {
            let (port, _board, _board_task) = board_on_pipe(GyroBoardParams::default());
            let mut rig = rig(clock);
            rig.ctx.record = true;
            let mut recorded = rig.recorded;
            let ctx = rig.ctx;
            let session =
                tokio::spawn(
                    async move { run_session(port, &GyroConfig::default(), &ctx, &mut Totals::default()).await },
                );
            let mut live = Vec::new();
            for _ in 0..300 {
                live.push(gyro(rig.measurements.recv().await.unwrap()));
            }
            rig.cancel.cancel();
            session.await.unwrap();
            while let Ok(m) = rig.measurements.try_recv() {
                live.push(gyro(m));
            }

            let mut replay = GyroIngest::new(Conversion::default(), 0);
            let mut events = Vec::new();
            let mut bytes = 0;
            while let Ok(chunk) = recorded.try_recv() {
                assert_eq!(chunk.device, DeviceKind::Gyro);
                bytes += chunk.bytes.len();
                replay.push(chunk.t, &chunk.bytes, &mut events);
            }
            let replayed: Vec<GyroRate> = events
                .into_iter()
                .filter_map(|e| match e {
                    IngestEvent::Rate(r) => Some(r),
                    _ => None,
                })
                .collect();
            assert!(bytes > 300 * 13);
            assert_eq!(replayed, live);
        });
    }

    #[test]
    fn silence_is_a_lost_board() {
        let clock = Clock::new();
        paused_runtime().block_on(async {
            let (port, _board, line, _board_task) = board_on_faulty_pipe(GyroBoardParams::default());
            let mut rig = rig(clock);
            let ctx = rig.ctx;
            let session =
                tokio::spawn(
                    async move { run_session(port, &GyroConfig::default(), &ctx, &mut Totals::default()).await },
                );
            for _ in 0..200 {
                rig.measurements.recv().await.unwrap();
            }
            let silenced = Instant::now();
            line.lock().unwrap().set(|f| f.silent = true);
            let end = session.await.unwrap();
            assert_eq!(end, SessionEnd::Lost("no frame for 0.5 s".into()));
            let after = silenced.elapsed().as_secs_f64();
            assert!((0.49..0.52).contains(&after), "lost after {after} s");
        });
    }

    #[test]
    fn a_refused_setting_ends_the_connection_with_the_reason() {
        let clock = Clock::new();
        paused_runtime().block_on(async {
            let (port, _board, _board_task) = board_on_pipe(GyroBoardParams::default());
            let rig = rig(clock);
            let config = GyroConfig {
                channels: 6,
                ..GyroConfig::default()
            };
            let end = run_session(port, &config, &rig.ctx, &mut Totals::default()).await;
            assert_eq!(
                end,
                SessionEnd::Refused("board refused `CH 6`: 6 channels: this board has 1..4".into())
            );
            let status = rig.status.borrow().clone();
            assert_eq!(status.state, DeviceState::Connecting);
        });
    }

    #[test]
    fn a_mute_port_is_given_up_after_the_retries() {
        let clock = Clock::new();
        paused_runtime().block_on(async {
            let (port, mut other_end) = tokio::io::duplex(4096);
            let rig = rig(clock);
            let started = Instant::now();
            let end = run_session(port, &GyroConfig::default(), &rig.ctx, &mut Totals::default()).await;
            assert_eq!(
                end,
                SessionEnd::Lost("no reply to `STOP` after 4 attempts of 0.5 s".into())
            );
            assert!((started.elapsed().as_secs_f64() - 2.0).abs() < 0.01);
            let mut sent = vec![0u8; 64];
            let n = other_end.read(&mut sent).await.unwrap();
            assert_eq!(&sent[..n], b"STOP\r\nSTOP\r\nSTOP\r\nSTOP\r\n");
        });
    }

    #[test]
    fn reconnects_with_backoff_after_the_port_vanishes() {
        let clock = Clock::new();
        paused_runtime().block_on(async {
            let mut rig = rig(clock);
            let boards: Arc<Mutex<Vec<ServedBoard>>> = Arc::default();
            let opened = boards.clone();
            let mut attempts = 0;
            let opener = move || {
                attempts += 1;
                let result = if attempts == 1 {
                    // Not plugged in yet.
                    Err(OpenError::Missing {
                        path: "/dev/ttyUSB1".into(),
                    })
                } else {
                    let (port, board, task) = board_on_pipe(GyroBoardParams::default());
                    opened.lock().unwrap().push((board, task));
                    Ok(port)
                };
                async move { result }
            };
            let task = tokio::spawn(run_with(GyroConfig::default(), rig.ctx, opener));
            for _ in 0..300 {
                rig.measurements.recv().await.unwrap();
            }
            assert_eq!(rig.status.borrow().state, DeviceState::Connected);
            // The board's end closes: the driver reads 0 bytes.
            let vanished = Instant::now();
            boards.lock().unwrap()[0].1.abort();
            rig.status.wait_for(|s| s.state == DeviceState::Lost).await.unwrap();
            assert!(rig.status.borrow().message.as_deref().unwrap().contains("0-byte read"));
            rig.status
                .wait_for(|s| s.state == DeviceState::Connected)
                .await
                .unwrap();
            let back = vanished.elapsed().as_secs_f64();
            // First backoff step after a good connection: 100 ms, plus the set-up exchange.
            assert!(back < 0.2, "back after {back} s");
            for _ in 0..100 {
                rig.measurements.recv().await.unwrap();
            }
            let status = rig.status.borrow().clone();
            assert_eq!(status.reconnects, 1);
            assert!(status.frames >= 400, "{status:?}");
            assert_eq!(status.lost, 0);
            assert_eq!(boards.lock().unwrap().len(), 2);
            rig.cancel.cancel();
            task.await.unwrap();
        });
    }

    #[test]
    fn ingest_is_deterministic_and_converts() {
        let mut board = GyroBoard::new(GyroBoardParams::default());
        board.receive(0.0, b"START\r\n");
        let mut chunks = Vec::new();
        let mut t = 0.0;
        while t < 3.0 {
            t += 0.004;
            let turning = Truth {
                yaw_rate: 20f64.to_radians(),
                ..Truth::default()
            };
            let bytes = board.poll(t, &turning);
            if !bytes.is_empty() {
                chunks.push((t, bytes));
            }
        }
        let run = || {
            let mut ingest = GyroIngest::new(Conversion::default(), 0);
            let mut out = Vec::new();
            for (t, bytes) in &chunks {
                ingest.push(*t, bytes, &mut out);
            }
            out
        };
        let a = run();
        assert_eq!(a, run());
        let rates: Vec<f64> = a
            .iter()
            .filter_map(|e| match e {
                IngestEvent::Rate(r) => Some(r.rate),
                _ => None,
            })
            .collect();
        assert!(rates.len() >= 295);
        let mean = rates.iter().sum::<f64>() / rates.len() as f64;
        // 20 deg/s with the emulated 0.2 % scale error and 0.4 deg/s bias.
        assert!((mean - (20.0 * 1.002 + 0.4)).abs() < 0.02, "mean {mean}");
        assert!(matches!(a[0], IngestEvent::Reply(Reply::Ok)));
    }

    #[test]
    fn config_defaults_and_validation() {
        let c: GyroConfig = toml::from_str("").unwrap();
        assert_eq!(c, GyroConfig::default());
        assert_eq!(c.path, PathBuf::from("/dev/ttyUSB1"));
        assert_eq!((c.baud, c.rate_hz, c.channels, c.channel), (115_200, 100, 1, 0));
        assert_eq!(c.conversion.volts_per_dps, 0.039063);
        let c: GyroConfig =
            toml::from_str("rate_hz = 200\nchannels = 2\nchannel = 1\n[conversion]\nsign = -1.0\n").unwrap();
        assert_eq!(c.conversion.sign, -1.0);
        assert_eq!(c.conversion.bits, 12);
        assert_eq!(c.problems(), None);
        assert!(toml::from_str::<GyroConfig>("rates_hz = 200").is_err());
        assert!(toml::from_str::<GyroConfig>("[conversion]\nzero = 2.5").is_err());
        let bad = GyroConfig {
            channel: 1,
            ..GyroConfig::default()
        };
        assert_eq!(bad.problems().unwrap(), "gyro.channel: 1 must be below channels (1)");
        let bad = GyroConfig {
            rate_hz: 5,
            ..GyroConfig::default()
        };
        assert!(bad.problems().unwrap().starts_with("gyro.rate_hz: 5 is out of range"));
        let bad = GyroConfig {
            conversion: Conversion {
                sign: 2.0,
                ..Conversion::default()
            },
            ..GyroConfig::default()
        };
        assert!(bad
            .problems()
            .unwrap()
            .contains("gyro.conversion: sign must be 1 or -1"));
    }
}
