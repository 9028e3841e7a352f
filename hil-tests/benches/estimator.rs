//! The estimator's cost: one step of the paper's Kalman filter, and whole-estimator replay throughput.
//!
//! `cargo bench --bench estimator` prints
//! - `filter step`: one propagate (equations 8-9) and one update (10-12) of the three-state filter with the paper's
//!   Q and R, in steps/s;
//! - `replay`: [`Estimator::handle`] plus [`Estimator::pose`] for every measurement of a generated 10-minute run
//!   (100 Hz gyro, 10 Hz SIPs, 10 Hz GPS, with a GPS outage), in measurements/s (target above one million);
//! - `replay: handle only`: the same without a pose per measurement, isolating the pose's cost;
//! - `replay with JSON`: the same run through `locd replay`'s own loop, parsing measurement lines and writing pose
//!   lines, in measurements/s and MB/s of input.

use std::hint::black_box;
use std::io::Write;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use locd::fusion::kalman::{LinearKalman, PaperModel};
use locd::fusion::{Estimator, EstimatorConfig};
use locd::measurement::{GpsFix, GpsQuality, GyroRate, GyroSource, Measurement, WheelSpeeds};
use locd::offline::replay::replay;
use locd_types::json_lines::read_measurements;
use nalgebra::{SMatrix, SVector};

/// Seconds of the generated run.
const RUN_S: f64 = 600.0;
/// The paper's gyro bias, deg/s, present in the raw samples.
const GYRO_BIAS_DPS: f64 = 0.4;
/// Seconds the robot stands still at the start, longer than the estimator's 5 s bias window.
const STILL_S: f64 = 8.0;
/// Metres per degree of latitude near the datum (accurate enough for a synthetic track).
const M_PER_DEG_LAT: f64 = 111_320.0;

/// A robot that stands still for 8 s (so the gyro bias is estimated), then drives a wandering path at about
/// 0.4 m/s, with the gyro at 100 Hz, SIPs at 10 Hz and GPS at 10 Hz, lost from 200 s to 260 s. Time-ordered, as a
/// daemon hands measurements over.
fn measurement_stream() -> Vec<Measurement> {
    let (lat0, lon0) = (34.020_5_f64, -118.285_6_f64);
    let axle_mm = 400.0;
    let (mut x, mut y, mut heading) = (0.0f64, 0.0f64, 0.0f64);
    let mut out = Vec::new();
    let step_s = 0.01;
    let steps = (RUN_S / step_s) as usize;
    for k in 0..steps {
        let t = k as f64 * step_s;
        let moving = t >= STILL_S;
        let (v_mm_s, yaw_rad_s) = if !moving {
            (0.0, 0.0)
        } else {
            (400.0 + 50.0 * (t * 0.1).sin(), 0.3 * (t * 0.05).sin())
        };
        x += v_mm_s * 1e-3 * step_s * heading.cos();
        y += v_mm_s * 1e-3 * step_s * heading.sin();
        heading += yaw_rad_s * step_s;
        // Deterministic "noise": a fast irrational-period wiggle, so no RNG is needed for a repeatable stream.
        let wiggle = (k as f64 * 1.618_033_988_7).sin();
        out.push(Measurement::Gyro(GyroRate {
            t: t + 0.002,
            rate: yaw_rad_s.to_degrees() + GYRO_BIAS_DPS + 0.05 * wiggle,
            saturated: false,
            source: GyroSource::Adc,
        }));
        if k % 10 == 0 {
            let half = yaw_rad_s * axle_mm / 2.0;
            out.push(Measurement::Wheels(WheelSpeeds {
                t: t + 0.005,
                // Encoders of a robot at rest read exactly zero.
                left: if moving { v_mm_s - half + 2.0 * wiggle } else { 0.0 },
                right: if moving { v_mm_s + half - 2.0 * wiggle } else { 0.0 },
                odometry: None,
            }));
            let lost = (200.0..260.0).contains(&t);
            out.push(Measurement::Gps(GpsFix {
                t: t + 0.008,
                lat: lat0 + (y + 0.3 * wiggle) / M_PER_DEG_LAT,
                lon: lon0 + (x - 0.3 * wiggle) / (M_PER_DEG_LAT * lat0.to_radians().cos()),
                sigma: if lost { 50.0 } else { 0.8 },
                quality: if lost { GpsQuality::None } else { GpsQuality::Good },
                height: Some(60.0),
                satellites: Some(if lost { 2 } else { 9 }),
                speed: Some(v_mm_s * 1e-3),
                track: None,
                gps_time: None,
                receiver: None,
            }));
        }
    }
    out
}

