//! One connection to the robot, from an open port to its loss or the daemon's shutdown.

use super::ingest::RobotIngest;
use super::motion::{Motion, MotionCommand};
use super::RobotConfig;
use crate::devices::status::{wrong_device_message, DeviceState};
use crate::devices::{DeviceContext, DeviceKind};
use crate::measurement::Seconds;
use p2os::{Client, ClientConfig, ClientEvent, ClientState, Command, Time};
use std::collections::VecDeque;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::sync::mpsc;

/// A write that takes longer than this means the line is stuck (nobody reads the other end).
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// How long the goodbye (stop and CLOSE) may take at shutdown.
const GOODBYE_TIMEOUT: Duration = Duration::from_millis(500);
/// Window over which the SIP rate is measured.
const RATE_WINDOW: Seconds = 5.0;

/// State that outlives a connection.
pub(super) struct Shared<'a> {
    config: &'a RobotConfig,
    ctx: &'a DeviceContext,
    commands: &'a mut mpsc::Receiver<MotionCommand>,
    commands_open: bool,
    pub(super) ingest: RobotIngest,
    motion: Motion,
    sip_times: VecDeque<Seconds>,
    pub(super) ever_connected: bool,
}

impl<'a> Shared<'a> {
    pub(super) fn new(
        config: &'a RobotConfig,
        ctx: &'a DeviceContext,
        commands: &'a mut mpsc::Receiver<MotionCommand>,
    ) -> Self {
        Shared {
            config,
            ctx,
            commands,
            commands_open: true,
            ingest: RobotIngest::new(config),
            motion: Motion::default(),
            sip_times: VecDeque::new(),
            ever_connected: false,
        }
    }

    fn client_config(&self) -> ClientConfig {
        ClientConfig {
            sip_timeout: Duration::from_secs_f64(self.config.sip_timeout),
            request_config: self.config.request_config,
            ..ClientConfig::default()
        }
    }

    fn sip_rate(&mut self, t: Seconds) -> f64 {
        self.sip_times.push_back(t);
        while self.sip_times.front().is_some_and(|&f| t - f > RATE_WINDOW) {
            self.sip_times.pop_front();
        }
        match (self.sip_times.front(), self.sip_times.len()) {
            (Some(&first), n) if n >= 2 && t > first => (n - 1) as f64 / (t - first),
            _ => 0.0,
        }
    }
}

/// How a session ended.
pub(super) struct SessionEnd {
    /// The session got as far as streaming SIPs.
    pub(super) connected: bool,
    /// Why it was lost; `None` when it ended because the daemon is shutting down.
    pub(super) reason: Option<String>,
}

fn time(t: Seconds) -> Time {
    Duration::from_secs_f64(t.max(0.0))
}

async fn write_all<W: AsyncWrite + Unpin>(wr: &mut W, client: &mut Client, now: Time) -> Result<(), String> {
    while let Some(bytes) = client.poll_transmit(now) {
        match tokio::time::timeout(WRITE_TIMEOUT, wr.write_all(&bytes)).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(format!("write: {e}")),
            Err(_) => return Err("write timed out".into()),
        }
    }
    Ok(())
}

