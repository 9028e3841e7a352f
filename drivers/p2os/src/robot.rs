//! The robot side of a P2OS session, for emulators: handshake, command decoding, watchdog, replies.
//!
//! Drive it like the client: [`RobotSession::handle_input`] with every chunk read from the port and the current
//! time, then write out [`RobotSession::poll_transmit`] and act on [`RobotSession::poll_event`]. The emulator owns
//! the motion model and the SIP clock; it sends SIPs with [`RobotSession::send_sip`] while
//! [`RobotSession::is_open`], and stops its motors while [`RobotSession::watchdog_expired`].
//!
//! As on a real robot, commands 0-2 are SYNC0-2 until the SYNC2 reply and PULSE, OPEN and CLOSE after it, so a client
//! that restarts its handshake into a session that is still open is keeping it alive (SYNC0 = PULSE) until its
//! SYNC2 closes it.

use crate::client::complete_frames;
use crate::command::{Command, CommandError, CommandPhase, EncoderMode};
use crate::config_packet::ConfigPacket;
use crate::encoder_packet::EncoderPacket;
use crate::gyropac::GyroPacket;
use crate::identity::Identity;
use crate::packet::{Decoder, DecoderStats, EncodeError, Frame};
use crate::sip::StandardSip;
use crate::Time;
use std::collections::VecDeque;
use std::time::Duration;

/// The robot's default watchdog: motors stop after this long without any client packet.
pub const DEFAULT_WATCHDOG: Duration = Duration::from_secs(2);

/// Where the robot is in a session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotState {
    /// Waiting for SYNC0; anything else is ignored (ARIA writes `WMS2\r` before it).
    AwaitingSync0,
    AwaitingSync1,
    AwaitingSync2,
    /// SYNC2 answered; waiting for OPEN.
    AwaitingOpen,
    /// Servers running: the emulator streams SIPs.
    Open,
}

/// Something the emulator should act on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RobotEvent {
    /// SYNC2 answered with the identity.
    Identified,
    /// OPEN received: start the SIP cycle; motors are disabled.
    Opened,
    /// A command during the open session (not PULSE, OPEN or CLOSE, which the session handles).
    Command(Command),
    /// The session ended (CLOSE); the robot awaits a new SYNC0.
    Closed,
    /// A command frame during the session that could not be decoded.
    BadCommand { number: u8, error: CommandError },
}

/// One robot's side of the protocol.
#[derive(Debug)]
pub struct RobotSession {
    identity: Identity,
    watchdog: Duration,
    decoder: Decoder,
    state: RobotState,
    last_client_packet: Option<Time>,
    motors_enabled: bool,
    sonar_enabled: bool,
    gyro_enabled: bool,
    encoder_mode: EncoderMode,
    bad_commands: u64,
    transmit: VecDeque<Vec<u8>>,
    events: VecDeque<RobotEvent>,
}

impl RobotSession {
    /// A robot that answers SYNC2 with `identity`.
    pub fn new(identity: Identity) -> Self {
        RobotSession {
            identity,
            watchdog: DEFAULT_WATCHDOG,
            decoder: Decoder::new(),
            state: RobotState::AwaitingSync0,
            last_client_packet: None,
            motors_enabled: false,
            sonar_enabled: false,
            gyro_enabled: false,
            encoder_mode: EncoderMode::Off,
            bad_commands: 0,
            transmit: VecDeque::new(),
            events: VecDeque::new(),
        }
    }

    /// Replaces the watchdog period (the FLASH `watchdog` parameter).
    pub fn with_watchdog(mut self, watchdog: Duration) -> Self {
        self.watchdog = watchdog;
        self
    }

    pub fn identity(&self) -> &Identity {
        &self.identity
    }

    /// Bytes read from the client, at time `now`.
    pub fn handle_input(&mut self, bytes: &[u8], now: Time) {
        for frame in complete_frames(&mut self.decoder, bytes, now) {
            self.handle_frame(frame, now);
        }
    }

