//! A CDR writer for the few fixed ROS 2 messages locd publishes: OMG CDR (XCDR1) in little endian, as ROS 2's
//! default serialization writes it. Every primitive is aligned to its own size counted from the end of the 4-byte
//! encapsulation header; a string is its byte length with the terminating NUL (u32), the bytes and the NUL; a
//! sequence is its element count (u32) and the elements; a fixed array is its elements alone.
//!
//! Written by hand rather than with a serde-based CDR crate: five messages of doubles, strings and two sequences
//! take less code than deriving serde for each of their ROS types.
//!
//! A writer can go on in the storage of the messages it wrote before ([`CdrWriter::reusing`]): the publisher writes
//! each topic's message into the same allocation every tick, once Zenoh has let go of the previous one, instead of
//! allocating and growing a buffer a message.

use bytes::{BufMut, Bytes, BytesMut};
use std::fmt::Write as _;

/// Representation identifier CDR_LE and two zero option bytes.
const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Room a new writer starts with: every message locd publishes but the diagnostics fits.
const INITIAL_CAPACITY: usize = 1024;

/// One message being written.
pub struct CdrWriter {
    buf: BytesMut,
}

impl Default for CdrWriter {
    fn default() -> Self {
        CdrWriter::new()
    }
}

impl CdrWriter {
    pub fn new() -> CdrWriter {
        CdrWriter::reusing(BytesMut::new(), INITIAL_CAPACITY)
    }

    /// A writer in `storage` (what [`CdrWriter::split`] returned for the previous message) with room for `capacity`
    /// bytes. The storage is used again where every message split off it has been dropped; otherwise (Zenoh still
    /// holds one) a new allocation is made, so a message is never written over while someone reads it.
    pub fn reusing(mut storage: BytesMut, capacity: usize) -> CdrWriter {
        storage.clear();
        storage.reserve(capacity.max(ENCAPSULATION_CDR_LE.len()));
        storage.extend_from_slice(&ENCAPSULATION_CDR_LE);
        CdrWriter { buf: storage }
    }

    /// The message with its encapsulation header.
    pub fn finish(self) -> Vec<u8> {
        self.buf.to_vec()
    }

    /// The message with its encapsulation header, and the storage to write the next one in.
    pub fn split(mut self) -> (Bytes, BytesMut) {
        let message = self.buf.split().freeze();
        (message, self.buf)
    }

    fn align(&mut self, size: usize) {
        let body = self.buf.len() - ENCAPSULATION_CDR_LE.len();
        let pad = (size - body % size) % size;
        // Most fields are aligned already; BytesMut's put_bytes would call memset even for no byte.
        if pad > 0 {
            self.buf.extend_from_slice(&[0; 8][..pad]);
        }
    }

    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.put_u8(v);
        self
    }

    pub fn i8(&mut self, v: i8) -> &mut Self {
        self.buf.put_i8(v);
        self
    }

    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.align(2);
        self.buf.put_u16_le(v);
        self
    }

    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.put_u32_le(v);
        self
    }

    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.put_i32_le(v);
        self
    }

    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.put_f64_le(v);
        self
    }

    /// A fixed-size array of doubles (no length on the wire), written in one stretch: the covariances make up most
    /// of what locd publishes.
    pub fn f64_array(&mut self, values: &[f64]) -> &mut Self {
        if values.is_empty() {
            return self;
        }
        self.align(8);
        let start = self.buf.len();
        self.buf.resize(start + 8 * values.len(), 0);
        for (bytes, v) in self.buf[start..].chunks_exact_mut(8).zip(values) {
            bytes.copy_from_slice(&v.to_le_bytes());
        }
        self
    }

    /// A string; a NUL inside it would end it early for a C reader, so it is written up to the first one.
    pub fn string(&mut self, s: &str) -> &mut Self {
        let bytes = s.as_bytes();
        let bytes = &bytes[..bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len())];
        self.u32(sequence_length(bytes.len() + 1));
        self.buf.extend_from_slice(bytes);
        self.buf.put_u8(0);
        self
    }

    /// A string formatted in place (`format_args!`), with no `String` in between; cut at a NUL as [`Self::string`].
    pub fn string_fmt(&mut self, args: std::fmt::Arguments) -> &mut Self {
        self.u32(0);
        let start = self.buf.len();
        // Writing into a BytesMut cannot fail; a Display that errs leaves what it wrote.
        let _ = self.buf.write_fmt(args);
        let end = start
            + self.buf[start..]
                .iter()
                .position(|&b| b == 0)
                .unwrap_or(self.buf.len() - start);
        self.buf.truncate(end);
        self.buf.put_u8(0);
        let length = sequence_length(end - start + 1).to_le_bytes();
        self.buf[start - 4..start].copy_from_slice(&length);
        self
    }

    /// The element count of a sequence, before its elements.
    pub fn sequence_length(&mut self, len: usize) -> &mut Self {
        self.u32(sequence_length(len))
    }
}

