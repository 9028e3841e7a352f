//! Client commands (client to robot): numbers, argument encoding, and typed [`Command`]s both ways.
//!
//! An argument is a type byte and a value: `0x3B` a non-negative int, `0x1B` a negative int sent as its magnitude,
//! both as 2 bytes LSB first; `0x2B` a string with a length byte. Clients differ in what they send for argument-less
//! commands (ARIA sends OPEN and CLOSE with int 1, the manual and ROS send nothing, ROS sends SETO as a bare `0x3B`),
//! so decoding accepts all of those.

use crate::packet::{encode_frame, EncodeError, Frame, MAX_PAYLOAD};

/// Command numbers of the P2OS/AROS command set.
pub mod number {
    /// SYNC0 before a session; PULSE (keep-alive) during one.
    pub const SYNC0: u8 = 0;
    pub const PULSE: u8 = 0;
    /// SYNC1 before a session; OPEN (start streaming SIPs) after SYNC2.
    pub const SYNC1: u8 = 1;
    pub const OPEN: u8 = 1;
    /// SYNC2 before a session; CLOSE (end the session) during one.
    pub const SYNC2: u8 = 2;
    pub const CLOSE: u8 = 2;
    pub const POLLING: u8 = 3;
    pub const ENABLE: u8 = 4;
    pub const SETA: u8 = 5;
    pub const SETV: u8 = 6;
    pub const SETO: u8 = 7;
    pub const MOVE: u8 = 8;
    pub const ROTATE: u8 = 9;
    pub const SETRV: u8 = 10;
    pub const VEL: u8 = 11;
    pub const HEAD: u8 = 12;
    pub const DHEAD: u8 = 13;
    pub const SAY: u8 = 15;
    pub const CONFIG: u8 = 18;
    pub const ENCODER: u8 = 19;
    pub const RVEL: u8 = 21;
    pub const DCHEAD: u8 = 22;
    pub const SETRA: u8 = 23;
    pub const SONAR: u8 = 28;
    pub const STOP: u8 = 29;
    pub const DIGOUT: u8 = 30;
    pub const VEL2: u8 = 32;
    pub const BUMPSTALL: u8 = 44;
    pub const HOSTBAUD: u8 = 50;
    pub const ESTOP: u8 = 55;
    pub const GYRO: u8 = 58;
    pub const BATTERYINFO: u8 = 62;
}

/// Argument type byte: non-negative integer.
pub const ARG_POSITIVE: u8 = 0x3B;
/// Argument type byte: negative integer, magnitude follows.
pub const ARG_NEGATIVE: u8 = 0x1B;
/// Argument type byte: length-prefixed string.
pub const ARG_STRING: u8 = 0x2B;

/// A command's argument as it was on the wire.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Arg {
    /// No argument bytes at all.
    None,
    /// A type byte with no value after it (ROS's SETO).
    TypeOnly(u8),
    /// An integer, -65535..=65535 (the sign lives in the type byte, the magnitude in 16 bits).
    Int(i32),
    /// String bytes, as many as the length byte said (a NUL ARIA appends after them is not included).
    Str(Vec<u8>),
}

/// Largest string argument: payload minus the type and length bytes.
pub const MAX_STRING_ARG: usize = MAX_PAYLOAD - 2;

