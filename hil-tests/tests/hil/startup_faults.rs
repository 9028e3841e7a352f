//! Devices that misbehave before the daemon ever talks to them: slow to come up, or of the wrong kind.

use std::time::{Duration, Instant};

use rustix::process::Signal;

use hil_tests::emu::line::{LineFaultStats, LineFaults};

use crate::support::{Client, Daemon, EmulatedRobot, Scratch};

/// Starts the daemon on devices whose lines carry `fault` for the first `window` and checks that every driver
/// keeps trying and connects soon after the window, the GPS with its binary logs set up (each unanswered set-up
/// command sent again), not only the NMEA fallback. `affected` is the line counter the fault moves; `mute` says the
/// fault lets nothing through during the window, so no device can connect before it ends.
fn devices_misbehaving_at_start_up_are_connected_by_the_drivers_retries(
    name: &str,
    what: &str,
    window: Duration,
    mute: bool,
    fault: impl Fn(&mut LineFaults, Instant),
    affected: fn(&LineFaultStats) -> u64,
) {
    let scratch = Scratch::new(name);
    let emu = EmulatedRobot::start(&scratch.dir, true);
    let until = Instant::now() + window;
    for d in ["robot", "gyro", "gps"] {
        emu.rig.line(d).unwrap().set_faults(|f| fault(f, until));
    }
    let config = scratch.config_for(&emu);
    let started = Instant::now();
    let mut daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    c.next();
    let mut took = Vec::new();
    for d in ["robot", "gyro", "gps"] {
        let (entry, _) = c.device_until(d, Duration::from_secs(15), |e| e["state"] == "connected");
        let at = started.elapsed();
        let moved = affected(&emu.rig.line(d).unwrap().stats());
        eprintln!(
            "{d} {what} for {window:?}: {moved} bytes of the daemon's affected; connected {at:?} after the daemon \
             started ({} reconnects, message {})",
            entry["reconnects"], entry["message"]
        );
        assert!(moved > 0, "{d}: the fault touched nothing");
        took.push((d, at));
    }
    for (d, at) in &took {
        assert!(!mute || *at > window, "{d} connected before it could hear");
        assert!(
            *at < window + Duration::from_secs(5),
            "{d} connected {at:?} after start"
        );
    }
    let (gps, _) = c.device_until("gps", Duration::from_secs(5), |e| {
        e["identity"]["log_format"] == "binary"
    });
    assert!(
        gps["message"].is_null() || !gps["message"].as_str().unwrap().contains("unanswered"),
        "{gps}"
    );
    c.ask_until("?POSE;", "POSE", Duration::from_secs(5), |p| p["source"] == "gps");
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}

#[test]
fn devices_deaf_for_their_first_2_5_s_are_connected_by_the_drivers_retries() {
    let deaf = Duration::from_millis(2500);
    devices_misbehaving_at_start_up_are_connected_by_the_drivers_retries(
        "slowstart",
        "deaf",
        deaf,
        true,
        |f, until| f.deaf_until = Some(until),
        |s| s.input_ignored,
    );
}

#[test]
fn devices_answering_700_ms_late_for_their_first_4_s_are_connected_by_the_drivers_retries() {
    devices_misbehaving_at_start_up_are_connected_by_the_drivers_retries(
        "lateanswers",
        "answering 700 ms late",
        Duration::from_secs(4),
        false,
        |f, until| {
            f.slow_until = Some(until);
            f.input_delay = Duration::from_millis(700);
        },
        |s| s.input_delayed,
    );
}

#[test]
fn a_gyro_board_on_the_gps_path_and_a_gps_on_the_robot_path_are_refused_and_the_rest_runs() {
    let scratch = Scratch::new("wrongkinds");
    let emu = EmulatedRobot::start(&scratch.dir, true);
    // The receiver streams as if set up by an earlier host: binary positions and NMEA into the robot's port.
    emu.block_on(async {
        emu.gps().command("LOG COM1 BESTPOSB ONTIME 0.1").await;
        emu.gps().command("LOG COM1 GPGGA ONTIME 0.2").await;
    });
    let config = scratch.write_config(scratch.emulated_config().robot(emu.link("gps")).gps(emu.link("gyro")));
    let mut daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    c.next();
    let (robot, robot_took) = c.device_until("robot", Duration::from_secs(15), |d| d["message"].is_string());
    let (gps, gps_took) = c.device_until("gps", Duration::from_secs(15), |d| d["message"].is_string());
    // For 3 s more: never connected, nothing into the estimator, the daemon serving.
    let watched = Instant::now();
    let mut last = (robot.clone(), gps.clone());
    while watched.elapsed() < Duration::from_secs(3) {
        last = (c.device("robot"), c.device("gps"));
        for d in [&last.0, &last.1] {
            assert_ne!(d["state"], "connected", "{d}");
            assert_eq!(d["frames"], 0, "{d}");
        }
        let status = c.ask("?STATUS;", "STATUS");
        assert_eq!(status["estimator"]["measurements"], 0, "{status}");
        std::thread::sleep(Duration::from_millis(200));
    }
    eprintln!(
        "GPS on the robot path: {} after {robot_took:?} ({} rejects, state {}); gyro board on the GPS path: {} after \
         {gps_took:?} ({} rejects, state {}); the receiver got {} bytes, the board answered {} commands",
        robot["message"],
        last.0["rejects"],
        last.0["state"],
        gps["message"],
        last.1["rejects"],
        last.1["state"],
        emu.gps().stats().bytes_received,
        emu.gyro().stats().commands
    );
    for d in [&robot, &gps] {
        assert!(d["message"].as_str().unwrap().contains("another kind of device"), "{d}");
    }
    let pose = c.ask("?POSE;", "POSE");
    assert_ne!(pose["source"], "gps", "{pose}");
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}
