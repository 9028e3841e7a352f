//! The host's stream decoder: binary sample frames and ASCII reply lines, interleaved on one byte stream.

use crate::command::Reply;
use crate::frame::{FrameError, SampleFrame, SYNC};

/// The longest reply line accepted, terminator excluded. The longest defined reply (`ID` with a 32-character model)
/// is well under it; anything longer is not a reply.
pub const MAX_LINE_LEN: usize = 80;

/// What the decoder found in the stream.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Event {
    /// A frame whose CRC checked. `lost_before` is how many frames the sequence numbers say went missing between
    /// the previous accepted frame and this one (0 for the first frame after [`Decoder::forget_sequence`]).
    Frame { frame: SampleFrame, lost_before: u32 },
    /// A reply line.
    Reply(Reply),
    /// A terminated text line that is no reply (unknown or malformed), or a line longer than [`MAX_LINE_LEN`] (then
    /// truncated to it). Handed out so the driver can log it; it is also counted. Printable bytes cut short by a
    /// byte no line contains are not a line (they are the debris of a rejected frame, mostly) and count as junk.
    BadLine(String),
}

/// Counters since the decoder was made.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecoderStats {
    /// Frames accepted.
    pub frames: u64,
    /// Candidate frames (a sync pattern) rejected for a bad channel count or CRC.
    pub rejected_frames: u64,
    /// Frames the sequence numbers show missing.
    pub lost_frames: u64,
    /// Accepted frames with the board's overrun flag set.
    pub overruns: u64,
    /// Reply lines parsed.
    pub replies: u64,
    /// Terminated or overlong text lines that were not replies.
    pub bad_lines: u64,
    /// Bytes skipped while hunting: neither a frame candidate nor a terminated line.
    pub junk_bytes: u64,
}

impl DecoderStats {
    /// Everything rejected: frame candidates and bad lines.
    pub fn rejects(&self) -> u64 {
        self.rejected_frames + self.bad_lines
    }
}

/// Separates frames from reply lines, checks frames, tracks sequence gaps. Never fails: whatever it cannot use it
/// skips and counts, and it resumes with the next byte that can start a frame or a line.
///
/// Its buffer never holds more than one incomplete frame or line, whatever it is fed.
#[derive(Clone, Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    last_seq: Option<u8>,
    /// Inside a line that grew past the bound: skip printable bytes until it ends.
    discarding_line: bool,
    stats: DecoderStats,
}

enum Step {
    /// Consume this many bytes and look again.
    Consume(usize),
    /// The buffer starts with something incomplete: wait for more bytes.
    Wait,
}

fn starts_line(b: u8) -> bool {
    b.is_ascii_alphabetic()
}

fn continues_line(b: u8) -> bool {
    (0x20..=0x7E).contains(&b) || b == b'\r'
}

impl Decoder {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// The next frame starts a new sequence: call this when sending `START` (the board restarts at 0) or after a
    /// reconnect, so the jump is not counted as lost frames.
    pub fn forget_sequence(&mut self) {
        self.last_seq = None;
    }

    /// Bytes held back waiting for the rest of a frame or line.
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// Feeds one chunk, as read, in any size; whatever it completes is appended to `out`.
    pub fn push(&mut self, bytes: &[u8], out: &mut Vec<Event>) {
        self.buf.extend_from_slice(bytes);
        let mut pos = 0;
        while pos < self.buf.len() {
            match self.step(pos, out) {
                Step::Consume(n) => pos += n,
                Step::Wait => break,
            }
        }
        self.buf.drain(..pos);
    }

