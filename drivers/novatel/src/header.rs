//! The OEM4+ log header, one struct for its three spellings: the 28-byte binary header (length taken from the
//! header itself), the 10-field ASCII header, and the space-separated abbreviated ASCII header.

use crate::enums::{port_address, port_name, TimeStatus};
use crate::fields::{split_fields, AsciiFields, BinReader, DecodeError};

/// Sync bytes of an OEM4+ binary log with the long header.
pub const SYNC_LONG: [u8; 3] = [0xAA, 0x44, 0x12];
/// Sync bytes of an OEM4+ binary log with the short (12-byte) header.
pub const SYNC_SHORT: [u8; 3] = [0xAA, 0x44, 0x13];
/// Length of the long binary header this crate writes; readers take the length from byte 3.
pub const LONG_HEADER_LEN: usize = 28;
/// Length of the short binary header.
pub const SHORT_HEADER_LEN: usize = 12;

/// Message IDs and names this crate knows (OEM4+).
pub const MESSAGES: &[(u16, &str)] = &[
    (1, "LOG"),
    (8, "IONUTC"),
    (37, "VERSION"),
    (41, "RAWEPHEM"),
    (42, "BESTPOS"),
    (43, "RANGE"),
    (47, "PSRPOS"),
    (48, "SATVIS"),
    (83, "TRACKSTAT"),
    (99, "BESTVEL"),
    (100, "PSRVEL"),
    (101, "TIME"),
    (140, "RANGECMP"),
    (241, "BESTXYZ"),
    (243, "PSRXYZ"),
    (264, "INSCOV"),
    (507, "INSPVA"),
    (508, "INSPVAS"),
    (726, "BESTUTM"),
    (812, "CORRIMUDATA"),
    (861, "NMEATALKER"),
    (1163, "PSRDOP2"),
    (1335, "HEADING2"),
    (1429, "BESTGNSSPOS"),
    (1430, "BESTGNSSVEL"),
    (1465, "INSPVAX"),
];

/// The name of a message ID, if known.
pub fn message_name(id: u16) -> Option<&'static str> {
    MESSAGES.iter().find(|(i, _)| *i == id).map(|(_, n)| *n)
}

/// The ID of a message name, if known.
pub fn message_id(name: &str) -> Option<u16> {
    MESSAGES.iter().find(|(_, n)| *n == name).map(|(i, _)| *i)
}

/// How a log travelled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LogFormat {
    Binary,
    Ascii,
    Abbreviated,
}

/// An OEM4+ log header in whichever spelling it came. Fields the short binary header lacks are zero.
#[derive(Clone, Debug, PartialEq)]
pub struct LogHeader {
    /// Message name without the format suffix (`BESTPOS`), or `MSG<id>` for a binary log of unknown ID.
    pub name: String,
    /// Message ID: from the binary header, or looked up by name (None for an ASCII log this crate does not know).
    pub message_id: Option<u16>,
    pub format: LogFormat,
    /// The log answers a command (binary: bit 7 of the message type; ASCII: the name ends in `R`).
    pub response: bool,
    /// Port address byte (COM1 = 0x20; see [`crate::enums::port_address`]).
    pub port: u8,
    pub sequence: u16,
    /// Receiver idle time in units of 0.5 % (binary byte 12; ASCII prints the percentage).
    pub idle_time: u8,
    pub time_status: TimeStatus,
    /// GPS reference week (full week number; 0 while the time is unknown).
    pub week: u16,
    /// Milliseconds of the GPS week.
    pub milliseconds: u32,
    pub receiver_status: u32,
    /// Opaque per-message value (binary bytes 24-25; ASCII's 4-hex field).
    pub reserved: u16,
    pub software_version: u16,
    /// The binary header was the 12-byte short form.
    pub short_header: bool,
}

