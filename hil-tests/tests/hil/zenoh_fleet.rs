//! Fleets over Zenoh (feature `zenoh`): ten daemons, each on its own emulated robot and with its own namespace,
//! through one router, seen by one subscriber on `locd/*/pose`; and a router that dies and comes back while the
//! socket's clients notice nothing. The router and its subscriber are `zenoh_client.py router` (Python's Eclipse
//! Zenoh), which logs each sample's robot, sequence number and arrival.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::free_port;
use crate::support::{wait_blocking, Client, Daemon, EmulatedRobot, Scratch};
use crate::zenoh_ros::{client_python, zenoh_config, Router};

const RATE_HZ: f64 = 10.0;

fn unix_now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_secs_f64()
}

/// One robot: its emulated devices (robot and gyro) and a daemon publishing as `namespace` through `router`.
struct Robot {
    _daemon: Daemon,
    _emu: EmulatedRobot,
    scratch: Scratch,
}

fn robot(name: &str, router: &str) -> Robot {
    let scratch = Scratch::new(name);
    let emu = EmulatedRobot::start(&scratch.dir, false);
    let zenoh = zenoh_config(router, name, 0, RATE_HZ);
    let config = scratch.write_config(
        scratch
            .emulated_config()
            .links(emu.links())
            .with(|c| c.zenoh = Some(zenoh)),
    );
    let daemon = Daemon::start(&config, &scratch.socket());
    Robot {
        _daemon: daemon,
        _emu: emu,
        scratch,
    }
}

/// The samples of `robot` logged in `[from, to)` (Unix seconds): their sequence numbers and arrival times.
fn samples_of(log: &Path, robot: &str, from: f64, to: f64) -> (Vec<i64>, Vec<f64>) {
    Router::samples(log)
        .into_iter()
        .filter(|(r, _, t)| r == robot && *t >= from && *t < to)
        .map(|(_, seq, t)| (seq, t))
        .unzip()
}

/// Held by each test here: the ten daemons of the fleet test load two cores enough to stretch the socket gaps that
/// the restart test compares before and during its outage, so the two never overlap.
static ONE_FLEET_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_fleet_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_FLEET_AT_A_TIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn largest_gap(times: &[f64]) -> f64 {
    times.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max)
}

#[test]
fn ten_robots_publish_through_one_router_at_their_rate() {
    let _alone = one_fleet_at_a_time();
    let python = client_python();
    let base = Scratch::new("zenoh-fleet");
    let log = base.path("router.log");
    let router = Router::start(&python, free_port(), &log);
    let names: Vec<String> = (0..10).map(|i| format!("robot{i}")).collect();
    let robots: Vec<Robot> = names.iter().map(|n| robot(n, &router.endpoint)).collect();
    let all_seen = wait_blocking(Duration::from_secs(40), || {
        let seen: std::collections::HashSet<String> = Router::samples(&log).into_iter().map(|s| s.0).collect();
        names.iter().all(|n| seen.contains(n))
    });
    assert!(all_seen.is_some(), "not every robot reached the router: {:?}", {
        let mut seen: Vec<String> = Router::samples(&log).into_iter().map(|s| s.0).collect();
        seen.dedup();
        seen
    });
    let from = unix_now() + 1.0;
    let seconds = 60.0;
    std::thread::sleep(Duration::from_secs_f64(seconds + 1.5));
    let to = from + seconds;
    let mut report = BTreeMap::new();
    for name in &names {
        let (seqs, times) = samples_of(&log, name, from, to);
        let rate = seqs.len() as f64 / seconds;
        let lost: i64 = seqs.windows(2).map(|w| w[1] - w[0] - 1).sum();
        report.insert(name.clone(), (seqs.len(), lost, largest_gap(&times)));
        assert!(
            (rate - RATE_HZ).abs() < 0.05 * RATE_HZ,
            "{name}: {rate:.2} Hz through the router, configured {RATE_HZ}"
        );
        // Reliable links with drop-on-congestion: nothing is lost while the network keeps up.
        assert_eq!(lost, 0, "{name}: {lost} samples missing from the sequence");
        assert!(seqs.windows(2).all(|w| w[1] > w[0]), "{name}: out of order");
    }
    // Every daemon kept serving its socket meanwhile.
    for r in &robots {
        let mut c = Client::connect(&r.scratch.socket());
        c.next();
        assert_eq!(c.request("?POSE;")["class"], "POSE");
    }
    eprintln!("fleet over zenoh, {seconds} s at {RATE_HZ} Hz: robot -> (samples, lost, largest gap s) {report:?}");
}

