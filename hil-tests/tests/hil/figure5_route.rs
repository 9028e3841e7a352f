//! Figure 5 driven by the daemon: on each seed the emulated figure5 world (a P2-AT with its sonar ring, the GPS
//! receiver losing its fix between the towers, the parked car, the crossing pedestrian), the real daemon on it with
//! `[navigation]`, and `locd route hil-tests/scenarios/figure5-route.toml` driving A to B to A while a second client
//! watches the NAV stream. Scored by the world's truth: collisions, the distance of every arrival from its waypoint,
//! the pedestrian's clearance, and the times of the controller switches against the robot's entries into and exits
//! from the towers' GPS shadow.
//!
//! A run takes about eleven minutes of real time, so the seeds run at once in one test (each rig and daemon uses a
//! few percent of a core). `LOCD_FIGURE5_SEEDS=3,7` runs those seeds only.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use hil_tests::emu::robot::RobotModel;
use hil_tests::geo_frame::GpsZoneKind;
use hil_tests::rig::RigOptions;
use hil_tests::scenario::Scenario;
use locd::config::emulated::EmulatedConfig;
use locd::config::Config;
use locd::fusion::EstimatorMode;
use locd::navigation::{load_route, NavigationConfig, Waypoint};
use locd::server::control::ControlConfig;

use crate::support::{Client, Daemon, EmulatedRobot, Scratch, LOCD};

const SEEDS: std::ops::RangeInclusive<u64> = 1..=10;
/// The longest a run may take: 250 m at 0.4 m/s, turns, two bypasses and the waits.
const RUN_LIMIT: Duration = Duration::from_secs(20 * 60);

fn route_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("hil-tests/scenarios/figure5-route.toml")
}

/// One arrival, by the daemon's event and the world's truth at that moment.
#[derive(Debug)]
struct Arrival {
    label: String,
    truth_m: f64,
    reported_m: f64,
}

/// When the robot's truth entered or left the towers' shadow, and when the controller switched.
#[derive(Debug)]
struct Passage {
    entered: Instant,
    left: Option<Instant>,
    /// Where the truth left the shadow.
    left_at: Option<(f64, f64)>,
    /// When the truth, after leaving, was first clear of every zone of the receiver's, the towers' multipath bands
    /// (reported as good fixes, 10 to 30 m off) included.
    clear_of_zones: Option<Instant>,
}

#[derive(Debug)]
struct SeedRun {
    seed: u64,
    completed: bool,
    end: String,
    arrivals: Vec<Arrival>,
    /// Each switch: when the event arrived, the controller switched to.
    switches: Vec<(Instant, String)>,
    shadows: Vec<Passage>,
    /// Whether avoidance reported `stopped` or `yielding` while the robot was near the pedestrian's crossing.
    stopped_for_person: bool,
    collisions: u64,
    collision_log: String,
    min_person_clearance_m: Option<f64>,
    wall_s: f64,
    /// The truth where each controller switch happened.
    switch_truth: Vec<String>,
    /// The avoidance states past the parked car, with the truth.
    car_states: Vec<String>,
    /// At an abort: the global pose the navigator steered on against the truth.
    abort_pose: Option<PoseAgainstTruth>,
}

/// The daemon's global pose right after an abort, against the world's truth at that moment.
#[derive(Debug)]
struct PoseAgainstTruth {
    /// metres between the global position and the truth
    error_m: f64,
    /// the 1-sigma semi-major axis of the global position's covariance, metres (what the navigator checks)
    sigma_m: f64,
    /// degrees between the global heading and the truth's, and the heading's 1-sigma
    heading_error_deg: f64,
    heading_sigma_deg: f64,
    /// metres and seconds since the last good fix
    since_fix_m: f64,
    since_fix_s: f64,
}

impl PoseAgainstTruth {
    fn measure(c: &mut Client, truth: &locd_types::Truth) -> Option<PoseAgainstTruth> {
        let pose = c.ask("?POSE;", "POSE");
        let g = &pose["global"];
        let cov: Vec<f64> = g["cov"].as_array()?.iter().filter_map(|v| v.as_f64()).collect();
        let (a, b, d) = (cov[0], 0.5 * (cov[1] + cov[3]), cov[4]);
        let sigma_m = (0.5 * (a + d) + (0.25 * (a - d).powi(2) + b * b).sqrt()).sqrt();
        let dtheta = g["theta"].as_f64()? - truth.theta;
        Some(PoseAgainstTruth {
            error_m: (g["x"].as_f64()? - truth.x).hypot(g["y"].as_f64()? - truth.y),
            sigma_m,
            heading_error_deg: dtheta.sin().atan2(dtheta.cos()).to_degrees(),
            heading_sigma_deg: cov[8].sqrt().to_degrees(),
            since_fix_m: pose["since_good_fix"]["metres"].as_f64().unwrap_or(f64::NAN),
            since_fix_s: pose["since_good_fix"]["seconds"].as_f64().unwrap_or(f64::NAN),
        })
    }