impl LogHeader {
    /// A header for a log this program writes (the emulator's side).
    pub fn new(message_id: u16, format: LogFormat, week: u16, milliseconds: u32) -> Self {
        LogHeader {
            name: message_name(message_id)
                .map(str::to_string)
                .unwrap_or_else(|| format!("MSG{message_id}")),
            message_id: Some(message_id),
            format,
            response: false,
            port: 0x20,
            sequence: 0,
            idle_time: 160,
            time_status: TimeStatus::FINESTEERING,
            week,
            milliseconds,
            receiver_status: 0,
            reserved: 0,
            software_version: 0,
            short_header: false,
        }
    }

    /// Seconds of the GPS week.
    pub fn seconds(&self) -> f64 {
        self.milliseconds as f64 / 1000.0
    }

    /// Parse a binary header (long or short) at the start of `frame`; returns the header and its length.
    pub fn from_binary(frame: &[u8]) -> Result<(LogHeader, usize), DecodeError> {
        let r = BinReader::new("header", frame, SHORT_HEADER_LEN)?;
        if frame[..3] == SYNC_SHORT {
            let id = r.u16(4)?;
            let header = LogHeader {
                week: r.u16(6)?,
                milliseconds: r.u32(8)?,
                port: 0,
                idle_time: 0,
                time_status: TimeStatus(0),
                short_header: true,
                ..LogHeader::new(id, LogFormat::Binary, 0, 0)
            };
            return Ok((header, SHORT_HEADER_LEN));
        }
        if frame[..3] != SYNC_LONG {
            return Err(DecodeError::Header("no OEM4 sync".into()));
        }
        let len = r.u8(3)? as usize;
        if len < LONG_HEADER_LEN {
            return Err(DecodeError::Header(format!("header length {len} below 28")));
        }
        let r = BinReader::new("header", frame, len)?;
        let id = r.u16(4)?;
        let msg_type = r.u8(6)?;
        let format = match (msg_type >> 5) & 0x03 {
            0 => LogFormat::Binary,
            1 => LogFormat::Ascii,
            _ => LogFormat::Abbreviated,
        };
        let header = LogHeader {
            response: msg_type & 0x80 != 0,
            port: r.u8(7)?,
            sequence: r.u16(10)?,
            idle_time: r.u8(12)?,
            time_status: TimeStatus(r.u8(13)?),
            receiver_status: r.u32(20)?,
            reserved: r.u16(24)?,
            software_version: r.u16(26)?,
            ..LogHeader::new(id, format, r.u16(14)?, r.u32(16)?)
        };
        Ok((header, len))
    }

    /// The 28-byte long binary header for a body of `body_len` bytes.
    pub fn to_binary(&self, body_len: u16) -> [u8; LONG_HEADER_LEN] {
        let mut h = [0u8; LONG_HEADER_LEN];
        h[..3].copy_from_slice(&SYNC_LONG);
        h[3] = LONG_HEADER_LEN as u8;
        h[4..6].copy_from_slice(&self.message_id.unwrap_or(0).to_le_bytes());
        h[6] = if self.response { 0x80 } else { 0 };
        h[7] = self.port;
        h[8..10].copy_from_slice(&body_len.to_le_bytes());
        h[10..12].copy_from_slice(&self.sequence.to_le_bytes());
        h[12] = self.idle_time;
        h[13] = self.time_status.0;
        h[14..16].copy_from_slice(&self.week.to_le_bytes());
        h[16..20].copy_from_slice(&self.milliseconds.to_le_bytes());
        h[20..24].copy_from_slice(&self.receiver_status.to_le_bytes());
        h[24..26].copy_from_slice(&self.reserved.to_le_bytes());
        h[26..28].copy_from_slice(&self.software_version.to_le_bytes());
        h
    }

    /// Parse the ASCII header text between `#` and `;` (`BESTPOSA,COM1,0,65.0,FINESTEERING,...`).
    pub fn from_ascii(text: &str) -> Result<LogHeader, DecodeError> {
        Self::from_fields(split_fields(text, ','), LogFormat::Ascii)
    }

