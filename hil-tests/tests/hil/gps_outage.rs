//! GPS outages and a receiver whose position jumps: dead reckoning bridges them without a jump.

use std::time::{Duration, Instant};

use hil_tests::geo_frame::{GpsZone, GpsZoneKind};
use rustix::process::Signal;
use serde_json::Value;

use crate::support::Client;
use crate::{global_xy, rig_with_gps};

#[test]
fn a_gps_outage_switches_to_dead_reckoning_without_a_jump_and_back_with_hysteresis() {
    let (scratch, emu, mut daemon, mut c) = rig_with_gps("outage");
    let gps = emu.gps();
    let (_, anchored) = c.ask_until("?POSE;", "POSE", Duration::from_secs(15), |p| p["source"] == "gps");
    eprintln!("outage: pose on GPS {anchored:?} after the receiver connected");

    // An outage zone over the robot (at rest at the origin): the next fix is no fix.
    let zone = GpsZone {
        kind: GpsZoneKind::Outage,
        polygon: vec![[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]],
    };
    // Every pose, as a watcher sees it.
    let mut w = pose_watcher(&scratch.socket());
    let mut pose = || next_pose(&mut w);
    let mut last_on_gps = pose();
    emu.block_on(gps.set_zones(vec![zone]));
    let zoned = Instant::now();
    let on_dr = loop {
        let p = pose();
        if p["source"] != "gps" {
            break p;
        }
        last_on_gps = p;
        assert!(zoned.elapsed() < Duration::from_secs(3), "still on GPS: {last_on_gps}");
    };
    let switched = zoned.elapsed();
    let (x0, y0) = global_xy(&last_on_gps);
    let (x1, y1) = global_xy(&on_dr);
    let jump = (x1 - x0).hypot(y1 - y0);
    assert_eq!(on_dr["source"], "dead_reckoning", "{on_dr}");
    // Through the outage the pose carries on from the last fix: the robot is still, so is the pose.
    let mut drift: f64 = 0.0;
    let through = loop {
        let p = pose();
        assert_eq!(p["source"], "dead_reckoning", "{p}");
        let (x, y) = global_xy(&p);
        drift = drift.max((x - x1).hypot(y - y1));
        if zoned.elapsed() > Duration::from_millis(1500) {
            break p;
        }
    };

    // Out of the zone: back on GPS only after the regain hysteresis (3 good fixes over at least 1 s).
    let (x2, y2) = global_xy(&through);
    emu.block_on(gps.set_zones(vec![]));
    let (back_pose, back) = first_pose_on_gps(&mut pose, Duration::from_secs(5));
    let (x3, y3) = global_xy(&back_pose);
    // And it stays there.
    let on_gps = Instant::now();
    while on_gps.elapsed() < Duration::from_millis(700) {
        let p = pose();
        assert_eq!(p["source"], "gps", "flapped back: {p}");
    }
    eprintln!(
        "outage: dead reckoning {switched:?} after the zone appeared (GPS period 100 ms), jump at the switch {:.3} m, \
         largest drift {:.3} m through 1.5 s of outage; back on GPS {back:?} after the zone cleared, re-anchored \
         {:.2} m away",
        jump,
        drift,
        (x3 - x2).hypot(y3 - y2),
    );
    assert!(switched < Duration::from_millis(400), "switched after {switched:?}");
    assert!(jump < 0.2, "pose jumped {jump:.3} m at the switch");
    assert!(drift < 0.05, "pose drifted {drift:.3} m at rest");
    assert!(
        back >= Duration::from_millis(900),
        "back on GPS after only {back:?}: no hysteresis"
    );
    assert!(back < Duration::from_secs(3), "back on GPS after {back:?}");
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}

/// A client watching every pose.
fn pose_watcher(socket: &std::path::Path) -> Client {
    let mut w = Client::connect(socket);
    w.next();
    w.ask(r#"?WATCH={"enable":true,"pose":true}"#, "WATCH");
    w
}

/// The next POSE on a [`pose_watcher`].
fn next_pose(w: &mut Client) -> Value {
    loop {
        let p = w.next().expect("the pose stream goes on");
        if p["class"] == "POSE" {
            return p;
        }
    }
}

/// Reads poses until one is on GPS, failing after `limit`; that pose and how long it took.
fn first_pose_on_gps(pose: &mut impl FnMut() -> Value, limit: Duration) -> (Value, Duration) {
    let start = Instant::now();
    loop {
        let p = pose();
        if p["source"] == "gps" {
            return (p, start.elapsed());
        }
        assert!(start.elapsed() < limit, "not back on GPS: {p}");
    }
}

/// The estimator's count of good-looking fixes its gate rejected, from `?STATUS;`.
fn fixes_gated(c: &mut Client) -> u64 {
    let status = c.ask("?STATUS;", "STATUS");
    status["estimator"]["details"]["gps_status"]["fixes_gated"]
        .as_u64()
        .unwrap_or_else(|| panic!("no fixes_gated in {status}"))
}

#[test]
fn multipath_reported_as_good_does_not_drag_the_pose_and_the_gate_counts_it() {
    let (scratch, emu, mut daemon, mut c) = rig_with_gps("multipath");
    let gps = emu.gps();
    c.ask_until("?POSE;", "POSE", Duration::from_secs(15), |p| p["source"] == "gps");
    let gated0 = fixes_gated(&mut c);
    let mut w = pose_watcher(&scratch.socket());
    let mut pose = || next_pose(&mut w);
    let before = pose();
    let (x0, y0) = global_xy(&before);
    let truth0 = emu.rig.world.truth();
    // Reflections only, over the robot at rest: fixes 10-30 m off, a new step every second, reported with the
    // nominal 0.8 m sigma and 9 satellites.
    let zone = GpsZone {
        kind: GpsZoneKind::Multipath,
        polygon: vec![[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]],
    };
    emu.block_on(gps.set_zones(vec![zone]));
    let zoned = Instant::now();
    let mut dragged: f64 = 0.0;
    let mut sources = std::collections::BTreeMap::<String, u32>::new();
    while zoned.elapsed() < Duration::from_secs(5) {
        let p = pose();
        let (x, y) = global_xy(&p);
        let truth = emu.rig.world.truth();
        let off = ((x - x0) - (truth.x - truth0.x)).hypot((y - y0) - (truth.y - truth0.y));
        dragged = dragged.max(off);
        *sources
            .entry(p["source"].as_str().unwrap_or("?").to_string())
            .or_default() += 1;
    }
    let gated = fixes_gated(&mut c) - gated0;
    emu.block_on(gps.set_zones(vec![]));
    let (back, back_after) = first_pose_on_gps(&mut pose, Duration::from_secs(5));
    let (x3, y3) = global_xy(&back);
    eprintln!(
        "multipath 10-30 m with a good report for 5 s: pose moved at most {dragged:.3} m against truth; {gated} fixes \
         gated; poses by source {sources:?}; back on GPS {back_after:?} after the zone cleared, {:.2} m from the pose \
         before",
        (x3 - x0).hypot(y3 - y0)
    );
    assert!(dragged < 1.0, "the pose was dragged {dragged:.2} m");
    assert!(gated >= 30, "only {gated} of about 50 multipath fixes gated");
    assert!(back_after < Duration::from_secs(3), "back on GPS after {back_after:?}");
    assert!(
        (x3 - x0).hypot(y3 - y0) < 2.0,
        "re-anchored {:.2} m away",
        (x3 - x0).hypot(y3 - y0)
    );
    assert_eq!(daemon.stop(Signal::TERM).0.code(), Some(0));
}