    fn describe(&self) -> String {
        format!(
            "{:.2} m from the truth at a reported 1-sigma of {:.2} m, heading {:+.1} degrees off at a reported \
             {:.1}, {:.1} m and {:.1} s after the last good fix",
            self.error_m,
            self.sigma_m,
            self.heading_error_deg,
            self.heading_sigma_deg,
            self.since_fix_m,
            self.since_fix_s
        )
    }
}

impl SeedRun {
    /// For each passage through the shadow: seconds from entering to the switch to dead reckoning that covers it
    /// (negative: it came earlier, in the corridor's mouth), and from leaving to the switch back to GPS.
    fn switch_lags(&self) -> Vec<(Option<f64>, Option<f64>)> {
        self.shadows
            .iter()
            .map(|p| {
                let secs = |a: Instant, b: Instant| {
                    if a >= b {
                        a.duration_since(b).as_secs_f64()
                    } else {
                        -b.duration_since(a).as_secs_f64()
                    }
                };
                // The last switch up to a second past the entry, if it is to dead reckoning.
                let into = self
                    .switches
                    .iter()
                    .rev()
                    .find(|(at, _)| *at <= p.entered + Duration::from_secs(1))
                    .filter(|(at, to)| to == "dead_reckoning" && secs(*at, p.entered) > -10.0)
                    .map(|(at, _)| secs(*at, p.entered));
                let out = p.left.and_then(|left| {
                    self.switches
                        .iter()
                        .find(|(at, to)| *at >= left - Duration::from_secs(10) && to == "gps")
                        .map(|(at, _)| secs(*at, left))
                });
                (into, out)
            })
            .collect()
    }

    /// For each passage: seconds from the truth's clearing every zone of the receiver's (the shadow and the towers'
    /// multipath bands beside the mouths, where good-looking fixes are 10 to 30 m off) to the switch back to GPS,
    /// negative when it came earlier. The issue's shadow zones include the multipath near the walls, so this is the
    /// "leaving" the 2 s bound is held to (docs/navigation.md, "Back to GPS: leaving every zone").
    fn back_to_gps_after_clear(&self) -> Vec<Option<f64>> {
        self.shadows
            .iter()
            .map(|p| {
                p.clear_of_zones.and_then(|clear| {
                    self.switches
                        .iter()
                        .find(|(at, to)| *at >= clear - Duration::from_secs(10) && to == "gps")
                        .map(|(at, _)| {
                            if *at >= clear {
                                at.duration_since(clear).as_secs_f64()
                            } else {
                                -clear.duration_since(*at).as_secs_f64()
                            }
                        })
                })
            })
            .collect()
    }
}

/// Where the receiver's fix is not good: the outage between the towers and the degraded mouths of their corridor.
fn in_shadow(scenario: &Scenario, x: f64, y: f64) -> bool {
    matches!(
        scenario.gps_zone_at(x, y),
        Some(GpsZoneKind::Outage | GpsZoneKind::Degraded)
    )
}

/// The shipped `[navigation]`, or with `LOCD_FIGURE5_MAX_SIGMA_M` the position uncertainty allowed.
fn navigation() -> NavigationConfig {
    let mut n = NavigationConfig::default();
    if let Ok(sigma) = std::env::var("LOCD_FIGURE5_MAX_SIGMA_M") {
        n.safety.max_position_sigma_m = sigma.parse().expect("metres");
    }
    n
}

fn daemon_config(scratch: &Scratch, emu: &EmulatedRobot, scenario: &Scenario) -> PathBuf {
    let sim = Config::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/config/sim.toml"))).unwrap();
    let me = rustix::process::getuid().as_raw();
    let config = EmulatedConfig::new(sim, &scratch.dir)
        .links(emu.links())
        .world_datum(scenario.datum)
        .with(|c| {
            // GPS fused rather than switched: docs/navigation.md, "Figure 5 through the daemon".
            c.estimator.mode = EstimatorMode::Fuse;
            c.navigation = Some(navigation());
            c.control = ControlConfig {
                allowed_uids: vec![me],
                allowed_groups: Vec::new(),
            };
        });
    scratch.write_config(config)
}

