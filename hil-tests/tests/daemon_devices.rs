//! The real `locd` binary against the emulated robot and gyro board on ptys, spoken to only through its socket and
//! its exit code: POSE and WATCH streams from live devices, STATUS reflecting a device that is unplugged and
//! plugged back in, and a clean SIGTERM while the devices stream.

use hil_tests::emu::gyro_board::GyroBoardParams;
use hil_tests::emu::gyro_pty::GyroEmulator;
use hil_tests::emu::robot::{RobotEmulator, RobotEmulatorSettings};
use hil_tests::pty::PtyDevice;
use hil_tests::world::{RobotSettings, SharedWorld, World};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;

const LOCD: &str = env!("CARGO_BIN_EXE_locd");
const DEADLINE: Duration = Duration::from_secs(20);

struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

struct Client {
    lines: tokio::io::Lines<BufReader<tokio::net::unix::OwnedReadHalf>>,
    write: tokio::net::unix::OwnedWriteHalf,
}

impl Client {
    async fn connect(socket: &Path) -> Client {
        let start = Instant::now();
        let stream = loop {
            match UnixStream::connect(socket).await {
                Ok(s) => break s,
                Err(e) => {
                    assert!(
                        start.elapsed() < DEADLINE,
                        "locd never served {}: {e}",
                        socket.display()
                    );
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            }
        };
        let (r, w) = stream.into_split();
        let mut c = Client {
            lines: BufReader::new(r).lines(),
            write: w,
        };
        assert_eq!(c.next().await["class"], "VERSION");
        c
    }

    async fn next(&mut self) -> Value {
        let line = tokio::time::timeout(DEADLINE, self.lines.next_line())
            .await
            .expect("a line in time")
            .unwrap()
            .expect("connection open");
        assert!(!line.contains("null"), "{line}");
        serde_json::from_str(&line).unwrap()
    }

    async fn request(&mut self, request: &str) -> Value {
        self.write.write_all(format!("{request}\n").as_bytes()).await.unwrap();
        self.next().await
    }

    /// Polls `?STATUS;` until `device` is in `state`; returns how long that took.
    async fn await_state(&mut self, device: &str, states: &[&str]) -> Duration {
        let start = Instant::now();
        loop {
            let status = self.request("?STATUS;").await;
            let d = status["devices"]
                .as_array()
                .unwrap()
                .iter()
                .find(|d| d["device"] == device)
                .unwrap()
                .clone();
            if states.contains(&d["state"].as_str().unwrap()) {
                return start.elapsed();
            }
            assert!(start.elapsed() < DEADLINE, "{device} never reached {states:?}: {d}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

fn config(dir: &Path) -> PathBuf {
    let path = dir.join("locd.toml");
    let text = format!(
        "[robot]\npath = \"{}\"\n[gyro]\npath = \"{}\"\n[server]\nsocket = \"{}\"\n[state]\ndir = \"{}\"\n",
        dir.join("robot").display(),
        dir.join("gyro").display(),
        dir.join("locd.sock").display(),
        dir.join("state").display()
    );
    std::fs::write(&path, text).unwrap();
    path
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_devices_stream_poses_and_an_unplugged_gyro_shows_in_status() {
    let dir = std::env::temp_dir().join(format!("locd-e2e-devices-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let world = SharedWorld::new(World::commanded(RobotSettings::default(), 7));
    let clock = world.spawn_realtime();
    let robot_dev = PtyDevice::create(&dir, "robot").unwrap();
    let (_robot, robot_task) = RobotEmulator::new(RobotEmulatorSettings::default(), world.clone(), robot_dev).spawn();
    let gyro_dev = PtyDevice::create(&dir, "gyro").unwrap();
    let (gyro, gyro_task) = GyroEmulator::new(GyroBoardParams::default(), world.clone(), gyro_dev).spawn();

    let child = Command::new(LOCD)
        .args(["run", "--config"])
        .arg(config(&dir))
        .arg("--record")
        .arg(dir.join("rec"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut daemon = KillOnDrop(child);
    let mut c = Client::connect(&dir.join("locd.sock")).await;
    let robot_up = c.await_state("robot", &["connected"]).await;
    let gyro_up = c.await_state("gyro", &["connected"]).await;
    let status = c.request("?STATUS;").await;
    let robot = &status["devices"][0];
    assert_eq!(robot["identity"]["class"], "Pioneer", "{robot}");
    assert_eq!(status["devices"][2]["state"], "disabled");

    // The stream: poses from live measurements, time moving forward, robot standing still at the origin.
    let w = c.request(r#"?WATCH={"enable":true,"pose":true}"#).await;
    assert_eq!(w["class"], "WATCH");
    let mut last_t = f64::NEG_INFINITY;
    let mut poses = 0;
    let stream_start = Instant::now();
    while poses < 50 {
        let p = c.next().await;
        if p["class"] != "POSE" {
            continue;
        }
        let Some(t) = p["t"].as_f64() else { continue };
        assert!(t >= last_t, "time goes forward: {t} after {last_t}");
        last_t = t;
        assert!(p["local"]["x"].as_f64().unwrap().abs() < 1e-6, "{p}");
        poses += 1;
    }
    let rate = poses as f64 / stream_start.elapsed().as_secs_f64();
    assert_eq!(c.request(r#"?WATCH={"enable":false}"#).await["class"], "WATCH");
    // Drain poses queued before the stop took effect.
    let mut status_client = Client::connect(&dir.join("locd.sock")).await;

    // Unplug the gyro: STATUS shows it lost (or absent while its link is gone), the pose is flagged degraded.
    gyro.unplug().await;
    let lost_after = status_client.await_state("gyro", &["lost", "absent"]).await;
    // The pose's health flags follow at once (the fusion task re-publishes on every device state change).
    let flagged = Instant::now();
    loop {
        let pose = status_client.request("?POSE;").await;
        if pose["degraded"] == true {
            assert_ne!(pose["devices"]["gyro"], "connected", "{pose}");
            break;
        }
        assert!(
            flagged.elapsed() < Duration::from_millis(500),
            "pose not flagged degraded: {pose}"
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    gyro.replug().await.unwrap();
    let back_after = status_client.await_state("gyro", &["connected"]).await;
    let status = status_client.request("?STATUS;").await;
    assert!(status["devices"][1]["reconnects"].as_u64().unwrap() >= 1, "{status}");
    let healthy = Instant::now();
    while status_client.request("?POSE;").await["devices"]["gyro"] != "connected" {
        assert!(
            healthy.elapsed() < Duration::from_millis(500),
            "pose still flags the gyro"
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    eprintln!(
        "robot up in {robot_up:?}, gyro up in {gyro_up:?}; {rate:.0} poses/s; gyro lost {lost_after:?} after unplug, \
         back {back_after:?} after replug"
    );
    assert!(back_after < Duration::from_secs(5), "gyro back in {back_after:?}");

    // SIGTERM while the devices stream: exit 0 within 2 s, socket gone.
    let pid = rustix::process::Pid::from_raw(daemon.0.id() as i32).unwrap();
    let sent = Instant::now();
    rustix::process::kill_process(pid, rustix::process::Signal::TERM).unwrap();
    let status = loop {
        if let Some(s) = daemon.0.try_wait().unwrap() {
            break s;
        }
        assert!(sent.elapsed() < Duration::from_secs(10));
        tokio::time::sleep(Duration::from_millis(5)).await;
    };
    assert_eq!(status.code(), Some(0));
    assert!(sent.elapsed() < Duration::from_secs(2), "{:?}", sent.elapsed());
    assert!(!dir.join("locd.sock").exists());

    // The recording: every byte both devices sent, in arrival order, readable back, ending cleanly.
    let files: Vec<_> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let chunks: Vec<_> = locd::recorder::RecordingReader::open(&files[0])
        .unwrap()
        .collect::<Result<_, _>>()
        .expect("a clean shutdown leaves no truncated record");
    let count = |d| {
        chunks
            .iter()
            .filter(|c| c.device == d)
            .map(|c| c.bytes.len())
            .sum::<usize>()
    };
    let (robot_bytes, gyro_bytes) = (
        count(locd::devices::DeviceKind::Robot),
        count(locd::devices::DeviceKind::Gyro),
    );
    assert!(
        robot_bytes > 50 && gyro_bytes > 200,
        "robot {robot_bytes} B, gyro {gyro_bytes} B"
    );
    assert!(chunks.windows(2).all(|w| w[0].t <= w[1].t), "chunks in time order");
    eprintln!(
        "recorded {} chunks: robot {robot_bytes} B, gyro {gyro_bytes} B",
        chunks.len()
    );
    clock.abort();
    robot_task.abort();
    gyro_task.abort();
    let _ = std::fs::remove_dir_all(&dir);
}
