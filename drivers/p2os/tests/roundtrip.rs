//! Every packet type survives encode → frame decoder → typed decode unchanged.

use p2os::command::{number, Arg, Command, RawCommand};
use p2os::config_packet::ConfigPacket;
use p2os::packet::{Decoder, Frame, MAX_PAYLOAD};
use p2os::{EncoderPacket, GyroPacket, GyroReading, Identity, SipTail, SonarReading, StandardSip};
use proptest::prelude::*;

fn one_frame(bytes: &[u8]) -> Frame {
    let mut d = Decoder::new();
    d.push(bytes);
    let f = d.next_frame().expect("one frame");
    assert_eq!(d.next_frame(), None);
    assert_eq!(d.stats().rejects(), 0);
    f
}

fn command() -> impl Strategy<Value = Command> {
    let i = any::<i16>;
    prop_oneof![
        Just(Command::Sync0),
        Just(Command::Sync1),
        Just(Command::Sync2),
        Just(Command::Pulse),
        proptest::option::of(i()).prop_map(Command::Open),
        proptest::option::of(i()).prop_map(Command::Close),
        any::<bool>().prop_map(Command::Enable),
        i().prop_map(Command::SetAccel),
        i().prop_map(Command::SetMaxVel),
        Just(Command::ResetOdometry),
        i().prop_map(Command::Move),
        i().prop_map(Command::SetMaxRotVel),
        i().prop_map(Command::Vel),
        i().prop_map(Command::Head),
        i().prop_map(Command::DeltaHead),
        Just(Command::RequestConfig),
        i().prop_map(Command::Encoder),
        i().prop_map(Command::RotVel),
        i().prop_map(Command::SetRotAccel),
        any::<bool>().prop_map(Command::Sonar),
        Just(Command::Stop),
        (any::<u8>(), any::<u8>()).prop_map(|(mask, values)| Command::DigOut { mask, values }),
        (any::<i8>(), any::<i8>()).prop_map(|(left, right)| Command::Vel2 { left, right }),
        i().prop_map(Command::BumpStall),
        i().prop_map(Command::HostBaud),
        Just(Command::EStop),
        any::<bool>().prop_map(Command::Gyro),
        // Commands this crate keeps raw: numbers without a typed variant, any argument form.
        (
            prop::sample::select(vec![number::POLLING, number::SAY, 17, 40, 62, 82, 200]),
            prop_oneof![
                Just(Arg::None),
                (-65535i32..=65535).prop_map(Arg::Int),
                proptest::collection::vec(any::<u8>(), 0..=MAX_PAYLOAD - 2).prop_map(Arg::Str),
            ]
        )
            .prop_map(|(n, arg)| Command::Other(RawCommand::new(n, arg).unwrap())),
    ]
}

fn sip() -> impl Strategy<Value = StandardSip> {
    let head = (
        any::<bool>(),
        any::<(u16, u16, i16, i16, i16)>(),
        any::<(u8, u16, i16, u16, u8)>(),
        proptest::collection::vec(any::<(u8, u16)>(), 0..=32),
        any::<(u8, u8, u8, u8, u8)>(),
    );
    let tail = (
        0usize..=9,
        any::<(u16, u8, i16, u16, i16, i8, i8, u32, u32)>(),
        proptest::collection::vec(any::<u8>(), 0..8),
    );
    (head, tail).prop_map(|((moving, pos, mid, sonar, io), (present, t, extra))| {
        let mut tail = SipTail {
            battery_x10: Some(t.0),
            charge_state: Some(t.1),
            rot_vel: Some(t.2),
            fault_flags: Some(t.3),
            lat_vel: Some(t.4),
            temperature: Some(t.5),
            state_of_charge: Some(t.6),
            uc_time_us: Some(t.7),
            flags3: Some(t.8),
            trailing: Vec::new(),
        };
        // Only a prefix of the optional fields is ever present; bytes after them only once all are.
        if present < 9 {
            tail.flags3 = None;
        }
        if present < 8 {
            tail.uc_time_us = None;
        }
        if present < 7 {
            tail.state_of_charge = None;
        }
        if present < 6 {
            tail.temperature = None;
        }
        if present < 5 {
            tail.lat_vel = None;
        }
        if present < 4 {
            tail.fault_flags = None;
        }
        if present < 3 {
            tail.rot_vel = None;
        }
        if present < 2 {
            tail.charge_state = None;
        }
        if present < 1 {
            tail.battery_x10 = None;
        }
        if present == 9 {
            tail.trailing = extra;
        }
        StandardSip {
            moving,
            x: pos.0,
            y: pos.1,
            th: pos.2,
            left_vel: pos.3,
            right_vel: pos.4,
            battery: mid.0,
            stall_bumpers: mid.1,
            control: mid.2,
            flags: mid.3,
            compass: mid.4,
            sonar: sonar
                .into_iter()
                .map(|(disc, range)| SonarReading { disc, range })
                .collect(),
            grip_state: io.0,
            anport: io.1,
            analog: io.2,
            digin: io.3,
            digout: io.4,
            tail,
        }
    })
}

fn text() -> impl Strategy<Value = String> {
    "[ -~]{0,20}"
}

