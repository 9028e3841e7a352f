//! The one demultiplexing framer for everything that can share a NovAtel port (OEM3 to OEM7): binary logs with the
//! long or short header, ASCII and short-ASCII logs, abbreviated ASCII logs, command responses and prompts, NMEA,
//! and the OEM3 generation's binary and `$POSA`-style logs.
//!
//! Bytes go in with [`Framer::push`] in chunks of any size; [`Framer::next_frame`] hands out checked frames. The
//! framer never fails: junk between frames, bad checksums, truncated lines and impossible lengths are skipped and
//! counted per kind in [`FramerStats`]. Decisions depend only on the bytes, never on how they were chunked, so a
//! stream decodes identically however it is split.
//!
//! Text lines end at CR, LF or CR LF. A text line is abandoned at the first byte that cannot be in text (so a line
//! cut short by a binary log does not swallow it). An abbreviated ASCII log spans a header line and body lines that
//! start with `<` and a space; it is handed out when the next item that is not one of its lines begins (the prompt
//! that follows it, usually), or at [`Framer::finish`].

use crate::crc32::{crc32, xor8};
use crate::header::{LogHeader, SHORT_HEADER_LEN};

/// The kinds of item on a NovAtel port, for counting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FrameKind {
    /// OEM4+ binary log, long (`AA 44 12`) or short (`AA 44 13`) header.
    Binary,
    /// OEM4+ ASCII log `#...;...*crc` or short ASCII `%...`.
    Ascii,
    /// Abbreviated ASCII log (`<NAME port ...` plus `<     ` body lines).
    Abbreviated,
    /// Command response `<OK` / `<ERROR:...`.
    Response,
    /// Command prompt `[COM1]` (OEM4+) or `Com1>` (OEM3).
    Prompt,
    /// NMEA sentence `$GPGGA,...*hh`.
    Nmea,
    /// OEM3 binary log (`AA 44 11`, XOR checksum).
    Oem3Binary,
    /// OEM3 ASCII log (`$POSA,...*hh`).
    Oem3Ascii,
}

impl FrameKind {
    /// Every kind.
    pub const ALL: [FrameKind; 8] = [
        FrameKind::Binary,
        FrameKind::Ascii,
        FrameKind::Abbreviated,
        FrameKind::Response,
        FrameKind::Prompt,
        FrameKind::Nmea,
        FrameKind::Oem3Binary,
        FrameKind::Oem3Ascii,
    ];

    /// Short lower-case name for logs and status reports.
    pub fn name(self) -> &'static str {
        match self {
            FrameKind::Binary => "binary",
            FrameKind::Ascii => "ascii",
            FrameKind::Abbreviated => "abbreviated",
            FrameKind::Response => "response",
            FrameKind::Prompt => "prompt",
            FrameKind::Nmea => "nmea",
            FrameKind::Oem3Binary => "oem3_binary",
            FrameKind::Oem3Ascii => "oem3_ascii",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// A receiver's answer to a command.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Response {
    /// `<OK`, or an ASCII/binary response log whose text is `OK`.
    Ok,
    /// `<ERROR:text`, or a response log with any other text.
    Error(String),
}

/// One checked item from the port.
#[derive(Clone, Debug, PartialEq)]
pub enum Frame {
    /// OEM4+ binary log (CRC checked); `body` excludes header and CRC.
    Binary {
        header: LogHeader,
        body: Vec<u8>,
    },
    /// OEM4+ ASCII log (CRC checked); `body` is the text between `;` and `*`.
    Ascii {
        header: LogHeader,
        body: String,
    },
    /// Abbreviated ASCII log (no checksum exists); `body` holds its body lines without the leading `<`.
    Abbreviated {
        header: LogHeader,
        body: Vec<String>,
    },
    Response(Response),
    /// Prompt text without brackets (`COM1`) or the OEM3 prompt without `>` (`Com1`).
    Prompt(String),
    /// NMEA sentence, checksum checked, from `$` to the checksum digits, without line end.
    Nmea(String),
    /// OEM3 binary message (XOR checked): the whole message, header included.
    Oem3Binary {
        message_id: u32,
        message: Vec<u8>,
    },
    /// OEM3 ASCII log (XOR checked): name such as `POSA` and the text between the first comma and `*`.
    Oem3Ascii {
        name: String,
        fields: String,
    },
}

/// A checked item as [`Framer::next_frame_ref`] hands it out: an NMEA sentence borrowed from the framer's buffer
/// (the commonest item on a port, framed without allocating), any other kind owned.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameRef<'a> {
    /// NMEA sentence, checksum checked, from `$` to the checksum digits, without line end.
    Nmea(&'a str),
    /// Any other kind (never [`Frame::Nmea`]).
    Frame(Frame),
}

impl FrameRef<'_> {
    /// The kind of this frame.
    pub fn kind(&self) -> FrameKind {
        match self {
            FrameRef::Nmea(_) => FrameKind::Nmea,
            FrameRef::Frame(f) => f.kind(),
        }
    }

