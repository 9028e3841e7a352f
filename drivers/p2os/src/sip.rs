//! The standard Server Information Packet (types 0x32 motors stopped, 0x33 moving), sent every SIP cycle (100 ms)
//! while a session is open.
//!
//! Values are raw robot units; convert them with the model's factors ([`crate::model::ModelParams`]). The part up to
//! the digital outputs is the original P2OS SIP and must be present; newer firmware appends the fields of
//! [`SipTail`], which are read one by one while bytes remain.

use crate::packet::{encode_frame, EncodeError, Frame};
use crate::wire::{optional_fields, Reader, WireField};

/// SIP type while the motors are stopped.
pub const SIP_STOPPED: u8 = 0x32;
/// SIP type while the motors are moving.
pub const SIP_MOVING: u8 = 0x33;

/// One sonar range in a SIP.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SonarReading {
    /// Disc number, 0-31.
    pub disc: u8,
    /// Range, × RangeConvFactor = mm.
    pub range: u16,
}

optional_fields! {
    /// The fields newer firmware (AROS/ARCOS) appends to the SIP, each present only if all before it are.
    pub struct SipTail {
        /// Battery, decivolts.
        battery_x10: u16,
        /// 0 none, 1 bulk, 2 overcharge, 3 float.
        charge_state: u8,
        /// Rotational velocity, 0.1 deg/s.
        rot_vel: i16,
        fault_flags: u16,
        /// Lateral velocity, mm/s.
        lat_vel: i16,
        /// °C; -127 means none.
        temperature: i8,
        /// State of charge, %.
        state_of_charge: i8,
        /// Microcontroller time, µs.
        uc_time_us: u32,
        flags3: u32,
    }
}

/// A decoded standard SIP.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct StandardSip {
    /// Type 0x33 rather than 0x32.
    pub moving: bool,
    /// Odometric x; only the low 15 bits are meaningful (they wrap), × DistConvFactor = mm.
    pub x: u16,
    /// Odometric y, as `x`.
    pub y: u16,
    /// Heading, × AngleConvFactor = radians.
    pub th: i16,
    /// Left wheel velocity, × VelConvFactor = mm/s.
    pub left_vel: i16,
    /// Right wheel velocity, × VelConvFactor = mm/s.
    pub right_vel: i16,
    /// Battery, decivolts.
    pub battery: u8,
    /// Low byte: bit 0 left stall, bits 1-7 rear bumpers; high byte: bit 0 right stall, bits 1-7 front bumpers.
    pub stall_bumpers: u16,
    /// Heading servo setpoint, × AngleConvFactor (legacy).
    pub control: i16,
    /// Bit 0 motors enabled, bits 1-4 sonar arrays on, bits 5-6 e-stop, ...
    pub flags: u16,
    /// Compass, 2-degree units.
    pub compass: u8,
    /// Sonar readings new in this SIP.
    pub sonar: Vec<SonarReading>,
    pub grip_state: u8,
    /// Selected analog port.
    pub anport: u8,
    /// User analog input, 0-255 = 0-5 V.
    pub analog: u8,
    pub digin: u8,
    pub digout: u8,
    pub tail: SipTail,
}

/// A SIP frame that is not a valid SIP.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SipError {
    #[error("packet type 0x{0:02X} is not a standard SIP")]
    NotASip(u8),
    #[error("SIP ends inside {field}")]
    Truncated { field: &'static str },
}

impl StandardSip {
    /// Left wheel stalled.
    pub fn left_stall(&self) -> bool {
        self.stall_bumpers & 0x0001 != 0
    }
    /// Right wheel stalled.
    pub fn right_stall(&self) -> bool {
        self.stall_bumpers & 0x0100 != 0
    }
    /// Motors enabled.
    pub fn motors_enabled(&self) -> bool {
        self.flags & 0x0001 != 0
    }

    pub fn is_sip_type(kind: u8) -> bool {
        kind == SIP_STOPPED || kind == SIP_MOVING
    }