proptest! {
    #[test]
    fn commands(cmd in command()) {
        let frame = one_frame(&cmd.encode());
        prop_assert_eq!(Command::decode(&frame, cmd.phase()), Ok(cmd));
    }

    #[test]
    fn sips(sip in sip()) {
        let bytes = sip.encode();
        // 32 sonars plus the whole tail can exceed the packet limit; then encoding must refuse, not truncate.
        match bytes {
            Ok(bytes) => prop_assert_eq!(StandardSip::decode(&one_frame(&bytes)), Ok(sip)),
            Err(_) => prop_assert!(sip.payload().unwrap().len() > MAX_PAYLOAD),
        }
    }

    #[test]
    fn identities(name in text(), class in text(), subclass in text()) {
        let id = Identity::new(name, class, subclass);
        prop_assert_eq!(Identity::decode(&one_frame(&id.encode().unwrap())), Ok(id));
    }

    #[test]
    fn encoder_packets(left in any::<i32>(), right in any::<i32>()) {
        let p = EncoderPacket { left, right };
        prop_assert_eq!(EncoderPacket::decode(&one_frame(&p.encode().unwrap())), Ok(p));
    }

    #[test]
    fn gyro_packets(readings in proptest::collection::vec((0u16..1024, any::<u8>()), 0..=65)) {
        let p = GyroPacket { readings: readings.into_iter().map(|(rate, temperature)| GyroReading { rate, temperature }).collect() };
        prop_assert_eq!(GyroPacket::decode(&one_frame(&p.encode().unwrap())), Ok(p));
    }

    #[test]
    fn config_packets(
        strings in proptest::collection::vec("[ -~]{0,10}", 6),
        words in proptest::collection::vec(any::<u16>(), 48),
        cut in 0usize..200,
    ) {
        let c = config(&strings, &words);
        let bytes = c.encode().unwrap();
        prop_assert_eq!(ConfigPacket::decode(&one_frame(&bytes)), Ok(c.clone()));
        // Older firmware stops early, anywhere: the fields before the cut decode to the original's, and the
        // decoded packet encodes back to the same bytes.
        let payload = &bytes[4..bytes.len() - 2];
        let cut = cut.min(payload.len());
        let d = ConfigPacket::decode(&Frame::new(0x20, payload[..cut].to_vec())).unwrap();
        prop_assert_eq!(&d.encode().unwrap()[4..4 + cut], &payload[..cut]);
        for (got, want) in [(&d.robot_type, &c.robot_type), (&d.name, &c.name), (&d.firmware_version, &c.firmware_version)] {
            prop_assert!(got.is_none() || got == want);
        }
        prop_assert!(d.watchdog_ms.is_none() || d.watchdog_ms == c.watchdog_ms);
        prop_assert!(d.gyro_fw_version.is_none() || d == c);
    }

    #[test]
    fn frames(kind in any::<u8>(), payload in proptest::collection::vec(any::<u8>(), 0..=MAX_PAYLOAD)) {
        let f = Frame::new(kind, payload);
        prop_assert_eq!(one_frame(&f.encode().unwrap()), f);
    }
}

/// A CONFIG packet with every field set from the given values (every field type is covered).
fn config(s: &[String], w: &[u16]) -> ConfigPacket {
    let b = |i: usize| w[i] as u8;
    ConfigPacket {
        robot_type: Some(s[0].clone()),
        subtype: Some(s[1].clone()),
        serial_number: Some(s[2].clone()),
        four_motors: Some(b(0)),
        rot_vel_top: Some(w[1]),
        trans_vel_top: Some(w[2]),
        rot_acc_top: Some(w[3]),
        trans_acc_top: Some(w[4]),
        pwm_max: Some(w[5]),
        name: Some(s[3].clone()),
        sip_cycle_ms: Some(b(6)),
        host_baud: Some(b(7)),
        aux1_baud: Some(b(8)),
        has_gripper: Some(w[9]),
        front_sonar: Some(w[10]),
        rear_sonar: Some(b(11)),
        low_battery: Some(w[12]),
        rev_count: Some(w[13]),
        watchdog_ms: Some(w[14]),
        normal_motor_packets: Some(b(15)),
        stall_pwm: Some(w[16]),
        stall_wait_ms: Some(w[17]),
        joy_vel: Some(w[18]),
        joy_rot_vel: Some(w[19]),
        rot_vel_max: Some(w[20]),
        trans_vel_max: Some(w[21]),
        rot_accel: Some(w[22]),
        rot_decel: Some(w[23]),
        rot_kp: Some(w[24]),
        rot_kv: Some(w[25]),
        rot_ki: Some(w[26]),
        trans_accel: Some(w[27]),
        trans_decel: Some(w[28]),
        trans_kp: Some(w[29]),
        trans_kv: Some(w[30]),
        trans_ki: Some(w[31]),
        front_bumps: Some(b(32)),
        rear_bumps: Some(b(33)),
        charger_type: Some(b(34)),
        sonar_cycle: Some(b(35)),
        reset_baud: Some(b(36)),
        gyro_type: Some(b(37)),
        drift_factor: Some(w[38] as i16),
        aux2_baud: Some(b(39)),
        aux3_baud: Some(b(40)),
        ticks_per_mm: Some(w[41]),
        shutdown_voltage: Some(w[42]),
        firmware_version: Some(s[4].clone()),
        gyro_cw: Some(w[43]),
        gyro_ccw: Some(w[44]),
        kinematics_delay_ms: Some(b(45)),
        lat_vel_top: Some(w[46]),
        lat_acc_top: Some(w[47]),
        lat_vel_max: Some(w[0]),
        lat_accel: Some(w[1]),
        lat_decel: Some(w[2]),
        charge_threshold: Some(w[3]),
        pdb_port: Some(b(4)),
        gyro_rate_limit: Some(w[5]),
        high_temp_shutdown: Some(w[6] as i8),
        power_bits: Some(w[7]),
        battery_type: Some(b(8)),
        soc_low: Some(w[9]),
        soc_shutdown: Some(w[10]),
        bootloader_version: Some(s[5].clone()),
        config_flags: Some(u32::from(w[11]) << 16 | u32::from(w[12])),
        gyro_fw_version: Some(w[13] as i16),
        trailing: Vec::new(),
    }
}
