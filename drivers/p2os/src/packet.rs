//! Framing: `FA FB`, a count byte, the body (command or packet type, then payload), the checksum high byte first.
//!
//! [`Decoder`] is the receive side for both directions. It hunts for the header through any junk, waits for frames
//! split across reads, verifies the checksum and silently skips (and counts) anything that is not a valid frame,
//! so bad input never ends a stream. On a rejected frame it resumes hunting one byte after the rejected header, so a
//! corrupted count byte cannot swallow the valid frames that follow.

use crate::checksum::checksum;

/// The two header bytes, the same in both directions.
pub const HEADER: [u8; 2] = [0xFA, 0xFB];
/// Largest count byte a robot accepts (it silently ignores larger packets).
pub const MAX_COUNT: usize = 200;
/// Smallest count byte: a bare command/type byte and the checksum.
pub const MIN_COUNT: usize = 3;
/// Largest payload after the command/type byte.
pub const MAX_PAYLOAD: usize = MAX_COUNT - MIN_COUNT;
/// Largest frame on the wire, header to checksum.
pub const MAX_FRAME_LEN: usize = MAX_COUNT + 3;

/// How long a frame may stall mid-way before the receiver gives up on it (ARIA's value).
pub const STALL_TIMEOUT: std::time::Duration = std::time::Duration::from_millis(100);

/// One packet without its framing: the command number (client to robot) or packet type (robot to client) and the
/// bytes that follow it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    pub kind: u8,
    pub payload: Vec<u8>,
}

/// A packet that cannot be put on the wire.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    #[error("payload of {len} bytes exceeds the P2OS limit of {MAX_PAYLOAD}")]
    TooLong { len: usize },
    #[error("a string field contains a NUL byte, which would end it early on the wire")]
    NulInString,
    #[error("{what} does not fit its wire field")]
    OutOfRange { what: &'static str },
}

impl Frame {
    pub fn new(kind: u8, payload: impl Into<Vec<u8>>) -> Self {
        Frame {
            kind,
            payload: payload.into(),
        }
    }

    /// The frame's bytes on the wire.
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        encode_frame(self.kind, &self.payload)
    }
}

/// Frames `kind` and `payload` for the wire: header, count, body, checksum.
pub fn encode_frame(kind: u8, payload: &[u8]) -> Result<Vec<u8>, EncodeError> {
    if payload.len() > MAX_PAYLOAD {
        return Err(EncodeError::TooLong { len: payload.len() });
    }
    let mut out = Vec::with_capacity(payload.len() + 6);
    out.extend_from_slice(&HEADER);
    out.push((payload.len() + MIN_COUNT) as u8);
    out.push(kind);
    out.extend_from_slice(payload);
    let sum = checksum(&out[3..]);
    out.extend_from_slice(&sum.to_be_bytes());
    Ok(out)
}

/// What a [`Decoder`] has seen since it was created.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecoderStats {
    /// Valid frames delivered.
    pub frames: u64,
    /// Headers whose frame failed the checksum.
    pub bad_checksum: u64,
    /// Headers followed by an impossible count byte (below 3 or above 200).
    pub bad_count: u64,
    /// Partial frames given up on after the line went quiet ([`Decoder::abandon_partial`]).
    pub stalled: u64,
    /// Bytes discarded: junk between frames plus the bytes of rejected frames.
    pub skipped_bytes: u64,
}

impl DecoderStats {
    /// Frames rejected for any reason.
    pub fn rejects(&self) -> u64 {
        self.bad_checksum + self.bad_count + self.stalled
    }
}

/// Incremental frame decoder: [`push`](Decoder::push) bytes as they arrive, then call
/// [`next_frame`](Decoder::next_frame) until it returns `None`.
#[derive(Clone, Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    start: usize,
    stats: DecoderStats,
    /// When [`Decoder::push_at`] last received bytes.
    last_input: Option<crate::Time>,
}

