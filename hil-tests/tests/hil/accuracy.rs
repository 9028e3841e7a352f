//! Accuracy through the daemon: each of the paper's runs (the four indoor runs of Figure 4 and the outdoor run of
//! Figure 5, that one twice: GPS switched and GPS fused) driven by the emulated world on ptys, the real daemon on
//! them with the calibrated `config/sim.toml` estimator and `--record`, a client watching every pose. Each run is scored against the world's ground truth and
//! held under a bound; then `locd replay` on the daemon's own recording must give every streamed pose again, bit for
//! bit.
//!
//! The six runs take up to five minutes of real time each, so they run at once, in one test whose name sorts first
//! in this binary: libtest starts it before the others, which then run beside it.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use hil_tests::rig::RigOptions;
use hil_tests::scenario::Scenario;
use locd::config::emulated::EmulatedConfig;
use locd::config::Config;
use locd::fusion::EstimatorMode;
use locd::geodesy::{Datum, Geodetic, LocalFrame};
use locd::measurement::{GpsQuality, Measurement};
use locd::offline::eval::{distance_at, evaluate, truth_at, Technique, TrackScore};
use locd::offline::replay::recorded_measurements;
use locd::recorder::open_recording;
use locd_types::json_lines::read_truth;
use locd_types::Truth;
use rustix::process::Signal;
use serde_json::Value;

use crate::support::{Client, Daemon, EmulatedRobot, Scratch, LOCD};

/// What a run must stay within: the largest figure `locd eval` gives over seeds 1-20 of the scenario offline
/// (`hil-tests/eval-seeds --scenario NAME --seeds 1..20`, `config/sim.toml`, outdoors with the scenario's datum;
/// docs/experiments.md, "GPS fused"), times [`MARGIN`]. The live world steps in real time, so its slip (and,
/// outdoors, the receiver's wander and multipath) are not the offline seed's draws: a run is taken as one more
/// draw, which exceeds the largest of 20 with probability 1/21. The margin brings that to about 1/1000 a run: for a
/// 2-D error of Rayleigh-like size the largest of 20 draws sits near the 95 % point (2.45 sigma) and the 99.9 %
/// point is 3.72 sigma, 1.52 times it. The outage-specific bounds below are not figures `eval` reports per seed;
/// they stay the live runs' measurements with their margin.
struct Bound {
    /// The run's name in reports (the scenario's, or with the mode where it is not the default).
    label: &'static str,
    scenario: &'static str,
    /// `estimator.mode` of the daemon's config.
    mode: EstimatorMode,
    /// Outdoors: the GPS receiver is emulated and the daemon has the scenario's datum.
    gps: bool,
    /// Table 1's metric for the daemon's pose: final position error over distance travelled, the offline maximum
    /// over seeds 1-20 (a fraction) before the margin.
    final_over_distance: f64,
    /// Outdoor only: the global pose's largest and root-mean-square error over the run, metres, offline maxima over
    /// seeds 1-20 before the margin. The largest comes from the receiver: the pose, back on GPS after the second
    /// outage, anchors on a fix the receiver reports good (sigma 0.8 m) in the middle of a multipath jump.
    max_error_m: Option<f64>,
    rms_error_m: Option<f64>,
}

/// See [`Bound`]: a live run is one more draw, and 1.5 times the largest of 20 is about its 99.9 % point.
const MARGIN: f64 = 1.5;

