//! BESTPOS (ID 42): the receiver's best position, binary (72-byte body) and ASCII (21 fields).

use crate::enums::{Datum, PositionType, SolutionStatus};
use crate::fields::{split_fields, AsciiFields, BinReader, BinWriter, DecodeError};
use crate::solution_tail::SolutionTail;

/// The BESTPOS body.
#[derive(Clone, Debug, PartialEq)]
pub struct BestPos {
    pub solution_status: SolutionStatus,
    pub position_type: PositionType,
    /// Degrees, north positive.
    pub lat: f64,
    /// Degrees, east positive.
    pub lon: f64,
    /// Height above mean sea level, metres (ellipsoidal height = this + undulation).
    pub height_msl: f64,
    /// Geoid undulation (geoid minus ellipsoid), metres.
    pub undulation: f32,
    pub datum: Datum,
    /// 1-sigma errors, metres.
    pub lat_sigma: f32,
    pub lon_sigma: f32,
    pub height_sigma: f32,
    /// Base station, ages, satellite counts and signal masks.
    pub tail: SolutionTail,
}

impl BestPos {
    /// Message ID.
    pub const ID: u16 = 42;
    /// Message name, without the format suffix.
    pub const NAME: &'static str = "BESTPOS";
    /// Body length in binary, bytes.
    pub const BINARY_LEN: usize = 72;
    /// Number of fields of the ASCII body.
    pub const ASCII_FIELDS: usize = 21;

    /// Decode a binary body (bytes after the header, before the CRC).
    pub fn from_binary(body: &[u8]) -> Result<Self, DecodeError> {
        let r = BinReader::new(Self::NAME, body, Self::BINARY_LEN)?;
        Ok(BestPos {
            solution_status: SolutionStatus(r.u32(0)?),
            position_type: PositionType(r.u32(4)?),
            lat: r.f64(8)?,
            lon: r.f64(16)?,
            height_msl: r.f64(24)?,
            undulation: r.f32(32)?,
            datum: Datum(r.u32(36)?),
            lat_sigma: r.f32(40)?,
            lon_sigma: r.f32(44)?,
            height_sigma: r.f32(48)?,
            tail: SolutionTail::read(&r, 52)?,
        })
    }

    /// The binary body.
    pub fn to_binary(&self) -> Vec<u8> {
        let mut w = BinWriter::default();
        w.u32(self.solution_status.0)
            .u32(self.position_type.0)
            .f64(self.lat)
            .f64(self.lon)
            .f64(self.height_msl)
            .f32(self.undulation)
            .u32(self.datum.0)
            .f32(self.lat_sigma)
            .f32(self.lon_sigma)
            .f32(self.height_sigma);
        self.tail.write(&mut w);
        w.buf
    }

    /// From the body text of an ASCII log (comma-separated) or of an abbreviated one (space-separated).
    pub fn from_ascii(body: &str, sep: char) -> Result<Self, DecodeError> {
        let f = AsciiFields::new(Self::NAME, split_fields(body, sep), Self::ASCII_FIELDS)?;
        Ok(BestPos {
            solution_status: f.solution_status(0)?,
            position_type: f.position_type(1)?,
            lat: f.parse(2)?,
            lon: f.parse(3)?,
            height_msl: f.parse(4)?,
            undulation: f.parse(5)?,
            datum: f.datum(6)?,
            lat_sigma: f.parse(7)?,
            lon_sigma: f.parse(8)?,
            height_sigma: f.parse(9)?,
            tail: SolutionTail::parse(&f, 10)?,
        })
    }

    /// The ASCII body text as a receiver prints it (precision of the OEMV/OEM7 firmware).
    pub fn to_ascii(&self) -> String {
        format!(
            "{},{},{:.11},{:.11},{:.4},{:.4},{},{:.4},{:.4},{:.4},{}",
            self.solution_status,
            self.position_type,
            self.lat,
            self.lon,
            self.height_msl,
            self.undulation,
            self.datum,
            self.lat_sigma,
            self.lon_sigma,
            self.height_sigma,
            self.tail.to_ascii()
        )
    }

    /// Ellipsoidal (WGS-84) height, metres.
    pub fn height_ellipsoid(&self) -> f64 {
        self.height_msl + self.undulation as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const REAL: &str = "SOL_COMPUTED,SINGLE,32.59535998647,-85.29567377157,200.9142,-29.2000,WGS84,1.3042,1.2961,3.1010,\"\",0.000,0.000,11,10,0,0,0,06,00,03";

    #[test]
    fn real_ascii_body_decodes_and_prints_back() {
        let p = BestPos::from_ascii(REAL, ',').unwrap();
        assert_eq!(p.position_type, PositionType::SINGLE);
        assert_eq!(p.lat, 32.59535998647);
        assert_eq!(p.tail.satellites_in_solution, 10);
        assert_eq!(p.tail.extended_status, 6);
        assert_eq!(p.to_ascii(), REAL);
        assert_eq!(BestPos::from_binary(&p.to_binary()).unwrap(), p);
    }

    #[test]
    fn short_bodies_are_errors() {
        assert!(BestPos::from_binary(&[0; 71]).is_err());
        assert!(BestPos::from_ascii("SOL_COMPUTED,SINGLE", ',').is_err());
    }
}
