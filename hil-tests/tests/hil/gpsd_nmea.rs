//! Does real GPS software accept the emulator's NMEA? Debian's gpsd reads the emulated receiver's GGA/RMC/GST/VTG
//! from its pty and must report TPVs with a 3D fix at the emulated position and the emulated UTC time.
//!
//! It needs Debian's `gpsd` and `gpspipe` (installed on first use when missing, see
//! `hil_tests::debian_packages`).

use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use hil_tests::emu::gps_pty::GpsEmulator;
use hil_tests::emu::gps_receiver::{utc_of, GpsReceiver, ReceiverSettings};
use hil_tests::geodesy_ref::geodetic_to_local;
use hil_tests::pty::PtyDevice;
use hil_tests::world::{RobotSettings, SharedWorld, World};
use locd_types::Datum;

fn scratch_dir() -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    let dir = std::env::temp_dir().join(format!("locd-gpsd-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Kills gpsd when the test ends, however it ends.
struct Child(std::process::Child);
impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gpsd_decodes_the_emulators_nmea_into_correct_tpv() {
    hil_tests::debian_packages::ensure(&["gpsd", "gpsd-clients"]);
    let dir = scratch_dir();
    let datum = Datum::default();
    let world = SharedWorld::new(World::commanded(RobotSettings::default(), 3));
    let clock = world.spawn_realtime();
    let device = PtyDevice::create(&dir, "gps").unwrap();
    // gpsd drops root privileges before opening the device.
    let pts = device.pts_path().unwrap().to_path_buf();
    std::fs::set_permissions(&pts, std::fs::Permissions::from_mode(0o666)).unwrap();
    let settings = ReceiverSettings {
        startup_commands: ["GPGGA", "GPRMC", "GPGST", "GPVTG"]
            .iter()
            .map(|m| format!("LOG COM1 {m} ONTIME 1"))
            .collect(),
        ..ReceiverSettings::default()
    };
    let expected_utc = utc_of((settings.start_week as u64 * 604_800 + settings.start_seconds as u64) * 1000);
    let receiver = GpsReceiver::new(settings, datum, vec![], 4);
    let (_emulator, task) = GpsEmulator::new(receiver, world.clone(), device).spawn();

    let port = 29470 + (std::process::id() % 500) as u16;
    let _gpsd = Child(
        Command::new("gpsd")
            .args(["-N", "-n", "-S", &port.to_string(), "-P"])
            .arg(dir.join("gpsd.pid"))
            .arg(&pts)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("gpsd"),
    );
    tokio::time::sleep(Duration::from_secs(1)).await;
    let out = tokio::task::spawn_blocking(move || {
        Command::new("timeout")
            .args(["20", "gpspipe", "-w", "-n", "12", &format!("localhost:{port}")])
            .output()
            .expect("gpspipe")
    })
    .await
    .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let tpvs: Vec<serde_json::Value> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        // The first report of a run may come from a GGA before any RMC gave the date: it has no time.
        .filter(|v| v["class"] == "TPV" && v["mode"].as_i64() == Some(3) && v["time"].is_string())
        .collect();
    eprintln!("gpsd said:\n{text}");
    assert!(!tpvs.is_empty(), "no 3D TPV from gpsd");
    for tpv in &tpvs {
        let (lat, lon) = (tpv["lat"].as_f64().unwrap(), tpv["lon"].as_f64().unwrap());
        let (x, y, _) = geodetic_to_local(&datum, lat, lon, datum.height);
        assert!(x.hypot(y) < 4.0, "gpsd position {x:.2}, {y:.2} m from the truth");
        let time = tpv["time"].as_str().unwrap();
        let date = format!(
            "{:04}-{:02}-{:02}",
            expected_utc.year, expected_utc.month, expected_utc.day
        );
        assert!(time.starts_with(&date), "gpsd time {time}, expected {date}");
        assert!(tpv["speed"].as_f64().unwrap() < 0.2, "robot at rest");
        let hae = tpv["altHAE"].as_f64().unwrap();
        assert!((hae - datum.height).abs() < 8.0, "altHAE {hae}");
    }
    task.abort();
    clock.abort();
    let _ = std::fs::remove_dir_all(&dir);
}
