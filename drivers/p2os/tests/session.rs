//! The client and robot state machines driven against each other in simulated time.

use p2os::client::{Client, ClientConfig, ClientEvent, ClientState};
use p2os::command::Command;
use p2os::packet::{Decoder, Frame};
use p2os::robot::{RobotEvent, RobotSession};
use p2os::{ConfigPacket, Identity, StandardSip, Time};
use std::time::Duration;

const STEP: Duration = Duration::from_millis(10);
const SIP_CYCLE: Duration = Duration::from_millis(100);

fn ms(v: u64) -> Time {
    Duration::from_millis(v)
}

/// A robot emulator around the robot session: SIPs every 100 ms while open, CONFIG on request.
struct Robot {
    session: RobotSession,
    /// Reads and answers; false is a robot that is switched off (or a cable that is out).
    alive: bool,
    /// Streams SIPs while open; false is a robot whose SIPs stop.
    streams: bool,
    /// Streams SIPs whatever its session state and ignores everything it is sent (a session that cannot be
    /// closed, such as another client's behind a splitter).
    always_streams: bool,
    answers_config: bool,
    next_sip: Time,
    events: Vec<(Time, RobotEvent)>,
    received: Vec<(Time, Frame)>,
    rx_decoder: Decoder,
    sip: StandardSip,
}

impl Robot {
    fn new() -> Self {
        Robot {
            session: RobotSession::new(Identity::new("emu", "Pioneer", "p2at")),
            alive: true,
            streams: true,
            always_streams: false,
            answers_config: true,
            next_sip: Time::ZERO,
            events: Vec::new(),
            received: Vec::new(),
            rx_decoder: Decoder::new(),
            sip: StandardSip {
                left_vel: 100,
                right_vel: 120,
                ..StandardSip::default()
            },
        }
    }

    fn input(&mut self, bytes: &[u8], now: Time) {
        if !self.alive || self.always_streams {
            return;
        }
        self.rx_decoder.push(bytes);
        while let Some(f) = self.rx_decoder.next_frame() {
            self.received.push((now, f));
        }
        let was_open = self.session.is_open();
        self.session.handle_input(bytes, now);
        if !was_open && self.session.is_open() {
            self.next_sip = now + SIP_CYCLE;
        }
        while let Some(e) = self.session.poll_event() {
            if e == RobotEvent::Command(Command::RequestConfig) && self.answers_config {
                let c = ConfigPacket {
                    robot_type: Some("Pioneer".into()),
                    subtype: Some("p2at".into()),
                    ..Default::default()
                };
                self.session.send_config(&c).unwrap();
            }
            self.events.push((now, e));
        }
    }

    fn tick(&mut self, now: Time) {
        let open = self.session.is_open() || self.always_streams;
        if self.alive && self.streams && open && now >= self.next_sip {
            self.sip.x = self.sip.x.wrapping_add(10);
            self.session.send_sip(&self.sip).unwrap();
            self.next_sip += SIP_CYCLE;
        }
    }

    fn output(&mut self) -> Vec<Vec<u8>> {
        let out: Vec<_> = std::iter::from_fn(|| self.session.poll_transmit()).collect();
        if self.alive {
            out
        } else {
            Vec::new()
        }
    }

    fn commands(&self) -> Vec<(Time, Command)> {
        self.events
            .iter()
            .filter_map(|(t, e)| match e {
                RobotEvent::Command(c) => Some((*t, c.clone())),
                _ => None,
            })
            .collect()
    }
}

struct Sim {
    now: Time,
    client: Client,
    robot: Robot,
    events: Vec<(Time, ClientEvent)>,
    sent: Vec<(Time, Vec<u8>)>,
}

impl Sim {
    fn new(config: ClientConfig) -> Self {
        Sim {
            now: Time::ZERO,
            client: Client::new(config, Time::ZERO),
            robot: Robot::new(),
            events: Vec::new(),
            sent: Vec::new(),
        }
    }

