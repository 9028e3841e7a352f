//! Decoder throughput on the real captures in `tests/data`: framing (the port demultiplexer) plus typed decoding of
//! every frame, fed in serial-read-sized chunks.
//!
//! `cargo bench -p novatel --bench decode` prints MB/s and frames/s for
//! - binary BESTPOS: the 84 BESTPOSB logs of GAVLab's OEMV session, alone;
//! - the whole binary session (BESTPOS, TRACKSTAT, SATVIS, PSRDOP, BESTVEL, ... as the receiver logged them);
//! - ASCII BESTPOS: the 84 `#BESTPOSA` twins of the same session;
//! - NMEA: gpsd's Telit HE910 (GP talker) and u-blox ZED-F9P (multi-constellation) captures, one frame per sentence.

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use novatel::{decode_frame_ref, encode, Frame, Framer, Message};

/// Bytes per `push`: about what one read of a 115200-baud port returns under load.
const READ_CHUNK: usize = 256;

fn capture(relative: &str) -> Vec<u8> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(relative);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The capture's BESTPOS logs re-framed with the crate's own encoder, and how many there are. The round trip is
/// checked, so the stream is the receiver's bytes.
fn binary_bestpos(session: &[u8]) -> (Vec<u8>, usize) {
    let mut out = Vec::new();
    let mut count = 0;
    for frame in Framer::new().feed(session) {
        if let Frame::Binary { header, body } = &frame {
            if header.name == "BESTPOS" {
                let bytes = encode::binary_log(header, body);
                let again = Framer::new().feed(&bytes);
                assert_eq!(
                    again,
                    vec![frame.clone()],
                    "re-encoded BESTPOS differs from the capture"
                );
                out.extend(bytes);
                count += 1;
            }
        }
    }
    (out, count)
}

/// The lines of a text capture that start with `prefix`, CR LF terminated.
fn lines_starting(text: &[u8], prefix: &str) -> (Vec<u8>, usize) {
    let text = String::from_utf8_lossy(text);
    let lines: Vec<&str> = text.lines().filter(|l| l.starts_with(prefix)).collect();
    let mut out = Vec::new();
    for line in &lines {
        out.extend_from_slice(line.trim_end().as_bytes());
        out.extend_from_slice(b"\r\n");
    }
    (out, lines.len())
}

/// Frames the stream and decodes every frame as the daemon does (NMEA borrowed from the framer's buffer); returns (frames, frames that decoded, BESTPOS among them).
fn framing_and_decoding(stream: &[u8]) -> (usize, usize, usize) {
    let mut framer = Framer::new();
    let (mut frames, mut decoded, mut bestpos) = (0, 0, 0);
    for chunk in stream.chunks(READ_CHUNK) {
        framer.push(black_box(chunk));
        while let Some(frame) = framer.next_frame_ref() {
            frames += 1;
            if let Ok(message) = decode_frame_ref(&frame) {
                decoded += 1;
                bestpos += usize::from(matches!(black_box(&message), Message::BestPos(..)));
            }
        }
    }
    (frames, decoded, bestpos)
}

fn decode(c: &mut Criterion) {
    let session = capture("gavlab/ParsingData.GPS");
    let (session_frames, _, session_bestpos) = framing_and_decoding(&session);
    let (bestpos_bin, bestpos_count) = binary_bestpos(&session);
    assert_eq!(bestpos_count, session_bestpos);
    let (bestpos_ascii, bestpos_ascii_count) = lines_starting(&capture("gavlab/ParsingData.ASC"), "#BESTPOSA");
    let (telit, telit_sentences) = lines_starting(&capture("gpsd/telit-he910.log"), "$");
    let (ublox, ublox_sentences) = lines_starting(&capture("gpsd/ublox-zed-f9p-nmea.log"), "$");

    // (name, stream, frames it holds, BESTPOS it must yield)
    let cases = [
        (
            "binary BESTPOS (OEMV)",
            &bestpos_bin,
            bestpos_count,
            Some(bestpos_count),
        ),
        (
            "binary session, all logs (OEMV)",
            &session,
            session_frames,
            Some(session_bestpos),
        ),
        (
            "ASCII BESTPOS (OEMV)",
            &bestpos_ascii,
            bestpos_ascii_count,
            Some(bestpos_ascii_count),
        ),
        ("NMEA Telit HE910 (GP)", &telit, telit_sentences, None),
        ("NMEA u-blox ZED-F9P (multi-GNSS)", &ublox, ublox_sentences, None),
    ];

    let mut group = c.benchmark_group("novatel");
    for (name, stream, frames, bestpos) in cases {
        let (got_frames, decoded, got_bestpos) = framing_and_decoding(stream);
        assert_eq!(got_frames, frames, "{name}: frames");
        if let Some(bestpos) = bestpos {
            assert_eq!(got_bestpos, bestpos, "{name}: BESTPOS");
        }
        eprintln!("{name}: {} bytes, {frames} frames, {decoded} decoded", stream.len());
        group.throughput(Throughput::ElementsAndBytes {
            elements: frames as u64,
            bytes: stream.len() as u64,
        });
        group.bench_function(name, |b| b.iter(|| framing_and_decoding(stream)));
    }
    group.finish();
}

criterion_group!(benches, decode);
criterion_main!(benches);
