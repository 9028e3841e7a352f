//! The ENCODER packet (type 0x90), sent after an ENCODER command: the raw left and right encoder counts.

use crate::packet::{encode_frame, EncodeError, Frame};
use crate::wire::{Reader, WireField};

/// Packet type of the ENCODER packet.
pub const ENCODER_TYPE: u8 = 0x90;

/// Raw encoder ticks since the robot's power-up, each a signed 32-bit counter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct EncoderPacket {
    pub left: i32,
    pub right: i32,
}

/// An ENCODER frame that cannot be read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EncoderPacketError {
    #[error("packet type 0x{0:02X} is not an ENCODER packet")]
    WrongType(u8),
    #[error("ENCODER packet has {0} bytes, needs 8")]
    Short(usize),
}

impl EncoderPacket {
    pub fn decode(frame: &Frame) -> Result<EncoderPacket, EncoderPacketError> {
        if frame.kind != ENCODER_TYPE {
            return Err(EncoderPacketError::WrongType(frame.kind));
        }
        let mut r = Reader::new(&frame.payload);
        match (i32::read(&mut r), i32::read(&mut r)) {
            (Some(left), Some(right)) => Ok(EncoderPacket { left, right }),
            _ => Err(EncoderPacketError::Short(frame.payload.len())),
        }
    }

    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        let mut payload = Vec::with_capacity(8);
        self.left.write(&mut payload)?;
        self.right.write(&mut payload)?;
        encode_frame(ENCODER_TYPE, &payload)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn little_endian_signed_counts() {
        let p = EncoderPacket {
            left: -2,
            right: 0x0102_0304,
        };
        let bytes = p.encode().unwrap();
        assert_eq!(&bytes[3..12], &[0x90, 0xFE, 0xFF, 0xFF, 0xFF, 0x04, 0x03, 0x02, 0x01]);
        assert_eq!(EncoderPacket::decode(&Frame::new(0x90, bytes[4..12].to_vec())), Ok(p));
        assert_eq!(
            EncoderPacket::decode(&Frame::new(0x90, vec![0; 7])),
            Err(EncoderPacketError::Short(7))
        );
    }
}
