//! The hardware-in-the-loop suite: the real `locd` binary against the emulated Pioneer AT and gyro board on ptys,
//! spoken to only through its socket, its signals and its exit codes. Each test has its own scratch directory,
//! socket and ptys, waits on conditions, and prints what it measured.

mod support;

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use hil_tests::emu::gps_pty::GpsEmulatorHandle;
use hil_tests::geo_frame::{GpsZone, GpsZoneKind};
use rustix::process::Signal;
use serde_json::Value;
use support::{wait_blocking, Client, Daemon, EmulatedRobot, Scratch};

/// Starts the emulators and a daemon on them, and waits until both devices are connected.
fn rig(name: &str) -> (Scratch, EmulatedRobot, Daemon, Client) {
    let scratch = Scratch::new(name);
    let emu = EmulatedRobot::start(&scratch.dir, false);
    let config = scratch.config(&emu.config());
    let daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    for device in ["robot", "gyro"] {
        c.device_until(device, Duration::from_secs(10), |d| d["state"] == "connected");
    }
    (scratch, emu, daemon, c)
}

/// [`rig`] with the emulated NovAtel receiver at `gps` too.
fn rig_with_gps(name: &str) -> (Scratch, EmulatedRobot, Daemon, Client) {
    let scratch = Scratch::new(name);
    let emu = EmulatedRobot::start(&scratch.dir, true);
    let config = scratch.config(&emu.config());
    let daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    for device in ["robot", "gyro", "gps"] {
        c.device_until(device, Duration::from_secs(15), |d| d["state"] == "connected");
    }
    (scratch, emu, daemon, c)
}

/// The global pose's position in the local frame.
fn global_xy(pose: &Value) -> (f64, f64) {
    let local = &pose["global"];
    match (local["x"].as_f64(), local["y"].as_f64()) {
        (Some(x), Some(y)) => (x, y),
        _ => panic!("no global position in {pose}"),
    }
}

