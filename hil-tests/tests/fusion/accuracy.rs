//! The paper's experiments in the emulated world: Table 1 on the four indoor runs, the outdoor run through two GPS
//! outages, and the gyro bias after the start-up window.

use super::support::{
    assert_no_jump_into_dead_reckoning, generate, indoor, indoor_runs, straight, turn, usc_datum, wait, GpsSim,
    Scenario,
};
use hil_tests::sensors::gyro::GyroSensorParams;
use locd::fusion::{Estimator, EstimatorConfig, GyroBiasState};
use locd::offline::eval::{evaluate, Technique};

/// The configuration a calibration of the emulated robot gives (see calibrate.rs for the procedure).
fn calibrated() -> EstimatorConfig {
    EstimatorConfig::parse(
        "[odometry]\nalpha_left = 1.12\nalpha_right = 1.12\nbeta = 1.1111\naxle_length_m = 0.6\n",
        std::path::Path::new("calibrated.toml"),
    )
    .unwrap()
}

#[test]
fn table_1_ordering_with_the_kalman_filter_at_or_below_the_papers_2_6_percent() {
    let mut table = String::new();
    for (name, segments) in indoor_runs() {
        let (ms, truth) = generate(&indoor(segments, 1));
        let ev = evaluate(&calibrated(), &ms, truth, 1.0).unwrap();
        let e: Vec<f64> = ev.runs.iter().map(|r| 100.0 * r.relative_error(ev.distance)).collect();
        table += &format!(
            "{name:<22} {:>6.1} m  simple {:>5.1}%  calibrated {:>5.1}%  kalman {:>4.2}%\n",
            ev.distance, e[0], e[1], e[2]
        );
        assert_eq!(ev.runs[2].technique, Technique::KalmanFilter);
        assert!(e[2] <= 2.6, "{name}: Kalman filter {:.2}%\n{table}", e[2]);
        assert!(e[0] > e[1] && e[1] > e[2], "{name}: ordering {e:?}\n{table}");
    }
    eprintln!("{table}");
}

#[test]
fn gyro_bias_is_found_within_a_hundredth_of_a_degree_per_second_in_the_emulated_world() {
    let gyro = GyroSensorParams {
        seed: 21,
        ..Default::default()
    };
    let s = Scenario {
        gyro,
        ..indoor(vec![wait(6.0), straight(2.0)], 21)
    };
    let (ms, _) = generate(&s);
    let mut est = Estimator::new(calibrated());
    let mut known_at = None;
    for m in &ms {
        est.handle(m);
        if known_at.is_none() && est.status().gyro_bias.state == GyroBiasState::Known {
            known_at = Some(m.t());
        }
    }
    let b = est.status().gyro_bias;
    assert!(known_at.unwrap() <= 6.0, "bias known at {known_at:?}");
    assert!((b.bias_deg_s.unwrap() - 0.4).abs() < 0.01, "{b:?}");
    assert_eq!(b.restarts, 0);
}

/// Building A to B and back, about 100 m, GPS lost near a and b on the way out and near c and d on the way back.
pub fn outdoor() -> Scenario {
    let segments = vec![
        wait(6.0),
        straight(8.0),
        turn(-20.0),
        straight(22.0),
        turn(20.0),
        straight(20.0),
        turn(180.0),
        straight(20.0),
        turn(-20.0),
        straight(22.0),
        turn(20.0),
        straight(8.0),
    ];
    Scenario {
        gps: Some(GpsSim {
            datum: usc_datum(),
            sigma: 0.8,
            period: 0.1,
            outages: vec![(40.0, 75.0), (150.0, 185.0)],
        }),
        ..indoor(segments, 4)
    }
}

