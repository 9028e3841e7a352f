//! The gyro task in process against the emulated ADC board over in-memory pipes, in paused (simulated) time.

use super::session::Gyro;
use super::*;
use crate::clock::Clock;
use crate::devices::port::OpenError;
use crate::devices::status::{DeviceState, DeviceStatus};
use crate::devices::supervisor::{DeviceSession, Link, LinkError, SessionEnd};
use crate::devices::DeviceKind;
use crate::measurement::{GyroRate, GyroSource, Measurement};
use gyro_adc::{Reply, SetupError};
use hil_tests::emu::gyro_board::{GyroBoard, GyroBoardParams};
use hil_tests::emu::gyro_serve::serve_gyro_board;
use hil_tests::emu::line::{LineFaultInjector, SharedLineFaults};
use locd_types::Truth;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::io::AsyncReadExt;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

struct Rig {
    ctx: DeviceContext,
    measurements: mpsc::Receiver<Measurement>,
    recorded: mpsc::UnboundedReceiver<crate::recorder::RecordedChunk>,
    status: watch::Receiver<DeviceStatus>,
    cancel: CancellationToken,
}

fn rig(clock: Clock) -> Rig {
    let (tx, batches) = mpsc::channel(1024);
    let (measurements, recorded) = crate::devices::split_batches(batches);
    let (status_tx, status) = watch::channel(DeviceStatus::new(DeviceKind::Gyro, ""));
    let cancel = CancellationToken::new();
    let ctx = DeviceContext {
        clock,
        measurements: tx,
        status: status_tx,
        state_changed: Default::default(),
        record: false,
        cancel: cancel.clone(),
    };
    Rig {
        ctx,
        measurements,
        recorded,
        status,
        cancel,
    }
}

/// Runs `test` with a fresh rig in simulated time: minutes of board time run in a moment. The daemon clock is made
/// before the runtime, so tokio's paused clock never reads before the daemon's start.
fn in_paused_time<F: std::future::Future<Output = ()>>(test: impl FnOnce(Rig) -> F) {
    let clock = Clock::new();
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .unwrap()
        .block_on(async move { test(rig(clock)).await })
}

fn at_rest(t: f64) -> Truth {
    Truth { t, ..Truth::default() }
}

type ServedBoard = (Arc<Mutex<GyroBoard>>, tokio::task::JoinHandle<()>);

/// A board served on one end of an in-memory pipe, through a line-fault injector; the other end is the
/// driver's port.
fn board_on_faulty_pipe(
    params: GyroBoardParams,
) -> (
    tokio::io::DuplexStream,
    Arc<Mutex<GyroBoard>>,
    SharedLineFaults,
    tokio::task::JoinHandle<()>,
) {
    let (driver_end, board_end) = tokio::io::duplex(4096);
    let board = Arc::new(Mutex::new(GyroBoard::new(params)));
    let line = LineFaultInjector::shared(9);
    let (served, faults) = (board.clone(), line.clone());
    let task = tokio::spawn(async move {
        let _ = serve_gyro_board(board_end, served, faults, Instant::now(), at_rest).await;
    });
    (driver_end, board, line, task)
}

/// [`board_on_faulty_pipe`] for tests that need no line faults.
fn board_on_pipe(
    params: GyroBoardParams,
) -> (
    tokio::io::DuplexStream,
    Arc<Mutex<GyroBoard>>,
    tokio::task::JoinHandle<()>,
) {
    let (port, board, _, task) = board_on_faulty_pipe(params);
    (port, board, task)
}

/// One session on `port`, run as the supervisor's first would be.
fn spawn_session(
    port: tokio::io::DuplexStream,
    config: GyroConfig,
    ctx: DeviceContext,
) -> tokio::task::JoinHandle<SessionEnd<GyroLost>> {
    tokio::spawn(async move {
        Gyro::new(&config)
            .run_session(port, &mut Link::first(&ctx, DeviceKind::Gyro))
            .await
    })
}

