//! The Pioneer AT emulator over a real pty, driven by the P2OS crate's client state machine, as the daemon's driver
//! drives it: handshake, SIPs at 10 Hz, odometry consistent with the world's encoders, watchdog stop after 2 s of
//! client silence, CLOSE and a new session, unplug and replug.

use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::time::Duration;

use hil_tests::emu::robot::{RobotEmulator, RobotEmulatorHandle, RobotEmulatorSettings, RobotModel};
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
    let dir = std::env::temp_dir().join(format!("hil-robot-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let world = SharedWorld::new(World::commanded(robot, 5));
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

    rig.robot.unplug().await;
    assert!(
        d.run_until(Duration::from_secs(3), |d| d.eof).await,
        "client sees the device vanish"
    );
    assert!(!rig.link.exists());
    drop(d);

    let replugged = Instant::now();
    rig.robot.replug().await.unwrap();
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