    /// Convenience for tests and tools: feeds one chunk and returns its events.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<Event> {
        let mut out = Vec::new();
        self.push(bytes, &mut out);
        out
    }

    fn step(&mut self, pos: usize, out: &mut Vec<Event>) -> Step {
        let rest = &self.buf[pos..];
        if self.discarding_line {
            return match rest.iter().position(|&b| !continues_line(b)) {
                None => Step::Consume(rest.len()),
                Some(i) => {
                    self.discarding_line = false;
                    // The LF ends the overlong line; any other byte may start a frame, so keep it.
                    Step::Consume(if rest[i] == b'\n' { i + 1 } else { i })
                }
            };
        }
        let first = rest[0];
        if first == SYNC[0] {
            return self.step_frame(pos, out);
        }
        if starts_line(first) {
            return self.step_line(pos, out);
        }
        self.stats.junk_bytes += 1;
        Step::Consume(1)
    }

    fn step_frame(&mut self, pos: usize, out: &mut Vec<Event>) -> Step {
        match SampleFrame::decode(&self.buf[pos..]) {
            Ok((frame, len)) => {
                let lost_before = match self.last_seq {
                    Some(last) => u32::from(frame.seq.wrapping_sub(last).wrapping_sub(1)),
                    None => 0,
                };
                self.last_seq = Some(frame.seq);
                self.stats.frames += 1;
                self.stats.lost_frames += u64::from(lost_before);
                if frame.flags.overrun() {
                    self.stats.overruns += 1;
                }
                out.push(Event::Frame { frame, lost_before });
                Step::Consume(len)
            }
            Err(FrameError::Incomplete { .. }) => Step::Wait,
            Err(FrameError::NoSync) => {
                self.stats.junk_bytes += 1;
                Step::Consume(1)
            }
            Err(FrameError::BadChannelCount(_) | FrameError::BadCrc { .. }) => {
                self.stats.rejected_frames += 1;
                Step::Consume(1)
            }
        }
    }

    fn step_line(&mut self, pos: usize, out: &mut Vec<Event>) -> Step {
        let rest = &self.buf[pos..];
        let end = rest.iter().position(|&b| !continues_line(b));
        match end {
            None if rest.len() > MAX_LINE_LEN + 1 => {
                let shown = String::from_utf8_lossy(&rest[..MAX_LINE_LEN]).into_owned();
                self.stats.bad_lines += 1;
                out.push(Event::BadLine(shown));
                self.discarding_line = true;
                Step::Consume(rest.len())
            }
            None => Step::Wait,
            Some(i) => {
                let terminated = rest[i] == b'\n';
                let content = if i > 0 && rest[i - 1] == b'\r' { i - 1 } else { i };
                if content > MAX_LINE_LEN {
                    // The same verdict as when the bound is passed before the end arrives (chunking must not
                    // matter): one bad line, shown truncated; a terminating LF goes with it.
                    let shown = String::from_utf8_lossy(&rest[..MAX_LINE_LEN]).into_owned();
                    self.stats.bad_lines += 1;
                    out.push(Event::BadLine(shown));
                    return Step::Consume(if terminated { i + 1 } else { i });
                }
                if !terminated {
                    // Cut short by a byte no line contains: debris (of a rejected frame, typically), not a reply.
                    // A frame may start at that byte, so hunt from it.
                    self.stats.junk_bytes += i as u64;
                    return Step::Consume(i);
                }
                let text = String::from_utf8_lossy(&rest[..content]).into_owned();
                match Reply::parse(&text) {
                    Ok(reply) => {
                        self.stats.replies += 1;
                        out.push(Event::Reply(reply));
                    }
                    Err(_) => {
                        self.stats.bad_lines += 1;
                        out.push(Event::BadLine(text));
                    }
                }
                Step::Consume(i + 1)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::command::Identity;
    use crate::frame::Flags;

    fn frame(seq: u8, samples: &[u16]) -> SampleFrame {
        SampleFrame::new(seq, Flags::default(), u32::from(seq) * 10_000, samples).unwrap()
    }

    fn frames_of(events: &[Event]) -> Vec<(u8, u32)> {
        events
            .iter()
            .filter_map(|e| match e {
                Event::Frame { frame, lost_before } => Some((frame.seq, *lost_before)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn frames_and_replies_interleaved() {
        let mut stream = Vec::new();
        stream.extend(frame(0, &[2048]).to_bytes());
        stream.extend(Reply::Ok.to_bytes());
        stream.extend(frame(1, &[2049]).to_bytes());
        stream.extend(
            Reply::Identity(Identity {
                model: "QRS14-ADC".into(),
                bits: 12,
                vref_mv: 5000,
                channels: 2,
            })
            .to_bytes(),
        );
        stream.extend(frame(2, &[2050]).to_bytes());
        let mut d = Decoder::new();
        let events = d.feed(&stream);
        assert_eq!(events.len(), 5);
        assert_eq!(events[1], Event::Reply(Reply::Ok));
        assert!(matches!(&events[3], Event::Reply(Reply::Identity(id)) if id.channels == 2));
        assert_eq!(frames_of(&events), vec![(0, 0), (1, 0), (2, 0)]);
        let s = d.stats();
        assert_eq!(
            (s.frames, s.replies, s.rejects(), s.junk_bytes, s.lost_frames),
            (3, 2, 0, 0, 0)
        );
        assert_eq!(d.buffered(), 0);
    }

    #[test]
    fn sequence_gaps_across_the_wrap_are_lost_frames() {
        let mut d = Decoder::new();
        let mut stream = Vec::new();
        for seq in [253u8, 254, 1, 2, 6] {
            stream.extend(frame(seq, &[1]).to_bytes());
        }
        let events = d.feed(&stream);
        assert_eq!(frames_of(&events), vec![(253, 0), (254, 0), (1, 2), (2, 0), (6, 3)]);
        assert_eq!(d.stats().lost_frames, 5);
        d.forget_sequence();
        let events = d.feed(&frame(0, &[1]).to_bytes());
        assert_eq!(frames_of(&events), vec![(0, 0)]);
        assert_eq!(d.stats().lost_frames, 5);
    }

    #[test]
    fn overrun_flag_is_counted() {
        let mut d = Decoder::new();
        let f = SampleFrame::new(0, Flags::new(true, false), 0, &[1]).unwrap();
        d.feed(&f.to_bytes());
        assert_eq!(d.stats().overruns, 1);
    }

    #[test]
    fn bad_crc_drops_one_byte_and_finds_the_next_frame() {
        let mut bad = frame(0, &[100, 200]).to_bytes();
        bad[9] ^= 0x01;
        let mut stream = bad;
        stream.extend(frame(1, &[300, 400]).to_bytes());
        let mut d = Decoder::new();
        let events = d.feed(&stream);
        assert_eq!(frames_of(&events), vec![(1, 0)]);
        assert_eq!(d.stats().rejected_frames, 1);
    }

    #[test]
    fn waits_for_split_frames_and_lines() {
        let mut stream = frame(9, &[7, 8, 9]).to_bytes();
        stream.extend(b"ERR rate out of range\r\n");
        let mut d = Decoder::new();
        let mut events = Vec::new();
        for b in &stream {
            d.push(std::slice::from_ref(b), &mut events);
        }
        assert_eq!(frames_of(&events), vec![(9, 0)]);
        assert_eq!(events[1], Event::Reply(Reply::Err("rate out of range".into())));
    }

    #[test]
    fn text_cut_by_a_frame_is_junk_and_the_frame_survives() {
        let mut stream = b"OK, half a li".to_vec();
        stream.extend(frame(3, &[5]).to_bytes());
        stream.extend(b"OK\r\n");
        let mut d = Decoder::new();
        let events = d.feed(&stream);
        assert_eq!(frames_of(&events), vec![(3, 0)]);
        assert_eq!(events[1], Event::Reply(Reply::Ok));
        assert_eq!(events.len(), 2);
        assert_eq!((d.stats().bad_lines, d.stats().junk_bytes), (0, 13));
    }

    #[test]
    fn overlong_lines_are_bounded() {
        let mut d = Decoder::new();
        let mut events = Vec::new();
        for _ in 0..100 {
            d.push(&[b'A'; 50], &mut events);
            assert!(d.buffered() <= MAX_LINE_LEN + 2);
        }
        d.push(b"\r\n", &mut events);
        d.push(&frame(0, &[1]).to_bytes(), &mut events);
        d.push(b"OK\r\n", &mut events);
        assert_eq!(events.len(), 3, "{events:?}");
        assert!(matches!(&events[0], Event::BadLine(l) if l.len() == MAX_LINE_LEN));
        assert_eq!(frames_of(&events), vec![(0, 0)]);
        assert_eq!(events[2], Event::Reply(Reply::Ok));
    }

    #[test]
    fn overlong_text_gets_one_verdict_however_it_is_chunked() {
        // Found by the fuzz target: 89 letters ended by a byte no line contains, whole versus in pieces.
        let mut stream = vec![b'a'; 89];
        stream.extend([0xA5, 0x02, 0xD8]);
        let mut whole = Decoder::new();
        let expected = whole.feed(&stream);
        assert_eq!(expected, vec![Event::BadLine("a".repeat(MAX_LINE_LEN))]);
        for step in 1..=31 {
            let mut d = Decoder::new();
            let mut events = Vec::new();
            for chunk in stream.chunks(step) {
                d.push(chunk, &mut events);
            }
            assert_eq!(events, expected, "chunks of {step}");
            assert_eq!(d.stats(), whole.stats(), "chunks of {step}");
        }
    }

    #[test]
    fn a_line_at_the_bound_is_still_a_line() {
        let mut d = Decoder::new();
        let reason = "x".repeat(MAX_LINE_LEN - 4);
        let events = d.feed(format!("ERR {reason}\r\nERR {reason}y\r\n").as_bytes());
        assert_eq!(events[0], Event::Reply(Reply::Err(reason.clone())));
        assert!(matches!(&events[1], Event::BadLine(l) if l.len() == MAX_LINE_LEN));
    }

    #[test]
    fn junk_is_skipped_and_counted() {
        let mut stream = vec![0x00, 0xFF, 0xA5, 0x00, 0x13];
        stream.extend(frame(0, &[1]).to_bytes());
        let mut d = Decoder::new();
        let events = d.feed(&stream);
        assert_eq!(frames_of(&events), vec![(0, 0)]);
        assert_eq!(d.stats().junk_bytes, 5);
    }
}
