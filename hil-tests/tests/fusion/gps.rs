//! GPS switching in time: no jump when GPS is lost, hysteresis at the edge of an outage, a covariance that grows
//! through it, gated multipath jumps, and heading alignment from the GPS track.

use super::support::{generate, indoor, straight, turn, usc_datum, wait, GpsSim};
use locd::fusion::{Estimator, EstimatorConfig, GpsState};
use locd::geodesy::LocalFrame;
use locd::measurement::{GpsFix, GpsQuality, Measurement};
use locd::pose::{Pose, PoseSource};
use locd_types::Truth;
use nalgebra::Rotation2;

fn config(bearing: Option<f64>) -> EstimatorConfig {
    let mut cfg = EstimatorConfig::default();
    cfg.odometry.alpha_left = 1.12;
    cfg.odometry.alpha_right = 1.12;
    cfg.odometry.beta = 200.0 / 180.0;
    let d = usc_datum();
    cfg.datum = Some(locd_types::Datum {
        lat: d.origin.lat,
        lon: d.origin.lon,
        height: d.origin.height,
        y_axis_bearing_deg: bearing,
    });
    cfg
}

/// Measurements of a 40 m straight run north with fixes at 10 Hz made by `fix` from the true position
/// (noise-free unless `fix` adds some). The world's frame is the datum's with +y north.
fn run_with_fixes(
    fix: impl Fn(f64, f64, f64) -> Option<(f64, f64, f64, GpsQuality)>,
) -> (Vec<Measurement>, Vec<Truth>) {
    // The same world run for every test here: generated once.
    static BASE: std::sync::OnceLock<(Vec<Measurement>, Vec<Truth>)> = std::sync::OnceLock::new();
    let (mut ms, truth) = BASE
        .get_or_init(|| generate(&indoor(vec![wait(6.0), straight(40.0)], 3)))
        .clone();
    let frame = LocalFrame::new(usc_datum());
    let mut fixes = Vec::new();
    for tr in truth.iter().skip(5).step_by(10) {
        if let Some((x, y, sigma, quality)) = fix(tr.t, tr.x, tr.y) {
            let g = frame.to_geodetic_at_datum_height(x, y);
            fixes.push(Measurement::Gps(GpsFix {
                t: tr.t,
                lat: g.lat,
                lon: g.lon,
                sigma,
                quality,
                height: Some(g.height),
                satellites: Some(8),
                speed: None,
                track: None,
                gps_time: None,
                receiver: None,
            }));
        }
    }
    ms.extend(fixes);
    ms.sort_by(|a, b| a.t().total_cmp(&b.t()));
    (ms, truth)
}

fn poses(cfg: EstimatorConfig, ms: &[Measurement]) -> (Vec<Pose>, Estimator) {
    let mut est = Estimator::new(cfg);
    let mut out = Vec::new();
    for m in ms {
        est.handle(m);
        out.push(est.pose());
    }
    (out, est)
}

fn global_xy(p: &Pose) -> (f64, f64) {
    let g = p.global.unwrap();
    (g.pose.x, g.pose.y)
}