// Offline over seeds 1-20, min / median / max of the final error (docs/experiments.md, "GPS fused"): triangle
// 0.22 / 0.60 / 1.82 %, loop 0.05 / 1.01 / 1.62 %, out-and-back 0.21 / 1.07 / 2.29 %, corridors 0.10 / 0.62 /
// 1.63 %; outdoor, switched: 0.39 / 1.12 / 1.82 %, max error up to 6.56 m, rms up to 1.90 m (multipath fixes
// re-anchored on after an outage); fused: 0.34 / 0.74 / 1.20 %, max error up to 2.21 m, rms up to 1.20 m
// (docs/experiments.md, "A degraded zone's error stays in the zone").
const BOUNDS: [Bound; 6] = [
    Bound {
        label: "triangle",
        scenario: "triangle",
        mode: EstimatorMode::Switch,
        gps: false,
        final_over_distance: 0.0182,
        max_error_m: None,
        rms_error_m: None,
    },
    Bound {
        label: "loop",
        scenario: "loop",
        mode: EstimatorMode::Switch,
        gps: false,
        final_over_distance: 0.0162,
        max_error_m: None,
        rms_error_m: None,
    },
    Bound {
        label: "out-and-back",
        scenario: "out-and-back",
        mode: EstimatorMode::Switch,
        gps: false,
        final_over_distance: 0.0229,
        max_error_m: None,
        rms_error_m: None,
    },
    Bound {
        label: "corridors",
        scenario: "corridors",
        mode: EstimatorMode::Switch,
        gps: false,
        final_over_distance: 0.0163,
        max_error_m: None,
        rms_error_m: None,
    },
    Bound {
        label: "outdoor",
        scenario: "outdoor",
        mode: EstimatorMode::Switch,
        gps: true,
        final_over_distance: 0.0182,
        max_error_m: Some(6.56),
        rms_error_m: Some(1.90),
    },
    // The same run with GPS fused (`estimator.mode = "fuse"`), and replay equality in that mode.
    Bound {
        label: "outdoor-fuse",
        scenario: "outdoor",
        mode: EstimatorMode::Fuse,
        gps: true,
        final_over_distance: 0.0120,
        max_error_m: Some(2.21),
        rms_error_m: Some(1.20),
    },
];

/// The emulated receiver's 99.9 % radial error, metres: 0.8 m per axis, sqrt(-2 ln 0.001) = 3.72 sigmas.
const RECEIVER_RADIAL_999_M: f64 = 3.0;

/// Largest error of the global pose while dead reckoning, metres (measured 0.85-0.86 m and 1.16-1.64 m through the
/// two outages, 5.5-6.2 m bridged each; it includes the error of the fix the outage started from).
const OUTAGE_MAX_ERROR_M: f64 = 2.5;

/// One pose as the watching client received it.
struct Streamed {
    pose: Value,
    /// World time when the client had it (the truth's clock).
    world_t: f64,
}

/// One stretch of dead reckoning between GPS anchors, as the daemon's global pose went through it.
#[derive(Debug)]
struct Outage {
    /// World time the pose left GPS and came back to it, seconds.
    from: f64,
    to: f64,
    /// Largest `since_good_fix.metres` during it: the distance bridged.
    bridged_m: f64,
    /// Largest error against the truth during it, metres.
    max_error_m: f64,
    /// The global pose's step at the switch to dead reckoning, less the truth's own motion, metres.
    jump_m: f64,
    /// The correction when GPS came back (the error dead reckoning had built up), metres.
    reanchor_m: f64,
}

/// How the streamed poses compared with `locd replay` on the recording.
#[derive(Debug, Default)]
struct ReplayMatch {
    replayed: usize,
    streamed: usize,
    /// Streamed poses equal to the last replayed pose of their time.
    equal_last: usize,
    /// Equal to an earlier replayed pose of the same time (a late measurement handled in a later batch).
    equal_earlier: usize,
    unmatched: usize,
    first_unmatched: Option<String>,
}

/// What `locd calibrate beta --from-recording` printed.
#[derive(Debug)]
struct LearnedBeta {
    beta: f64,
    sigma: f64,
    turns: u32,
}

/// `locd calibrate beta --from-recording` on a daemon recording: None when it learned nothing (no turn).
fn learned_beta(config: &Path, recording: &Path) -> Option<LearnedBeta> {
    let out = Command::new(LOCD)
        .args(["calibrate", "beta", "--config"])
        .arg(config)
        .arg("--from-recording")
        .arg(recording)
        .output()
        .expect("locd calibrate runs");
    let text = String::from_utf8(out.stdout).unwrap();
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains("no turning spell"), "locd calibrate beta: {stderr}");
        return None;
    }
    // "# beta = 1.10512 +- 0.02291 (1-sigma) learned from the gyro over 6 turning spells ..."
    let line = text.lines().next().unwrap_or_default();
    let words: Vec<&str> = line.split_whitespace().collect();
    let number = |after: &str| -> f64 {
        let i = words
            .iter()
            .position(|w| *w == after)
            .unwrap_or_else(|| panic!("{after} in {text}"));
        words[i + 1].parse().unwrap()
    };
    let turns = words[words.iter().position(|w| *w == "over").unwrap() + 1]
        .parse()
        .unwrap();
    Some(LearnedBeta {
        beta: number("="),
        sigma: number("+-"),
        turns,
    })
}