    /// The owned frame.
    pub fn into_owned(self) -> Frame {
        match self {
            FrameRef::Nmea(s) => Frame::Nmea(s.to_string()),
            FrameRef::Frame(f) => f,
        }
    }
}

impl Frame {
    /// The kind of this frame.
    pub fn kind(&self) -> FrameKind {
        match self {
            Frame::Binary { .. } => FrameKind::Binary,
            Frame::Ascii { .. } => FrameKind::Ascii,
            Frame::Abbreviated { .. } => FrameKind::Abbreviated,
            Frame::Response(_) => FrameKind::Response,
            Frame::Prompt(_) => FrameKind::Prompt,
            Frame::Nmea(_) => FrameKind::Nmea,
            Frame::Oem3Binary { .. } => FrameKind::Oem3Binary,
            Frame::Oem3Ascii { .. } => FrameKind::Oem3Ascii,
        }
    }
}

/// Counters per kind of item, since the framer was made.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FramerStats {
    frames: [u64; 8],
    bad_checksum: [u64; 8],
    malformed: [u64; 8],
    /// Bytes skipped that belonged to no item (line ends between items are not counted).
    pub junk_bytes: u64,
    /// Bytes dropped because the caller pushed more than the buffer bound without taking frames.
    pub overflow_bytes: u64,
    /// Bytes of binary frames that failed their checksum, scanned again for a frame starting inside one (junk and
    /// rejected items found there are counted here, so a bad frame is one reject).
    pub resync_bytes: u64,
}

impl FramerStats {
    /// Frames of this kind handed out.
    pub fn frames(&self, kind: FrameKind) -> u64 {
        self.frames[kind.index()]
    }
    /// Items of this kind whose checksum failed.
    pub fn bad_checksum(&self, kind: FrameKind) -> u64 {
        self.bad_checksum[kind.index()]
    }
    /// Items of this kind that were cut short, too long, or not well formed.
    pub fn malformed(&self, kind: FrameKind) -> u64 {
        self.malformed[kind.index()]
    }
    /// Every rejected item of every kind.
    pub fn rejects(&self) -> u64 {
        self.bad_checksum.iter().sum::<u64>() + self.malformed.iter().sum::<u64>()
    }
    /// Every frame handed out.
    pub fn total_frames(&self) -> u64 {
        self.frames.iter().sum()
    }
}

/// Size limits of the framer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FramerLimits {
    /// Longest binary message (header, body and CRC) accepted; longer lengths are taken as corruption.
    pub max_binary: usize,
    /// Longest text line accepted (NovAtel ASCII logs such as RANGEA can be long).
    pub max_line: usize,
    /// Most bytes held while waiting for the caller to take frames.
    pub max_buffered: usize,
}

impl Default for FramerLimits {
    fn default() -> Self {
        FramerLimits {
            max_binary: 16 * 1024,
            max_line: 16 * 1024,
            max_buffered: 256 * 1024,
        }
    }
}

