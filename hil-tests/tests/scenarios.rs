//! The built-in scenarios: they parse, their trajectories have the shapes the paper describes, the offline generator
//! produces what the formats promise, the calibration data recover the world's true factors, and the robot's
//! errors give dead reckoning the paper's error levels.

use hil_tests::geo_frame::GpsZoneKind;
use hil_tests::offline::{self, CalibrationData, Side};
use hil_tests::scenario::{builtin_names, Scenario};
use locd_types::{GpsFix, GpsQuality, GyroRate, Measurement, Truth, WheelSpeeds};

fn run_truth(s: &Scenario) -> Vec<Truth> {
    offline::generate(s, s.seed).1
}

fn wrap_deg(a: f64) -> f64 {
    (a + 180.0).rem_euclid(360.0) - 180.0
}

#[test]
fn every_builtin_scenario_parses_and_validates() {
    let names = builtin_names();
    assert_eq!(names.len(), 10);
    for name in names {
        let s = Scenario::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.name, name);
        assert!(!s.description.is_empty());
    }
    assert!(Scenario::load("no-such-scenario").is_err());
    let bad = "name = \"x\"\n[robot]\nbeta = -1.0\n";
    let err = Scenario::parse(bad, "bad.toml").unwrap_err().to_string();
    assert!(err.contains("robot.beta"), "{err}");
    let unknown = "name = \"x\"\n[robot]\nbeat = 1.0\n";
    let err = Scenario::parse(unknown, "typo.toml").unwrap_err().to_string();
    assert!(err.contains("beat"), "{err}");
}

#[test]
fn square_is_2_m_and_about_30_s() {
    let s = Scenario::load("square").unwrap();
    let d = s.duration().unwrap();
    assert!((34.0..42.0).contains(&d), "{d} s: 6 s at rest and about 30 s of square");
    let t = run_truth(&s);
    let end = t.last().unwrap();
    assert!(end.x.abs() < 1e-6 && end.y.abs() < 1e-6);
    assert!((end.distance - 8.0).abs() < 1e-6);
    assert!((end.theta.to_degrees() - 360.0).abs() < 1e-6);
    let max_y = t.iter().map(|r| r.y).fold(f64::MIN, f64::max);
    let min_x = t.iter().map(|r| r.x).fold(f64::MAX, f64::min);
    assert!((max_y - 2.0).abs() < 1e-6 && (min_x + 2.0).abs() < 1e-6);
}

#[test]
fn triangle_starts_facing_y_and_ends_facing_x() {
    let t = run_truth(&Scenario::load("triangle").unwrap());
    let first_move = t.iter().find(|r| r.speed > 0.0).unwrap();
    assert!(first_move.theta.abs() < 1e-9, "starts facing +y");
    let end = t.last().unwrap();
    assert!(end.x.abs() < 1e-6 && end.y.abs() < 1e-6, "closes at the origin");
    // Facing +x: forward (-sin theta, cos theta) = (1, 0).
    assert!(
        (-end.theta.sin() - 1.0).abs() < 1e-9 && end.theta.cos().abs() < 1e-6,
        "{}",
        end.theta.to_degrees()
    );
    assert!((end.distance - 10.2426).abs() < 1e-3);
}

#[test]
fn loop_closes_and_out_and_back_returns_along_almost_the_same_line() {
    let t = run_truth(&Scenario::load("loop").unwrap());
    let end = t.last().unwrap();
    assert!(end.x.abs() < 1e-6 && end.y.abs() < 1e-6);
    assert!((wrap_deg(end.theta.to_degrees())).abs() < 1e-6);
    assert!((end.distance - (12.0 + 2.0 * std::f64::consts::PI)).abs() < 1e-6);

    let t = run_truth(&Scenario::load("out-and-back").unwrap());
    let end = t.last().unwrap();
    let far = t.iter().map(|r| r.y).fold(f64::MIN, f64::max);
    assert!((far - 6.0).abs() < 1e-6);
    assert!(end.y.abs() < 0.01, "back to y = 0: {}", end.y);
    let lateral = t.iter().map(|r| r.x.abs()).fold(0.0, f64::max);
    assert!(lateral > 0.05 && lateral < 0.3, "almost the same line: {lateral} m off");
    assert!((end.distance - 12.0).abs() < 1e-6);
}