impl Decoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The next valid frame in the bytes pushed so far, or `None` if more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Frame> {
        loop {
            let avail = &self.buf[self.start..];
            let Some(at) = avail.iter().position(|&b| b == HEADER[0]) else {
                self.skip(avail.len());
                return None;
            };
            self.skip(at);
            let avail = &self.buf[self.start..];
            if avail.len() < 3 {
                if avail.len() == 2 && avail[1] != HEADER[1] {
                    self.skip(1);
                    continue;
                }
                return None;
            }
            if avail[1] != HEADER[1] {
                self.skip(1);
                continue;
            }
            let count = usize::from(avail[2]);
            if !(MIN_COUNT..=MAX_COUNT).contains(&count) {
                self.stats.bad_count += 1;
                self.skip(1);
                continue;
            }
            let len = count + 3;
            if avail.len() < len {
                return None;
            }
            let body = &avail[3..len - 2];
            let sent = u16::from_be_bytes([avail[len - 2], avail[len - 1]]);
            if checksum(body) != sent {
                self.stats.bad_checksum += 1;
                self.skip(1);
                continue;
            }
            let frame = Frame::new(body[0], &body[1..]);
            self.start += len;
            self.stats.frames += 1;
            return Some(frame);
        }
    }

    fn skip(&mut self, n: usize) {
        self.start += n;
        self.stats.skipped_bytes += n as u64;
    }

    /// Bytes held that are not yet part of a delivered frame (a partial frame, at most [`MAX_FRAME_LEN`] - 1 after
    /// `next_frame` returned `None`).
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Gives up on a partial frame after the line went quiet mid-frame (ARIA waits 100 ms): its header counts as
    /// rejected and hunting resumes one byte later, so complete frames held behind a corrupted, too-large count byte
    /// come out now instead of when later traffic fills the bogus length. Call [`next_frame`](Decoder::next_frame)
    /// afterwards.
    pub fn abandon_partial(&mut self) {
        let avail = &self.buf[self.start..];
        if avail.is_empty() {
            return;
        }
        if avail.len() >= 3 && avail[..2] == HEADER {
            self.stats.stalled += 1;
        }
        self.skip(1);
    }

    /// Appends bytes that arrived at `now`, the way every reader of a live line (or a recording of one) should: when
    /// the line had been quiet for [`STALL_TIMEOUT`] before them, the partial frames held are given up first (as
    /// [`Decoder::flush_stalled`]) and the complete frames that were behind them are returned; they arrived by the
    /// previous push and come before the frames these bytes complete, which [`Decoder::next_frame`] then yields.
    pub fn push_at(&mut self, bytes: &[u8], now: crate::Time) -> Vec<Frame> {
        let stalled = match self.last_input {
            Some(last) if now.saturating_sub(last) >= STALL_TIMEOUT => self.flush_stalled(),
            _ => Vec::new(),
        };
        self.last_input = Some(now);
        self.push(bytes);
        stalled
    }

    /// The line went quiet for [`STALL_TIMEOUT`] with bytes held: gives up on every partial frame among them and
    /// returns the complete frames that were behind them. Nothing is held afterwards.
    pub fn flush_stalled(&mut self) -> Vec<Frame> {
        let mut frames = Vec::new();
        while self.buffered() > 0 {
            self.abandon_partial();
            frames.extend(std::iter::from_fn(|| self.next_frame()));
        }
        frames
    }

    /// Drops every byte held (a partial frame, or the start of one); counted as skipped bytes.
    pub fn discard_partial(&mut self) {
        let n = self.buffered();
        self.skip(n);
    }

    pub fn stats(&self) -> DecoderStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode_all(d: &mut Decoder, bytes: &[u8]) -> Vec<Frame> {
        d.push(bytes);
        std::iter::from_fn(|| d.next_frame()).collect()
    }

    #[test]
    fn encodes_the_manuals_enable_example() {
        let bytes = encode_frame(0x04, &[0x3B, 0x01, 0x00]).unwrap();
        assert_eq!(bytes, [0xFA, 0xFB, 0x06, 0x04, 0x3B, 0x01, 0x00, 0x05, 0x3B]);
    }

    #[test]
    fn smallest_frame_is_six_bytes() {
        assert_eq!(encode_frame(0, &[]).unwrap(), [0xFA, 0xFB, 0x03, 0x00, 0x00, 0x00]);
    }

    #[test]
    fn refuses_oversize_payloads() {
        assert!(encode_frame(0x32, &[0; MAX_PAYLOAD]).is_ok());
        assert_eq!(
            encode_frame(0x32, &[0; MAX_PAYLOAD + 1]),
            Err(EncodeError::TooLong { len: MAX_PAYLOAD + 1 })
        );
    }

    #[test]
    fn hunts_through_junk_including_false_headers() {
        let mut d = Decoder::new();
        let mut stream = b"WMS2\r".to_vec();
        stream.extend_from_slice(&[0xFA, 0x00, 0xFA, 0xFA, 0xFB, 0xFF]); // FA FB with count 255
        stream.extend(encode_frame(0, &[]).unwrap());
        let frames = decode_all(&mut d, &stream);
        assert_eq!(frames, vec![Frame::new(0, [])]);
        assert_eq!(d.stats().bad_count, 1);
        assert_eq!(d.stats().frames, 1);
        assert_eq!(d.stats().skipped_bytes, 5 + 6);
        assert_eq!(d.buffered(), 0);
    }

    #[test]
    fn waits_for_split_frames() {
        let bytes = encode_frame(0x04, &[0x3B, 0x01, 0x00]).unwrap();
        let mut d = Decoder::new();
        for (i, b) in bytes.iter().enumerate() {
            let got = decode_all(&mut d, &[*b]);
            if i + 1 < bytes.len() {
                assert!(got.is_empty(), "frame before its last byte");
            } else {
                assert_eq!(got, vec![Frame::new(4, [0x3B, 1, 0])]);
            }
        }
    }

    #[test]
    fn a_long_bogus_count_does_not_hide_the_next_frame() {
        // A header whose count claims 200 bytes, then two valid frames and padding: the decoder must rescan.
        let mut stream = vec![0xFA, 0xFB, 200, 0x32];
        let a = encode_frame(0x32, &[1, 2, 3]).unwrap();
        let b = encode_frame(0x90, &[0; 8]).unwrap();
        stream.extend(&a);
        stream.extend(&b);
        stream.extend(std::iter::repeat_n(0u8, 200));
        let mut d = Decoder::new();
        let frames = decode_all(&mut d, &stream);
        assert_eq!(frames, vec![Frame::new(0x32, [1, 2, 3]), Frame::new(0x90, [0; 8])]);
        assert_eq!(d.stats().bad_checksum, 1);
    }

    #[test]
    fn abandon_partial_recovers_frames_behind_a_bogus_count() {
        let mut stream = vec![0xFA, 0xFB, 200, 0x32];
        stream.extend(encode_frame(0x32, &[1, 2, 3]).unwrap());
        stream.extend(&encode_frame(0x90, &[0; 8]).unwrap()[..5]); // a frame still arriving
        let mut d = Decoder::new();
        assert_eq!(decode_all(&mut d, &stream), vec![]);
        d.abandon_partial();
        assert_eq!(decode_all(&mut d, &[]), vec![Frame::new(0x32, [1, 2, 3])]);
        assert_eq!(d.stats().stalled, 1);
        assert_eq!(d.buffered(), 5, "the frame still arriving is kept");
        assert_eq!(
            decode_all(&mut d, &encode_frame(0x90, &[0; 8]).unwrap()[5..]),
            vec![Frame::new(0x90, [0; 8])]
        );
    }

    #[test]
    fn discard_partial_drops_a_stalled_frame() {
        let mut d = Decoder::new();
        d.push(&[0xFA, 0xFB, 10, 1, 2]);
        assert_eq!(d.next_frame(), None);
        assert_eq!(d.buffered(), 5);
        d.discard_partial();
        assert_eq!(d.buffered(), 0);
        assert_eq!(
            decode_all(&mut d, &encode_frame(7, &[]).unwrap()),
            vec![Frame::new(7, [])]
        );
    }
}
