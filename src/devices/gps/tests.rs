//! The GPS session against the emulated receiver, in process over an in-memory pipe (real time, short runs).

use super::*;
use crate::clock::Clock;
use crate::devices::split_batches;
use crate::devices::status::{DeviceState, DeviceStatus};
use crate::measurement::{GpsFix, GpsQuality};
use hil_tests::emu::gps_receiver::{GpsReceiver, ReceiverGeneration, ReceiverSettings};
use hil_tests::geo_frame::{GpsZone, GpsZoneKind};
use hil_tests::geodesy_ref::geodetic_to_local;
use locd_types::Datum;
use locd_types::Truth;
use std::time::Duration;
use tokio::io::DuplexStream;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

/// The robot drives north along +y at 0.5 m/s from the origin.
fn truth_at(t: f64) -> Truth {
    Truth {
        t,
        y: 0.5 * t,
        speed: 0.5,
        ..Truth::default()
    }
}

/// Serves `receiver` on `io`: answers commands, writes due logs every 5 ms. Ends when the pipe closes.
async fn emulate(io: DuplexStream, receiver: GpsReceiver) {
    emulate_until(io, receiver, f64::INFINITY, false, Default::default()).await
}

/// [`emulate`] until `quiet_after` seconds, then silent (reading, never writing) with the pipe open; a `deaf`
/// receiver never answers a command. `last_write` is when it last wrote.
async fn emulate_until(
    mut io: DuplexStream,
    mut receiver: GpsReceiver,
    quiet_after: f64,
    deaf: bool,
    last_write: std::sync::Arc<std::sync::Mutex<Option<tokio::time::Instant>>>,
) {
    let start = tokio::time::Instant::now();
    let wrote = |at| *last_write.lock().unwrap() = Some(at);
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    let mut buf = [0u8; 512];
    loop {
        tokio::select! {
            r = io.read(&mut buf) => match r {
                Ok(0) | Err(_) => return,
                Ok(_) if deaf || start.elapsed().as_secs_f64() >= quiet_after => {}
                Ok(n) => {
                    let answer = receiver.receive(&buf[..n]);
                    if io.write_all(&answer).await.is_err() { return; }
                    wrote(tokio::time::Instant::now());
                }
            },
            _ = tick.tick() => {
                let t = start.elapsed().as_secs_f64();
                if t >= quiet_after {
                    continue;
                }
                let out = receiver.poll(t, &truth_at(t));
                if !out.is_empty() {
                    if io.write_all(&out).await.is_err() { return; }
                    wrote(tokio::time::Instant::now());
                }
            }
        }
    }
}

struct Harness {
    ctx: DeviceContext,
    fixes: mpsc::Receiver<Measurement>,
    status: watch::Receiver<DeviceStatus>,
}

fn harness() -> Harness {
    let (tx, batches) = mpsc::channel(1000);
    let (fixes, _) = split_batches(batches);
    let (status_tx, status) = watch::channel(DeviceStatus::new(DeviceKind::Gps, "pipe"));
    Harness {
        ctx: DeviceContext {
            clock: Clock::new(),
            measurements: tx,
            status: status_tx,
            state_changed: Default::default(),
            record: false,
            cancel: CancellationToken::new(),
        },
        fixes,
        status,
    }
}

/// Runs a session for `seconds` against `receiver` and returns its end, the fixes, and the final status.
async fn run_for(
    config: GpsConfig,
    receiver: GpsReceiver,
    seconds: f64,
) -> (SessionEnd<LinkError>, Vec<GpsFix>, DeviceStatus) {
    let (ours, theirs) = tokio::io::duplex(64 * 1024);
    let emulator = tokio::spawn(emulate(theirs, receiver));
    let mut h = harness();
    let cancel = h.ctx.cancel.clone();
    let stopper = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
        cancel.cancel();
    });
    let end = Gps { config: &config }
        .run_session(ours, &mut Link::first(&h.ctx, DeviceKind::Gps))
        .await;
    stopper.abort();
    emulator.abort();
    let mut fixes = Vec::new();
    while let Ok(Measurement::Gps(f)) = h.fixes.try_recv() {
        fixes.push(f);
    }
    let status = h.status.borrow_and_update().clone();
    (end, fixes, status)
}