    fn handle_frame(&mut self, frame: Frame, now: Time) {
        self.last_client_packet = Some(now);
        let is_bare = |n: u8| frame.kind == n && frame.payload.is_empty();
        match self.state {
            RobotState::AwaitingSync0 | RobotState::AwaitingSync1 | RobotState::AwaitingSync2 => {
                if is_bare(0) {
                    self.echo(0);
                    self.state = RobotState::AwaitingSync1;
                } else if is_bare(1) && self.state == RobotState::AwaitingSync1 {
                    self.echo(1);
                    self.state = RobotState::AwaitingSync2;
                } else if is_bare(2) && self.state == RobotState::AwaitingSync2 {
                    match self.identity.encode() {
                        Ok(reply) => self.transmit.push_back(reply),
                        // An identity that cannot be encoded is the emulator's bug; answer with an empty one.
                        Err(_) => self.echo(2),
                    }
                    self.state = RobotState::AwaitingOpen;
                    self.events.push_back(RobotEvent::Identified);
                } else if (frame.kind == 1 || frame.kind == 2) && frame.payload.is_empty() {
                    // Out of sequence: answered with the number received, as AMRISim does; no progress.
                    self.echo(frame.kind);
                }
            }
            RobotState::AwaitingOpen => match frame.kind {
                1 => self.open(now),
                0 if frame.payload.is_empty() => {
                    // A client restarting its handshake.
                    self.echo(0);
                    self.state = RobotState::AwaitingSync1;
                }
                2 => self.close(),
                _ => {}
            },
            RobotState::Open => match Command::decode(&frame, CommandPhase::Session) {
                Ok(Command::Pulse) | Ok(Command::Open(_)) => {}
                Ok(Command::Close(_)) => self.close(),
                Ok(cmd) => {
                    self.apply(&cmd);
                    self.events.push_back(RobotEvent::Command(cmd));
                }
                Err(error) => {
                    self.bad_commands += 1;
                    self.events.push_back(RobotEvent::BadCommand {
                        number: frame.kind,
                        error,
                    });
                }
            },
        }
    }

    fn echo(&mut self, number: u8) {
        self.transmit
            .push_back(Frame::new(number, []).encode().unwrap_or_default());
    }

    fn open(&mut self, now: Time) {
        self.state = RobotState::Open;
        self.motors_enabled = false;
        self.last_client_packet = Some(now);
        self.events.push_back(RobotEvent::Opened);
    }

    fn close(&mut self) {
        self.state = RobotState::AwaitingSync0;
        self.motors_enabled = false;
        self.sonar_enabled = false;
        self.gyro_enabled = false;
        self.encoder_mode = EncoderMode::Off;
        self.events.push_back(RobotEvent::Closed);
    }

    fn apply(&mut self, cmd: &Command) {
        match *cmd {
            Command::Enable(on) => self.motors_enabled = on,
            Command::Sonar(on) => self.sonar_enabled = on,
            Command::Gyro(on) => self.gyro_enabled = on,
            Command::Encoder(n) => {
                self.encoder_mode = match n {
                    ..=0 => EncoderMode::Off,
                    1 => EncoderMode::Once,
                    _ => EncoderMode::Continuous,
                }
            }
            _ => {}
        }
    }

    /// Next bytes to write to the client.
    pub fn poll_transmit(&mut self) -> Option<Vec<u8>> {
        self.transmit.pop_front()
    }

    /// Next event for the emulator.
    pub fn poll_event(&mut self) -> Option<RobotEvent> {
        self.events.pop_front()
    }

    pub fn state(&self) -> RobotState {
        self.state
    }

    /// A session is open: SIPs should be streaming.
    pub fn is_open(&self) -> bool {
        self.state == RobotState::Open
    }

    /// The session is open and no client packet arrived for the watchdog period: the motors must stop until the
    /// next packet.
    pub fn watchdog_expired(&self, now: Time) -> bool {
        self.is_open()
            && self
                .last_client_packet
                .is_some_and(|t| now.saturating_sub(t) >= self.watchdog)
    }

