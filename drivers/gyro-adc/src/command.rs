//! The ASCII side of the protocol: host commands and board replies, one per CR LF terminated line.
//!
//! Both directions encode and parse, so the daemon and the board emulator share one definition. Parsers take the
//! line without its terminator; surrounding whitespace is ignored, everything else must match exactly.

use crate::frame::MAX_CHANNELS;
use std::fmt;

/// The line terminator of every command and reply.
pub const LINE_END: &[u8; 2] = b"\r\n";
/// Sample rates a board accepts, Hz.
pub const RATE_RANGE_HZ: std::ops::RangeInclusive<u16> = 10..=1000;
/// Sample rate after power-up, Hz.
pub const DEFAULT_RATE_HZ: u16 = 100;
/// Channels per frame after power-up.
pub const DEFAULT_CHANNELS: u8 = 1;

/// A line's wire bytes: its text and the terminator.
fn terminated(line: &impl fmt::Display) -> Vec<u8> {
    let mut out = line.to_string().into_bytes();
    out.extend_from_slice(LINE_END);
    out
}

/// A host-to-board command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Command {
    /// `ID?`: answer with [`Reply::Identity`].
    Identify,
    /// `RATE <hz>`: set the sample rate. The board answers `ERR` outside [`RATE_RANGE_HZ`].
    SetRate(u16),
    /// `CH <n>`: set the channels per frame (channels 0..n). The board answers `ERR` outside 1..=its channels.
    SetChannels(u8),
    /// `START`: start streaming frames; the first frame after it has sequence number 0.
    Start,
    /// `STOP`: stop streaming. Frames already on the wire still arrive after the `OK`.
    Stop,
}

/// Why a line is not a valid command or reply.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    #[error("unknown keyword in {0:?}")]
    Unknown(String),
    #[error("bad argument in {0:?}")]
    BadArgument(String),
}

impl Command {
    /// The command's line, without the terminator.
    pub fn text(&self) -> String {
        self.to_string()
    }

    /// The command's wire bytes, terminator included.
    pub fn to_bytes(&self) -> Vec<u8> {
        terminated(self)
    }

    /// Parses one command line (terminator already removed).
    pub fn parse(line: &str) -> Result<Command, ParseError> {
        let line = line.trim();
        let mut words = line.split(' ').filter(|w| !w.is_empty());
        let keyword = words.next().unwrap_or("");
        let arg = words.next();
        if words.next().is_some() {
            return Err(ParseError::BadArgument(line.to_owned()));
        }
        let bad = || ParseError::BadArgument(line.to_owned());
        match (keyword, arg) {
            ("ID?", None) => Ok(Command::Identify),
            ("START", None) => Ok(Command::Start),
            ("STOP", None) => Ok(Command::Stop),
            ("RATE", Some(a)) => a.parse().map(Command::SetRate).map_err(|_| bad()),
            ("CH", Some(a)) => a.parse().map(Command::SetChannels).map_err(|_| bad()),
            ("ID?" | "START" | "STOP", Some(_)) | ("RATE" | "CH", None) => Err(bad()),
            _ => Err(ParseError::Unknown(line.to_owned())),
        }
    }
}

impl fmt::Display for Command {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Command::Identify => f.write_str("ID?"),
            Command::SetRate(hz) => write!(f, "RATE {hz}"),
            Command::SetChannels(n) => write!(f, "CH {n}"),
            Command::Start => f.write_str("START"),
            Command::Stop => f.write_str("STOP"),
        }
    }
}

/// What a board says about itself in answer to `ID?`.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Identity {
    /// Free text without commas or control characters.
    pub model: String,
    /// ADC resolution, 1 to 16 bits.
    pub bits: u8,
    /// ADC reference voltage, millivolts.
    pub vref_mv: u32,
    /// Channels the board has, 1 to 8.
    pub channels: u8,
}

/// A board-to-host reply line.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Reply {
    /// `ID,<model>,<bits>,<vref_mV>,<channels>`
    Identity(Identity),
    /// `OK`
    Ok,
    /// `ERR <reason>`: the command was refused; the reason is free text for a human.
    Err(String),
}

impl Reply {
    /// The reply's line, without the terminator.
    pub fn text(&self) -> String {
        self.to_string()
    }

    /// The reply's wire bytes, terminator included.
    pub fn to_bytes(&self) -> Vec<u8> {
        terminated(self)
    }