/// Everything one run measured.
struct RunReport {
    scenario: &'static str,
    distance_m: f64,
    score: TrackScore,
    /// The same split by the pose's source (outdoors): on GPS, dead reckoning.
    on_gps: TrackScore,
    dead_reckoning: TrackScore,
    /// The paper's three techniques on the measurements the daemon handled: (simple, calibrated, Kalman) final
    /// errors over distance.
    table1: [f64; 4],
    /// See [`Offline::worst_good_fix`].
    worst_good_fix: Option<(f64, f64, f64)>,
    /// World time of the daemon pose's largest error, seconds.
    worst_at: f64,
    outages: Vec<Outage>,
    replay: ReplayMatch,
    /// `locd calibrate beta --from-recording` on the daemon's recording, and the world's true beta relative to the
    /// config's alpha and axle length.
    learned_beta: Option<LearnedBeta>,
    true_beta: f64,
    /// Daemon clock to world clock, seconds.
    offset_s: f64,
    daemon_cpu_s: f64,
    wall_s: f64,
}

#[test]
fn accuracy_of_every_scenario_through_the_daemon_and_replay_equality() {
    // Scratch directories (each holding a rig slot) are made here: this thread's slot covers all six runs, so they
    // start together instead of queueing behind the binary's three-rig cap.
    // LOCD_ACCURACY_ONLY=NAME runs one scenario (while working on it).
    let only = std::env::var("LOCD_ACCURACY_ONLY").ok();
    let bounds: Vec<&Bound> = BOUNDS
        .iter()
        .filter(|b| only.as_deref().is_none_or(|o| o == b.label))
        .collect();
    let scratches: Vec<Scratch> = bounds.iter().map(|b| Scratch::new(b.label)).collect();
    let cpu_before = cpu_seconds("self");
    let started = Instant::now();
    let results: Vec<std::thread::Result<RunReport>> = std::thread::scope(|s| {
        let handles: Vec<_> = bounds
            .iter()
            .zip(&scratches)
            .map(|(&b, scratch)| s.spawn(move || run_scenario(b, scratch)))
            .collect();
        handles.into_iter().map(|h| h.join()).collect()
    });
    let wall = started.elapsed();
    let cpu = cpu_seconds("self") - cpu_before;

    let mut reports = Vec::new();
    let mut panics = Vec::new();
    for (b, r) in bounds.iter().zip(results) {
        match r {
            Ok(report) => reports.push(report),
            Err(p) => panics.push((b.label, p)),
        }
    }
    let daemons_cpu: f64 = reports.iter().map(|r| r.daemon_cpu_s).sum();
    eprintln!(
        "accuracy: {} runs in {:.0} s; this process (the emulated worlds and devices, the clients, plus any test \
         beside it) used {cpu:.1} s of CPU ({:.0} % of one core), the daemons {daemons_cpu:.1} s ({:.0} %)",
        bounds.len(),
        wall.as_secs_f64(),
        100.0 * cpu / wall.as_secs_f64(),
        100.0 * daemons_cpu / wall.as_secs_f64(),
    );
    for r in &reports {
        print_report(r);
    }
    if let Some((scenario, panic)) = panics.into_iter().next() {
        eprintln!("accuracy: the {scenario} run failed");
        std::panic::resume_unwind(panic);
    }

    for (b, r) in bounds.iter().zip(&reports) {
        let m = &r.replay;
        assert!(
            m.unmatched == 0 && m.streamed > 100,
            "{}: {} of {} streamed poses not equal to any replayed pose of their time; first: {}",
            r.scenario,
            m.unmatched,
            m.streamed,
            m.first_unmatched.as_deref().unwrap_or("-")
        );
        let relative = r.score.final_error / r.distance_m;
        // With GPS the final pose stands on the receiver's fixes, so its error is never held below the receiver's
        // own 99.9 % radial error.
        let bound = if b.gps {
            (MARGIN * b.final_over_distance).max(RECEIVER_RADIAL_999_M / r.distance_m)
        } else {
            MARGIN * b.final_over_distance
        };
        assert!(
            relative <= bound,
            "{}: final error {:.3} m over {:.2} m = {:.2} %, bound {:.2} %",
            r.scenario,
            r.score.final_error,
            r.distance_m,
            100.0 * relative,
            100.0 * bound
        );
        if let Some(max) = b.max_error_m.map(|m| MARGIN * m) {
            assert!(
                r.score.max_error <= max,
                "{}: max error {:.2} m",
                r.scenario,
                r.score.max_error
            );
        }
        if let Some(rms) = b.rms_error_m.map(|m| MARGIN * m) {
            assert!(
                r.score.rms_error() <= rms,
                "{}: rms error {:.2} m",
                r.scenario,
                r.score.rms_error()
            );
        }
        // The Kalman filter below calibrated odometry on the daemon's own measurements (indoors; outdoors GPS anchors
        // all three alike): so it is on every one of seeds 1-20 offline (by 1.29 times or more). The paper's
        // simple > calibrated is not a property of one draw: calibrated odometry is the worse on 6 to 11 of the 20
        // seeds of each indoor scenario (the triangle's seed 1 among them), and the filter is above simple odometry
        // on one (out-and-back's seed 19).
        // Indoors the robot turns (once on out-and-back, up to six times on corridors): the beta the estimator
        // learned from the gyro on the daemon's own recording is the world's within 3 of its reported sigmas
        // (offline, seeds 1-20 of each indoor scenario: within 2.33; docs/estimator.md).
        if !b.gps {
            let learned = r
                .learned_beta
                .as_ref()
                .unwrap_or_else(|| panic!("{}: no beta learned", r.scenario));
            assert!(
                learned.turns >= 1 && (learned.beta - r.true_beta).abs() < 3.0 * learned.sigma,
                "{}: learned {learned:?}, the world's {:.5}",
                r.scenario,
                r.true_beta
            );
        }
        if !b.gps {
            assert!(
                r.table1[2] < r.table1[1],
                "{}: the Kalman filter not below calibrated odometry: {:?}",
                r.scenario,
                r.table1
            );
        }
        // The Kalman filter scored offline on the daemon's own measurements is the daemon's pose again. With GPS the
        // recording runs on past the client's last pose, and the pose it ends on has re-anchored on the fixes read
        // in between (the bit-for-bit check above is the equality); those fixes move it by centimetres to decimetres.
        let tolerance_m = if b.gps { 0.3 } else { 0.01 };
        let offline = match b.mode {
            EstimatorMode::Switch => r.table1[2],
            EstimatorMode::Fuse => r.table1[3],
        };
        assert!(
            (offline * r.distance_m - r.score.final_error).abs() < tolerance_m,
            "{}: offline {:?} {:.3} m, daemon {:.3} m",
            r.scenario,
            b.mode,
            offline * r.distance_m,
            r.score.final_error
        );
    }
    // Both outdoor runs (switched and fused GPS).
    for outdoor in reports.iter().filter(|r| r.scenario.starts_with("outdoor")) {
        let name = outdoor.scenario;
        // On GPS the pose is never further off than the worst fix the receiver called good (plus the motion between
        // a fix and the poses dead-reckoned on from it); through the outages dead reckoning stays close.
        let (_, worst_fix, _) = outdoor.worst_good_fix.expect("outdoor: good fixes");
        assert!(
            outdoor.on_gps.max_error <= worst_fix + 0.5,
            "{name}: on GPS {:.2} m off, the worst good fix {worst_fix:.2} m",
            outdoor.on_gps.max_error
        );
        assert!(
            outdoor.dead_reckoning.max_error <= OUTAGE_MAX_ERROR_M,
            "{name}: dead reckoning {:.2} m off",
            outdoor.dead_reckoning.max_error
        );
        assert_eq!(outdoor.outages.len(), 2, "{name}: {:?}", outdoor.outages);
        for o in &outdoor.outages {
            assert!(
                o.jump_m < 0.05,
                "{name}: the pose jumped at a switch to dead reckoning: {o:?}"
            );
            assert!(o.bridged_m > 2.0, "{name}: the outage bridged too little: {o:?}");
            assert!(
                o.max_error_m < OUTAGE_MAX_ERROR_M,
                "{name}: dead reckoning drifted through the outage: {o:?}"
            );
        }
    }
}