impl Arg {
    /// The argument bytes (type byte and value).
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        Ok(match self {
            Arg::None => Vec::new(),
            Arg::TypeOnly(t) => vec![*t],
            Arg::Int(v) => {
                let magnitude = u16::try_from(v.unsigned_abs()).map_err(|_| EncodeError::OutOfRange {
                    what: "integer argument",
                })?;
                let [lo, hi] = magnitude.to_le_bytes();
                vec![if *v < 0 { ARG_NEGATIVE } else { ARG_POSITIVE }, lo, hi]
            }
            Arg::Str(s) => {
                if s.len() > MAX_STRING_ARG {
                    return Err(EncodeError::TooLong { len: s.len() + 2 });
                }
                let mut out = vec![ARG_STRING, s.len() as u8];
                out.extend_from_slice(s);
                out
            }
        })
    }

    /// Parses argument bytes. Extra bytes after an integer are ignored; an integer with only its low byte is
    /// accepted as that byte.
    pub fn decode(payload: &[u8]) -> Result<Arg, CommandError> {
        match payload {
            [] => Ok(Arg::None),
            [t] if matches!(*t, ARG_POSITIVE | ARG_NEGATIVE | ARG_STRING) => Ok(Arg::TypeOnly(*t)),
            [t, rest @ ..] if *t == ARG_POSITIVE || *t == ARG_NEGATIVE => {
                let magnitude = i32::from(u16::from_le_bytes([rest[0], rest.get(1).copied().unwrap_or(0)]));
                Ok(Arg::Int(if *t == ARG_NEGATIVE { -magnitude } else { magnitude }))
            }
            [ARG_STRING, len, rest @ ..] => {
                let len = usize::from(*len);
                rest.get(..len)
                    .map(|s| Arg::Str(s.to_vec()))
                    .ok_or(CommandError::TruncatedString {
                        declared: len,
                        present: rest.len(),
                    })
            }
            [t, ..] => Err(CommandError::UnknownArgType(*t)),
        }
    }

    fn int(&self) -> Option<i32> {
        match self {
            Arg::Int(v) => Some(*v),
            _ => None,
        }
    }
}

/// A command frame that does not make sense.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CommandError {
    #[error("unknown argument type byte 0x{0:02X}")]
    UnknownArgType(u8),
    #[error("string argument declares {declared} bytes, {present} present")]
    TruncatedString { declared: usize, present: usize },
    #[error("command {number} needs an integer argument")]
    MissingInt { number: u8 },
    #[error("command {number}: argument {value} out of range")]
    OutOfRange { number: u8, value: i32 },
}

/// How commands 0, 1 and 2 are read: as the handshake's SYNC0-2, or as PULSE, OPEN and CLOSE once the robot has
/// answered SYNC2.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandPhase {
    Sync,
    Session,
}

/// Whether the robot should send ENCODER packets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum EncoderMode {
    #[default]
    Off,
    /// One packet, then off.
    Once,
    Continuous,
}

/// A client command. Integer values are in the robot's units as the command table gives them (mm, mm/s, degrees,
/// deg/s, ...), signed where the command allows a sign.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Command {
    Sync0,
    Sync1,
    Sync2,
    Pulse,
    /// Start the robot's servers and SIPs. The value is the optional int argument (ARIA sends 1).
    Open(Option<i16>),
    /// End the session. The value is the optional int argument (ARIA sends 1).
    Close(Option<i16>),
    /// Motors on (true) or off.
    Enable(bool),
    /// Translational acceleration (+) or deceleration (-), mm/s².
    SetAccel(i16),
    /// Maximum translational velocity, mm/s.
    SetMaxVel(i16),
    /// Reset the odometry origin to 0, 0, 0.
    ResetOdometry,
    /// Translate by a distance, mm.
    Move(i16),
    /// Maximum rotational velocity, deg/s.
    SetMaxRotVel(i16),
    /// Translational velocity, mm/s, forward positive.
    Vel(i16),
    /// Turn to an absolute heading, degrees, counter-clockwise positive.
    Head(i16),
    /// Turn relative to the current heading, degrees, counter-clockwise positive.
    DeltaHead(i16),
    /// Ask for one CONFIG (0x20) packet.
    RequestConfig,
    /// ENCODER packets (0x90): 0 stop, 1 one packet, 2 and up continuous.
    Encoder(i16),
    /// Rotational velocity, deg/s, counter-clockwise positive.
    RotVel(i16),
    /// Rotational acceleration (+) or deceleration (-), deg/s².
    SetRotAccel(i16),
    /// Sonar on or off.
    Sonar(bool),
    /// Stop; motors stay enabled.
    Stop,
    /// Digital outputs: change the bits set in `mask` to the matching bits of `values`.
    DigOut {
        mask: u8,
        values: u8,
    },
    /// Independent wheel speeds in units of the model's Vel2Divisor (mm/s), left and right.
    Vel2 {
        left: i8,
        right: i8,
    },
    /// Bumpers that stall the motors: 0 none, 1 front, 2 rear, 3 both.
    BumpStall(i16),
    /// Switch the host serial port: 0 = 9600, 1 = 19200, 2 = 38400, 3 = 57600, 4 = 115200.
    HostBaud(i16),
    /// Emergency stop.
    EStop,
    /// GYROpac (0x98) packets on or off.
    Gyro(bool),
    /// Any other command, kept as it was.
    Other(RawCommand),
}