#[test]
fn a_router_that_dies_and_returns_costs_the_socket_nothing() {
    let _alone = one_fleet_at_a_time();
    let python = client_python();
    let scratch = Scratch::new("zenoh-router-restart");
    let port = free_port();
    let first_log = scratch.path("router-1.log");
    let router = Router::start(&python, port, &first_log);
    let endpoint = router.endpoint.clone();
    let robot = robot("rover", &endpoint);

    // Every POSE's arrival on the socket, from a client watching throughout.
    let arrivals = Arc::new(Mutex::new(Vec::<f64>::new()));
    let stop = Arc::new(AtomicBool::new(false));
    let watcher = {
        let mut c = Client::connect(&robot.scratch.socket());
        c.next();
        c.request(r#"?WATCH={"enable":true,"pose":true}"#);
        let (arrivals, stop) = (arrivals.clone(), stop.clone());
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                match c.next() {
                    Some(p) if p["class"] == "POSE" => arrivals.lock().unwrap().push(unix_now()),
                    Some(_) => {}
                    None => break,
                }
            }
        })
    };
    let up = wait_blocking(Duration::from_secs(30), || !Router::samples(&first_log).is_empty());
    assert!(up.is_some(), "no sample reached the first router");
    let nominal_from = unix_now();
    std::thread::sleep(Duration::from_secs(8));
    let killed = unix_now();
    router.kill();
    std::thread::sleep(Duration::from_secs(3));
    let second_log = scratch.path("router-2.log");
    let router = Router::start(&python, port, &second_log);
    // From the moment the new router listens (its process start, Python's included, is not the daemon's doing).
    let restart = Instant::now();
    let restarted = unix_now();
    let resumed =
        wait_blocking(Duration::from_secs(10), || !Router::samples(&second_log).is_empty()).map(|_| restart.elapsed());
    std::thread::sleep(Duration::from_secs(5));
    let end = unix_now();
    stop.store(true, Ordering::Relaxed);
    watcher.join().unwrap();
    drop(router);

    let arrivals = arrivals.lock().unwrap().clone();
    let window =
        |from: f64, to: f64| -> Vec<f64> { arrivals.iter().copied().filter(|&t| t >= from && t < to).collect() };
    let nominal = largest_gap(&window(nominal_from, killed));
    let outage = largest_gap(&window(killed, end));
    let resumed = resumed.unwrap_or_else(|| panic!("publishing never resumed after the router came back"));
    let (after, _) = samples_of(&second_log, "rover", restarted, end);
    eprintln!(
        "router killed for 3 s: socket's largest POSE gap {:.1} ms at nominal, {:.1} ms around the outage; \
         publishing resumed {:.0} ms after the router listened again ({} samples in the {:.1} s after)",
        nominal * 1e3,
        outage * 1e3,
        resumed.as_secs_f64() * 1e3,
        after.len(),
        end - restarted
    );
    assert!(resumed < Duration::from_secs(2), "publishing resumed after {resumed:?}");
    // A loaded machine stretches a gap now and then; the outage must not add one beyond that jitter.
    assert!(
        outage <= nominal * 1.5 + 0.02,
        "socket gap {outage:.3} s around the outage, {nominal:.3} s at nominal"
    );
    let rate = after.len() as f64 / (end - restarted - resumed.as_secs_f64());
    assert!(rate > 0.9 * RATE_HZ, "{rate:.1} Hz after the router came back");
}
