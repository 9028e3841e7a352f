//! Reading and writing the two encodings of a log body: little-endian binary at fixed offsets, and comma-separated
//! ASCII fields (space-separated in abbreviated ASCII). Every read is bounds-checked so no input can panic.

use crate::enums::{Datum, InsStatus, PositionType, SolutionStatus};

/// A binary `float` field as the number the receiver meant: the f64 nearest to the shortest decimal that reads back
/// as `x`. A float32 carries about seven significant digits; widening it bit for bit instead would hand on digits
/// the receiver never had (a sigma of 0.8 m as 0.800000011920929), and they would show in every figure built on it.
pub fn decimal_f64(x: f32) -> f64 {
    if !x.is_finite() {
        return f64::from(x);
    }
    // `Display` for f32 writes the shortest decimal that reads back as the same f32; 48 bytes hold any of them.
    let mut text = [0u8; 48];
    let mut cursor = std::io::Cursor::new(&mut text[..]);
    if std::io::Write::write_fmt(&mut cursor, format_args!("{x}")).is_err() {
        return f64::from(x);
    }
    let written = cursor.position() as usize;
    std::str::from_utf8(&text[..written])
        .ok()
        .and_then(|decimal| decimal.parse().ok())
        .unwrap_or(f64::from(x))
}

/// Why a frame that passed its checksum could not be decoded into a typed log.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("{message}: body is {got} bytes, expected at least {want}")]
    ShortBody {
        message: &'static str,
        got: usize,
        want: usize,
    },
    #[error("{message}: {got} fields, expected {want}")]
    FieldCount {
        message: &'static str,
        got: usize,
        want: usize,
    },
    #[error("{message}: field {index} ({field:?}) is not valid")]
    BadField {
        message: &'static str,
        index: usize,
        field: String,
    },
    #[error("malformed header: {0}")]
    Header(String),
    #[error("NMEA {sentence}: {reason}")]
    Nmea { sentence: String, reason: String },
}

/// Bounds-checked little-endian reader over a binary log body.
pub struct BinReader<'a> {
    message: &'static str,
    buf: &'a [u8],
}

impl<'a> BinReader<'a> {
    /// A reader that first checks the body holds at least `want` bytes.
    pub fn new(message: &'static str, buf: &'a [u8], want: usize) -> Result<Self, DecodeError> {
        if buf.len() < want {
            return Err(DecodeError::ShortBody {
                message,
                got: buf.len(),
                want,
            });
        }
        Ok(BinReader { message, buf })
    }

    fn bytes<const N: usize>(&self, at: usize) -> Result<[u8; N], DecodeError> {
        let end = at.saturating_add(N);
        self.buf
            .get(at..end)
            .and_then(|s| s.try_into().ok())
            .ok_or(DecodeError::ShortBody {
                message: self.message,
                got: self.buf.len(),
                want: end,
            })
    }
    /// Read at a byte offset.
    pub fn u8(&self, at: usize) -> Result<u8, DecodeError> {
        Ok(self.bytes::<1>(at)?[0])
    }
    /// Read at a byte offset.
    pub fn u16(&self, at: usize) -> Result<u16, DecodeError> {
        Ok(u16::from_le_bytes(self.bytes(at)?))
    }
    /// Read at a byte offset.
    pub fn u32(&self, at: usize) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.bytes(at)?))
    }
    /// Read at a byte offset.
    pub fn i32(&self, at: usize) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.bytes(at)?))
    }
    /// Read at a byte offset.
    pub fn f32(&self, at: usize) -> Result<f32, DecodeError> {
        Ok(f32::from_le_bytes(self.bytes(at)?))
    }
    /// Read at a byte offset.
    pub fn f64(&self, at: usize) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.bytes(at)?))
    }
    /// Read four raw bytes at a byte offset.
    pub fn array4(&self, at: usize) -> Result<[u8; 4], DecodeError> {
        self.bytes(at)
    }
}

/// Little-endian writer for a binary log body.
#[derive(Default)]
pub struct BinWriter {
    pub buf: Vec<u8>,
}

impl BinWriter {
    /// Append little-endian.
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }
    /// Append little-endian.
    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Append little-endian.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Append little-endian.
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Append little-endian.
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Append little-endian.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Append raw bytes.
    pub fn bytes(&mut self, v: &[u8]) -> &mut Self {
        self.buf.extend_from_slice(v);
        self
    }
}

/// Split an ASCII body at `sep`, keeping quoted strings (which may contain the separator) whole. Runs of spaces
/// count as one separator when `sep` is a space (abbreviated ASCII pads with spaces).
pub fn split_fields(text: &str, sep: char) -> Vec<&str> {
    let mut out = Vec::new();
    let mut start = 0;
    let mut quoted = false;
    for (i, c) in text.char_indices() {
        if c == '"' {
            quoted = !quoted;
        } else if c == sep && !quoted {
            out.push(&text[start..i]);
            start = i + 1;
        }
    }
    out.push(&text[start..]);
    if sep == ' ' {
        out.retain(|f| !f.is_empty());
    }
    out
}