/// Why a session was lost, as the status says it.
fn reason(end: SessionEnd<GyroLost>) -> String {
    match end {
        SessionEnd::Lost(e) => e.to_string(),
        SessionEnd::Shutdown => panic!("shut down, not lost"),
    }
}

fn gyro(m: Measurement) -> GyroRate {
    match m {
        Measurement::Gyro(g) => g,
        other => panic!("not a gyro sample: {other:?}"),
    }
}

#[test]
fn streams_100_hz_for_a_minute_with_none_lost() {
    in_paused_time(|mut rig| async move {
        let (port, board, _board_task) = board_on_pipe(GyroBoardParams::default());
        let session = spawn_session(port, GyroConfig::default(), rig.ctx);
        let mut samples = Vec::new();
        while let Some(m) = rig.measurements.recv().await {
            let g = gyro(m);
            if samples.first().is_some_and(|f: &GyroRate| g.t - f.t >= 60.0) {
                break;
            }
            samples.push(g);
        }
        let status = rig.status.borrow().clone();
        rig.cancel.cancel();
        let end = session.await.unwrap();
        assert!(matches!(end, SessionEnd::Shutdown), "{end:?}");
        let totals = rig.status.borrow().clone();
        assert!(
            !board.lock().unwrap().is_streaming(),
            "the driver stops the board at shutdown"
        );

        // The board's crystal is 40 ppm fast: 6000.24 samples in 60 s of daemon time.
        assert!((6000..=6001).contains(&samples.len()), "{} samples", samples.len());
        assert_eq!(status.state, DeviceState::Connected);
        assert_eq!(
            status.identity.get("model").map(String::as_str),
            Some("locd-emu QRS14 ADC12")
        );
        assert_eq!(status.identity.get("bits").map(String::as_str), Some("12"));
        assert_eq!((status.lost, status.rejects), (0, 0));
        assert!(status.frames >= 6000);
        assert!((status.rate_hz - 100.0).abs() < 1.0, "rate {}", status.rate_hz);
        assert_eq!((totals.lost, totals.rejects), (0, 0));

        // Times follow the board's sample clock, not the jittered arrivals (up to several ms late).
        let expected = 0.01 / (1.0 + 40e-6);
        let spacing: Vec<f64> = samples.windows(2).map(|w| w[1].t - w[0].t).collect();
        // The test runtime's timers tick in whole milliseconds, like USB frames: when the board's sample phase
        // drifts across a tick, a faster arrival steps the mapping down by up to 1 ms, once in a while.
        let deviations: Vec<f64> = spacing[300..].iter().map(|s| (s - expected).abs()).collect();
        let smooth = deviations.iter().filter(|&&d| d < 50e-6).count();
        let worst = deviations.iter().cloned().fold(0.0, f64::max);
        assert!(
            smooth as f64 >= 0.995 * deviations.len() as f64,
            "{smooth} of {} smooth",
            deviations.len()
        );
        assert!(worst < 1.1e-3, "worst spacing error {:.1} us", worst * 1e6);
        let mut sorted = spacing.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        assert!((median - expected).abs() < 2e-8, "median spacing {median}");

        // At rest the raw rate is the sensor's bias: the driver converts counts to deg/s correctly.
        let true_bias = board.lock().unwrap().sensor().true_bias_dps();
        let mean_rate = samples.iter().map(|s| s.rate).sum::<f64>() / samples.len() as f64;
        assert!(
            (mean_rate - true_bias).abs() < 0.01,
            "mean {mean_rate} vs bias {true_bias}"
        );
        assert!(samples.iter().all(|s| !s.saturated && s.source == GyroSource::Adc));
    });
}