    fn step(&mut self) {
        if self.client.poll_timeout().is_some_and(|t| t <= self.now) {
            self.client.handle_timeout(self.now);
        }
        while let Some(b) = self.client.poll_transmit(self.now) {
            self.sent.push((self.now, b.clone()));
            self.robot.input(&b, self.now);
        }
        self.robot.tick(self.now);
        for b in self.robot.output() {
            self.client.handle_input(&b, self.now);
        }
        while let Some(b) = self.client.poll_transmit(self.now) {
            self.sent.push((self.now, b.clone()));
            self.robot.input(&b, self.now);
        }
        while let Some(e) = self.client.poll_event() {
            self.events.push((self.now, e));
        }
        self.now += STEP;
    }

    fn run_until(&mut self, t: Time) {
        while self.now < t {
            self.step();
        }
    }

    /// Steps until the client is in `state`; returns the time of the step in which it got there.
    fn run_until_state(&mut self, state: ClientState, limit: Time) -> Time {
        let mut at = self.now;
        while self.client.state() != state {
            assert!(
                self.now < limit,
                "not {state:?} by {limit:?}; now {:?}",
                self.client.state()
            );
            at = self.now;
            self.step();
        }
        at
    }

    fn event_time(&self, pred: impl Fn(&ClientEvent) -> bool) -> Option<Time> {
        self.events.iter().find(|(_, e)| pred(e)).map(|(t, _)| *t)
    }

    fn sips(&self) -> usize {
        self.events
            .iter()
            .filter(|(_, e)| matches!(e, ClientEvent::Sip(_)))
            .count()
    }
}

#[test]
fn handshake_config_enable_and_sips() {
    let mut sim = Sim::new(ClientConfig::default());
    let up = sim.run_until_state(ClientState::Connected, ms(500));
    assert!(up <= ms(30), "connected at {up:?}");
    assert_eq!(sim.client.sync_attempts(), 1);
    let kinds: Vec<_> = sim.events.iter().map(|(_, e)| std::mem::discriminant(e)).collect();
    assert_eq!(
        kinds[0],
        std::mem::discriminant(&ClientEvent::Identified(Identity::default()))
    );
    assert!(matches!(&sim.events[0].1, ClientEvent::Identified(id) if *id == Identity::new("emu", "Pioneer", "p2at")));
    assert!(matches!(&sim.events[1].1, ClientEvent::Config(c) if c.subtype.as_deref() == Some("p2at")));
    assert!(matches!(sim.events[2].1, ClientEvent::Connected));
    assert!(sim.robot.session.motors_enabled(), "ENABLE 1 sent");
    sim.run_until(ms(2000));
    let n = sim.sips();
    assert!((18..=20).contains(&n), "{n} SIPs in 2 s");
    let first = sim.events.iter().find_map(|(_, e)| match e {
        ClientEvent::Sip(s) => Some(s.clone()),
        _ => None,
    });
    assert_eq!(first.map(|s| (s.left_vel, s.right_vel)), Some((100, 120)));
    assert_eq!(sim.client.decoder_stats().rejects(), 0);
    assert_eq!(sim.client.state(), ClientState::Connected);
}

#[test]
fn retries_a_silent_robot_then_connects() {
    let mut sim = Sim::new(ClientConfig::default());
    sim.robot.alive = false;
    sim.run_until(ms(2500));
    assert_eq!(sim.client.state(), ClientState::Syncing { step: 0 });
    // One SYNC0 per second of silence.
    let sync0_times: Vec<_> = sim
        .sent
        .iter()
        .filter(|(_, b)| *b == Command::Sync0.encode())
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(sync0_times, vec![ms(0), ms(1000), ms(2000)]);
    sim.robot.alive = true;
    let up = sim.run_until_state(ClientState::Connected, ms(5000));
    // Three steps of 10 ms for SYNC1, SYNC2 and the CONFIG reply.
    assert_eq!(up, ms(3030));
    assert_eq!(sim.client.sync_attempts(), 4);
}