fn print_report(r: &RunReport) {
    eprintln!(
        "accuracy: {}: {:.2} m travelled; daemon final error {:.3} m = {:.2} % of distance, max {:.3} m, rms {:.3} m \
         over {} poses; Table 1 on its measurements: simple {:.2} %, calibrated {:.2} %, Kalman {:.2} %, fused {:.2} %; \
         daemon CPU {:.1} s over {:.0} s; daemon clock + {:.3} s = world clock",
        r.scenario,
        r.distance_m,
        r.score.final_error,
        100.0 * r.score.final_error / r.distance_m,
        r.score.max_error,
        r.score.rms_error(),
        r.score.samples,
        100.0 * r.table1[0],
        100.0 * r.table1[1],
        100.0 * r.table1[2],
        100.0 * r.table1[3],
        r.daemon_cpu_s,
        r.wall_s,
        r.offset_s,
    );
    if let Some(learned) = &r.learned_beta {
        eprintln!(
            "accuracy: {}: beta learned from the gyro on the recording {:.5} +- {:.5} over {} turns, the world's {:.5}",
            r.scenario, learned.beta, learned.sigma, learned.turns, r.true_beta
        );
    }
    if r.on_gps.samples > 0 {
        eprintln!(
            "accuracy: {}: largest error at {:.1} s; on GPS {} poses, max error {:.3} m, rms {:.3} m; dead \
             reckoning {} poses, max {:.3} m, rms {:.3} m",
            r.scenario,
            r.worst_at,
            r.on_gps.samples,
            r.on_gps.max_error,
            r.on_gps.rms_error(),
            r.dead_reckoning.samples,
            r.dead_reckoning.max_error,
            r.dead_reckoning.rms_error()
        );
    }
    if let Some((t, error, sigma)) = r.worst_good_fix {
        eprintln!(
            "accuracy: {}: the receiver's worst fix reported good: {error:.3} m off at {t:.1} s (reported sigma \
             {sigma:.2} m)",
            r.scenario
        );
    }
    for o in &r.outages {
        eprintln!(
            "accuracy: {}: dead reckoning from {:.1} s to {:.1} s, {:.2} m bridged, max error {:.3} m, jump at the \
             switch {:.4} m, re-anchored by {:.3} m",
            r.scenario, o.from, o.to, o.bridged_m, o.max_error_m, o.jump_m, o.reanchor_m
        );
    }
    let m = &r.replay;
    eprintln!(
        "accuracy: {}: replay of the recording: {} poses; {} of {} streamed poses equal bit for bit (the last \
         replayed pose of their time: {}, an earlier one of the same time: {}), unmatched {}",
        r.scenario,
        m.replayed,
        m.equal_last + m.equal_earlier,
        m.streamed,
        m.equal_last,
        m.equal_earlier,
        m.unmatched
    );
}

