//! Decoder throughput on the board's 100 Hz stream: one-channel sample frames of a gyro turning back and forth,
//! built with the crate's own frame encoder, with the ASCII replies of a start-up (`ID`, `OK`s) in front.
//!
//! `cargo bench -p gyro-adc --bench decode` prints MB/s and frames/s for three cases: one frame per read (what a
//! serial read returns at 100 Hz), large reads (a backlog), and the driver's whole per-frame path (decode, counts to
//! deg/s, board clock to host time).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use gyro_adc::{BoardClock, BoardClockConfig, Conversion, Decoder, Event, Flags, Reply, SampleFrame};

/// Frames in the stream: 60 s at 100 Hz.
const FRAMES: usize = 6000;
const PERIOD_US: u32 = 10_000;

/// The bytes a board sends, where its frames start, and the mean of the rates it encoded (deg/s).
fn board_stream(conversion: &Conversion) -> (Vec<u8>, usize, f64) {
    let mut stream = Vec::new();
    let id = Reply::parse("ID,QRS14-ADC12,12,5000,4").expect("a valid ID reply");
    stream.extend(id.to_bytes());
    for _ in 0..3 {
        stream.extend(Reply::parse("OK").expect("OK parses").to_bytes());
    }
    let header_len = stream.len();
    let mut sum_dps = 0.0;
    for i in 0..FRAMES {
        // A slow sinusoidal yaw of +/-30 deg/s plus the paper's 0.4 deg/s bias.
        let dps = 0.4 + 30.0 * (i as f64 * 0.01).sin();
        sum_dps += dps;
        let counts = conversion.dps_to_counts_exact(dps).round() as u16;
        let frame = SampleFrame::new(
            (i % 256) as u8,
            Flags::new(false, false),
            (i as u32).wrapping_mul(PERIOD_US),
            &[counts],
        )
        .expect("one channel is a valid frame");
        frame.encode_into(&mut stream);
    }
    (stream, header_len, sum_dps / FRAMES as f64)
}

fn decode(c: &mut Criterion) {
    let conversion = Conversion::default();
    let (stream, header_len, encoded_mean_dps) = board_stream(&conversion);
    let frame_len = (stream.len() - header_len) / FRAMES;
    let mut group = c.benchmark_group("gyro-adc");
    group.throughput(Throughput::ElementsAndBytes {
        elements: FRAMES as u64,
        bytes: stream.len() as u64,
    });

    let count_frames = |events: &[Event]| events.iter().filter(|e| matches!(e, Event::Frame { .. })).count();

    group.bench_function("decode, one frame per read (100 Hz)", |b| {
        let mut events = Vec::with_capacity(8);
        b.iter(|| {
            let mut decoder = Decoder::new();
            let mut frames = 0;
            decoder.push(&stream[..header_len], &mut events);
            events.clear();
            for chunk in stream[header_len..].chunks(frame_len) {
                decoder.push(black_box(chunk), &mut events);
                frames += count_frames(&events);
                events.clear();
            }
            assert_eq!(frames, FRAMES);
        })
    });

    group.bench_function("decode, 4 KiB reads", |b| {
        let mut events = Vec::with_capacity(FRAMES);
        b.iter(|| {
            let mut decoder = Decoder::new();
            let mut frames = 0;
            for chunk in stream.chunks(4096) {
                decoder.push(black_box(chunk), &mut events);
                frames += count_frames(&events);
                events.clear();
            }
            assert_eq!(frames, FRAMES);
        })
    });

    group.bench_function("decode + deg/s + host time, one frame per read", |b| {
        let mut events = Vec::with_capacity(8);
        b.iter(|| {
            let mut decoder = Decoder::new();
            let mut clock = BoardClock::new(BoardClockConfig::default());
            let mut sum_dps = 0.0;
            let mut last_t = 0.0;
            decoder.push(&stream[..header_len], &mut events);
            events.clear();
            for (i, chunk) in stream[header_len..].chunks(frame_len).enumerate() {
                // Host receipt 2 ms after sampling, as on a 115200-baud line with a little scheduling delay.
                let host_s = 100.0 + i as f64 * 0.01 + 0.002;
                decoder.push(black_box(chunk), &mut events);
                for event in events.drain(..) {
                    if let Event::Frame { frame, .. } = event {
                        let reading = conversion.reading(frame.channel(0).expect("one channel"));
                        let t = clock.map(frame.board_time_us, host_s);
                        sum_dps += black_box(reading.dps);
                        last_t = black_box(t);
                    }
                }
            }
            let mean_dps = sum_dps / FRAMES as f64;
            assert!((mean_dps - encoded_mean_dps).abs() < 0.01, "mean rate {mean_dps}");
            let last_host_s = 100.0 + (FRAMES - 1) as f64 * 0.01 + 0.002;
            assert!((last_t - last_host_s).abs() < 0.01, "last sample at {last_t} s");
        })
    });
    group.finish();
}

criterion_group!(benches, decode);
criterion_main!(benches);
