//! The GPS session against the emulated receiver, in process over an in-memory pipe (real time, short runs).

use super::*;
use crate::clock::Clock;
use crate::devices::split_batches;
use crate::devices::status::DeviceStatus;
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
async fn emulate(mut io: DuplexStream, mut receiver: GpsReceiver) {
    let start = tokio::time::Instant::now();
    let mut tick = tokio::time::interval(Duration::from_millis(5));
    let mut buf = [0u8; 512];
    loop {
        tokio::select! {
            r = io.read(&mut buf) => match r {
                Ok(0) | Err(_) => return,
                Ok(n) => {
                    let answer = receiver.receive(&buf[..n]);
                    if io.write_all(&answer).await.is_err() { return; }
                }
            },
            _ = tick.tick() => {
                let t = start.elapsed().as_secs_f64();
                let out = receiver.poll(t, &truth_at(t));
                if !out.is_empty() && io.write_all(&out).await.is_err() { return; }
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
    assert!(matches!(end, SessionEnd::Lost(LinkError::Silent(_))), "{end:?}");
    assert!(fixes.is_empty());
    let took = started.elapsed().as_secs_f64();
    assert!((0.25..2.0).contains(&took), "{took}");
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
