//! The robot task in-process against fake robots built from `p2os::robot`, over in-memory pipes, in real time.

use super::*;
use crate::clock::Clock;
use crate::devices::split_batches;
use crate::devices::status::{DeviceState, DeviceStatus};
use crate::devices::{DeviceContext, DeviceKind};
use crate::measurement::{GyroSource, Measurement};
use crate::recorder::RecordedChunk;
use crate::validation::{Checker, Validate};
use p2os::robot::{RobotEvent, RobotSession};
use p2os::{Command, ConfigPacket, GyroPacket, GyroReading, Identity, StandardSip};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

#[derive(Clone)]
struct FakeRobot {
    subclass: &'static str,
    left: i16,
    right: i16,
    /// Stops sending SIPs (but keeps the line open) after this long.
    silent_after: Option<Duration>,
    /// Closes its end of the line after this long.
    hangs_up_after: Option<Duration>,
    gyro_reading: u16,
    /// Sent in every SIP while the sonar is on.
    sonar: Vec<p2os::SonarReading>,
}

impl FakeRobot {
    fn new(subclass: &'static str) -> Self {
        FakeRobot {
            subclass,
            left: 100,
            right: 120,
            silent_after: None,
            hangs_up_after: None,
            gyro_reading: 500,
            sonar: Vec::new(),
        }
    }
}

type Log = Arc<Mutex<Vec<RobotEvent>>>;

async fn fake_robot(stream: DuplexStream, spec: FakeRobot, log: Log) {
    let (mut rd, mut wr) = tokio::io::split(stream);
    let start = tokio::time::Instant::now();
    let mut session = RobotSession::new(Identity::new("fake", "Pioneer", spec.subclass));
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    let mut buf = [0u8; 256];
    let mut x: u16 = 0;
    loop {
        if spec.hangs_up_after.is_some_and(|d| start.elapsed() >= d) {
            return;
        }
        tokio::select! {
            r = rd.read(&mut buf) => match r {
                Ok(0) | Err(_) => return,
                Ok(n) => {
                    session.handle_input(&buf[..n], start.elapsed());
                    while let Some(e) = session.poll_event() {
                        if e == RobotEvent::Command(Command::RequestConfig) {
                            let c = ConfigPacket { robot_type: Some("Pioneer".into()), subtype: Some(spec.subclass.into()), ..Default::default() };
                            session.send_config(&c).unwrap();
                        }
                        log.lock().unwrap().push(e);
                    }
                }
            },
            _ = tick.tick() => {
                let streaming = spec.silent_after.is_none_or(|d| start.elapsed() < d);
                if session.is_open() && streaming {
                    if session.gyro_enabled() {
                        let readings = vec![GyroReading { rate: spec.gyro_reading, temperature: 30 }; 4];
                        session.send_gyro(&GyroPacket { readings }).unwrap();
                    }
                    x = x.wrapping_add(50);
                    let sonar = if session.sonar_enabled() { spec.sonar.clone() } else { Vec::new() };
                    session.send_sip(&StandardSip { x, left_vel: spec.left, right_vel: spec.right, sonar, ..StandardSip::default() }).unwrap();
                }
            }
        }
        while let Some(b) = session.poll_transmit() {
            if wr.write_all(&b).await.is_err() {
                return;
            }
        }
    }
}

struct Harness {
    status: watch::Receiver<DeviceStatus>,
    measurements: mpsc::Receiver<Measurement>,
    commands: mpsc::Sender<MotionCommand>,
    sonar: watch::Receiver<SonarRing>,
    recorded: mpsc::UnboundedReceiver<RecordedChunk>,
    cancel: CancellationToken,
    task: JoinHandle<()>,
    robots: Arc<Mutex<VecDeque<FakeRobot>>>,
    logs: Arc<Mutex<Vec<Log>>>,
    connects: Arc<AtomicUsize>,
}

