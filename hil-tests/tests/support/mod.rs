//! Helpers shared by the end-to-end tests of the root `locd` package (each test file has `mod support;`): scratch
//! directories with a daemon config, the real `locd` binary as a child process and a line client of its socket, a
//! device task's context with the ends the test watches, and waiting on a device's status.
//!
//! Not every test file uses every helper.
#![allow(dead_code)]

use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use locd::clock::Clock;
use locd::devices::status::DeviceStatus;
use locd::devices::{DeviceContext, DeviceKind};
use locd::measurement::Measurement;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

static NEXT: AtomicUsize = AtomicUsize::new(0);

/// A scratch directory unique to this process and call, removed when dropped: tests run in parallel, each in its own.
pub struct Scratch {
    pub dir: PathBuf,
}

impl Scratch {
    pub fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!(
            "locd-e2e-{name}-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch { dir }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    pub fn socket(&self) -> PathBuf {
        self.dir.join("locd.sock")
    }

    /// A config with all three devices configured on paths inside the scratch directory where nothing is plugged in
    /// (so a test never touches a real /dev/ttyUSB*), plus `extra`.
    pub fn config_with_absent_devices(&self, extra: &str) -> PathBuf {
        self.config(&format!(
            "\n[robot]\npath = \"{}\"\n\n[gyro]\npath = \"{}\"\n\n[gps]\npath = \"{}\"\n{extra}",
            self.dir.join("no-robot").display(),
            self.dir.join("no-gyro").display(),
            self.dir.join("no-gps").display(),
        ))
    }