/// OEM3 ASCII logs that start with `$` like NMEA; told apart by name.
const OEM3_ASCII_LOGS: &[&str] = &[
    "POSA", "PAVA", "PVAA", "SPHA", "VLHA", "DOPA", "CLKA", "TM1A", "UTCA", "SATA", "RTKA", "PRTKA", "RGEA", "ETSA",
    "GGAA",
];

enum Step {
    NeedMore,
    /// Skip bytes that belong to nothing (counted as junk unless they are line ends).
    Junk(usize),
    /// Skip bytes of a rejected item.
    Reject {
        len: usize,
        kind: FrameKind,
        checksum: bool,
    },
    /// A binary frame whose checksum failed: one byte is skipped, since its length may be what was corrupted and
    /// a good frame may start inside it; the `claimed` bytes it would have covered are rescanned as resync bytes.
    CorruptFrame {
        kind: FrameKind,
        claimed: usize,
    },
    Frame {
        len: usize,
        frame: Frame,
    },
    /// An NMEA sentence: `content` bytes of text, `len` with its line end.
    Nmea {
        len: usize,
        content: usize,
    },
    /// A body line of an abbreviated log.
    AbbreviatedBody {
        len: usize,
        line: String,
    },
    /// A header line of an abbreviated log.
    AbbreviatedHeader {
        len: usize,
        header: LogHeader,
    },
}

/// The demultiplexing framer. See the module documentation.
#[derive(Debug, Default)]
pub struct Framer {
    buf: Vec<u8>,
    start: usize,
    limits: FramerLimits,
    pending: Option<(LogHeader, Vec<String>)>,
    stats: FramerStats,
    /// Bytes still to scan of the last frame that failed its checksum: what is rejected there is part of that
    /// frame, counted as resync bytes instead of as rejects of its own.
    resync: usize,
}

impl Framer {
    /// A new instance.
    pub fn new() -> Self {
        Self::default()
    }

    /// A framer with other size limits.
    pub fn with_limits(limits: FramerLimits) -> Self {
        Framer {
            limits,
            ..Self::default()
        }
    }

    /// Counters since the framer was made.
    pub fn stats(&self) -> &FramerStats {
        &self.stats
    }