fn start(config: RobotConfig, robots: Vec<FakeRobot>) -> Harness {
    let (mtx, batches) = mpsc::channel(1024);
    let (measurements, recorded) = split_batches(batches);
    let (stx, status) = watch::channel(DeviceStatus::new(DeviceKind::Robot, "fake"));
    let (commands, crx) = mpsc::channel(16);
    let cancel = CancellationToken::new();
    let ctx = DeviceContext {
        clock: Clock::new(),
        measurements: mtx,
        status: stx,
        state_changed: Default::default(),
        record: true,
        cancel: cancel.clone(),
    };
    let queue = Arc::new(Mutex::new(VecDeque::from(robots)));
    let logs: Arc<Mutex<Vec<Log>>> = Arc::default();
    let connects = Arc::new(AtomicUsize::new(0));
    let (q, l, c) = (queue.clone(), logs.clone(), connects.clone());
    let connect = move || {
        c.fetch_add(1, Ordering::SeqCst);
        let next = q.lock().unwrap().pop_front();
        let result = match next {
            None => Err(std::io::Error::new(std::io::ErrorKind::NotFound, "no robot plugged in")),
            Some(spec) => {
                let (ours, theirs) = tokio::io::duplex(4096);
                let log = Log::default();
                l.lock().unwrap().push(log.clone());
                tokio::spawn(fake_robot(theirs, spec, log));
                Ok(ours)
            }
        };
        async move { result }
    };
    let (channels, sonar) = RobotChannels::new(crx);
    let task = tokio::spawn(run_with(config, ctx, channels, connect));
    Harness {
        sonar,
        status,
        measurements,
        commands,
        recorded,
        cancel,
        task,
        robots: queue,
        logs,
        connects,
    }
}

impl Harness {
    async fn wait_status(&mut self, what: &str, pred: impl FnMut(&DeviceStatus) -> bool) -> DeviceStatus {
        let found = match tokio::time::timeout(Duration::from_secs(10), self.status.wait_for(pred)).await {
            Ok(Ok(s)) => Some(s.clone()),
            _ => None,
        };
        found.unwrap_or_else(|| panic!("timed out waiting for {what}; status {:?}", *self.status.borrow()))
    }

    /// Measurements arriving over the next `d`.
    async fn collect(&mut self, d: Duration) -> Vec<Measurement> {
        let mut out = Vec::new();
        let end = tokio::time::Instant::now() + d;
        while let Ok(Some(m)) = tokio::time::timeout_at(end, self.measurements.recv()).await {
            out.push(m);
        }
        out
    }

    fn robot_events(&self, session: usize) -> Vec<RobotEvent> {
        self.logs.lock().unwrap()[session].lock().unwrap().clone()
    }

    fn robot_commands(&self, session: usize) -> Vec<Command> {
        self.robot_events(session)
            .into_iter()
            .filter_map(|e| match e {
                RobotEvent::Command(c) => Some(c),
                _ => None,
            })
            .collect()
    }

    async fn stop(mut self) -> Self {
        self.cancel.cancel();
        tokio::time::timeout(Duration::from_secs(2), &mut self.task)
            .await
            .expect("task ends within 2 s of cancellation")
            .unwrap();
        self
    }
}

