//! The client side of a P2OS connection as a state machine with time passed in.
//!
//! ```text
//! SYNC0 → SYNC1 → SYNC2 ─(identity)→ OPEN [→ CONFIG] → ENABLE → connected (SIPs, PULSE when idle)
//!   ↑  └ timeout: retry from SYNC0 ┘
//!   └─ a SIP while syncing: a previous session is still open → CLOSE until the SIPs stop, then retry
//! ```
//!
//! Use it like quinn-proto: feed received bytes to [`Client::handle_input`] and wake-ups to
//! [`Client::handle_timeout`] at [`Client::poll_timeout`], write [`Client::poll_transmit`] out, act on
//! [`Client::poll_event`], and [`Client::queue`] commands. Queued commands are held until the session is up.

use crate::command::Command;
use crate::config_packet::{ConfigPacket, CONFIG_TYPE};
use crate::encoder_packet::{EncoderPacket, ENCODER_TYPE};
use crate::gyropac::{GyroPacket, GYRO_TYPE};
use crate::identity::{Identity, IDENTITY_TYPE};
use crate::packet::{Decoder, DecoderStats, Frame};
use crate::sip::StandardSip;
use crate::Time;
use std::collections::VecDeque;
use std::time::Duration;

/// Every frame that `bytes`, read at `now`, completes: first those behind a partial frame given up on as stalled,
/// then the rest, in order. Both ends of a connection read their input this way.
pub(crate) fn complete_frames(decoder: &mut Decoder, bytes: &[u8], now: Time) -> Vec<Frame> {
    let mut frames = decoder.push_at(bytes, now);
    frames.extend(std::iter::from_fn(|| decoder.next_frame()));
    frames
}

/// CLOSEs sent to a stale session before the attempt counts as failed.
pub const MAX_STALE_CLOSES: u32 = 10;

/// Timing and options of a connection.
#[derive(Clone, Debug, PartialEq)]
pub struct ClientConfig {
    /// How long to wait for each handshake reply before starting again from SYNC0 (ARIA: 1 s).
    pub sync_timeout: Duration,
    /// Handshake attempts (each from SYNC0, including restarts after closing a stale session) before giving up.
    pub max_sync_attempts: u32,
    /// The connection is lost when no SIP arrives for this long after OPEN.
    pub sip_timeout: Duration,
    /// A PULSE is sent whenever nothing else was sent for this long (ARIA: 500 ms; the robot's watchdog is 2 s).
    pub pulse_interval: Duration,
    /// Ask for the CONFIG packet after OPEN.
    pub request_config: bool,
    /// How long to wait for the CONFIG packet before going on without it.
    pub config_timeout: Duration,
    /// Send ENABLE 1 once the session is up.
    pub enable_motors: bool,
    /// After CLOSE to a stale session, the SIPs must stop for this long before the handshake restarts; CLOSE is
    /// repeated at this interval while they go on.
    pub stale_quiet: Duration,
}

impl Default for ClientConfig {
    fn default() -> Self {
        ClientConfig {
            sync_timeout: Duration::from_millis(1000),
            max_sync_attempts: 10,
            sip_timeout: Duration::from_secs(1),
            pulse_interval: Duration::from_millis(500),
            request_config: true,
            config_timeout: Duration::from_secs(1),
            enable_motors: true,
            stale_quiet: Duration::from_millis(300),
        }
    }
}

/// Where the connection is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClientState {
    /// Handshake under way, waiting for the reply to SYNC`step`.
    Syncing { step: u8 },
    /// A previous session was still streaming SIPs; CLOSE sent, waiting for them to stop.
    ClosingStale,
    /// OPEN sent, waiting for the CONFIG packet.
    AwaitingConfig,
    /// Session up.
    Connected,
    /// No SIP for the SIP timeout. Terminal: reconnect with a new `Client`.
    Lost,
    /// The handshake did not complete in the allowed attempts. Terminal.
    Failed,
    /// [`Client::close`] was called. Terminal.
    Closed,
}

