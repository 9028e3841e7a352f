//! From checked frames to typed messages: the logs this crate decodes, in any of their spellings, plus command
//! responses and prompts. Anything else that passed its checksum comes out as "other", never as an error.

use crate::bestpos::BestPos;
use crate::bestutm::BestUtm;
use crate::bestvel::BestVel;
use crate::fields::{BinReader, DecodeError};
use crate::framer::{Frame, FrameRef, Response};
use crate::header::{LogFormat, LogHeader};
use crate::inspva::{InsPva, InsPvaX};
use crate::nmea_sentences::{self, NmeaMessage};
use crate::oem3_pos::Oem3Pos;
use crate::time::TimeLog;

/// A decoded item from the port.
#[derive(Clone, Debug, PartialEq)]
pub enum Message {
    BestPos(LogHeader, BestPos),
    BestVel(LogHeader, BestVel),
    Time(LogHeader, TimeLog),
    InsPva(LogHeader, InsPva),
    InsPvaX(LogHeader, InsPvaX),
    BestUtm(LogHeader, BestUtm),
    /// OEM3 POSB or POSA.
    Oem3Pos(Oem3Pos),
    Nmea(NmeaMessage),
    /// An answer to a command: `<OK`/`<ERROR:...`, or a response log (ASCII `#...R` or binary with the response bit),
    /// whose header then names the command.
    Response(Response, Option<LogHeader>),
    Prompt(String),
    /// A checked OEM4+ log this crate does not decode.
    OtherLog(LogHeader),
    /// A checked OEM3 log this crate does not decode (binary ID, or ASCII name).
    OtherOem3(String),
}

/// Decode one frame. Errors mean the frame passed its checksum but its content does not fit its message type.
pub fn decode_frame(frame: &Frame) -> Result<Message, DecodeError> {
    match frame {
        Frame::Binary { header, body } => {
            if header.response {
                return Ok(Message::Response(binary_response(body)?, Some(header.clone())));
            }
            let h = || header.clone();
            Ok(match header.message_id {
                Some(BestPos::ID) => Message::BestPos(h(), BestPos::from_binary(body)?),
                Some(BestVel::ID) => Message::BestVel(h(), BestVel::from_binary(body)?),
                Some(TimeLog::ID) => Message::Time(h(), TimeLog::from_binary(body)?),
                Some(InsPva::ID) => Message::InsPva(h(), InsPva::from_binary(body)?),
                Some(InsPvaX::ID) => Message::InsPvaX(h(), InsPvaX::from_binary(body)?),
                Some(BestUtm::ID) => Message::BestUtm(h(), BestUtm::from_binary(body)?),
                _ => Message::OtherLog(h()),
            })
        }
        Frame::Ascii { header, body } => {
            if header.response {
                let text = body.trim();
                let r = if text == "OK" {
                    Response::Ok
                } else {
                    Response::Error(text.to_string())
                };
                return Ok(Message::Response(r, Some(header.clone())));
            }
            ascii_log(header, body, ',')
        }
        Frame::Abbreviated { header, body } => ascii_log(header, &body.join(" "), ' '),
        Frame::Response(r) => Ok(Message::Response(r.clone(), None)),
        Frame::Prompt(p) => Ok(Message::Prompt(p.clone())),
        Frame::Nmea(s) => Ok(Message::Nmea(nmea_sentences::decode(s)?)),
        Frame::Oem3Binary { message_id, message } => Ok(if *message_id == Oem3Pos::ID {
            Message::Oem3Pos(Oem3Pos::from_posb(message)?)
        } else {
            Message::OtherOem3(format!("binary id {message_id}"))
        }),
        Frame::Oem3Ascii { name, fields } => Ok(if name == "POSA" {
            Message::Oem3Pos(Oem3Pos::from_posa(fields)?)
        } else {
            Message::OtherOem3(name.clone())
        }),
    }
}

/// Decode one frame as [`Framer::next_frame_ref`](crate::framer::Framer::next_frame_ref) hands it out; an NMEA
/// sentence is decoded in place.
pub fn decode_frame_ref(frame: &FrameRef<'_>) -> Result<Message, DecodeError> {
    match frame {
        FrameRef::Nmea(s) => Ok(Message::Nmea(nmea_sentences::decode(s)?)),
        FrameRef::Frame(f) => decode_frame(f),
    }
}

fn ascii_log(header: &LogHeader, body: &str, sep: char) -> Result<Message, DecodeError> {
    let h = || header.clone();
    Ok(match header.name.as_str() {
        BestPos::NAME => Message::BestPos(h(), BestPos::from_ascii(body, sep)?),
        BestVel::NAME => Message::BestVel(h(), BestVel::from_ascii(body, sep)?),
        TimeLog::NAME => Message::Time(h(), TimeLog::from_ascii(body, sep)?),
        InsPva::NAME => Message::InsPva(h(), InsPva::from_ascii(body, sep)?),
        InsPvaX::NAME => Message::InsPvaX(h(), InsPvaX::from_ascii(body, sep)?),
        BestUtm::NAME => Message::BestUtm(h(), BestUtm::from_ascii(body, sep)?),
        _ => Message::OtherLog(h()),
    })
}

/// Body of a binary response: response ID (1 = OK) then the response text.
fn binary_response(body: &[u8]) -> Result<Response, DecodeError> {
    let r = BinReader::new("response", body, 4)?;
    let id = r.u32(0)?;
    let text = String::from_utf8_lossy(&body[4..])
        .trim_end_matches('\0')
        .trim()
        .to_string();
    Ok(if id == 1 { Response::Ok } else { Response::Error(text) })
}

impl Message {
    /// The header of an OEM4+ log, if this is one.
    pub fn header(&self) -> Option<&LogHeader> {
        match self {
            Message::BestPos(h, _)
            | Message::BestVel(h, _)
            | Message::Time(h, _)
            | Message::InsPva(h, _)
            | Message::InsPvaX(h, _)
            | Message::BestUtm(h, _)
            | Message::OtherLog(h) => Some(h),
            Message::Response(_, h) => h.as_ref(),
            _ => None,
        }
    }

    /// Format the log travelled in, if an OEM4+ log.
    pub fn format(&self) -> Option<LogFormat> {
        self.header().map(|h| h.format)
    }
}
