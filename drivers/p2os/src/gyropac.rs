//! The GYROpac (type 0x98), sent after GYRO 1 just before each SIP: the analog gyro's 10-bit readings taken every
//! 25 ms since the last packet, each with a temperature byte.
//!
//! Readings rest near 512 (drifting with temperature); below the rest value is a counter-clockwise turn.

use crate::packet::{encode_frame, EncodeError, Frame, MAX_PAYLOAD};
use crate::wire::{Reader, WireField};

/// Packet type of the GYROpac.
pub const GYRO_TYPE: u8 = 0x98;
/// The firmware's gyro sampling period, seconds.
pub const GYRO_SAMPLE_PERIOD: f64 = 0.025;
/// Most readings one packet can carry.
pub const MAX_GYRO_READINGS: usize = (MAX_PAYLOAD - 1) / 3;

/// One gyro sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct GyroReading {
    /// 10-bit ADC value, 0-1023 over 0-5 V.
    pub rate: u16,
    /// Temperature, 0-255 (uncalibrated).
    pub temperature: u8,
}

/// The readings of one GYROpac, oldest first.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct GyroPacket {
    pub readings: Vec<GyroReading>,
}

/// A GYROpac frame that cannot be read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum GyroPacketError {
    #[error("packet type 0x{0:02X} is not a GYROpac")]
    WrongType(u8),
    #[error("GYROpac declares {declared} readings but has bytes for {present}")]
    Truncated { declared: usize, present: usize },
}

impl GyroPacket {
    pub fn decode(frame: &Frame) -> Result<GyroPacket, GyroPacketError> {
        if frame.kind != GYRO_TYPE {
            return Err(GyroPacketError::WrongType(frame.kind));
        }
        let mut r = Reader::new(&frame.payload);
        let declared = usize::from(u8::read(&mut r).ok_or(GyroPacketError::Truncated {
            declared: 1,
            present: 0,
        })?);
        let present = r.remaining() / 3;
        if present < declared {
            return Err(GyroPacketError::Truncated { declared, present });
        }
        let readings = (0..declared)
            .filter_map(|_| {
                Some(GyroReading {
                    rate: u16::read(&mut r)?,
                    temperature: u8::read(&mut r)?,
                })
            })
            .collect();
        Ok(GyroPacket { readings })
    }

    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        if self.readings.len() > MAX_GYRO_READINGS {
            return Err(EncodeError::TooLong {
                len: 1 + 3 * self.readings.len(),
            });
        }
        let mut payload = vec![self.readings.len() as u8];
        for g in &self.readings {
            g.rate.write(&mut payload)?;
            payload.push(g.temperature);
        }
        encode_frame(GYRO_TYPE, &payload)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn count_then_three_byte_records() {
        let p = GyroPacket {
            readings: vec![
                GyroReading {
                    rate: 512,
                    temperature: 30,
                },
                GyroReading {
                    rate: 1023,
                    temperature: 31,
                },
            ],
        };
        let bytes = p.encode().unwrap();
        assert_eq!(&bytes[3..11], &[0x98, 2, 0x00, 0x02, 30, 0xFF, 0x03, 31]);
        assert_eq!(GyroPacket::decode(&Frame::new(0x98, bytes[4..11].to_vec())), Ok(p));
        assert_eq!(
            GyroPacket::decode(&Frame::new(0x98, vec![3, 0, 2, 30, 1])),
            Err(GyroPacketError::Truncated {
                declared: 3,
                present: 1
            })
        );
        assert!(GyroPacket {
            readings: vec![GyroReading::default(); MAX_GYRO_READINGS + 1]
        }
        .encode()
        .is_err());
    }
}
