//! Which heading source the estimator uses, and how it says so: no gyro, gyro with the bias pending, trusted gyro, a
//! gyro that stops; and bad input counted, never fatal.

use super::support::{generate, indoor, straight, turn, wait};
use locd::fusion::{Estimator, EstimatorConfig, GyroBiasState};
use locd::measurement::{GyroRate, GyroSource, Measurement, WheelSpeeds};
use locd::pose::HeadingSource;

fn config() -> EstimatorConfig {
    let text = "[odometry]\nalpha_left = 1.12\nalpha_right = 1.12\nbeta = 1.1111\n";
    EstimatorConfig::parse(text, std::path::Path::new("heading.toml")).unwrap()
}

/// The heading sources the estimator goes through on a run whose gyro stops at 12 s (unplugged).
fn heading_sources(cfg: EstimatorConfig) -> (Vec<HeadingSource>, Estimator) {
    let (ms, _) = generate(&indoor(vec![wait(6.0), straight(2.0), turn(90.0), straight(2.0)], 8));
    let mut est = Estimator::new(cfg);
    assert_eq!(est.pose().heading_source, HeadingSource::Odometry);
    let mut seen = Vec::new();
    for m in ms
        .iter()
        .filter(|m| !(matches!(m, Measurement::Gyro(_)) && m.t() > 12.0))
    {
        est.handle(m);
        let h = est.pose().heading_source;
        if seen.last() != Some(&h) {
            seen.push(h);
        }
    }
    (seen, est)
}

#[test]
fn heading_source_follows_the_gyro_and_its_bias() {
    // By default the gyro is used from its first sample, before the rest has measured the bias.
    let (seen, est) = heading_sources(config());
    assert_eq!(seen, vec![HeadingSource::Gyro, HeadingSource::Odometry]);
    assert_eq!(est.status().gyro_bias.state, GyroBiasState::Known);
    assert_eq!(est.status().gaps, 0, "the switch to odometry lost no interval");
    assert!(est.status().filter.is_none());

    // Waiting for the rest: the first gyro sample comes before the first SIP, so the bias is pending from the start.
    let mut waiting = config();
    waiting.gyro.trust_before_rest = false;
    let (seen, est) = heading_sources(waiting);
    assert_eq!(
        seen,
        vec![
            HeadingSource::GyroBiasPending,
            HeadingSource::Gyro,
            HeadingSource::Odometry
        ]
    );
    assert_eq!(est.status().gyro_bias.state, GyroBiasState::Known);
    assert_eq!(est.status().gaps, 0, "the switch to odometry lost no interval");
    assert!(est.status().filter.is_none());
}

#[test]
fn without_a_gyro_calibrated_odometry_alone_turns_by_equation_6() {
    let mut est = Estimator::new(config());
    // 10 s of a left turn in place: encoders -100 / +100 mm/s, the paper's 200-for-180 robot.
    for k in 0..=100 {
        est.handle(&Measurement::Wheels(WheelSpeeds {
            t: k as f64 * 0.1,
            left: -100.0,
            right: 100.0,
            odometry: None,
        }));
    }
    let p = est.pose();
    assert_eq!(p.heading_source, HeadingSource::Odometry);
    // Encoders predict 200 mm/s / 600 mm * 10 s = 3.333 rad; beta makes it 3.0.
    assert!((p.local.theta - 3.0).abs() < 1e-3, "{}", p.local.theta);
    assert!(p.local.x.abs() < 1e-9 && p.local.y.abs() < 1e-9);
}

