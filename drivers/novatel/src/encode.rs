//! Writing whole frames, for the emulator's side: binary logs with a correct header and CRC, ASCII logs with their
//! CRC, NMEA sentences with their checksum.

use crate::crc32::crc32;
use crate::header::{LogFormat, LogHeader};

/// A binary log: the 28-byte header (length fields filled in from `body`), the body, the CRC.
pub fn binary_log(header: &LogHeader, body: &[u8]) -> Vec<u8> {
    let len = u16::try_from(body.len()).unwrap_or(u16::MAX);
    let mut out = header.to_binary(len).to_vec();
    out.extend_from_slice(&body[..len as usize]);
    let crc = crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// An ASCII log line `#HEADER;BODY*crc` with CR LF.
pub fn ascii_log(header: &LogHeader, body: &str) -> String {
    let inner = format!("{};{}", header.to_ascii(), body);
    format!("#{inner}*{:08x}\r\n", crc32(inner.as_bytes()))
}

/// An abbreviated ASCII log as a receiver prints it: header line, then the body on one `<     ` line.
pub fn abbreviated_log(header: &LogHeader, ascii_body: &str) -> String {
    let head = header.to_ascii();
    let mut fields = head.split(',');
    let name = fields.next().map(|n| &n[..n.len().saturating_sub(1)]).unwrap_or("");
    let rest: Vec<&str> = fields.collect();
    format!(
        "<{name} {}\r\n<     {}\r\n",
        rest.join(" "),
        ascii_body.replace(',', " ")
    )
}

/// The header to use for a log of `message_id` in `format` at GPS `week` and `milliseconds`.
pub fn log_header(message_id: u16, format: LogFormat, week: u16, milliseconds: u32) -> LogHeader {
    LogHeader::new(message_id, format, week, milliseconds)
}

/// An NMEA sentence from its body (between `$` and `*`), checksummed, with CR LF.
pub fn nmea_sentence(body: &str) -> String {
    format!("{}\r\n", crate::nmea_sentences::with_checksum(body))
}