fn receiver(generation: ReceiverGeneration, zones: Vec<GpsZone>) -> GpsReceiver {
    let settings = ReceiverSettings {
        generation,
        ..ReceiverSettings::default()
    };
    GpsReceiver::new(settings, Datum::default(), zones, 11)
}

/// World time of a fix from its GPS seconds of the week (the emulator starts at its default 302400 s).
fn world_time(f: &GpsFix) -> f64 {
    f.gps_time.unwrap() - ReceiverSettings::default().start_seconds
}

#[tokio::test]
async fn sets_up_the_receiver_and_streams_10_hz_binary_fixes_that_match_truth() {
    let (end, fixes, status) = run_for(GpsConfig::default(), receiver(ReceiverGeneration::Oem4, vec![]), 2.5).await;
    assert!(matches!(end, SessionEnd::Shutdown), "{end:?}");
    assert!(fixes.len() >= 15, "{} fixes", fixes.len());
    // NMEA is only the fallback: every fix came from the binary logs.
    assert!(fixes
        .iter()
        .all(|f| f.receiver.as_ref().unwrap().source.as_deref() == Some("oem4")));
    for w in fixes.windows(2) {
        let dt = world_time(&w[1]) - world_time(&w[0]);
        assert!((dt - 0.1).abs() < 1e-6, "epoch spacing {dt}");
    }
    for f in &fixes {
        assert_eq!(f.quality, GpsQuality::Good);
        assert!((f.sigma - 0.8).abs() < 1e-6);
        let (x, y, _) = geodetic_to_local(&Datum::default(), f.lat, f.lon, f.height.unwrap());
        let t = world_time(f);
        // Within 5 sigma of the paper's 0.8 m.
        assert!(x.abs() < 4.0 && (y - 0.5 * t).abs() < 4.0, "({x}, {y}) at {t}");
        assert!((f.speed.unwrap() - 0.5).abs() < 0.1);
    }
    assert_eq!(status.message, None, "every set-up command accepted");
    assert_eq!(status.identity.get("generation").map(String::as_str), Some("OEM4+"));
    assert_eq!(status.rejects, 0);
    assert!(
        status.counts.get("binary").copied().unwrap_or(0) >= 30,
        "{:?}",
        status.counts
    );
    assert!(
        status.counts.get("nmea").copied().unwrap_or(0) >= 30,
        "{:?}",
        status.counts
    );
}

#[tokio::test]
async fn a_refused_command_is_reported_and_the_rest_still_works() {
    let config = GpsConfig {
        commands: Some(vec![
            "UNLOGALL".into(),
            "LOG COM1 BESTGPSB ONTIME 1".into(),
            "LOG COM1 BESTPOSA ONTIME 0.2".into(),
        ]),
        ..GpsConfig::default()
    };
    let (_, fixes, status) = run_for(config, receiver(ReceiverGeneration::Oem4, vec![]), 1.5).await;
    let message = status.message.unwrap_or_default();
    assert!(
        message.contains("BESTGPSB") && message.contains("Invalid Message"),
        "{message}"
    );
    assert!(!message.contains("BESTPOSA"), "{message}");
    assert!(fixes.len() >= 4, "{}", fixes.len());
    assert_eq!(status.identity.get("log_format").map(String::as_str), Some("ascii"));
}