    /// Bytes held that are not yet a frame.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.start
    }

    /// Add bytes from the port. If the caller lets more than `max_buffered` bytes pile up without taking frames, the
    /// oldest are dropped and counted in [`FramerStats::overflow_bytes`].
    pub fn push(&mut self, data: &[u8]) {
        if self.start > 0 && (self.start >= 4096 || self.start * 2 >= self.buf.len()) {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(data);
        let held = self.buf.len() - self.start;
        if held > self.limits.max_buffered {
            let drop = held - self.limits.max_buffered;
            self.start += drop;
            self.stats.overflow_bytes += drop as u64;
        }
    }

    /// The abbreviated log still waiting for its end, at the end of a stream.
    pub fn finish(&mut self) -> Option<Frame> {
        self.take_pending()
    }

    /// Push bytes and collect every frame they complete.
    pub fn feed(&mut self, data: &[u8]) -> Vec<Frame> {
        let mut out = Vec::new();
        // In pieces, so a large input never overflows the buffer bound.
        for piece in data.chunks((self.limits.max_buffered / 2).max(1)) {
            self.push(piece);
            out.extend(std::iter::from_fn(|| self.next_frame()));
        }
        out
    }

    fn take_pending(&mut self) -> Option<Frame> {
        let (header, body) = self.pending.take()?;
        self.stats.frames[FrameKind::Abbreviated.index()] += 1;
        Some(Frame::Abbreviated { header, body })
    }

    /// Skips `n` bytes inside the span of a frame that failed its checksum.
    fn skip_resync(&mut self, n: usize) {
        self.start += n;
        self.stats.resync_bytes += n as u64;
        self.resync = self.resync.saturating_sub(n);
    }

    /// The next complete frame, or None until more bytes arrive.
    pub fn next_frame(&mut self) -> Option<Frame> {
        self.next_frame_ref().map(FrameRef::into_owned)
    }

    /// The next complete frame, an NMEA sentence borrowed from the buffer until the next call, or None until more
    /// bytes arrive.
    pub fn next_frame_ref(&mut self) -> Option<FrameRef<'_>> {
        loop {
            let data = &self.buf[self.start..];
            // Line ends between items are not junk; skipping them first lets an abbreviated log's next line show.
            let blank = data.iter().take_while(|b| **b == b'\r' || **b == b'\n').count();
            if blank > 0 {
                self.start += blank;
                let inside = blank.min(self.resync);
                self.stats.resync_bytes += inside as u64;
                self.resync -= inside;
                continue;
            }
            if data.is_empty() {
                return None;
            }
            if self.pending.is_some() {
                match (data.first(), data.get(1)) {
                    (Some(b'<'), None) => return None,
                    (Some(b'<'), Some(b' ')) => {}
                    _ => return self.take_pending().map(FrameRef::Frame),
                }
            }
            let resyncing = self.resync > 0;
            match classify(data, &self.limits) {
                Step::NeedMore => return None,
                Step::Junk(n) if resyncing => self.skip_resync(n),
                Step::Junk(n) => {
                    self.start += n;
                    self.stats.junk_bytes += n as u64;
                }
                Step::Reject { len, .. } if resyncing => self.skip_resync(len),
                // A corrupt frame inside a corrupt frame: its first byte is one more of the outer one's.
                Step::CorruptFrame { .. } if resyncing => self.skip_resync(1),
                Step::Reject { len, kind, checksum } => {
                    self.start += len;
                    if checksum {
                        self.stats.bad_checksum[kind.index()] += 1;
                    } else {
                        self.stats.malformed[kind.index()] += 1;
                    }
                }
                Step::CorruptFrame { kind, claimed } => {
                    self.start += 1;
                    self.stats.bad_checksum[kind.index()] += 1;
                    self.stats.resync_bytes += 1;
                    self.resync = claimed - 1;
                }
                Step::Frame { len, frame } => {
                    self.start += len;
                    self.resync = 0;
                    self.stats.frames[frame.kind().index()] += 1;
                    return Some(FrameRef::Frame(frame));
                }
                Step::Nmea { len, content } => {
                    let at = self.start;
                    self.start += len;
                    self.resync = 0;
                    self.stats.frames[FrameKind::Nmea.index()] += 1;
                    // The line was checked to be printable ASCII when it was classified.
                    let text = std::str::from_utf8(&self.buf[at..at + content]).unwrap_or("");
                    return Some(FrameRef::Nmea(text));
                }
                Step::AbbreviatedHeader { len, header } => {
                    self.start += len;
                    self.resync = 0;
                    self.pending = Some((header, Vec::new()));
                }
                Step::AbbreviatedBody { len, line } => {
                    self.start += len;
                    self.resync = self.resync.saturating_sub(len);
                    match &mut self.pending {
                        Some((_, body)) => body.push(line),
                        None => self.stats.malformed[FrameKind::Abbreviated.index()] += 1,
                    }
                }
            }
        }
    }
}

/// Where a text line ends.
enum Line {
    NeedMore,
    /// The line's content is `data[..content]`; `len` includes the one terminator byte.
    Complete {
        content: usize,
        len: usize,
    },
    /// The line hit a byte that cannot be text (at this offset) or grew too long.
    Broken {
        len: usize,
    },
}

fn text_line(data: &[u8], max: usize) -> Line {
    for (i, &b) in data.iter().enumerate() {
        if b == b'\r' || b == b'\n' {
            return Line::Complete { content: i, len: i + 1 };
        }
        if i >= max {
            return Line::Broken { len: i };
        }
        if i > 0 && !(0x20..=0x7E).contains(&b) {
            return Line::Broken { len: i };
        }
    }
    Line::NeedMore
}