    /// When the watchdog will expire if no packet arrives, while open.
    pub fn watchdog_deadline(&self) -> Option<Time> {
        self.last_client_packet
            .filter(|_| self.is_open())
            .map(|t| t + self.watchdog)
    }

    /// Time of the last valid client packet.
    pub fn last_client_packet(&self) -> Option<Time> {
        self.last_client_packet
    }

    /// ENABLE state; off after OPEN and CLOSE.
    pub fn motors_enabled(&self) -> bool {
        self.motors_enabled
    }

    pub fn sonar_enabled(&self) -> bool {
        self.sonar_enabled
    }

    /// GYRO 1 received: send a GYROpac before each SIP.
    pub fn gyro_enabled(&self) -> bool {
        self.gyro_enabled
    }

    /// Whether ENCODER packets are wanted; [`Once`](EncoderMode::Once) turns to off when one is sent.
    pub fn encoder_mode(&self) -> EncoderMode {
        self.encoder_mode
    }

    /// Command frames that could not be decoded during sessions.
    pub fn bad_commands(&self) -> u64 {
        self.bad_commands
    }

    pub fn decoder_stats(&self) -> DecoderStats {
        self.decoder.stats()
    }

    /// Queues a SIP.
    pub fn send_sip(&mut self, sip: &StandardSip) -> Result<(), EncodeError> {
        self.transmit.push_back(sip.encode()?);
        Ok(())
    }

    /// Queues an ENCODER packet (and ends a one-shot request).
    pub fn send_encoder(&mut self, packet: &EncoderPacket) -> Result<(), EncodeError> {
        self.transmit.push_back(packet.encode()?);
        if self.encoder_mode == EncoderMode::Once {
            self.encoder_mode = EncoderMode::Off;
        }
        Ok(())
    }

    /// Queues a GYROpac.
    pub fn send_gyro(&mut self, packet: &GyroPacket) -> Result<(), EncodeError> {
        self.transmit.push_back(packet.encode()?);
        Ok(())
    }

    /// Queues a CONFIG packet (the answer to [`Command::RequestConfig`]).
    pub fn send_config(&mut self, packet: &ConfigPacket) -> Result<(), EncodeError> {
        self.transmit.push_back(packet.encode()?);
        Ok(())
    }