#[test]
fn losing_gps_does_not_move_the_pose_and_the_covariance_grows_through_the_outage() {
    // A fix offset by 0.5 m east, as a receiver's error would be, lost from 30 s to 50 s.
    let (ms, _) = run_with_fixes(|t, x, y| {
        Some(if (30.0..50.0).contains(&t) {
            (x, y, 30.0, GpsQuality::None)
        } else {
            (x + 0.5, y, 0.8, GpsQuality::Good)
        })
    });
    let (ps, est) = poses(config(Some(0.0)), &ms);
    let lost_at = ps
        .iter()
        .position(|p| p.t >= 30.0 && p.source == PoseSource::DeadReckoning)
        .unwrap();
    // Within one GPS period of the first bad fix.
    assert!(ps[lost_at].t < 30.06 + 0.1, "switched at {}", ps[lost_at].t);
    assert_eq!(ps[lost_at - 1].source, PoseSource::Gps);
    let (a, b) = (global_xy(&ps[lost_at - 1]), global_xy(&ps[lost_at]));
    assert!((a.0 - b.0).hypot(a.1 - b.1) < 0.01, "jumped by {:?} -> {:?}", a, b);
    // Through the outage: continuous, covariance never shrinking, fix age growing with time and distance.
    let outage: Vec<&Pose> = ps.iter().filter(|p| p.t >= ps[lost_at].t && p.t < 50.0).collect();
    for w in outage.windows(2) {
        let (a, b) = (global_xy(w[0]), global_xy(w[1]));
        assert!((a.0 - b.0).hypot(a.1 - b.1) < 0.02);
        let (ca, cb) = (w[0].global.unwrap().pose.cov, w[1].global.unwrap().pose.cov);
        assert!(cb[0] + cb[4] >= ca[0] + ca[4]);
        assert_eq!(w[1].source, PoseSource::DeadReckoning);
    }
    let first = outage.first().unwrap();
    let last = outage.last().unwrap();
    let (c0, c1) = (first.global.unwrap().pose.cov, last.global.unwrap().pose.cov);
    assert!(
        c1[0] + c1[4] > c0[0] + c0[4] + 0.01,
        "covariance {} -> {}",
        c0[0] + c0[4],
        c1[0] + c1[4]
    );
    let age = last.since_good_fix.unwrap();
    assert!((age.seconds - (last.t - 30.0)).abs() < 0.15, "{age:?}");
    assert!((age.metres - 0.4 * age.seconds).abs() < 0.5, "{age:?}");
    // Back on GPS after the hysteresis: three good fixes over at least 1 s.
    let back = ps.iter().find(|p| p.t >= 50.0 && p.source == PoseSource::Gps).unwrap();
    assert!(back.t >= 51.0 && back.t < 51.3, "back at {}", back.t);
    assert_eq!(est.status().gps.switches, 2);
    // The local pose never jumps, at either switch.
    for w in ps.windows(2) {
        assert!((w[0].local.x - w[1].local.x).hypot(w[0].local.y - w[1].local.y) < 0.02);
    }
}

#[test]
fn hysteresis_keeps_dead_reckoning_while_fixes_flap_at_the_edge() {
    // Good, then 10 s of alternating good and degraded fixes, then a fix in the band between the thresholds.
    let (ms, _) = run_with_fixes(|t, x, y| {
        let k = (t * 10.0).round() as i64;
        Some(if (30.0..40.0).contains(&t) && k % 2 == 0 {
            (x, y, 6.0, GpsQuality::Degraded)
        } else if (45.0..48.0).contains(&t) {
            (x, y, 2.5, GpsQuality::Good)
        } else {
            (x, y, 0.8, GpsQuality::Good)
        })
    });
    let (ps, est) = poses(config(Some(0.0)), &ms);
    assert!(ps
        .iter()
        .filter(|p| (30.2..40.0).contains(&p.t))
        .all(|p| p.source == PoseSource::DeadReckoning));
    // One switch to dead reckoning, one back; the 2.5 m fixes (between 2 m and 3 m) keep GPS.
    assert_eq!(est.status().gps.switches, 2);
    assert!(ps
        .iter()
        .filter(|p| (45.0..48.0).contains(&p.t))
        .all(|p| p.source == PoseSource::Gps));
}

#[test]
fn a_multipath_jump_of_good_quality_does_not_drag_the_pose() {
    let (ms, truth) = run_with_fixes(|t, x, y| {
        let jump = if (30.0..30.5).contains(&t) { 15.0 } else { 0.0 };
        Some((x + jump, y, 0.8, GpsQuality::Good))
    });
    let (ps, est) = poses(config(Some(0.0)), &ms);
    for p in ps.iter().filter(|p| p.t > 20.0) {
        let tr = truth[((p.t / 0.01).round() as usize).min(truth.len() - 1)];
        let (x, y) = global_xy(p);
        assert!(
            (x - tr.x).hypot(y - tr.y) < 0.5,
            "at {}: ({x}, {y}) vs ({}, {})",
            p.t,
            tr.x,
            tr.y
        );
    }
    assert_eq!(est.status().gps.fixes_gated, 5);
}

