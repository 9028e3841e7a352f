//! The daemon's robot task (`locd::devices::robot`, in-process) against the emulated Pioneer AT on a real pty, in
//! real time: handshake, a 2 m square driven through `MotionCommand`s with the task's own odometry closing the
//! loop, SIPs at 10 Hz with no checksum error on either side, odometry that matches the emulator's encoder model
//! (and the truth through alpha and beta), the robot's 2 s watchdog when the task's writes stop reaching the line,
//! recovery after the pty is closed and re-created, and STOP and CLOSE at shutdown.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::io;
use std::path::PathBuf;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use crate::support::{device_context, wait_status, wait_until, Scratch};
use hil_tests::emu::robot::{RobotEmulator, RobotEmulatorSettings, RobotModel};
use hil_tests::pty::PtyDevice;
use hil_tests::world::{RobotSettings, SharedWorld, World};
use locd::devices::port::open_serial;
use locd::devices::robot::{run_with, MotionCommand, RobotChannels, RobotConfig};
use locd::devices::status::DeviceState;
use locd::devices::DeviceKind;
use locd::measurement::{Measurement, WheelSpeeds};
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::sync::mpsc;

const ALPHA: f64 = 1.05;
const BETA: f64 = 200.0 / 180.0;

/// The serial line between the task and the robot, with a switch that swallows everything the task writes: a
/// driver that hangs (or a cable whose transmit wire broke) as the robot sees it, while the task still reads SIPs.
struct SwitchedLine<S> {
    inner: S,
    muted: Arc<AtomicBool>,
    last_write: Arc<Mutex<Instant>>,
}