fn classify(data: &[u8], limits: &FramerLimits) -> Step {
    match data[0] {
        0xAA => classify_binary(data, limits),
        b'#' | b'%' => classify_line(data, limits, FrameKind::Ascii, ascii_log),
        b'$' => classify_line(data, limits, FrameKind::Nmea, dollar_line),
        b'<' => classify_angle(data, limits),
        b'[' => classify_prompt(data),
        b'C' => classify_oem3_prompt(data),
        _ => {
            // Skip to the next byte that could start an item.
            let n = data[1..]
                .iter()
                .position(|b| matches!(b, 0xAA | b'#' | b'%' | b'$' | b'<' | b'[' | b'C' | b'\r' | b'\n'))
                .map_or(data.len(), |p| p + 1);
            Step::Junk(n)
        }
    }
}

fn classify_binary(data: &[u8], limits: &FramerLimits) -> Step {
    if data.len() < 3 {
        return if data.get(1).is_none_or(|b| *b == 0x44) {
            Step::NeedMore
        } else {
            Step::Junk(1)
        };
    }
    if data[1] != 0x44 {
        return Step::Junk(1);
    }
    let reject = |kind| Step::Reject {
        len: 1,
        kind,
        checksum: false,
    };
    match data[2] {
        0x12 | 0x13 => {
            let long = data[2] == 0x12;
            let need = if long { 10 } else { 6 };
            if data.len() < need {
                return Step::NeedMore;
            }
            let (header_len, body_len) = if long {
                (data[3] as usize, u16::from_le_bytes([data[8], data[9]]) as usize)
            } else {
                (SHORT_HEADER_LEN, data[3] as usize)
            };
            if long && !(28..=64).contains(&header_len) {
                return reject(FrameKind::Binary);
            }
            let total = header_len + body_len + 4;
            let id = u16::from_le_bytes([data[4], data[5]]);
            if total > limits.max_binary || (long && !plausible_body_len(id, data[6], body_len)) {
                return reject(FrameKind::Binary);
            }
            if data.len() < total {
                return Step::NeedMore;
            }
            let crc = u32::from_le_bytes([data[total - 4], data[total - 3], data[total - 2], data[total - 1]]);
            if crc32(&data[..total - 4]) != crc {
                return Step::CorruptFrame {
                    kind: FrameKind::Binary,
                    claimed: total,
                };
            }
            match LogHeader::from_binary(&data[..header_len]) {
                Ok((header, _)) => Step::Frame {
                    len: total,
                    frame: Frame::Binary {
                        header,
                        body: data[header_len..total - 4].to_vec(),
                    },
                },
                Err(_) => reject(FrameKind::Binary),
            }
        }
        0x11 => {
            if data.len() < 12 {
                return Step::NeedMore;
            }
            let message_id = u32::from_le_bytes([data[4], data[5], data[6], data[7]]);
            let total = u32::from_le_bytes([data[8], data[9], data[10], data[11]]) as usize;
            // POSB (ID 1) is always 88 bytes; other lengths of it are corruption.
            if !(12..=limits.max_binary).contains(&total) || (message_id == 1 && total != 88) {
                return reject(FrameKind::Oem3Binary);
            }
            if data.len() < total {
                return Step::NeedMore;
            }
            if xor8(&data[..total]) != 0 {
                return Step::CorruptFrame {
                    kind: FrameKind::Oem3Binary,
                    claimed: total,
                };
            }
            Step::Frame {
                len: total,
                frame: Frame::Oem3Binary {
                    message_id,
                    message: data[..total].to_vec(),
                },
            }
        }
        _ => Step::Junk(1),
    }
}

/// Body lengths of the logs this crate decodes: a header claiming another length for one of them is corrupt, and
/// is rejected at once instead of holding the stream back while the claimed bytes arrive. Later firmware may
/// append fields, so a little more than the documented length is allowed.
fn plausible_body_len(id: u16, message_type: u8, body_len: usize) -> bool {
    const APPENDED: usize = 64;
    let documented = match id {
        42 => 72,
        99 => 44,
        101 => 44,
        507 => 88,
        726 => 80,
        1465 => 126,
        _ => return true,
    };
    // Responses (bit 7) carry the ID of the command they answer, not of a log.
    message_type & 0x80 != 0 || (documented..=documented + APPENDED).contains(&body_len)
}

