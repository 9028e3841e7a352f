//! The decoders against real receiver captures (tests/data, see its README): binary logs equal their ASCII twins,
//! NovAtel's own decoder output is reproduced, gpsd's expected positions come out of its NMEA logs, every checksum
//! in every capture passes, and chunking never changes the result.

use novatel::bestpos::BestPos;
use novatel::bestutm::BestUtm;
use novatel::encode;
use novatel::framer::{Frame, FrameKind, Framer, FramerStats, Response};
use novatel::header::LogFormat;
use novatel::message::{decode_frame, Message};
use novatel::nmea_sentences::NmeaMessage;
use novatel::{Fix, FixAssembler};
use proptest::prelude::*;
use std::collections::BTreeSet;

fn data(path: &str) -> Vec<u8> {
    std::fs::read(format!("{}/tests/data/{path}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// gpsd logs: the raw stream with '#' comment lines (at the start, and around artificial faults) removed.
fn gpsd_log(name: &str) -> Vec<u8> {
    let raw = data(&format!("gpsd/{name}"));
    raw.split_inclusive(|b| *b == b'\n')
        .filter(|l| !l.starts_with(b"#"))
        .flatten()
        .copied()
        .collect()
}

fn frames(bytes: &[u8]) -> (Vec<Frame>, FramerStats) {
    let mut f = Framer::new();
    let mut out = f.feed(bytes);
    out.extend(f.finish());
    (out, f.stats().clone())
}

fn bestpos_of(frames: &[Frame]) -> Vec<(novatel::header::LogHeader, BestPos)> {
    frames
        .iter()
        .filter_map(|f| match decode_frame(f) {
            Ok(Message::BestPos(h, p)) => Some((h, p)),
            _ => None,
        })
        .collect()
}

const CAPTURES: &[&str] = &[
    "gavlab/ParsingData.GPS",
    "gavlab/ParsingData.ASC",
    "gavlab/OneEach.GPS",
    "gavlab/OneEach.ASC",
    "novatel_edie/BESTUTMBIN.GPS",
    "novatel_edie/BESTUTMBIN.GPS.expected.ASCII",
    "novatel_edie/BESTUTMBIN.GPS.expected.BINARY",
    "novatel_edie/BESTUTMBIN.GPS.expected.ABBREV_ASCII",
    "novatel_edie/BESTPOS_first10.GPS",
    "rtklib/oem3_20090410.gps",
];

#[test]
fn every_checksum_in_every_capture_passes() {
    for name in CAPTURES {
        let (frames, stats) = frames(&data(name));
        assert!(!frames.is_empty(), "{name}: no frames");
        assert_eq!(stats.rejects(), 0, "{name}: {stats:?}");
    }
    for name in ["telit-he910.log", "ublox-zed-f9p-nmea.log"] {
        let (frames, stats) = frames(&gpsd_log(name));
        assert!(frames.len() > 1000, "{name}: {}", frames.len());
        assert_eq!(stats.rejects(), 0, "{name}: {stats:?}");
    }
}

#[test]
fn isync_corrupted_line_is_the_only_reject() {
    let (frames, stats) = frames(&gpsd_log("isync.log"));
    assert_eq!(stats.bad_checksum(FrameKind::Nmea), 1, "{stats:?}");
    assert_eq!(stats.rejects(), 1);
    let proprietary = frames
        .iter()
        .filter(|f| matches!(decode_frame(f), Ok(Message::Nmea(NmeaMessage::Proprietary(_)))))
        .count();
    assert!(proprietary > 10, "{proprietary}");
}

#[test]
fn every_binary_bestpos_equals_its_ascii_twin() {
    let (bin_frames, bin_stats) = frames(&data("gavlab/ParsingData.GPS"));
    let (asc_frames, _) = frames(&data("gavlab/ParsingData.ASC"));
    let bin = bestpos_of(&bin_frames);
    let asc = bestpos_of(&asc_frames);
    assert_eq!(bin.len(), 84);
    assert_eq!(asc.len(), 84);
    assert!(bin_stats.frames(FrameKind::Binary) > 84);
    for ((bh, bp), (ah, ap)) in bin.iter().zip(&asc) {
        assert_eq!(bh.format, LogFormat::Binary);
        assert_eq!(ah.format, LogFormat::Ascii);
        assert_eq!(
            (bh.week, bh.milliseconds, bh.time_status),
            (ah.week, ah.milliseconds, ah.time_status)
        );
        assert_eq!(
            (bh.port, bh.sequence, bh.idle_time),
            (ah.port, ah.sequence, ah.idle_time)
        );
        assert_eq!(
            (bh.receiver_status, bh.reserved, bh.software_version),
            (ah.receiver_status, ah.reserved, ah.software_version)
        );
        // Printed with the receiver's precision, the binary log is its ASCII twin character for character.
        assert_eq!(bp.to_ascii(), ap.to_ascii());
        assert_eq!(bh.to_ascii(), ah.to_ascii());
        assert!((bp.lat - ap.lat).abs() < 1e-11 && (bp.lon - ap.lon).abs() < 1e-11);
        assert_eq!(bp.tail.satellites_in_solution, ap.tail.satellites_in_solution);
    }
    // The capture is a real 84 s session at 1 Hz around Auburn, Alabama.
    let first = &bin[0].1;
    assert!((first.lat - 32.5953).abs() < 1e-3 && (first.lon + 85.2956).abs() < 1e-3);
    assert!(bin.windows(2).all(|w| w[0].0.milliseconds <= w[1].0.milliseconds));
    assert_eq!(bin[83].0.milliseconds - bin[0].0.milliseconds, 82_000);
}

#[test]
fn abbreviated_responses_and_prompts_of_one_each() {
    let (frames, _) = frames(&data("gavlab/OneEach.GPS"));
    let responses = frames
        .iter()
        .filter(|f| matches!(f, Frame::Response(Response::Ok)))
        .count();
    let errors: Vec<_> = frames
        .iter()
        .filter_map(|f| match f {
            Frame::Response(Response::Error(e)) => Some(e.clone()),
            _ => None,
        })
        .collect();
    assert!(responses >= 3, "{responses}");
    assert!(
        errors
            .iter()
            .any(|e| e.contains("invalid for this model") || e.contains("Invalid Message")),
        "{errors:?}"
    );
    let abbreviated: Vec<_> = frames
        .iter()
        .filter_map(|f| decode_frame(f).ok())
        .filter(|m| m.format() == Some(LogFormat::Abbreviated))
        .collect();
    match &abbreviated[0] {
        Message::BestPos(h, p) => {
            assert_eq!(h.milliseconds, 419_927_000);
            assert_eq!(p.lat, 32.59535909141);
            assert_eq!(p.tail.satellites_in_solution, 12);
        }
        other => panic!("{other:?}"),
    }
    assert!(frames.iter().any(|f| matches!(f, Frame::Prompt(p) if p == "COM1")));
    let send_r = frames
        .iter()
        .filter_map(|f| decode_frame(f).ok())
        .any(|m| matches!(&m, Message::Response(Response::Ok, Some(h)) if h.name == "SEND"));
    assert!(send_r);
}

fn utm_of(name: &str) -> Vec<(novatel::header::LogHeader, BestUtm)> {
    let (frames, _) = frames(&data(name));
    frames
        .iter()
        .filter_map(|f| match decode_frame(f) {
            Ok(Message::BestUtm(h, u)) => Some((h, u)),
            _ => None,
        })
        .collect()
}

#[test]
fn edie_capture_decodes_to_novatels_expected_output() {
    let input = utm_of("novatel_edie/BESTUTMBIN.GPS");
    assert_eq!(input.len(), 2, "one binary and one ASCII BESTUTM");
    assert_eq!(input[0].0.format, LogFormat::Binary);
    assert_eq!(input[0].1.zone_number, 11);
    let (ascii_header, ascii_utm) = &input[1];

    // Expected ASCII: our re-encoding of the decoded ASCII log is NovAtel's line, CRC included.
    let expected_ascii = String::from_utf8(data("novatel_edie/BESTUTMBIN.GPS.expected.ASCII")).unwrap();
    let first_line = expected_ascii.lines().next().unwrap();
    let ours = encode::ascii_log(ascii_header, &ascii_utm.to_ascii());
    assert_eq!(ours.trim_end(), first_line);

    // Expected binary: NovAtel's binary rendering of the same log decodes to the same values and our encoder writes
    // the same bytes.
    let expected_bin = data("novatel_edie/BESTUTMBIN.GPS.expected.BINARY");
    let bin = utm_of("novatel_edie/BESTUTMBIN.GPS.expected.BINARY");
    assert_eq!(bin[0].1, *ascii_utm);
    let ours = encode::binary_log(&bin[0].0, &bin[0].1.to_binary());
    assert_eq!(ours[..], expected_bin[..ours.len()]);
    let ours_from_ascii = encode::binary_log(
        &LogHeader {
            format: LogFormat::Binary,
            ..ascii_header.clone()
        },
        &ascii_utm.to_binary(),
    );
    assert_eq!(ours_from_ascii[..], expected_bin[..ours.len()]);

    // Expected abbreviated ASCII.
    let abbr = utm_of("novatel_edie/BESTUTMBIN.GPS.expected.ABBREV_ASCII");
    assert_eq!(abbr[0].1, *ascii_utm);
    assert_eq!(abbr[0].0.milliseconds, ascii_header.milliseconds);

    // Expected JSON: field values as NovAtel's decoder names them.
    let json = String::from_utf8(data("novatel_edie/BESTUTMBIN.GPS.expected.JSON")).unwrap();
    let first: serde_json::Value = serde_json::Deserializer::from_str(&json)
        .into_iter()
        .next()
        .unwrap()
        .unwrap();
    let b = &first["body"];
    let h = &first["header"];
    assert_eq!(h["week"], ascii_header.week);
    assert_eq!(h["receiver_status"], ascii_header.receiver_status);
    assert_eq!(h["HEADER_reserved1"], ascii_header.reserved);
    assert_eq!(
        h["percent_idle_time"].as_f64().unwrap(),
        ascii_header.idle_time as f64 / 2.0
    );
    assert_eq!(b["position_type"], ascii_utm.position_type.to_string());
    assert_eq!(b["northing"].as_f64().unwrap(), ascii_utm.northing);
    assert_eq!(b["easting"].as_f64().unwrap(), ascii_utm.easting);
    assert_eq!(b["height"].as_f64().unwrap(), ascii_utm.height_msl);
    assert_eq!(b["latitude_std_dev"].as_f64().unwrap() as f32, ascii_utm.northing_sigma);
    assert_eq!(b["num_soln_svs"], ascii_utm.tail.satellites_in_solution);
    assert_eq!(b["base_id"], "131");
    assert_eq!(b["ext_sol_stat"], ascii_utm.tail.extended_status);
}

use novatel::header::LogHeader;

fn nmea_fixes(bytes: &[u8]) -> Vec<Fix> {
    let (frames, _) = frames(bytes);
    let mut a = FixAssembler::new();
    let mut fixes: Vec<Fix> = frames
        .iter()
        .filter_map(|f| decode_frame(f).ok())
        .flat_map(|m| a.push(&m, 0.0))
        .collect();
    fixes.extend(a.finish());
    fixes
}

fn gpsd_positions(chk: &str) -> BTreeSet<(String, String)> {
    let text = String::from_utf8(data(&format!("gpsd/{chk}"))).unwrap();
    text.lines()
        .filter(|l| l.starts_with("{\"class\":\"TPV\""))
        .filter_map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            Some((
                format!("{:.9}", v["lat"].as_f64()?),
                format!("{:.9}", v["lon"].as_f64()?),
            ))
        })
        .collect()
}

fn our_positions(fixes: &[Fix]) -> BTreeSet<(String, String)> {
    fixes
        .iter()
        .filter(|f| f.valid)
        .map(|f| (format!("{:.9}", f.lat.unwrap()), format!("{:.9}", f.lon.unwrap())))
        .collect()
}

#[test]
fn gpsd_nmea_logs_give_gpsds_positions() {
    for (log, chk) in [
        ("telit-he910.log", "telit-he910.log.chk"),
        ("isync.log", "isync.log.chk"),
    ] {
        let fixes = nmea_fixes(&gpsd_log(log));
        let ours = our_positions(&fixes);
        let theirs = gpsd_positions(chk);
        assert!(ours.len() > 10, "{log}: {}", ours.len());
        let missing: Vec<_> = theirs.difference(&ours).collect();
        // gpsd reports an epoch when the next one begins, so the log's final epoch never reaches its .chk file.
        let last = our_positions(&fixes[fixes.len() - 1..]);
        let extra: Vec<_> = ours.difference(&theirs).filter(|p| !last.contains(p)).collect();
        assert!(
            missing.is_empty() && extra.is_empty(),
            "{log}: missing {missing:?} extra {extra:?}"
        );
    }
}

#[test]
fn isync_epochs_merge_gga_rmc_gst_into_one_fix() {
    let fixes = nmea_fixes(&gpsd_log("isync.log"));
    let f = fixes
        .iter()
        .find(|f| f.utc_time == Some(13.0 * 3600.0 + 15.0 * 60.0 + 19.0))
        .unwrap();
    assert_eq!(f.gga_quality, Some(2));
    assert_eq!(f.satellites_used, Some(12));
    assert_eq!(f.utc_date, Some((2016, 2, 3)));
    assert_eq!(f.lat_sigma, Some(0.7));
    assert_eq!(f.lon_sigma, Some(0.49));
    assert!((f.speed.unwrap() - 0.048 * novatel::fix::KNOT).abs() < 1e-6);
    // One fix per epoch, never two.
    let times: Vec<_> = fixes.iter().filter_map(|f| f.utc_time).collect();
    let distinct: BTreeSet<u64> = times.iter().map(|t| (t * 1000.0) as u64).collect();
    assert_eq!(times.len(), distinct.len());
}

#[test]
fn ublox_multi_constellation_nmea_decodes_without_errors_in_used_sentences() {
    let (frames, _) = frames(&gpsd_log("ublox-zed-f9p-nmea.log"));
    let mut errors = Vec::new();
    let mut gga = 0;
    for f in &frames {
        match decode_frame(f) {
            Ok(Message::Nmea(NmeaMessage::Gga(_))) => gga += 1,
            Ok(_) => {}
            Err(e) => errors.push(e),
        }
    }
    assert!(gga >= 29, "{gga}");
    assert!(errors.is_empty(), "{errors:?}");
}

#[test]
fn oem3_capture_frames_with_xor_and_prompts() {
    let (frames, stats) = frames(&data("rtklib/oem3_20090410.gps"));
    assert!(stats.frames(FrameKind::Oem3Binary) >= 5, "{stats:?}");
    assert!(frames.iter().any(|f| matches!(f, Frame::Prompt(p) if p == "Com1")));
    match &frames[1] {
        Frame::Oem3Binary { message_id, message } => {
            assert_eq!(*message_id, 32);
            assert_eq!(message.len(), 912);
        }
        other => panic!("{other:?}"),
    }
}

fn chunked(bytes: &[u8], sizes: &[usize]) -> (Vec<Frame>, FramerStats) {
    let mut f = Framer::new();
    let mut out = Vec::new();
    let mut at = 0;
    let mut i = 0;
    while at < bytes.len() {
        let n = sizes[i % sizes.len()].min(bytes.len() - at);
        out.extend(f.feed(&bytes[at..at + n]));
        at += n;
        i += 1;
    }
    out.extend(f.finish());
    (out, f.stats().clone())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn captures_in_random_chunks_decode_identically(sizes in prop::collection::vec(1usize..700, 1..40)) {
        let mut all = Vec::new();
        for name in ["gavlab/ParsingData.GPS", "gavlab/OneEach.GPS", "novatel_edie/BESTUTMBIN.GPS", "rtklib/oem3_20090410.gps"] {
            all.push(data(name));
        }
        all.push(gpsd_log("isync.log"));
        for bytes in all {
            let whole = frames(&bytes);
            let split = chunked(&bytes, &sizes);
            prop_assert_eq!(&whole.0, &split.0);
            prop_assert_eq!(&whole.1, &split.1);
        }
    }
}

/// The INSPVAX of an INS still aligning, as a ProPak6 logs it: status INS_ALIGNING, position type NONE, the
/// placeholder latitude -90, zero sigmas.
fn aligning_inspvax(week: u16, milliseconds: u32) -> Vec<u8> {
    use novatel::enums::{InsStatus, PositionType};
    use novatel::inspva::{InsMotion, InsPvaX};
    let ins = InsPvaX {
        status: InsStatus::INS_ALIGNING,
        position_type: PositionType::NONE,
        lat: -90.0,
        lon: 0.0,
        height_msl: 0.0,
        undulation: 0.0,
        motion: InsMotion {
            north_velocity: 0.0,
            east_velocity: 0.0,
            up_velocity: 0.0,
            roll: 0.0,
            pitch: 0.0,
            azimuth: 0.0,
        },
        sigmas: [0.0; 9],
        extended_status: 0,
        time_since_update: 0,
    };
    let header = encode::log_header(InsPvaX::ID, LogFormat::Binary, week, milliseconds);
    encode::binary_log(&header, &ins.to_binary())
}

/// The fixes of a byte stream, through the framer, the decoder and the assembler.
fn oem_fixes(bytes: &[u8]) -> Vec<Fix> {
    let (frames, stats) = frames(bytes);
    assert_eq!(stats.rejects(), 0, "{stats:?}");
    let mut assembler = FixAssembler::new();
    let mut fixes = vec![];
    for (i, frame) in frames.iter().enumerate() {
        if let Ok(message) = decode_frame(frame) {
            fixes.extend(assembler.push(&message, i as f64 * 0.01));
        }
    }
    fixes.extend(assembler.finish());
    fixes
}

#[test]
fn an_aligning_ins_logged_before_bestpos_does_not_hide_its_fix() {
    // The OEMV session's binary logs, and the same with an aligning INS's INSPVAX written before BESTPOS in every
    // epoch.
    let (capture, _) = frames(&data("gavlab/ParsingData.GPS"));
    let (mut plain, mut with_ins) = (vec![], vec![]);
    for frame in &capture {
        let Frame::Binary { header, body } = frame else {
            continue;
        };
        if header.message_id == Some(BestPos::ID) {
            with_ins.extend(aligning_inspvax(header.week, header.milliseconds));
        }
        let bytes = encode::binary_log(header, body);
        plain.extend_from_slice(&bytes);
        with_ins.extend(bytes);
    }
    // The session logged one epoch's BESTPOS twice: 84 logs, 83 epochs.
    let mut bestpos = bestpos_of(&capture);
    bestpos.dedup_by_key(|(h, _)| (h.week, h.milliseconds));
    assert_eq!(bestpos.len(), 83);
    let expected: Vec<(f64, f64)> = bestpos.iter().map(|(_, p)| (p.lat, p.lon)).collect();
    let positions = |fixes: &[Fix]| -> Vec<(f64, f64)> {
        fixes
            .iter()
            .filter(|f| f.valid)
            .filter_map(|f| Some((f.lat?, f.lon?)))
            .collect()
    };
    let plain_fixes = oem_fixes(&plain);
    assert_eq!(
        positions(&plain_fixes),
        expected,
        "every epoch of the capture has a fix"
    );
    let ins_fixes = oem_fixes(&with_ins);
    assert_eq!(ins_fixes.len(), 83, "one fix per epoch");
    assert_eq!(positions(&ins_fixes), expected, "BESTPOS's fix in every epoch");
    for (fix, (_, p)) in ins_fixes.iter().zip(&bestpos) {
        assert_eq!(fix.position_type, Some(p.position_type));
        assert_eq!(fix.solution_status, Some(p.solution_status));
        assert_eq!(fix.lat_sigma, Some(novatel::fields::decimal_f64(p.lat_sigma)));
    }
}