    /// Parses one reply line (terminator already removed).
    pub fn parse(line: &str) -> Result<Reply, ParseError> {
        let line = line.trim();
        if line == "OK" {
            return Ok(Reply::Ok);
        }
        if line == "ERR" {
            return Ok(Reply::Err(String::new()));
        }
        if let Some(reason) = line.strip_prefix("ERR ") {
            return Ok(Reply::Err(reason.trim().to_owned()));
        }
        if let Some(rest) = line.strip_prefix("ID,") {
            let bad = || ParseError::BadArgument(line.to_owned());
            let fields: Vec<&str> = rest.split(',').collect();
            let [model, bits, vref_mv, channels] = fields[..] else {
                return Err(bad());
            };
            let bits: u8 = bits.trim().parse().map_err(|_| bad())?;
            let vref_mv: u32 = vref_mv.trim().parse().map_err(|_| bad())?;
            let channels: u8 = channels.trim().parse().map_err(|_| bad())?;
            if !(1..=16).contains(&bits) || !(1..=MAX_CHANNELS as u8).contains(&channels) || vref_mv == 0 {
                return Err(bad());
            }
            return Ok(Reply::Identity(Identity {
                model: model.trim().to_owned(),
                bits,
                vref_mv,
                channels,
            }));
        }
        Err(ParseError::Unknown(line.to_owned()))
    }
}

impl fmt::Display for Reply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reply::Identity(id) => write!(f, "ID,{},{},{},{}", id.model, id.bits, id.vref_mv, id.channels),
            Reply::Ok => f.write_str("OK"),
            Reply::Err(reason) if reason.is_empty() => f.write_str("ERR"),
            Reply::Err(reason) => write!(f, "ERR {reason}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_wire_text() {
        assert_eq!(Command::Identify.to_bytes(), b"ID?\r\n");
        assert_eq!(Command::SetRate(100).to_bytes(), b"RATE 100\r\n");
        assert_eq!(Command::SetChannels(2).to_bytes(), b"CH 2\r\n");
        assert_eq!(Command::Start.to_bytes(), b"START\r\n");
        assert_eq!(Command::Stop.to_bytes(), b"STOP\r\n");
    }

    #[test]
    fn command_parse() {
        assert_eq!(Command::parse("RATE 250"), Ok(Command::SetRate(250)));
        assert_eq!(Command::parse("  CH 3 "), Ok(Command::SetChannels(3)));
        assert_eq!(Command::parse("ID?"), Ok(Command::Identify));
        assert!(matches!(Command::parse("RATE"), Err(ParseError::BadArgument(_))));
        assert!(matches!(Command::parse("RATE x"), Err(ParseError::BadArgument(_))));
        assert!(matches!(Command::parse("RATE 70000"), Err(ParseError::BadArgument(_))));
        assert!(matches!(Command::parse("START now"), Err(ParseError::BadArgument(_))));
        assert!(matches!(Command::parse("RATE 1 2"), Err(ParseError::BadArgument(_))));
        assert!(matches!(Command::parse("HELLO"), Err(ParseError::Unknown(_))));
        assert!(matches!(Command::parse(""), Err(ParseError::Unknown(_))));
    }

    #[test]
    fn reply_parse() {
        assert_eq!(
            Reply::parse("ID,QRS14-ADC12,12,5000,8"),
            Ok(Reply::Identity(Identity {
                model: "QRS14-ADC12".into(),
                bits: 12,
                vref_mv: 5000,
                channels: 8
            }))
        );
        assert_eq!(Reply::parse("OK"), Ok(Reply::Ok));
        assert_eq!(
            Reply::parse("ERR rate out of range"),
            Ok(Reply::Err("rate out of range".into()))
        );
        assert_eq!(Reply::parse("ERR"), Ok(Reply::Err(String::new())));
        assert!(Reply::parse("ID,x,12,5000").is_err());
        assert!(Reply::parse("ID,x,0,5000,1").is_err());
        assert!(Reply::parse("ID,x,12,5000,9").is_err());
        assert!(Reply::parse("ID,x,12,0,1").is_err());
        assert!(Reply::parse("OKAY").is_err());
    }

    #[test]
    fn reply_text() {
        assert_eq!(Reply::Err("no".into()).to_bytes(), b"ERR no\r\n");
        assert_eq!(Reply::Ok.to_bytes(), b"OK\r\n");
    }
}
