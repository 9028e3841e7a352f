//! The real `locd` binary against the emulated robot and gyro board on ptys, spoken to only through its socket and
//! its exit code: POSE and WATCH streams from live devices, a clean SIGTERM while the devices stream, and the
//! recording it leaves. (Unplug and replug, with the pose's health flags, are in the `hil` suite.)

mod support;

use std::path::PathBuf;
use std::time::{Duration, Instant};
use support::{Client, Daemon, EmulatedRobot, Scratch};

/// The daemon recording into `rec/` against the emulated robot and gyro, both connected, and a client after VERSION.
struct Recording {
    scratch: Scratch,
    _emu: EmulatedRobot,
    config: PathBuf,
    record: PathBuf,
    daemon: Daemon,
    c: Client,
    robot_up: Duration,
    gyro_up: Duration,
}

impl Recording {
    fn start(name: &str) -> Recording {
        let scratch = Scratch::new(name);
        let emu = EmulatedRobot::start(&scratch.dir, false);
        let config = scratch.config_for(&emu);
        let record = scratch.path("rec");
        let daemon = Daemon::start_with(&config, &scratch.socket(), &["--record".as_ref(), record.as_os_str()]);
        let mut c = Client::connect(&scratch.socket());
        assert_eq!(c.next().unwrap()["class"], "VERSION");
        let (_, robot_up) = c.device_until("robot", Duration::from_secs(20), |d| d["state"] == "connected");
        let (_, gyro_up) = c.device_until("gyro", Duration::from_secs(20), |d| d["state"] == "connected");
        Recording {
            scratch,
            _emu: emu,
            config,
            record,
            daemon,
            c,
            robot_up,
            gyro_up,
        }
    }
}

#[test]
fn live_devices_stream_poses_and_sigterm_leaves_a_clean_recording() {
    let Recording {
        _emu,
        scratch,
        record,
        mut daemon,
        mut c,
        robot_up,
        gyro_up,
        ..
    } = Recording::start("devices");
    let status = c.ask("?STATUS;", "STATUS");
    let robot = &status["devices"][0];
    assert_eq!(robot["identity"]["class"], "Pioneer", "{robot}");
    assert_eq!(status["devices"][2]["state"], "disabled");

    // The stream: poses from live measurements, time moving forward, robot standing still at the origin.
    let w = c.ask(r#"?WATCH={"enable":true,"pose":true}"#, "WATCH");
    assert_eq!(w["enable"], true);
    let mut last_t = f64::NEG_INFINITY;
    let mut poses = 0;
    let stream_start = Instant::now();
    while poses < 50 {
        let p = c.next().expect("the stream goes on");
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
    eprintln!("robot up in {robot_up:?}, gyro up in {gyro_up:?}; {rate:.0} poses/s");
    assert!(rate > 20.0, "{rate:.1} poses/s");

    // SIGTERM while the devices stream: exit 0 within 2 s, socket gone.
    let (status, took) = daemon.stop(rustix::process::Signal::TERM);
    assert_eq!(status.code(), Some(0), "{}", daemon.stderr());
    assert!(took < Duration::from_secs(2), "{took:?}");
    assert!(!scratch.socket().exists());

    // The recording: every byte both devices sent, in arrival order, readable back, ending cleanly.
    let files: Vec<_> = std::fs::read_dir(&record).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let chunks: Vec<_> = locd::recorder::open_recording(&files[0])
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
        "recorded {} chunks: robot {robot_bytes} B, gyro {gyro_bytes} B; SIGTERM to exit {took:?}",
        chunks.len()
    );
}

#[test]
fn sigkill_while_recording_loses_at_most_a_second_and_the_file_replays() {
    let Recording {
        _emu,
        scratch: _scratch,
        config,
        record,
        mut daemon,
        mut c,
        ..
    } = Recording::start("sigkill-record");
    c.ask(r#"?WATCH={"enable":true,"pose":true}"#, "WATCH");
    // Three seconds of streaming, so several flushes have happened; the newest pose time just before the kill.
    let until = Instant::now() + Duration::from_secs(3);
    let mut last_t = f64::NEG_INFINITY;
    while Instant::now() < until {
        let p = c.next().expect("the stream goes on");
        if let Some(t) = p["t"].as_f64().filter(|_| p["class"] == "POSE") {
            last_t = last_t.max(t);
        }
    }
    let (status, _) = daemon.stop(rustix::process::Signal::KILL);
    assert_eq!(status.code(), None, "killed by a signal");

    let files: Vec<_> = std::fs::read_dir(&record).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let file = std::fs::read(&files[0]).unwrap();
    assert!(mcap::read::footer(&file).is_err(), "a killed daemon writes no footer");
    let chunks: Vec<_> = locd::recorder::up_to_truncation(locd::recorder::open_recording(&files[0]).unwrap())
        .collect::<Result<_, _>>()
        .expect("every complete record reads back");
    let recorded_t = chunks.iter().map(|c| c.t).fold(f64::NEG_INFINITY, f64::max);
    let lost = last_t - recorded_t;
    eprintln!(
        "SIGKILL: {} chunks kept ({} B file), newest {recorded_t:.3} s, last streamed pose {last_t:.3} s: {lost:.3} s lost",
        chunks.len(),
        file.len()
    );
    assert!(chunks.len() > 100, "{} chunks", chunks.len());
    assert!(lost <= 1.0, "{lost:.3} s of data lost");

    // The unfinished file replays: one pose per measurement, up to the newest recorded time.
    let out = std::process::Command::new(support::LOCD)
        .args(["replay", "--config"])
        .arg(&config)
        .arg(&files[0])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let poses: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(poses.len() > 100, "{} poses", poses.len());
    let replayed_t = poses
        .iter()
        .filter_map(|p| p["t"].as_f64())
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        last_t - replayed_t <= 1.0,
        "replay ends at {replayed_t:.3} s, the stream at {last_t:.3} s"
    );
}
