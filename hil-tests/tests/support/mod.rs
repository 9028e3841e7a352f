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
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use locd::clock::Clock;
use locd::config::emulated::EmulatedConfig;
use locd::config::Config;
use locd::devices::status::DeviceStatus;
use locd::devices::{DeviceContext, DeviceKind};
use locd::measurement::Measurement;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

static NEXT: AtomicUsize = AtomicUsize::new(0);

/// A scratch directory unique to this process and call, removed when dropped: tests run in parallel, each in its own.
pub struct Scratch {
    pub dir: PathBuf,
    _slot: RigSlot,
}

/// At most this many tests of one test binary run a daemon and its emulated devices at once: each brings a 1 kHz
/// world, device emulators and a daemon, and on a 2-core machine eight of them together can starve one daemon's
/// start-up past the tests' deadlines. The tests still run in parallel, a few at a time.
const CONCURRENT_RIGS: usize = 3;

static RIGS_RUNNING: std::sync::Mutex<usize> = std::sync::Mutex::new(0);
static RIG_FREED: std::sync::Condvar = std::sync::Condvar::new();

thread_local! {
    /// Slots this test's thread holds: a test with two scratch directories (a second daemon) takes only one slot, so
    /// tests never wait on each other in a circle.
    static HELD: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

struct RigSlot;

impl RigSlot {
    fn take() -> RigSlot {
        if HELD.get() > 0 {
            HELD.set(HELD.get() + 1);
            return RigSlot;
        }
        HELD.set(1);
        let mut running = RIGS_RUNNING.lock().unwrap_or_else(|p| p.into_inner());
        while *running >= CONCURRENT_RIGS {
            running = RIG_FREED.wait(running).unwrap_or_else(|p| p.into_inner());
        }
        *running += 1;
        RigSlot
    }
}

impl Drop for RigSlot {
    fn drop(&mut self) {
        HELD.set(HELD.get() - 1);
        if HELD.get() == 0 {
            *RIGS_RUNNING.lock().unwrap_or_else(|p| p.into_inner()) -= 1;
            RIG_FREED.notify_one();
        }
    }
}

impl Scratch {
    pub fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!(
            "locd-e2e-{name}-{}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        ));
        let slot = RigSlot::take();
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch { dir, _slot: slot }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    pub fn socket(&self) -> PathBuf {
        self.dir.join("locd.sock")
    }

    /// A config with the socket and state in the scratch directory and no device yet (a device left out is
    /// disabled).
    pub fn emulated_config(&self) -> EmulatedConfig {
        EmulatedConfig::new(Config::default(), &self.dir)
    }

    /// Writes `config` as the scratch directory's `locd.toml`.
    pub fn write_config(&self, config: EmulatedConfig) -> PathBuf {
        let path = self.dir.join("locd.toml");
        config.write(&path).unwrap();
        path
    }

    /// A config with every device of `emu` on its link.
    pub fn config_for(&self, emu: &EmulatedRobot) -> PathBuf {
        self.write_config(self.emulated_config().links(emu.links()))
    }

    /// A config with all three devices configured on paths inside the scratch directory where nothing is plugged in
    /// (so a test never touches a real /dev/ttyUSB*).
    pub fn config_with_absent_devices(&self) -> PathBuf {
        let config = self.emulated_config();
        let config = config.robot(self.dir.join("no-robot")).gyro(self.dir.join("no-gyro"));
        self.write_config(config.gps(self.dir.join("no-gps")))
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
        state_changed: Default::default(),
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
        Daemon::start_with(config, socket, &[])
    }

    /// [`Daemon::start`] with more arguments to `locd run` (`--record DIR`).
    pub fn start_with(config: &Path, socket: &Path, args: &[&std::ffi::OsStr]) -> Daemon {
        let log = config.with_extension(format!("{}.log", NEXT.fetch_add(1, Ordering::Relaxed)));
        let child = Command::new(LOCD)
            .args(["run", "--config"])
            .arg(config)
            .args(args)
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
        // A failing test shows what the daemon said: in CI that log is the only view of the daemon's side.
        if std::thread::panicking() {
            let log = self.stderr();
            let tail: Vec<&str> = log.lines().rev().take(40).collect();
            eprintln!("--- last lines of {}:", self.log.display());
            for line in tail.iter().rev() {
                eprintln!("{line}");
            }
        }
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

    /// Asks `line` every 30 ms (well under the server's flood limit) until the reply of `class` satisfies `pred`; the reply and how long it took.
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

    /// Polls `?STATUS;` every 30 ms until `device`'s entry satisfies `pred`; the entry and how long it took.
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

/// Every POSE object a client of the Unix socket receives (it watches the pose) from `start` until `finish`, to
/// compare with what another interface published meanwhile.
pub struct SocketPoses {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Vec<Value>>,
}

impl SocketPoses {
    pub fn start(socket: &Path) -> SocketPoses {
        let mut c = Client::connect(socket);
        c.next();
        c.request(r#"?WATCH={"enable":true,"pose":true}"#);
        let stop = Arc::new(AtomicBool::new(false));
        let thread = std::thread::spawn({
            let stop = stop.clone();
            move || {
                let mut poses = Vec::new();
                while !stop.load(Ordering::Relaxed) {
                    match c.next() {
                        Some(p) if p["class"] == "POSE" => poses.push(p),
                        Some(_) => {}
                        None => break,
                    }
                }
                poses
            }
        });
        SocketPoses { stop, thread }
    }

    /// The poses received so far (the client stops at the next line it reads).
    pub fn finish(self) -> Vec<Value> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap()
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

/// The emulated robot (`hil_tests::rig::Rig`: the Pioneer AT, the gyro board and, when asked, the NovAtel
/// receiver on ptys in `dir`, links `robot`, `gyro`, `gps`), on a runtime of its own so a test can drive the real
/// daemon from plain blocking code.
pub struct EmulatedRobot {
    pub rig: hil_tests::rig::Rig,
    runtime: tokio::runtime::Runtime,
}

impl EmulatedRobot {
    pub fn start(dir: &Path, gps: bool) -> EmulatedRobot {
        let options = hil_tests::rig::RigOptions {
            seed: Some(3),
            gps,
            ..hil_tests::rig::RigOptions::default()
        };
        EmulatedRobot::start_rig(dir, None, options)
    }

    /// The robot driving a scripted scenario (held at its start until a client opens the robot, unless `options`
    /// say otherwise).
    pub fn start_scenario(
        dir: &Path,
        scenario: &hil_tests::scenario::Scenario,
        options: hil_tests::rig::RigOptions,
    ) -> EmulatedRobot {
        EmulatedRobot::start_rig(dir, Some(scenario), options)
    }

    pub fn start_rig(
        dir: &Path,
        scenario: Option<&hil_tests::scenario::Scenario>,
        options: hil_tests::rig::RigOptions,
    ) -> EmulatedRobot {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        let rig = {
            let _entered = runtime.enter();
            hil_tests::rig::Rig::start(dir, scenario, options).expect("the emulated robot starts")
        };
        EmulatedRobot { rig, runtime }
    }

    /// Stops the world and its devices and flushes the truth file.
    pub fn stop(self) {
        let EmulatedRobot { rig, runtime } = self;
        runtime.block_on(rig.stop()).expect("the emulated robot stops cleanly");
    }

    /// The link of device `name`.
    pub fn link(&self, name: &str) -> PathBuf {
        let device = self.rig.devices.iter().find(|d| d.name == name);
        device.unwrap_or_else(|| panic!("no {name} emulated")).link.clone()
    }

    pub fn gyro(&self) -> &hil_tests::emu::gyro_pty::GyroEmulatorHandle {
        self.rig.gyro.as_ref().expect("the gyro is emulated")
    }

    pub fn gps(&self) -> &hil_tests::emu::gps_pty::GpsEmulatorHandle {
        self.rig.gps.as_ref().expect("the GPS is emulated")
    }

    /// Each emulated device's name and link.
    pub fn links(&self) -> impl Iterator<Item = (&str, &Path)> {
        self.rig.devices.iter().map(|d| (d.name, d.link.as_path()))
    }

    /// Runs `f` on the emulators' runtime (unplug, replug).
    pub fn block_on<F: std::future::Future>(&self, f: F) -> F::Output {
        self.runtime.block_on(f)
    }

    /// Sets the robot driving at `mm_s` as if another client had commanded it (the daemon itself never does).
    pub fn drive(&self, mm_s: f64) {
        use hil_tests::motor_control::DriveCommand;
        let mut world = self.rig.world.lock();
        world.command(DriveCommand::Enable(true));
        world.command(DriveCommand::Vel(mm_s));
    }

    pub fn speed(&self) -> f64 {
        self.rig.world.truth().speed
    }
}

/// A Python interpreter in a virtual environment of its own under the target directory with `packages` installed
/// (created on first use; pip's output is shown only when it fails).
pub fn python_venv(name: &str, packages: &[&str]) -> PathBuf {
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("venv-{name}"));
    let python = venv.join("bin/python");
    let ready = venv.join(".installed");
    let wanted = packages.join(" ");
    // Tests that share a venv start together (threads of one binary, or binaries side by side): one makes it while
    // the others wait, or each would clear what another was installing.
    std::fs::create_dir_all(env!("CARGO_TARGET_TMPDIR")).unwrap();
    let lock = std::fs::File::create(Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("venv-{name}.lock"))).unwrap();
    lock.lock().unwrap();
    if std::fs::read_to_string(&ready).ok().as_deref() == Some(wanted.as_str()) {
        return python;
    }
    let run = |cmd: &mut Command| {
        let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
        assert!(
            out.status.success(),
            "{cmd:?}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let venv_made = |venv: &Path| {
        Command::new("python3")
            .args(["-m", "venv", "--clear"])
            .arg(venv)
            .output()
            .is_ok_and(|out| out.status.success())
    };
    // Debian ships the venv module (with its pip) as a package of its own.
    if !venv_made(&venv) {
        hil_tests::debian_packages::ensure(&["python3-venv"]);
        run(Command::new("python3").args(["-m", "venv", "--clear"]).arg(&venv));
    }
    run(Command::new(&python)
        .args(["-m", "pip", "install", "--quiet", "--disable-pip-version-check"])
        .args(packages));
    std::fs::write(&ready, wanted).unwrap();
    python
}