fn filter_step(c: &mut Criterion) {
    let cfg = EstimatorConfig::default();
    let beta_l_mm = 444.0;
    let model = PaperModel::new(beta_l_mm, cfg.kalman.q, cfg.kalman.r);
    let mut kf = LinearKalman::new(SVector::zeros(), SMatrix::from_diagonal(&SVector::from(cfg.kalman.p0)));
    let mut group = c.benchmark_group("estimator");
    group.throughput(Throughput::Elements(1));
    let mut k = 0u64;
    group.bench_function("filter step (propagate + update)", |b| {
        b.iter(|| {
            k += 1;
            let s = k as f64;
            let z = SVector::<f64, 3>::new(300.0 + (s * 0.1).sin(), 280.0, -0.05 + 1e-3 * (s * 0.37).cos());
            let residual = model.step(&mut kf, black_box(&z), black_box(0.1));
            black_box(residual).expect("the paper's Q and R keep S positive definite")
        })
    });
    group.finish();
    assert_eq!(kf.p, kf.p.transpose(), "covariance lost symmetry");
}

fn replay_throughput(c: &mut Criterion) {
    let stream = measurement_stream();
    let mut lines = Vec::new();
    for m in &stream {
        serde_json::to_writer(&mut lines, m).expect("a measurement serializes");
        lines.push(b'\n');
    }

    // Sanity: the estimator must actually run the filter and track the path over the stream.
    let mut est = Estimator::new(EstimatorConfig::default());
    for m in &stream {
        est.handle(m);
    }
    let status = est.status();
    assert_eq!(status.measurements, stream.len() as u64);
    assert!(status.filter.is_some(), "the filter never started: {status:?}");
    assert!(status.distance > 100.0, "travelled only {} m", status.distance);

    let mut group = c.benchmark_group("estimator");
    group.throughput(Throughput::Elements(stream.len() as u64));
    group.bench_function("replay: handle + pose per measurement", |b| {
        b.iter(|| {
            let mut est = Estimator::new(EstimatorConfig::default());
            let mut last_x = 0.0;
            for m in &stream {
                est.handle(black_box(m));
                last_x = black_box(est.pose()).local.x;
            }
            last_x
        })
    });

    // The same without asking for a pose each time: what the filter, dead reckoning and GPS switching cost alone,
    // apart from the pose's geodetic conversion.
    group.bench_function("replay: handle only, one pose at the end", |b| {
        b.iter(|| {
            let mut est = Estimator::new(EstimatorConfig::default());
            for m in &stream {
                est.handle(black_box(m));
            }
            black_box(est.pose()).local.x
        })
    });

    group.throughput(Throughput::ElementsAndBytes {
        elements: stream.len() as u64,
        bytes: lines.len() as u64,
    });
    group.bench_function("replay with JSON in and out (locd replay)", |b| {
        b.iter(|| {
            let mut sink = CountingSink(0);
            replay(
                EstimatorConfig::default(),
                read_measurements(&lines[..]),
                false,
                &mut sink,
            )
            .expect("the generated stream replays");
            assert!(sink.0 > lines.len() as u64, "pose output suspiciously short");
        })
    });
    group.finish();
}

/// Discards output but counts it, so the serialization cannot be optimised away.
struct CountingSink(u64);

impl Write for CountingSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0 += buf.len() as u64;
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

criterion_group!(benches, filter_step, replay_throughput);
criterion_main!(benches);