#[test]
fn gives_up_on_a_robot_that_never_answers() {
    let config = ClientConfig {
        max_sync_attempts: 3,
        ..ClientConfig::default()
    };
    let mut sim = Sim::new(config);
    sim.robot.alive = false;
    let failed = sim.run_until_state(ClientState::Failed, ms(10_000));
    assert_eq!(failed, ms(3000));
    assert!(sim
        .events
        .iter()
        .any(|(_, e)| *e == ClientEvent::HandshakeFailed { attempts: 3 }));
    assert_eq!(sim.client.poll_timeout(), None);
}

#[test]
fn closes_a_stale_session_that_is_still_streaming() {
    let mut sim = Sim::new(ClientConfig::default());
    sim.run_until_state(ClientState::Connected, ms(500));
    sim.run_until(ms(1000));
    // The first client dies without CLOSE; the robot keeps streaming. A new client starts.
    sim.client = Client::new(ClientConfig::default(), sim.now);
    sim.events.clear();
    let restart = sim.now;
    let up = sim.run_until_state(ClientState::Connected, restart + ms(3000));
    let stale = sim
        .event_time(|e| *e == ClientEvent::StaleSession)
        .expect("stale session seen");
    assert!(stale <= restart + ms(110), "stale at {stale:?}");
    let closed = sim
        .robot
        .events
        .iter()
        .filter(|(_, e)| *e == RobotEvent::Closed)
        .count();
    assert_eq!(closed, 1, "the robot's stale session was closed once");
    assert_eq!(sim.client.sync_attempts(), 2);
    // CLOSE, then 300 ms without SIPs, then a fresh handshake.
    assert!(
        up >= stale + ms(300) && up <= stale + ms(450),
        "up {up:?} stale {stale:?}"
    );
    assert!(sim.robot.session.is_open());
}

#[test]
fn pulses_every_500_ms_when_idle_and_not_when_busy() {
    let mut sim = Sim::new(ClientConfig::default());
    let up = sim.run_until_state(ClientState::Connected, ms(500));
    sim.run_until(up + ms(3000));
    let pulses: Vec<_> = sim
        .robot
        .received
        .iter()
        .filter(|(t, f)| *t > up && f.kind == 0 && f.payload.is_empty())
        .map(|(t, _)| *t)
        .collect();
    // The last command (ENABLE) went out at `up`; then one PULSE per 500 ms.
    assert_eq!(pulses.len(), 5, "{pulses:?}");
    assert_eq!(pulses[0], up + ms(500));
    for w in pulses.windows(2) {
        assert_eq!(w[1] - w[0], ms(500));
    }
    for t in (0..300).map(|i| up + ms(10 * i)) {
        assert!(!sim.robot.session.watchdog_expired(t));
    }
    // Busy: a VEL every 200 ms means nothing else is needed.
    let busy_from = sim.now;
    while sim.now < busy_from + ms(2000) {
        if (sim.now - busy_from).as_millis().is_multiple_of(200) {
            sim.client.queue(Command::Vel(100));
        }
        sim.step();
    }
    let pulses = sim
        .robot
        .received
        .iter()
        .filter(|(t, f)| *t >= busy_from && f.kind == 0)
        .count();
    assert_eq!(pulses, 0);
    assert_eq!(
        sim.robot
            .commands()
            .iter()
            .filter(|(t, c)| *t >= busy_from && *c == Command::Vel(100))
            .count(),
        10
    );
}

#[test]
fn lost_when_sips_stop_for_the_timeout() {
    let config = ClientConfig {
        sip_timeout: ms(1000),
        ..ClientConfig::default()
    };
    let mut sim = Sim::new(config);
    sim.run_until_state(ClientState::Connected, ms(500));
    sim.run_until(ms(1500));
    sim.robot.streams = false;
    let last_sip = sim
        .events
        .iter()
        .rev()
        .find(|(_, e)| matches!(e, ClientEvent::Sip(_)))
        .unwrap()
        .0;
    let lost = sim.run_until_state(ClientState::Lost, ms(5000));
    let silent_for = sim.events.iter().find_map(|(_, e)| match e {
        ClientEvent::Lost { silent_for } => Some(*silent_for),
        _ => None,
    });
    assert_eq!(silent_for, Some(ms(1000)));
    assert_eq!(lost - last_sip, ms(1000));
    assert_eq!(sim.client.poll_timeout(), None);
    assert_eq!(sim.client.poll_transmit(sim.now), None);
}

