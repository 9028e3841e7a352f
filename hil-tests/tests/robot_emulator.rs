//! The Pioneer AT emulator over a real pty, driven by the P2OS crate's client state machine, as the daemon's driver
//! drives it: handshake, SIPs at 10 Hz, odometry consistent with the world's encoders, watchdog stop after 2 s of
//! client silence, CLOSE and a new session, unplug and replug.

use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::Duration;

use hil_tests::emu::robot::{RobotEmulator, RobotEmulatorHandle, RobotEmulatorSettings, RobotModel};
use hil_tests::obstacles::{ObstacleField, Structure, StructureKind};
use hil_tests::pty::PtyDevice;
use hil_tests::world::{RobotSettings, SharedWorld, World};
use p2os::client::{Client, ClientConfig, ClientEvent, ClientState};
use p2os::{Command, StandardSip};
use rustix::fs::{Mode, OFlags};
use tokio::io::unix::AsyncFd;
use tokio::time::Instant;

/// The client's end of the line: the slave opened through the link, as a daemon opens a serial port.
struct Port {
    fd: AsyncFd<OwnedFd>,
}

impl Port {
    fn open(path: &Path) -> std::io::Result<Port> {
        let fd = rustix::fs::open(
            path,
            OFlags::RDWR | OFlags::NOCTTY | OFlags::NONBLOCK | OFlags::CLOEXEC,
            Mode::empty(),
        )?;
        // SAFETY: the AsyncFd owns the descriptor until it is dropped.
        let fd = unsafe { AsyncFd::register(fd) }?;
        Ok(Port { fd })
    }

    /// Reads what is there, waiting at most until `deadline`; Ok(None) on timeout, Ok(Some(0)) at end of file.
    async fn read_until(&self, buf: &mut [u8], deadline: Instant) -> std::io::Result<Option<usize>> {
        loop {
            let ready = tokio::time::timeout_at(deadline, self.fd.readable()).await;
            let mut guard = match ready {
                Err(_) => return Ok(None),
                Ok(g) => g?,
            };
            match guard.try_io(|fd| rustix::io::read(fd.get_ref().as_fd(), &mut *buf).map_err(Into::into)) {
                Ok(Ok(n)) => return Ok(Some(n)),
                // A hung-up pty reads as EIO on some paths and 0 on others; both mean the device is gone.
                Ok(Err(e)) if e.raw_os_error() == Some(5) => return Ok(Some(0)),
                Ok(Err(e)) => return Err(e),
                Err(_) => continue,
            }
        }
    }

    fn write(&self, data: &[u8]) -> std::io::Result<()> {
        let mut rest = data;
        while !rest.is_empty() {
            let n = rustix::io::write(self.fd.get_ref().as_fd(), rest)?;
            rest = &rest[n..];
        }
        Ok(())
    }
}

/// A client connection under test, with the events it produced and the times of its SIPs.
struct Driver {
    client: Client,
    port: Port,
    epoch: Instant,
    /// While true, the client's outgoing bytes are discarded (the client "hangs").
    mute: bool,
    sips: Vec<(Duration, StandardSip)>,
    events: Vec<ClientEvent>,
    eof: bool,
    /// When the client last actually wrote to the robot.
    last_sent: Instant,
}

impl Driver {
    fn new(link: &Path, epoch: Instant) -> Driver {
        let config = ClientConfig {
            sip_timeout: Duration::from_secs(3),
            ..ClientConfig::default()
        };
        Driver {
            client: Client::new(config, epoch.elapsed()),
            port: Port::open(link).expect("open the robot link"),
            epoch,
            mute: false,
            sips: Vec::new(),
            events: Vec::new(),
            eof: false,
            last_sent: Instant::now(),
        }
    }

    fn flush(&mut self) {
        let now = self.epoch.elapsed();
        while let Some(bytes) = self.client.poll_transmit(now) {
            if !self.mute {
                self.port.write(&bytes).expect("write to the robot");
                self.last_sent = Instant::now();
            }
        }
    }

