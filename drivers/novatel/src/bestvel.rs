//! BESTVEL (ID 99): the receiver's best velocity, binary (44-byte body) and ASCII (8 fields).

use crate::enums::{PositionType, SolutionStatus};
use crate::fields::{split_fields, AsciiFields, BinReader, BinWriter, DecodeError};

/// The BESTVEL body.
#[derive(Clone, Debug, PartialEq)]
pub struct BestVel {
    pub solution_status: SolutionStatus,
    /// Velocity type (the position-type enumeration; DOPPLER_VELOCITY is 8).
    pub velocity_type: PositionType,
    /// Seconds by which the velocity is older than the header time.
    pub latency: f32,
    /// Differential age, seconds.
    pub diff_age: f32,
    /// Horizontal speed over ground, m/s.
    pub horizontal_speed: f64,
    /// Track over ground, degrees clockwise from true north.
    pub track: f64,
    /// Vertical speed, m/s, up positive.
    pub vertical_speed: f64,
    pub reserved: f32,
}

impl BestVel {
    /// Message ID.
    pub const ID: u16 = 99;
    /// Message name, without the format suffix.
    pub const NAME: &'static str = "BESTVEL";
    /// Body length in binary, bytes.
    pub const BINARY_LEN: usize = 44;
    /// Number of fields of the ASCII body.
    pub const ASCII_FIELDS: usize = 8;

    /// Decode a binary body (bytes after the header, before the CRC).
    pub fn from_binary(body: &[u8]) -> Result<Self, DecodeError> {
        let r = BinReader::new(Self::NAME, body, Self::BINARY_LEN)?;
        Ok(BestVel {
            solution_status: SolutionStatus(r.u32(0)?),
            velocity_type: PositionType(r.u32(4)?),
            latency: r.f32(8)?,
            diff_age: r.f32(12)?,
            horizontal_speed: r.f64(16)?,
            track: r.f64(24)?,
            vertical_speed: r.f64(32)?,
            reserved: r.f32(40)?,
        })
    }

    /// The binary body.
    pub fn to_binary(&self) -> Vec<u8> {
        let mut w = BinWriter::default();
        w.u32(self.solution_status.0)
            .u32(self.velocity_type.0)
            .f32(self.latency)
            .f32(self.diff_age)
            .f64(self.horizontal_speed)
            .f64(self.track)
            .f64(self.vertical_speed)
            .f32(self.reserved);
        w.buf
    }

    /// Decode the body text of an ASCII log (`sep` `,`) or of an abbreviated one (`sep` space).
    pub fn from_ascii(body: &str, sep: char) -> Result<Self, DecodeError> {
        let f = AsciiFields::new(Self::NAME, split_fields(body, sep), Self::ASCII_FIELDS)?;
        Ok(BestVel {
            solution_status: f.solution_status(0)?,
            velocity_type: f.position_type(1)?,
            latency: f.parse(2)?,
            diff_age: f.parse(3)?,
            horizontal_speed: f.parse(4)?,
            track: f.parse(5)?,
            vertical_speed: f.parse(6)?,
            reserved: f.parse(7)?,
        })
    }

    /// The ASCII body text as the receiver prints it.
    pub fn to_ascii(&self) -> String {
        format!(
            "{},{},{:.3},{:.3},{:.4},{:.6},{:.4},{:.1}",
            self.solution_status,
            self.velocity_type,
            self.latency,
            self.diff_age,
            self.horizontal_speed,
            self.track,
            self.vertical_speed,
            self.reserved
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn real_ascii_body_round_trips() {
        let real = "SOL_COMPUTED,DOPPLER_VELOCITY,0.150,0.000,0.0239,19.451947,-0.0290,0.0";
        let v = BestVel::from_ascii(real, ',').unwrap();
        assert_eq!(v.velocity_type, PositionType::DOPPLER_VELOCITY);
        assert_eq!(v.track, 19.451947);
        assert_eq!(v.to_ascii(), real);
        assert_eq!(BestVel::from_binary(&v.to_binary()).unwrap(), v);
    }
}
