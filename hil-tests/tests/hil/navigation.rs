//! Navigation through the real daemon: motion requests from a client `[control]` does not allow are refused and the
//! emulated robot stays still; from one it allows, the daemon drives it; a person stepping into the path stops it
//! short and it goes round; a route whose pose loses GPS and gyro together aborts once the position uncertainty
//! passes the limit.

use std::time::{Duration, Instant};

use locd::config::emulated::EmulatedConfig;
use locd::config::Config;
use locd::navigation::NavigationConfig;
use locd::server::control::ControlConfig;
use locd_types::Datum;

use hil_tests::emu::robot::RobotModel;
use hil_tests::obstacles::{Person, Walk};
use hil_tests::rig::RigOptions;
use hil_tests::scenario::Scenario;
use serde_json::Value;

use crate::support::{Client, Daemon, EmulatedRobot, Scratch};

/// `[navigation]` as given and `allowed_uids` as `[control]`.
fn navigation_config(navigation: NavigationConfig, allowed_uids: Vec<u32>) -> Config {
    Config {
        navigation: Some(navigation),
        control: ControlConfig {
            allowed_uids,
            allowed_groups: Vec::new(),
        },
        ..Config::default()
    }
}

/// A daemon on `emu` with `[navigation]`, a datum with a known bearing, and `allowed_uids` as `[control]`.
fn navigating_daemon(scratch: &Scratch, emu: &EmulatedRobot, allowed_uids: Vec<u32>) -> (Daemon, Client) {
    let mut base = navigation_config(NavigationConfig::default(), allowed_uids);
    base.estimator.datum = Some(Datum {
        lat: 34.0,
        lon: -118.0,
        height: 0.0,
        y_axis_bearing_deg: Some(0.0),
    });
    start_daemon(
        scratch,
        EmulatedConfig::new(base, &scratch.dir).links(emu.links()),
        &["robot", "gyro"],
    )
}

/// The daemon with `config`, and a client once `devices` are connected.
fn start_daemon(scratch: &Scratch, config: EmulatedConfig, devices: &[&str]) -> (Daemon, Client) {
    let config = scratch.write_config(config);
    let daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    for device in devices {
        c.device_until(device, Duration::from_secs(15), |d| d["state"] == "connected");
    }
    (daemon, c)
}

