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
    let (poses, _) = replay(&config, &[&files[0]]);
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

/// Every JSON object of `topic` in the reader's output.
fn recorded(read: &serde_json::Value, topic: &str) -> Vec<serde_json::Value> {
    read["json"][topic]
        .as_array()
        .unwrap_or_else(|| panic!("no {topic} messages"))
        .iter()
        .map(|m| m["value"].clone())
        .collect()
}

#[test]
fn python_mcap_reads_every_channel_and_the_recorded_poses_are_the_streamed_ones() {
    use locd::config::emulated::EmulatedConfig;
    use locd::config::Config;
    let python = support::python_venv("mcap", &["mcap>=1.2,<2", "jsonschema>=4.18,<5"]);
    let scratch = Scratch::new("json-channels");
    let emu = EmulatedRobot::start(&scratch.dir, true);
    // No datum: the first good fix sets it.
    let base = Config {
        navigation: Some(locd::navigation::NavigationConfig::default()),
        control: locd::server::control::ControlConfig {
            allowed_uids: vec![rustix::process::getuid().as_raw()],
            allowed_groups: Vec::new(),
        },
        ..Config::default()
    };
    let config = scratch.write_config(EmulatedConfig::new(base, &scratch.dir).links(emu.links()));
    let record = scratch.path("rec");
    let mut daemon = Daemon::start_with(&config, &scratch.socket(), &["--record".as_ref(), record.as_os_str()]);
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    for device in ["robot", "gyro", "gps"] {
        c.device_until(device, Duration::from_secs(20), |d| d["state"] == "connected");
    }
    let mark = c.ask(r#"?MARK={"label":"start"}"#, "MARK");
    let nav = c.ask(r#"?GOTO={"x":0,"y":2,"label":"ahead"}"#, "NAV");
    assert_eq!(nav["state"], "driving", "{nav}");
    c.ask(r#"?WATCH={"enable":true,"pose":true}"#, "WATCH");
    let mut streamed = Vec::new();
    let until = Instant::now() + Duration::from_secs(3);
    while Instant::now() < until {
        let p = c.next().expect("the stream goes on");
        if p["class"] == "POSE" {
            streamed.push(p);
        }
    }
    c.ask("?STOP;", "NAV");
    // Past the next status look, so the stopped state is recorded too.
    std::thread::sleep(Duration::from_millis(300));
    let (status, _) = daemon.stop(rustix::process::Signal::TERM);
    assert_eq!(status.code(), Some(0), "{}", daemon.stderr());
    emu.stop();

    let files: Vec<_> = std::fs::read_dir(&record).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let out = std::process::Command::new(&python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/hil-tests/tests/support/read_mcap.py"
        ))
        .arg(&files[0])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let read: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let channels = read["channels"].as_object().unwrap();
    for (topic, channel) in channels {
        eprintln!("{topic}: {channel}");
        assert!(channel["messages"].as_u64().unwrap() > 0, "{topic}: no messages");
        if !topic.starts_with("/locd/raw/") {
            assert_eq!(channel["message_encoding"], "json", "{topic}");
            assert_eq!(channel["schema_encoding"], "jsonschema", "{topic}");
        }
    }
    let topics: Vec<&str> = channels.keys().map(String::as_str).collect();
    for topic in [
        "/locd/raw/robot",
        "/locd/raw/gyro",
        "/locd/raw/gps",
        "/locd/pose",
        "/locd/pose/local",
        "/locd/pose/global/fix",
        "/locd/status/robot",
        "/locd/status/gyro",
        "/locd/status/gps",
        "/locd/navigation",
        "/locd/marks",
    ] {
        assert!(topics.contains(&topic), "{topic} missing from {topics:?}");
    }
    assert_eq!(channels["/locd/pose/global/fix"]["schema_name"], "foxglove.LocationFix");
    assert_eq!(channels["/locd/pose/local"]["schema_name"], "foxglove.PoseInFrame");

    // Every pose the socket streamed is in the pose channel, equal in every value, in the same order.
    let poses = recorded(&read, "/locd/pose");
    let mut next = 0;
    for p in &streamed {
        let at = poses[next..]
            .iter()
            .position(|r| r == p)
            .unwrap_or_else(|| panic!("streamed pose not recorded (after recorded pose {next}): {p}"));
        next += at + 1;
    }
    assert!(streamed.len() > 50, "{} poses streamed", streamed.len());
    let fixes = recorded(&read, "/locd/pose/global/fix");
    let last_global = poses.iter().rev().find(|p| p["global"].is_object()).unwrap();
    assert_eq!(fixes.last().unwrap()["latitude"], last_global["global"]["lat"]);
    assert_eq!(recorded(&read, "/locd/marks"), vec![mark["mark"].clone()]);
    let nav_states: Vec<_> = recorded(&read, "/locd/navigation")
        .iter()
        .map(|n| n["state"].as_str().unwrap().to_owned())
        .collect();
    assert!(nav_states.iter().any(|s| s == "driving"), "{nav_states:?}");
    eprintln!(
        "{} poses streamed, {} recorded; {} fixes, navigation states {nav_states:?}",
        streamed.len(),
        poses.len(),
        fixes.len()
    );

    // The raw channels still replay to the daemon's poses: each recorded pose is a replayed line of its time.
    let (replayed, _) = replay(&config, &[&files[0]]);
    let mut next = 0;
    // Poses published before the first measurement (device state changes) have no replayed line.
    let first = replayed[0]["t"].as_f64().unwrap();
    let with_t: Vec<_> = poses
        .iter()
        .filter(|p| p["t"].as_f64().is_some_and(|t| t >= first))
        .collect();
    for p in &with_t {
        let same = |r: &serde_json::Value| {
            r["t"] == p["t"]
                && r["local"] == p["local"]
                && r["global"]["lat"] == p["global"]["lat"]
                && r["global"]["lon"] == p["global"]["lon"]
        };
        let at = replayed[next..]
            .iter()
            .position(same)
            .unwrap_or_else(|| panic!("recorded pose not replayed (after line {next}): {p}"));
        next += at;
    }
    eprintln!(
        "{} recorded poses equal replayed lines, of {}",
        with_t.len(),
        replayed.len()
    );
}

/// A tmpfs of `size` mounted on `dir` while it lives.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// `Err` with why when mounting is not possible here (not root, no mount namespace rights).
    fn mount(dir: &std::path::Path, size: &str) -> Result<Tmpfs, String> {
        std::fs::create_dir_all(dir).unwrap();
        let out = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "locd-test"])
            .arg(dir)
            .output()
            .map_err(|e| format!("mount: {e}"))?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_owned());
        }
        Ok(Tmpfs(dir.to_path_buf()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_fails_the_recording_visibly_and_it_resumes_in_a_new_file_once_space_is_freed() {
    let scratch = Scratch::new("full-disk");
    let disk = scratch.path("disk");
    let _tmpfs = match Tmpfs::mount(&disk, "1m") {
        Ok(t) => t,
        Err(why) => {
            eprintln!("skipped: cannot mount a tmpfs ({why}); recorder::writer_task's unit test covers the same with an injected failing writer");
            return;
        }
    };
    // Leave about 150 kB free: a second or two of recording.
    let filler = disk.join("filler");
    std::fs::write(&filler, vec![0u8; 1024 * 1024 - 150 * 1024]).unwrap();
    let emu = EmulatedRobot::start(&scratch.dir, false);
    let config = scratch.config_for(&emu);
    let record = disk.join("rec");
    let mut daemon = Daemon::start_with(&config, &scratch.socket(), &["--record".as_ref(), record.as_os_str()]);
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    let recording = c.ask("?STATUS;", "STATUS")["recording"].clone();
    assert_eq!(recording["state"], "recording", "{recording}");
    let first_file = recording["file"].as_str().unwrap().to_owned();

    let (status, filled) = c.ask_until("?STATUS;", "STATUS", Duration::from_secs(20), |s| {
        s["recording"]["state"] == "failed"
    });
    let failed = status["recording"].clone();
    eprintln!("failed after {filled:?}: {failed}");
    assert!(
        failed["reason"].as_str().unwrap().contains("No space left on device"),
        "{failed}"
    );
    assert_eq!(failed["file"], first_file.as_str());
    assert!(failed["bytes"].as_u64().unwrap() > 100_000, "{failed}");
    assert_eq!(
        Some(std::fs::metadata(&first_file).unwrap().len()),
        failed["bytes"].as_u64(),
        "STATUS counts the bytes in the file"
    );
    // The daemon serves poses through it.
    let t0 = c.ask("?POSE;", "POSE")["t"].as_f64().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let t1 = c.ask("?POSE;", "POSE")["t"].as_f64().unwrap();
    assert!(t1 > t0, "poses go on: {t0} then {t1}");

    std::fs::remove_file(&filler).unwrap();
    let freed = Instant::now();
    let (status, _) = c.ask_until("?STATUS;", "STATUS", Duration::from_secs(10), |s| {
        s["recording"]["state"] == "recording"
    });
    let resumed_after = freed.elapsed();
    let resumed = status["recording"].clone();
    eprintln!("resumed {resumed_after:?} after space was freed: {resumed}");
    assert!(resumed_after < Duration::from_secs(3), "{resumed_after:?}");
    assert_ne!(resumed["file"], first_file.as_str(), "a new file");
    assert_eq!(resumed["files"], 2);
    assert!(resumed["dropped"].as_u64().unwrap() > 0, "{resumed}");
    // The second file must hold well over the 50 poses asserted below, whatever the machine's speed: two seconds of
    // poses after the resume, then one more write.
    let t_resumed = c.ask("?POSE;", "POSE")["t"].as_f64().unwrap();
    c.ask_until("?POSE;", "POSE", Duration::from_secs(10), |p| {
        p["t"].as_f64().is_some_and(|t| t > t_resumed + 2.0)
    });
    let (status, _) = c.ask_until("?STATUS;", "STATUS", Duration::from_secs(5), |s| {
        s["recording"]["bytes"].as_u64() > resumed["bytes"].as_u64()
    });
    let second_file = status["recording"]["file"].as_str().unwrap().to_owned();
    let (exit, _) = daemon.stop(rustix::process::Signal::TERM);
    assert_eq!(exit.code(), Some(0), "{}", daemon.stderr());
    emu.stop();

    // The failed file says what it shows; both replay.
    for (file, cut) in [(&first_file, true), (&second_file, false)] {
        let out = std::process::Command::new(support::LOCD)
            .args(["replay", "--config"])
            .arg(&config)
            .arg(file)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{file}: {stderr}");
        let poses = out.stdout.iter().filter(|b| **b == b'\n').count();
        eprintln!("{file}: {poses} poses replayed; {}", stderr.trim());
        assert!(poses > 50, "{file}: {poses} poses");
        assert_eq!(stderr.contains("truncated record at byte"), cut, "{file}: {stderr}");
        assert!(!stderr.contains("mid-write"), "{stderr}");
    }
}

/// Runs `locd replay --config CONFIG INPUTS...`; the poses printed and what it said on stderr.
fn replay(config: &std::path::Path, inputs: &[&std::path::Path]) -> (Vec<serde_json::Value>, String) {
    let out = std::process::Command::new(support::LOCD)
        .args(["replay", "--config"])
        .arg(config)
        .args(inputs)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{inputs:?}: {stderr}");
    let poses = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (poses, stderr)
}

#[test]
fn rotated_files_each_replay_and_the_directory_replays_to_the_streamed_poses() {
    let scratch = Scratch::new("rotation");
    let emu = EmulatedRobot::start(&scratch.dir, false);
    let config = scratch.config_for(&emu);
    let record = scratch.path("rec");
    let args = [
        "--record".as_ref(),
        record.as_os_str(),
        "--record-max-bytes".as_ref(),
        "100000".as_ref(),
    ];
    let mut daemon = Daemon::start_with(&config, &scratch.socket(), &args);
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    c.device_until("gyro", Duration::from_secs(20), |d| d["state"] == "connected");
    emu.drive(300.0);
    c.ask(r#"?WATCH={"enable":true,"pose":true}"#, "WATCH");
    let mut streamed = Vec::new();
    let until = Instant::now() + Duration::from_secs(4);
    while Instant::now() < until {
        let p = c.next().expect("the stream goes on");
        if p["class"] == "POSE" {
            streamed.push(p);
        }
    }
    let status = c.ask("?STATUS;", "STATUS")["recording"].clone();
    let (exit, _) = daemon.stop(rustix::process::Signal::TERM);
    assert_eq!(exit.code(), Some(0), "{}", daemon.stderr());
    emu.stop();

    let mut files: Vec<_> = std::fs::read_dir(&record).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let sizes: Vec<u64> = files.iter().map(|f| std::fs::metadata(f).unwrap().len()).collect();
    eprintln!("{} files, {sizes:?} bytes; STATUS said {status}", files.len());
    assert!(files.len() >= 3, "{sizes:?}");
    assert!(status["files"].as_u64().unwrap() >= 3, "{status}");
    for (file, size) in files.iter().zip(&sizes) {
        // The limit plus at most one flush (half a second: ~70 kB here).
        assert!(*size < 100_000 + 150_000, "{}: {size} bytes", file.display());
        let bytes = std::fs::read(file).unwrap();
        assert!(mcap::read::footer(&bytes).is_ok(), "{} is finished", file.display());
        let (poses, stderr) = replay(&config, &[file]);
        assert!(poses.len() > 20, "{}: {} poses; {stderr}", file.display(), poses.len());
    }

    // The directory, as one run: every streamed pose is a replayed line, bit for bit.
    let (replayed, _) = replay(&config, &[&record]);
    let mut next = 0;
    for p in streamed.iter().filter(|p| p["t"].as_f64() >= replayed[0]["t"].as_f64()) {
        let same = |r: &serde_json::Value| r["t"] == p["t"] && r["local"] == p["local"];
        let at = replayed[next..]
            .iter()
            .position(same)
            .unwrap_or_else(|| panic!("streamed pose not replayed (after line {next}): {p}"));
        next += at;
    }
    let moved = streamed.last().unwrap()["local"]["y"].as_f64().unwrap();
    eprintln!(
        "{} streamed poses, each a line of the directory's replay ({} lines); moved {moved:.2} m",
        streamed.len(),
        replayed.len()
    );
    assert!(moved > 0.5, "{moved}");
}

/// `locd replay --measurements --config CONFIG ARGS...`: the GPS measurements' (latitude, longitude).
fn decoded_fixes(config: &std::path::Path, args: &[&std::ffi::OsStr]) -> Vec<(f64, f64)> {
    let out = std::process::Command::new(support::LOCD)
        .args(["replay", "--measurements", "--config"])
        .arg(config)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|m| m["kind"] == "gps")
        .map(|m| (m["lat"].as_f64().unwrap(), m["lon"].as_f64().unwrap()))
        .collect()
}

#[test]
fn a_capture_played_on_the_gps_pty_gives_the_daemon_the_fixes_replay_decodes_from_it() {
    use locd::config::emulated::EmulatedConfig;
    use locd::config::Config;
    let scratch = Scratch::new("gps-capture");
    let capture =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("drivers/novatel/tests/data/gavlab/ParsingData.GPS");
    let base = Config {
        gps: Some(locd::devices::gps::GpsConfig {
            setup: false,
            ..Default::default()
        }),
        ..Config::default()
    };
    let config = scratch.write_config(EmulatedConfig::new(base, &scratch.dir).gps(scratch.path("gps")));
    let record = scratch.path("rec");
    // The daemon first: the GPS is absent until the emulator's link appears.
    let mut daemon = Daemon::start_with(&config, &scratch.socket(), &["--record".as_ref(), record.as_os_str()]);
    let options = hil_tests::rig::RigOptions {
        gyro: false,
        gps_capture: Some(hil_tests::rig::GpsCapture {
            bytes: std::fs::read(&capture).unwrap(),
            pace: hil_tests::emu::gps_capture::Pace::Baud,
            // 2.4 s for the 84 s session.
            baud: 921_600,
        }),
        ..hil_tests::rig::RigOptions::default()
    };
    let emu = EmulatedRobot::start_rig(&scratch.dir, None, options);
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    // Played to its end: the receiver falls silent and is lost.
    let (gps, took) = c.device_until("gps", Duration::from_secs(20), |d| {
        d["state"] == "lost" && d["frames"].as_u64() > Some(0)
    });
    eprintln!("capture played and the receiver silent after {took:?}: {gps}");
    let (exit, _) = daemon.stop(rustix::process::Signal::TERM);
    assert_eq!(exit.code(), Some(0), "{}", daemon.stderr());
    emu.stop();

    let files: Vec<_> = std::fs::read_dir(&record).unwrap().map(|e| e.unwrap().path()).collect();
    let live = decoded_fixes(&config, &[files[0].as_os_str()]);
    let offline = decoded_fixes(
        &config,
        &["--capture".as_ref(), format!("gps={}", capture.display()).as_ref()],
    );
    eprintln!(
        "{} fixes from the daemon's recording, {} from --capture",
        live.len(),
        offline.len()
    );
    assert_eq!(offline.len(), 83);
    assert_eq!(live, offline);
}