/// A command this crate does not interpret: its number and argument.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawCommand {
    number: u8,
    arg: Arg,
}

impl RawCommand {
    /// Fails if the argument cannot be encoded (an integer beyond ±65535 or an over-long string).
    pub fn new(number: u8, arg: Arg) -> Result<Self, EncodeError> {
        arg.encode()?;
        Ok(RawCommand { number, arg })
    }
    pub fn number(&self) -> u8 {
        self.number
    }
    pub fn arg(&self) -> &Arg {
        &self.arg
    }
}

fn int_arg(v: i16) -> Arg {
    Arg::Int(i32::from(v))
}

fn flag(v: bool) -> Arg {
    Arg::Int(i32::from(v))
}

impl Command {
    /// The command number and argument.
    pub fn parts(&self) -> (u8, Arg) {
        use number::*;
        let opt = |v: &Option<i16>| v.map_or(Arg::None, int_arg);
        match self {
            Command::Sync0 => (SYNC0, Arg::None),
            Command::Sync1 => (SYNC1, Arg::None),
            Command::Sync2 => (SYNC2, Arg::None),
            Command::Pulse => (PULSE, Arg::None),
            Command::Open(v) => (OPEN, opt(v)),
            Command::Close(v) => (CLOSE, opt(v)),
            Command::Enable(on) => (ENABLE, flag(*on)),
            Command::SetAccel(v) => (SETA, int_arg(*v)),
            Command::SetMaxVel(v) => (SETV, int_arg(*v)),
            Command::ResetOdometry => (SETO, Arg::None),
            Command::Move(v) => (MOVE, int_arg(*v)),
            Command::SetMaxRotVel(v) => (SETRV, int_arg(*v)),
            Command::Vel(v) => (VEL, int_arg(*v)),
            Command::Head(v) => (HEAD, int_arg(*v)),
            Command::DeltaHead(v) => (DHEAD, int_arg(*v)),
            Command::RequestConfig => (CONFIG, Arg::Int(1)),
            Command::Encoder(v) => (ENCODER, int_arg(*v)),
            Command::RotVel(v) => (RVEL, int_arg(*v)),
            Command::SetRotAccel(v) => (SETRA, int_arg(*v)),
            Command::Sonar(on) => (SONAR, flag(*on)),
            Command::Stop => (STOP, Arg::None),
            Command::DigOut { mask, values } => (DIGOUT, Arg::Int(i32::from(u16::from_be_bytes([*mask, *values])))),
            Command::Vel2 { left, right } => {
                // The word is sent through the signed-int path, so a negative left speed gives a negative word.
                let word = i16::from_be_bytes([*left as u8, *right as u8]);
                (VEL2, int_arg(word))
            }
            Command::BumpStall(v) => (BUMPSTALL, int_arg(*v)),
            Command::HostBaud(v) => (HOSTBAUD, int_arg(*v)),
            Command::EStop => (ESTOP, Arg::None),
            Command::Gyro(on) => (GYRO, flag(*on)),
            Command::Other(raw) => (raw.number, raw.arg.clone()),
        }
    }

    /// The command's frame.
    pub fn to_frame(&self) -> Frame {
        let (number, arg) = self.parts();
        // Every variant's argument is encodable: typed ones by construction, Other by RawCommand::new.
        Frame::new(number, arg.encode().unwrap_or_default())
    }

    /// The command's bytes on the wire.
    pub fn encode(&self) -> Vec<u8> {
        let frame = self.to_frame();
        encode_frame(frame.kind, &frame.payload).unwrap_or_default()
    }

