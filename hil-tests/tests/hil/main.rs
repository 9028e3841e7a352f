//! The hardware-in-the-loop suite, one test binary so its tests overlap: the real `locd` binary against the emulated
//! Pioneer AT, gyro board and NovAtel receiver on ptys, spoken to only through its socket, its signals and its exit
//! codes (accuracy, clients, device and start-up faults, GPS outages, the robot's safety), each device task
//! in-process against its emulator (`robot_task`, `gyro_task`, `gps_task`), and Debian's gpsd on the emulated
//! receiver (`gpsd_nmea`). Each test has its own scratch directory, socket and ptys, waits on conditions, and prints
//! what it measured. The accuracy runs take five minutes of real time; their test sorts first, so the others run
//! beside it.

#[path = "../support/mod.rs"]
mod support;

mod accuracy;
mod cli_output;
mod clients;
mod device_faults;
mod figure5_route;
#[cfg(feature = "foxglove")]
mod foxglove_view;
mod gps_outage;
mod gps_task;
mod gpsd_clients;
mod gpsd_nmea;
mod gyro_task;
mod navigation;
mod robot_safety;
mod robot_task;
mod startup_faults;
#[cfg(feature = "zenoh")]
mod zenoh_fleet;
#[cfg(feature = "zenoh")]
mod zenoh_ros;

use std::time::Duration;

use serde_json::Value;
use support::{Client, Daemon, EmulatedRobot, Scratch};

/// Starts the emulators and a daemon on them, and waits until both devices are connected.
pub fn rig(name: &str) -> (Scratch, EmulatedRobot, Daemon, Client) {
    let scratch = Scratch::new(name);
    let emu = EmulatedRobot::start(&scratch.dir, false);
    let config = scratch.config_for(&emu);
    let daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    for device in ["robot", "gyro"] {
        c.device_until(device, Duration::from_secs(10), |d| d["state"] == "connected");
    }
    (scratch, emu, daemon, c)
}

/// [`rig`] with the emulated NovAtel receiver at `gps` too.
pub fn rig_with_gps(name: &str) -> (Scratch, EmulatedRobot, Daemon, Client) {
    let scratch = Scratch::new(name);
    let emu = EmulatedRobot::start(&scratch.dir, true);
    let config = scratch.config_for(&emu);
    let daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    for device in ["robot", "gyro", "gps"] {
        c.device_until(device, Duration::from_secs(15), |d| d["state"] == "connected");
    }
    (scratch, emu, daemon, c)
}

/// The global pose's position in the local frame.
pub fn global_xy(pose: &Value) -> (f64, f64) {
    let local = &pose["global"];
    match (local["x"].as_f64(), local["y"].as_f64()) {
        (Some(x), Some(y)) => (x, y),
        _ => panic!("no global position in {pose}"),
    }
}

/// A port on loopback nobody listens on now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}
