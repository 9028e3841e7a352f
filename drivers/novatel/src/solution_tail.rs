//! The block that closes BESTPOS and BESTUTM alike (and, in NovAtel's layout, every "best solution" log): the base
//! station, the solution's ages, the satellite counts and the signal masks. One type, so the two logs cannot drift
//! apart in how they read or print it.

use crate::fields::{station_id_bytes, station_id_text, AsciiFields, BinReader, BinWriter, DecodeError};

/// Base station, ages, satellite counts and signal masks of a position solution.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SolutionTail {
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

impl SolutionTail {
    /// Length in a binary body, bytes.
    pub const BINARY_LEN: usize = 20;
    /// Number of fields in an ASCII body.
    pub const ASCII_FIELDS: usize = 11;

    /// Reads the block starting at byte `at` of a binary body.
    pub fn read(r: &BinReader, at: usize) -> Result<Self, DecodeError> {
        Ok(SolutionTail {
            station_id: r.array4(at)?,
            diff_age: r.f32(at + 4)?,
            solution_age: r.f32(at + 8)?,
            satellites_tracked: r.u8(at + 12)?,
            satellites_in_solution: r.u8(at + 13)?,
            satellites_l1: r.u8(at + 14)?,
            satellites_multi: r.u8(at + 15)?,
            reserved: r.u8(at + 16)?,
            extended_status: r.u8(at + 17)?,
            galileo_beidou_mask: r.u8(at + 18)?,
            gps_glonass_mask: r.u8(at + 19)?,
        })
    }

    /// Appends the block to a binary body.
    pub fn write(&self, w: &mut BinWriter) {
        w.bytes(&self.station_id)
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
    }

    /// Parses the block starting at field `at` of an ASCII body.
    pub fn parse(f: &AsciiFields, at: usize) -> Result<Self, DecodeError> {
        Ok(SolutionTail {
            station_id: station_id_bytes(f.quoted(at)?),
            diff_age: f.parse(at + 1)?,
            solution_age: f.parse(at + 2)?,
            satellites_tracked: f.parse(at + 3)?,
            satellites_in_solution: f.parse(at + 4)?,
            satellites_l1: f.parse(at + 5)?,
            satellites_multi: f.parse(at + 6)?,
            reserved: f.parse(at + 7)?,
            extended_status: f.hex_u8(at + 8)?,
            galileo_beidou_mask: f.hex_u8(at + 9)?,
            gps_glonass_mask: f.hex_u8(at + 10)?,
        })
    }

    /// The block's ASCII fields, comma-separated, as the receiver prints them.
    pub fn to_ascii(&self) -> String {
        format!(
            "\"{}\",{:.3},{:.3},{},{},{},{},{},{:02x},{:02x},{:02x}",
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
}