#[test]
fn dropped_and_corrupted_frames_are_counted() {
    in_paused_time(|mut rig| async move {
        let (port, board, line, _board_task) = board_on_faulty_pipe(GyroBoardParams::default());
        {
            let mut b = board.lock().unwrap();
            let f = b.faults_mut();
            f.drop_probability = 0.01;
            f.corrupt_probability = 0.03;
        }
        line.lock().unwrap().set(|f| f.garbage_probability = 0.05);
        let session = spawn_session(port, GyroConfig::default(), rig.ctx);
        let mut count = 0u64;
        let mut first = None;
        while let Some(m) = rig.measurements.recv().await {
            let g = gyro(m);
            let t0 = *first.get_or_insert(g.t);
            count += 1;
            if g.t - t0 >= 30.0 {
                break;
            }
        }
        // Quiet the line and let what is on the wire arrive, so both sides have seen the same frames.
        line.lock().unwrap().set(|f| f.silent = true);
        let mut measurements = rig.measurements;
        tokio::spawn(async move { while measurements.recv().await.is_some() {} });
        tokio::time::sleep(Duration::from_millis(100)).await;
        let status = rig.status.borrow().clone();
        let b = board.lock().unwrap().stats();
        let l = line.lock().unwrap().stats();
        rig.cancel.cancel();
        session.await.unwrap();
        assert!(
            b.frames_dropped > 10 && b.frames_corrupted > 40 && l.garbage_bursts > 80,
            "{b:?} {l:?}"
        );
        // The frames silenced at the end never reached the driver.
        let silenced = b.frames_sent - status.frames - b.frames_corrupted;
        assert!(
            silenced <= 12,
            "{silenced} frames swallowed by the silence: {b:?} {l:?}"
        );
        assert_eq!(status.lost, b.frames_dropped + b.frames_corrupted, "{status:?} {b:?}");
        eprintln!(
            "faults: {b:?}; driver: frames {} rejects {} lost {}",
            status.frames, status.rejects, status.lost
        );
        // Each corrupted frame is one rejected candidate, unless the flip hit its sync (then it is junk bytes);
        // a stray sync pattern in the noise or in a rejected frame's bytes, or a noise burst that happens to
        // be a terminated line, adds one now and then. Noise never costs a frame.
        assert!(status.rejects > b.frames_corrupted / 2, "{status:?}");
        assert!(
            status.rejects <= b.frames_corrupted + l.garbage_bursts / 10,
            "{status:?}"
        );
        assert!(count >= status.frames - 5, "every accepted frame became a sample");
        assert_eq!(status.state, DeviceState::Connected);
    });
}

#[test]
fn board_overruns_are_reported_but_are_not_lost_frames() {
    in_paused_time(|mut rig| async move {
        let (port, board, _board_task) = board_on_pipe(GyroBoardParams::default());
        board.lock().unwrap().faults_mut().overrun_probability = 0.05;
        let session = spawn_session(port, GyroConfig::default(), rig.ctx);
        for _ in 0..500 {
            rig.measurements.recv().await.unwrap();
        }
        let status = rig.status.borrow().clone();
        let skipped = board.lock().unwrap().stats().overruns;
        rig.cancel.cancel();
        session.await.unwrap();
        assert!(skipped > 10, "{skipped}");
        assert_eq!(status.lost, 0);
        let message = status.message.unwrap_or_default();
        assert!(message.starts_with("the board overran"), "{message}");
    });
}

#[test]
fn replaying_the_recorded_chunks_gives_the_live_samples_bit_for_bit() {
    in_paused_time(|mut rig| async move {
        let (port, _board, _board_task) = board_on_pipe(GyroBoardParams::default());
        rig.ctx.record = true;
        let mut recorded = rig.recorded;
        let session = spawn_session(port, GyroConfig::default(), rig.ctx);
        let mut live = Vec::new();
        for _ in 0..300 {
            live.push(gyro(rig.measurements.recv().await.unwrap()));
        }
        rig.cancel.cancel();
        session.await.unwrap();
        while let Ok(m) = rig.measurements.try_recv() {
            live.push(gyro(m));
        }

        let mut replay = GyroIngest::new(Conversion::default(), 0);
        let mut events = Vec::new();
        let mut bytes = 0;
        while let Ok(chunk) = recorded.try_recv() {
            assert_eq!(chunk.device, DeviceKind::Gyro);
            bytes += chunk.bytes.len();
            replay.push(chunk.t, &chunk.bytes, &mut events);
        }
        let replayed: Vec<GyroRate> = events
            .into_iter()
            .filter_map(|e| match e {
                IngestEvent::Rate(r) => Some(r),
                _ => None,
            })
            .collect();
        assert!(bytes > 300 * 13);
        assert_eq!(replayed, live);
    });
}