/// Something the connection reports.
#[derive(Clone, Debug, PartialEq)]
pub enum ClientEvent {
    /// The robot answered SYNC2.
    Identified(Identity),
    /// SIPs arrived during the handshake: a previous session is open; it is being closed.
    StaleSession,
    Config(Box<ConfigPacket>),
    /// No CONFIG packet within the timeout; the session goes on without it.
    ConfigTimeout,
    /// Session up: SIPs flowing, queued commands sent.
    Connected,
    Sip(StandardSip),
    Encoder(EncoderPacket),
    Gyro(GyroPacket),
    /// A valid frame of another type.
    Other(Frame),
    /// A valid frame of a known type whose contents could not be read.
    Malformed {
        kind: u8,
        error: String,
    },
    /// No SIP for `silent_for`.
    Lost {
        silent_for: Duration,
    },
    /// The handshake failed after `attempts` attempts.
    HandshakeFailed {
        attempts: u32,
    },
}

#[derive(Clone, Copy, Debug)]
enum Phase {
    Syncing {
        step: u8,
        deadline: Time,
    },
    ClosingStale {
        quiet_until: Time,
        last_close: Time,
        closes: u32,
    },
    AwaitingConfig {
        deadline: Time,
    },
    Connected,
    Lost,
    Failed,
    Closed,
}

/// One connection to a robot, from handshake to loss or close.
#[derive(Debug)]
pub struct Client {
    config: ClientConfig,
    phase: Phase,
    decoder: Decoder,
    attempts: u32,
    last_sip: Time,
    last_transmit: Time,
    transmit: VecDeque<Vec<u8>>,
    held: VecDeque<Command>,
    events: VecDeque<ClientEvent>,
    malformed: u64,
}

impl Client {
    /// Starts a handshake at `now` (the SYNC0 is ready in [`poll_transmit`](Client::poll_transmit)).
    pub fn new(config: ClientConfig, now: Time) -> Self {
        let mut c = Client {
            config,
            phase: Phase::Failed,
            decoder: Decoder::new(),
            attempts: 0,
            last_sip: now,
            last_transmit: now,
            transmit: VecDeque::new(),
            held: VecDeque::new(),
            events: VecDeque::new(),
            malformed: 0,
        };
        c.start_sync(now);
        c
    }

    fn start_sync(&mut self, now: Time) {
        self.attempts += 1;
        if self.attempts > self.config.max_sync_attempts {
            self.phase = Phase::Failed;
            self.events.push_back(ClientEvent::HandshakeFailed {
                attempts: self.attempts - 1,
            });
            return;
        }
        self.send_sync(0, now);
    }

    fn send_sync(&mut self, step: u8, now: Time) {
        let cmd = [Command::Sync0, Command::Sync1, Command::Sync2][usize::from(step)].clone();
        self.send(&cmd);
        self.phase = Phase::Syncing {
            step,
            deadline: now + self.config.sync_timeout,
        };
    }

    fn send(&mut self, cmd: &Command) {
        self.transmit.push_back(cmd.encode());
    }

    /// Bytes read from the robot at `now`.
    pub fn handle_input(&mut self, bytes: &[u8], now: Time) {
        for frame in complete_frames(&mut self.decoder, bytes, now) {
            self.handle_frame(frame, now);
        }
    }