    /// Writes a config with the server and state sections pointing into the scratch directory, plus `extra`.
    pub fn config(&self, extra: &str) -> PathBuf {
        let path = self.dir.join("locd.toml");
        let text = format!(
            "[server]\nsocket = \"{}\"\nmode = 0o600\n\n[state]\ndir = \"{}\"\n{extra}",
            self.socket().display(),
            self.dir.join("state").display()
        );
        std::fs::write(&path, text).unwrap();
        path
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// The test's ends of a device task: what it measures, what it says about itself, and how to stop it.
pub struct TaskEnds {
    pub measurements: mpsc::Receiver<Measurement>,
    pub status: watch::Receiver<DeviceStatus>,
    pub cancel: CancellationToken,
}

/// A [`DeviceContext`] for one device task run in-process, without a recording. Must be called inside a tokio
/// runtime: a forwarding task unpacks the task's batches into measurements.
pub fn device_context(kind: DeviceKind, path: &Path) -> (DeviceContext, TaskEnds) {
    let (measurements_tx, mut batches) = mpsc::channel::<locd::devices::DeviceBatch>(4096);
    let (forward, measurements) = mpsc::channel(4096);
    tokio::spawn(async move {
        while let Some(batch) = batches.recv().await {
            for m in batch.measurements {
                if forward.send(m).await.is_err() {
                    return;
                }
            }
        }
    });
    let (status_tx, status) = watch::channel(DeviceStatus::new(kind, path.display().to_string()));
    let cancel = CancellationToken::new();
    let ctx = DeviceContext {
        clock: Clock::new(),
        measurements: measurements_tx,
        status: status_tx,
        record: false,
        cancel: cancel.clone(),
    };
    (
        ctx,
        TaskEnds {
            measurements,
            status,
            cancel,
        },
    )
}

/// Waits up to `limit` for the device's status to satisfy `pred`; panics naming `what` and the last status.
pub async fn wait_status(
    status: &mut watch::Receiver<DeviceStatus>,
    what: &str,
    limit: Duration,
    pred: impl FnMut(&DeviceStatus) -> bool,
) {
    let reached = matches!(tokio::time::timeout(limit, status.wait_for(pred)).await, Ok(Ok(_)));
    assert!(
        reached,
        "status never became {what} within {limit:?}: {:?}",
        *status.borrow()
    );
}

/// Polls `cond` every 10 ms for up to `limit`; whether it held.
pub async fn wait_until(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let end = tokio::time::Instant::now() + limit;
    loop {
        if cond() {
            return true;
        }
        if tokio::time::Instant::now() >= end {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

pub const LOCD: &str = env!("CARGO_BIN_EXE_locd");
pub const START_DEADLINE: Duration = Duration::from_secs(20);

/// A running daemon, killed if the test fails before stopping it.
pub struct Daemon {
    pub child: Option<Child>,
    /// Where its stderr goes (a file, not a pipe: a chatty daemon must never block on a full pipe).
    pub log: PathBuf,
}

impl Daemon {
    pub fn start(config: &Path, socket: &Path) -> Daemon {
        let log = config.with_extension(format!("{}.log", NEXT.fetch_add(1, Ordering::Relaxed)));
        let child = Command::new(LOCD)
            .args(["run", "--config"])
            .arg(config)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::from(std::fs::File::create(&log).expect("daemon log file")))
            .spawn()
            .expect("locd starts");
        let mut daemon = Daemon {
            child: Some(child),
            log,
        };
        let deadline = Instant::now() + START_DEADLINE;
        while UnixStream::connect(socket).is_err() {
            if let Some(status) = daemon.child.as_mut().unwrap().try_wait().unwrap() {
                panic!("locd exited before serving: {status}: {}", daemon.stderr());
            }
            assert!(
                Instant::now() < deadline,
                "locd did not serve {} in time",
                socket.display()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        daemon
    }

    pub fn pid(&self) -> i32 {
        self.child.as_ref().unwrap().id() as i32
    }

    /// Sends `signal` and waits for the exit; returns the status and how long it took.
    pub fn stop(&mut self, signal: rustix::process::Signal) -> (ExitStatus, Duration) {
        let pid = rustix::process::Pid::from_raw(self.pid()).unwrap();
        let sent = Instant::now();
        rustix::process::kill_process(pid, signal).unwrap();
        let child = self.child.as_mut().unwrap();
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                return (status, sent.elapsed());
            }
            assert!(sent.elapsed() < Duration::from_secs(10), "locd ignored {signal:?}");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// What the daemon wrote to stderr so far.
    pub fn stderr(&mut self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Sends `signal` without waiting (SIGSTOP, SIGCONT).
    pub fn signal(&self, signal: rustix::process::Signal) {
        let pid = rustix::process::Pid::from_raw(self.pid()).unwrap();
        rustix::process::kill_process(pid, signal).unwrap();
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

pub struct Client {
    pub lines: BufReader<UnixStream>,
    pub out: UnixStream,
}

impl Client {
    pub fn connect(socket: &Path) -> Client {
        let s = UnixStream::connect(socket).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        Client {
            out: s.try_clone().unwrap(),
            lines: BufReader::new(s),
        }
    }

    pub fn next(&mut self) -> Option<Value> {
        let mut line = String::new();
        if self.lines.read_line(&mut line).expect("a line before the read timeout") == 0 {
            return None;
        }
        assert!(line.ends_with("\r\n"), "{line:?}");
        assert!(!line.contains("null"), "{line}");
        Some(serde_json::from_str(&line).unwrap())
    }

    pub fn send(&mut self, bytes: &[u8]) {
        self.out.write_all(bytes).unwrap();
    }

    pub fn request(&mut self, line: &str) -> Value {
        self.send(format!("{line}\n").as_bytes());
        self.next().expect("a reply")
    }
}

impl Client {
    /// Sends `line` and returns the first reply of `class`, skipping anything streamed meanwhile.
    pub fn ask(&mut self, line: &str, class: &str) -> Value {
        self.send(format!("{line}\n").as_bytes());
        loop {
            let reply = self.next().expect("a reply before the connection closed");
            if reply["class"] == class {
                return reply;
            }
        }
    }

    /// The `?STATUS;` entry of `device` (`robot`, `gyro`, `gps`).
    pub fn device(&mut self, device: &str) -> Value {
        let status = self.ask("?STATUS;", "STATUS");
        status["devices"]
            .as_array()
            .and_then(|d| d.iter().find(|d| d["device"] == device).cloned())
            .unwrap_or_else(|| panic!("no {device} in {status}"))
    }

    /// Asks `line` every 20 ms until the reply of `class` satisfies `pred`; the reply and how long it took.
    pub fn ask_until(
        &mut self,
        line: &str,
        class: &str,
        limit: Duration,
        mut pred: impl FnMut(&Value) -> bool,
    ) -> (Value, Duration) {
        let start = Instant::now();
        loop {
            let reply = self.ask(line, class);
            if pred(&reply) {
                return (reply, start.elapsed());
            }
            assert!(
                start.elapsed() < limit,
                "{line} never as wanted within {limit:?}: {reply}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Polls `?STATUS;` until `device`'s entry satisfies `pred`; the entry and how long it took.
    pub fn device_until(
        &mut self,
        device: &str,
        limit: Duration,
        mut pred: impl FnMut(&Value) -> bool,
    ) -> (Value, Duration) {
        let start = Instant::now();
        loop {
            let entry = self.device(device);
            if pred(&entry) {
                return (entry, start.elapsed());
            }
            assert!(
                start.elapsed() < limit,
                "{device} never as wanted within {limit:?}: {entry}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Polls `cond` every 5 ms from a plain thread for up to `limit`; how long it took to hold, or `None`.
pub fn wait_blocking(limit: Duration, mut cond: impl FnMut() -> bool) -> Option<Duration> {
    let start = Instant::now();
    loop {
        if cond() {
            return Some(start.elapsed());
        }
        if start.elapsed() >= limit {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The emulated Pioneer AT and gyro board on ptys in `dir` (links `robot` and `gyro`), on a runtime of their own so
/// a test can drive the real daemon from plain blocking code.
pub struct EmulatedRobot {
    pub world: hil_tests::world::SharedWorld,
    pub robot: hil_tests::emu::robot::RobotEmulatorHandle,
    pub gyro: hil_tests::emu::gyro_pty::GyroEmulatorHandle,
    pub robot_link: PathBuf,
    pub gyro_link: PathBuf,
    runtime: tokio::runtime::Runtime,
}

impl EmulatedRobot {
    pub fn start(dir: &Path, robot: hil_tests::world::RobotSettings) -> EmulatedRobot {
        use hil_tests::emu::gyro_board::GyroBoardParams;
        use hil_tests::emu::gyro_pty::GyroEmulator;
        use hil_tests::emu::robot::{RobotEmulator, RobotEmulatorSettings};
        use hil_tests::pty::PtyDevice;
        use hil_tests::world::{SharedWorld, World};
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        let _entered = runtime.enter();
        let world = SharedWorld::new(World::commanded(robot, 3));
        // The tasks run until the runtime is dropped with this struct.
        drop(world.spawn_realtime());
        let robot_device = PtyDevice::create(dir, "robot").unwrap();
        let robot_link = robot_device.link_path().to_path_buf();
        let (robot, _task) = RobotEmulator::new(RobotEmulatorSettings::default(), world.clone(), robot_device).spawn();
        let gyro_device = PtyDevice::create(dir, "gyro").unwrap();
        let gyro_link = gyro_device.link_path().to_path_buf();
        let (gyro, _task) = GyroEmulator::new(GyroBoardParams::default(), world.clone(), gyro_device).spawn();
        EmulatedRobot {
            world,
            robot,
            gyro,
            robot_link,
            gyro_link,
            runtime,
        }
    }

    /// The daemon's `[robot]` and `[gyro]` sections for these links.
    pub fn config(&self) -> String {
        format!(
            "\n[robot]\npath = \"{}\"\n\n[gyro]\npath = \"{}\"\n",
            self.robot_link.display(),
            self.gyro_link.display()
        )
    }

    /// Runs `f` on the emulators' runtime (unplug, replug).
    pub fn block_on<F: std::future::Future>(&self, f: F) -> F::Output {
        self.runtime.block_on(f)
    }

    /// Sets the robot driving at `mm_s` as if another client had commanded it (the daemon itself never does).
    pub fn drive(&self, mm_s: f64) {
        use hil_tests::motor_control::DriveCommand;
        let mut world = self.world.lock();
        world.command(DriveCommand::Enable(true));
        world.command(DriveCommand::Vel(mm_s));
    }

    pub fn speed(&self) -> f64 {
        self.world.truth().speed
    }

    /// The emulated NovAtel receiver, on the same world, at `dir/name` (for a GPS plugged into another's path).
    pub fn spawn_gps(&self, dir: &Path, name: &str) -> (hil_tests::emu::gps_pty::GpsEmulatorHandle, PathBuf) {
        use hil_tests::emu::gps_pty::GpsEmulator;
        use hil_tests::emu::gps_receiver::{GpsReceiver, ReceiverSettings};
        use hil_tests::geo_frame::Datum;
        use hil_tests::pty::PtyDevice;
        let _entered = self.runtime.enter();
        let device = PtyDevice::create(dir, name).unwrap();
        let link = device.link_path().to_path_buf();
        let receiver = GpsReceiver::new(ReceiverSettings::default(), Datum::default(), vec![], 9);
        let (gps, _task) = GpsEmulator::new(receiver, self.world.clone(), device).spawn();
        (gps, link)
    }
}