fn run_seed(seed: u64, scratch: &Scratch) -> SeedRun {
    let scenario = Scenario::load("figure5").unwrap();
    let route: Vec<Waypoint> = load_route(&route_file(), &Vec::new()).unwrap();
    let options = RigOptions {
        seed: Some(seed),
        robot_model: RobotModel::P2at,
        gps: true,
        ..RigOptions::default()
    };
    let emu = EmulatedRobot::start_scenario(&scratch.dir, &scenario, options);
    let config = daemon_config(scratch, &emu, &scenario);
    let mut daemon = Daemon::start(&config, &scratch.socket());
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    for device in ["robot", "gyro", "gps"] {
        c.device_until(device, Duration::from_secs(30), |d| d["state"] == "connected");
    }
    c.ask_until("?POSE;", "POSE", Duration::from_secs(60), |p| p["source"] == "gps");
    let watching = c.ask(r#"?WATCH={"nav":true}"#, "WATCH");
    assert_eq!(watching["nav"], true, "{watching}");

    let started = Instant::now();
    let driver = Command::new(LOCD)
        .args(["route", "--socket"])
        .arg(scratch.socket())
        .arg(route_file())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("locd route starts");
    let mut driver = ChildGuard(driver);

    let done = AtomicBool::new(false);
    let mut run = std::thread::scope(|s| {
        // The truth, sampled every 10 ms: passages through the shadow.
        let sampler = s.spawn(|| {
            let mut shadows: Vec<Passage> = Vec::new();
            let mut inside = false;
            while !done.load(Ordering::Relaxed) {
                let t = emu.rig.world.truth();
                let now = in_shadow(&scenario, t.x, t.y);
                if now && !inside {
                    shadows.push(Passage {
                        entered: Instant::now(),
                        left: None,
                        left_at: None,
                        clear_of_zones: None,
                    });
                } else if !now && inside {
                    if let Some(p) = shadows.last_mut() {
                        p.left = Some(Instant::now());
                        p.left_at = Some((t.x, t.y));
                    }
                }
                if let Some(p) = shadows
                    .last_mut()
                    .filter(|p| p.left.is_some() && p.clear_of_zones.is_none())
                {
                    if scenario.gps_zone_at(t.x, t.y).is_none() {
                        p.clear_of_zones = Some(Instant::now());
                    }
                }
                inside = now;
                std::thread::sleep(Duration::from_millis(10));
            }
            shadows
        });
        let mut run = SeedRun {
            seed,
            completed: false,
            end: String::new(),
            arrivals: Vec::new(),
            switches: Vec::new(),
            shadows: Vec::new(),
            stopped_for_person: false,
            collisions: 0,
            collision_log: String::new(),
            min_person_clearance_m: None,
            wall_s: 0.0,
            abort_pose: None,
            switch_truth: Vec::new(),
            car_states: Vec::new(),
        };
        loop {
            assert!(started.elapsed() < RUN_LIMIT, "seed {seed}: the route took too long");
            let line = c.next().expect("the NAV watch goes on");
            if line["class"] != "NAV" {
                continue;
            }
            match line["event"].as_str() {
                Some("controller_switch") => {
                    let truth = emu.rig.world.truth();
                    let to = line["to"].as_str().unwrap_or("?").to_string();
                    run.switch_truth.push(format!(
                        "{to} at ({:.1}, {:.1}), pose ({:.1}, {:.1})",
                        truth.x,
                        truth.y,
                        line["x"].as_f64().unwrap_or(f64::NAN),
                        line["y"].as_f64().unwrap_or(f64::NAN)
                    ));
                    run.switches.push((Instant::now(), to));
                }
                Some("arrived") => {
                    let truth = emu.rig.world.truth();
                    let index = line["index"].as_u64().unwrap() as usize;
                    let w = route[index].local.unwrap();
                    run.arrivals.push(Arrival {
                        label: line["label"].as_str().unwrap_or("?").to_string(),
                        truth_m: (truth.x - w.x).hypot(truth.y - w.y),
                        reported_m: line["distance_m"].as_f64().unwrap(),
                    });
                }
                Some("route_complete") => {
                    run.completed = true;
                    run.end = line.to_string();
                    break;
                }
                Some("aborted") => {
                    run.end = line.to_string();
                    let truth = emu.rig.world.truth();
                    run.abort_pose = PoseAgainstTruth::measure(&mut c, &truth);
                    break;
                }
                Some(_) => {}
                None => {
                    let truth = emu.rig.world.truth();
                    let state = &line["avoidance"]["state"];
                    if (state == "stopped" || state == "yielding") && (truth.y - 100.0).abs() < 6.0 {
                        run.stopped_for_person = true;
                    }
                    // Past the parked car (y 14 to 18.5): each change of the avoidance state, with the truth.
                    let kind = state.as_str().unwrap_or("?");
                    if (10.0..22.0).contains(&truth.y) && !run.car_states.last().is_some_and(|s| s.starts_with(kind)) {
                        run.car_states.push(format!(
                            "{kind} at ({:.2}, {:.2}, {:.0} deg)",
                            truth.x,
                            truth.y,
                            truth.theta.to_degrees()
                        ));
                    }
                }
            }
        }
        done.store(true, Ordering::Relaxed);
        run.shadows = sampler.join().unwrap();
        run
    });
    run.wall_s = started.elapsed().as_secs_f64();
    let stats = emu.rig.world.stats();
    run.collisions = stats.collisions;
    run.collision_log = format!("{:?}", stats.collision_log);
    if let Ok(dir) = std::env::var("LOCD_FIGURE5_KEEP_LOGS") {
        let _ = std::fs::copy(&daemon.log, Path::new(&dir).join(format!("figure5-daemon-{seed}.log")));
    }
    run.min_person_clearance_m = stats.min_person_clearance_m;
    let exit = driver.0.wait().unwrap();
    assert_eq!(
        exit.success(),
        run.completed,
        "seed {seed}: locd route exits {exit} after {}",
        run.end
    );
    daemon.stop(rustix::process::Signal::TERM);
    drop(c);
    emu.stop();
    run
}

/// Kills the child if the test fails while it runs.
struct ChildGuard(std::process::Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn min_median_max(mut values: Vec<f64>) -> (f64, f64, f64) {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    let median = if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    };
    (values[0], median, values[n - 1])
}

/// Ignored: a run is eleven minutes of real time (the route is 239 m at a top speed of 0.4 m/s), more than the CI's
/// budget leaves. Run with `cargo test -p locd --test hil -- --ignored figure5 --nocapture`; docs/navigation.md,
/// "Figure 5 through the daemon", has the runs.
#[test]
#[ignore = "eleven minutes of real time: run on demand (docs/navigation.md, Figure 5 through the daemon)"]
fn the_daemon_drives_figure5_a_to_b_to_a_on_every_seed() {
    let seeds: Vec<u64> = match std::env::var("LOCD_FIGURE5_SEEDS") {
        Ok(list) => list.split(',').map(|s| s.trim().parse().expect("a seed")).collect(),
        Err(_) => SEEDS.collect(),
    };
    // Made on this thread, which holds one rig slot for all of them: the seeds start together.
    let scratches: Vec<Scratch> = seeds.iter().map(|s| Scratch::new(&format!("figure5-{s}"))).collect();
    let results: Vec<std::thread::Result<SeedRun>> = std::thread::scope(|s| {
        let handles: Vec<_> = seeds
            .iter()
            .zip(&scratches)
            .map(|(&seed, scratch)| s.spawn(move || run_seed(seed, scratch)))
            .collect();
        handles.into_iter().map(|h| h.join()).collect()
    });
    let mut runs = Vec::new();
    for (seed, r) in seeds.iter().zip(results) {
        match r {
            Ok(run) => runs.push(run),
            Err(panic) => {
                eprintln!("figure5: seed {seed} failed");
                std::panic::resume_unwind(panic);
            }
        }
    }
    for r in &runs {
        let arrivals: Vec<String> = r
            .arrivals
            .iter()
            .map(|a| format!("{} {:.2} ({:.2})", a.label, a.truth_m, a.reported_m))
            .collect();
        let lags: Vec<String> = r
            .switch_lags()
            .iter()
            .zip(&r.shadows)
            .zip(r.back_to_gps_after_clear())
            .map(|(((i, o), p), gps_after_clear)| {
                let through_bands = match (p.left, p.clear_of_zones) {
                    (Some(left), Some(clear)) => clear.duration_since(left).as_secs_f64(),
                    _ => f64::NAN,
                };
                format!(
                    "in {i:+.2?} s out {o:+.2?} s (left at {:.1?}, then {through_bands:.1} s in the multipath band; \
                     GPS {gps_after_clear:+.2?} s after clear of every zone)",
                    p.left_at
                )
            })
            .collect();
        println!(
            "figure5 seed {}: {} in {:.0} s, {} collisions, pedestrian clearance {:.2?} m (stopped for it: {}), \
             arrivals by truth (by the daemon) {}; shadow passages {}; switches {}; end {}; pose at the end {:?}; \
             collisions {}",
            r.seed,
            if r.completed { "A-B-A complete" } else { "NOT complete" },
            r.wall_s,
            r.collisions,
            r.min_person_clearance_m,
            r.stopped_for_person,
            arrivals.join(", "),
            lags.join("; "),
            r.switch_truth.join(", "),
            r.end,
            r.abort_pose.as_ref().map(PoseAgainstTruth::describe),
            r.collision_log
        );
        if r.collision_log.contains("parked car") {
            println!("figure5 seed {}: past the car {}", r.seed, r.car_states.join(", "));
        }
    }
    for r in &runs {
        assert!(r.completed, "seed {}: the route ended with {}", r.seed, r.end);
        assert_eq!(r.collisions, 0, "seed {}: {}", r.seed, r.collision_log);
        assert_eq!(r.arrivals.len(), 7, "seed {}: {:?}", r.seed, r.arrivals);
        assert_eq!(
            r.shadows.len(),
            2,
            "seed {}: one shadow out and one back: {:?}",
            r.seed,
            r.shadows
        );
        for (i, ((into, _), out)) in r.switch_lags().into_iter().zip(r.back_to_gps_after_clear()).enumerate() {
            let into = into.unwrap_or_else(|| panic!("seed {}: no switch to dead reckoning in shadow {i}", r.seed));
            let out = out.unwrap_or_else(|| panic!("seed {}: no switch back to GPS after shadow {i}", r.seed));
            assert!(
                into <= 1.0,
                "seed {}: shadow {i}: dead reckoning {into:.2} s after entering",
                r.seed
            );
            assert!(
                out <= 2.0,
                "seed {}: shadow {i}: GPS {out:.2} s after clearing every zone",
                r.seed
            );
        }
    }
    let arrivals: Vec<f64> = runs.iter().flat_map(|r| r.arrivals.iter().map(|a| a.truth_m)).collect();
    let (lo, median, hi) = min_median_max(arrivals);
    let ins: Vec<f64> = runs.iter().flat_map(|r| r.switch_lags()).filter_map(|l| l.0).collect();
    let outs: Vec<f64> = runs.iter().flat_map(|r| r.switch_lags()).filter_map(|l| l.1).collect();
    let outs_clear: Vec<f64> = runs
        .iter()
        .flat_map(|r| r.back_to_gps_after_clear())
        .flatten()
        .collect();
    let clearances: Vec<f64> = runs.iter().filter_map(|r| r.min_person_clearance_m).collect();
    let ins = min_median_max(ins);
    let outs = min_median_max(outs);
    let outs_clear = min_median_max(outs_clear);
    println!(
        "figure5 over {} seeds: arrival error by truth {lo:.2} / {median:.2} / {hi:.2} m (min / median / max of {}); \
         to dead reckoning {:+.2} / {:+.2} / {:+.2} s after entering the shadow, back to GPS {:+.2} / {:+.2} / \
         {:+.2} s after leaving it, {:+.2} / {:+.2} / {:+.2} s after clearing every zone; pedestrian clearance \
         {:.2?} m; run {:.0?} s",
        runs.len(),
        runs.iter().map(|r| r.arrivals.len()).sum::<usize>(),
        ins.0,
        ins.1,
        ins.2,
        outs.0,
        outs.1,
        outs.2,
        outs_clear.0,
        outs_clear.1,
        outs_clear.2,
        (!clearances.is_empty()).then(|| min_median_max(clearances)),
        runs.iter().map(|r| r.wall_s).fold(0.0, f64::max),
    );
    assert!(hi <= 2.5, "every arrival within 2.5 m: worst {hi:.2} m");
    assert!(median <= 1.2, "median arrival within 1.2 m: {median:.2} m");
}