/// Typed access to the fields of one ASCII body.
pub struct AsciiFields<'a> {
    message: &'static str,
    fields: Vec<&'a str>,
}

impl<'a> AsciiFields<'a> {
    /// Check there are at least `want` fields (receivers may append fields in later firmware).
    pub fn new(message: &'static str, fields: Vec<&'a str>, want: usize) -> Result<Self, DecodeError> {
        if fields.len() < want {
            return Err(DecodeError::FieldCount {
                message,
                got: fields.len(),
                want,
            });
        }
        Ok(AsciiFields { message, fields })
    }

    fn bad(&self, index: usize) -> DecodeError {
        DecodeError::BadField {
            message: self.message,
            index,
            field: self.fields.get(index).unwrap_or(&"").to_string(),
        }
    }
    /// Field `i` as text.
    pub fn str(&self, i: usize) -> Result<&'a str, DecodeError> {
        self.fields.get(i).copied().ok_or_else(|| self.bad(i))
    }
    /// Field `i` parsed.
    pub fn parse<T: std::str::FromStr>(&self, i: usize) -> Result<T, DecodeError> {
        self.str(i)?.trim().parse().map_err(|_| self.bad(i))
    }
    /// Field `i` as hexadecimal.
    pub fn hex_u8(&self, i: usize) -> Result<u8, DecodeError> {
        u8::from_str_radix(self.str(i)?, 16).map_err(|_| self.bad(i))
    }
    /// Field `i` as hexadecimal.
    pub fn hex_u32(&self, i: usize) -> Result<u32, DecodeError> {
        u32::from_str_radix(self.str(i)?, 16).map_err(|_| self.bad(i))
    }
    /// A quoted string field, quotes removed.
    pub fn quoted(&self, i: usize) -> Result<&'a str, DecodeError> {
        let s = self.str(i)?;
        s.strip_prefix('"')
            .and_then(|s| s.strip_suffix('"'))
            .ok_or_else(|| self.bad(i))
    }
    /// Field `i` as a solution status word.
    pub fn solution_status(&self, i: usize) -> Result<SolutionStatus, DecodeError> {
        SolutionStatus::from_word(self.str(i)?).ok_or_else(|| self.bad(i))
    }
    /// Field `i` as a position type word.
    pub fn position_type(&self, i: usize) -> Result<PositionType, DecodeError> {
        PositionType::from_word(self.str(i)?).ok_or_else(|| self.bad(i))
    }
    /// Field `i` as a datum word.
    pub fn datum(&self, i: usize) -> Result<Datum, DecodeError> {
        Datum::from_word(self.str(i)?).ok_or_else(|| self.bad(i))
    }
    /// Field `i` as an INS status word.
    pub fn ins_status(&self, i: usize) -> Result<InsStatus, DecodeError> {
        InsStatus::from_word(self.str(i)?).ok_or_else(|| self.bad(i))
    }
}

/// A 4-byte station ID as ASCII prints it: up to the first NUL.
pub fn station_id_text(raw: &[u8; 4]) -> String {
    let end = raw.iter().position(|b| *b == 0).unwrap_or(4);
    String::from_utf8_lossy(&raw[..end]).into_owned()
}

/// A station ID string as its 4 binary bytes (NUL padded, cut at 4).
pub fn station_id_bytes(text: &str) -> [u8; 4] {
    let mut out = [0u8; 4];
    for (o, b) in out.iter_mut().zip(text.bytes()) {
        *o = b;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_commas_stay_in_one_field() {
        assert_eq!(split_fields(r#"1,"a,b",3"#, ','), vec!["1", "\"a,b\"", "3"]);
        assert_eq!(split_fields("  SOL  SINGLE 1 ", ' '), vec!["SOL", "SINGLE", "1"]);
    }

    #[test]
    fn short_body_is_an_error_not_a_panic() {
        let r = BinReader::new("X", &[1, 2, 3], 2).unwrap();
        assert!(r.u32(0).is_err());
        assert!(r.u8(usize::MAX).is_err());
        assert!(BinReader::new("X", &[1], 2).is_err());
    }

    #[test]
    fn float_fields_read_as_the_decimals_they_hold() {
        assert_eq!(f64::from(0.8f32), 0.800000011920929);
        assert_eq!(decimal_f64(0.8), 0.8);
        assert_eq!(decimal_f64(-17.3), -17.3);
        assert_eq!(decimal_f64(0.0), 0.0);
        assert_eq!(decimal_f64(1.0e-7), 1.0e-7);
        assert_eq!(decimal_f64(f32::MAX), 3.4028235e38);
        assert_eq!(decimal_f64(f32::MIN_POSITIVE), 1.1754944e-38);
        assert!(decimal_f64(f32::NAN).is_nan());
        assert_eq!(decimal_f64(f32::INFINITY), f64::INFINITY);
    }

    proptest::proptest! {
        #[test]
        fn the_decimal_reads_back_as_the_same_float(bits in proptest::prelude::any::<u32>()) {
            let x = f32::from_bits(bits);
            if x.is_finite() {
                proptest::prop_assert_eq!(decimal_f64(x) as f32, x);
            }
        }
    }
}
