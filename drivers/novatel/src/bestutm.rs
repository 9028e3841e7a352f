//! BESTUTM (ID 726): the best position in UTM coordinates, binary (80 bytes) and ASCII (23 fields). Decoded so the
//! vendor's own regression capture (NovAtel EDIE's BESTUTMBIN.GPS) can serve as an oracle for the framer.

use crate::enums::{Datum, PositionType, SolutionStatus};
use crate::fields::{split_fields, AsciiFields, BinReader, BinWriter, DecodeError};
use crate::solution_tail::SolutionTail;

/// The BESTUTM body.
#[derive(Clone, Debug, PartialEq)]
pub struct BestUtm {
    pub solution_status: SolutionStatus,
    pub position_type: PositionType,
    pub zone_number: u32,
    /// Latitude band letter (binary: the character code in a u32).
    pub zone_letter: u32,
    pub northing: f64,
    pub easting: f64,
    pub height_msl: f64,
    pub undulation: f32,
    pub datum: Datum,
    pub northing_sigma: f32,
    pub easting_sigma: f32,
    pub height_sigma: f32,
    /// Base station, ages, satellite counts and signal masks.
    pub tail: SolutionTail,
}

impl BestUtm {
    /// Message ID.
    pub const ID: u16 = 726;
    /// Message name, without the format suffix.
    pub const NAME: &'static str = "BESTUTM";
    /// Body length in binary, bytes.
    pub const BINARY_LEN: usize = 80;
    /// Number of fields of the ASCII body.
    pub const ASCII_FIELDS: usize = 23;

    /// Decode a binary body (bytes after the header, before the CRC).
    pub fn from_binary(body: &[u8]) -> Result<Self, DecodeError> {
        let r = BinReader::new(Self::NAME, body, Self::BINARY_LEN)?;
        Ok(BestUtm {
            solution_status: SolutionStatus(r.u32(0)?),
            position_type: PositionType(r.u32(4)?),
            zone_number: r.u32(8)?,
            zone_letter: r.u32(12)?,
            northing: r.f64(16)?,
            easting: r.f64(24)?,
            height_msl: r.f64(32)?,
            undulation: r.f32(40)?,
            datum: Datum(r.u32(44)?),
            northing_sigma: r.f32(48)?,
            easting_sigma: r.f32(52)?,
            height_sigma: r.f32(56)?,
            tail: SolutionTail::read(&r, 60)?,
        })
    }

    /// The binary body.
    pub fn to_binary(&self) -> Vec<u8> {
        let mut w = BinWriter::default();
        w.u32(self.solution_status.0)
            .u32(self.position_type.0)
            .u32(self.zone_number)
            .u32(self.zone_letter)
            .f64(self.northing)
            .f64(self.easting)
            .f64(self.height_msl)
            .f32(self.undulation)
            .u32(self.datum.0)
            .f32(self.northing_sigma)
            .f32(self.easting_sigma)
            .f32(self.height_sigma);
        self.tail.write(&mut w);
        w.buf
    }

    /// Decode the body text of an ASCII log (`sep` `,`) or of an abbreviated one (`sep` space).
    pub fn from_ascii(body: &str, sep: char) -> Result<Self, DecodeError> {
        let f = AsciiFields::new(Self::NAME, split_fields(body, sep), Self::ASCII_FIELDS)?;
        let letter = f.str(3)?;
        let zone_letter = match letter.as_bytes() {
            [c] if c.is_ascii_uppercase() => *c as u32,
            _ => {
                return Err(DecodeError::BadField {
                    message: Self::NAME,
                    index: 3,
                    field: letter.to_string(),
                })
            }
        };
        Ok(BestUtm {
            solution_status: f.solution_status(0)?,
            position_type: f.position_type(1)?,
            zone_number: f.parse(2)?,
            zone_letter,
            northing: f.parse(4)?,
            easting: f.parse(5)?,
            height_msl: f.parse(6)?,
            undulation: f.parse(7)?,
            datum: f.datum(8)?,
            northing_sigma: f.parse(9)?,
            easting_sigma: f.parse(10)?,
            height_sigma: f.parse(11)?,
            tail: SolutionTail::parse(&f, 12)?,
        })
    }

    /// The ASCII body text as the receiver prints it.
    pub fn to_ascii(&self) -> String {
        format!(
            "{},{},{},{},{:.4},{:.4},{:.4},{:.4},{},{:.4},{:.4},{:.4},{}",
            self.solution_status,
            self.position_type,
            self.zone_number,
            char::from_u32(self.zone_letter).unwrap_or('?'),
            self.northing,
            self.easting,
            self.height_msl,
            self.undulation,
            self.datum,
            self.northing_sigma,
            self.easting_sigma,
            self.height_sigma,
            self.tail.to_ascii()
        )
    }
}