    pub fn decode(frame: &Frame) -> Result<StandardSip, SipError> {
        if !Self::is_sip_type(frame.kind) {
            return Err(SipError::NotASip(frame.kind));
        }
        let mut r = Reader::new(&frame.payload);
        fn need<T: WireField>(r: &mut Reader<'_>, field: &'static str) -> Result<T, SipError> {
            T::read(r).ok_or(SipError::Truncated { field })
        }
        let mut sip = StandardSip {
            moving: frame.kind == SIP_MOVING,
            x: need(&mut r, "XPOS")?,
            y: need(&mut r, "YPOS")?,
            th: need(&mut r, "THPOS")?,
            left_vel: need(&mut r, "L VEL")?,
            right_vel: need(&mut r, "R VEL")?,
            battery: need(&mut r, "BATTERY")?,
            stall_bumpers: need(&mut r, "STALL+BUMPERS")?,
            control: need(&mut r, "CONTROL")?,
            flags: need(&mut r, "FLAGS")?,
            compass: need(&mut r, "COMPASS")?,
            ..StandardSip::default()
        };
        let count: u8 = need(&mut r, "SONAR COUNT")?;
        for _ in 0..count {
            sip.sonar.push(SonarReading {
                disc: need(&mut r, "sonar readings")?,
                range: need(&mut r, "sonar readings")?,
            });
        }
        sip.grip_state = need(&mut r, "GRIP_STATE")?;
        sip.anport = need(&mut r, "ANPORT")?;
        sip.analog = need(&mut r, "ANALOG")?;
        sip.digin = need(&mut r, "DIGIN")?;
        sip.digout = need(&mut r, "DIGOUT")?;
        sip.tail = SipTail::read_fields(&mut r);
        Ok(sip)
    }

    /// The SIP's frame payload.
    pub fn payload(&self) -> Result<Vec<u8>, EncodeError> {
        let mut out = Vec::with_capacity(32 + 3 * self.sonar.len());
        for v in [self.x, self.y] {
            v.write(&mut out)?;
        }
        for v in [self.th, self.left_vel, self.right_vel] {
            v.write(&mut out)?;
        }
        out.push(self.battery);
        self.stall_bumpers.write(&mut out)?;
        self.control.write(&mut out)?;
        self.flags.write(&mut out)?;
        out.push(self.compass);
        let count = u8::try_from(self.sonar.len()).map_err(|_| EncodeError::OutOfRange { what: "sonar count" })?;
        out.push(count);
        for s in &self.sonar {
            out.push(s.disc);
            s.range.write(&mut out)?;
        }
        out.extend_from_slice(&[self.grip_state, self.anport, self.analog, self.digin, self.digout]);
        self.tail.write_fields(&mut out)?;
        Ok(out)
    }