#[tokio::test]
async fn an_oem3_receiver_gives_posb_fixes() {
    let config = GpsConfig {
        dialect: GpsDialect::Oem3,
        ..GpsConfig::default()
    };
    let (_, fixes, status) = run_for(config, receiver(ReceiverGeneration::Oem3, vec![]), 1.5).await;
    assert!(fixes.len() >= 8, "{}", fixes.len());
    assert!(fixes
        .iter()
        .all(|f| f.receiver.as_ref().unwrap().source.as_deref() == Some("oem3")));
    assert!(fixes.iter().all(|f| f.quality == GpsQuality::Good));
    assert_eq!(status.identity.get("generation").map(String::as_str), Some("OEM3"));
}

#[tokio::test]
async fn the_outage_zone_is_seen_as_no_fix() {
    let zone = GpsZone {
        kind: GpsZoneKind::Outage,
        polygon: vec![[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]],
    };
    let (_, fixes, _) = run_for(
        GpsConfig::default(),
        receiver(ReceiverGeneration::Oem4, vec![zone]),
        1.5,
    )
    .await;
    assert!(fixes.len() >= 8, "{}", fixes.len());
    assert!(fixes.iter().all(|f| f.quality == GpsQuality::None), "{:?}", fixes[0]);
}

#[tokio::test]
async fn a_silent_receiver_ends_the_session() {
    let config = GpsConfig {
        setup: false,
        silence_timeout_s: 0.3,
        ..GpsConfig::default()
    };
    let started = std::time::Instant::now();
    let (end, fixes, _) = run_for(config, receiver(ReceiverGeneration::Oem4, vec![]), 5.0).await;
    // Not set up, the emulated receiver never says a word.
    assert!(matches!(end, SessionEnd::Lost(LinkError::NoData(_))), "{end:?}");
    assert!(fixes.is_empty());
    let took = started.elapsed().as_secs_f64();
    assert!((0.25..2.0).contains(&took), "{took}");
}

/// Runs a session with set-up against a receiver that stops talking after `quiet_after` s, and returns how long
/// after its last byte the session ended (lost), with a 0.5 s silence timeout. A `deaf` receiver answers no
/// command but logs BESTPOS from power-up (its saved configuration), so set-up commands are still being sent
/// again when it falls silent.
async fn lost_after_falling_silent(quiet_after: f64, deaf: bool) -> Duration {
    let config = GpsConfig {
        silence_timeout_s: 0.5,
        command_timeout_s: 0.3,
        command_retries: 20,
        ..GpsConfig::default()
    };
    assert!(config.setup);
    let settings = ReceiverSettings {
        startup_commands: vec!["LOG COM1 BESTPOSB ONTIME 0.1".into()],
        ..ReceiverSettings::default()
    };
    let receiver = GpsReceiver::new(settings, Datum::default(), vec![], 11);
    let (ours, theirs) = tokio::io::duplex(64 * 1024);
    let last_write = std::sync::Arc::default();
    let emulator = tokio::spawn(emulate_until(
        theirs,
        receiver,
        quiet_after,
        deaf,
        std::sync::Arc::clone(&last_write),
    ));
    let h = harness();
    let cancel = h.ctx.cancel.clone();
    let stopper = tokio::spawn(async move {
        tokio::time::sleep(Duration::from_secs(8)).await;
        cancel.cancel();
    });
    let end = Gps { config: &config }
        .run_session(ours, &mut Link::first(&h.ctx, DeviceKind::Gps))
        .await;
    let ended = tokio::time::Instant::now();
    stopper.abort();
    emulator.abort();
    assert!(matches!(end, SessionEnd::Lost(LinkError::Silent(_))), "{end:?}");
    let silent_for = ended - last_write.lock().unwrap().expect("the receiver talked");
    silent_for
}

#[tokio::test]
async fn with_set_up_a_receiver_that_stops_talking_is_lost_after_the_silence_timeout() {
    // Streaming after its set-up, and in the middle of it (a command sent again does not make a receiver alive).
    for (quiet_after, deaf) in [(1.0, false), (1.0, true)] {
        let silent_for = lost_after_falling_silent(quiet_after, deaf).await.as_secs_f64();
        eprintln!("deaf {deaf}: lost {silent_for:.3} s after the last byte");
        assert!(
            (0.45..0.8).contains(&silent_for),
            "deaf {deaf}: lost {silent_for:.3} s after the last byte, with a 0.5 s silence timeout"
        );
    }
}

