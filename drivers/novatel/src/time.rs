//! TIME (ID 101): receiver clock offset and the UTC time of the header, binary (44 bytes) and ASCII (11 fields).

use crate::enums::{ClockModelStatus, UtcStatus};
use crate::fields::{split_fields, AsciiFields, BinReader, BinWriter, DecodeError};

/// The TIME body.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeLog {
    pub clock_status: ClockModelStatus,
    /// Receiver clock offset from GPS time, seconds.
    pub offset: f64,
    /// 1-sigma of the offset, seconds.
    pub offset_sigma: f64,
    /// GPS time minus UTC, seconds (negative leap seconds, -18 since 2017).
    pub utc_offset: f64,
    pub utc_year: u32,
    pub utc_month: u8,
    pub utc_day: u8,
    pub utc_hour: u8,
    pub utc_minute: u8,
    /// Milliseconds of the UTC minute (may reach 60999 during a leap second).
    pub utc_millisecond: u32,
    pub utc_status: UtcStatus,
}

impl TimeLog {
    /// Message ID.
    pub const ID: u16 = 101;
    /// Message name, without the format suffix.
    pub const NAME: &'static str = "TIME";
    /// Body length in binary, bytes.
    pub const BINARY_LEN: usize = 44;
    /// Number of fields of the ASCII body.
    pub const ASCII_FIELDS: usize = 11;

    /// Decode a binary body (bytes after the header, before the CRC).
    pub fn from_binary(body: &[u8]) -> Result<Self, DecodeError> {
        let r = BinReader::new(Self::NAME, body, Self::BINARY_LEN)?;
        Ok(TimeLog {
            clock_status: ClockModelStatus(r.u32(0)?),
            offset: r.f64(4)?,
            offset_sigma: r.f64(12)?,
            utc_offset: r.f64(20)?,
            utc_year: r.u32(28)?,
            utc_month: r.u8(32)?,
            utc_day: r.u8(33)?,
            utc_hour: r.u8(34)?,
            utc_minute: r.u8(35)?,
            utc_millisecond: r.u32(36)?,
            utc_status: UtcStatus(r.u32(40)?),
        })
    }

    /// The binary body.
    pub fn to_binary(&self) -> Vec<u8> {
        let mut w = BinWriter::default();
        w.u32(self.clock_status.0)
            .f64(self.offset)
            .f64(self.offset_sigma)
            .f64(self.utc_offset)
            .u32(self.utc_year)
            .u8(self.utc_month)
            .u8(self.utc_day)
            .u8(self.utc_hour)
            .u8(self.utc_minute)
            .u32(self.utc_millisecond)
            .u32(self.utc_status.0);
        w.buf
    }

    /// Decode the body text of an ASCII log (`sep` `,`) or of an abbreviated one (`sep` space).
    pub fn from_ascii(body: &str, sep: char) -> Result<Self, DecodeError> {
        let f = AsciiFields::new(Self::NAME, split_fields(body, sep), Self::ASCII_FIELDS)?;
        let clock_status = ClockModelStatus::from_word(f.str(0)?).ok_or_else(|| bad(&f, 0))?;
        let utc_status = UtcStatus::from_word(f.str(10)?).ok_or_else(|| bad(&f, 10))?;
        Ok(TimeLog {
            clock_status,
            offset: f.parse(1)?,
            offset_sigma: f.parse(2)?,
            utc_offset: f.parse(3)?,
            utc_year: f.parse(4)?,
            utc_month: f.parse(5)?,
            utc_day: f.parse(6)?,
            utc_hour: f.parse(7)?,
            utc_minute: f.parse(8)?,
            utc_millisecond: f.parse(9)?,
            utc_status,
        })
    }

    /// The ASCII body text as the receiver prints it.
    pub fn to_ascii(&self) -> String {
        format!(
            "{},{:.9e},{:.9e},{:.11},{},{},{},{},{},{},{}",
            self.clock_status,
            self.offset,
            self.offset_sigma,
            self.utc_offset,
            self.utc_year,
            self.utc_month,
            self.utc_day,
            self.utc_hour,
            self.utc_minute,
            self.utc_millisecond,
            self.utc_status
        )
    }
}

fn bad(f: &AsciiFields<'_>, index: usize) -> DecodeError {
    DecodeError::BadField {
        message: TimeLog::NAME,
        index,
        field: f.str(index).unwrap_or("").to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_body_round_trips() {
        let text = "VALID,1.667187222e-10,9.641617960e-10,-18.00000000000,2017,1,26,23,59,42000,VALID";
        let t = TimeLog::from_ascii(text, ',').unwrap();
        assert_eq!(t.utc_offset, -18.0);
        assert_eq!(t.utc_millisecond, 42000);
        assert_eq!(t.to_ascii(), text);
        assert_eq!(TimeLog::from_binary(&t.to_binary()).unwrap(), t);
    }
}
