//! The robot task on a real serial path: the hil-tests Pioneer AT emulator on a pseudo-terminal, in real time.
//! (The full end-to-end suite with the daemon binary lives in hil-tests/tests; this checks the task alone.)

use super::*;
use crate::clock::Clock;
use crate::devices::status::{DeviceState, DeviceStatus};
use crate::devices::{DeviceContext, DeviceKind};
use crate::measurement::Measurement;
use crate::recorder::RecordTap;
use hil_tests::emu::robot::{RobotEmulator, RobotEmulatorSettings, RobotModel};
use hil_tests::pty::PtyDevice;
use hil_tests::world::{RobotSettings, SharedWorld, World};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

async fn wait_status(
    rx: &mut watch::Receiver<DeviceStatus>,
    what: &str,
    limit: Duration,
    pred: impl FnMut(&DeviceStatus) -> bool,
) {
    let ok = matches!(tokio::time::timeout(limit, rx.wait_for(pred)).await, Ok(Ok(_)));
    assert!(
        ok,
        "timed out after {limit:?} waiting for {what}; status {:?}",
        *rx.borrow()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn drives_the_emulated_pionat_and_recovers_from_unplug() {
    let dir = std::env::temp_dir().join(format!("locd-robot-task-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let device = PtyDevice::create(&dir, "robot").unwrap();
    let path = device.link_path().to_path_buf();
    let world = SharedWorld::new(World::commanded(RobotSettings::default(), 7));
    let world_task = world.spawn_realtime();
    let settings = RobotEmulatorSettings {
        model: RobotModel::Pionat,
        ..RobotEmulatorSettings::default()
    };
    let (emu, emu_task) = RobotEmulator::new(settings, world.clone(), device).spawn();

    let (mtx, mut measurements) = mpsc::channel(4096);
    let (stx, mut status) = watch::channel(DeviceStatus::new(DeviceKind::Robot, path.display().to_string()));
    let (commands, crx) = mpsc::channel(16);
    let cancel = CancellationToken::new();
    let ctx = DeviceContext {
        clock: Clock::new(),
        measurements: mtx,
        status: stx,
        record: RecordTap::disabled(DeviceKind::Robot),
        cancel: cancel.clone(),
    };
    let config = RobotConfig {
        path,
        ..RobotConfig::default()
    };
    let task = tokio::spawn(run(config, ctx, crx));

    wait_status(&mut status, "connected", Duration::from_secs(5), |s| {
        s.state == DeviceState::Connected
    })
    .await;
    assert_eq!(
        status.borrow().identity.get("subclass").map(String::as_str),
        Some("pionat")
    );
    commands
        .send(MotionCommand::Velocity {
            mm_s: 200.0,
            deg_s: 0.0,
        })
        .await
        .unwrap();
    // Ramp up, then read a second of SIPs.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    while measurements.try_recv().is_ok() {}
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let mut wheels = Vec::new();
    while let Ok(m) = measurements.try_recv() {
        if let Measurement::Wheels(w) = m {
            wheels.push(w);
        }
    }
    assert!((8..=12).contains(&wheels.len()), "{} SIPs in 1 s", wheels.len());
    for w in &wheels {
        // The pionat reports wheel speed in 2.5332 mm/s steps.
        assert!((w.left - 200.0).abs() <= 2.6 && (w.right - 200.0).abs() <= 2.6, "{w:?}");
    }
    let (first, last) = (wheels[0].odometry.unwrap(), wheels.last().unwrap().odometry.unwrap());
    let travelled = ((last.x - first.x).powi(2) + (last.y - first.y).powi(2)).sqrt();
    let span = wheels.last().unwrap().t - wheels[0].t;
    assert!(
        (travelled / span - 0.2).abs() < 0.01,
        "odometry {travelled} m in {span} s"
    );
    assert_eq!(status.borrow().rejects, 0);

    // Unplug and replug: back within 2 s of the new pty appearing.
    emu.unplug().await;
    wait_status(&mut status, "lost", Duration::from_secs(3), |s| {
        s.state == DeviceState::Lost
    })
    .await;
    // Long enough for the backoff to pass a second.
    tokio::time::sleep(Duration::from_millis(2500)).await;
    emu.replug().await.unwrap();
    let replugged = Instant::now();
    wait_status(&mut status, "reconnected", Duration::from_secs(5), |s| {
        s.state == DeviceState::Connected && s.reconnects == 1
    })
    .await;
    let back = replugged.elapsed();
    eprintln!("robot task back {back:?} after the replug");
    assert!(back < Duration::from_millis(1500), "back after {back:?}");

    cancel.cancel();
    tokio::time::timeout(Duration::from_secs(2), task)
        .await
        .expect("task stops")
        .unwrap();
    // The goodbye reached the robot: every session it opened is closed. (The unplug leaves the robot's session
    // open, as a real robot's; the reconnecting driver closes it as stale, or its SYNC2 does, so there may be two.)
    let deadline = Instant::now() + Duration::from_secs(2);
    while emu.stats().open && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let stats = emu.stats();
    eprintln!("emulator: {stats:?}");
    assert!(
        !stats.open && stats.closes >= stats.sessions && stats.sessions >= 2,
        "{stats:?}"
    );
    emu_task.abort();
    world_task.abort();
    let _ = std::fs::remove_dir_all(&dir);
}