/// What a complete, checksum-terminated text line turned out to be.
enum LineVerdict {
    Frame(Frame),
    /// The whole line is an NMEA sentence.
    Nmea,
    BadChecksum(FrameKind),
    Malformed(FrameKind),
}

fn classify_line(data: &[u8], limits: &FramerLimits, kind: FrameKind, judge: fn(&str) -> LineVerdict) -> Step {
    match text_line(data, limits.max_line) {
        Line::NeedMore => Step::NeedMore,
        Line::Broken { len } => Step::Reject {
            len,
            kind,
            checksum: false,
        },
        Line::Complete { content, len } => {
            // text_line admits only printable ASCII after the first byte, and the first byte is ASCII here.
            let text = std::str::from_utf8(&data[..content]).unwrap_or("");
            match judge(text) {
                LineVerdict::Frame(frame) => Step::Frame { len, frame },
                LineVerdict::Nmea => Step::Nmea { len, content },
                // A rejected line may hold the start of another item that collided with it: resume there.
                LineVerdict::BadChecksum(kind) => Step::Reject {
                    len: next_start_within(&data[..content]).unwrap_or(len),
                    kind,
                    checksum: true,
                },
                LineVerdict::Malformed(kind) => Step::Reject {
                    len: next_start_within(&data[..content]).unwrap_or(len),
                    kind,
                    checksum: false,
                },
            }
        }
    }
}

/// Offset of the next `$`, `#` or `%` after the first byte of a line.
fn next_start_within(line: &[u8]) -> Option<usize> {
    line.iter()
        .skip(1)
        .position(|b| matches!(b, b'$' | b'#' | b'%'))
        .map(|p| p + 1)
}

/// `#NAMEA,header;body*xxxxxxxx` or `%NAMESA,week,seconds;body*xxxxxxxx`.
fn ascii_log(text: &str) -> LineVerdict {
    let bad = LineVerdict::Malformed(FrameKind::Ascii);
    let Some(star) = text.rfind('*') else { return bad };
    let crc_text = &text[star + 1..];
    let Some(crc) = (crc_text.len() == 8)
        .then(|| u32::from_str_radix(crc_text, 16).ok())
        .flatten()
    else {
        return bad;
    };
    let inner = &text[1..star];
    if crc32(inner.as_bytes()) != crc {
        return LineVerdict::BadChecksum(FrameKind::Ascii);
    }
    let Some((head, body)) = inner.split_once(';') else {
        return bad;
    };
    let header = if text.starts_with('%') {
        short_ascii_header(head)
    } else {
        LogHeader::from_ascii(head).ok()
    };
    match header {
        Some(header) => LineVerdict::Frame(Frame::Ascii {
            header,
            body: body.to_string(),
        }),
        None => bad,
    }
}

/// `NAMESA,week,seconds` of a short ASCII log.
fn short_ascii_header(head: &str) -> Option<LogHeader> {
    let mut it = head.split(',');
    let name = it.next()?.strip_suffix('A')?;
    let week: u16 = it.next()?.parse().ok()?;
    let seconds: f64 = it.next()?.parse().ok()?;
    if it.next().is_some() || !(0.0..=604_800.0).contains(&seconds) || name.is_empty() {
        return None;
    }
    let id = crate::header::message_id(name).unwrap_or(0);
    Some(LogHeader {
        name: name.to_string(),
        message_id: crate::header::message_id(name),
        short_header: true,
        ..LogHeader::new(
            id,
            crate::header::LogFormat::Ascii,
            week,
            (seconds * 1000.0).round() as u32,
        )
    })
}

