//! The daemon's gyro task against the emulated ADC board on a real pty, in real time: set-up, 100 Hz samples with
//! none lost, faults counted exactly, unplug and replug, STOP at shutdown.

mod support;

use std::time::Duration;

use hil_tests::emu::gyro_board::GyroBoardParams;
use hil_tests::emu::gyro_pty::GyroEmulator;
use hil_tests::pty::PtyDevice;
use hil_tests::world::{RobotSettings, SharedWorld, World};
use locd::devices::gyro::{run, GyroConfig};
use locd::devices::status::{DeviceState, DeviceStatus};
use locd::devices::DeviceKind;
use locd::measurement::{GyroRate, Measurement};
use support::{device_context, Scratch};
use tokio::sync::{mpsc, watch};

const DEADLINE: Duration = Duration::from_secs(15);

async fn samples(rx: &mut mpsc::Receiver<Measurement>, n: usize) -> Vec<GyroRate> {
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        match tokio::time::timeout(DEADLINE, rx.recv()).await {
            Ok(Some(Measurement::Gyro(g))) => out.push(g),
            Ok(Some(other)) => panic!("not a gyro sample: {other:?}"),
            Ok(None) => panic!("gyro task ended"),
            Err(_) => panic!("only {} of {n} samples within {DEADLINE:?}", out.len()),
        }
    }
    out
}

async fn wait_status(status: &mut watch::Receiver<DeviceStatus>, what: &str, f: impl FnMut(&DeviceStatus) -> bool) {
    support::wait_status(status, what, DEADLINE, f).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gyro_driver_against_the_emulated_board_on_a_pty() {
    let scratch = Scratch::new("gyro");
    let world = SharedWorld::new(World::commanded(RobotSettings::default(), 7));
    let world_clock = world.spawn_realtime();
    let device = PtyDevice::create(&scratch.dir, "gyro").unwrap();
    let link = device.link_path().to_path_buf();
    let (emulator, emulator_task) = GyroEmulator::new(GyroBoardParams::default(), world, device).spawn();

    let (ctx, ends) = device_context(DeviceKind::Gyro, &link);
    let (mut rx, mut status, cancel) = (ends.measurements, ends.status, ends.cancel);
    let config = GyroConfig {
        path: link.clone(),
        ..GyroConfig::default()
    };
    let task = tokio::spawn(run(config, ctx));

    // Three seconds of samples at 100 Hz, none lost, at rest reading the emulated bias.
    let first = samples(&mut rx, 300).await;
    {
        let s = status.borrow().clone();
        assert_eq!(s.state, DeviceState::Connected);
        assert_eq!(s.path, link.display().to_string());
        assert_eq!(
            s.identity.get("model").map(String::as_str),
            Some("locd-emu QRS14 ADC12")
        );
        assert_eq!((s.lost, s.rejects), (0, 0), "{s:?}");
    }
    let mut spacing: Vec<f64> = first.windows(2).map(|w| w[1].t - w[0].t).collect();
    spacing.sort_by(f64::total_cmp);
    let median = spacing[spacing.len() / 2];
    assert!((median - 0.01).abs() < 20e-6, "median spacing {median}");
    let mean_rate = first.iter().map(|g| g.rate).sum::<f64>() / first.len() as f64;
    assert!(
        (mean_rate - emulator.true_bias_dps()).abs() < 0.02,
        "mean rate {mean_rate}"
    );

    // Faults on demand: every dropped or corrupted frame is one lost frame, and the stream carries on.
    emulator.set_faults(|f| {
        f.drop_next = 3;
        f.corrupt_next = 5;
    });
    wait_status(&mut status, "8 frames lost", |s| s.lost >= 8).await;
    samples(&mut rx, 100).await;
    {
        let s = status.borrow().clone();
        assert_eq!(s.lost, 8, "{s:?}");
        assert!((1..=6).contains(&s.rejects), "{s:?}");
        assert_eq!(s.state, DeviceState::Connected);
    }

    // Unplug: the driver sees the port close and reports the board lost; replug: it is back on its own.
    emulator.unplug().await;
    wait_status(&mut status, "lost", |s| s.state == DeviceState::Lost).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    emulator.replug().await.unwrap();
    let replugged = tokio::time::Instant::now();
    wait_status(&mut status, "reconnected", |s| {
        s.state == DeviceState::Connected && s.reconnects == 1
    })
    .await;
    let back = replugged.elapsed();
    assert!(back < Duration::from_secs(3), "back after {back:?}");
    let resumed = samples(&mut rx, 100).await;
    assert!(resumed.windows(2).all(|w| w[1].t > w[0].t));

    // Shutdown: the driver leaves the board stopped.
    cancel.cancel();
    tokio::time::timeout(DEADLINE, task)
        .await
        .expect("task ends at cancel")
        .unwrap();
    let stop_deadline = tokio::time::Instant::now() + DEADLINE;
    while emulator.is_streaming() {
        assert!(
            tokio::time::Instant::now() < stop_deadline,
            "board still streaming after shutdown"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    emulator_task.abort();
    world_clock.abort();
}