#[tokio::test]
async fn the_status_has_the_true_counts_once_the_port_goes_quiet() {
    let config = GpsConfig {
        setup: false,
        ..GpsConfig::default()
    };
    let (ours, mut theirs) = tokio::io::duplex(64 * 1024);
    let h = harness();
    let cancel = h.ctx.cancel.clone();
    let receiver = async {
        // 22 sentences in 0.09 s, in three writes, then 10 with a bad checksum; then nothing (well within the
        // silence timeout).
        let gga = |i: u32| {
            novatel::encode::nmea_sentence(&format!(
                "GPGGA,1200{i:02}.00,4500.0000,N,01000.0000,E,1,08,1.0,100.0,M,0.0,M,,"
            ))
        };
        for chunk in [0..8, 8..15, 15..22] {
            let text: String = chunk.map(gga).collect();
            theirs.write_all(text.as_bytes()).await.unwrap();
            tokio::time::sleep(Duration::from_millis(30)).await;
        }
        let bad: String = (30..40).map(|i| gga(i).replace("*", "*0")).collect();
        theirs.write_all(bad.as_bytes()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        let s = h.status.borrow().clone();
        cancel.cancel();
        s
    };
    let mut gps = Gps { config: &config };
    let mut link = Link::first(&h.ctx, DeviceKind::Gps);
    let (end, status) = tokio::join!(gps.run_session(ours, &mut link), receiver);
    assert!(matches!(end, SessionEnd::Shutdown), "{end:?}");
    assert_eq!((status.frames, status.rejects), (22, 10), "{status:?}");
    assert_eq!(status.counts.get("nmea"), Some(&22), "{:?}", status.counts);
}

#[tokio::test]
async fn a_receiver_silent_since_start_up_has_no_data_yet_and_no_reconnect() {
    let config = GpsConfig {
        silence_timeout_s: 0.2,
        command_timeout_s: 0.05,
        command_retries: 0,
        ..GpsConfig::default()
    };
    let Harness {
        ctx,
        mut status,
        fixes: _fixes,
    } = harness();
    // Each open gives a port whose far end never writes (kept open, so the port does not close).
    let far_ends = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let open = {
        let far_ends = far_ends.clone();
        move || {
            let (ours, theirs) = tokio::io::duplex(64 * 1024);
            far_ends.lock().unwrap().push(theirs);
            std::future::ready(Ok(ours))
        }
    };
    let cancel = ctx.cancel.clone();
    // Until the second session has started: the first has ended.
    let watch = async {
        let mut said = None;
        let watched = tokio::time::timeout(Duration::from_secs(10), async {
            while far_ends.lock().unwrap().len() < 2 {
                status.changed().await.unwrap();
                let s = status.borrow_and_update().clone();
                assert_ne!(s.state, DeviceState::Lost, "never up, so never lost: {s:?}");
                if s.message.is_some() {
                    said = s.message;
                }
            }
        })
        .await;
        cancel.cancel();
        watched.expect("the silent session ends");
        said
    };
    let ((), said) = tokio::join!(run_with(config, ctx, open), watch);
    assert_eq!(said.as_deref(), Some("no data yet (not a byte in 0.2 s)"));
    let s = status.borrow().clone();
    assert_eq!((s.reconnects, s.frames, s.rejects), (0, 0, 0), "{s:?}");
}

#[test]
fn defaults_are_valid_and_bad_values_name_their_key() {
    let c = GpsConfig::default();
    assert_eq!(c.problems(), None);
    let lines: Vec<String> = c
        .setup_commands()
        .unwrap()
        .iter()
        .map(|c| c.encode(Dialect::Oem4))
        .collect();
    assert_eq!(
        lines,
        [
            "UNLOGALL COM1\r\n",
            "LOG COM1 BESTPOSB ONTIME 0.1\r\n",
            "LOG COM1 BESTVELB ONTIME 0.1\r\n",
            "LOG COM1 GPGGA ONTIME 0.1\r\n",
            "LOG COM1 GPRMC ONTIME 0.1\r\n",
            "LOG COM1 GPGST ONTIME 0.1\r\n",
        ]
    );
    let bad = GpsConfig {
        rate_hz: 50.0,
        ..GpsConfig::default()
    };
    assert!(bad.problems().unwrap().contains("gps.rate_hz"), "{:?}", bad.problems());
    let bad = GpsConfig {
        commands: Some(vec!["LOG COM1 BESTPOSB ONTIME".into()]),
        ..GpsConfig::default()
    };
    assert!(bad.problems().unwrap().contains("gps.commands"), "{:?}", bad.problems());
    let parsed: GpsConfig = toml::from_str("path = \"/dev/ttyS0\"\nrate_hz = 5.0\n").unwrap();
    assert_eq!(
        (parsed.path.to_str(), parsed.rate_hz, parsed.baud),
        (Some("/dev/ttyS0"), 5.0, 115_200)
    );
    assert!(
        toml::from_str::<GpsConfig>("rate = 5.0\n").is_err(),
        "unknown keys are refused"
    );
}

/// Ten minutes of the receiver's binary logs and NMEA through a line with bit errors (1e-3, and 1e-2 for a
/// harsher test of the checksums), decoded and handed to the estimator: nothing panics, every accepted fix is a
/// place near the truth or is gated, and the pose stays finite. NMEA's 8-bit XOR lets two flips of the same bit
/// position through, so some corrupted sentences do decode.
#[test]
fn bit_errors_on_the_line_never_break_the_decoder_or_the_estimator() {
    use crate::fusion::{Estimator, EstimatorConfig};
    use hil_tests::emu::line::LineFaultInjector;
    for (ber, seed) in [(1e-3, 1u64), (1e-2, 2)] {
        let mut receiver = GpsReceiver::new(ReceiverSettings::default(), Datum::default(), Vec::new(), seed);
        receiver.receive(
            b"LOG COM1 BESTPOSB ONTIME 0.1\r\nLOG COM1 BESTVELB ONTIME 0.1\r\nLOG COM1 GPGGA ONTIME 0.1\r\n\
              LOG COM1 GPRMC ONTIME 0.1\r\nLOG COM1 GPGST ONTIME 0.1\r\n",
        );
        let mut line = LineFaultInjector::new(seed);
        line.set(|f| f.bit_error_rate = ber);
        let mut ingest = GpsConfig::default().ingest();
        let mut estimator = Estimator::new(EstimatorConfig::default());
        let mut fixes = 0;
        for step in 0..120_000u64 {
            let t = step as f64 * 0.005;
            let bytes = line.apply(&receiver.poll(t, &Truth { t, ..Truth::default() }));
            for event in ingest.push(t, &bytes) {
                if let GpsEvent::Fix(fix) = event {
                    fixes += 1;
                    estimator.handle(&Measurement::Gps(fix));
                }
            }
            if step % 200 == 0 {
                let pose = estimator.pose();
                if let Some(g) = pose.global {
                    assert!(g.pose.x.is_finite() && g.pose.y.is_finite(), "{pose:?}");
                }
            }
        }
        let pose = estimator.pose().global.expect("a global pose from the fixes").pose;
        eprintln!(
            "BER {ber}: {} bits flipped, {fixes} fixes, {} frames, {} rejects; pose ({:.2}, {:.2}); {:?}",
            line.stats().bits_flipped,
            ingest.frames(),
            ingest.rejects(),
            pose.x,
            pose.y,
            estimator.status().gps
        );
        assert!(ingest.rejects() > 0);
        assert!(
            pose.x.hypot(pose.y) < 5.0,
            "the pose wandered to ({}, {})",
            pose.x,
            pose.y
        );
    }
}
