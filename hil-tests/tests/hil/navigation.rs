//! Navigation through the real daemon: motion requests from a client `[control]` does not allow are refused and the
//! emulated robot stays still; from one it allows, the daemon drives it.

use std::time::{Duration, Instant};

use locd::config::emulated::EmulatedConfig;
use locd::config::Config;
use locd::navigation::NavigationConfig;
use locd::server::control::ControlConfig;
use locd_types::Datum;

use crate::support::{Client, Daemon, EmulatedRobot, Scratch};

/// A daemon on `emu` with `[navigation]`, a datum with a known bearing, and `allowed_uids` as `[control]`.
fn navigating_daemon(scratch: &Scratch, emu: &EmulatedRobot, allowed_uids: Vec<u32>) -> (Daemon, Client) {
    let mut base = Config {
        navigation: Some(NavigationConfig::default()),
        control: ControlConfig {
            allowed_uids,
            allowed_groups: Vec::new(),
        },
        ..Config::default()
    };
    base.estimator.datum = Some(Datum {
        lat: 34.0,
        lon: -118.0,
        height: 0.0,
        y_axis_bearing_deg: Some(0.0),
    });
    let config = scratch.write_config(EmulatedConfig::new(base, &scratch.dir).links(emu.links()));
    let daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    for device in ["robot", "gyro"] {
        c.device_until(device, Duration::from_secs(10), |d| d["state"] == "connected");
    }
    (daemon, c)
}

/// The emulated robot's fastest truth speed over `d`, m/s.
fn top_speed(emu: &EmulatedRobot, d: Duration) -> f64 {
    let end = Instant::now() + d;
    let mut top: f64 = 0.0;
    while Instant::now() < end {
        top = top.max(emu.speed().abs());
        std::thread::sleep(Duration::from_millis(50));
    }
    top
}

#[test]
fn an_unauthorised_goto_is_refused_and_an_authorised_one_drives_the_robot() {
    let me = rustix::process::getuid().as_raw();
    let scratch = Scratch::new("navigation-auth");
    let emu = EmulatedRobot::start(&scratch.dir, false);

    let (mut daemon, mut c) = navigating_daemon(&scratch, &emu, vec![me.wrapping_add(1)]);
    let refused = c.ask(r#"?GOTO={"x":0,"y":5}"#, "ERROR");
    assert!(
        refused["message"].as_str().unwrap().starts_with("not authorised"),
        "{refused}"
    );
    let still = top_speed(&emu, Duration::from_millis(1500));
    let nav = c.ask("?NAV;", "NAV");
    println!("unauthorised GOTO: {refused}; robot's top speed over 1.5 s {still:.4} m/s; NAV {nav}");
    assert_eq!(still, 0.0, "the robot did not move");
    assert_eq!(nav["state"], "idle", "{nav}");
    assert_eq!(nav["command"]["speed_mps"], 0.0, "{nav}");
    drop(c);
    daemon.stop(rustix::process::Signal::TERM);

    let (mut daemon, mut c) = navigating_daemon(&scratch, &emu, vec![me]);
    let mut watcher = Client::connect(&scratch.socket());
    assert_eq!(watcher.next().unwrap()["class"], "VERSION");
    let watching = watcher.ask(r#"?WATCH={"nav":true}"#, "WATCH");
    assert_eq!(
        (watching["nav"].as_bool(), watching["pose"].as_bool()),
        (Some(true), Some(false)),
        "{watching}"
    );
    let idle = watcher.next().unwrap();
    assert_eq!(
        (idle["class"].as_str(), idle["state"].as_str()),
        (Some("NAV"), Some("idle")),
        "{idle}"
    );
    let accepted = c.ask(r#"?GOTO={"x":0,"y":5,"label":"ahead"}"#, "NAV");
    assert_eq!(accepted["state"], "driving", "{accepted}");
    let moving = top_speed(&emu, Duration::from_millis(2500));
    let nav = c.ask("?NAV;", "NAV");
    println!("authorised GOTO: robot's top speed over 2.5 s {moving:.3} m/s; NAV {nav}");
    assert!(moving > 0.2, "the daemon drives the robot: {moving} m/s");
    assert_eq!(nav["state"], "driving", "{nav}");
    assert!(nav["command"]["speed_mps"].as_f64().unwrap() > 0.2, "{nav}");
    // The client goes: its route aborts and the robot stops.
    drop(c);
    std::thread::sleep(Duration::from_millis(1500));
    let after = top_speed(&emu, Duration::from_millis(500));
    println!("after the client left: top speed {after:.4} m/s");
    assert!(after < 0.01, "the robot stopped when its client left: {after} m/s");
    // The watcher saw the route drive and then abort with the reason.
    let mut states = Vec::new();
    let aborted = loop {
        let line = watcher.next().expect("the NAV watch goes on");
        assert_eq!(line["class"], "NAV", "only NAV objects stream: {line}");
        if line["event"] == "aborted" {
            break line;
        }
        states.push(line["state"].as_str().unwrap_or("?").to_string());
    };
    println!(
        "NAV watch: states {:?} then {aborted}",
        states.iter().collect::<std::collections::BTreeSet<_>>()
    );
    assert!(states.iter().any(|s| s == "driving"), "{states:?}");
    assert_eq!(aborted["reason"]["kind"], "client_gone", "{aborted}");
    daemon.stop(rustix::process::Signal::TERM);
    emu.stop();
}