impl<S: AsyncRead + Unpin> AsyncRead for SwitchedLine<S> {
    fn poll_read(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &mut ReadBuf<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl<S: AsyncWrite + Unpin> AsyncWrite for SwitchedLine<S> {
    fn poll_write(mut self: Pin<&mut Self>, cx: &mut Context<'_>, buf: &[u8]) -> Poll<io::Result<usize>> {
        if self.muted.load(Ordering::SeqCst) {
            return Poll::Ready(Ok(buf.len()));
        }
        let written = Pin::new(&mut self.inner).poll_write(cx, buf);
        if matches!(written, Poll::Ready(Ok(n)) if n > 0) {
            *self.last_write.lock().unwrap() = Instant::now();
        }
        written
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }
}

/// The task's SIPs as they arrive, and the motion the test commands.
struct Drive {
    measurements: mpsc::Receiver<Measurement>,
    commands: mpsc::Sender<MotionCommand>,
    sips: Vec<WheelSpeeds>,
    /// Heading of the task's odometry unwrapped across SIPs, radians.
    turned: f64,
}

impl Drive {
    /// Waits for the next SIP (at most 1 s: they come every 100 ms).
    async fn next_sip(&mut self) -> WheelSpeeds {
        match tokio::time::timeout(Duration::from_secs(1), self.measurements.recv()).await {
            Ok(Some(Measurement::Wheels(w))) => {
                if let (Some(prev), Some(now)) = (self.sips.last().and_then(|p| p.odometry), w.odometry) {
                    let mut d = now.theta - prev.theta;
                    d -= TAU * (d / TAU).round();
                    self.turned += d;
                }
                self.sips.push(w.clone());
                w
            }
            Ok(Some(other)) => panic!("the robot task sent {other:?}"),
            Ok(None) => panic!("the robot task ended"),
            Err(_) => panic!("no SIP for a second (after {} SIPs)", self.sips.len()),
        }
    }

    async fn command(&self, cmd: MotionCommand) {
        self.commands.send(cmd).await.unwrap();
    }

    /// Commands `cmd`, then reads SIPs until `done` holds for the latest (at most `limit` SIPs).
    async fn until(&mut self, cmd: MotionCommand, limit: usize, mut done: impl FnMut(&Drive, &WheelSpeeds) -> bool) {
        self.command(cmd).await;
        for _ in 0..limit {
            let sip = self.next_sip().await;
            if done(self, &sip) {
                return;
            }
        }
        panic!("{cmd:?} not done after {limit} SIPs: last {:?}", self.sips.last());
    }

    /// Stops and waits for two SIPs with both wheels at rest.
    async fn stop(&mut self) {
        let mut still = 0;
        self.until(MotionCommand::Stop, 50, |_, s| {
            still = if s.left == 0.0 && s.right == 0.0 { still + 1 } else { 0 };
            still >= 2
        })
        .await;
    }

    fn position(&self) -> (f64, f64) {
        let o = self.sips.last().and_then(|s| s.odometry).expect("odometry");
        (o.x, o.y)
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn robot_task_drives_the_emulated_pioneer_on_a_pty() {
    let scratch = Scratch::new("robot");
    let robot = RobotSettings {
        alpha_left: ALPHA,
        alpha_right: ALPHA,
        beta: BETA,
        ..RobotSettings::default()
    };
    let world = SharedWorld::new(World::commanded(robot, 11));
    let world_clock = world.spawn_realtime();
    let device = PtyDevice::create(&scratch.dir, "robot").unwrap();
    let link: PathBuf = device.link_path().to_path_buf();
    let settings = RobotEmulatorSettings {
        model: RobotModel::Pionat,
        ..RobotEmulatorSettings::default()
    };
    let (emu, emu_task) = RobotEmulator::new(settings, world.clone(), device).spawn();

    let (ctx, mut ends) = device_context(DeviceKind::Robot, &link);
    let (commands, command_rx) = mpsc::channel(16);
    let muted = Arc::new(AtomicBool::new(false));
    let last_write = Arc::new(Mutex::new(Instant::now()));
    let config = RobotConfig {
        path: link.clone(),
        ..RobotConfig::default()
    };
    let connect = {
        let (link, muted, last_write) = (link.clone(), muted.clone(), last_write.clone());
        move || {
            let opened = open_serial(&link, 9600)
                .map(|inner| SwitchedLine {
                    inner,
                    muted: muted.clone(),
                    last_write: last_write.clone(),
                })
                .map_err(io::Error::from);
            async move { opened }
        }
    };
    let task = tokio::spawn(run_with(config, ctx, RobotChannels::new(command_rx).0, connect));

    // Handshake, with the identity a Pioneer 1 AT gives.
    let started = Instant::now();
    wait_status(&mut ends.status, "connected", Duration::from_secs(5), |s| {
        s.state == DeviceState::Connected
    })
    .await;
    eprintln!("handshake done {:?} after start", started.elapsed());
    {
        let s = ends.status.borrow();
        assert_eq!(s.identity.get("class").map(String::as_str), Some("Pioneer"));
        assert_eq!(s.identity.get("subclass").map(String::as_str), Some("pionat"));
        assert_eq!(s.identity.get("name").map(String::as_str), Some("locd-emu"));
    }
    let mut drive = Drive {
        measurements: std::mem::replace(&mut ends.measurements, mpsc::channel(1).1),
        commands,
        sips: Vec::new(),
        turned: 0.0,
    };
    let first = drive.next_sip().await;
    assert_eq!((first.left, first.right), (0.0, 0.0), "at rest before any command");

    // A 2 m square, counter-clockwise at the encoders' level, closed on the task's own odometry: each side ends
    // where the decelerating robot will stop at 2 m (400 mm/s at 300 mm/s²), each turn 90 degrees (50 deg/s at 100
    // deg/s² stops within 12.5 degrees, plus a SIP's worth of latency).
    let square_start = Instant::now();
    let sips_before = drive.sips.len();
    let sent_before = emu.stats().sips_sent;
    for side in 0..4 {
        let from = drive.position();
        let forward = MotionCommand::Velocity {
            mm_s: 400.0,
            deg_s: 0.0,
        };
        drive
            .until(forward, 120, |d, _| {
                let (x, y) = d.position();
                (x - from.0).hypot(y - from.1) >= 2.0 - 0.27
            })
            .await;
        drive.stop().await;
        let heading = drive.turned;
        let turn = MotionCommand::Velocity { mm_s: 0.0, deg_s: 50.0 };
        drive
            .until(turn, 60, |d, _| d.turned - heading >= FRAC_PI_2 - 0.30)
            .await;
        drive.stop().await;
        let (x, y) = drive.position();
        eprintln!(
            "side {side}: odometry at ({x:.3}, {y:.3}) m, heading {:.1} deg",
            drive.turned.to_degrees()
        );
    }
    let square_time = square_start.elapsed().as_secs_f64();
    let square = &drive.sips[sips_before..];
    // The robot's SIPs up to the one the task read last (at most one more may be on its way).
    let sent = emu.stats().sips_sent - sent_before;

    // SIPs at 10 Hz, by count over the wall clock and by the task's timestamps, and every SIP the robot sent
    // reached the task. (The emulator's 100 ms tick skips a beat when the test process is starved of CPU, as on a
    // loaded CI machine; the rate bounds allow for that, the count comparison does not allow a single loss.)
    let rate = square.len() as f64 / square_time;
    let span = square.last().unwrap().t - square[0].t;
    let stamped_rate = (square.len() - 1) as f64 / span;
    let max_gap = square.windows(2).map(|w| w[1].t - w[0].t).fold(0.0, f64::max);
    eprintln!(
        "square: {} SIPs received of {sent} sent in {square_time:.2} s: {rate:.3} Hz by the wall clock, {stamped_rate:.3} Hz \
         stamped, largest gap {:.0} ms",
        square.len(),
        max_gap * 1e3
    );
    assert!(
        (sent.saturating_sub(1)..=sent).contains(&(square.len() as u64)),
        "{} SIPs received of {sent} sent",
        square.len()
    );
    assert!(
        (25.0..45.0).contains(&square_time),
        "the square took {square_time:.1} s"
    );
    assert!((9.0..10.3).contains(&rate), "SIP rate {rate:.3} Hz");
    assert!(
        (9.0..10.2).contains(&stamped_rate),
        "stamped SIP rate {stamped_rate:.3} Hz"
    );
    assert!(max_gap < 0.6, "a {max_gap:.3} s gap between SIPs");

    // The task's odometry equals the emulator's encoder odometry to the SIP's resolution (0.07 mm, 0.0061 rad on a
    // pionat) after 8 m and four turns, through the 15-bit wrap of x and y (2.29 m).
    let units = RobotModel::Pionat.units();
    let odometry = drive.sips.last().unwrap().odometry.unwrap();
    let (fx, fy, fth) = world.lock().odometry().pose();
    let heading_error = (odometry.theta - fth + PI).rem_euclid(TAU) - PI;
    eprintln!(
        "odometry: task ({:.4}, {:.4}) m {:.4} rad, encoder model ({:.4}, {:.4}) m {:.4} rad",
        odometry.x,
        odometry.y,
        odometry.theta,
        fx / 1e3,
        fy / 1e3,
        fth
    );
    assert!(
        (odometry.x - fx / 1e3).abs() < 2e-4 && (odometry.y - fy / 1e3).abs() < 2e-4,
        "task ({}, {}) vs firmware ({fx}, {fy}) mm",
        odometry.x,
        odometry.y
    );
    assert!(
        heading_error.abs() <= units.angle_rad,
        "heading off by {heading_error} rad"
    );
    assert!(
        (drive.turned - fth).abs() <= units.angle_rad,
        "turned {} vs {fth}",
        drive.turned
    );
    assert!(
        (drive.turned - TAU).abs() < 0.3,
        "four turns of about 90 degrees: {}",
        drive.turned
    );

    // The truth through the documented error model: true distance = alpha × the encoders' (from the reported wheel
    // speeds, integrated over the task's timestamps), true turn = encoder turn / beta.
    let truth = world.truth();
    let encoder_distance: f64 = drive
        .sips
        .windows(2)
        .map(|w| (w[1].left + w[1].right).abs() / 2e3 * (w[1].t - w[0].t))
        .sum();
    let distance_error = truth.distance / (ALPHA * encoder_distance) - 1.0;
    let turn_error = truth.theta - drive.turned / BETA;
    eprintln!(
        "truth: {:.3} m travelled, alpha × encoders {:.3} m ({:+.2} %); turned {:.2} deg, encoders / beta {:.2} deg",
        truth.distance,
        ALPHA * encoder_distance,
        distance_error * 100.0,
        truth.theta.to_degrees(),
        (drive.turned / BETA).to_degrees()
    );
    assert!(truth.distance > 7.5, "drove {} m", truth.distance);
    assert!(
        distance_error.abs() < 0.01,
        "distance off by {:.2} %",
        distance_error * 100.0
    );
    assert!(turn_error.abs() < 0.02, "true turn off the model by {turn_error} rad");

    // No checksum error on either side of the line.
    let stats = emu.stats();
    let status = ends.status.borrow().clone();
    eprintln!(
        "checksums: task {} frames, {} rejects; robot {} rejected frames, {} skipped bytes",
        status.frames, status.rejects, stats.rejected_frames, stats.skipped_bytes
    );
    assert!(status.frames >= square.len() as u64);
    assert_eq!(status.rejects, 0, "{status:?}");
    assert_eq!((stats.rejected_frames, stats.skipped_bytes), (0, 0), "{stats:?}");

    // The task's writes stop reaching the robot while it drives: the robot stops after its 2 s watchdog, not
    // before; the task keeps reading SIPs and stays connected; once its writes get through again (the setpoint is
    // re-sent every 500 ms) the robot resumes.
    drive
        .until(
            MotionCommand::Velocity {
                mm_s: 200.0,
                deg_s: 0.0,
            },
            30,
            |_, s| s.left > 190.0,
        )
        .await;
    // Steady: both wheels at the commanded speed, within the pionat's 2.5332 mm/s velocity unit.
    for _ in 0..5 {
        let s = drive.next_sip().await;
        assert!((s.left - 200.0).abs() <= 2.6 && (s.right - 200.0).abs() <= 2.6, "{s:?}");
    }
    muted.store(true, Ordering::SeqCst);
    let silent_from = *last_write.lock().unwrap();
    assert!(
        wait_until(Duration::from_secs(4), || emu.stats().watchdog_stopped).await,
        "the watchdog never stopped the robot"
    );
    let silence = silent_from.elapsed().as_secs_f64();
    assert!(
        wait_until(Duration::from_secs(3), || world.truth().speed.abs() < 1e-6).await,
        "the robot still moves at {} m/s",
        world.truth().speed
    );
    let at_rest_after = silent_from.elapsed().as_secs_f64();
    eprintln!("watchdog: motors stopped {silence:.2} s after the last write, at rest after {at_rest_after:.2} s");
    assert!(
        (1.95..2.5).contains(&silence),
        "stopped after {silence:.2} s of silence"
    );
    assert_eq!(ends.status.borrow().state, DeviceState::Connected);
    muted.store(false, Ordering::SeqCst);
    let resumed = Instant::now();
    assert!(
        wait_until(Duration::from_secs(3), || world.truth().speed > 0.1).await,
        "the robot did not resume"
    );
    eprintln!(
        "watchdog: moving again {:?} after the writes resumed",
        resumed.elapsed()
    );
    assert_eq!(emu.stats().watchdog_stops, 1);
    drive.stop().await;

    // Unplug: the task reports the robot lost; the cable stays out for 1.5 s (the backoff grows meanwhile); replug:
    // the task is back, streaming SIPs, within 2 s of the new pty.
    emu.line().unplug().await;
    let unplugged = Instant::now();
    wait_status(&mut ends.status, "lost", Duration::from_secs(3), |s| {
        s.state == DeviceState::Lost
    })
    .await;
    eprintln!("unplug: lost reported after {:?}", unplugged.elapsed());
    tokio::time::sleep(Duration::from_millis(1500).saturating_sub(unplugged.elapsed())).await;
    while drive.measurements.try_recv().is_ok() {}
    emu.line().replug().await.unwrap();
    let replugged = Instant::now();
    wait_status(&mut ends.status, "reconnected", Duration::from_secs(5), |s| {
        s.state == DeviceState::Connected && s.reconnects == 1
    })
    .await;
    let connected = replugged.elapsed();
    drive.next_sip().await;
    let streaming = replugged.elapsed();
    eprintln!("replug: connected after {connected:?}, first SIP after {streaming:?}");
    assert!(streaming < Duration::from_secs(2), "back after {streaming:?}");

    // Shutdown: the task's goodbye leaves no session open on the robot and the robot at rest.
    ends.cancel.cancel();
    tokio::time::timeout(Duration::from_secs(2), task)
        .await
        .expect("the task ends at cancel")
        .unwrap();
    assert!(
        wait_until(Duration::from_secs(2), || !emu.stats().open).await,
        "session still open"
    );
    let stats = emu.stats();
    eprintln!("robot at the end: {stats:?}");
    assert!(stats.closes >= 1 && stats.sessions >= 2, "{stats:?}");
    assert_eq!(stats.rejected_frames, 0);
    assert!(!world.lock().controller().enabled(), "motors still enabled");
    emu_task.abort();
    world_clock.abort();
}