#[test]
fn silence_is_a_lost_board() {
    in_paused_time(|mut rig| async move {
        let (port, _board, line, _board_task) = board_on_faulty_pipe(GyroBoardParams::default());
        let session = spawn_session(port, GyroConfig::default(), rig.ctx);
        for _ in 0..200 {
            rig.measurements.recv().await.unwrap();
        }
        let silenced = Instant::now();
        line.lock().unwrap().set(|f| f.silent = true);
        let end = session.await.unwrap();
        assert!(
            matches!(end, SessionEnd::Lost(GyroLost::Link(LinkError::Silent(_)))),
            "{end:?}"
        );
        assert_eq!(reason(end), "no frame for 0.5 s");
        let after = silenced.elapsed().as_secs_f64();
        assert!((0.49..0.52).contains(&after), "lost after {after} s");
    });
}

#[test]
fn a_refused_setting_ends_the_connection_with_the_reason() {
    in_paused_time(|rig| async move {
        let (port, _board, _board_task) = board_on_pipe(GyroBoardParams::default());
        let config = GyroConfig {
            channels: 6,
            ..GyroConfig::default()
        };
        let end = Gyro::new(&config)
            .run_session(port, &mut Link::first(&rig.ctx, DeviceKind::Gyro))
            .await;
        assert!(
            matches!(end, SessionEnd::Lost(GyroLost::Setup(SetupError::Refused { .. }))),
            "{end:?}"
        );
        assert_eq!(reason(end), "board refused `CH 6`: 6 channels: this board has 1..4");
        let status = rig.status.borrow().clone();
        assert_eq!(status.state, DeviceState::Connecting);
    });
}

#[test]
fn a_mute_port_is_given_up_after_the_retries() {
    in_paused_time(|rig| async move {
        let (port, mut other_end) = tokio::io::duplex(4096);
        let started = Instant::now();
        let end = Gyro::new(&GyroConfig::default())
            .run_session(port, &mut Link::first(&rig.ctx, DeviceKind::Gyro))
            .await;
        assert_eq!(reason(end), "no reply to `STOP` after 4 attempts of 0.5 s");
        assert!((started.elapsed().as_secs_f64() - 2.0).abs() < 0.01);
        let mut sent = vec![0u8; 64];
        let n = other_end.read(&mut sent).await.unwrap();
        assert_eq!(&sent[..n], b"STOP\r\nSTOP\r\nSTOP\r\nSTOP\r\n");
    });
}

#[test]
fn reconnects_with_backoff_after_the_port_vanishes() {
    in_paused_time(|mut rig| async move {
        let boards: Arc<Mutex<Vec<ServedBoard>>> = Arc::default();
        let opened = boards.clone();
        let mut attempts = 0;
        let opener = move || {
            attempts += 1;
            let result = if attempts == 1 {
                // Not plugged in yet.
                Err(OpenError::Missing {
                    path: "/dev/ttyUSB1".into(),
                }
                .into())
            } else {
                let (port, board, task) = board_on_pipe(GyroBoardParams::default());
                opened.lock().unwrap().push((board, task));
                Ok(port)
            };
            async move { result }
        };
        let task = tokio::spawn(run_with(GyroConfig::default(), rig.ctx, opener));
        for _ in 0..300 {
            rig.measurements.recv().await.unwrap();
        }
        assert_eq!(rig.status.borrow().state, DeviceState::Connected);
        // The board's end closes: the driver reads 0 bytes.
        let vanished = Instant::now();
        boards.lock().unwrap()[0].1.abort();
        rig.status.wait_for(|s| s.state == DeviceState::Lost).await.unwrap();
        assert!(rig.status.borrow().message.as_deref().unwrap().contains("0-byte read"));
        rig.status
            .wait_for(|s| s.state == DeviceState::Connected)
            .await
            .unwrap();
        let back = vanished.elapsed().as_secs_f64();
        // First backoff step after a good connection: 100 ms, plus the set-up exchange.
        assert!(back < 0.2, "back after {back} s");
        for _ in 0..100 {
            rig.measurements.recv().await.unwrap();
        }
        let status = rig.status.borrow().clone();
        assert_eq!(status.reconnects, 1);
        assert!(status.frames >= 400, "{status:?}");
        assert_eq!(status.lost, 0);
        assert_eq!(boards.lock().unwrap().len(), 2);
        rig.cancel.cancel();
        task.await.unwrap();
    });
}