    /// Reads a command frame; `phase` says whether numbers 0-2 are SYNC0-2 or PULSE/OPEN/CLOSE.
    pub fn decode(frame: &Frame, phase: CommandPhase) -> Result<Command, CommandError> {
        use number::*;
        let n = frame.kind;
        let arg = Arg::decode(&frame.payload)?;
        let int = || arg.int().ok_or(CommandError::MissingInt { number: n });
        let small = || -> Result<i16, CommandError> {
            let v = int()?;
            i16::try_from(v).map_err(|_| CommandError::OutOfRange { number: n, value: v })
        };
        let optional = || -> Result<Option<i16>, CommandError> {
            match arg {
                Arg::None | Arg::TypeOnly(_) => Ok(None),
                _ => small().map(Some),
            }
        };
        Ok(match (n, phase) {
            (0, CommandPhase::Sync) => Command::Sync0,
            (1, CommandPhase::Sync) => Command::Sync1,
            (2, CommandPhase::Sync) => Command::Sync2,
            (0, CommandPhase::Session) => Command::Pulse,
            (1, CommandPhase::Session) => Command::Open(optional()?),
            (2, CommandPhase::Session) => Command::Close(optional()?),
            (ENABLE, _) => Command::Enable(int()? != 0),
            (SETA, _) => Command::SetAccel(small()?),
            (SETV, _) => Command::SetMaxVel(small()?),
            // AMRISim also accepts x, y, th after SETO; the reset to the origin is what every robot does.
            (SETO, _) => Command::ResetOdometry,
            (MOVE, _) => Command::Move(small()?),
            (SETRV, _) => Command::SetMaxRotVel(small()?),
            (VEL, _) => Command::Vel(small()?),
            (HEAD, _) => Command::Head(small()?),
            (DHEAD, _) => Command::DeltaHead(small()?),
            (CONFIG, _) => Command::RequestConfig,
            (ENCODER, _) => Command::Encoder(small()?),
            (RVEL, _) => Command::RotVel(small()?),
            (SETRA, _) => Command::SetRotAccel(small()?),
            (SONAR, _) => Command::Sonar(int()? != 0),
            (STOP, _) => Command::Stop,
            (DIGOUT, _) => {
                let [mask, values] = (int()? as u16).to_be_bytes();
                Command::DigOut { mask, values }
            }
            (VEL2, _) => {
                // Rebuild the 16-bit word from sign and magnitude (or from an unsigned word some clients send),
                // then split it into the two signed bytes.
                let [left, right] = (int()? as u16).to_be_bytes();
                Command::Vel2 {
                    left: left as i8,
                    right: right as i8,
                }
            }
            (BUMPSTALL, _) => Command::BumpStall(small()?),
            (HOSTBAUD, _) => Command::HostBaud(small()?),
            (ESTOP, _) => Command::EStop,
            (GYRO, _) => Command::Gyro(int()? != 0),
            _ => Command::Other(RawCommand { number: n, arg }),
        })
    }