/// The daemon's config: `config/sim.toml` (the calibrated estimator) in `mode` with the devices on the rig's links, the
/// socket and state in `dir`, no TCP listener, no GPS indoors, and for the outdoor run the scenario's datum.
fn daemon_config(dir: &Path, emu: &EmulatedRobot, scenario: &Scenario, mode: EstimatorMode) -> PathBuf {
    let sim = Config::load(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/config/sim.toml"))).unwrap();
    let mut config = EmulatedConfig::new(sim, dir)
        .links(emu.links())
        .with(|c| c.estimator.mode = mode);
    if emu.rig.gps.is_some() {
        config = config.world_datum(scenario.datum);
    }
    let path = dir.join("locd.toml");
    config.write(&path).unwrap();
    path
}

/// CPU time (user + system) of `/proc/<pid>`, seconds (the kernel counts in USER_HZ, 100 per second).
fn cpu_seconds(pid: &str) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the command name (which may hold spaces) start at the state, field 3; utime and stime are 14, 15.
    let after = stat.rsplit_once(')').map(|(_, rest)| rest).unwrap_or("");
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

/// The scored position of a streamed pose: the global pose where there is one (the truth is in the datum's frame),
/// else the local one (indoors the local frame is the truth's: origin at the start, facing +y).
fn scored_xy(pose: &Value) -> Option<(f64, f64)> {
    let p = pose.get("global").unwrap_or(&pose["local"]);
    Some((p["x"].as_f64()?, p["y"].as_f64()?))
}

fn run_scenario(bound: &Bound, scratch: &Scratch) -> RunReport {
    let started = Instant::now();
    let name = bound.label;
    let scenario = Scenario::load(bound.scenario).unwrap();
    let script = scenario.duration().expect("a scripted scenario");
    let truth_path = scratch.path("truth.jsonl");
    let options = RigOptions {
        truth: Some(truth_path.clone()),
        gps: bound.gps,
        ..RigOptions::default()
    };
    let emu = EmulatedRobot::start_scenario(&scratch.dir, &scenario, options);
    let config = daemon_config(&scratch.dir, &emu, &scenario, bound.mode);
    let recordings = scratch.path("rec");
    let mut daemon = Daemon::start_with(
        &config,
        &scratch.socket(),
        &["--record".as_ref(), recordings.as_os_str()],
    );
    let mut c = Client::connect(&scratch.socket());
    assert_eq!(c.next().unwrap()["class"], "VERSION");
    c.ask(r#"?WATCH={"enable":true,"pose":true}"#, "WATCH");

    // Every pose until a second of world time after the scenario's end (the robot then stands still).
    let deadline = Instant::now() + Duration::from_secs_f64(script + 90.0);
    let mut streamed = Vec::new();
    let mut ended_at = None;
    loop {
        let pose = c.next().expect("the pose stream goes on");
        if pose["class"] != "POSE" {
            continue;
        }
        let (world_t, finished) = {
            let world = emu.rig.world.lock();
            (world.time(), world.finished())
        };
        streamed.push(Streamed { pose, world_t });
        if finished && world_t > *ended_at.get_or_insert(world_t) + 1.0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "{name}: the {script:.0} s scenario did not end in time"
        );
    }
    let daemon_cpu_s = cpu_seconds(&daemon.pid().to_string());
    let (status, _) = daemon.stop(Signal::TERM);
    assert_eq!(status.code(), Some(0), "{name}: {}", daemon.stderr());
    emu.stop();

    let mut truth = read_truth(&std::fs::read_to_string(&truth_path).unwrap()).unwrap();
    truth.sort_by(|a, b| a.t.total_cmp(&b.t));
    let recording = only_file(&recordings);

    // The daemon's clock started just after the world's. The offset is the median lead of the world's clock at a
    // pose's receipt over the pose's time (its newest measurement's read): that adds the delivery latency (a few
    // ms), and the median ignores the moments when the world's stepping task ran late (its clock then lags by tens
    // of ms, which made the smallest lead negative). At 0.4 m/s a few ms are a few mm.
    let measured: Vec<&Streamed> = streamed
        .iter()
        .filter(|s| s.pose["t"].as_f64().unwrap_or(0.0) > 0.0)
        .collect();
    let mut leads: Vec<f64> = measured
        .iter()
        .map(|s| s.world_t - s.pose["t"].as_f64().unwrap())
        .collect();
    leads.sort_by(f64::total_cmp);
    let offset_s = leads[leads.len() / 2];
    let mut score = TrackScore::default();
    let (mut on_gps, mut dead_reckoning) = (TrackScore::default(), TrackScore::default());
    let mut worst = (0.0, 0.0);
    for s in &measured {
        let (x, y) = scored_xy(&s.pose).unwrap_or_else(|| panic!("{name}: no position in {}", s.pose));
        let t = s.pose["t"].as_f64().unwrap() + offset_s;
        let error = score.add(&truth, t, x, y);
        if error > worst.1 {
            worst = (t, error);
        }
        let by_source = if s.pose["source"] == "gps" {
            &mut on_gps
        } else {
            &mut dead_reckoning
        };
        by_source.add(&truth, t, x, y);
    }
    let last_t = measured.last().expect("poses").pose["t"].as_f64().unwrap();
    let distance_m = distance_at(&truth, last_t + offset_s);
    let outages = outages(&measured, &truth, offset_s);
    let replay = compare_with_replay(&config, &recording, &streamed);
    let offline = score_recording(&config, &recording, &truth, offset_s);
    let learned_beta = learned_beta(&config, &recording);
    let odometry = Config::load(&config).unwrap().estimator.odometry;
    let true_beta = scenario.robot.effective_axle_m()
        / (0.5 * (odometry.alpha_left + odometry.alpha_right) * odometry.axle_length_m);

    RunReport {
        scenario: name,
        distance_m,
        score,
        on_gps,
        dead_reckoning,
        table1: offline.table1,
        worst_good_fix: offline.worst_good_fix,
        worst_at: worst.0,
        outages,
        replay,
        learned_beta,
        true_beta,
        offset_s,
        daemon_cpu_s,
        wall_s: started.elapsed().as_secs_f64(),
    }
}

fn only_file(dir: &Path) -> PathBuf {
    let files: Vec<PathBuf> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "one recording expected in {}: {files:?}", dir.display());
    files.into_iter().next().unwrap()
}