/// A second client watching NAV only, past its first status.
fn nav_watcher(scratch: &Scratch) -> Client {
    let mut watcher = Client::connect(&scratch.socket());
    assert_eq!(watcher.next().unwrap()["class"], "VERSION");
    let watching = watcher.ask(r#"?WATCH={"nav":true}"#, "WATCH");
    assert_eq!(
        (watching["nav"].as_bool(), watching["pose"].as_bool()),
        (Some(true), Some(false)),
        "{watching}"
    );
    let first = watcher.next().unwrap();
    assert_eq!(first["class"], "NAV", "{first}");
    watcher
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
    let mut watcher = nav_watcher(&scratch);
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

/// The figure5 world reduced to building A behind the start and one person, who waits 2 m left of the line ahead and
/// steps onto it, 5 m ahead of the start, when the robot comes within 4 m of them.
fn person_scenario() -> Scenario {
    let mut scenario = Scenario::load("figure5").unwrap();
    scenario.obstacles.retain(|o| o.label == "building A");
    scenario.gps_zones.clear();
    scenario.people = vec![Person {
        label: "person stepping in".into(),
        radius_m: 0.25,
        speed_m_s: 1.0,
        path: vec![[-2.0, 5.0], [0.0, 5.0]],
        start_s: None,
        start_when_robot_within_m: Some(4.0),
        walk: Walk::Once,
    }];
    scenario
}

fn p2at_rig(scratch: &Scratch, scenario: &Scenario, gps: bool) -> EmulatedRobot {
    let options = RigOptions {
        robot_model: RobotModel::P2at,
        gps,
        ..RigOptions::default()
    };
    EmulatedRobot::start_scenario(&scratch.dir, scenario, options)
}

/// Reads NAV lines until the route ends; the end event and the avoidance states seen, each with `note` at its start.
fn follow_route(watcher: &mut Client, limit: Duration, mut note: impl FnMut() -> String) -> (Value, Vec<String>) {
    let start = Instant::now();
    let mut states = Vec::new();
    loop {
        assert!(
            start.elapsed() < limit,
            "the route did not end within {limit:?}: {states:?}"
        );
        let line = watcher.next().expect("the NAV watch goes on");
        match line["event"].as_str() {
            Some("route_complete" | "aborted") => return (line, states),
            Some(_) => {}
            None => {
                let state = line["avoidance"]["state"].as_str().unwrap_or("?");
                if states.last().is_none_or(|s: &String| !s.starts_with(state)) {
                    states.push(format!("{state} {}", note()));
                }
            }
        }
    }
}

#[test]
fn a_person_stepping_into_the_path_stops_the_robot_short_and_it_goes_round_and_arrives() {
    let me = rustix::process::getuid().as_raw();
    let scratch = Scratch::new("navigation-person");
    let scenario = person_scenario();
    let emu = p2at_rig(&scratch, &scenario, false);
    let base = navigation_config(NavigationConfig::default(), vec![me]);
    // A datum so that the metric waypoint has its geodetic twin; without GPS the robot steers on dead reckoning,
    // calibrated as `locd calibrate` finds the scenario's robot.
    let r = &scenario.robot;
    let config = EmulatedConfig::new(base, &scratch.dir)
        .links(emu.links())
        .world_datum(scenario.datum)
        .calibrated(r.alpha_left, r.alpha_right, r.beta, r.axle_m);
    let (mut daemon, mut c) = start_daemon(&scratch, config, &["robot", "gyro"]);
    let mut watcher = nav_watcher(&scratch);
    let accepted = c.ask(
        r#"?GOTO={"x":0,"y":10,"label":"past the person","tolerance_m":0.5}"#,
        "NAV",
    );
    assert_eq!(accepted["state"], "driving", "{accepted}");
    let (end, states) = follow_route(&mut watcher, Duration::from_secs(120), || {
        let (t, stats) = (emu.rig.world.truth(), emu.rig.world.stats());
        format!(
            "at ({:.2}, {:.2}), clearance so far {:.2?}",
            t.x, t.y, stats.min_person_clearance_m
        )
    });
    let truth = emu.rig.world.truth();
    let stats = emu.rig.world.stats();
    let person = emu.rig.world.lock().obstacles().person_at(0, truth.t + 1.0).0;
    println!(
        "person in the path: {end}; avoidance {states:?}; clearance to the person {:?} m, collisions {}; robot at \
         ({:.2}, {:.2}), the person at {person:?}",
        stats.min_person_clearance_m, stats.collisions, truth.x, truth.y
    );
    assert_eq!(person, [0.0, 5.0], "the person stands on the line");
    assert_eq!(end["event"], "route_complete", "{end}");
    assert!(
        states.iter().any(|s| s.starts_with("stopped")),
        "the robot stopped for the person: {states:?}"
    );
    assert!(
        states.iter().any(|s| s.starts_with("following")),
        "and went round: {states:?}"
    );
    let clearance = stats.min_person_clearance_m.expect("a person in the world");
    assert!(clearance >= 0.3, "clearance {clearance:.2} m");
    assert_eq!(stats.collisions, 0, "{:?}", stats.collision_log);
    // The robot stops once its own pose is within the 0.5 m tolerance, so by the truth it arrives that plus the
    // pose's error away: dead reckoning over the 14 m driven, two turns in place included, drifts 0.84 to 0.95 m
    // across the way (the estimator's part: five runs, docs/navigation.md).
    let off = truth.x.hypot(truth.y - 10.0);
    assert!(off < 1.2, "arrived {off:.2} m from the waypoint");
    drop(c);
    daemon.stop(rustix::process::Signal::TERM);
    emu.stop();
}

#[test]
fn unplugging_gps_and_gyro_together_aborts_the_route_once_the_uncertainty_passes_the_limit() {
    let me = rustix::process::getuid().as_raw();
    let scratch = Scratch::new("navigation-blind");
    let mut scenario = Scenario::load("figure5").unwrap();
    scenario.obstacles.retain(|o| o.label == "building A");
    scenario.people.clear();
    let emu = p2at_rig(&scratch, &scenario, true);
    let mut navigation = NavigationConfig::default();
    // Just above a good fix's 0.8 m, so that some metres on odometry alone pass it.
    navigation.safety.max_position_sigma_m = 1.0;
    let base = navigation_config(navigation, vec![me]);
    let config = EmulatedConfig::new(base, &scratch.dir)
        .links(emu.links())
        .world_datum(scenario.datum);
    let (mut daemon, mut c) = start_daemon(&scratch, config, &["robot", "gyro", "gps"]);
    c.ask_until("?POSE;", "POSE", Duration::from_secs(30), |p| p["source"] == "gps");
    let mut watcher = nav_watcher(&scratch);
    let accepted = c.ask(r#"?GOTO={"x":0,"y":60,"label":"far"}"#, "NAV");
    assert_eq!(accepted["state"], "driving", "{accepted}");
    assert!(
        crate::support::wait_blocking(Duration::from_secs(10), || emu.speed() > 0.3).is_some(),
        "the robot drives"
    );
    let unplugged_at = emu.rig.world.truth().distance;
    emu.block_on(async {
        emu.gps().line().unplug().await;
        emu.gyro().line().unplug().await;
    });
    let unplugged = Instant::now();
    let (end, _) = follow_route(&mut watcher, Duration::from_secs(120), String::new);
    let after = unplugged.elapsed();
    let driven = emu.rig.world.truth().distance - unplugged_at;
    let stopped = crate::support::wait_blocking(Duration::from_secs(3), || emu.speed().abs() < 1e-3);
    let pose = c.ask("?POSE;", "POSE");
    println!(
        "GPS and gyro unplugged: {end} after {after:.1?} and {driven:.2} m; robot stopped {stopped:?} later; \
         devices {}",
        pose["devices"]
    );
    assert_eq!(end["event"], "aborted", "{end}");
    assert_eq!(end["reason"]["kind"], "position_uncertain", "{end}");
    assert!(end["reason"]["sigma_m"].as_f64().unwrap() > 1.0, "{end}");
    assert!(
        after > Duration::from_secs(1),
        "the route drove on until the uncertainty grew: {after:?}"
    );
    assert!(stopped.is_some(), "the robot stopped after the abort");
    assert_eq!(
        (pose["devices"]["gps"].as_str(), pose["devices"]["gyro"].as_str()),
        (Some("lost"), Some("lost")),
        "{pose}"
    );
    let nav = c.ask("?NAV;", "NAV");
    assert_eq!(
        (nav["state"].as_str(), nav["command"]["speed_mps"].as_f64()),
        (Some("aborted"), Some(0.0)),
        "{nav}"
    );
    drop(c);
    daemon.stop(rustix::process::Signal::TERM);
    emu.stop();
}