    /// Runs the connection until `done` holds or `limit` passes; returns whether `done` held.
    async fn run_until(&mut self, limit: Duration, mut done: impl FnMut(&Driver) -> bool) -> bool {
        let end = Instant::now() + limit;
        let mut buf = [0u8; 1024];
        loop {
            self.flush();
            if done(self) {
                return true;
            }
            if Instant::now() >= end || self.eof {
                return false;
            }
            let wake = self
                .client
                .poll_timeout()
                .map(|t| self.epoch + t)
                .unwrap_or(end)
                .min(end)
                .min(Instant::now() + Duration::from_millis(50));
            match self.port.read_until(&mut buf, wake).await.expect("read from the robot") {
                Some(0) => self.eof = true,
                Some(n) => self.client.handle_input(&buf[..n], self.epoch.elapsed()),
                None => self.client.handle_timeout(self.epoch.elapsed()),
            }
            while let Some(ev) = self.client.poll_event() {
                if let ClientEvent::Sip(sip) = &ev {
                    self.sips.push((self.epoch.elapsed(), sip.clone()));
                }
                self.events.push(ev);
            }
        }
    }

    fn connected(&self) -> bool {
        self.client.state() == ClientState::Connected
    }
}

struct Rig {
    _dir: TempDir,
    link: PathBuf,
    world: SharedWorld,
    robot: RobotEmulatorHandle,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Drop for Rig {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn rig(tag: &str, robot: RobotSettings, model: RobotModel) -> Rig {
    rig_with(tag, robot, model, ObstacleField::default())
}

fn rig_with(tag: &str, robot: RobotSettings, model: RobotModel, obstacles: ObstacleField) -> Rig {
    let dir = std::env::temp_dir().join(format!("hil-robot-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut world = World::commanded(robot, 5);
    world.set_footprint(model.footprint());
    world.set_obstacles(obstacles);
    let world = SharedWorld::new(world);
    let clock = world.spawn_realtime();
    let device = PtyDevice::create(&dir, "robot").unwrap();
    let link = device.link_path().to_path_buf();
    let settings = RobotEmulatorSettings {
        model,
        ..RobotEmulatorSettings::default()
    };
    let (handle, task) = RobotEmulator::new(settings, world.clone(), device).spawn();
    Rig {
        _dir: TempDir(dir),
        link,
        world,
        robot: handle,
        tasks: vec![clock, task],
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn handshake_sips_odometry_watchdog_close_and_new_session() {
    let robot = RobotSettings {
        alpha_left: 1.05,
        alpha_right: 1.05,
        beta: 200.0 / 180.0,
        ..RobotSettings::default()
    };
    let rig = rig("session", robot, RobotModel::Pionat);
    let epoch = Instant::now();
    let mut d = Driver::new(&rig.link, epoch);

    // Handshake, with the identity a Pioneer 1 AT gives.
    assert!(
        d.run_until(Duration::from_secs(10), |d| d.connected()).await,
        "connected"
    );
    let identity = d
        .events
        .iter()
        .find_map(|e| match e {
            ClientEvent::Identified(i) => Some(i.clone()),
            _ => None,
        })
        .expect("identity");
    assert_eq!(identity.class, "Pioneer");
    assert_eq!(identity.subclass, "pionat");
    assert!(
        d.events.iter().any(|e| matches!(e, ClientEvent::Config(_))),
        "CONFIG answered"
    );

    // SIPs at 10 Hz.
    let first = d.sips.len();
    let t0 = Instant::now();
    d.run_until(Duration::from_secs(2), |_| false).await;
    let elapsed = t0.elapsed().as_secs_f64();
    let count = d.sips.len() - first;
    let rate = count as f64 / elapsed;
    assert!(
        (8.5..=11.5).contains(&rate),
        "SIP rate {rate:.2} Hz ({count} in {elapsed:.2} s)"
    );

    // Drive 2.7 m at 450 mm/s, turning slowly for part of it, then stop. On a pionat (0.07 mm per unit) the 15-bit
    // x counter wraps after 2.29 m: the odometry the client unwraps from every SIP since connecting (the robot was
    // at rest at the firmware's origin) must equal the emulator's encoder odometry to the counter's resolution.
    let units = RobotModel::Pionat.units();
    let start_sip = d.sips.len();
    d.client.queue(Command::Vel(450));
    d.run_until(Duration::from_secs(2), |_| false).await;
    d.client.queue(Command::RotVel(10));
    d.run_until(Duration::from_secs(2), |_| false).await;
    // Wheel speeds: VEL 450 with RVEL 10 on a 0.6 m axle: 450 -/+ 52.4 mm/s, in 2.5332 mm/s units.
    let last = d.sips.last().unwrap().1.clone();
    assert!(last.moving, "moving SIP type");
    assert!(last.motors_enabled());
    let l = f64::from(last.left_vel) * units.vel_mm_s;
    let r = f64::from(last.right_vel) * units.vel_mm_s;
    assert!((l - 397.6).abs() < 4.0 && (r - 502.4).abs() < 4.0, "wheels {l} {r}");
    // The true motion carries alpha: the truth is 5 % faster than the encoders say.
    let truth = rig.world.truth();
    assert!(
        (truth.speed * 1000.0 - 1.05 * 450.0).abs() < 1.0,
        "true speed {}",
        truth.speed
    );
    d.client.queue(Command::RotVel(0));
    d.run_until(Duration::from_secs(2), |_| false).await;
    d.client.queue(Command::Vel(0));
    assert!(
        d.run_until(Duration::from_secs(5), |d| d
            .sips
            .last()
            .is_some_and(|(_, s)| !s.moving))
            .await,
        "stopped"
    );
    d.run_until(Duration::from_millis(300), |_| false).await;
    let mut odo = p2os::odometry::Odometry::new(&RobotModel::Pionat.params());
    let mut wrapped = false;
    for w in d.sips[..].windows(2) {
        wrapped |= i32::from(w[0].1.x) - i32::from(w[1].1.x) > 0x4000;
    }
    for (_, sip) in &d.sips[start_sip.saturating_sub(1)..] {
        odo.update(sip.x, sip.y, sip.th);
    }
    assert!(wrapped, "the x counter wrapped");
    let (fx, fy, fth) = rig.world.lock().odometry().pose();
    let pose = odo.pose();
    assert!(fx > 2400.0, "drove {fx} mm");
    assert!(
        (pose.x - fx).abs() < 0.1 && (pose.y - fy).abs() < 0.1,
        "client {pose:?} vs firmware {fx} {fy}"
    );
    assert!(
        (pose.turned - fth).abs() < units.angle_rad,
        "turned {} vs {fth}",
        pose.turned
    );

    d.client.queue(Command::Vel(200));
    assert!(
        d.run_until(Duration::from_secs(3), |_| rig.world.truth().speed > 0.2)
            .await,
        "driving again"
    );

    // The client goes silent: the robot must stop after its 2 s watchdog, not before.
    d.mute = true;
    let silent_from = d.last_sent;
    let stopped = d
        .run_until(Duration::from_secs(5), |_| rig.robot.stats().watchdog_stopped)
        .await;
    let silent_for = silent_from.elapsed().as_secs_f64();
    assert!(stopped, "watchdog stopped the robot");
    assert!(
        (1.9..2.8).contains(&silent_for),
        "stopped after {silent_for:.2} s of silence"
    );
    d.run_until(Duration::from_secs(3), |_| rig.world.truth().speed.abs() < 1e-6)
        .await;
    assert!(rig.world.truth().speed.abs() < 1e-6, "robot at rest");
    assert_eq!(rig.robot.stats().watchdog_stops, 1);

    // The client speaks again: the robot resumes its setpoints.
    d.mute = false;
    d.client.queue(Command::Pulse);
    assert!(
        d.run_until(Duration::from_secs(5), |_| rig.world.truth().speed > 0.15)
            .await,
        "moving again after the watchdog"
    );

    // CLOSE ends the session and stops the robot; the SIPs stop.
    d.client.close();
    d.flush();
    let closed = tokio::time::timeout(Duration::from_secs(5), async {
        while rig.robot.stats().closes < 1 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await;
    assert!(closed.is_ok(), "CLOSE seen by the robot");
    let sips_at_close = rig.robot.stats().sips_sent;
    tokio::time::sleep(Duration::from_millis(400)).await;
    assert_eq!(rig.robot.stats().sips_sent, sips_at_close, "no SIPs after CLOSE");
    assert!(!rig.world.lock().controller().enabled());
    drop(d);

    // A new session on the same line.
    let mut d2 = Driver::new(&rig.link, epoch);
    assert!(
        d2.run_until(Duration::from_secs(10), |d| d.connected()).await,
        "second session"
    );
    assert!(d2.run_until(Duration::from_secs(3), |d| d.sips.len() >= 5).await);
    assert_eq!(rig.robot.stats().sessions, 2);
    assert_eq!(rig.robot.stats().rejected_frames, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unplug_and_replug_then_the_client_reconnects_through_the_stale_session() {
    let rig = rig("replug", RobotSettings::default(), RobotModel::P2at);
    let epoch = Instant::now();
    let mut d = Driver::new(&rig.link, epoch);
    assert!(d.run_until(Duration::from_secs(10), |d| d.connected()).await);
    assert!(d.run_until(Duration::from_secs(2), |d| d.sips.len() >= 3).await);
    let identity_p2at = d
        .events
        .iter()
        .any(|e| matches!(e, ClientEvent::Identified(i) if i.subclass == "p2at"));
    assert!(identity_p2at);

    rig.robot.line().unplug().await;
    assert!(
        d.run_until(Duration::from_secs(3), |d| d.eof).await,
        "client sees the device vanish"
    );
    assert!(!rig.link.exists());
    drop(d);

    let replugged = Instant::now();
    rig.robot.line().replug().await.unwrap();
    // The robot kept its session through the unplug (a robot does not notice a pulled cable), so the new client
    // finds SIPs streaming during its handshake, closes the stale session and connects.
    let mut d = Driver::new(&rig.link, epoch);
    assert!(
        d.run_until(Duration::from_secs(10), |d| d.connected()).await,
        "reconnected"
    );
    let took = replugged.elapsed().as_secs_f64();
    assert!(took < 5.0, "reconnect took {took:.2} s");
    assert!(d.events.iter().any(|e| matches!(e, ClientEvent::StaleSession)));
    assert!(d.run_until(Duration::from_secs(2), |d| d.sips.len() >= 3).await);
    assert_eq!(rig.robot.stats().sessions, 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gyropac_carries_the_true_yaw_rate_and_encoder_packets_the_wheel_counts() {
    let robot = RobotSettings {
        beta: 200.0 / 180.0,
        ..RobotSettings::default()
    };
    let rig = rig("gyropac", robot, RobotModel::Pionat);
    let epoch = Instant::now();
    let mut d = Driver::new(&rig.link, epoch);
    assert!(d.run_until(Duration::from_secs(10), |d| d.connected()).await);
    // An encoder-level 20 deg/s turn is a true 18 deg/s one with beta = 200/180.
    d.client.queue(Command::Gyro(true));
    d.client.queue(Command::Encoder(2));
    d.client.queue(Command::RotVel(20));
    d.run_until(Duration::from_secs(3), |_| false).await;
    let from = d.events.len();
    d.run_until(Duration::from_secs(2), |_| false).await;
    let (mut readings, mut packets, mut last_encoder) = (Vec::new(), 0, None);
    for ev in &d.events[from..] {
        match ev {
            ClientEvent::Gyro(g) => {
                packets += 1;
                readings.extend(g.readings.iter().map(|r| f64::from(r.rate)));
            }
            ClientEvent::Encoder(e) => last_encoder = Some(*e),
            _ => {}
        }
    }
    // Four 25 ms readings per 100 ms SIP cycle.
    let per_packet = readings.len() as f64 / f64::from(packets);
    assert!(
        packets >= 15 && (3.0..=5.0).contains(&per_packet),
        "{packets} packets, {per_packet} readings each"
    );
    // ARIA's conversion: rate = -(reading - 512) * 0.9537 deg/s; the emulator's gyro reads 0.4 deg/s of bias.
    let mean = readings.iter().sum::<f64>() / readings.len() as f64;
    let rate = -(mean - 512.0) * hil_tests::emu::robot::GYROPAC_DEG_S_PER_COUNT;
    assert!((rate - 18.4).abs() < 0.5, "GYROpac rate {rate} deg/s");
    // ENCODER counts are the cumulative encoder distance in 0.07 mm units: turning in place, equal and opposite.
    let enc = last_encoder.expect("ENCODER packets");
    let (l_mm, r_mm) = rig.world.lock().odometry().distances();
    assert!(enc.left < 0 && enc.right > 0, "{enc:?}");
    assert!(
        (f64::from(enc.right) * 0.07 - r_mm).abs() < 30.0,
        "{enc:?} vs {r_mm} mm"
    );
    assert!((f64::from(enc.left) * 0.07 - l_mm).abs() < 30.0, "{enc:?} vs {l_mm} mm");
}

/// ARIA's connection as its demo does it on a p2at: the limits from the parameter file and CONFIG, motors on.
fn aria_setup(d: &mut Driver) {
    for cmd in [
        Command::SetMaxVel(400),
        Command::SetAccel(300),
        Command::SetAccel(-300),
        Command::SetMaxRotVel(100),
        Command::SetRotAccel(100),
        Command::SetRotAccel(-100),
        Command::Enable(true),
    ] {
        d.client.queue(cmd);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn move_1000_drives_a_p2at_one_metre_forward_and_stops() {
    let p2at = rig("move", RobotSettings::default(), RobotModel::P2at);
    let mut d = Driver::new(&p2at.link, Instant::now());
    assert!(d.run_until(Duration::from_secs(10), |d| d.connected()).await);
    aria_setup(&mut d);
    d.run_until(Duration::from_millis(500), |_| false).await;
    let start = p2at.world.truth();
    // ARIA's position mode: one MOVE, then only its keep-alive PULSEs while the robot travels.
    d.client.queue(Command::Move(1000));
    assert!(
        d.run_until(Duration::from_secs(3), |_| p2at.world.truth().speed > 0.1)
            .await,
        "moving"
    );
    let mut top_speed = 0.0f64;
    let stopped = d
        .run_until(Duration::from_secs(10), |d| {
            top_speed = top_speed.max(p2at.world.truth().speed);
            d.sips.last().is_some_and(|(_, s)| !s.moving)
        })
        .await;
    assert!(stopped, "stopped on its own");
    d.run_until(Duration::from_millis(500), |_| false).await;
    let end = p2at.world.truth();
    let travelled = end.y - start.y;
    // The firmware counts encoder millimetres; the ideal robot's truth is within the 0.5 mm servo deadband and the
    // SIP quantum of that.
    assert!((travelled - 1.0).abs() < 0.002, "travelled {travelled} m");
    assert!(end.x.abs() < 1e-6 && end.speed.abs() < 1e-9, "{end:?}");
    assert!(top_speed <= 0.4 + 1e-6, "top speed {top_speed} m/s over SETV 400");
    // The SIP odometry (x forward) says the same: 1000 mm in 1.32 mm units.
    let last = &d.sips.last().unwrap().1;
    assert!((f64::from(last.x) * 1.32 - 1000.0).abs() < 3.0, "SIP x {}", last.x);
    // A pionat's PSOS has no MOVE: it is ignored.
    drop(d);
    let pionat = rig("move-pionat", RobotSettings::default(), RobotModel::Pionat);
    let mut d = Driver::new(&pionat.link, Instant::now());
    assert!(d.run_until(Duration::from_secs(10), |d| d.connected()).await);
    aria_setup(&mut d);
    d.client.queue(Command::Move(1000));
    d.run_until(Duration::from_secs(2), |_| false).await;
    assert_eq!(pionat.world.truth().distance, 0.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sonar_readings_in_the_sip_follow_the_walls_and_sonar_0_stops_them() {
    // A wall 2 m ahead of the p2at's centre, across the whole front.
    let wall = Structure {
        label: "wall".into(),
        kind: StructureKind::Wall,
        polygon: vec![[-10.0, 2.0], [10.0, 2.0], [10.0, 2.2], [-10.0, 2.2]],
    };
    let rig = rig_with(
        "sonar",
        RobotSettings::default(),
        RobotModel::P2at,
        ObstacleField::new(vec![wall], vec![]),
    );
    let mut d = Driver::new(&rig.link, Instant::now());
    assert!(d.run_until(Duration::from_secs(10), |d| d.connected()).await);
    d.run_until(Duration::from_millis(500), |_| false).await;
    assert!(
        d.sips.iter().all(|(_, s)| s.sonar.is_empty() && s.flags & 0b110 == 0),
        "sonar off at first"
    );
    d.client.queue(Command::Sonar(true));
    d.run_until(Duration::from_millis(300), |_| false).await;
    let from = d.sips.len();
    d.run_until(Duration::from_secs(3), |_| false).await;
    let sips = &d.sips[from..];
    let readings: Vec<_> = sips.iter().flat_map(|(_, s)| s.sonar.clone()).collect();
    // One disc per 40 ms: 2.5 readings per 100 ms SIP.
    let per_sip = readings.len() as f64 / sips.len() as f64;
    assert!((2.2..=2.8).contains(&per_sip), "{per_sip} readings per SIP");
    assert!(sips.iter().all(|(_, s)| s.flags & 0b110 == 0b110), "both arrays on");
    let mm = |disc: u8| -> Vec<f64> {
        readings
            .iter()
            .filter(|r| r.disc == disc)
            .map(|r| f64::from(r.range) * 0.268)
            .collect()
    };
    // Discs 3 and 4 face the wall from 0.245 m ahead: 1755 mm, with 1 cm + 1 % noise and the odd dropout.
    for disc in [3, 4] {
        let r = mm(disc);
        assert!(r.len() >= 3, "disc {disc}: {r:?}");
        let echoes: Vec<f64> = r.iter().copied().filter(|v| *v < 4900.0).collect();
        let mean = echoes.iter().sum::<f64>() / echoes.len() as f64;
        assert!((mean - 1755.0).abs() < 30.0, "disc {disc}: {r:?}");
    }
    // The side discs see the wall at grazing incidence and the rear ones nothing: the 5 m no-echo reading.
    for disc in [0, 7, 8, 11, 15] {
        assert!(
            mm(disc).iter().all(|v| (v - 5000.0).abs() < 1.0),
            "disc {disc}: {:?}",
            mm(disc)
        );
    }
    let last = &sips.last().unwrap().1;
    assert_eq!(last.tail.battery_x10, Some(130));
    assert_eq!(last.tail.temperature, Some(-127));
    d.client.queue(Command::Sonar(false));
    d.run_until(Duration::from_millis(300), |_| false).await;
    let from = d.sips.len();
    d.run_until(Duration::from_secs(1), |_| false).await;
    assert!(d.sips[from..]
        .iter()
        .all(|(_, s)| s.sonar.is_empty() && s.flags & 0b110 == 0));
}

/// Under CPU starvation the emulator's runtime thread is blocked for 250 ms of every 350: the SIPs still come ten
/// a second on average, the missed cycles sent as soon as the thread runs again.
#[test]
fn starved_emulator_keeps_ten_sips_a_second() {
    let dir = TempDir(std::env::temp_dir().join(format!("hil-robot-starved-{}", std::process::id())));
    std::fs::create_dir_all(&dir.0).unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let dir_path = dir.0.clone();
    let emulator = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let world = SharedWorld::new(World::commanded(RobotSettings::default(), 5));
            let _clock = world.spawn_realtime();
            let device = PtyDevice::create(&dir_path, "robot").unwrap();
            let link = device.link_path().to_path_buf();
            let (handle, _task) = RobotEmulator::new(RobotEmulatorSettings::default(), world, device).spawn();
            tx.send((link, handle)).unwrap();
            let starve = async {
                loop {
                    tokio::time::sleep(Duration::from_millis(100)).await;
                    std::thread::sleep(Duration::from_millis(250));
                }
            };
            tokio::select! {
                _ = starve => {}
                _ = stop_rx => {}
            }
        });
    });
    let (link, handle) = rx.recv().unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let mut d = Driver::new(&link, Instant::now());
        assert!(
            d.run_until(Duration::from_secs(15), |d| d.connected()).await,
            "connected"
        );
        d.run_until(Duration::from_secs(1), |_| false).await;
        let (sent0, received0, t0) = (handle.stats().sips_sent, d.sips.len(), Instant::now());
        d.run_until(Duration::from_secs(4), |_| false).await;
        let secs = t0.elapsed().as_secs_f64();
        let sent = (handle.stats().sips_sent - sent0) as f64 / secs;
        let received = (d.sips.len() - received0) as f64 / secs;
        assert!((9.5..=10.5).contains(&sent), "{sent:.2} SIPs/s sent");
        assert!((9.2..=10.8).contains(&received), "{received:.2} SIPs/s received");
    });
    stop_tx.send(()).unwrap();
    emulator.join().unwrap();
}

/// Sends `child` SIGTERM; it must exit successfully within 10 s.
async fn terminate(child: &mut std::process::Child) {
    let pid = rustix::process::Pid::from_raw(child.id() as i32).expect("pid");
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).expect("SIGTERM");
    let exited = wait_for(Duration::from_secs(10), || child.try_wait().ok().flatten().is_some()).await;
    assert!(exited, "exits on SIGTERM");
    assert!(child.wait().unwrap().success());
}

/// Waits for `cond` with a deadline, polling.
async fn wait_for(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if cond() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    cond()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn locd_emu_serves_robot_gyro_and_gps_links_and_cleans_up_on_sigterm() {
    let dir = TempDir(std::env::temp_dir().join(format!("hil-locd-emu-{}", std::process::id())));
    let truth = dir.0.join("truth.jsonl");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_locd-emu"))
        .arg("--link-dir")
        .arg(&dir.0)
        .args(["--scenario", "square", "--robot-model", "p2at", "--truth"])
        .arg(&truth)
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start locd-emu");
    let robot = dir.0.join("robot");
    let gyro = dir.0.join("gyro");
    let gps = dir.0.join("gps");
    assert!(
        wait_for(Duration::from_secs(20), || robot.exists()
            && gyro.exists()
            && gps.exists())
        .await,
        "links appear"
    );

    // The GPS receiver answers a log request and streams the log.
    let port = Port::open(&gps).unwrap();
    port.write(b"LOG COM1 BESTPOSA ONTIME 0.1\r\n").unwrap();
    let mut text = Vec::new();
    let end = Instant::now() + Duration::from_secs(10);
    let mut buf = [0u8; 512];
    while Instant::now() < end && text.windows(9).filter(|w| w == b"#BESTPOSA").count() < 3 {
        if let Some(n) = port.read_until(&mut buf, end).await.unwrap() {
            text.extend_from_slice(&buf[..n]);
        }
    }
    let text = String::from_utf8_lossy(&text);
    assert!(text.contains("<OK"), "{text}");
    assert!(text.matches("#BESTPOSA").count() >= 3, "{text}");
    drop(port);

    // The gyro board identifies itself and streams; then nobody reads it while the robot is driven.
    let board = Port::open(&gyro).unwrap();
    let read_board = |board: Port, what: &'static str| async move {
        board.write(b"ID?\r\nSTART\r\n").unwrap();
        let mut bytes = Vec::new();
        let end = Instant::now() + Duration::from_secs(5);
        let mut buf = [0u8; 512];
        let id = b"ID,locd-emu";
        while Instant::now() < end && !(bytes.windows(id.len()).any(|w| w == id) && bytes.len() > 2000) {
            if let Some(n) = board.read_until(&mut buf, end).await.unwrap() {
                bytes.extend_from_slice(&buf[..n]);
            }
        }
        assert!(bytes.windows(id.len()).any(|w| w == id), "{what}: no identity");
        assert!(bytes.len() > 2000, "{what}: {} bytes", bytes.len());
        board
    };
    let board = read_board(board, "first").await;

    let mut d = Driver::new(&robot, Instant::now());
    assert!(
        d.run_until(Duration::from_secs(10), |d| d.connected()).await,
        "handshake with locd-emu"
    );
    assert!(d.run_until(Duration::from_secs(3), |d| d.sips.len() >= 5).await);
    assert!(d
        .events
        .iter()
        .any(|e| matches!(e, ClientEvent::Identified(i) if i.subclass == "p2at")));
    // The square scenario drives the robot by itself after its 6 s at rest: the firmware odometry in the SIPs moves.
    assert!(
        d.run_until(Duration::from_secs(15), |d| d
            .sips
            .last()
            .is_some_and(|(_, s)| s.y != 0 || s.x != 0))
            .await,
        "scripted motion shows in the SIPs"
    );
    drop(d);
    // Seconds of frames nobody read: the board kept its clock (what the pty could not take was dropped) and
    // answers at once.
    read_board(board, "after seconds unread").await;

    terminate(&mut child).await;
    assert!(!robot.exists() && !gyro.exists() && !gps.exists(), "links removed");
    // Ground truth at 100 Hz for as long as it ran (well under a second here).
    let text = std::fs::read_to_string(&truth).unwrap();
    let rows: Vec<locd_types::Truth> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(rows.len() >= 30, "{} truth rows", rows.len());
    let last = rows.last().unwrap();
    assert!(
        (last.t - 0.01 * (rows.len() - 1) as f64).abs() < 1e-6,
        "100 Hz rows: last at {}",
        last.t
    );
    assert!(last.distance > 0.0, "the square scenario moved the robot");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn locd_emu_reports_the_figure5_world_in_its_stats_file() {
    let dir = TempDir(std::env::temp_dir().join(format!("hil-locd-emu-stats-{}", std::process::id())));
    std::fs::create_dir_all(&dir.0).unwrap();
    let stats = dir.0.join("world.json");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_locd-emu"))
        .arg("--link-dir")
        .arg(&dir.0)
        .args(["--scenario", "figure5", "--no-gyro", "--no-gps", "--stats"])
        .arg(&stats)
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start locd-emu");
    let read = || -> Option<hil_tests::world::WorldStats> {
        serde_json::from_str(&std::fs::read_to_string(&stats).ok()?).ok()
    };
    assert!(
        wait_for(Duration::from_secs(20), || read().is_some_and(|s| s.t > 1.0)).await,
        "stats written"
    );
    let s = read().unwrap();
    assert_eq!(s.collisions, 0);
    // The robot stands 2 m north of building A's wall: its 0.25 m half length leaves 1.75 m.
    assert!((s.min_clearance_m.unwrap() - 1.75).abs() < 1e-9, "{s:?}");
    terminate(&mut child).await;
}

#[test]
fn locd_emu_offline_writes_measurements_truth_and_calibration_files() {
    let dir = TempDir(std::env::temp_dir().join(format!("hil-locd-emu-offline-{}", std::process::id())));
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_locd-emu"))
        .args(["offline", "--scenario", "tachometer-bench", "--out"])
        .arg(&dir.0)
        .stderr(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let tach = std::fs::read_to_string(dir.0.join("tachometer.txt")).unwrap();
    assert_eq!(tach.lines().filter(|l| l.starts_with("right ")).count(), 50);
    assert!(dir.0.join("measurements.jsonl").exists() && dir.0.join("truth.jsonl").exists());
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_locd-emu"))
        .args(["offline", "--scenario", "no-such-scenario", "--out"])
        .arg(&dir.0)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no-such-scenario"));
}
