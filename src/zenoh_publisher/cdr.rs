//! A CDR writer for the few fixed ROS 2 messages locd publishes: OMG CDR (XCDR1) in little endian, as ROS 2's
//! default serialization writes it. Every primitive is aligned to its own size counted from the end of the 4-byte
//! encapsulation header; a string is its byte length with the terminating NUL (u32), the bytes and the NUL; a
//! sequence is its element count (u32) and the elements; a fixed array is its elements alone.
//!
//! Written by hand rather than with a serde-based CDR crate: five messages of doubles, strings and two sequences
//! take less code than deriving serde for each of their ROS types.

/// Representation identifier CDR_LE and two zero option bytes.
const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// One message being written.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        CdrWriter::new()
    }
}

impl CdrWriter {
    pub fn new() -> CdrWriter {
        let mut buf = Vec::with_capacity(512);
        buf.extend_from_slice(&ENCAPSULATION_CDR_LE);
        CdrWriter { buf }
    }

    /// The message with its encapsulation header.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, size: usize) {
        let body = self.buf.len() - ENCAPSULATION_CDR_LE.len();
        let pad = (size - body % size) % size;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }

    pub fn i8(&mut self, v: i8) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A fixed-size array of doubles (no length on the wire).
    pub fn f64_array(&mut self, values: &[f64]) -> &mut Self {
        for &v in values {
            self.f64(v);
        }
        self
    }

    /// A string; a NUL inside it would end it early for a C reader, so it is written up to the first one.
    pub fn string(&mut self, s: &str) -> &mut Self {
        let bytes = s.as_bytes();
        let bytes = &bytes[..bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len())];
        self.u32(sequence_length(bytes.len() + 1));
        self.buf.extend_from_slice(bytes);
        self.buf.push(0);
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
}