    /// Queues any other frame.
    pub fn send_frame(&mut self, frame: &Frame) -> Result<(), EncodeError> {
        self.transmit.push_back(frame.encode()?);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Time {
        Duration::from_millis(v)
    }

    fn drain(r: &mut RobotSession) -> Vec<Vec<u8>> {
        std::iter::from_fn(|| r.poll_transmit()).collect()
    }

    fn events(r: &mut RobotSession) -> Vec<RobotEvent> {
        std::iter::from_fn(|| r.poll_event()).collect()
    }

    fn open_session(r: &mut RobotSession, open: &Command, now: Time) {
        let mut input = b"WMS2\r".to_vec();
        for c in [Command::Sync0, Command::Sync1, Command::Sync2, open.clone()] {
            input.extend(c.encode());
        }
        r.handle_input(&input, now);
    }

    #[test]
    fn handshake_skips_junk_and_accepts_both_open_forms() {
        for open in [Command::Open(None), Command::Open(Some(1))] {
            let mut r = RobotSession::new(Identity::new("emu", "Pioneer", "p2at"));
            open_session(&mut r, &open, ms(0));
            let out = drain(&mut r);
            assert_eq!(out[0], [0xFA, 0xFB, 3, 0, 0, 0]);
            assert_eq!(out[1], [0xFA, 0xFB, 3, 1, 0, 1]);
            assert_eq!(out[2], Identity::new("emu", "Pioneer", "p2at").encode().unwrap());
            assert_eq!(out.len(), 3);
            assert_eq!(events(&mut r), vec![RobotEvent::Identified, RobotEvent::Opened]);
            assert!(r.is_open());
            assert!(!r.motors_enabled());
            assert_eq!(r.decoder_stats().skipped_bytes, 5);
        }
    }

    #[test]
    fn byte_at_a_time_handshake() {
        let mut r = RobotSession::new(Identity::new("emu", "Pioneer", "pionat"));
        let mut input = Vec::new();
        for c in [Command::Sync0, Command::Sync1, Command::Sync2, Command::Open(None)] {
            input.extend(c.encode());
        }
        for (i, b) in input.iter().enumerate() {
            r.handle_input(&[*b], ms(i as u64));
        }
        assert!(r.is_open());
    }

    #[test]
    fn out_of_sequence_sync_is_echoed_without_progress() {
        let mut r = RobotSession::new(Identity::default());
        r.handle_input(&Command::Sync1.encode(), ms(0));
        assert_eq!(drain(&mut r), vec![Command::Sync1.encode()]);
        assert_eq!(r.state(), RobotState::AwaitingSync0);
        r.handle_input(&Command::Sync0.encode(), ms(1));
        r.handle_input(&Command::Sync2.encode(), ms(2));
        assert_eq!(r.state(), RobotState::AwaitingSync1);
    }

    #[test]
    fn commands_watchdog_and_close() {
        let mut r = RobotSession::new(Identity::new("emu", "Pioneer", "p2at"));
        open_session(&mut r, &Command::Open(Some(1)), ms(0));
        events(&mut r);
        let mut input = Command::Enable(true).encode();
        input.extend(Command::Vel(300).encode());
        input.extend(Command::Gyro(true).encode());
        input.extend(Command::Encoder(1).encode());
        input.extend(Command::Pulse.encode());
        r.handle_input(&input, ms(100));
        assert_eq!(
            events(&mut r),
            vec![
                RobotEvent::Command(Command::Enable(true)),
                RobotEvent::Command(Command::Vel(300)),
                RobotEvent::Command(Command::Gyro(true)),
                RobotEvent::Command(Command::Encoder(1)),
            ]
        );
        assert!(r.motors_enabled() && r.gyro_enabled());
        assert_eq!(r.encoder_mode(), EncoderMode::Once);
        r.send_encoder(&EncoderPacket { left: 1, right: 2 }).unwrap();
        assert_eq!(r.encoder_mode(), EncoderMode::Off);

        assert!(!r.watchdog_expired(ms(2099)));
        assert!(r.watchdog_expired(ms(2100)));
        assert_eq!(r.watchdog_deadline(), Some(ms(2100)));
        r.handle_input(&Command::Pulse.encode(), ms(2500));
        assert!(!r.watchdog_expired(ms(2600)));

        r.handle_input(&Frame::new(11, [0x42]).encode().unwrap(), ms(2600));
        assert!(matches!(
            events(&mut r)[..],
            [RobotEvent::BadCommand { number: 11, .. }]
        ));
        assert_eq!(r.bad_commands(), 1);

        r.handle_input(&Command::Close(None).encode(), ms(2700));
        assert_eq!(events(&mut r), vec![RobotEvent::Closed]);
        assert_eq!(r.state(), RobotState::AwaitingSync0);
        assert!(!r.motors_enabled() && !r.gyro_enabled());
        assert!(!r.watchdog_expired(ms(10_000)), "no watchdog outside a session");

        // A new session.
        open_session(&mut r, &Command::Open(None), ms(3000));
        assert!(r.is_open());
    }

    #[test]
    fn a_client_restarting_its_handshake_closes_the_stale_session_with_its_sync2() {
        let mut r = RobotSession::new(Identity::default());
        open_session(&mut r, &Command::Open(None), ms(0));
        events(&mut r);
        drain(&mut r);
        r.handle_input(&Command::Sync0.encode(), ms(10)); // PULSE to the open session
        r.handle_input(&Command::Sync1.encode(), ms(20)); // OPEN again: ignored
        assert!(r.is_open());
        assert!(drain(&mut r).is_empty());
        r.handle_input(&Command::Sync2.encode(), ms(30)); // CLOSE
        assert_eq!(events(&mut r), vec![RobotEvent::Closed]);
    }
}