#[tokio::test]
async fn streams_wheel_speeds_odometry_and_gyropac_from_a_pionat() {
    let config = RobotConfig {
        gyropac: true,
        ..RobotConfig::default()
    };
    let mut h = start(config, vec![FakeRobot::new("pionat")]);
    let s = h.wait_status("connected", |s| s.state == DeviceState::Connected).await;
    assert_eq!(s.identity.get("subclass").map(String::as_str), Some("pionat"));
    assert_eq!(s.identity.get("name").map(String::as_str), Some("fake"));
    assert_eq!(s.identity.get("model").map(String::as_str), Some("pionat"));
    let got = h.collect(Duration::from_millis(1050)).await;
    let wheels: Vec<_> = got
        .iter()
        .filter_map(|m| match m {
            Measurement::Wheels(w) => Some(w.clone()),
            _ => None,
        })
        .collect();
    assert!((9..=12).contains(&wheels.len()), "{} SIPs in ~1 s", wheels.len());
    for w in &wheels {
        assert!((w.left - 100.0 * 2.5332).abs() < 1e-9, "left {}", w.left);
        assert!((w.right - 120.0 * 2.5332).abs() < 1e-9, "right {}", w.right);
    }
    // Each SIP moves x by 50 units of 0.07 mm.
    for pair in wheels.windows(2) {
        let dx = pair[1].odometry.unwrap().x - pair[0].odometry.unwrap().x;
        assert!((dx - 50.0 * 0.07 / 1000.0).abs() < 1e-12, "dx {dx}");
        assert!(pair[1].t > pair[0].t);
    }
    let gyro: Vec<_> = got
        .iter()
        .filter_map(|m| match m {
            Measurement::Gyro(g) => Some(g.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(gyro.len(), 4 * wheels.len(), "4 readings before each SIP");
    let want = 12.0 * 5.0 / 1023.0 * 120.0 * 1.626;
    for g in &gyro {
        assert_eq!(g.source, GyroSource::Gyropac);
        assert!((g.rate - want).abs() < 1e-9, "rate {}", g.rate);
    }
    for quad in gyro.chunks(4) {
        assert!((quad[3].t - quad[0].t - 0.075).abs() < 1e-9);
    }
    let s = h.status.borrow().clone();
    assert!(s.frames >= 2 * wheels.len() as u64);
    assert_eq!(s.rejects, 0);
    assert!(s.rate_hz > 8.0 && s.rate_hz < 12.0, "rate {}", s.rate_hz);
    let mut h = h.stop().await;
    assert!(h.robot_commands(0).contains(&Command::Gyro(true)));
    assert!(h.robot_commands(0).contains(&Command::Sonar(false)));
    // Replaying the raw recording through a fresh RobotIngest gives exactly what the live task emitted.
    let mut live = got;
    while let Ok(m) = h.measurements.try_recv() {
        live.push(m);
    }
    let mut chunks = Vec::new();
    while let Ok(c) = h.recorded.try_recv() {
        chunks.push(c);
    }
    assert!(
        chunks.len() >= wheels.len(),
        "every read recorded ({} chunks)",
        chunks.len()
    );
    let mut replay = RobotIngest::new(&RobotConfig {
        gyropac: true,
        ..RobotConfig::default()
    });
    let mut replayed = Vec::new();
    for c in &chunks {
        replay.push(c.t, &c.bytes, &mut replayed);
    }
    assert_eq!(replayed, live);
}

#[tokio::test]
async fn motion_commands_are_sent_resent_and_stopped_with_close_on_cancel() {
    let mut h = start(RobotConfig::default(), vec![FakeRobot::new("p2at")]);
    h.wait_status("connected", |s| s.state == DeviceState::Connected).await;
    h.commands
        .send(MotionCommand::Velocity {
            mm_s: 200.0,
            deg_s: -15.0,
        })
        .await
        .unwrap();
    h.collect(Duration::from_millis(1200)).await;
    let cmds = h.robot_commands(0);
    let vels = cmds.iter().filter(|c| **c == Command::Vel(200)).count();
    assert!((3..=4).contains(&vels), "VEL 200 sent {vels} times in 1.2 s");
    assert_eq!(cmds.iter().filter(|c| **c == Command::RotVel(-15)).count(), vels);
    let enable = cmds.iter().position(|c| *c == Command::Enable(true)).expect("ENABLE 1");
    assert!(enable < cmds.iter().position(|c| *c == Command::Vel(200)).unwrap());
    let h = h.stop().await;
    let events = h.robot_events(0);
    let tail: Vec<_> = events.iter().rev().take(4).rev().cloned().collect();
    assert_eq!(
        tail,
        vec![
            RobotEvent::Command(Command::Vel(0)),
            RobotEvent::Command(Command::RotVel(0)),
            RobotEvent::Command(Command::Stop),
            RobotEvent::Closed,
        ]
    );
}

#[tokio::test]
async fn a_silent_robot_is_lost_and_reconnected() {
    let config = RobotConfig {
        sip_timeout: 0.5,
        ..RobotConfig::default()
    };
    let silent = FakeRobot {
        silent_after: Some(Duration::from_millis(600)),
        ..FakeRobot::new("p2at")
    };
    let mut h = start(config, vec![silent, FakeRobot::new("p2at")]);
    h.wait_status("connected", |s| s.state == DeviceState::Connected).await;
    let lost = h.wait_status("lost", |s| s.state == DeviceState::Lost).await;
    assert!(
        lost.message.as_deref().unwrap_or("").contains("no SIP"),
        "{:?}",
        lost.message
    );
    let back = h
        .wait_status("reconnected", |s| {
            s.state == DeviceState::Connected && s.reconnects == 1
        })
        .await;
    assert_eq!(back.identity.get("subclass").map(String::as_str), Some("p2at"));
    let got = h.collect(Duration::from_millis(500)).await;
    assert!(got
        .iter()
        .any(|m| matches!(m, Measurement::Wheels(w) if w.left == 100.0)));
    assert_eq!(h.connects.load(Ordering::SeqCst), 2);
    h.stop().await;
}

#[tokio::test]
async fn a_hang_up_is_lost_and_an_absent_port_is_retried_with_backoff() {
    let hangs_up = FakeRobot {
        hangs_up_after: Some(Duration::from_millis(500)),
        ..FakeRobot::new("p2at")
    };
    let mut h = start(RobotConfig::default(), vec![hangs_up]);
    h.wait_status("connected", |s| s.state == DeviceState::Connected).await;
    let lost = h.wait_status("lost", |s| s.state == DeviceState::Lost).await;
    assert!(lost.message.is_some());
    // Now nothing is plugged in: attempts back off 100, 200, 400, 800 ms, then once a second, rather than spinning.
    let before = h.connects.load(Ordering::SeqCst);
    h.collect(Duration::from_millis(1000)).await;
    let attempts = h.connects.load(Ordering::SeqCst) - before;
    assert!((2..=5).contains(&attempts), "{attempts} open attempts in 1 s");
    h.collect(Duration::from_millis(3000)).await;
    let attempts = h.connects.load(Ordering::SeqCst) - before;
    assert!((5..=8).contains(&attempts), "{attempts} open attempts in 4 s");
    assert_eq!(h.status.borrow().state, DeviceState::Lost);
    // Plugged back in: picked up at the next attempt.
    h.robots.lock().unwrap().push_back(FakeRobot::new("p2at"));
    h.wait_status("reconnected", |s| {
        s.state == DeviceState::Connected && s.reconnects == 1
    })
    .await;
    h.stop().await;
}

#[test]
fn config_defaults_and_validation() {
    let c: RobotConfig = toml::from_str("").unwrap();
    assert_eq!(c, RobotConfig::default());
    assert_eq!(c.path, std::path::PathBuf::from("/dev/ttyUSB0"));
    assert_eq!(
        (c.baud, c.sip_timeout, c.request_config, c.gyropac),
        (9600, 1.0, true, false)
    );
    let problems = |s: &str| {
        let mut check = Checker::default();
        toml::from_str::<RobotConfig>(s).unwrap().validate(&mut check);
        check.problems().iter().map(|(k, _)| k.clone()).collect::<Vec<_>>()
    };
    assert!(problems("model = \"P2AT\"\n[factors]\ndist_conv = 1.3\n").is_empty());
    assert_eq!(
        toml::from_str::<RobotConfig>("[factors]\ndist_conv = 1.3")
            .unwrap()
            .factors
            .dist_conv,
        Some(1.3)
    );
    assert!(toml::from_str::<RobotConfig>("bogus = 1").is_err());
    assert!(toml::from_str::<RobotConfig>("[factors]\nbogus = 1").is_err());
    assert_eq!(problems("model = \"roomba\""), ["model"]);
    assert_eq!(problems("sip_timeout = 0.0\nbaud = 0"), ["baud", "sip_timeout"]);
    assert_eq!(problems("[factors]\nvel_conv = -1.0"), ["factors.vel_conv"]);
    assert_eq!(
        problems("[gyropac_constants]\ncentre = 2000.0"),
        ["gyropac_constants.centre"]
    );
}

#[tokio::test]
async fn sonar_is_switched_on_and_its_readings_published_by_disc() {
    let config = RobotConfig {
        sonar: true,
        ..RobotConfig::default()
    };
    let robot = FakeRobot {
        sonar: vec![
            p2os::SonarReading { disc: 4, range: 2000 },
            p2os::SonarReading { disc: 15, range: 100 },
        ],
        ..FakeRobot::new("p2at")
    };
    let mut h = start(config, vec![robot]);
    h.wait_status("connected", |s| s.state == DeviceState::Connected).await;
    let ring = tokio::time::timeout(Duration::from_secs(2), h.sonar.wait_for(|r| r.sip >= 3))
        .await
        .expect("sonar readings within 2 s")
        .unwrap()
        .clone();
    let readings: Vec<_> = ring.since(ring.sip - 1).collect();
    assert_eq!(readings.len(), 2, "both discs of the latest SIP");
    assert!((readings[0].range_m - 2000.0 * 0.268 / 1000.0).abs() < 1e-9);
    assert_eq!((readings[0].disc.x_m, readings[0].disc.y_m), (0.245, -0.027));
    assert!((readings[1].disc.theta_rad - 90f64.to_radians()).abs() < 1e-12);
    assert_eq!(ring.unknown_discs, 0);
    let h = h.stop().await;
    assert!(h.robot_commands(0).contains(&Command::Sonar(true)));
    assert!(!h.robot_commands(0).contains(&Command::Sonar(false)));
}
