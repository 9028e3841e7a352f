//! Sans-IO codec for the locd serial ADC board: a rate gyro (Systron Donner QRS14, +/-64 deg/s) digitised by a board
//! that streams samples over a serial line.
//!
//! There is no standard protocol for such boards, so this documentation **is** the protocol: the contract between
//! the daemon's driver, the board's firmware and the emulator in `hil-tests`. Everything below is normative; the
//! code in this crate implements it for both ends (the host decodes frames and replies and encodes commands; the
//! board, or its emulator, parses commands and encodes replies and frames).
//!
//! # Serial line
//!
//! 115200 baud, 8 data bits, no parity, 1 stop bit, no flow control (all configurable on the host). The board
//! streams continuously once started. Binary frames and ASCII reply lines share the board-to-host direction.
//!
//! # Board to host: sample frame
//!
//! All multi-byte fields little-endian.
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 2 | sync `0xA5 0x5A` |
//! | 2 | 1 | sequence number: +1 per frame sent, wrapping 255 to 0; the first frame after `START` is 0 |
//! | 3 | 1 | flags: bit 0 overrun (the board skipped at least one sample before this frame), bit 1 saturated (some channel of this frame is at an ADC rail); other bits sent as 0, ignored on receipt |
//! | 4 | 4 | board sample time: microseconds since board power-up, u32, wrapping (every 71.6 min) |
//! | 8 | 1 | channel count n, 1 to 8: channels 0 .. n-1 as set by `CH n` |
//! | 9 | 2n | samples: u16 each, right-aligned ADC counts, channel 0 first |
//! | 9+2n | 2 | CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR) over bytes 2 .. 8+2n |
//!
//! A frame is 13 bytes with one channel and at most [`MAX_FRAME_LEN`] (27). The board time is the instant the
//! channels were sampled, not the instant the frame was sent. An overrun leaves a gap in board time but not in the
//! sequence numbers (they count frames sent); a sequence gap means frames were lost on the way (or corrupted).
//!
//! Worked example: sequence 7, flags 0x02, board time 0x01020304 µs, one channel reading 0x0800 is
//! `A5 5A 07 02 04 03 02 01 01 00 08` followed by the CRC of `07 02 04 03 02 01 01 00 08`, low byte first.
//!
//! # Host to board: commands
//!
//! ASCII, one per line, terminated CR LF (a bare LF is accepted). Keywords are upper case, separated from their
//! argument by one or more spaces; surrounding whitespace is ignored. A board answers every line with exactly one
//! reply line, in order.
//!
//! | command | effect | reply |
//! |---|---|---|
//! | `ID?` | identify | `ID,<model>,<bits>,<vref_mV>,<channels>` |
//! | `RATE <hz>` | sample rate, integer 10 to 1000 Hz; 100 after power-up | `OK`, or `ERR <reason>` out of range |
//! | `CH <n>` | channels per frame, 1 to the board's channel count; 1 after power-up | `OK` or `ERR <reason>` |
//! | `START` | start streaming; sequence restarts at 0; board time keeps running; no effect while streaming | `OK` |
//! | `STOP` | stop streaming; frames already queued are still sent, before or after the `OK` | `OK` |
//! | anything else | nothing | `ERR <reason>` |
//!
//! `RATE` and `CH` may be sent while streaming and take effect within one sample period. A line longer than 64
//! characters is answered with `ERR line too long`.
//!
//! # Board to host: replies
//!
//! ASCII lines starting with a letter and ending CR LF, at most [`MAX_LINE_LEN`] characters before the terminator,
//! sent between frames (never inside one). In `ID,<model>,<bits>,<vref_mV>,<channels>` the model is free text
//! without commas, bits is the ADC resolution (1 to 16), vref_mV the ADC reference in millivolts and channels the
//! number of inputs (1 to 8). `ERR` may be followed by a space and a reason for a human. The sync byte 0xA5 is not
//! ASCII, so a frame start never looks like a line start.
//!
//! # Receiving
//!
//! The receiver ([`Decoder`]) hunts for the sync; at a sync it checks the channel count, waits for the whole
//! frame, checks the CRC; on any failure it drops one byte and hunts again, counting the rejection. At a letter it
//! collects a line up to LF; a terminated line that is no reply is a bad line (counted); text cut short by a byte
//! no line contains (control or non-ASCII) is junk, and hunting resumes at that byte, so a frame following broken
//! text is not lost. Bytes that start neither are junk, skipped and counted. Nothing ends the stream. Lost frames are
//! counted from sequence gaps (modulo 256: more than 255 consecutive losses look like fewer; the board time shows
//! them); the host forgets the last sequence number when it sends `START`.
//!
//! # Conversion
//!
//! counts to volts: `v = counts * vref / (2^bits - 1)`; volts to rate: `rate = sign * (v - zero_rate_v) /
//! volts_per_dps` in deg/s, counter-clockwise (yaw increasing) positive for sign +1. Defaults ([`Conversion`]): 12 bits, vref
//! 5.000 V, zero 2.500 V, 0.039063 V per deg/s (+/-2.5 V for +/-64 deg/s), sign +1, range 64 deg/s. A sample at an
//! ADC rail or at/beyond the range is saturated and must not be trusted. The estimated bias is subtracted later, by
//! the estimator, not here.
//!
//! # Timing
//!
//! The host stamps each chunk it reads with its monotonic clock. The board clock gives the true sample spacing: the
//! two clocks differ by an offset and a small rate (crystal tolerance, tens of ppm), which [`BoardClock`] estimates
//! online from the lower envelope of `host - board`, so each sample gets a host time free of receive jitter.

pub mod board_clock;
pub mod command;
pub mod conversion;
pub mod crc;
pub mod decoder;
pub mod frame;
pub mod line;
pub mod setup;

pub use board_clock::{BoardClock, BoardClockConfig};
pub use command::{Command, Identity, ParseError, Reply};
pub use conversion::{Conversion, ConversionError, RateReading};
pub use decoder::{Decoder, DecoderStats, Event, MAX_LINE_LEN};
pub use frame::{Flags, FrameError, SampleFrame, MAX_CHANNELS, MAX_FRAME_LEN};
pub use line::{Line, LineReader};
pub use setup::{Setup, SetupConfig, SetupError, SetupEvent};
