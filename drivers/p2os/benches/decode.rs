//! Decoder throughput on a realistic robot-to-client stream: standard SIPs as an AmigoBot/Pioneer with a 16-disc
//! sonar ring and ARCOS firmware sends them (every field, 16 sonar readings, the optional tail), built with the
//! crate's own encoder and fed to the decoder in serial-read-sized chunks.
//!
//! `cargo bench -p p2os --bench decode` prints MB/s and frames (SIPs)/s for framing alone and for framing plus the
//! typed SIP decode.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use p2os::{Decoder, SipTail, SonarReading, StandardSip};

/// SIPs in the benchmark stream: 100 s of a robot at 10 Hz.
const SIPS: usize = 1000;
/// Bytes handed to the decoder per `push`, about what one read of a 9600-baud port returns.
const READ_CHUNK: usize = 64;

/// A SIP stream of a robot driving a slow arc with its sonar ring firing: odometry advancing (and wrapping at 15
/// bits), velocities changing, all 16 discs reporting varied ranges, and the full ARCOS tail.
fn sip_stream() -> Vec<u8> {
    let mut stream = Vec::new();
    for i in 0..SIPS {
        let i16_of = |v: usize| (v % 30_000) as i16;
        let sip = StandardSip {
            moving: true,
            x: ((i * 37) % 32_768) as u16,
            y: ((i * 11) % 32_768) as u16,
            th: i16_of(i * 3) % 4096,
            left_vel: 300 + i16_of(i % 50),
            right_vel: 320 - i16_of(i % 40),
            battery: 128,
            stall_bumpers: 0,
            control: 0,
            flags: 0x001F,
            compass: 0,
            sonar: (0..16u8)
                .map(|disc| SonarReading {
                    disc,
                    range: 500 + ((i * 13 + usize::from(disc) * 257) % 18_000) as u16,
                })
                .collect(),
            grip_state: 0,
            anport: 0,
            analog: 0,
            digin: 0xFF,
            digout: 0xFF,
            tail: SipTail {
                battery_x10: Some(128),
                charge_state: Some(0),
                rot_vel: Some(i16_of(i % 200) - 100),
                fault_flags: Some(0),
                lat_vel: Some(0),
                temperature: Some(31),
                state_of_charge: Some(87),
                uc_time_us: Some((i as u32).wrapping_mul(100_000)),
                flags3: Some(0),
                trailing: Vec::new(),
            },
        };
        stream.extend(sip.encode().expect("a SIP with 16 sonars fits a frame"));
    }
    stream
}

fn decode(c: &mut Criterion) {
    let stream = sip_stream();
    let mut group = c.benchmark_group("p2os");
    group.throughput(Throughput::ElementsAndBytes {
        elements: SIPS as u64,
        bytes: stream.len() as u64,
    });

    group.bench_function("framing (SIP stream, 64-byte reads)", |b| {
        b.iter(|| {
            let mut decoder = Decoder::new();
            let mut frames = 0usize;
            for chunk in stream.chunks(READ_CHUNK) {
                decoder.push(black_box(chunk));
                while let Some(frame) = decoder.next_frame() {
                    frames += black_box(frame.payload.len()).min(1);
                }
            }
            assert_eq!(frames, SIPS);
        })
    });

    group.bench_function("framing + SIP decode (16 sonars, tail)", |b| {
        b.iter(|| {
            let mut decoder = Decoder::new();
            let mut sonar_readings = 0usize;
            for chunk in stream.chunks(READ_CHUNK) {
                decoder.push(black_box(chunk));
                while let Some(frame) = decoder.next_frame() {
                    let sip = StandardSip::decode(&frame).expect("the stream holds only valid SIPs");
                    sonar_readings += black_box(&sip).sonar.len();
                }
            }
            assert_eq!(sonar_readings, SIPS * 16);
        })
    });
    group.finish();
}

criterion_group!(benches, decode);
criterion_main!(benches);