    fn handle_frame(&mut self, frame: Frame, now: Time) {
        match self.phase {
            Phase::Syncing { step, .. } => {
                if StandardSip::is_sip_type(frame.kind) {
                    self.send(&Command::Close(None));
                    self.phase = Phase::ClosingStale {
                        quiet_until: now + self.config.stale_quiet,
                        last_close: now,
                        closes: 1,
                    };
                    self.events.push_back(ClientEvent::StaleSession);
                } else if step < 2 && frame.kind == step && frame.payload.is_empty() {
                    self.send_sync(step + 1, now);
                } else if step == 2 && frame.kind == IDENTITY_TYPE {
                    match Identity::decode(&frame) {
                        Ok(identity) => {
                            self.events.push_back(ClientEvent::Identified(identity));
                            self.open(now);
                        }
                        Err(e) => {
                            self.reject(frame.kind, e.to_string());
                            self.start_sync(now);
                        }
                    }
                }
                // Anything else (a late echo of an earlier step, noise of another type) is ignored.
            }
            Phase::ClosingStale {
                mut last_close,
                mut closes,
                ..
            } => {
                if StandardSip::is_sip_type(frame.kind) {
                    if now.saturating_sub(last_close) >= self.config.stale_quiet {
                        if closes >= MAX_STALE_CLOSES {
                            // The SIPs do not stop: count it as a failed attempt rather than closing forever.
                            self.start_sync(now);
                            return;
                        }
                        // Alternate the manual's bare CLOSE with ARIA's CLOSE 1, in case a firmware wants one.
                        let arg = (closes % 2 == 1).then_some(1);
                        self.send(&Command::Close(arg));
                        last_close = now;
                        closes += 1;
                    }
                    self.phase = Phase::ClosingStale {
                        quiet_until: now + self.config.stale_quiet,
                        last_close,
                        closes,
                    };
                }
            }
            Phase::AwaitingConfig { .. } | Phase::Connected => self.session_frame(frame, now),
            Phase::Lost | Phase::Failed | Phase::Closed => {}
        }
    }

    fn open(&mut self, now: Time) {
        self.send(&Command::Open(None));
        self.last_sip = now;
        if self.config.request_config {
            self.send(&Command::RequestConfig);
            self.phase = Phase::AwaitingConfig {
                deadline: now + self.config.config_timeout,
            };
        } else {
            self.enter_connected();
        }
    }

    fn enter_connected(&mut self) {
        if self.config.enable_motors {
            self.send(&Command::Enable(true));
        }
        while let Some(cmd) = self.held.pop_front() {
            self.send(&cmd);
        }
        self.phase = Phase::Connected;
        self.events.push_back(ClientEvent::Connected);
    }

    fn reject(&mut self, kind: u8, error: String) {
        self.malformed += 1;
        self.events.push_back(ClientEvent::Malformed { kind, error });
    }

    fn session_frame(&mut self, frame: Frame, now: Time) {
        let kind = frame.kind;
        let event = match kind {
            k if StandardSip::is_sip_type(k) => StandardSip::decode(&frame)
                .map(|sip| {
                    self.last_sip = now;
                    ClientEvent::Sip(sip)
                })
                .map_err(|e| e.to_string()),
            CONFIG_TYPE => ConfigPacket::decode(&frame)
                .map(|c| ClientEvent::Config(Box::new(c)))
                .map_err(|e| e.to_string()),
            ENCODER_TYPE => EncoderPacket::decode(&frame)
                .map(ClientEvent::Encoder)
                .map_err(|e| e.to_string()),
            GYRO_TYPE => GyroPacket::decode(&frame)
                .map(ClientEvent::Gyro)
                .map_err(|e| e.to_string()),
            _ => Ok(ClientEvent::Other(frame)),
        };
        match event {
            Ok(event) => {
                let got_config = matches!(event, ClientEvent::Config(_));
                self.events.push_back(event);
                if got_config && matches!(self.phase, Phase::AwaitingConfig { .. }) {
                    self.enter_connected();
                }
            }
            Err(error) => self.reject(kind, error),
        }
    }

