//! Properties of the stream decoder over generated streams: round trip, single-byte corruption, chunking, junk.

use gyro_adc::{Command, Decoder, Event, Flags, Identity, Reply, SampleFrame, MAX_FRAME_LEN, MAX_LINE_LEN};
use proptest::prelude::*;

fn reply() -> impl Strategy<Value = Reply> {
    prop_oneof![
        Just(Reply::Ok),
        "[a-z][a-z ]{0,30}[a-z]".prop_map(Reply::Err),
        (
            "[A-Za-z][A-Za-z0-9 _-]{0,30}[A-Za-z0-9]",
            1u8..=16,
            1u32..=10_000,
            1u8..=8
        )
            .prop_map(|(model, bits, vref_mv, channels)| Reply::Identity(Identity {
                model,
                bits,
                vref_mv,
                channels
            })),
    ]
}

fn samples() -> impl Strategy<Value = Vec<u16>> {
    prop::collection::vec(any::<u16>(), 1..=8)
}

/// Frames with consecutive sequence numbers from a random start, some followed by a reply line.
fn stream() -> impl Strategy<Value = (Vec<SampleFrame>, Vec<Option<Reply>>)> {
    (
        any::<u8>(),
        any::<u32>(),
        prop::collection::vec((0u8..4, samples(), prop::option::weighted(0.2, reply())), 3..40),
    )
        .prop_map(|(seq0, t0, items)| {
            let mut frames = Vec::new();
            let mut replies = Vec::new();
            for (i, (flags, samples, reply)) in items.into_iter().enumerate() {
                let seq = seq0.wrapping_add(i as u8);
                let t = t0.wrapping_add(i as u32 * 10_000);
                frames.push(SampleFrame::new(seq, Flags(flags), t, &samples).unwrap());
                replies.push(reply);
            }
            (frames, replies)
        })
}

fn wire(frames: &[SampleFrame], replies: &[Option<Reply>]) -> Vec<u8> {
    let mut out = Vec::new();
    for (f, r) in frames.iter().zip(replies) {
        f.encode_into(&mut out);
        if let Some(r) = r {
            out.extend(r.to_bytes());
        }
    }
    out
}

fn decoded_frames(events: &[Event]) -> Vec<SampleFrame> {
    events
        .iter()
        .filter_map(|e| match e {
            Event::Frame { frame, .. } => Some(*frame),
            _ => None,
        })
        .collect()
}

proptest! {
    #[test]
    fn round_trip((frames, replies) in stream()) {
        let mut d = Decoder::new();
        let events = d.feed(&wire(&frames, &replies));
        let mut expected = Vec::new();
        for (f, r) in frames.iter().zip(&replies) {
            expected.push(Event::Frame { frame: *f, lost_before: 0 });
            if let Some(r) = r {
                expected.push(Event::Reply(r.clone()));
            }
        }
        prop_assert_eq!(events, expected);
        let s = d.stats();
        prop_assert_eq!(s.frames, frames.len() as u64);
        prop_assert_eq!((s.rejects(), s.junk_bytes, s.lost_frames), (0, 0, 0));
        prop_assert_eq!(d.buffered(), 0);
    }

    #[test]
    fn single_corrupted_byte_loses_one_frame_then_recovers(
        (frames, _) in stream(),
        pick in any::<prop::sample::Index>(),
        byte in any::<prop::sample::Index>(),
        flip in 1u8..=255,
    ) {
        // Corrupt any byte of any frame but the first and the last (a gap shows only between two good frames).
        let victim = 1 + pick.index(frames.len() - 2);
        let mut bytes = Vec::new();
        let mut at = 0;
        for (i, f) in frames.iter().enumerate() {
            if i == victim {
                at = bytes.len() + byte.index(f.wire_len());
            }
            f.encode_into(&mut bytes);
        }
        bytes[at] ^= flip;
        let mut d = Decoder::new();
        let events = d.feed(&bytes);
        let mut expected = frames.clone();
        expected.remove(victim);
        prop_assert_eq!(decoded_frames(&events), expected);
        let s = d.stats();
        prop_assert_eq!(s.lost_frames, 1);
        prop_assert!(s.rejected_frames + s.junk_bytes + s.bad_lines >= 1);
        // The victim's successor reports the gap.
        let gap = events.iter().find_map(|e| match e {
            Event::Frame { frame, lost_before } if frame.seq == frames[victim + 1].seq => Some(*lost_before),
            _ => None,
        });
        prop_assert_eq!(gap, Some(1));
    }

    #[test]
    fn random_chunking_decodes_identically(
        (frames, replies) in stream(),
        junk in prop::collection::vec(any::<u8>(), 0..40),
        cuts in prop::collection::vec(1usize..30, 1..200),
    ) {
        let mut bytes = junk;
        bytes.extend(wire(&frames, &replies));
        let mut whole = Decoder::new();
        let all_at_once = whole.feed(&bytes);
        let mut chunked = Decoder::new();
        let mut events = Vec::new();
        let mut rest = &bytes[..];
        for cut in cuts.iter().cycle() {
            if rest.is_empty() {
                break;
            }
            let (head, tail) = rest.split_at((*cut).min(rest.len()));
            chunked.push(head, &mut events);
            rest = tail;
        }
        prop_assert_eq!(events, all_at_once);
        prop_assert_eq!(chunked.stats(), whole.stats());
    }

    #[test]
    fn text_heavy_noise_decodes_identically_in_any_chunking(
        pieces in prop::collection::vec(prop_oneof![
            "[A-Za-z ,]{0,120}".prop_map(String::into_bytes),
            Just(b"\r\n".to_vec()),
            Just(vec![0xA5]),
            Just(vec![0xA5, 0x5A]),
            samples().prop_map(|s| SampleFrame::new(0, Flags(0), 0, &s).unwrap().to_bytes()),
        ], 0..30),
        step in 1usize..40,
    ) {
        let bytes: Vec<u8> = pieces.concat();
        let mut whole = Decoder::new();
        let expected = whole.feed(&bytes);
        let mut chunked = Decoder::new();
        let mut events = Vec::new();
        for chunk in bytes.chunks(step) {
            chunked.push(chunk, &mut events);
        }
        prop_assert_eq!(events, expected);
        prop_assert_eq!(chunked.stats(), whole.stats());
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_stay_bounded(chunks in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..64), 0..50)) {
        let mut d = Decoder::new();
        let mut events = Vec::new();
        for c in &chunks {
            d.push(c, &mut events);
            prop_assert!(d.buffered() <= MAX_FRAME_LEN.max(MAX_LINE_LEN + 2));
        }
    }

    #[test]
    fn commands_round_trip(cmd in prop_oneof![
        Just(Command::Identify), Just(Command::Start), Just(Command::Stop),
        any::<u16>().prop_map(Command::SetRate), any::<u8>().prop_map(Command::SetChannels),
    ]) {
        let bytes = cmd.to_bytes();
        prop_assert!(bytes.ends_with(b"\r\n"));
        let text = std::str::from_utf8(&bytes[..bytes.len() - 2]).unwrap();
        prop_assert_eq!(Command::parse(text), Ok(cmd));
    }

    #[test]
    fn replies_round_trip(r in reply()) {
        let bytes = r.to_bytes();
        let text = std::str::from_utf8(&bytes[..bytes.len() - 2]).unwrap();
        prop_assert_eq!(Reply::parse(text), Ok(r));
    }
}
