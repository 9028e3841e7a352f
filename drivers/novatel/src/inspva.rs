//! INSPVA (ID 507, 88 bytes, 12 fields) and INSPVAX (ID 1465, 126 bytes, 23 fields): the SPAN receivers' inertial
//! position, velocity and attitude. A GNSS+INS receiver's best position, used like BESTPOS when present.

use crate::enums::{InsStatus, PositionType};
use crate::fields::{split_fields, AsciiFields, BinReader, BinWriter, DecodeError};

/// The INSPVA body.
#[derive(Clone, Debug, PartialEq)]
pub struct InsPva {
    pub week: u32,
    /// Seconds of the week (the log's own, finer time tag).
    pub seconds: f64,
    pub lat: f64,
    pub lon: f64,
    /// Ellipsoidal height, metres.
    pub height: f64,
    pub motion: InsMotion,
    pub status: InsStatus,
}

/// The velocity and attitude INSPVA and INSPVAX both carry, in the same order and, in binary, at the same offset. One
/// type, so the two logs cannot drift apart in how they read or write it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct InsMotion {
    /// Metres per second.
    pub north_velocity: f64,
    pub east_velocity: f64,
    pub up_velocity: f64,
    /// Degrees.
    pub roll: f64,
    pub pitch: f64,
    /// Degrees clockwise from north.
    pub azimuth: f64,
}

impl InsMotion {
    /// Number of fields in an ASCII body.
    const ASCII_FIELDS: usize = 6;

    /// The six values in the logs' order.
    fn from_values([north_velocity, east_velocity, up_velocity, roll, pitch, azimuth]: [f64; 6]) -> Self {
        InsMotion {
            north_velocity,
            east_velocity,
            up_velocity,
            roll,
            pitch,
            azimuth,
        }
    }

    fn values(&self) -> [f64; 6] {
        [
            self.north_velocity,
            self.east_velocity,
            self.up_velocity,
            self.roll,
            self.pitch,
            self.azimuth,
        ]
    }

    /// Reads the block from a binary body of either log (eight bytes a value from byte 36).
    fn read(r: &BinReader) -> Result<Self, DecodeError> {
        let mut values = [0.0; 6];
        for (i, v) in values.iter_mut().enumerate() {
            *v = r.f64(36 + 8 * i)?;
        }
        Ok(Self::from_values(values))
    }

    fn write(&self, w: &mut BinWriter) {
        for v in self.values() {
            w.f64(v);
        }
    }

    /// Reads the block from ASCII field `first` on.
    fn parse(f: &AsciiFields, first: usize) -> Result<Self, DecodeError> {
        let mut values = [0.0; 6];
        for (i, v) in values.iter_mut().enumerate() {
            *v = f.parse(first + i)?;
        }
        Ok(Self::from_values(values))
    }

    /// The block's ASCII fields, velocities with `velocity_decimals` decimals, attitude with nine, as each log prints
    /// them.
    fn print(&self, velocity_decimals: usize) -> String {
        let [north, east, up, roll, pitch, azimuth] = self.values();
        let p = velocity_decimals;
        format!("{north:.p$},{east:.p$},{up:.p$},{roll:.9},{pitch:.9},{azimuth:.9}")
    }
}

impl InsPva {
    /// Message ID.
    pub const ID: u16 = 507;
    /// Message name, without the format suffix.
    pub const NAME: &'static str = "INSPVA";
    /// Body length in binary, bytes.
    pub const BINARY_LEN: usize = 88;
    /// Number of fields of the ASCII body.
    pub const ASCII_FIELDS: usize = 12;

    /// Decode a binary body (bytes after the header, before the CRC).
    pub fn from_binary(body: &[u8]) -> Result<Self, DecodeError> {
        let r = BinReader::new(Self::NAME, body, Self::BINARY_LEN)?;
        Ok(InsPva {
            week: r.u32(0)?,
            seconds: r.f64(4)?,
            lat: r.f64(12)?,
            lon: r.f64(20)?,
            height: r.f64(28)?,
            motion: InsMotion::read(&r)?,
            status: InsStatus(r.u32(84)?),
        })
    }

    /// The binary body.
    pub fn to_binary(&self) -> Vec<u8> {
        let mut w = BinWriter::default();
        w.u32(self.week)
            .f64(self.seconds)
            .f64(self.lat)
            .f64(self.lon)
            .f64(self.height);
        self.motion.write(&mut w);
        w.u32(self.status.0);
        w.buf
    }

    /// Decode the body text of an ASCII log (`sep` `,`) or of an abbreviated one (`sep` space).
    pub fn from_ascii(body: &str, sep: char) -> Result<Self, DecodeError> {
        let f = AsciiFields::new(Self::NAME, split_fields(body, sep), Self::ASCII_FIELDS)?;
        Ok(InsPva {
            week: f.parse(0)?,
            seconds: f.parse(1)?,
            lat: f.parse(2)?,
            lon: f.parse(3)?,
            height: f.parse(4)?,
            motion: InsMotion::parse(&f, 5)?,
            status: f.ins_status(5 + InsMotion::ASCII_FIELDS)?,
        })
    }

    /// The ASCII body text as the receiver prints it.
    pub fn to_ascii(&self) -> String {
        format!(
            "{},{:.9},{:.9},{:.9},{:.9},{},{}",
            self.week,
            self.seconds,
            self.lat,
            self.lon,
            self.height,
            self.motion.print(9),
            self.status
        )
    }
}