/// Runs one connection over `stream` until it is lost or the daemon shuts down.
pub(super) async fn run_session<S: AsyncRead + AsyncWrite + Unpin>(stream: S, shared: &mut Shared<'_>) -> SessionEnd {
    let ctx = shared.ctx;
    let (mut rd, mut wr) = tokio::io::split(stream);
    let mut client = Client::new(shared.client_config(), time(ctx.clock.now()));
    if !shared.config.sonar {
        client.queue(Command::Sonar(false));
    }
    if shared.config.gyropac {
        client.queue(Command::Gyro(true));
    }
    let mut connected = false;
    // Bytes read this session, for telling a stranger on the port.
    let mut bytes_in = 0u64;
    let mut buf = vec![0u8; 1024];
    let mut measurements = Vec::new();
    let lost = |connected: bool, reason: String| SessionEnd {
        connected,
        reason: Some(reason),
    };
    loop {
        let now = time(ctx.clock.now());
        // Reads can keep the select below busy past a deadline; never let that delay a PULSE or the loss check.
        if client.poll_timeout().is_some_and(|t| t <= now) {
            client.handle_timeout(now);
        }
        if client.state() == ClientState::Connected {
            for cmd in shared.motion.poll(now, shared.ingest.model()) {
                client.queue(cmd);
            }
        }
        if let Err(e) = write_all(&mut wr, &mut client, now).await {
            return lost(connected, e);
        }
        while let Some(event) = client.poll_event() {
            match event {
                ClientEvent::Identified(id) => {
                    let model = shared.ingest.model().subclass;
                    tracing::info!(name = %id.name, class = %id.class, subclass = %id.subclass, model, "robot identified");
                    ctx.status.send_modify(|s| {
                        s.identity.insert("name".into(), id.name.clone());
                        s.identity.insert("class".into(), id.class.clone());
                        s.identity.insert("subclass".into(), id.subclass.clone());
                        s.identity.insert("model".into(), model.into());
                    });
                }
                ClientEvent::StaleSession => tracing::info!("robot: closing a previous session that is still open"),
                ClientEvent::Config(c) => {
                    tracing::info!(
                        firmware = c.firmware_version.as_deref().unwrap_or("?"),
                        watchdog_ms = c.watchdog_ms,
                        sip_cycle_ms = c.sip_cycle_ms,
                        gyro_type = c.gyro_type,
                        "robot configuration"
                    );
                    if shared.config.gyropac && c.gyro_type.is_some_and(|g| g != 1) {
                        tracing::warn!(
                            gyro_type = c.gyro_type,
                            "robot: gyropac is enabled but the robot reports no analog gyro"
                        );
                    }
                    if let Some(fw) = &c.firmware_version {
                        ctx.status.send_modify(|s| {
                            s.identity.insert("firmware".into(), fw.clone());
                        });
                    }
                }
                ClientEvent::ConfigTimeout => tracing::debug!("robot: no CONFIG packet; going on without it"),
                ClientEvent::Connected => {
                    connected = true;
                    shared.motion.session_started();
                    let reconnect = shared.ever_connected;
                    shared.ever_connected = true;
                    tracing::info!("robot connected");
                    ctx.status.send_modify(|s| {
                        s.state = DeviceState::Connected;
                        s.message = None;
                        if reconnect {
                            s.reconnects += 1;
                        }
                    });
                }
                ClientEvent::Malformed { kind, error } => tracing::debug!(kind, "robot: malformed packet: {error}"),
                ClientEvent::Lost { silent_for } => {
                    return lost(connected, format!("no SIP for {:.1} s", silent_for.as_secs_f64()));
                }
                ClientEvent::HandshakeFailed { attempts } => {
                    return lost(
                        connected,
                        format!("no answer to the handshake after {attempts} attempts"),
                    );
                }
                ClientEvent::Sip(_) | ClientEvent::Encoder(_) | ClientEvent::Gyro(_) | ClientEvent::Other(_) => {}
            }
        }
        let wake = [client.poll_timeout(), shared.motion.deadline().filter(|_| connected)]
            .into_iter()
            .flatten()
            .min();
        let sleep_for = wake.map_or(Duration::from_secs(3600), |w| w.saturating_sub(now));
        tokio::select! {
            biased;
            _ = ctx.cancel.cancelled() => {
                client.close();
                let goodbye = async {
                    write_all(&mut wr, &mut client, time(ctx.clock.now())).await?;
                    wr.flush().await.map_err(|e| format!("flush: {e}"))
                };
                match tokio::time::timeout(GOODBYE_TIMEOUT, goodbye).await {
                    Ok(Ok(())) => {}
                    Ok(Err(e)) => tracing::warn!("robot: stop and CLOSE not sent: {e}"),
                    Err(_) => tracing::warn!("robot: stop and CLOSE timed out"),
                }
                return SessionEnd { connected, reason: None };
            }
            read = rd.read(&mut buf) => {
                let n = match read {
                    Ok(0) => return lost(connected, "end of file (device gone)".into()),
                    Ok(n) => n,
                    Err(e) => return lost(connected, format!("read: {e}")),
                };
                let t = ctx.clock.now();
                let bytes = &buf[..n];
                shared.ingest.push(t, bytes, &mut measurements);
                client.handle_input(bytes, time(t));
                let sips = measurements.iter().filter(|m| matches!(m, crate::measurement::Measurement::Wheels(_))).count();
                let mut rate = None;
                for _ in 0..sips {
                    rate = Some(shared.sip_rate(t));
                }
                let stats = shared.ingest.decoder_stats();
                let malformed = shared.ingest.malformed();
                bytes_in += n as u64;
                let stranger = if connected {
                    None
                } else {
                    wrong_device_message(bytes_in, stats.frames, "P2OS packet")
                };
                ctx.status.send_modify(|s| {
                    s.frames = stats.frames;
                    s.rejects = stats.rejects() + malformed;
                    if stranger.is_some() {
                        s.message = stranger;
                    }
                    if let Some(rate) = rate {
                        s.rate_hz = rate;
                        s.last_frame = Some(t);
                    }
                });
                // The fusion task only goes away at shutdown; nothing to do if it already has.
                let _ = ctx.deliver(DeviceKind::Robot, t, bytes, std::mem::take(&mut measurements)).await;
            }
            cmd = shared.commands.recv(), if shared.commands_open => match cmd {
                Some(cmd) => shared.motion.set(cmd),
                None => shared.commands_open = false,
            },
            _ = tokio::time::sleep(sleep_for) => client.handle_timeout(time(ctx.clock.now())),
        }
    }
}