#[test]
fn multipath_stepping_for_longer_than_the_re_anchor_streak_does_not_drag_the_pose() {
    // 5 s of good-looking fixes 12 to 24 m off, a new offset every second: 50 gated fixes in a row, more than the
    // 20 after which a consistent disagreement re-anchors, but never 20 that agree with each other.
    let offsets = [(12.0, 0.0), (0.0, -18.0), (-24.0, 3.0), (9.0, 15.0), (-14.0, -10.0)];
    let (ms, truth) = run_with_fixes(|t, x, y| {
        let (dx, dy) = if (25.0..30.0).contains(&t) {
            offsets[(t - 25.0) as usize]
        } else {
            (0.0, 0.0)
        };
        Some((x + dx, y + dy, 0.8, GpsQuality::Good))
    });
    let (ps, est) = poses(config(Some(0.0)), &ms);
    let worst = ps
        .iter()
        .filter(|p| p.t > 20.0)
        .map(|p| {
            let tr = truth[((p.t / 0.01).round() as usize).min(truth.len() - 1)];
            let (x, y) = global_xy(p);
            (x - tr.x).hypot(y - tr.y)
        })
        .fold(0.0, f64::max);
    assert!(worst < 0.5, "dragged {worst:.2} m");
    assert_eq!(est.status().gps.fixes_gated, 50);
    assert_eq!(est.status().gps.state, GpsState::Good);
}

#[test]
fn without_a_bearing_the_heading_is_aligned_from_the_gps_track() {
    // The world's +y is 30 deg east of north; the estimator knows only the origin.
    let (ms, truth) = generate(&indoor(vec![wait(6.0), straight(30.0)], 5));
    let datum = locd::geodesy::Datum {
        y_axis_bearing_deg: 30.0,
        ..usc_datum()
    };
    let world = LocalFrame::new(datum);
    let mut ms = ms;
    for tr in truth.iter().skip(5).step_by(10) {
        let g = world.to_geodetic_at_datum_height(tr.x, tr.y);
        ms.push(Measurement::Gps(GpsFix::position(
            tr.t,
            g.lat,
            g.lon,
            0.3,
            GpsQuality::Good,
        )));
    }
    ms.sort_by(|a, b| a.t().total_cmp(&b.t()));
    let (ps, est) = poses(config(None), &ms);
    let s = est.status().gps;
    assert!(s.heading_aligned);
    assert_eq!(s.state, GpsState::Good);
    // North-up datum frame: the robot heads 30 deg east of north, theta = -30 deg.
    let theta = ps.last().unwrap().global.unwrap().pose.theta;
    assert!(
        (theta.to_degrees() + 30.0).abs() < 1.0,
        "theta {} deg",
        theta.to_degrees()
    );
}

#[test]
fn a_track_that_drifted_far_is_re_anchored_after_the_gate_rejected_it_long_enough() {
    // Odometry told a wrong alpha (0.7 for 1.12) drifts 37 % along the track; the fixes come back after the
    // outage some 7 m away from the dead-reckoned position, far beyond the gate.
    let (ms, truth) = run_with_fixes(|t, x, y| {
        Some(if (20.0..70.0).contains(&t) {
            (x, y, 30.0, GpsQuality::None)
        } else {
            (x, y, 0.3, GpsQuality::Good)
        })
    });
    let mut cfg = config(Some(0.0));
    cfg.gyro.enabled = false;
    cfg.odometry.alpha_left = 0.7;
    cfg.odometry.alpha_right = 0.7;
    let (ps, est) = poses(cfg, &ms);
    let s = est.status().gps;
    assert_eq!(s.fixes_gated, 20, "{s:?}");
    assert_eq!(s.state, GpsState::Good);
    let last = ps.last().unwrap();
    let tr = truth.last().unwrap();
    let (x, y) = global_xy(last);
    assert!((x - tr.x).hypot(y - tr.y) < 1.0, "({x}, {y}) vs ({}, {})", tr.x, tr.y);
}