/// The dead-reckoning stretches of the global pose after it first had GPS.
fn outages(poses: &[&Streamed], truth: &[Truth], offset_s: f64) -> Vec<Outage> {
    let mut out: Vec<Outage> = Vec::new();
    let mut had_gps = false;
    let mut previous: Option<&Streamed> = None;
    for s in poses {
        let on_gps = s.pose["source"] == "gps";
        let t = s.pose["t"].as_f64().unwrap() + offset_s;
        let Some((x, y)) = scored_xy(&s.pose) else { continue };
        let (tx, ty) = truth_at(truth, t);
        let error = (x - tx).hypot(y - ty);
        if let Some(p) = previous.filter(|_| had_gps) {
            let was_on_gps = p.pose["source"] == "gps";
            let (px, py) = scored_xy(&p.pose).unwrap();
            let pt = p.pose["t"].as_f64().unwrap() + offset_s;
            let (ptx, pty) = truth_at(truth, pt);
            let step = (x - px).hypot(y - py);
            let true_step = (tx - ptx).hypot(ty - pty);
            if was_on_gps && !on_gps {
                out.push(Outage {
                    from: t,
                    to: f64::NAN,
                    bridged_m: 0.0,
                    max_error_m: error,
                    jump_m: (step - true_step).max(0.0),
                    reanchor_m: f64::NAN,
                });
            } else if !on_gps {
                if let Some(o) = out.last_mut().filter(|o| o.to.is_nan()) {
                    o.max_error_m = o.max_error_m.max(error);
                    let bridged = s.pose["since_good_fix"]["metres"].as_f64().unwrap_or(0.0);
                    o.bridged_m = o.bridged_m.max(bridged);
                }
            } else if !was_on_gps {
                if let Some(o) = out.last_mut().filter(|o| o.to.is_nan()) {
                    o.to = t;
                    o.reanchor_m = step;
                }
            }
        }
        had_gps |= on_gps;
        previous = Some(s);
    }
    out
}