#[test]
fn a_gps_outage_switches_to_dead_reckoning_without_a_jump_and_back_with_hysteresis() {
    let (scratch, emu, mut daemon, mut c) = rig_with_gps("outage");
    let gps = emu.gps();
    let (_, anchored) = c.ask_until("?POSE;", "POSE", Duration::from_secs(15), |p| p["source"] == "gps");
    eprintln!("outage: pose on GPS {anchored:?} after the receiver connected");

    // An outage zone over the robot (at rest at the origin): the next fix is no fix.
    let zone = GpsZone {
        kind: GpsZoneKind::Outage,
        polygon: vec![[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]],
    };
    // Every pose, as a watcher sees it.
    let mut w = Client::connect(&scratch.socket());
    w.next();
    w.ask(r#"?WATCH={"enable":true,"pose":true}"#, "WATCH");
    let mut pose = || loop {
        let p = w.next().expect("the pose stream goes on");
        if p["class"] == "POSE" {
            return p;
        }
    };
    let mut last_on_gps = pose();
    emu.block_on(gps.set_zones(vec![zone]));
    let zoned = Instant::now();
    let on_dr = loop {
        let p = pose();
        if p["source"] != "gps" {
            break p;
        }
        last_on_gps = p;
        assert!(zoned.elapsed() < Duration::from_secs(3), "still on GPS: {last_on_gps}");
    };
    let switched = zoned.elapsed();
    let (x0, y0) = global_xy(&last_on_gps);
    let (x1, y1) = global_xy(&on_dr);
    let jump = (x1 - x0).hypot(y1 - y0);
    assert_eq!(on_dr["source"], "dead_reckoning", "{on_dr}");
    // Through the outage the pose carries on from the last fix: the robot is still, so is the pose.
    let mut drift: f64 = 0.0;
    let through = loop {
        let p = pose();
        assert_eq!(p["source"], "dead_reckoning", "{p}");
        let (x, y) = global_xy(&p);
        drift = drift.max((x - x1).hypot(y - y1));
        if zoned.elapsed() > Duration::from_millis(1500) {
            break p;
        }
    };

    // Out of the zone: back on GPS only after the regain hysteresis (3 good fixes over at least 1 s).
    let (x2, y2) = global_xy(&through);
    emu.block_on(gps.set_zones(vec![]));
    let cleared = Instant::now();
    let back_pose = loop {
        let p = pose();
        if p["source"] == "gps" {
            break p;
        }
        assert!(cleared.elapsed() < Duration::from_secs(5), "not back on GPS: {p}");
    };
    let back = cleared.elapsed();
    let (x3, y3) = global_xy(&back_pose);
    // And it stays there.
    while cleared.elapsed() < back + Duration::from_millis(700) {
        let p = pose();
        assert_eq!(p["source"], "gps", "flapped back: {p}");
    }
    eprintln!(
        "outage: dead reckoning {switched:?} after the zone appeared (GPS period 100 ms), jump at the switch {:.3} m, \
         largest drift {:.3} m through 1.5 s of outage; back on GPS {back:?} after the zone cleared, re-anchored \
         {:.2} m away",
        jump,
        drift,
        (x3 - x2).hypot(y3 - y2),
    );
    assert!(switched < Duration::from_millis(400), "switched after {switched:?}");
    assert!(jump < 0.2, "pose jumped {jump:.3} m at the switch");
    assert!(drift < 0.05, "pose drifted {drift:.3} m at rest");
    assert!(
        back >= Duration::from_millis(900),
        "back on GPS after only {back:?}: no hysteresis"
    );
    assert!(back < Duration::from_secs(3), "back on GPS after {back:?}");
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}

#[test]
fn the_robot_stops_when_the_daemon_hangs_and_is_stopped_before_a_sigterm_exit() {
    let (_scratch, emu, mut daemon, mut c) = rig("safety");

    // The daemon never drives; something else had the robot moving (a pendant, a previous command), and the
    // daemon's PULSEs keep its watchdog fed.
    emu.drive(300.0);
    wait_blocking(Duration::from_secs(5), || emu.speed() > 0.25).expect("the robot drives");

    // SIGSTOP: the daemon hangs; the robot's watchdog stops it 2 s after the last PULSE (sent at most 500 ms
    // before the signal).
    daemon.signal(Signal::STOP);
    let watchdog = wait_blocking(Duration::from_secs(4), || emu.rig.robot.stats().watchdog_stopped)
        .expect("the watchdog stops the robot of a hung daemon");
    let at_rest = wait_blocking(Duration::from_secs(3), || emu.speed().abs() < 1e-6).map(|d| d + watchdog);
    eprintln!("daemon hung: motors stopped {watchdog:?} after SIGSTOP, robot at rest after {at_rest:?}");
    assert!(
        (Duration::from_millis(1400)..Duration::from_millis(2600)).contains(&watchdog),
        "{watchdog:?}"
    );
    assert!(at_rest.is_some(), "still moving at {} m/s", emu.speed());
    daemon.signal(Signal::CONT);
    let (robot, took) = c.device_until("robot", Duration::from_secs(5), |d| d["state"] == "connected");
    eprintln!(
        "daemon resumed: robot connected {took:?} after SIGCONT ({} reconnects)",
        robot["reconnects"]
    );

    // SIGTERM while driving: the daemon commands the stop (STOP, VEL 0, RVEL 0) and CLOSEs the session, which
    // disables the motors, before it exits; the robot is at rest long before a watchdog would act.
    emu.drive(300.0);
    wait_blocking(Duration::from_secs(5), || emu.speed() > 0.25).expect("the robot drives again");
    let before = emu.rig.robot.stats();
    let sigterm = Instant::now();
    let (status, exit) = daemon.stop(Signal::TERM);
    let after = emu.rig.robot.stats();
    let rest = wait_blocking(Duration::from_secs(3), || emu.speed().abs() < 1e-6).map(|d| d + sigterm.elapsed());
    eprintln!("SIGTERM while driving at 0.3 m/s: exit {status} after {exit:?}, robot at rest after {rest:?}");
    assert_eq!(status.code(), Some(0), "{}", daemon.stderr());
    assert!(exit < Duration::from_secs(2), "{exit:?}");
    assert!(after.closes > before.closes, "no CLOSE before exit: {after:?}");
    assert!(!after.open);
    let rest = rest.expect("the robot stops after SIGTERM");
    assert!(rest < Duration::from_millis(1900), "at rest only after {rest:?}");
    assert_eq!(
        emu.rig.robot.stats().watchdog_stops,
        before.watchdog_stops,
        "stopped by the watchdog, not the daemon"
    );
}

/// Unplugs `device`, holds the cable out for a second, replugs it; returns (flagged after, back after replug).
fn unplug_and_replug(
    emu: &EmulatedRobot,
    gps: &GpsEmulatorHandle,
    c: &mut Client,
    device: &str,
) -> (Duration, Duration) {
    let unplugged = Instant::now();
    emu.block_on(async {
        match device {
            "robot" => emu.rig.robot.unplug().await,
            "gyro" => emu.gyro().unplug().await,
            _ => gps.unplug().await,
        }
    });
    let (pose, _) = c.ask_until("?POSE;", "POSE", Duration::from_secs(3), |p| {
        p["devices"][device] == "lost" && p["degraded"] == true
    });
    let flagged = unplugged.elapsed();
    assert_eq!(pose["class"], "POSE");
    // While it is out, the pose keeps coming from the other device and stays flagged.
    std::thread::sleep(Duration::from_secs(1).saturating_sub(unplugged.elapsed()));
    let pose = c.ask("?POSE;", "POSE");
    assert_eq!(
        (pose["devices"][device].as_str(), pose["degraded"].as_bool()),
        (Some("lost"), Some(true)),
        "{pose}"
    );
    emu.block_on(async {
        match device {
            "robot" => emu.rig.robot.replug().await,
            "gyro" => emu.gyro().replug().await,
            _ => gps.replug().await,
        }
    })
    .unwrap();
    let (entry, back) = c.device_until(device, Duration::from_secs(5), |d| {
        d["state"] == "connected" && d["reconnects"] == 1
    });
    let (pose, _) = c.ask_until("?POSE;", "POSE", Duration::from_secs(2), |p| {
        p["devices"][device] == "connected"
    });
    eprintln!(
        "{device}: unplugged, pose flagged degraded after {flagged:?}; replugged, connected after {back:?} ({} frames); pose {}",
        entry["frames"], pose["degraded"]
    );
    (flagged, back)
}

#[test]
fn unplugged_devices_are_flagged_and_back_within_2_s_of_the_replug() {
    let (_scratch, emu, mut daemon, mut c) = rig_with_gps("replug");
    let gps = emu.gps();
    let (_, first) = c.ask_until("?POSE;", "POSE", Duration::from_secs(10), |p| p["degraded"] == false);
    eprintln!("first pose with all three devices healthy {first:?} after they connected");
    for device in ["robot", "gyro", "gps"] {
        let (flagged, back) = unplug_and_replug(&emu, gps, &mut c, device);
        assert!(
            flagged < Duration::from_millis(1500),
            "{device} flagged after {flagged:?}"
        );
        assert!(back < Duration::from_secs(2), "{device} back after {back:?}");
    }
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}

#[test]
fn line_noise_and_bit_errors_on_the_gyro_are_counted_and_survived() {
    let (_scratch, emu, mut daemon, mut c) = rig("noise");
    let start = c.device("gyro");
    let frames0 = start["frames"].as_u64().unwrap();

    // Bursts of garbage (1 to 8 random bytes, stray sync bytes and all, before one frame in five) for 50 bursts:
    // the decoder hunts through them; a burst can at most cost the frame it precedes.
    let lost0 = start["lost"].as_u64().unwrap();
    emu.gyro().set_faults(|f| f.noise_probability = 0.2);
    wait_blocking(Duration::from_secs(10), || emu.gyro().stats().noise_bursts >= 50).expect("50 noise bursts");
    let bursts = emu.gyro().stats().noise_bursts;
    let noisy = c.device("gyro");
    let noise_lost = noisy["lost"].as_u64().unwrap() - lost0;
    assert_eq!(noisy["state"], "connected", "{noisy}");
    assert!(noise_lost <= bursts / 4, "{noise_lost} frames lost to {bursts} bursts");
    emu.gyro().set_faults(|f| {
        f.noise_probability = 0.0;
        f.corrupt_probability = 1.0 - 0.999f64.powi(104);
    });
    let corrupted_before = emu.gyro().stats().frames_corrupted;
    let lost_before = c.device("gyro")["lost"].as_u64().unwrap();
    let (_, _) = c.device_until("gyro", Duration::from_secs(10), |d| {
        d["lost"].as_u64().unwrap() >= lost_before + 30
    });
    emu.gyro().set_faults(|f| f.corrupt_probability = 0.0);
    let board = emu.gyro().stats();
    let corrupted = board.frames_corrupted - corrupted_before;
    let end = c.device("gyro");
    let lost = end["lost"].as_u64().unwrap() - lost_before;
    eprintln!(
        "gyro: {bursts} noise bursts -> {noise_lost} frames lost, {} rejects; BER 1e-3: {corrupted} frames corrupted by \
         the board, {lost} lost and {} rejected by the daemon; totals {} frames, {} rejects, {} lost",
        noisy["rejects"],
        end["rejects"].as_u64().unwrap() - noisy["rejects"].as_u64().unwrap(),
        end["frames"],
        end["rejects"],
        end["lost"]
    );
    assert_eq!(end["state"], "connected", "{end}");
    assert!(end["frames"].as_u64().unwrap() > frames0 + 300, "{end}");
    // Every corrupted frame is rejected and shows as one lost sample; a flipped sync or length byte can cost its
    // neighbour too.
    assert!(
        lost >= corrupted.saturating_sub(2) && lost <= 2 * corrupted + 2,
        "{lost} lost for {corrupted} corrupted"
    );
    let rejected = end["rejects"].as_u64().unwrap() - noisy["rejects"].as_u64().unwrap();
    assert!(
        rejected * 2 >= corrupted,
        "{rejected} rejects for {corrupted} corrupted frames"
    );
    // The daemon is alive and still streams poses.
    let pose = c.ask("?POSE;", "POSE");
    assert_eq!(pose["devices"]["gyro"], "connected");
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}

/// A watcher reading POSE lines for `period`: per pose, its arrival and its daemon time.
fn watch_poses(socket: &std::path::Path, period: Duration) -> Vec<(Instant, f64)> {
    let s = UnixStream::connect(socket).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut out = s.try_clone().unwrap();
    out.write_all(b"?WATCH={\"enable\":true,\"pose\":true}\n").unwrap();
    let mut lines = BufReader::new(s);
    let mut poses = Vec::new();
    let end = Instant::now() + period;
    let mut line = String::new();
    while Instant::now() < end {
        line.clear();
        if lines.read_line(&mut line).unwrap_or(0) == 0 {
            break;
        }
        let v: Value = serde_json::from_str(&line).unwrap();
        if v["class"] == "POSE" {
            if let Some(t) = v["t"].as_f64() {
                poses.push((Instant::now(), t));
            }
        }
    }
    poses
}

/// Delay of each pose past the earliest (arrival since the first minus daemon time since the first), sorted, ms.
fn delays_ms(poses: &[(Instant, f64)]) -> Vec<f64> {
    let (a0, t0) = poses[0];
    let raw: Vec<f64> = poses
        .iter()
        .map(|(a, t)| (a.duration_since(a0).as_secs_f64() - (t - t0)) * 1e3)
        .collect();
    let min = raw.iter().copied().fold(f64::INFINITY, f64::min);
    let mut d: Vec<f64> = raw.iter().map(|x| x - min).collect();
    d.sort_by(f64::total_cmp);
    d
}

#[test]
fn two_hundred_watchers_and_bad_clients_do_not_delay_anyone() {
    let (scratch, _emu, mut daemon, mut c) = rig("clients");
    let socket = scratch.socket();
    let period = Duration::from_secs(4);

    // Alone first: the reference latency.
    let alone = delays_ms(&watch_poses(&socket, Duration::from_secs(2)));

    // A client that never reads, one that sends half a line and waits, one that vanishes mid-request, and a stream
    // of malformed, oversized and binary requests on another connection.
    let mut never_reads = UnixStream::connect(&socket).unwrap();
    never_reads
        .write_all(b"?WATCH={\"enable\":true,\"json\":true}\n")
        .unwrap();
    let mut half_line = UnixStream::connect(&socket).unwrap();
    half_line.write_all(b"?WATCH={\"enable\":tr").unwrap();
    let bad = std::thread::spawn({
        let socket = socket.clone();
        move || {
            let mut c = Client::connect(&socket);
            c.next();
            let mut oversized = b"?WATCH={\"x\":\"".to_vec();
            oversized.extend(std::iter::repeat_n(b'z', 3000));
            oversized.extend(b"\"}\n");
            let mut errors = 0;
            for _ in 0..10 {
                for request in [
                    &b"?NOSUCH;\n"[..],
                    &b"?WATCH={\"enable\":\n"[..],
                    &oversized[..],
                    &b"\xff\xfe\x00\x01\n"[..],
                ] {
                    c.send(request);
                    if c.next().is_some_and(|r| r["class"] == "ERROR") {
                        errors += 1;
                    }
                }
                let mut vanishing = UnixStream::connect(&socket).unwrap();
                let _ = vanishing.write_all(b"?WATCH={\"enable\":true,\"pose\":tr");
                drop(vanishing);
                // Slower than the server's flood limit: these clients are malformed, not flooding.
                std::thread::sleep(Duration::from_millis(150));
            }
            errors
        }
    });

    // 200 watchers at full rate, and the reference among them.
    let watchers: Vec<_> = (0..200)
        .map(|_| {
            let socket = socket.clone();
            std::thread::spawn(move || watch_poses(&socket, period).len())
        })
        .collect();
    let loaded = delays_ms(&watch_poses(&socket, period));
    let counts: Vec<usize> = watchers.into_iter().map(|w| w.join().unwrap()).collect();
    let errors = bad.join().unwrap();
    let pct = |d: &[f64], p: f64| d[((d.len() - 1) as f64 * p) as usize];
    eprintln!(
        "pose delay alone: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms over {} poses",
        pct(&alone, 0.5),
        pct(&alone, 0.99),
        alone.last().unwrap(),
        alone.len()
    );
    eprintln!(
        "pose delay with 200 watchers, a non-reader, half lines, vanishing and bad clients: p50 {:.2} ms, p99 {:.2} ms, \
         max {:.2} ms over {} poses; watchers got {}..{} poses each; {errors} of 40 bad requests answered with ERROR",
        pct(&loaded, 0.5),
        pct(&loaded, 0.99),
        loaded.last().unwrap(),
        loaded.len(),
        counts.iter().min().unwrap(),
        counts.iter().max().unwrap()
    );
    assert_eq!(errors, 40);
    // Poses at the rate the devices make them (100 Hz gyro, 10 Hz SIPs) reach every watcher.
    assert!(
        loaded.len() as f64 > 50.0 * period.as_secs_f64(),
        "{} poses",
        loaded.len()
    );
    assert!(
        *counts.iter().min().unwrap() as f64 > 0.8 * loaded.len() as f64,
        "{counts:?}"
    );
    assert!(pct(&loaded, 0.99) < 100.0, "p99 delay {:.1} ms", pct(&loaded, 0.99));
    // The half-line client is still connected and can finish its request.
    half_line.write_all(b"ue}\n").unwrap();
    // The daemon still answers, and the non-reader did not stop it.
    assert_eq!(c.ask("?STATUS;", "STATUS")["class"], "STATUS");
    drop(never_reads);
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}

#[test]
fn a_second_daemon_on_the_same_serial_ports_does_not_steal_them() {
    let (_scratch, emu, mut first, mut c) = rig("ports");
    let other = Scratch::new("ports-second");
    let config = other.config(&emu.config());
    let mut second = Daemon::start(&config, &other.socket());
    let mut c2 = Client::connect(&other.socket());
    c2.next();
    let (robot, _) = c2.device_until("robot", Duration::from_secs(5), |d| d["message"].is_string());
    let gyro = c2.device("gyro");
    eprintln!(
        "second daemon: robot {} ({}), gyro {} ({})",
        robot["state"], robot["message"], gyro["state"], gyro["message"]
    );
    assert_ne!(robot["state"], "connected", "{robot}");
    assert_ne!(gyro["state"], "connected", "{gyro}");
    assert!(
        robot["message"]
            .as_str()
            .unwrap()
            .contains(&emu.link("robot").display().to_string()),
        "{robot}"
    );
    // The first keeps both devices, without a reconnect.
    for device in ["robot", "gyro"] {
        let d = c.device(device);
        assert_eq!(
            (d["state"].as_str(), d["reconnects"].as_u64()),
            (Some("connected"), Some(0)),
            "{d}"
        );
    }
    assert_eq!(second.stop(Signal::TERM).0.code(), Some(0));
    assert_eq!(first.stop(Signal::TERM).0.code(), Some(0));
}

#[test]
fn a_gps_on_the_gyro_path_is_refused_and_the_rest_runs() {
    let scratch = Scratch::new("wrongkind");
    let emu = EmulatedRobot::start(&scratch.dir, true);
    let (gps, gps_link) = (emu.gps(), emu.link("gps"));
    let config = scratch.config(&format!(
        "\n[robot]\npath = \"{}\"\n\n[gyro]\npath = \"{}\"\n",
        emu.link("robot").display(),
        gps_link.display()
    ));
    let mut daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    c.next();
    c.device_until("robot", Duration::from_secs(10), |d| d["state"] == "connected");
    let (gyro, took) = c.device_until("gyro", Duration::from_secs(10), |d| d["message"].is_string());
    // For the next 3 s of a NovAtel talking on the gyro's port, the gyro never counts as connected and nothing
    // from it reaches the estimator; the robot carries on.
    let watched = Instant::now();
    let mut last = gyro.clone();
    while watched.elapsed() < Duration::from_secs(3) {
        last = c.device("gyro");
        assert_ne!(last["state"], "connected", "{last}");
        assert_eq!(last["frames"], 0, "{last}");
        std::thread::sleep(Duration::from_millis(100));
    }
    let robot = c.device("robot");
    eprintln!(
        "GPS on the gyro path: refused after {took:?}: {} (now {}, {} rejects, {} reconnects); the receiver got {} bytes and sent {}; robot {} at {} Hz",
        gyro["message"], last["state"], last["rejects"], last["reconnects"], gps.stats().bytes_received, gps.stats().bytes_sent, robot["state"], robot["rate_hz"]
    );
    assert_eq!(robot["state"], "connected");
    assert_eq!(c.ask("?POSE;", "POSE")["devices"]["gyro"], last["state"]);
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}

#[test]
fn garbage_bad_checksums_and_a_frame_cut_off_on_the_robot_line_are_counted_and_survived() {
    let (_scratch, emu, mut daemon, mut c) = rig("robotnoise");
    let start = c.device("robot");
    let rejects0 = start["rejects"].as_u64().unwrap();
    let frames0 = start["frames"].as_u64().unwrap();
    // Garbage with stray headers; a SIP-sized frame whose checksum is wrong; the first half of a SIP whose rest
    // never comes (the device stops mid-frame, then carries on with its next packet).
    let garbage: Vec<u8> = (0..64u32).map(|i| (i.wrapping_mul(0x9e37_79b9) >> 24) as u8).collect();
    let bad_checksum = vec![0xFA, 0xFB, 0x06, 0x32, 0x10, 0x20, 0x30, 0x00, 0x00];
    let cut_off = vec![0xFA, 0xFB, 0x30, 0x32, 0x01, 0x02, 0x03];
    let mut injected = 0;
    for _ in 0..10 {
        for burst in [&garbage, &bad_checksum, &cut_off] {
            emu.block_on(emu.rig.robot.inject(burst.clone()));
            injected += 1;
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    let (end, _) = c.device_until("robot", Duration::from_secs(3), |d| {
        d["frames"].as_u64().unwrap() > frames0 + 15
    });
    let rejects = end["rejects"].as_u64().unwrap() - rejects0;
    let frames = end["frames"].as_u64().unwrap() - frames0;
    eprintln!(
        "robot line: {injected} bursts (garbage, bad checksums, frames cut off) -> {rejects} rejects counted; {frames} \
         SIPs decoded meanwhile at {} Hz; state {}, {} reconnects",
        end["rate_hz"], end["state"], end["reconnects"]
    );
    assert_eq!(end["state"], "connected", "{end}");
    assert_eq!(end["reconnects"], 0, "{end}");
    // Each bad checksum at least; garbage and a cut-off frame may swallow a real SIP, but not most of them.
    assert!(rejects >= 10, "{rejects} rejects for {injected} bursts");
    assert!(end["rate_hz"].as_f64().unwrap() > 7.0, "{end}");
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}
