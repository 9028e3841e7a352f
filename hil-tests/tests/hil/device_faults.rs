//! Device faults: unplugged cables, noisy lines, frames cut off, devices of the wrong kind, ports in use.

use std::time::{Duration, Instant};

use hil_tests::emu::gps_pty::GpsEmulatorHandle;
use rustix::process::Signal;

use crate::support::{wait_blocking, Client, Daemon, EmulatedRobot, Scratch};
use crate::{rig, rig_with_gps};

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
            "robot" => emu.rig.robot.line().unplug().await,
            "gyro" => emu.gyro().line().unplug().await,
            _ => gps.line().unplug().await,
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
            "robot" => emu.rig.robot.line().replug().await,
            "gyro" => emu.gyro().line().replug().await,
            _ => gps.line().replug().await,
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
    let line = emu.gyro().line();
    line.set_faults(|f| f.garbage_probability = 0.2);
    wait_blocking(Duration::from_secs(10), || line.stats().garbage_bursts >= 50).expect("50 noise bursts");
    line.set_faults(|f| f.garbage_probability = 0.0);
    let bursts = line.stats().garbage_bursts;
    let noisy = c.device("gyro");
    let noise_lost = noisy["lost"].as_u64().unwrap() - lost0;
    assert_eq!(noisy["state"], "connected", "{noisy}");
    assert!(noise_lost <= bursts / 4, "{noise_lost} frames lost to {bursts} bursts");
    emu.gyro()
        .set_faults(|f| f.corrupt_probability = 1.0 - 0.999f64.powi(104));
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