#[test]
fn corridors_is_a_100_m_multi_turn_loop() {
    let s = Scenario::load("corridors").unwrap();
    let turns = s
        .trajectory
        .as_ref()
        .unwrap()
        .segments
        .iter()
        .filter(|seg| matches!(seg, hil_tests::trajectory::Segment::Turn { .. }))
        .count();
    assert!(turns >= 6);
    let t = run_truth(&s);
    let end = t.last().unwrap();
    assert!(end.x.abs() < 1e-6 && end.y.abs() < 1e-6);
    assert!((95.0..=110.0).contains(&end.distance), "{}", end.distance);
}

#[test]
fn outdoor_passes_table_2_points_and_loses_gps_near_a_b_and_c_d() {
    let s = Scenario::load("outdoor").unwrap();
    let (m, t) = offline::generate(&s, s.seed);
    let end = t.last().unwrap();
    assert!((90.0..=105.0).contains(&end.distance), "about 100 m: {}", end.distance);
    for (name, x, y) in [
        ("a", 0.1660, 6.1716),
        ("b", 0.3099, 8.8673),
        ("c", -1.2457, 8.4276),
        ("d", -1.0029, 5.2599),
    ] {
        let nearest = t.iter().map(|r| (r.x - x).hypot(r.y - y)).fold(f64::MAX, f64::min);
        assert!(nearest < 0.01, "passes {name} within {nearest} m");
    }
    // GPS: lost on the way out (between a and b, robot heading +y) and on the way back (between c and d).
    let truth_at = |time: f64| t[t.partition_point(|r| r.t < time - 1e-9).min(t.len() - 1)];
    let mut out_lost = 0;
    let mut back_lost = 0;
    let mut degraded = 0;
    for rec in &m {
        if let Measurement::Gps(GpsFix { t: time, quality, .. }) = rec {
            let r = truth_at(*time);
            match quality {
                GpsQuality::None if r.y > 6.0 && r.y < 9.0 && r.x > 0.0 => out_lost += 1,
                GpsQuality::None if r.y > 5.0 && r.y < 8.5 && r.x < -0.5 => back_lost += 1,
                GpsQuality::None => panic!("fix lost away from a-b and c-d at {:?}", r),
                GpsQuality::Degraded => degraded += 1,
                GpsQuality::Good => {}
            }
        }
    }
    // 2.7 m and 3.2 m at up to 0.4 m/s (slower where the robot stops to turn at a, b, c, d), 10 fixes a second.
    assert!((55..=120).contains(&out_lost), "{out_lost}");
    assert!((65..=130).contains(&back_lost), "{back_lost}");
    assert!(degraded > 20);
    assert_eq!(s.gps_zone_at(0.2, 7.0), Some(GpsZoneKind::Outage));
    assert_eq!(s.gps_zone_at(0.2, 20.0), None);
}