/// Lengths beyond u32 cannot be written; nothing locd publishes comes near.
fn sequence_length(len: usize) -> u32 {
    u32::try_from(len).unwrap_or(u32::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_align_from_the_end_of_the_header() {
        let mut w = CdrWriter::new();
        w.u8(7).f64(1.5).i8(-1).u16(0x0102).string("ab").f64(-2.0);
        let bytes = w.finish();
        let mut want = vec![0x00, 0x01, 0x00, 0x00, 7, 0, 0, 0, 0, 0, 0, 0];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        // i8 at body offset 16, the u16 aligned to 18.
        want.extend_from_slice(&[0xff, 0, 0x02, 0x01]);
        // The string's length at 20 (already aligned): 3 with the NUL.
        want.extend_from_slice(&[3, 0, 0, 0, b'a', b'b', 0]);
        // Body offset 27: five bytes of padding to 32.
        want.extend_from_slice(&[0; 5]);
        want.extend_from_slice(&(-2.0f64).to_le_bytes());
        assert_eq!(bytes, want);
    }

    #[test]
    fn a_string_stops_at_a_nul_and_an_empty_one_is_just_its_terminator() {
        let mut w = CdrWriter::new();
        w.string("a\0b").string("");
        assert_eq!(&w.finish()[4..], &[2, 0, 0, 0, b'a', 0, 0, 0, 1, 0, 0, 0, 0]);
    }

    #[test]
    fn a_formatted_string_is_written_as_the_same_string_would_be() {
        let mut direct = CdrWriter::new();
        direct.u8(1).string("rate 12.50 Hz").string("a").string("");
        let mut formatted = CdrWriter::new();
        formatted
            .u8(1)
            .string_fmt(format_args!("rate {:.2} Hz", 12.5))
            .string_fmt(format_args!("{}\0b", "a"))
            .string_fmt(format_args!(""));
        assert_eq!(formatted.finish(), direct.finish());
    }

    #[test]
    fn a_writer_reuses_storage_only_once_the_message_in_it_is_dropped() {
        let mut w = CdrWriter::new();
        w.f64(1.0);
        let (first, storage) = w.split();
        let first_at = first.as_ptr();
        assert_eq!(&first[4..], &[0, 0, 0, 0, 0, 0, 0xf0, 0x3f]);
        drop(first);
        // Nobody holds the first message: the second is written where it was.
        let mut w = CdrWriter::reusing(storage, 1024);
        w.f64(2.0);
        let (second, storage) = w.split();
        assert_eq!(second.as_ptr(), first_at);
        // The second is still held: the third must not be written over it.
        let mut w = CdrWriter::reusing(storage, 1024);
        w.f64(3.0);
        let (third, _) = w.split();
        assert_ne!(third.as_ptr(), second.as_ptr());
        assert_eq!(
            (&second[4..], &third[4..]),
            (&2.0f64.to_le_bytes()[..], &3.0f64.to_le_bytes()[..])
        );
    }
}
