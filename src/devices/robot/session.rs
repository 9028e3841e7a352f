//! One connection to the robot, from an open port to its loss or the daemon's shutdown.

use super::ingest::RobotIngest;
use super::motion::Motion;
use super::{RobotChannels, RobotConfig};
use crate::devices::status::wrong_device_message;
use crate::devices::supervisor::{self, Counts, DeviceSession, Link, LinkError, SessionEnd};
use crate::devices::DeviceKind;
use crate::measurement::{Measurement, Seconds};
use p2os::{Client, ClientConfig, ClientEvent, ClientState, Command, Time};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, AsyncWriteExt};

/// How long the goodbye (stop and CLOSE) may take at shutdown.
const GOODBYE_TIMEOUT: Duration = Duration::from_millis(500);

/// Why a connection to the robot was lost.
#[derive(Debug, thiserror::Error)]
pub enum RobotLost {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("no SIP for {:.1} s", .0.as_secs_f64())]
    NoSip(Duration),
    #[error("no answer to the handshake after {0} attempts")]
    Handshake(u32),
}

/// The robot's side of the supervised task: what outlives a connection (the decoder follows the handshake across
/// reconnects, the motion command is re-sent on the next session).
pub(super) struct Robot<'a> {
    config: &'a RobotConfig,
    channels: &'a mut RobotChannels,
    commands_open: bool,
    ingest: RobotIngest,
    motion: Motion,
}

impl<'a> Robot<'a> {
    pub(super) fn new(config: &'a RobotConfig, channels: &'a mut RobotChannels) -> Self {
        Robot {
            config,
            channels,
            commands_open: true,
            ingest: RobotIngest::new(config),
            motion: Motion::default(),
        }
    }

    fn client_config(&self) -> ClientConfig {
        ClientConfig {
            sip_timeout: Duration::from_secs_f64(self.config.sip_timeout),
            request_config: self.config.request_config,
            ..ClientConfig::default()
        }
    }
}

impl Robot<'_> {
    /// Hands the ring on when a SIP brought new readings.
    fn publish_sonar(&self) {
        if let Some(ring) = self.ingest.sonar() {
            if ring.sip != self.channels.sonar.borrow().sip {
                self.channels.sonar.send_replace(ring.clone());
            }
        }
    }
}

fn time(t: Seconds) -> Time {
    Duration::from_secs_f64(t.max(0.0))
}

async fn write_all<W: AsyncWrite + Unpin>(wr: &mut W, client: &mut Client, now: Time) -> Result<(), LinkError> {
    while let Some(bytes) = client.poll_transmit(now) {
        supervisor::write(wr, &bytes).await?;
    }
    Ok(())
}