#[test]
fn ingest_is_deterministic_and_converts() {
    let mut board = GyroBoard::new(GyroBoardParams::default());
    board.receive(0.0, b"START\r\n");
    let mut chunks = Vec::new();
    let mut t = 0.0;
    while t < 3.0 {
        t += 0.004;
        let turning = Truth {
            yaw_rate: 20f64.to_radians(),
            ..Truth::default()
        };
        let bytes = board.poll(t, &turning);
        if !bytes.is_empty() {
            chunks.push((t, bytes));
        }
    }
    let run = || {
        let mut ingest = GyroIngest::new(Conversion::default(), 0);
        let mut out = Vec::new();
        for (t, bytes) in &chunks {
            ingest.push(*t, bytes, &mut out);
        }
        out
    };
    let a = run();
    assert_eq!(a, run());
    let rates: Vec<f64> = a
        .iter()
        .filter_map(|e| match e {
            IngestEvent::Rate(r) => Some(r.rate),
            _ => None,
        })
        .collect();
    assert!(rates.len() >= 295);
    let mean = rates.iter().sum::<f64>() / rates.len() as f64;
    // 20 deg/s with the emulated 0.2 % scale error and 0.4 deg/s bias.
    assert!((mean - (20.0 * 1.002 + 0.4)).abs() < 0.02, "mean {mean}");
    assert!(matches!(a[0], IngestEvent::Reply(Reply::Ok)));
}

#[test]
fn config_defaults_and_validation() {
    let c: GyroConfig = toml::from_str("").unwrap();
    assert_eq!(c, GyroConfig::default());
    assert_eq!(c.path, PathBuf::from("/dev/ttyUSB1"));
    assert_eq!((c.baud, c.rate_hz, c.channels, c.channel), (115_200, 100, 1, 0));
    assert_eq!(c.conversion.volts_per_dps, 0.039063);
    let c: GyroConfig =
        toml::from_str("rate_hz = 200\nchannels = 2\nchannel = 1\n[conversion]\nsign = -1.0\n").unwrap();
    assert_eq!(c.conversion.sign, -1.0);
    assert_eq!(c.conversion.bits, 12);
    assert_eq!(c.problems(), None);
    assert!(toml::from_str::<GyroConfig>("rates_hz = 200").is_err());
    assert!(toml::from_str::<GyroConfig>("[conversion]\nzero = 2.5").is_err());
    let bad = GyroConfig {
        channel: 1,
        ..GyroConfig::default()
    };
    assert_eq!(bad.problems().unwrap(), "gyro.channel: 1 must be below channels (1)");
    let bad = GyroConfig {
        rate_hz: 5,
        ..GyroConfig::default()
    };
    assert!(bad.problems().unwrap().starts_with("gyro.rate_hz: 5 is out of range"));
    let bad = GyroConfig {
        conversion: Conversion {
            sign: 2.0,
            ..Conversion::default()
        },
        ..GyroConfig::default()
    };
    assert!(bad
        .problems()
        .unwrap()
        .contains("gyro.conversion: sign must be 1 or -1"));
}
