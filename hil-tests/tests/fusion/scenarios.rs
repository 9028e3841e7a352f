//! The paper's experiments on hil-tests' scenario files (the emulator's own offline generator), with the whole
//! calibration procedure run first on the emulator's calibration scenarios: the configuration the estimator gets
//! comes from `locd calibrate`'s fits, not from the world's settings.

use super::support::assert_no_jump_into_dead_reckoning;
use hil_tests::offline::{calibration_data, generate};
use hil_tests::scenario::Scenario;
use locd::calibration::{fit_alpha, fit_beta, fit_gyro_bias, parse_gyro_samples, parse_speed_pairs, parse_turn_pairs};
use locd::fusion::EstimatorConfig;
use locd::measurement::Measurement;
use locd::offline::eval::evaluate;

fn calibration_text(name: &str) -> String {
    let s = Scenario::load(name).unwrap();
    calibration_data(&s, s.seed).unwrap().to_text()
}

/// Tachometer bench, measured turns and a stationary spell, fitted as `locd calibrate` does.
fn calibrated_config() -> EstimatorConfig {
    let alpha = fit_alpha(&parse_speed_pairs(&calibration_text("tachometer-bench")).unwrap()).unwrap();
    let (beta, _) = fit_beta(&parse_turn_pairs(&calibration_text("measured-turns")).unwrap(), 1.0).unwrap();
    let bias = fit_gyro_bias(&parse_gyro_samples(&calibration_text("stationary")).unwrap()).unwrap();
    let mut cfg = EstimatorConfig::default();
    cfg.odometry.alpha_left = alpha.left.unwrap().factor;
    cfg.odometry.alpha_right = alpha.right.unwrap().factor;
    cfg.odometry.beta = beta;
    cfg.odometry.axle_length_m = 0.6;
    // The scenarios start moving at once, so the bias is given, as the paper measured it beforehand.
    cfg.gyro.initial_bias_deg_s = Some(bias.mean);
    let robot = Scenario::load("triangle").unwrap().robot;
    assert!((cfg.odometry.alpha_left / robot.alpha_left - 1.0).abs() < 0.01);
    assert!((beta / robot.beta - 1.0).abs() < 0.01, "beta {beta} vs {}", robot.beta);
    assert!((bias.mean - 0.4).abs() < 0.01);
    cfg
}

fn run(name: &str) -> (Scenario, Vec<Measurement>, Vec<locd_types::Truth>) {
    let s = Scenario::load(name).unwrap();
    let (ms, truth) = generate(&s, s.seed);
    (s, ms, truth)
}

#[test]
fn indoor_scenario_files_reproduce_table_1() {
    let cfg = calibrated_config();
    let mut table = String::new();
    for name in ["triangle", "loop", "out-and-back", "corridors"] {
        let (_, mut ms, truth) = run(name);
        // Indoors: no GPS (the generator emits fixes everywhere).
        ms.retain(|m| !matches!(m, Measurement::Gps(_)));
        let ev = evaluate(&cfg, &ms, truth, 1.0).unwrap();
        let e: Vec<f64> = ev.runs.iter().map(|r| 100.0 * r.relative_error(ev.distance)).collect();
        table += &format!(
            "{name:<14} {:>6.1} m  simple {:>5.1}%  calibrated {:>5.1}%  kalman {:>4.2}%\n",
            ev.distance, e[0], e[1], e[2]
        );
        // The filter at or below the paper's 2.6 % and below calibrated odometry, as on every one of seeds 1-20; the
        // paper's simple > calibrated holds on the median over the seeds, not on every draw (the triangle's seed 1
        // has simple odometry the better, docs/experiments.md).
        assert!(e[2] <= 2.6 && e[2] < e[1], "{name}: {e:?}\n{table}");
    }
    eprintln!("{table}");
}

#[test]
fn outdoor_scenario_file_stays_within_2_percent_and_never_jumps_at_a_switch() {
    let mut cfg = calibrated_config();
    let (s, ms, truth) = run("outdoor");
    cfg.datum = Some(s.datum.with_known_bearing());
    let ev = evaluate(&cfg, &ms, truth, 0.5).unwrap();
    let kf = &ev.runs[2];
    let lost: Vec<f64> = kf.switches.iter().filter(|w| !w.3).map(|w| w.0).collect();
    assert_eq!(lost.len(), 2, "{:?}", kf.switches);
    // The error just before each regain (the end of dead reckoning through the outage) and at the end.
    let regains: Vec<f64> = kf.switches.iter().filter(|w| w.3).map(|w| w.0).skip(1).collect();
    let mut report = format!("outdoor {:.1} m: final {:.2} m", ev.distance, kf.final_error);
    for &t in &regains {
        let e = kf.errors.iter().rev().find(|(te, _)| *te < t).unwrap().1;
        report += &format!(", {e:.2} m before the regain at {t:.1} s");
        assert!(e <= 0.02 * ev.distance, "{report}");
    }
    eprintln!("{report}");
    assert!(kf.relative_error(ev.distance) <= 0.02, "{report}");
    assert_no_jump_into_dead_reckoning(cfg, &ms);
}

#[test]
fn starting_on_the_move_the_gyro_with_an_unknown_bias_beats_waiting_for_the_rest_with_the_wheels() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/hil-tests/scenarios/start-moving.toml");
    let s = Scenario::load(path).unwrap();
    let (mut ms, truth) = generate(&s, 1);
    ms.retain(|m| !matches!(m, Measurement::Gps(_)));
    let mut cfg = calibrated_config();
    cfg.gyro.initial_bias_deg_s = None;
    let at_once = evaluate(&cfg, &ms, truth.clone(), 10.0).unwrap();
    cfg.gyro.trust_before_rest = false;
    let waiting = evaluate(&cfg, &ms, truth, 10.0).unwrap();
    let kalman = |ev: &locd::offline::eval::Evaluation| 100.0 * ev.runs[2].relative_error(ev.distance);
    let oracle = 100.0 * at_once.oracle.relative_error(at_once.distance);
    let report = format!(
        "start-moving seed 1: Kalman at once {:.2} %, waiting {:.2} %, oracle {oracle:.2} %",
        kalman(&at_once),
        kalman(&waiting),
    );
    eprintln!("{report}");
    assert!(kalman(&at_once) < 0.7 * kalman(&waiting), "{report}");
    assert!(oracle < kalman(&at_once), "{report}");
}
