//! POSB / POSA (OEM3 message ID 1): the MiLLennium-generation "computed position" log of the paper's NovAtel
//! 3111RE, binary (88 bytes including its 12-byte header, XOR checksum) and ASCII (`$POSA,...*hh`, 11 fields).
//!
//! The field layout past latitude is inferred from the manual's stated sizes (see the spec, 1.11); there is no
//! public POSB capture to check it against.

use crate::crc32::xor8;
use crate::enums::{Datum, SolutionStatus};
use crate::fields::{split_fields, AsciiFields, BinReader, BinWriter, DecodeError};

/// Sync bytes of an OEM3 binary message.
pub const OEM3_SYNC: [u8; 3] = [0xAA, 0x44, 0x11];

/// The OEM3 computed position.
#[derive(Clone, Debug, PartialEq)]
pub struct Oem3Pos {
    pub week: i32,
    /// Seconds of the GPS week.
    pub seconds: f64,
    pub lat: f64,
    pub lon: f64,
    /// Height above mean sea level, metres.
    pub height_msl: f64,
    pub undulation: f64,
    pub datum: Datum,
    pub lat_sigma: f64,
    pub lon_sigma: f64,
    pub height_sigma: f64,
    /// 0 is a computed solution, as on OEM4+.
    pub solution_status: SolutionStatus,
}

impl Oem3Pos {
    /// Message ID.
    pub const ID: u32 = 1;
    /// Body length in binary, bytes.
    pub const BINARY_LEN: usize = 88;
    /// Number of fields of the ASCII body.
    pub const ASCII_FIELDS: usize = 11;

    /// Decode a whole POSB message (header included; the framer has checked its XOR).
    pub fn from_posb(message: &[u8]) -> Result<Self, DecodeError> {
        let r = BinReader::new("POSB", message, Self::BINARY_LEN)?;
        Ok(Oem3Pos {
            week: r.i32(12)?,
            seconds: r.f64(16)?,
            lat: r.f64(24)?,
            lon: r.f64(32)?,
            height_msl: r.f64(40)?,
            undulation: r.f64(48)?,
            datum: Datum(r.i32(56)? as u32),
            lat_sigma: r.f64(60)?,
            lon_sigma: r.f64(68)?,
            height_sigma: r.f64(76)?,
            solution_status: SolutionStatus(r.i32(84)? as u32),
        })
    }

    /// The whole POSB message with its checksum byte set so the XOR of all bytes is 0.
    pub fn to_posb(&self) -> Vec<u8> {
        let mut w = BinWriter::default();
        w.bytes(&OEM3_SYNC)
            .u8(0)
            .u32(Self::ID)
            .u32(Self::BINARY_LEN as u32)
            .i32(self.week)
            .f64(self.seconds)
            .f64(self.lat)
            .f64(self.lon)
            .f64(self.height_msl)
            .f64(self.undulation)
            .i32(self.datum.0 as i32)
            .f64(self.lat_sigma)
            .f64(self.lon_sigma)
            .f64(self.height_sigma)
            .i32(self.solution_status.0 as i32);
        let mut m = w.buf;
        m[3] = xor8(&m);
        m
    }

    /// From the fields of a `$POSA` line (the text after `POSA,` up to `*`).
    pub fn from_posa(fields: &str) -> Result<Self, DecodeError> {
        let f = AsciiFields::new("POSA", split_fields(fields, ','), Self::ASCII_FIELDS)?;
        let datum: u32 = f.parse(6)?;
        let status: u32 = f.parse(10)?;
        Ok(Oem3Pos {
            week: f.parse(0)?,
            seconds: f.parse(1)?,
            lat: f.parse(2)?,
            lon: f.parse(3)?,
            height_msl: f.parse(4)?,
            undulation: f.parse(5)?,
            datum: Datum(datum),
            lat_sigma: f.parse(7)?,
            lon_sigma: f.parse(8)?,
            height_sigma: f.parse(9)?,
            solution_status: SolutionStatus(status),
        })
    }

    /// The whole `$POSA,...*hh` line without line end.
    pub fn to_posa(&self) -> String {
        let inner = format!(
            "POSA,{},{:.2},{:.8},{:.8},{:.3},{:.3},{},{:.3},{:.3},{:.3},{}",
            self.week,
            self.seconds,
            self.lat,
            self.lon,
            self.height_msl,
            self.undulation,
            self.datum.0,
            self.lat_sigma,
            self.lon_sigma,
            self.height_sigma,
            self.solution_status.0
        );
        format!("${inner}*{:02X}", xor8(inner.as_bytes()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MANUAL_POSA: &str =
        "$POSA,637,511251.00,51.11161847,-114.03922149,1072.436,-16.198,61,26.636,6.758,78.459,0*12";

    #[test]
    fn manual_example_decodes_and_prints_back() {
        let fields = &MANUAL_POSA["$POSA,".len()..MANUAL_POSA.len() - 3];
        let p = Oem3Pos::from_posa(fields).unwrap();
        assert_eq!(p.week, 637);
        assert_eq!(p.lon, -114.03922149);
        assert_eq!(p.datum, Datum::WGS84);
        assert_eq!(p.to_posa(), MANUAL_POSA);
    }

    #[test]
    fn posb_round_trips_with_zero_xor() {
        let p = Oem3Pos::from_posa("637,511251.00,51.11161847,-114.03922149,1072.436,-16.198,61,26.636,6.758,78.459,0")
            .unwrap();
        let m = p.to_posb();
        assert_eq!(m.len(), 88);
        assert_eq!(xor8(&m), 0);
        assert_eq!(Oem3Pos::from_posb(&m).unwrap(), p);
    }
}