/// `$TTSSS,...*hh` (NMEA) or `$POSA,...*hh` (OEM3 log).
fn dollar_line(text: &str) -> LineVerdict {
    let bad = LineVerdict::Malformed(FrameKind::Nmea);
    let Some(star) = text.rfind('*') else { return bad };
    let Some(sum) = (text.len() == star + 3)
        .then(|| u8::from_str_radix(&text[star + 1..], 16).ok())
        .flatten()
    else {
        return bad;
    };
    let inner = &text[1..star];
    let name = inner.split(',').next().unwrap_or("");
    let oem3 = OEM3_ASCII_LOGS.contains(&name);
    if name.is_empty() || !name.bytes().all(|b| b.is_ascii_alphanumeric()) {
        return bad;
    }
    if xor8(inner.as_bytes()) != sum {
        return LineVerdict::BadChecksum(if oem3 { FrameKind::Oem3Ascii } else { FrameKind::Nmea });
    }
    if oem3 {
        LineVerdict::Frame(Frame::Oem3Ascii {
            name: name.to_string(),
            fields: inner[name.len()..].trim_start_matches(',').to_string(),
        })
    } else {
        LineVerdict::Nmea
    }
}

fn classify_angle(data: &[u8], limits: &FramerLimits) -> Step {
    match text_line(data, limits.max_line) {
        Line::NeedMore => Step::NeedMore,
        Line::Broken { len } => Step::Reject {
            len,
            kind: FrameKind::Abbreviated,
            checksum: false,
        },
        Line::Complete { content, len } => {
            let text = std::str::from_utf8(&data[1..content]).unwrap_or("");
            if let Some(rest) = text.strip_prefix("ERROR:") {
                return Step::Frame {
                    len,
                    frame: Frame::Response(Response::Error(rest.trim().to_string())),
                };
            }
            if text.trim_end() == "OK" {
                return Step::Frame {
                    len,
                    frame: Frame::Response(Response::Ok),
                };
            }
            if text.starts_with(' ') {
                return Step::AbbreviatedBody {
                    len,
                    line: text.trim().to_string(),
                };
            }
            match LogHeader::from_abbreviated(text) {
                Ok(header) => Step::AbbreviatedHeader { len, header },
                Err(_) => Step::Reject {
                    len,
                    kind: FrameKind::Abbreviated,
                    checksum: false,
                },
            }
        }
    }
}

/// `[COM1]`, `[USB1]`, `[ICOM1]`: no terminator follows.
fn classify_prompt(data: &[u8]) -> Step {
    const MAX_NAME: usize = 12;
    for (i, &b) in data.iter().enumerate().skip(1) {
        if b == b']' && i > 1 {
            let name = String::from_utf8_lossy(&data[1..i]).into_owned();
            return Step::Frame {
                len: i + 1,
                frame: Frame::Prompt(name),
            };
        }
        if i > MAX_NAME || !(b.is_ascii_uppercase() || b.is_ascii_digit() || b == b'_') {
            return Step::Junk(1);
        }
    }
    Step::NeedMore
}