    /// The SIP on the wire.
    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        let kind = if self.moving { SIP_MOVING } else { SIP_STOPPED };
        encode_frame(kind, &self.payload()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::packet::Decoder;

    /// The spec's worked SIP from a real capture: AMRISim p2at with 16 sonars and the optional tail.
    fn captured_like_sip() -> Vec<u8> {
        let mut payload = vec![
            0x10, 0x27, // x 10000
            0x20, 0x4E, // y 20000
            0x00, 0x04, // th 1024
            0x64, 0x00, // left 100
            0x9C, 0xFF, // right -100
            130,  // battery
            0x00, 0x00, 0x00, 0x00, // stall, control
            0x01, 0x00, // flags
            0x00, // compass
            16,   // sonar count
        ];
        for disc in 0..16u8 {
            payload.push(disc);
            payload.extend_from_slice(&[0xE1, 0x48]); // 18657
        }
        payload.extend_from_slice(&[
            0x00, 0x00, 0x00, 0xFF, 0xFF, 0x82, 0x00, 0x00, 0x9C, 0xFF, 0x00, 0x00, 0x00, 0x00, 0x81, 0x00,
        ]);
        encode_frame(SIP_STOPPED, &payload).unwrap()
    }

    #[test]
    fn decodes_the_captured_tail_values() {
        let bytes = captured_like_sip();
        assert_eq!(bytes[2], 0x56, "count byte of the capture");
        let mut d = Decoder::new();
        d.push(&bytes);
        let sip = StandardSip::decode(&d.next_frame().unwrap()).unwrap();
        assert_eq!(
            (sip.x, sip.y, sip.th, sip.left_vel, sip.right_vel),
            (10000, 20000, 1024, 100, -100)
        );
        assert_eq!(sip.sonar.len(), 16);
        assert_eq!(sip.sonar[15], SonarReading { disc: 15, range: 18657 });
        assert!((f64::from(sip.sonar[0].range) * 0.268 - 5000.0).abs() < 1.0);
        assert_eq!(
            (sip.grip_state, sip.anport, sip.analog, sip.digin, sip.digout),
            (0, 0, 0, 0xFF, 0xFF)
        );
        let t = &sip.tail;
        assert_eq!(t.battery_x10, Some(130));
        assert_eq!(t.charge_state, Some(0));
        assert_eq!(t.rot_vel, Some(-100));
        assert_eq!(t.fault_flags, Some(0));
        assert_eq!(t.lat_vel, Some(0));
        assert_eq!(t.temperature, Some(-127));
        assert_eq!(t.state_of_charge, Some(0));
        assert_eq!(t.uc_time_us, None);
        assert!(t.trailing.is_empty());
        assert!(sip.motors_enabled());
        assert_eq!(sip.encode().unwrap(), bytes);
    }

    #[test]
    fn sonar_readings_and_the_tail_round_trip() {
        let sip = StandardSip {
            moving: true,
            flags: 0b0111,
            sonar: vec![
                SonarReading { disc: 3, range: 6549 },
                SonarReading { disc: 4, range: 6551 },
                SonarReading { disc: 11, range: 18657 },
            ],
            digin: 0xFF,
            tail: SipTail {
                battery_x10: Some(130),
                charge_state: Some(0),
                rot_vel: Some(-100),
                fault_flags: Some(0),
                lat_vel: Some(0),
                temperature: Some(-127),
                state_of_charge: Some(0),
                ..SipTail::default()
            },
            ..StandardSip::default()
        };
        let bytes = sip.encode().unwrap();
        assert_eq!(
            bytes[2],
            3 + 19 + 3 * 3 + 5 + 11,
            "type, fixed part, 3 readings, io, tail, checksum"
        );
        let mut d = Decoder::new();
        d.push(&bytes);
        let back = StandardSip::decode(&d.next_frame().unwrap()).unwrap();
        assert_eq!(back, sip);
        assert_eq!(back.sonar[2], SonarReading { disc: 11, range: 18657 });
        assert_eq!(back.flags & 0b0110, 0b0110, "both sonar arrays on");
    }

    #[test]
    fn original_p2os_sip_without_tail() {
        let sip = StandardSip {
            x: 5,
            ..StandardSip::default()
        };
        let bytes = sip.encode().unwrap();
        assert_eq!(bytes[2], 3 + 19 + 5, "type + 19 fixed + 5 io + checksum");
        let mut d = Decoder::new();
        d.push(&bytes);
        assert_eq!(StandardSip::decode(&d.next_frame().unwrap()).unwrap(), sip);
    }

    #[test]
    fn truncated_sips_are_errors() {
        let bytes = StandardSip::default().payload().unwrap();
        for len in 0..bytes.len() {
            assert!(
                matches!(
                    StandardSip::decode(&Frame::new(SIP_STOPPED, &bytes[..len])),
                    Err(SipError::Truncated { .. })
                ),
                "length {len}"
            );
        }
        let mut declared_sonar = bytes.clone();
        declared_sonar[18] = 3;
        assert_eq!(
            StandardSip::decode(&Frame::new(SIP_STOPPED, declared_sonar)),
            Err(SipError::Truncated {
                field: "sonar readings"
            })
        );
        assert_eq!(
            StandardSip::decode(&Frame::new(0x20, bytes)),
            Err(SipError::NotASip(0x20))
        );
    }

    #[test]
    fn a_partial_tail_field_is_kept_as_trailing() {
        let mut payload = StandardSip::default().payload().unwrap();
        payload.extend_from_slice(&[0x82, 0x00, 0x01, 0x05]); // battery_x10, charge_state, half of rot_vel
        let sip = StandardSip::decode(&Frame::new(SIP_MOVING, payload.clone())).unwrap();
        assert!(sip.moving);
        assert_eq!(sip.tail.battery_x10, Some(130));
        assert_eq!(sip.tail.charge_state, Some(1));
        assert_eq!(sip.tail.rot_vel, None);
        assert_eq!(sip.tail.trailing, vec![0x05]);
        assert_eq!(sip.payload().unwrap(), payload);
    }
}
