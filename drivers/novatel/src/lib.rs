//! Sans-IO demultiplexer and decoders for NovAtel receivers, OEM3 (the paper's 3111RE) to OEM7, and NMEA, all on
//! one port.
//!
//! Bytes from the port go into a [`framer::Framer`], which hands out checked [`framer::Frame`]s of every kind that
//! can share the port; [`message::decode_frame`] types them ([`bestpos`], [`bestvel`], [`time`], [`inspva`],
//! [`bestutm`], [`oem3_pos`], [`nmea_sentences`]); [`fix::FixAssembler`] merges each epoch into one [`fix::Fix`].
//! [`command`] encodes the set-up commands and matches the receiver's answers. [`encode`] and the `to_*` methods of
//! each log write frames, for the receiver emulator. No I/O, no clock: times are passed in.

pub mod bestpos;
pub mod bestutm;
pub mod bestvel;
pub mod command;
pub mod crc32;
pub mod encode;
pub mod enums;
pub mod fields;
pub mod fix;
pub mod framer;
pub mod header;
pub mod inspva;
pub mod message;
pub mod nmea_encode;
pub mod nmea_sentences;
pub mod oem3_pos;
pub mod setup;
pub mod solution_tail;
pub mod time;

pub use fix::{Fix, FixAssembler, FixSource};
pub use framer::{Frame, FrameKind, FrameRef, Framer, FramerStats, Response};
pub use message::{decode_frame, decode_frame_ref, Message};