#[test]
fn outdoor_run_stays_within_2_percent_through_both_outages_without_jumping() {
    let (ms, truth) = generate(&outdoor());
    let mut cfg = calibrated();
    let d = usc_datum();
    cfg.datum = Some(locd_types::Datum {
        lat: d.origin.lat,
        lon: d.origin.lon,
        height: d.origin.height,
        y_axis_bearing_deg: Some(0.0),
    });
    let ev = evaluate(&cfg, &ms, truth.clone(), 0.5).unwrap();
    let kf = &ev.runs[2];
    let pct = 100.0 * kf.relative_error(ev.distance);
    eprintln!(
        "outdoor: {:.1} m, Kalman filter final error {:.2} m = {pct:.2}%",
        ev.distance, kf.final_error
    );
    assert!(pct <= 2.0, "{pct}%");
    // Two switches to dead reckoning and two back.
    let lost: Vec<f64> = kf.switches.iter().filter(|s| !s.3).map(|s| s.0).collect();
    assert_eq!(lost.len(), 2, "{:?}", kf.switches);
    // At the end of each outage (just before GPS returns) the dead-reckoned error is within 2 % of the distance.
    for &(_, end) in &[(40.0, 75.0), (150.0, 185.0)] {
        let e = kf.errors.iter().rev().find(|(t, _)| *t < end).unwrap().1;
        eprintln!("outdoor: Kalman filter error {e:.2} m at the end of the outage ending at {end} s");
        assert!(
            e <= 0.02 * ev.distance,
            "error {e} m at the end of the outage ending {end}"
        );
    }
    assert_no_jump_into_dead_reckoning(cfg, &ms);
}

#[test]
#[ignore = "exploration of robot error settings: LOCD_SWEEP=slip,turn_slip,alpha_left,alpha_right,seeds,tau"]
fn sweep_robot_errors() {
    let v: Vec<f64> = std::env::var("LOCD_SWEEP")
        .unwrap()
        .split(',')
        .map(|s| s.parse().unwrap())
        .collect();
    for seed in 0..v[4] as u64 {
        let mut line = String::new();
        for (_, segments) in indoor_runs() {
            let mut s = indoor(segments, seed);
            s.robot.slip_sigma = v[0];
            s.robot.turn_slip_sigma = v[1];
            s.robot.alpha_left = v[2];
            s.robot.alpha_right = v[3];
            s.robot.slip_tau = v[5];
            let (ms, truth) = generate(&s);
            let mut cfg = calibrated();
            cfg.odometry.alpha_left = 0.5 * (v[2] + v[3]);
            cfg.odometry.alpha_right = 0.5 * (v[2] + v[3]);
            let ev = evaluate(&cfg, &ms, truth, 1.0).unwrap();
            let e: Vec<f64> = ev.runs.iter().map(|r| 100.0 * r.relative_error(ev.distance)).collect();
            line += &format!(" | {:>5.1} {:>5.1} {:>4.2}", e[0], e[1], e[2]);
        }
        eprintln!("seed {seed}{line}");
    }
}

#[test]
#[ignore = "writes the scenarios' measurement and truth files to $LOCD_EXPORT for `locd eval`"]
fn export_scenarios() {
    let dir = std::path::PathBuf::from(std::env::var("LOCD_EXPORT").unwrap());
    std::fs::create_dir_all(&dir).unwrap();
    let mut runs: Vec<(String, Scenario)> = indoor_runs()
        .into_iter()
        .map(|(name, segs)| (name.split(' ').next().unwrap().to_owned(), indoor(segs, 1)))
        .collect();
    runs.push(("outdoor".into(), outdoor()));
    for (name, s) in runs {
        let (ms, truth) = generate(&s);
        let lines = |v: Vec<String>| v.join("\n") + "\n";
        std::fs::write(
            dir.join(format!("{name}.jsonl")),
            lines(ms.iter().map(|m| serde_json::to_string(m).unwrap()).collect()),
        )
        .unwrap();
        std::fs::write(
            dir.join(format!("{name}.truth.jsonl")),
            lines(truth.iter().map(|t| serde_json::to_string(t).unwrap()).collect()),
        )
        .unwrap();
    }
}