impl<S: AsyncRead + AsyncWrite + Unpin> DeviceSession<S> for Robot<'_> {
    type Lost = RobotLost;
    const KIND: DeviceKind = DeviceKind::Robot;
    const FRESH_DECODERS: bool = false;

    /// Runs one connection over `stream` until it is lost or the daemon shuts down.
    async fn run_session(&mut self, stream: S, link: &mut Link<'_>) -> SessionEnd<RobotLost> {
        let robot = self;
        let (mut rd, mut wr) = tokio::io::split(stream);
        let mut client = Client::new(robot.client_config(), time(link.now()));
        client.queue(Command::Sonar(robot.config.sonar));
        if robot.config.gyropac {
            client.queue(Command::Gyro(true));
        }
        // Bytes read this session, for telling a stranger on the port.
        let mut bytes_in = 0u64;
        let mut buf = vec![0u8; 1024];
        let mut measurements = Vec::new();
        loop {
            let now = time(link.now());
            // Reads can keep the select below busy past a deadline; never let that delay a PULSE or the loss check.
            if client.poll_timeout().is_some_and(|t| t <= now) {
                client.handle_timeout(now);
            }
            if client.state() == ClientState::Connected {
                for cmd in robot.motion.poll(now, robot.ingest.model()) {
                    client.queue(cmd);
                }
            }
            if let Err(e) = write_all(&mut wr, &mut client, now).await {
                return SessionEnd::Lost(e.into());
            }
            while let Some(event) = client.poll_event() {
                match event {
                    ClientEvent::Identified(id) => {
                        let model = robot.ingest.model().subclass;
                        tracing::info!(name = %id.name, class = %id.class, subclass = %id.subclass, model, "robot identified");
                        link.ctx.status.send_modify(|s| {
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
                        if robot.config.gyropac && c.gyro_type.is_some_and(|g| g != 1) {
                            tracing::warn!(
                                gyro_type = c.gyro_type,
                                "robot: gyropac is enabled but the robot reports no analog gyro"
                            );
                        }
                        if let Some(fw) = &c.firmware_version {
                            link.ctx.status.send_modify(|s| {
                                s.identity.insert("firmware".into(), fw.clone());
                            });
                        }
                    }
                    ClientEvent::ConfigTimeout => tracing::debug!("robot: no CONFIG packet; going on without it"),
                    ClientEvent::Connected => {
                        robot.motion.session_started();
                        tracing::info!("robot connected");
                        link.connected(|_| {});
                    }
                    ClientEvent::Malformed { kind, error } => tracing::debug!(kind, "robot: malformed packet: {error}"),
                    ClientEvent::Lost { silent_for } => return SessionEnd::Lost(RobotLost::NoSip(silent_for)),
                    ClientEvent::HandshakeFailed { attempts } => {
                        return SessionEnd::Lost(RobotLost::Handshake(attempts))
                    }
                    ClientEvent::Sip(_) | ClientEvent::Encoder(_) | ClientEvent::Gyro(_) | ClientEvent::Other(_) => {}
                }
            }
            let wake = [
                client.poll_timeout(),
                robot.motion.deadline().filter(|_| link.is_connected()),
            ]
            .into_iter()
            .flatten()
            .min();
            let until = wake.map(|w| w.as_secs_f64());
            tokio::select! {
                biased;
                read = link.read(&mut rd, &mut buf, until) => match read {
                    Ok(Some(n)) => {
                        let t = link.now();
                        let bytes = &buf[..n];
                        robot.ingest.push(t, bytes, &mut measurements);
                        robot.publish_sonar();
                        client.handle_input(bytes, time(t));
                        for m in &measurements {
                            if matches!(m, Measurement::Wheels(_)) {
                                link.frame_at(t);
                            }
                        }
                        let stats = robot.ingest.decoder_stats();
                        bytes_in += n as u64;
                        let stranger = if link.is_connected() {
                            None
                        } else {
                            wrong_device_message(bytes_in, stats.frames, "P2OS packet")
                        };
                        let counts = Counts {
                            frames: stats.frames,
                            rejects: stats.rejects() + robot.ingest.malformed(),
                            lost: 0,
                        };
                        link.publish(counts, |s| {
                            if stranger.is_some() {
                                s.message = stranger;
                            }
                        });
                        // The fusion task only goes away at shutdown; nothing to do if it already has.
                        let _ = link.deliver(t, bytes, std::mem::take(&mut measurements)).await;
                    }
                    Ok(None) => client.handle_timeout(time(link.now())),
                    Err(SessionEnd::Shutdown) => {
                        say_goodbye(&mut wr, &mut client, link).await;
                        return SessionEnd::Shutdown;
                    }
                    Err(end) => return end.widen(),
                },
                cmd = robot.channels.commands.recv(), if robot.commands_open => match cmd {
                    Some(cmd) => robot.motion.set(cmd),
                    None => robot.commands_open = false,
                },
            }
        }
    }
}

/// At shutdown: zero velocity, STOP and CLOSE, flushed, within the goodbye's time.
async fn say_goodbye<W: AsyncWrite + Unpin>(wr: &mut W, client: &mut Client, link: &Link<'_>) {
    client.close();
    let goodbye = async {
        write_all(wr, client, time(link.now())).await?;
        wr.flush().await.map_err(LinkError::Write)
    };
    match tokio::time::timeout(GOODBYE_TIMEOUT, goodbye).await {
        Ok(Ok(())) => tracing::info!("robot: stopped and closed"),
        Ok(Err(e)) => tracing::warn!("robot: stop and CLOSE not sent: {e}"),
        Err(_) => tracing::warn!("robot: stop and CLOSE timed out"),
    }
}