/// The measurements decoded from the daemon's recording, scored offline.
struct Offline {
    /// The paper's three techniques (`locd eval`'s, `locd demo`'s scoring), with the truth moved onto the daemon's
    /// clock: (simple, calibrated, Kalman) final errors over distance.
    table1: [f64; 4],
    /// With a datum: the receiver's worst fix among those it reported good enough to anchor on (quality good,
    /// sigma within `gps.good_sigma_m`): (world time s, error m, reported sigma m).
    worst_good_fix: Option<(f64, f64, f64)>,
}

fn score_recording(config: &Path, recording: &Path, truth: &[Truth], offset_s: f64) -> Offline {
    let config = Config::load(config).unwrap();
    let chunks = open_recording(recording).unwrap();
    let measurements: Vec<Measurement> = recorded_measurements(&config, chunks)
        .collect::<Result<_, _>>()
        .unwrap();
    let on_daemon_clock = truth
        .iter()
        .map(|s| Truth {
            t: s.t - offset_s,
            ..*s
        })
        .collect();
    let ev = evaluate(&config.estimator, &measurements, on_daemon_clock, 1.0).unwrap();
    let relative = |technique: Technique| {
        let run = ev.runs.iter().find(|r| r.technique == technique).unwrap();
        run.relative_error(ev.distance)
    };
    let worst_good_fix = config.estimator.datum.as_ref().and_then(|d| {
        let frame = LocalFrame::new(Datum {
            origin: Geodetic {
                lat: d.lat,
                lon: d.lon,
                height: d.height,
            },
            y_axis_bearing_deg: d.y_axis_bearing_deg.unwrap_or(0.0),
        });
        let good_sigma = config.estimator.gps.good_sigma_m;
        measurements
            .iter()
            .filter_map(|m| match m {
                Measurement::Gps(f) if f.quality == GpsQuality::Good && f.sigma <= good_sigma => Some(f),
                _ => None,
            })
            .map(|f| {
                let local = frame.to_local(&Geodetic {
                    lat: f.lat,
                    lon: f.lon,
                    height: f.height.unwrap_or(d.height),
                });
                let t = f.t + offset_s;
                let (tx, ty) = truth_at(truth, t);
                (t, (local.x - tx).hypot(local.y - ty), f.sigma)
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
    });
    Offline {
        table1: [
            relative(Technique::SimpleOdometry),
            relative(Technique::CalibratedOdometry),
            relative(Technique::KalmanFilter),
            relative(Technique::Fused),
        ],
        worst_good_fix,
    }
}

/// One value of a pose, compared exactly: a number by its bits.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum Field {
    Number(u64),
    Text(String),
    Absent,
}

impl Field {
    fn of(v: &Value) -> Field {
        match v {
            Value::Number(n) => n.as_f64().map_or(Field::Absent, |f| Field::Number(f.to_bits())),
            Value::String(s) => Field::Text(s.clone()),
            _ => Field::Absent,
        }
    }
}

impl std::fmt::Display for Field {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Field::Number(bits) => write!(f, "{:?}", f64::from_bits(*bits)),
            Field::Text(s) => write!(f, "{s:?}"),
            Field::Absent => write!(f, "absent"),
        }
    }
}