#[test]
fn a_second_daemon_on_the_same_serial_ports_does_not_steal_them() {
    let (_scratch, emu, mut first, mut c) = rig("ports");
    let other = Scratch::new("ports-second");
    let config = other.config_for(&emu);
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
    let config = scratch.write_config(scratch.emulated_config().robot(emu.link("robot")).gyro(&gps_link));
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
            emu.rig.robot.line().set_faults(|f| f.inject.extend_from_slice(burst));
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

/// `?STATUS;` counters of `device` as numbers: (frames, rejects, reconnects).
fn counters(c: &mut Client, device: &str) -> (u64, u64, u64) {
    let d = c.device(device);
    let n = |k: &str| d[k].as_u64().unwrap_or_else(|| panic!("no {k} in {d}"));
    (n("frames"), n("rejects"), n("reconnects"))
}

#[test]
fn garbage_and_a_bit_error_rate_of_1e_3_on_the_robot_and_gps_lines_are_counted_and_survived() {
    let (_scratch, emu, mut daemon, mut c) = rig_with_gps("linenoise");
    c.ask_until("?POSE;", "POSE", Duration::from_secs(10), |p| p["source"] == "gps");
    let devices = ["robot", "gps"];
    for (phase, change) in [
        (
            "garbage",
            Box::new(|f: &mut hil_tests::emu::line::LineFaults| {
                f.garbage_probability = 0.5;
                f.garbage_max = 32;
            }) as Box<dyn Fn(&mut _)>,
        ),
        (
            "BER 1e-3",
            Box::new(|f: &mut hil_tests::emu::line::LineFaults| {
                f.garbage_probability = 0.0;
                f.bit_error_rate = 1e-3;
            }),
        ),
    ] {
        let before: Vec<_> = devices.iter().map(|d| counters(&mut c, d)).collect();
        let line_before: Vec<_> = devices.iter().map(|d| emu.rig.line(d).unwrap().stats()).collect();
        for d in devices {
            emu.rig.line(d).unwrap().set_faults(&change);
        }
        // Three seconds of it, the pose served throughout.
        let start = Instant::now();
        let mut poses = 0;
        while start.elapsed() < Duration::from_secs(3) {
            let p = c.ask("?POSE;", "POSE");
            assert!(p["global"].is_object() || p["local"].is_object(), "{p}");
            poses += 1;
            std::thread::sleep(Duration::from_millis(100));
        }
        for d in devices {
            emu.rig.line(d).unwrap().set_faults(|f| *f = Default::default());
        }
        for (i, d) in devices.iter().enumerate() {
            let (frames0, rejects0, reconnects0) = before[i];
            let (frames, rejects, reconnects) = counters(&mut c, d);
            let line = emu.rig.line(d).unwrap().stats();
            let bursts = line.garbage_bursts - line_before[i].garbage_bursts;
            let corrupted = line.writes_corrupted - line_before[i].writes_corrupted;
            let flipped = line.bits_flipped - line_before[i].bits_flipped;
            let entry = c.device(d);
            eprintln!(
                "{d} line, {phase} for 3 s: {bursts} garbage bursts, {flipped} bits flipped in {corrupted} writes -> \
                 {} rejects counted, {} frames decoded meanwhile; state {}, {} reconnects; {poses} poses served",
                rejects - rejects0,
                frames - frames0,
                entry["state"],
                reconnects - reconnects0
            );
            assert_eq!(entry["state"], "connected", "{entry}");
            assert_eq!(reconnects, reconnects0, "{entry}");
            // The robot sends 10 SIPs a second, the receiver 10 epochs of several logs: most get through.
            assert!(frames - frames0 >= 15, "{d}: only {} frames in 3 s", frames - frames0);
            let counted = rejects - rejects0;
            if phase == "garbage" {
                // Junk between frames is hunted through, not counted as a frame; junk that looks like a header
                // costs one reject, or the frame it runs into.
                assert!(bursts >= 5, "{d}: only {bursts} bursts");
                assert!(counted <= 2 * bursts, "{d}: {counted} rejects for {bursts} bursts");
            } else {
                // Every corrupted write holds a frame with a bad checksum: one reject each, give or take a frame a
                // flipped length byte swallows or splits.
                assert!(corrupted >= 5, "{d}: only {corrupted} corrupted writes");
                assert!(
                    counted >= corrupted / 3,
                    "{d}: {counted} rejects for {corrupted} corrupted writes"
                );
            }
        }
    }
    let pose = c.ask("?POSE;", "POSE");
    assert_eq!(
        (pose["devices"]["robot"].as_str(), pose["devices"]["gps"].as_str()),
        (Some("connected"), Some("connected")),
        "{pose}"
    );
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}

#[test]
fn a_device_that_stops_mid_frame_for_good_is_flagged_lost_within_its_silence_timeout() {
    let (_scratch, emu, mut daemon, mut c) = rig_with_gps("midframe");
    c.ask_until("?POSE;", "POSE", Duration::from_secs(10), |p| p["degraded"] == false);
    // The daemon's silence timeouts (defaults): gyro 0.5 s, robot 1 s without a SIP, GPS 2 s without a frame.
    for (device, timeout) in [("gyro", 0.5), ("robot", 1.0), ("gps", 2.0)] {
        let line = emu.rig.line(device).unwrap();
        line.set_faults(|f| f.cut_next_write = true);
        let cut = wait_blocking(Duration::from_secs(2), || line.stats().cuts == 1).expect("the frame is cut");
        let cut_at = Instant::now() - cut.min(Duration::from_millis(5));
        let (pose, _) = c.ask_until("?POSE;", "POSE", Duration::from_secs(5), |p| {
            p["devices"][device] == "lost" && p["degraded"] == true
        });
        let flagged = cut_at.elapsed();
        // The daemon serves on meanwhile, from the other devices.
        let status = c.ask("?STATUS;", "STATUS");
        let others_connected = ["robot", "gyro", "gps"].iter().filter(|d| **d != device).all(|d| {
            status["devices"]
                .as_array()
                .unwrap()
                .iter()
                .any(|e| e["device"] == *d && e["state"] == "connected")
        });
        // It speaks again: the daemon reconnects.
        line.set_faults(|f| f.silent = false);
        let (entry, back) = c.device_until(device, Duration::from_secs(8), |d| d["state"] == "connected");
        eprintln!(
            "{device} stopped mid-frame ({} bytes held back): flagged lost and the pose degraded {flagged:?} after the \
             cut (silence timeout {timeout} s); others connected {others_connected}; speaking again, connected {back:?} \
             later ({}); pose {}",
            line.stats().bytes_silenced,
            entry["message"],
            pose["source"]
        );
        assert!(others_connected, "{status}");
        assert!(
            flagged.as_secs_f64() >= timeout * 0.8 && flagged.as_secs_f64() < timeout + 1.0,
            "{device} flagged after {flagged:?}"
        );
        assert!(back < Duration::from_secs(6), "{device} back after {back:?}");
    }
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}