    /// Parse an abbreviated ASCII header line without its `<` (`BESTPOS COM1 0 65.5 FINESTEERING ...`).
    pub fn from_abbreviated(text: &str) -> Result<LogHeader, DecodeError> {
        Self::from_fields(split_fields(text, ' '), LogFormat::Abbreviated)
    }

    fn from_fields(fields: Vec<&str>, format: LogFormat) -> Result<LogHeader, DecodeError> {
        let f = AsciiFields::new("header", fields, 10)?;
        let full = f.str(0)?;
        let (name, response) = match format {
            LogFormat::Abbreviated => (full, false),
            _ => match full.as_bytes().last() {
                Some(b'A') => (&full[..full.len() - 1], false),
                Some(b'R') => (&full[..full.len() - 1], true),
                _ => return Err(DecodeError::Header(format!("log name {full:?} has no A/R suffix"))),
            },
        };
        if name.is_empty() || !name.bytes().all(|b| b.is_ascii_alphanumeric()) {
            return Err(DecodeError::Header(format!("log name {full:?}")));
        }
        let port = port_address(f.str(1)?).ok_or_else(|| DecodeError::Header(format!("port {:?}", f.str(1))))?;
        let idle: f64 = f.parse(3)?;
        let time_status = TimeStatus::from_word(f.str(4)?).ok_or_else(|| DecodeError::Header("time status".into()))?;
        let seconds: f64 = f.parse(6)?;
        if !(0.0..=604_800.0).contains(&seconds) || !(0.0..=127.5).contains(&idle) {
            return Err(DecodeError::Header("seconds or idle out of range".into()));
        }
        Ok(LogHeader {
            name: name.to_string(),
            message_id: message_id(name),
            format,
            response,
            port,
            sequence: f.parse(2)?,
            idle_time: (idle * 2.0).round() as u8,
            time_status,
            week: f.parse(5)?,
            milliseconds: (seconds * 1000.0).round() as u32,
            receiver_status: f.hex_u32(7)?,
            reserved: u16::from_str_radix(f.str(8)?, 16).map_err(|_| DecodeError::Header("reserved field".into()))?,
            software_version: f.parse(9)?,
            short_header: false,
        })
    }

    /// The ASCII header text between `#` and `;`.
    pub fn to_ascii(&self) -> String {
        format!(
            "{}{},{},{},{:.1},{},{},{:.3},{:08x},{:04x},{}",
            self.name,
            if self.response { 'R' } else { 'A' },
            port_name(self.port),
            self.sequence,
            self.idle_time as f64 / 2.0,
            self.time_status,
            self.week,
            self.seconds(),
            self.receiver_status,
            self.reserved,
            self.software_version
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_header_round_trips() {
        let text = "BESTPOSA,COM1_30,0,65.0,FINESTEERING,1687,419234.000,00000000,6145,3153";
        let h = LogHeader::from_ascii(text).unwrap();
        assert_eq!(h.name, "BESTPOS");
        assert_eq!(h.message_id, Some(42));
        assert_eq!(h.port, 0x3E);
        assert_eq!(h.idle_time, 130);
        assert_eq!(h.milliseconds, 419_234_000);
        assert_eq!(h.reserved, 0x6145);
        assert_eq!(h.to_ascii(), text);
    }

    #[test]
    fn binary_header_round_trips() {
        let h = LogHeader::from_ascii("BESTVELA,COM1,0,62.5,FINESTEERING,1687,419959.000,00000000,827b,3153").unwrap();
        let bytes = h.to_binary(44);
        let (back, len) = LogHeader::from_binary(&bytes).unwrap();
        assert_eq!(len, 28);
        assert_eq!(
            back,
            LogHeader {
                format: LogFormat::Binary,
                ..h
            }
        );
    }

    #[test]
    fn response_suffix_is_recognised() {
        let h = LogHeader::from_ascii("SENDR,COM1_30,0,127.5,UNKNOWN,0,0.000,00000000,ffff,0").unwrap();
        assert!(h.response);
        assert_eq!(h.name, "SEND");
    }
}