/// The INSPVAX body: INSPVA plus position type, undulation and 1-sigma errors.
#[derive(Clone, Debug, PartialEq)]
pub struct InsPvaX {
    pub status: InsStatus,
    pub position_type: PositionType,
    pub lat: f64,
    pub lon: f64,
    /// Height above mean sea level, metres.
    pub height_msl: f64,
    pub undulation: f32,
    pub motion: InsMotion,
    /// 1-sigma: lat, lon, height (m), north, east, up velocity (m/s), roll, pitch, azimuth (deg).
    pub sigmas: [f32; 9],
    pub extended_status: u32,
    /// Seconds since the last INS update.
    pub time_since_update: u16,
}

impl InsPvaX {
    /// Message ID.
    pub const ID: u16 = 1465;
    /// Message name, without the format suffix.
    pub const NAME: &'static str = "INSPVAX";
    /// Body length in binary, bytes.
    pub const BINARY_LEN: usize = 126;
    /// Number of fields of the ASCII body.
    pub const ASCII_FIELDS: usize = 23;

    /// Decode a binary body (bytes after the header, before the CRC).
    pub fn from_binary(body: &[u8]) -> Result<Self, DecodeError> {
        let r = BinReader::new(Self::NAME, body, Self::BINARY_LEN)?;
        let mut sigmas = [0f32; 9];
        for (i, s) in sigmas.iter_mut().enumerate() {
            *s = r.f32(84 + 4 * i)?;
        }
        Ok(InsPvaX {
            status: InsStatus(r.u32(0)?),
            position_type: PositionType(r.u32(4)?),
            lat: r.f64(8)?,
            lon: r.f64(16)?,
            height_msl: r.f64(24)?,
            undulation: r.f32(32)?,
            motion: InsMotion::read(&r)?,
            sigmas,
            extended_status: r.u32(120)?,
            time_since_update: r.u16(124)?,
        })
    }

    /// The binary body.
    pub fn to_binary(&self) -> Vec<u8> {
        let mut w = BinWriter::default();
        w.u32(self.status.0)
            .u32(self.position_type.0)
            .f64(self.lat)
            .f64(self.lon)
            .f64(self.height_msl)
            .f32(self.undulation);
        self.motion.write(&mut w);
        for s in self.sigmas {
            w.f32(s);
        }
        w.u32(self.extended_status).u16(self.time_since_update);
        w.buf
    }

    /// Decode the body text of an ASCII log (`sep` `,`) or of an abbreviated one (`sep` space).
    pub fn from_ascii(body: &str, sep: char) -> Result<Self, DecodeError> {
        let f = AsciiFields::new(Self::NAME, split_fields(body, sep), Self::ASCII_FIELDS)?;
        let mut sigmas = [0f32; 9];
        for (i, s) in sigmas.iter_mut().enumerate() {
            *s = f.parse(12 + i)?;
        }
        Ok(InsPvaX {
            status: f.ins_status(0)?,
            position_type: f.position_type(1)?,
            lat: f.parse(2)?,
            lon: f.parse(3)?,
            height_msl: f.parse(4)?,
            undulation: f.parse(5)?,
            motion: InsMotion::parse(&f, 6)?,
            sigmas,
            extended_status: f.hex_u32(21)?,
            time_since_update: f.parse(22)?,
        })
    }

    /// The ASCII body text as the receiver prints it.
    pub fn to_ascii(&self) -> String {
        let sig: Vec<String> = self.sigmas.iter().map(|s| format!("{s:.4}")).collect();
        format!(
            "{},{},{:.11},{:.11},{:.4},{:.4},{},{},{:08x},{}",
            self.status,
            self.position_type,
            self.lat,
            self.lon,
            self.height_msl,
            self.undulation,
            self.motion.print(4),
            sig.join(","),
            self.extended_status,
            self.time_since_update
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn real_inspva_body_round_trips() {
        let real = "1264,144088.002284950,51.116827527,-114.037738908,401.191547167,354.846489850,108.429407241,-10.837482850,1.116219952,-3.476059035,7.372686190,INS_ALIGNMENT_COMPLETE";
        let p = InsPva::from_ascii(real, ',').unwrap();
        assert_eq!(p.status, InsStatus::INS_ALIGNMENT_COMPLETE);
        assert_eq!(p.lat, 51.116827527);
        assert_eq!(p.to_ascii(), real);
        assert_eq!(InsPva::from_binary(&p.to_binary()).unwrap(), p);
    }

    #[test]
    fn inspvax_binary_and_ascii_agree() {
        let x = InsPvaX {
            status: InsStatus::INS_SOLUTION_GOOD,
            position_type: PositionType::INS_RTKFIXED,
            lat: 51.5,
            lon: -114.25,
            height_msl: 1000.5,
            undulation: -16.5,
            motion: InsMotion {
                north_velocity: 1.25,
                east_velocity: -0.5,
                up_velocity: 0.0,
                roll: 1.5,
                pitch: -0.25,
                azimuth: 90.0,
            },
            sigmas: [0.02, 0.02, 0.05, 0.01, 0.01, 0.01, 0.1, 0.1, 0.5],
            extended_status: 0x10,
            time_since_update: 0,
        };
        assert_eq!(x.to_binary().len(), InsPvaX::BINARY_LEN);
        assert_eq!(InsPvaX::from_binary(&x.to_binary()).unwrap(), x);
        assert_eq!(InsPvaX::from_ascii(&x.to_ascii(), ',').unwrap(), x);
    }
}
