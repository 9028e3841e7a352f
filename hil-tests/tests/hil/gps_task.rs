//! End to end on a pseudo-terminal: the daemon's GPS task configures the emulated NovAtel receiver, receives 10 Hz
//! binary fixes that match the world's truth within the emulated error, sees an outage zone as no fix, and is back
//! after the pty is closed and re-created.

use std::time::{Duration, Instant};

use crate::support::{device_context, Scratch};
use hil_tests::emu::gps_pty::GpsEmulator;
use hil_tests::emu::gps_receiver::{GpsReceiver, ReceiverSettings};
use hil_tests::geo_frame::{GpsZone, GpsZoneKind};
use hil_tests::geodesy_ref::geodetic_to_local;
use hil_tests::pty::PtyDevice;
use hil_tests::world::{RobotSettings, SharedWorld, World};
use locd::devices::gps::{run, GpsConfig};
use locd::devices::status::{DeviceState, DeviceStatus};
use locd::devices::DeviceKind;
use locd::measurement::{GpsFix, GpsQuality, Measurement};
use locd_types::Datum;
use tokio::sync::{mpsc, watch};

/// Waits (up to `deadline`) for the next fix satisfying `want`, returning it and how long it took.
async fn next_fix(
    rx: &mut mpsc::Receiver<Measurement>,
    deadline: Duration,
    want: impl Fn(&GpsFix) -> bool,
) -> (GpsFix, Duration) {
    let start = Instant::now();
    loop {
        let left = deadline
            .checked_sub(start.elapsed())
            .expect("no matching fix before the deadline");
        match tokio::time::timeout(left, rx.recv()).await {
            Ok(Some(Measurement::Gps(f))) if want(&f) => return (f, start.elapsed()),
            Ok(Some(_)) => {}
            Ok(None) => panic!("gps task ended"),
            Err(_) => panic!("no matching fix within {deadline:?}"),
        }
    }
}

async fn wait_status(rx: &mut watch::Receiver<DeviceStatus>, deadline: Duration, want: impl Fn(&DeviceStatus) -> bool) {
    crate::support::wait_status(rx, "as wanted", deadline, want).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn driver_configures_the_emulated_receiver_and_survives_outage_and_replug() {
    let scratch = Scratch::new("gps");
    let datum = Datum::default();
    let world = SharedWorld::new(World::commanded(RobotSettings::default(), 5));
    let clock_task = world.spawn_realtime();
    let device = PtyDevice::create(&scratch.dir, "gps").unwrap();
    let link = device.link_path().to_path_buf();
    let receiver = GpsReceiver::new(ReceiverSettings::default(), datum, vec![], 9);
    let (emulator, emulator_task) = GpsEmulator::new(receiver, world.clone(), device).spawn();

    let (ctx, ends) = device_context(DeviceKind::Gps, &link);
    let (mut fixes, mut status, cancel) = (ends.measurements, ends.status, ends.cancel);
    let config = GpsConfig {
        path: link.clone(),
        ..GpsConfig::default()
    };
    let driver = tokio::spawn(run(config, ctx));

    // Configured and streaming: 10 Hz binary fixes within the error model of the truth (robot at rest at the origin).
    let (first, _) = next_fix(&mut fixes, Duration::from_secs(10), |f| f.quality == GpsQuality::Good).await;
    let mut epoch_fixes = vec![first];
    while epoch_fixes.len() < 30 {
        epoch_fixes.push(next_fix(&mut fixes, Duration::from_secs(2), |_| true).await.0);
    }
    for w in epoch_fixes.windows(2) {
        let dt = w[1].gps_time.unwrap() - w[0].gps_time.unwrap();
        assert!((dt - 0.1).abs() < 1e-6, "epochs {dt} s apart");
    }
    let span = epoch_fixes.last().unwrap().t - epoch_fixes[0].t;
    assert!((2.0..4.0).contains(&span), "29 epochs took {span} s of daemon time");
    let rms = (epoch_fixes
        .iter()
        .map(|f| {
            let (x, y, _) = geodetic_to_local(&datum, f.lat, f.lon, f.height.unwrap());
            x * x + y * y
        })
        .sum::<f64>()
        / (2.0 * epoch_fixes.len() as f64))
        .sqrt();
    eprintln!("30 fixes at 10 Hz over {span:.2} s, per-axis rms error {rms:.2} m");
    for f in &epoch_fixes {
        assert_eq!(f.quality, GpsQuality::Good);
        assert_eq!(f.receiver.as_ref().unwrap().source.as_deref(), Some("oem4"));
        let (x, y, _) = geodetic_to_local(&datum, f.lat, f.lon, f.height.unwrap());
        assert!(x.hypot(y) < 4.0, "fix {x:.2}, {y:.2} m from the truth");
    }
    wait_status(&mut status, Duration::from_secs(2), |s| {
        s.state == DeviceState::Connected && s.message.is_none()
    })
    .await;
    assert_eq!(
        emulator.stats().active_logs,
        5,
        "BESTPOSB, BESTVELB, GPGGA, GPRMC, GPGST"
    );

    // An outage zone over the robot: no fix, within a GPS period or two.
    let outage = GpsZone {
        kind: GpsZoneKind::Outage,
        polygon: vec![[-20.0, -20.0], [20.0, -20.0], [20.0, 20.0], [-20.0, 20.0]],
    };
    emulator.set_zones(vec![outage]).await;
    let (_, took) = next_fix(&mut fixes, Duration::from_secs(2), |f| f.quality == GpsQuality::None).await;
    assert!(took < Duration::from_millis(500), "outage seen after {took:?}");
    eprintln!("outage seen as no fix after {took:?}");
    emulator.set_zones(vec![]).await;
    next_fix(&mut fixes, Duration::from_secs(2), |f| f.quality == GpsQuality::Good).await;

    // Unplug and replug: lost, then fixes again within 2 s of the new pty.
    emulator.line().unplug().await;
    wait_status(&mut status, Duration::from_secs(3), |s| s.state == DeviceState::Lost).await;
    while fixes.try_recv().is_ok() {}
    tokio::time::sleep(Duration::from_millis(300)).await;
    emulator.line().replug().await.unwrap();
    let replugged = Instant::now();
    let (_, _) = next_fix(&mut fixes, Duration::from_secs(4), |f| f.quality == GpsQuality::Good).await;
    let back = replugged.elapsed();
    assert!(back < Duration::from_secs(2), "fixes back {back:?} after replug");
    eprintln!("fixes back {back:?} after replug");
    wait_status(&mut status, Duration::from_secs(1), |s| {
        s.reconnects >= 1 && s.state == DeviceState::Connected
    })
    .await;

    cancel.cancel();
    tokio::time::timeout(Duration::from_secs(2), driver)
        .await
        .expect("driver stops on cancel")
        .unwrap();
    emulator_task.abort();
    clock_task.abort();
}