/// `Com1>` of the OEM3 receivers.
fn classify_oem3_prompt(data: &[u8]) -> Step {
    const PROMPT: &[u8] = b"Com";
    let n = data.len().min(5);
    let fits = data[..n].iter().enumerate().all(|(i, &b)| {
        if i < 3 {
            b == PROMPT[i]
        } else if i == 3 {
            b.is_ascii_digit()
        } else {
            b == b'>'
        }
    });
    if !fits {
        Step::Junk(1)
    } else if n < 5 {
        Step::NeedMore
    } else {
        Step::Frame {
            len: 5,
            frame: Frame::Prompt(String::from_utf8_lossy(&data[..4]).into_owned()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all(bytes: &[u8]) -> (Vec<Frame>, FramerStats) {
        let mut f = Framer::new();
        let mut out = f.feed(bytes);
        out.extend(f.finish());
        (out, f.stats().clone())
    }

    #[test]
    fn responses_prompts_and_nmea_with_lf_only() {
        let (frames, stats) = all(b"\n<OK\n[USB1]$GPGGA,1*7B\n<ERROR:Invalid Message. Field = BESTGPSB\r\nCom1>");
        assert_eq!(
            frames,
            vec![
                Frame::Response(Response::Ok),
                Frame::Prompt("USB1".into()),
                Frame::Response(Response::Error("Invalid Message. Field = BESTGPSB".into())),
                Frame::Prompt("Com1".into()),
            ]
        );
        // The GGA's checksum is wrong on purpose.
        assert_eq!(stats.bad_checksum(FrameKind::Nmea), 1);
    }

    #[test]
    fn junk_is_counted_and_skipped() {
        let (frames, stats) = all(b"PING\xff\x00<OK\r\n");
        assert_eq!(frames, vec![Frame::Response(Response::Ok)]);
        assert_eq!(stats.junk_bytes, 6);
    }

    #[test]
    fn a_line_cut_by_binary_is_abandoned_without_swallowing_it() {
        let (frames, stats) = all(b"$GPGGA,12\xaa\x00<OK\r\n");
        assert_eq!(frames, vec![Frame::Response(Response::Ok)]);
        assert_eq!(stats.malformed(FrameKind::Nmea), 1);
    }

    /// A binary BESTPOS at `milliseconds` whose station ID is text that looks like the start of an NMEA sentence.
    fn bestpos_log(milliseconds: u32) -> Vec<u8> {
        use crate::bestpos::BestPos;
        use crate::enums::{Datum, PositionType, SolutionStatus};
        use crate::solution_tail::SolutionTail;
        let p = BestPos {
            solution_status: SolutionStatus::SOL_COMPUTED,
            position_type: PositionType::SINGLE,
            lat: 45.0,
            lon: 10.0,
            height_msl: 100.0,
            undulation: 0.0,
            datum: Datum::WGS84,
            lat_sigma: 1.0,
            lon_sigma: 1.0,
            height_sigma: 2.0,
            tail: SolutionTail {
                station_id: *b"$GP,",
                ..SolutionTail::default()
            },
        };
        let header = crate::encode::log_header(BestPos::ID, crate::header::LogFormat::Binary, 2200, milliseconds);
        crate::encode::binary_log(&header, &p.to_binary())
    }

    #[test]
    fn a_frame_that_fails_its_checksum_is_one_reject() {
        let mut bytes = vec![];
        for i in 0..10 {
            let mut log = bestpos_log(1000 * i);
            let last = log.len() - 1;
            log[last] ^= 0xff;
            bytes.extend(log);
        }
        bytes.extend(bestpos_log(10_000));
        let (frames, stats) = all(&bytes);
        assert_eq!(frames.len(), 1, "the good frame after them: {frames:?}");
        assert_eq!(stats.bad_checksum(FrameKind::Binary), 10, "{stats:?}");
        assert_eq!(
            stats.rejects(),
            10,
            "the station ID's `$` is part of its bad frame: {stats:?}"
        );
        assert_eq!(stats.resync_bytes, 10 * (bytes.len() as u64 / 11), "{stats:?}");
        assert_eq!(stats.junk_bytes, 0, "{stats:?}");
    }

    #[test]
    fn a_frame_starting_inside_a_corrupt_one_is_found() {
        // A log cut short by a lost stretch of bytes: its header claims bytes that belong to the next log.
        let cut = bestpos_log(1000);
        let mut bytes = cut[..40].to_vec();
        bytes.extend(bestpos_log(2000));
        bytes.extend(b"$GPGGA,1*7B\r\n");
        let (frames, stats) = all(&bytes);
        assert_eq!(frames.len(), 1, "{frames:?}");
        assert_eq!(stats.bad_checksum(FrameKind::Binary), 1, "{stats:?}");
        assert_eq!(stats.resync_bytes, 40, "{stats:?}");
        // After the good frame, a bad sentence is a reject of its own again.
        assert_eq!(stats.bad_checksum(FrameKind::Nmea), 1, "{stats:?}");
        assert_eq!(stats.rejects(), 2);
    }

    #[test]
    fn buffer_is_bounded() {
        let mut f = Framer::with_limits(FramerLimits {
            max_buffered: 100,
            ..FramerLimits::default()
        });
        f.push(&[b'$'; 1000]);
        assert!(f.buffered() <= 100);
        assert_eq!(f.stats().overflow_bytes, 900);
    }
}