#[test]
fn bad_input_is_counted_and_never_fatal() {
    let mut est = Estimator::new(config());
    let wheels = |t: f64, v: f64| {
        Measurement::Wheels(WheelSpeeds {
            t,
            left: v,
            right: v,
            odometry: None,
        })
    };
    est.handle(&wheels(0.0, 0.0));
    est.handle(&wheels(0.1, f64::NAN));
    est.handle(&Measurement::Gyro(GyroRate {
        t: f64::INFINITY,
        rate: 0.4,
        saturated: false,
        source: GyroSource::Adc,
    }));
    est.handle(&Measurement::Gyro(GyroRate {
        t: 0.15,
        rate: 90.0,
        saturated: true,
        source: GyroSource::Adc,
    }));
    est.handle(&wheels(0.2, 100.0));
    est.handle(&wheels(0.15, 100.0));
    est.handle(&wheels(5.0, 100.0));
    let s = est.status();
    assert_eq!((s.rejected, s.saturated, s.late, s.gaps), (2, 1, 1, 1));
    // 0.2 s at 112 mm/s (the NaN sample never happened), nothing for the late sample, then the gap capped at 0.5 s.
    assert!(
        (est.pose().local.y - 0.112 * 0.7).abs() < 1e-9,
        "{}",
        est.pose().local.y
    );
}

#[test]
fn a_rest_after_driving_off_at_once_turns_the_stretch_before_it_back_by_the_measured_bias() {
    // The gyro's bias is 0.4 deg/s and unknown; the robot drives off at once, 100 s of travel with two turns,
    // then rests.
    let (ms, truth) = generate(&indoor(
        vec![
            straight(20.0),
            turn(-90.0),
            straight(12.0),
            turn(90.0),
            straight(8.0),
            wait(7.0),
        ],
        4,
    ));
    let run_with = |rest_correction: bool, local: bool, datum: Option<locd_types::Datum>| {
        let mut cfg = config();
        cfg.gyro.rest_correction = rest_correction;
        cfg.gyro.rest_correction_local = local;
        cfg.datum = datum;
        let mut est = Estimator::new(cfg);
        for m in &ms {
            est.handle(m);
        }
        est
    };
    let run = |rest_correction: bool, local: bool| run_with(rest_correction, local, None);
    let tr = truth.last().unwrap();
    let heading_error = |est: &Estimator| (est.local_pose().theta - tr.theta).to_degrees();
    let position_error = |est: &Estimator| {
        let p = est.local_pose();
        (p.x - tr.x).hypot(p.y - tr.y)
    };
    let without = run(false, false);
    let with = run(true, true);
    // By default the local pose (ROS's odom) is left continuous: the correction has nothing else to move here (no
    // datum, no GPS), so the local pose is the uncorrected one, bit for bit.
    let default = run(true, false);
    assert_eq!(default.local_pose(), without.local_pose());
    assert_eq!(default.status().rest_corrections, 1, "{:?}", default.status());
    // With a datum (the robot starting at its origin facing its bearing) the global pose carries the correction.
    let datum = locd_types::Datum {
        y_axis_bearing_deg: Some(0.0),
        ..locd_types::Datum::default()
    };
    let global = run_with(true, false, Some(datum)).pose().global.unwrap().pose;
    let corrected = with.local_pose();
    assert!(
        (global.x - corrected.x).abs() < 1e-9 && (global.y - corrected.y).abs() < 1e-9,
        "{global:?} vs {corrected:?}"
    );
    // ... its heading too: the rotation between the local frame and the datum's turns with the correction.
    assert!(
        (global.theta - corrected.theta).abs() < 1e-9,
        "{global:?} vs {corrected:?}"
    );
    assert_eq!(without.status().rest_corrections, 0);
    assert_eq!(with.status().rest_corrections, 1, "{:?}", with.status());
    // Uncorrected, most of the bias stays in the heading (the straights alone learn it to a fraction of a
    // deg/s): degrees off after 100 s. Corrected, the rest's bias leaves a fraction of a degree.
    assert!(heading_error(&without).abs() > 5.0, "{}", heading_error(&without));
    assert!(heading_error(&with).abs() < 1.0, "{}", heading_error(&with));
    assert!(
        position_error(&with) < 0.3 * position_error(&without),
        "{} vs {}",
        position_error(&with),
        position_error(&without)
    );
    // The two runs differ by the correction only, made while the robot stood.
    let (a, b) = (with.local_pose(), without.local_pose());
    let moved = (a.x - b.x).hypot(a.y - b.y);
    assert!((with.status().rest_correction_m - moved).abs() < 1e-9, "{moved}");
}