    /// Time has reached `now` (call at or after [`poll_timeout`](Client::poll_timeout)).
    pub fn handle_timeout(&mut self, now: Time) {
        match self.phase {
            Phase::Syncing { deadline, .. } if now >= deadline => self.start_sync(now),
            Phase::ClosingStale { quiet_until, .. } if now >= quiet_until => self.start_sync(now),
            Phase::AwaitingConfig { .. } | Phase::Connected => {
                let silent_for = now.saturating_sub(self.last_sip);
                if silent_for >= self.config.sip_timeout {
                    self.phase = Phase::Lost;
                    self.transmit.clear();
                    self.events.push_back(ClientEvent::Lost { silent_for });
                    return;
                }
                if let Phase::AwaitingConfig { deadline } = self.phase {
                    if now >= deadline {
                        self.events.push_back(ClientEvent::ConfigTimeout);
                        self.enter_connected();
                    }
                }
                if self.transmit.is_empty() && now.saturating_sub(self.last_transmit) >= self.config.pulse_interval {
                    self.send(&Command::Pulse);
                }
            }
            _ => {}
        }
    }

    /// When [`handle_timeout`](Client::handle_timeout) must next be called, if ever.
    pub fn poll_timeout(&self) -> Option<Time> {
        match self.phase {
            Phase::Syncing { deadline, .. } => Some(deadline),
            Phase::ClosingStale { quiet_until, .. } => Some(quiet_until),
            Phase::AwaitingConfig { .. } | Phase::Connected => {
                let lost = self.last_sip + self.config.sip_timeout;
                let pulse = self.last_transmit + self.config.pulse_interval;
                let mut t = lost.min(pulse);
                if let Phase::AwaitingConfig { deadline } = self.phase {
                    t = t.min(deadline);
                }
                Some(t)
            }
            Phase::Lost | Phase::Failed | Phase::Closed => None,
        }
    }

    /// Next bytes to write, handed out at `now` (which restarts the PULSE interval).
    pub fn poll_transmit(&mut self, now: Time) -> Option<Vec<u8>> {
        let bytes = self.transmit.pop_front()?;
        self.last_transmit = now;
        Some(bytes)
    }

    pub fn poll_event(&mut self) -> Option<ClientEvent> {
        self.events.pop_front()
    }

    /// Sends `cmd` now if the session is up, else holds it until it is (dropped if the connection fails).
    pub fn queue(&mut self, cmd: Command) {
        match self.phase {
            Phase::Connected => self.send(&cmd),
            Phase::Syncing { .. } | Phase::ClosingStale { .. } | Phase::AwaitingConfig { .. } => {
                self.held.push_back(cmd)
            }
            Phase::Lost | Phase::Failed | Phase::Closed => {}
        }
    }

    /// Ends the connection. If a session is open, commands zero velocity, STOP and CLOSE first (in
    /// [`poll_transmit`](Client::poll_transmit)); anything not yet sent is dropped.
    pub fn close(&mut self) {
        let open = matches!(self.phase, Phase::AwaitingConfig { .. } | Phase::Connected);
        self.transmit.clear();
        self.held.clear();
        if open {
            for cmd in [Command::Vel(0), Command::RotVel(0), Command::Stop, Command::Close(None)] {
                self.send(&cmd);
            }
        }
        self.phase = Phase::Closed;
    }

    pub fn state(&self) -> ClientState {
        match self.phase {
            Phase::Syncing { step, .. } => ClientState::Syncing { step },
            Phase::ClosingStale { .. } => ClientState::ClosingStale,
            Phase::AwaitingConfig { .. } => ClientState::AwaitingConfig,
            Phase::Connected => ClientState::Connected,
            Phase::Lost => ClientState::Lost,
            Phase::Failed => ClientState::Failed,
            Phase::Closed => ClientState::Closed,
        }
    }

    /// Handshake attempts so far (1 for a first-time success).
    pub fn sync_attempts(&self) -> u32 {
        self.attempts
    }

    /// Frames of known types that could not be read.
    pub fn malformed(&self) -> u64 {
        self.malformed
    }

    pub fn decoder_stats(&self) -> DecoderStats {
        self.decoder.stats()
    }
}
