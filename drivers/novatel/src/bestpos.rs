//! BESTPOS (ID 42): the receiver's best position, binary (72-byte body) and ASCII (21 fields).

use crate::enums::{Datum, PositionType, SolutionStatus};
use crate::fields::{split_fields, station_id_bytes, station_id_text, AsciiFields, BinReader, BinWriter, DecodeError};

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
    /// Base station ID, raw (ASCII shows it up to the first NUL).
    pub station_id: [u8; 4],
    /// Differential age, seconds.
    pub diff_age: f32,
    /// Solution age, seconds.
    pub solution_age: f32,
    pub satellites_tracked: u8,
    pub satellites_in_solution: u8,
    pub satellites_l1: u8,
    pub satellites_multi: u8,
    pub reserved: u8,
    pub extended_status: u8,
    pub galileo_beidou_mask: u8,
    pub gps_glonass_mask: u8,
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
            station_id: r.array4(52)?,
            diff_age: r.f32(56)?,
            solution_age: r.f32(60)?,
            satellites_tracked: r.u8(64)?,
            satellites_in_solution: r.u8(65)?,
            satellites_l1: r.u8(66)?,
            satellites_multi: r.u8(67)?,
            reserved: r.u8(68)?,
            extended_status: r.u8(69)?,
            galileo_beidou_mask: r.u8(70)?,
            gps_glonass_mask: r.u8(71)?,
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
            .f32(self.height_sigma)
            .bytes(&self.station_id)
            .f32(self.diff_age)
            .f32(self.solution_age)
            .u8(self.satellites_tracked)
            .u8(self.satellites_in_solution)
            .u8(self.satellites_l1)
            .u8(self.satellites_multi)
            .u8(self.reserved)
            .u8(self.extended_status)
            .u8(self.galileo_beidou_mask)
            .u8(self.gps_glonass_mask);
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
            station_id: station_id_bytes(f.quoted(10)?),
            diff_age: f.parse(11)?,
            solution_age: f.parse(12)?,
            satellites_tracked: f.parse(13)?,
            satellites_in_solution: f.parse(14)?,
            satellites_l1: f.parse(15)?,
            satellites_multi: f.parse(16)?,
            reserved: f.parse(17)?,
            extended_status: f.hex_u8(18)?,
            galileo_beidou_mask: f.hex_u8(19)?,
            gps_glonass_mask: f.hex_u8(20)?,
        })
    }

    /// The ASCII body text as a receiver prints it (precision of the OEMV/OEM7 firmware).
    pub fn to_ascii(&self) -> String {
        format!(
            "{},{},{:.11},{:.11},{:.4},{:.4},{},{:.4},{:.4},{:.4},\"{}\",{:.3},{:.3},{},{},{},{},{},{:02x},{:02x},{:02x}",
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
            station_id_text(&self.station_id),
            self.diff_age,
            self.solution_age,
            self.satellites_tracked,
            self.satellites_in_solution,
            self.satellites_l1,
            self.satellites_multi,
            self.reserved,
            self.extended_status,
            self.galileo_beidou_mask,
            self.gps_glonass_mask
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
        assert_eq!(p.satellites_in_solution, 10);
        assert_eq!(p.extended_status, 6);
        assert_eq!(p.to_ascii(), REAL);
        assert_eq!(BestPos::from_binary(&p.to_binary()).unwrap(), p);
    }

    #[test]
    fn short_bodies_are_errors() {
        assert!(BestPos::from_binary(&[0; 71]).is_err());
        assert!(BestPos::from_ascii("SOL_COMPUTED,SINGLE", ',').is_err());
    }
}