    /// The phase in which this command's number means this command.
    pub fn phase(&self) -> CommandPhase {
        match self {
            Command::Sync0 | Command::Sync1 | Command::Sync2 => CommandPhase::Sync,
            _ => CommandPhase::Session,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::packet::Decoder;

    fn decode_bytes(bytes: &[u8], phase: CommandPhase) -> Command {
        let mut d = Decoder::new();
        d.push(bytes);
        Command::decode(&d.next_frame().expect("a frame"), phase).expect("a command")
    }

    #[test]
    fn enable_matches_the_manual() {
        assert_eq!(
            Command::Enable(true).encode(),
            [0xFA, 0xFB, 0x06, 0x04, 0x3B, 0x01, 0x00, 0x05, 0x3B]
        );
        assert_eq!(
            decode_bytes(
                &[0xFA, 0xFB, 0x06, 0x04, 0x3B, 0x01, 0x00, 0x05, 0x3B],
                CommandPhase::Session
            ),
            Command::Enable(true)
        );
    }

    #[test]
    fn open_and_close_with_or_without_argument() {
        let aria_open = [0xFA, 0xFB, 0x06, 0x01, 0x3B, 0x01, 0x00, 0x02, 0x3B];
        let manual_open = [0xFA, 0xFB, 0x03, 0x01, 0x00, 0x01];
        assert_eq!(Command::Open(Some(1)).encode(), aria_open);
        assert_eq!(Command::Open(None).encode(), manual_open);
        assert_eq!(decode_bytes(&aria_open, CommandPhase::Session), Command::Open(Some(1)));
        assert_eq!(decode_bytes(&manual_open, CommandPhase::Session), Command::Open(None));
        assert_eq!(decode_bytes(&manual_open, CommandPhase::Sync), Command::Sync1);
        let close = Command::Close(Some(1)).encode();
        assert_eq!(decode_bytes(&close, CommandPhase::Session), Command::Close(Some(1)));
    }

    #[test]
    fn sync0_and_pulse_are_the_same_bytes() {
        assert_eq!(Command::Sync0.encode(), [0xFA, 0xFB, 0x03, 0x00, 0x00, 0x00]);
        assert_eq!(Command::Pulse.encode(), Command::Sync0.encode());
    }

    #[test]
    fn ros_seto_with_a_bare_type_byte() {
        let frame = Frame::new(number::SETO, [ARG_POSITIVE]);
        assert_eq!(
            Command::decode(&frame, CommandPhase::Session),
            Ok(Command::ResetOdometry)
        );
    }

    #[test]
    fn negative_ints_are_sign_in_type_and_magnitude() {
        let bytes = Command::RotVel(-100).encode();
        assert_eq!(&bytes[3..7], &[number::RVEL, ARG_NEGATIVE, 100, 0]);
        assert_eq!(decode_bytes(&bytes, CommandPhase::Session), Command::RotVel(-100));
        let min = Command::Vel(i16::MIN).encode();
        assert_eq!(&min[4..7], &[ARG_NEGATIVE, 0x00, 0x80]);
        assert_eq!(decode_bytes(&min, CommandPhase::Session), Command::Vel(i16::MIN));
    }

    #[test]
    fn vel2_negative_left_goes_through_the_negative_path() {
        // left -1, right +1: word 0xFF01 = -255, sent as 0x1B 255.
        let cmd = Command::Vel2 { left: -1, right: 1 };
        let bytes = cmd.encode();
        assert_eq!(&bytes[3..7], &[number::VEL2, ARG_NEGATIVE, 0xFF, 0x00]);
        assert_eq!(decode_bytes(&bytes, CommandPhase::Session), cmd);
        // The same word sent unsigned.
        let frame = Frame::new(number::VEL2, [ARG_POSITIVE, 0x01, 0xFF]);
        assert_eq!(Command::decode(&frame, CommandPhase::Session), Ok(cmd));
        // Both negative: -10, -20.
        let cmd = Command::Vel2 { left: -10, right: -20 };
        assert_eq!(decode_bytes(&cmd.encode(), CommandPhase::Session), cmd);
    }

    #[test]
    fn rejects_what_cannot_be_read() {
        let s = CommandPhase::Session;
        assert_eq!(
            Command::decode(&Frame::new(number::VEL, []), s),
            Err(CommandError::MissingInt { number: number::VEL })
        );
        assert_eq!(
            Command::decode(&Frame::new(number::VEL, [ARG_POSITIVE, 0xFF, 0xFF]), s),
            Err(CommandError::OutOfRange {
                number: number::VEL,
                value: 65535
            })
        );
        assert_eq!(
            Command::decode(&Frame::new(number::VEL, [0x42, 1, 0]), s),
            Err(CommandError::UnknownArgType(0x42))
        );
        assert_eq!(
            Arg::decode(&[ARG_STRING, 5, b'a']),
            Err(CommandError::TruncatedString {
                declared: 5,
                present: 1
            })
        );
    }

    #[test]
    fn string_commands_are_kept_raw_and_arias_nul_ignored() {
        let frame = Frame::new(number::SAY, [ARG_STRING, 2, 10, 20, 0]);
        let cmd = Command::decode(&frame, CommandPhase::Session).unwrap();
        assert_eq!(
            cmd,
            Command::Other(RawCommand::new(number::SAY, Arg::Str(vec![10, 20])).unwrap())
        );
        assert!(RawCommand::new(3, Arg::Int(70000)).is_err());
        assert!(RawCommand::new(3, Arg::Str(vec![b'x'; MAX_STRING_ARG + 1])).is_err());
    }

    #[test]
    fn short_int_is_its_low_byte() {
        let frame = Frame::new(number::VEL, [ARG_NEGATIVE, 7]);
        assert_eq!(Command::decode(&frame, CommandPhase::Session), Ok(Command::Vel(-7)));
    }
}
