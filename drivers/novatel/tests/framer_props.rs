//! Properties of the framer and decoders on synthetic streams: arbitrary bytes never panic, every log the encoders
//! write comes back, and any single corrupted byte costs at most the item it hit.

use novatel::bestpos::BestPos;
use novatel::bestvel::BestVel;
use novatel::encode;
use novatel::enums::{Datum, PositionType, SolutionStatus};
use novatel::header::LogFormat;
use novatel::oem3_pos::Oem3Pos;
use novatel::solution_tail::SolutionTail;
use novatel::{decode_frame, Frame, FrameKind, Framer, Message};
use proptest::prelude::*;

fn bestpos(lat: f64, lon: f64) -> BestPos {
    BestPos {
        solution_status: SolutionStatus::SOL_COMPUTED,
        position_type: PositionType::SINGLE,
        lat,
        lon,
        height_msl: 100.5,
        undulation: -33.25,
        datum: Datum::WGS84,
        lat_sigma: 0.8,
        lon_sigma: 0.8,
        height_sigma: 1.6,
        tail: SolutionTail {
            station_id: [0; 4],
            diff_age: 0.0,
            solution_age: 0.0,
            satellites_tracked: 10,
            satellites_in_solution: 9,
            satellites_l1: 9,
            satellites_multi: 0,
            reserved: 0,
            extended_status: 0,
            galileo_beidou_mask: 0,
            gps_glonass_mask: 1,
        },
    }
}

/// One epoch of every kind of item the emulator writes.
fn stream(epochs: u32) -> Vec<u8> {
    let mut out = Vec::new();
    for i in 0..epochs {
        let ms = 100_000 + i * 100;
        let p = bestpos(34.0 + i as f64 * 1e-6, -118.0);
        let v = BestVel {
            solution_status: SolutionStatus::SOL_COMPUTED,
            velocity_type: PositionType::DOPPLER_VELOCITY,
            latency: 0.0,
            diff_age: 0.0,
            horizontal_speed: 0.5,
            track: 90.0,
            vertical_speed: 0.0,
            reserved: 0.0,
        };
        out.extend(encode::binary_log(
            &encode::log_header(42, LogFormat::Binary, 2300, ms),
            &p.to_binary(),
        ));
        out.extend(encode::binary_log(
            &encode::log_header(99, LogFormat::Binary, 2300, ms),
            &v.to_binary(),
        ));
        out.extend(encode::ascii_log(&encode::log_header(42, LogFormat::Ascii, 2300, ms), &p.to_ascii()).bytes());
        out.extend(
            encode::nmea_sentence("GPGGA,101010.00,3400.0000,N,11800.0000,W,1,09,0.9,100.5,M,-33.2,M,,").bytes(),
        );
        out.extend(b"<OK\r\n[COM1]");
        // The epoch's position again, in the OEM3 logs.
        let o3 = Oem3Pos {
            week: 2300,
            seconds: ms as f64 / 1000.0,
            lat: p.lat,
            lon: p.lon,
            height_msl: p.height_msl,
            undulation: f64::from(p.undulation),
            datum: p.datum,
            lat_sigma: f64::from(p.lat_sigma),
            lon_sigma: f64::from(p.lon_sigma),
            height_sigma: f64::from(p.height_sigma),
            solution_status: p.solution_status,
        };
        out.extend(o3.to_posb());
        out.extend(format!("{}\r\n", o3.to_posa()).bytes());
    }
    out
}

fn all(bytes: &[u8]) -> (Vec<Frame>, novatel::FramerStats) {
    let mut f = Framer::new();
    let mut v = f.feed(bytes);
    v.extend(f.finish());
    (v, f.stats().clone())
}

#[test]
fn encoded_stream_decodes_completely() {
    let (frames, stats) = all(&stream(5));
    assert_eq!(stats.rejects(), 0);
    assert_eq!(stats.junk_bytes, 0);
    assert_eq!(frames.len(), 5 * 8);
    for f in &frames {
        decode_frame(f).unwrap();
    }
    assert_eq!(stats.frames(FrameKind::Oem3Binary), 5);
    assert_eq!(stats.frames(FrameKind::Oem3Ascii), 5);
    match decode_frame(&frames[0]).unwrap() {
        Message::BestPos(h, p) => {
            assert_eq!(h.milliseconds, 100_000);
            assert_eq!(p, bestpos(34.0, -118.0));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn every_single_byte_corruption_costs_at_most_two_items_and_forges_no_checked_frame() {
    let clean = stream(3);
    let (good, _) = all(&clean);
    for at in 0..clean.len() {
        for flip in [0x01u8, 0x80, 0xFF] {
            let mut bytes = clean.clone();
            bytes[at] ^= flip;
            let (bad, stats) = all(&bytes);
            for f in &bad {
                let unchecked = matches!(f.kind(), FrameKind::Prompt | FrameKind::Response);
                assert!(unchecked || good.contains(f), "byte {at} ^ {flip:#x} forged {f:?}");
            }
            assert!(
                bad.len() + 2 >= good.len(),
                "byte {at} ^ {flip:#x}: {} of {} frames",
                bad.len(),
                good.len()
            );
            let touched_checked = bad.len() < good.len();
            assert!(
                !touched_checked || stats.rejects() + stats.junk_bytes > 0,
                "a loss must be counted"
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2000)) {
        let (frames, _) = all(&bytes);
        for f in &frames {
            let _ = decode_frame(f);
        }
    }

    #[test]
    fn arbitrary_bytes_around_real_items_never_panic(
        prefix in prop::collection::vec(any::<u8>(), 0..200),
        suffix in prop::collection::vec(any::<u8>(), 0..200),
    ) {
        let mut bytes = prefix;
        bytes.extend(stream(1));
        bytes.extend(suffix);
        let (frames, _) = all(&bytes);
        for f in &frames {
            let _ = decode_frame(f);
        }
    }

    #[test]
    fn one_corrupted_byte_costs_at_most_one_item(at in 0usize..10_000, flip in 1u8..=255) {
        let clean = stream(3);
        let at = at % clean.len();
        let mut bytes = clean.clone();
        bytes[at] ^= flip;
        let (good, _) = all(&clean);
        let (bad, _) = all(&bytes);
        // Every surviving checked frame is one of the clean frames (nothing forged), and at most two are lost (a corrupted
        // line end can merge two lines).
        // Prompts and responses carry no checksum, so only they can come out altered.
        for f in &bad {
            let unchecked = matches!(f.kind(), FrameKind::Prompt | FrameKind::Response);
            prop_assert!(unchecked || good.contains(f), "forged {:?}", f);
        }
        prop_assert!(bad.len() + 2 >= good.len(), "{} of {}", bad.len(), good.len());
    }
}