#[test]
fn measurement_streams_have_their_rates_and_are_deterministic() {
    let s = Scenario::load("square").unwrap();
    let (m, t) = offline::generate(&s, 11);
    let dur = s.duration().unwrap() + 1.0;
    let count = |f: fn(&Measurement) -> bool| m.iter().filter(|r| f(r)).count() as f64;
    let wheels = count(|r| matches!(r, Measurement::Wheels(_)));
    let gyro = count(|r| matches!(r, Measurement::Gyro(_)));
    let gps = count(|r| matches!(r, Measurement::Gps(_)));
    assert!((wheels / dur - 10.0).abs() < 0.2, "{wheels}");
    assert!((gyro / dur - 100.0).abs() < 1.0, "{gyro}");
    assert!((gps / dur - 10.0).abs() < 0.2, "{gps}");
    assert!((t.len() as f64 / dur - 100.0).abs() < 1.0, "truth at 100 Hz");
    assert!(m.windows(2).all(|w| w[0].t() <= w[1].t()), "time order");
    assert_eq!(offline::generate(&s, 11).0, m, "same seed, same file");
    assert_ne!(offline::generate(&s, 12).0, m);
    // The wire format of a line.
    let line = serde_json::to_string(&Measurement::Wheels(WheelSpeeds {
        t: 0.1,
        left: 152.0,
        right: 148.0,
        odometry: None,
    }))
    .unwrap();
    assert_eq!(line, r#"{"kind":"wheels","t":0.1,"left":152.0,"right":148.0}"#);
}

/// Least-squares slope through the origin.
fn slope(pairs: impl Iterator<Item = (f64, f64)>) -> f64 {
    let (mut xy, mut xx) = (0.0, 0.0);
    for (x, y) in pairs {
        xy += x * y;
        xx += x * x;
    }
    xy / xx
}

#[test]
fn calibration_data_recover_the_worlds_alpha_beta_and_bias() {
    let bench = Scenario::load("tachometer-bench").unwrap();
    let Some(CalibrationData::Tachometer(pairs)) = offline::calibration_data(&bench, 3) else {
        panic!("tachometer data");
    };
    assert_eq!(pairs.len(), 10 * 5 * 2);
    for (side, alpha) in [
        (Side::Left, bench.robot.alpha_left),
        (Side::Right, bench.robot.alpha_right),
    ] {
        let fit = slope(
            pairs
                .iter()
                .filter(|p| p.side == side)
                .map(|p| (p.encoder, p.tachometer)),
        );
        assert!(
            (fit / alpha - 1.0).abs() < 0.002,
            "{side:?}: fitted {fit}, true {alpha}"
        );
    }

    let turns = Scenario::load("measured-turns").unwrap();
    let Some(CalibrationData::Turns(rows)) = offline::calibration_data(&turns, 3) else {
        panic!("turn data");
    };
    assert_eq!(rows.len(), 90);
    let beta = slope(rows.iter().map(|r| (r.measured_deg, r.encoder_deg)));
    assert!(
        (beta / turns.robot.beta - 1.0).abs() < 0.01,
        "fitted beta {beta}, true {}",
        turns.robot.beta
    );
    let half = rows.iter().find(|r| (r.measured_deg - 180.0).abs() < 30.0).unwrap();
    assert!(
        (half.encoder_deg - 200.0).abs() < 25.0,
        "a 180 reads about 200: {}",
        half.encoder_deg
    );

    // The text `locd calibrate` reads.
    let text = CalibrationData::Turns(rows.clone()).to_text();
    let first = text.lines().find(|l| !l.starts_with('#')).unwrap();
    let nums: Vec<f64> = first.split_whitespace().map(|f| f.parse().unwrap()).collect();
    assert_eq!(nums, vec![rows[0].encoder_deg, rows[0].measured_deg]);
    let text = CalibrationData::Tachometer(pairs.clone()).to_text();
    assert!(text.lines().filter(|l| l.starts_with("left ")).count() == 50);

    let still = Scenario::load("stationary").unwrap();
    let Some(CalibrationData::Stationary(m)) = offline::calibration_data(&still, 3) else {
        panic!("stationary data");
    };
    let rates: Vec<f64> = m
        .iter()
        .filter_map(|r| match r {
            Measurement::Gyro(GyroRate { rate, .. }) => Some(*rate),
            _ => None,
        })
        .collect();
    assert!(rates.len() >= 6000);
    let mean = rates.iter().sum::<f64>() / rates.len() as f64;
    assert!((mean - 0.4).abs() < 0.01, "bias {mean}");
}

/// Dead reckoning by the paper's equations 1-3 from the wheel lines, with per-side factors on the speeds, the yaw
/// rate from the encoder speeds over `beta * axle` or from the gyro (bias removed); final position error over the
/// true distance.
fn dr_error(
    m: &[Measurement],
    truth: &[Truth],
    alpha: (f64, f64),
    beta: f64,
    axle: f64,
    gyro_bias: Option<f64>,
) -> f64 {
    let (mut x, mut y, mut th) = (0.0f64, 0.0f64, 0.0f64);
    let mut last_t = 0.0;
    let mut v = 0.0;
    let mut w_odo = 0.0;
    let mut gyro_last_t = 0.0;
    for rec in m {
        match rec {
            &Measurement::Wheels(WheelSpeeds { t, left, right, .. }) => {
                let dt = t - last_t;
                // Speeds reported at t are the means over the interval ending at t.
                v = (alpha.0 * left + alpha.1 * right) / 2000.0;
                // Calibrated speeds over the effective axle (alpha_mean * beta * l): the paper's eq. 6 when the
                // alphas are equal, and no false turn on a straight when they differ.
                let alpha_mean = (alpha.0 + alpha.1) / 2.0;
                w_odo = (alpha.1 * right - alpha.0 * left) / 1000.0 / (alpha_mean * beta * axle);
                if gyro_bias.is_none() {
                    th += w_odo * dt;
                }
                x -= v * dt * th.sin();
                y += v * dt * th.cos();
                last_t = t;
            }
            &Measurement::Gyro(GyroRate { t, rate, .. }) => {
                if let Some(b) = gyro_bias {
                    th += (rate - b).to_radians() * (t - gyro_last_t);
                }
                gyro_last_t = t;
            }
            Measurement::Gps(_) => {}
        }
    }
    let _ = (v, w_odo);
    let end = truth.last().unwrap();
    (x - end.x).hypot(y - end.y) / end.distance
}

/// The paper's Table 1 has uncalibrated odometry at 20.5-23.1 % and calibrated at 14.0-17.4 % of the distance; the
/// scenarios' robot errors were chosen (README, "Robot error settings") so that the four runs average near those,
/// and heading from a bias-corrected gyro brings each run under the paper's 2.6 %. Single runs are single draws of
/// the slip (every scenario file has seed 1): calibrated odometry is the worse on 6 to 11 of seeds 1-20 of each
/// run (the triangle's seed 1: 4.3 % uncalibrated, 11.0 % calibrated), so only the four runs' means are held to
/// the paper's levels.
#[test]
fn indoor_scenarios_give_the_papers_error_levels() {
    let (mut raw_sum, mut cal_sum) = (0.0, 0.0);
    for name in ["triangle", "loop", "out-and-back", "corridors"] {
        let s = Scenario::load(name).unwrap();
        let r = &s.robot;
        let (m, t) = offline::generate(&s, s.seed);
        let raw = dr_error(&m, &t, (1.0, 1.0), 1.0, r.axle_m, None);
        let cal = dr_error(&m, &t, (r.alpha_left, r.alpha_right), r.beta, r.axle_m, None);
        let gyro = dr_error(&m, &t, (r.alpha_left, r.alpha_right), r.beta, r.axle_m, Some(0.4));
        println!(
            "{name:14} raw {:5.1} %  calibrated {:5.1} %  gyro {:5.2} %",
            raw * 100.0,
            cal * 100.0,
            gyro * 100.0
        );
        assert!(raw < 0.40 && cal < 0.30, "{name}: uncalibrated {raw}, calibrated {cal}");
        assert!(gyro < 0.026 && gyro < cal, "{name}: with gyro {gyro}");
        raw_sum += raw;
        cal_sum += cal;
    }
    let (raw_mean, cal_mean) = (raw_sum / 4.0, cal_sum / 4.0);
    assert!((0.17..0.27).contains(&raw_mean), "mean uncalibrated {raw_mean}");
    assert!((0.11..0.19).contains(&cal_mean), "mean calibrated {cal_mean}");
}

/// Parameter scan used to choose the scenarios' robot errors (run with `--ignored --nocapture`).
#[test]
#[ignore]
fn scan_robot_errors() {
    let names = ["triangle", "loop", "out-and-back", "corridors"];
    let base: Vec<Scenario> = names.iter().map(|n| Scenario::load(n).unwrap()).collect();
    let alpha_right: f64 = std::env::var("SCAN_ALPHA_RIGHT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1.06);
    for turn in [0.05, 0.1] {
        for tau in [5.0, 10.0, 20.0] {
            for slip in [0.02, 0.03, 0.04] {
                let mut line = format!("turn {turn:.2} tau {tau:4.1} slip {slip:.2} |");
                let (mut raw_all, mut cal_all) = (0.0, 0.0);
                for s0 in &base {
                    let (mut raw_s, mut cal_s) = (0.0, 0.0);
                    for seed in 1..=3 {
                        let mut s = s0.clone();
                        s.robot.turn_slip_sigma = turn;
                        s.robot.slip_tau = tau;
                        s.robot.slip_sigma = slip;
                        s.robot.alpha_left = 1.06;
                        s.robot.alpha_right = alpha_right;
                        let r = s.robot;
                        let (m, t) = offline::generate(&s, seed);
                        raw_s += dr_error(&m, &t, (1.0, 1.0), 1.0, r.axle_m, None) / 3.0;
                        cal_s += dr_error(&m, &t, (r.alpha_left, r.alpha_right), r.beta, r.axle_m, None) / 3.0;
                    }
                    line += &format!(" {:4.1}/{:4.1}", raw_s * 100.0, cal_s * 100.0);
                    raw_all += raw_s / 4.0;
                    cal_all += cal_s / 4.0;
                }
                println!("{line} | mean {:4.1}/{:4.1}", raw_all * 100.0, cal_all * 100.0);
            }
        }
    }
}

#[test]
#[ignore]
fn scan_beta_fit() {
    let base = Scenario::load("measured-turns").unwrap();
    for (turn, slip) in [(0.0, 0.0), (0.05, 0.0), (0.0, 0.03), (0.05, 0.03)] {
        let mut s = base.clone();
        s.robot.turn_slip_sigma = turn;
        s.robot.slip_sigma = slip;
        let fits: Vec<String> = (1..=6)
            .map(|seed| {
                let Some(CalibrationData::Turns(rows)) = offline::calibration_data(&s, seed) else {
                    panic!()
                };
                format!("{:.4}", slope(rows.iter().map(|r| (r.measured_deg, r.encoder_deg))))
            })
            .collect();
        println!("turn {turn} slip {slip}: {}", fits.join(" "));
    }
}

/// Realisations of the indoor runs over seeds, to pick each scenario's seed (run with `--ignored --nocapture`).
#[test]
#[ignore]
fn scan_indoor_seeds() {
    let paper = [(22.7, 14.0), (21.5, 17.4), (23.1, 17.1), (20.5, 15.7)];
    for (name, (p_raw, p_cal)) in ["triangle", "loop", "out-and-back", "corridors"].iter().zip(paper) {
        let s = Scenario::load(name).unwrap();
        let r = s.robot;
        let (mut sum_raw, mut sum_cal) = (0.0, 0.0);
        let mut best = (f64::MAX, 0, 0.0, 0.0);
        for seed in 1..=20 {
            let (m, t) = offline::generate(&s, seed);
            let raw = 100.0 * dr_error(&m, &t, (1.0, 1.0), 1.0, r.axle_m, None);
            let cal = 100.0 * dr_error(&m, &t, (r.alpha_left, r.alpha_right), r.beta, r.axle_m, None);
            sum_raw += raw / 20.0;
            sum_cal += cal / 20.0;
            let d = (raw - p_raw).hypot(cal - p_cal);
            if d < best.0 {
                best = (d, seed, raw, cal);
            }
        }
        println!(
            "{name:14} mean over 20 seeds {sum_raw:5.1} / {sum_cal:5.1} %; closest to the paper: seed {} {:5.1} / {:5.1} %",
            best.1, best.2, best.3
        );
    }
}
