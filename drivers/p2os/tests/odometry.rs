//! Odometry unwrapping across the 15-bit position wrap and the heading rollover, for pionat and p2at.

use p2os::odometry::wrap_angle;
use p2os::{ModelParams, Odometry};
use std::f64::consts::PI;

/// What a robot puts in XPOS/YPOS for a position in mm: its counter, truncated to 15 bits.
fn raw_pos(mm: f64, model: &ModelParams) -> u16 {
    ((mm / model.dist_conv).round() as i64).rem_euclid(0x8000) as u16
}

/// THPOS for a heading: the robot keeps it within ± half a turn of its units.
fn raw_th(theta: f64, model: &ModelParams) -> i16 {
    (wrap_angle(theta) / model.angle_conv).round() as i16
}

/// Drives out along a line at `speed` mm per SIP for `sips` SIPs, then back past the start, checking every SIP.
fn out_and_back(model: ModelParams, speed: f64, sips: usize, heading: f64) -> f64 {
    let mut odo = Odometry::new(&model);
    let (c, s) = (heading.cos(), heading.sin());
    let start = (123.0, -456.0);
    let mut worst: f64 = 0.0;
    let n = sips as i64;
    let path = (0..=n).chain((-n..=n).rev());
    for i in path {
        let d = i as f64 * speed;
        let (x, y) = (start.0 + d * c, start.1 + d * s);
        let p = odo.update(raw_pos(x, &model), raw_pos(y, &model), raw_th(heading, &model));
        let want = (x - start.0, y - start.1);
        worst = worst.max((p.x - want.0).abs()).max((p.y - want.1).abs());
        assert!(
            wrap_angle(p.theta - heading).abs() <= model.angle_conv,
            "theta {}",
            p.theta
        );
    }
    worst
}

#[test]
fn pionat_unwraps_through_several_wraps_both_ways() {
    let m = ModelParams::lookup("pionat").unwrap();
    // 50 mm per SIP (0.5 m/s) for 200 SIPs: 10 m out, crossing the 2.29 m wrap four times, then 10 m back past zero.
    let worst = out_and_back(m, 50.0, 200, 0.3);
    // Each raw value is rounded to the nearest unit; the difference of two roundings is off by at most one unit.
    assert!(worst <= 2.0 * m.dist_conv, "worst error {worst} mm");
}

#[test]
fn p2at_unwraps_through_the_43_m_wrap() {
    let m = ModelParams::lookup("p2at").unwrap();
    // 120 mm per SIP (1.2 m/s, the top speed) for 800 SIPs: 96 m out along -x, two wraps, then back.
    let worst = out_and_back(m, 120.0, 800, PI);
    assert!(worst <= 2.0 * m.dist_conv, "worst error {worst} mm");
}

#[test]
fn heading_rolls_over_and_turned_accumulates() {
    for name in ["pionat", "p2at"] {
        let m = ModelParams::lookup(name).unwrap();
        let mut odo = Odometry::new(&m);
        // Two full turns counter-clockwise at 60 deg/s, SIPs every 100 ms, then one turn back.
        let step = 6f64.to_radians();
        let mut theta: f64 = 0.5;
        let mut turned_true = 0.0;
        for i in 0..(120 + 60) {
            let p = odo.update(100, 200, raw_th(theta, &m));
            assert!(p.theta > -PI && p.theta <= PI);
            assert!(
                (wrap_angle(p.theta - theta)).abs() <= m.angle_conv,
                "{name}: theta {} want {}",
                p.theta,
                theta
            );
            assert!(
                (p.turned - turned_true).abs() <= 2.0 * m.angle_conv,
                "{name}: turned {} want {turned_true}",
                p.turned
            );
            assert_eq!((p.x, p.y), (0.0, 0.0));
            let d = if i < 120 { step } else { -step };
            theta += d;
            turned_true += d;
        }
        assert!((odo.pose().turned - 2.0 * PI).abs() < 3.0 * step, "{name}");
    }
}

#[test]
fn first_sip_is_the_baseline_and_reset_forgets_it() {
    let m = ModelParams::lookup("p2at").unwrap();
    let mut odo = Odometry::new(&m);
    let p = odo.update(30000, 5, 1024);
    assert_eq!((p.x, p.y, p.turned), (0.0, 0.0, 0.0));
    assert!((p.theta - 1024.0 * m.angle_conv).abs() < 1e-12);
    let p = odo.update(2, 5, 1024); // 30000 → 2 is +2770 units across the wrap
    assert!((p.x - 2770.0 * 1.32).abs() < 1e-9);
    odo.reset();
    assert_eq!(odo.update(7, 7, 0).x, 0.0);
}
