//! Arbitrary bytes, split at arbitrary points, through the frame decoder, every typed packet decoder and both
//! session state machines: nothing may panic, and the decoder must not hold more than one frame's worth of bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use p2os::client::{Client, ClientConfig};
use p2os::command::{Command, CommandPhase};
use p2os::packet::{Decoder, MAX_FRAME_LEN};
use p2os::robot::RobotSession;
use p2os::{ConfigPacket, EncoderPacket, GyroPacket, Identity, StandardSip, Time};
use std::time::Duration;

fuzz_target!(|data: &[u8]| {
    // The first byte chooses the chunk size, so split frames are exercised too.
    let Some((&split, bytes)) = data.split_first() else { return };
    let chunk = usize::from(split % 64) + 1;
    let mut decoder = Decoder::new();
    let mut client = Client::new(ClientConfig::default(), Time::ZERO);
    let mut robot = RobotSession::new(Identity::new("fuzz", "Pioneer", "p2at"));
    for (i, piece) in bytes.chunks(chunk).enumerate() {
        let now = Duration::from_millis(10 * i as u64);
        decoder.push(piece);
        while let Some(frame) = decoder.next_frame() {
            let _ = Command::decode(&frame, CommandPhase::Sync);
            let _ = Command::decode(&frame, CommandPhase::Session);
            let _ = StandardSip::decode(&frame);
            let _ = ConfigPacket::decode(&frame);
            let _ = EncoderPacket::decode(&frame);
            let _ = GyroPacket::decode(&frame);
            let _ = Identity::decode(&frame);
        }
        assert!(decoder.buffered() < MAX_FRAME_LEN);
        client.handle_input(piece, now);
        client.handle_timeout(now);
        while client.poll_transmit(now).is_some() {}
        while client.poll_event().is_some() {}
        robot.handle_input(piece, now);
        while robot.poll_transmit().is_some() {}
        while robot.poll_event().is_some() {}
    }
});
