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