#[test]
fn a_configured_bearing_that_is_off_is_corrected_from_the_gps_track_before_an_outage() {
    // The world's +y is 4 deg east of where the configured bearing says; fixes (sigma 0.3 m) while the robot
    // drives 38 m north, none for its last 22 m.
    let (ms, truth) = generate(&indoor(vec![wait(6.0), straight(60.0)], 7));
    let world = LocalFrame::new(locd::geodesy::Datum {
        y_axis_bearing_deg: 4.0,
        ..usc_datum()
    });
    let outage = 6.0 + 38.0 / 0.4;
    let mut ms = ms;
    for tr in truth.iter().skip(5).step_by(10) {
        let g = world.to_geodetic_at_datum_height(tr.x, tr.y);
        let quality = if tr.t < outage {
            GpsQuality::Good
        } else {
            GpsQuality::None
        };
        ms.push(Measurement::Gps(GpsFix::position(tr.t, g.lat, g.lon, 0.3, quality)));
    }
    ms.sort_by(|a, b| a.t().total_cmp(&b.t()));
    let (ps, est) = poses(config(Some(0.0)), &ms);
    let s = est.status().gps;
    assert!(s.heading_updates >= 3, "{s:?}");
    assert_eq!(s.heading_rejected, 0, "{s:?}");
    // The world's frame turned by -4 deg is the datum's: the true global heading is -4 deg.
    let before = ps.iter().rev().find(|p| p.t < outage).unwrap();
    let g = before.global.unwrap().pose;
    assert!(
        (g.theta.to_degrees() + 4.0).abs() < 1.0,
        "theta {} deg",
        g.theta.to_degrees()
    );
    // Its variance fell below the configured bearing's 2 deg.
    let sigma_deg = g.cov[8].sqrt().to_degrees();
    assert!(sigma_deg < 1.5, "heading sigma {sigma_deg} deg");
    // Through the outage the corrected heading carries the position: 22 m at 4 deg off would end 1.5 m across.
    let last = ps.last().unwrap();
    let tr = truth.last().unwrap();
    let bearing = Rotation2::new(-4f64.to_radians());
    let expected = bearing * nalgebra::Vector2::new(tr.x, tr.y);
    let (x, y) = global_xy(last);
    let error = (x - expected.x).hypot(y - expected.y);
    assert!(
        error < 0.75,
        "({x}, {y}) vs ({}, {}): {error} m",
        expected.x,
        expected.y
    );
}

#[test]
fn good_gps_brings_the_global_heading_uncertainty_down_so_a_late_outage_stays_within_bounds() {
    // Eight minutes of driving up and down a 40 m lane under good GPS (the paper's receiver, 0.8 m), then 30 m
    // without it: Figure 5's return shadow, late in the run. A heading variance that only grew would by then be
    // about 10 degrees (the bias's uncertainty held over 500 s) and take the position's past the navigator's 3 m.
    let mut segments = vec![wait(6.0)];
    for _ in 0..5 {
        segments.extend([straight(40.0), turn(180.0)]);
    }
    segments.push(straight(30.0));
    let mut scenario = indoor(segments, 11);
    let end_of_gps = 6.0 + 5.0 * (100.0 + 6.0) + 1.0;
    scenario.gps = Some(GpsSim {
        datum: usc_datum(),
        sigma: 0.8,
        period: 0.4,
        outages: vec![(end_of_gps, 10_000.0)],
    });
    let (ms, truth) = generate(&scenario);
    let (ps, est) = poses(config(Some(0.0)), &ms);
    let s = est.status().gps;
    assert!(s.heading_updates >= 15, "{s:?}");
    let at_loss = ps.iter().rev().find(|p| p.t < end_of_gps).unwrap().global.unwrap().pose;
    let heading_sigma = at_loss.cov[8].sqrt().to_degrees();
    assert!(
        heading_sigma < 3.5,
        "heading sigma {heading_sigma} deg when GPS was lost"
    );
    let last = ps.last().unwrap();
    let g = last.global.unwrap().pose;
    let sigma = (0.5 * (g.cov[0] + g.cov[4]) + (0.25 * (g.cov[0] - g.cov[4]).powi(2) + g.cov[1].powi(2)).sqrt()).sqrt();
    assert!(sigma < 2.0, "position sigma {sigma} m after 30 m of dead reckoning");
    // And the reported uncertainty is not a fiction: the error is within three of it.
    let tr = truth.last().unwrap();
    let error = (g.x - tr.x).hypot(g.y - tr.y);
    assert!(error < 3.0 * sigma, "error {error} m against sigma {sigma} m");
}