#[test]
fn commands_queued_early_wait_for_the_session_and_close_stops_the_robot() {
    let mut sim = Sim::new(ClientConfig::default());
    sim.client.queue(Command::Gyro(true));
    sim.run_until_state(ClientState::Connected, ms(500));
    sim.run_until(ms(300));
    let cmds: Vec<_> = sim.robot.commands().into_iter().map(|(_, c)| c).collect();
    assert_eq!(
        cmds,
        vec![Command::RequestConfig, Command::Enable(true), Command::Gyro(true)]
    );
    assert!(sim.robot.session.gyro_enabled());
    sim.client.queue(Command::Vel(200));
    sim.step();
    sim.client.close();
    sim.step();
    let cmds: Vec<_> = sim.robot.commands().into_iter().map(|(_, c)| c).skip(3).collect();
    assert_eq!(
        cmds,
        vec![Command::Vel(200), Command::Vel(0), Command::RotVel(0), Command::Stop]
    );
    assert_eq!(
        sim.robot.events.last().map(|(_, e)| e.clone()),
        Some(RobotEvent::Closed)
    );
    assert!(!sim.robot.session.is_open());
    assert_eq!(sim.client.state(), ClientState::Closed);
}

#[test]
fn goes_on_without_config_after_its_timeout() {
    let mut sim = Sim::new(ClientConfig::default());
    sim.robot.answers_config = false;
    let up = sim.run_until_state(ClientState::Connected, ms(2000));
    let asked = sim
        .robot
        .commands()
        .iter()
        .find(|(_, c)| *c == Command::RequestConfig)
        .map(|(t, _)| *t)
        .unwrap();
    assert_eq!(up - asked, ms(1000));
    assert!(sim.events.iter().any(|(_, e)| *e == ClientEvent::ConfigTimeout));
    // SIPs were delivered while waiting.
    assert!(sim.sips() >= 9);
}

#[test]
fn robot_watchdog_expires_when_the_client_goes_quiet() {
    let mut sim = Sim::new(ClientConfig::default());
    sim.run_until_state(ClientState::Connected, ms(500));
    sim.run_until(ms(1000));
    let last = sim.robot.session.last_client_packet().unwrap();
    // The client process hangs: nothing more reaches the robot.
    let robot = &sim.robot.session;
    assert!(!robot.watchdog_expired(last + ms(1990)));
    assert!(robot.watchdog_expired(last + ms(2000)));
}

#[test]
fn a_stale_session_that_will_not_close_fails_the_handshake_in_bounded_time() {
    let config = ClientConfig {
        max_sync_attempts: 3,
        ..ClientConfig::default()
    };
    let mut sim = Sim::new(config);
    sim.robot.always_streams = true;
    let failed = sim.run_until_state(ClientState::Failed, ms(60_000));
    // Each attempt: 10 CLOSEs 300 ms apart.
    assert!(failed <= ms(3 * 10 * 310 + 500), "failed at {failed:?}");
    let with_arg = sim
        .sent
        .iter()
        .filter(|(_, b)| *b == Command::Close(Some(1)).encode())
        .count();
    let bare = sim
        .sent
        .iter()
        .filter(|(_, b)| *b == Command::Close(None).encode())
        .count();
    assert!(with_arg >= 10 && bare >= 10, "CLOSE 1 x{with_arg}, CLOSE x{bare}");
    assert!(sim
        .events
        .iter()
        .any(|(_, e)| *e == ClientEvent::HandshakeFailed { attempts: 3 }));
}
