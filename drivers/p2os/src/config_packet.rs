//! The CONFIG packet (type 0x20), the robot's answer to a CONFIG command: FLASH settings and current limits.
//!
//! The packet grew with each firmware, and older robots stop early, so every field is optional: decoding reads
//! fields in order while whole fields remain, encoding writes them up to the first absent one.

use crate::packet::{encode_frame, EncodeError, Frame};
use crate::wire::{optional_fields, Reader};

/// Packet type of the CONFIG packet.
pub const CONFIG_TYPE: u8 = 0x20;

optional_fields! {
    /// The CONFIG packet's fields in wire order. Integers are u16 unless the type says otherwise.
    pub struct ConfigPacket {
        robot_type: String,
        subtype: String,
        serial_number: String,
        /// Unused ("was: AT with P2OS").
        four_motors: u8,
        rot_vel_top: u16,
        trans_vel_top: u16,
        rot_acc_top: u16,
        trans_acc_top: u16,
        pwm_max: u16,
        name: String,
        /// SIP cycle, ms.
        sip_cycle_ms: u8,
        /// Host serial baud code (0 = 9600 ... 4 = 115200).
        host_baud: u8,
        aux1_baud: u8,
        has_gripper: u16,
        front_sonar: u16,
        rear_sonar: u8,
        /// Low-battery alarm, decivolts.
        low_battery: u16,
        rev_count: u16,
        /// Watchdog, ms: the robot stops after this long without a client packet.
        watchdog_ms: u16,
        normal_motor_packets: u8,
        stall_pwm: u16,
        stall_wait_ms: u16,
        joy_vel: u16,
        joy_rot_vel: u16,
        rot_vel_max: u16,
        trans_vel_max: u16,
        rot_accel: u16,
        rot_decel: u16,
        rot_kp: u16,
        rot_kv: u16,
        rot_ki: u16,
        trans_accel: u16,
        trans_decel: u16,
        trans_kp: u16,
        trans_kv: u16,
        trans_ki: u16,
        front_bumps: u8,
        rear_bumps: u8,
        charger_type: u8,
        sonar_cycle: u8,
        /// 2 means the client may switch the host baud rate with HOSTBAUD.
        reset_baud: u8,
        /// 1 = analog gyro read by the client through GYROpac, 2 and up = gyro integrated by the firmware.
        gyro_type: u8,
        drift_factor: i16,
        aux2_baud: u8,
        aux3_baud: u8,
        ticks_per_mm: u16,
        shutdown_voltage: u16,
        firmware_version: String,
        gyro_cw: u16,
        gyro_ccw: u16,
        kinematics_delay_ms: u8,
        lat_vel_top: u16,
        lat_acc_top: u16,
        lat_vel_max: u16,
        lat_accel: u16,
        lat_decel: u16,
        charge_threshold: u16,
        pdb_port: u8,
        gyro_rate_limit: u16,
        high_temp_shutdown: i8,
        power_bits: u16,
        battery_type: u8,
        soc_low: u16,
        soc_shutdown: u16,
        bootloader_version: String,
        config_flags: u32,
        gyro_fw_version: i16,
    }
}

/// A frame that is not a CONFIG packet.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("packet type 0x{0:02X} is not a CONFIG packet")]
pub struct ConfigPacketError(pub u8);

impl ConfigPacket {
    pub fn decode(frame: &Frame) -> Result<ConfigPacket, ConfigPacketError> {
        if frame.kind != CONFIG_TYPE {
            return Err(ConfigPacketError(frame.kind));
        }
        Ok(Self::read_fields(&mut Reader::new(&frame.payload)))
    }

    pub fn encode(&self) -> Result<Vec<u8>, EncodeError> {
        let mut payload = Vec::with_capacity(160);
        self.write_fields(&mut payload)?;
        encode_frame(CONFIG_TYPE, &payload)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn older_firmware_stops_early() {
        let mut payload = b"Pioneer\0p2at\0\0".to_vec();
        payload.push(0);
        payload.extend_from_slice(&[0x2C, 0x01, 0xB0, 0x04]); // rot_vel_top 300, trans_vel_top 1200
        payload.push(0x07); // half of rot_acc_top
        let c = ConfigPacket::decode(&Frame::new(CONFIG_TYPE, payload.clone())).unwrap();
        assert_eq!(c.robot_type.as_deref(), Some("Pioneer"));
        assert_eq!(c.subtype.as_deref(), Some("p2at"));
        assert_eq!(c.serial_number.as_deref(), Some(""));
        assert_eq!(c.rot_vel_top, Some(300));
        assert_eq!(c.trans_vel_top, Some(1200));
        assert_eq!(c.rot_acc_top, None);
        assert_eq!(c.watchdog_ms, None);
        assert_eq!(c.trailing, vec![0x07]);
        assert_eq!(&c.encode().unwrap()[4..4 + payload.len()], &payload[..]);
        assert!(ConfigPacket::decode(&Frame::new(0x32, vec![])).is_err());
    }
}