/// The values a streamed POSE and a replayed pose line share, in one order, `t` first. The shapes differ only in
/// the global pose (the POSE flattens its planar fields beside lat and lon, replay nests them under `pose`) and in
/// what the POSE adds (class, wall time, device health); a value that is not finite the POSE leaves out and replay
/// writes as null, both absent here.
fn pose_fields(pose: &Value, global_nested: bool) -> Vec<(String, Field)> {
    let mut fields = vec![("t".to_string(), Field::of(&pose["t"]))];
    let global = &pose["global"];
    let global_planar = if global_nested { &global["pose"] } else { global };
    for (prefix, p) in [("local", &pose["local"]), ("global", global_planar)] {
        for k in ["x", "y", "theta"] {
            fields.push((format!("{prefix}.{k}"), Field::of(&p[k])));
        }
        for i in 0..9 {
            fields.push((format!("{prefix}.cov[{i}]"), Field::of(&p["cov"][i])));
        }
    }
    for (name, v) in [
        ("global.lat", &global["lat"]),
        ("global.lon", &global["lon"]),
        ("global.height", &global["height"]),
        ("since_good_fix.seconds", &pose["since_good_fix"]["seconds"]),
        ("since_good_fix.metres", &pose["since_good_fix"]["metres"]),
        ("speed", &pose["speed"]),
        ("yaw_rate", &pose["yaw_rate"]),
        ("distance", &pose["distance"]),
        ("source", &pose["source"]),
        ("heading_source", &pose["heading_source"]),
    ] {
        fields.push((name.to_string(), Field::of(v)));
    }
    fields
}

/// Runs `locd replay` on the recording and finds each streamed pose among the replayed poses of the same time.
///
/// The daemon publishes once per turn of its fusion loop, after up to 64 device batches, so the stream is a subset
/// of the replay's one-pose-per-measurement output; a pose's `t` is its newest measurement's, which a late
/// measurement (older than one already handled) does not move, so a time can have several replayed poses.
fn compare_with_replay(config: &Path, recording: &Path, streamed: &[Streamed]) -> ReplayMatch {
    let out = Command::new(LOCD)
        .args(["replay", "--config"])
        .arg(config)
        .arg(recording)
        .output()
        .expect("locd replay runs");
    assert!(
        out.status.success(),
        "locd replay: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let replayed: Vec<Vec<(String, Field)>> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| pose_fields(&serde_json::from_str(l).unwrap(), true))
        .collect();
    let mut by_time: HashMap<Field, Vec<usize>> = HashMap::new();
    for (i, p) in replayed.iter().enumerate() {
        by_time.entry(p[0].1.clone()).or_default().push(i);
    }
    let mut m = ReplayMatch {
        replayed: replayed.len(),
        ..ReplayMatch::default()
    };
    let mut from = 0;
    for s in streamed {
        let fields = pose_fields(&s.pose, false);
        if s.pose["t"].as_f64().is_none_or(|t| t <= 0.0) {
            continue; // before the first measurement
        }
        m.streamed += 1;
        let candidates: Vec<usize> = by_time
            .get(&fields[0].1)
            .into_iter()
            .flatten()
            .copied()
            .filter(|&i| i >= from)
            .collect();
        match candidates.iter().rposition(|&i| replayed[i] == fields) {
            Some(k) => {
                if k + 1 == candidates.len() {
                    m.equal_last += 1;
                } else {
                    m.equal_earlier += 1;
                }
                from = candidates[k];
            }
            None => {
                m.unmatched += 1;
                if m.first_unmatched.is_none() {
                    let differing: Vec<String> = match candidates.last() {
                        Some(&i) => fields
                            .iter()
                            .zip(&replayed[i])
                            .filter(|(a, b)| a != b)
                            .map(|(a, b)| format!("{}: streamed {} replayed {}", a.0, a.1, b.1))
                            .collect(),
                        None => vec!["no replayed pose at this time".into()],
                    };
                    m.first_unmatched = Some(format!("{} ({})", s.pose, differing.join("; ")));
                }
            }
        }
    }
    m
}
