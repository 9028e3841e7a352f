//! The frame decoder against corruption, junk and arbitrary chunking.

use p2os::command::Command;
use p2os::packet::{encode_frame, Decoder, DecoderStats, Frame, MAX_PAYLOAD};
use p2os::{ConfigPacket, Identity, SonarReading, StandardSip};
use proptest::prelude::*;

fn decode_chunks<'a>(chunks: impl IntoIterator<Item = &'a [u8]>) -> (Vec<Frame>, DecoderStats) {
    let mut d = Decoder::new();
    let mut out = Vec::new();
    for c in chunks {
        d.push(c);
        while let Some(f) = d.next_frame() {
            out.push(f);
        }
    }
    (out, d.stats())
}

fn sample_frames() -> Vec<Vec<u8>> {
    let sip = StandardSip {
        x: 0x1234,
        th: -300,
        left_vel: 250,
        sonar: (0..8)
            .map(|disc| SonarReading {
                disc,
                range: 1000 + u16::from(disc),
            })
            .collect(),
        ..StandardSip::default()
    };
    let config = ConfigPacket {
        robot_type: Some("Pioneer".into()),
        subtype: Some("p2at".into()),
        serial_number: Some("x".into()),
        four_motors: Some(0),
        rot_vel_top: Some(300),
        ..ConfigPacket::default()
    };
    vec![
        Command::Enable(true).encode(),
        Command::Sync0.encode(),
        Command::Vel2 { left: -5, right: 7 }.encode(),
        sip.encode().unwrap(),
        Identity::new("AMRISim", "Pioneer", "p2at").encode().unwrap(),
        config.encode().unwrap(),
    ]
}

#[test]
fn every_single_byte_corruption_is_rejected_and_the_next_frame_recovered() {
    let next = Command::Vel(123).encode();
    let next_frame = Frame::new(11, [0x3B, 123, 0]);
    let mut cases = 0;
    for frame in sample_frames() {
        for pos in 0..frame.len() {
            for value in 0..=255u8 {
                if value == frame[pos] {
                    continue;
                }
                let mut stream = frame.clone();
                stream[pos] = value;
                stream.extend(&next);
                // A count byte corrupted upwards makes the decoder wait for that many bytes before it can reject;
                // on a live link the following traffic provides them.
                stream.extend(std::iter::repeat_n(0u8, 200));
                let (frames, _) = decode_chunks([&stream[..]]);
                assert_eq!(
                    frames,
                    vec![next_frame.clone()],
                    "frame {frame:02X?} byte {pos} set to {value:02X}"
                );
                cases += 1;
            }
        }
    }
    assert!(cases > 30_000, "{cases} cases");
}

fn frame_strategy() -> impl Strategy<Value = Frame> {
    (any::<u8>(), proptest::collection::vec(any::<u8>(), 0..=MAX_PAYLOAD)).prop_map(|(k, p)| Frame::new(k, p))
}

/// A stream of frames with junk between them; the junk holds no 0xFA, so the frames are exactly what must come out.
fn clean_stream() -> impl Strategy<Value = (Vec<u8>, Vec<Frame>)> {
    proptest::collection::vec((frame_strategy(), proptest::collection::vec(0u8..0xFA, 0..20)), 1..12).prop_map(
        |parts| {
            let mut bytes = Vec::new();
            let mut frames = Vec::new();
            for (f, junk) in parts {
                bytes.extend(junk);
                bytes.extend(f.encode().unwrap());
                frames.push(f);
            }
            (bytes, frames)
        },
    )
}

fn chunked(bytes: &[u8], sizes: &[usize]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut rest = bytes;
    let mut i = 0;
    while !rest.is_empty() {
        let n = sizes[i % sizes.len()].min(rest.len());
        out.push(rest[..n].to_vec());
        rest = &rest[n..];
        i += 1;
    }
    out
}

proptest! {
    #[test]
    fn random_chunking_decodes_identically((bytes, frames) in clean_stream(), sizes in proptest::collection::vec(1usize..40, 1..10)) {
        let (whole, whole_stats) = decode_chunks([&bytes[..]]);
        prop_assert_eq!(&whole, &frames);
        let chunks = chunked(&bytes, &sizes);
        let (split, split_stats) = decode_chunks(chunks.iter().map(|c| &c[..]));
        prop_assert_eq!(split, frames);
        prop_assert_eq!(split_stats, whole_stats);
    }

    #[test]
    fn arbitrary_bytes_decode_the_same_in_any_chunking(bytes in proptest::collection::vec(prop_oneof![Just(0xFAu8), Just(0xFB), any::<u8>()], 0..600), sizes in proptest::collection::vec(1usize..40, 1..10)) {
        let (whole, whole_stats) = decode_chunks([&bytes[..]]);
        let chunks = chunked(&bytes, &sizes);
        let (split, split_stats) = decode_chunks(chunks.iter().map(|c| &c[..]));
        prop_assert_eq!(split, whole);
        prop_assert_eq!(split_stats, whole_stats);
    }

    #[test]
    fn a_corrupted_random_frame_is_never_delivered(f in frame_strategy(), pos in any::<prop::sample::Index>(), flip in 1u8..=255) {
        let mut bytes = f.encode().unwrap();
        let i = pos.index(bytes.len());
        bytes[i] ^= flip;
        let next = Frame::new(0x32, vec![9; 20]);
        bytes.extend(next.encode().unwrap());
        bytes.extend(std::iter::repeat_n(0u8, 200));
        let (frames, stats) = decode_chunks([&bytes[..]]);
        prop_assert!(!frames.contains(&f));
        prop_assert_eq!(frames.last(), Some(&next));
        prop_assert!(stats.rejects() + stats.skipped_bytes > 0);
    }
}

#[test]
fn bad_checksums_and_counts_are_counted_and_the_stream_continues() {
    let good = encode_frame(0x32, &[1, 2, 3]).unwrap();
    let mut bad = good.clone();
    *bad.last_mut().unwrap() ^= 1;
    let mut stream = Vec::new();
    for _ in 0..5 {
        stream.extend(&bad);
        stream.extend([0xFA, 0xFB, 0x02]); // count below the minimum
        stream.extend(&good);
    }
    let (frames, stats) = decode_chunks([&stream[..]]);
    assert_eq!(frames.len(), 5);
    assert_eq!(stats.bad_checksum, 5);
    assert_eq!(stats.bad_count, 5);
    assert_eq!(stats.frames, 5);
    assert_eq!(stats.skipped_bytes, 5 * (bad.len() as u64 + 3));
}
