//! The emulated world without ptys or clocks: a scenario run as fast as the CPU allows, giving the measurement
//! file `locd replay` and `locd eval` read, the ground truth next to it, and the calibration data files.
//!
//! Measurement lines (one JSON object each, in time order; ties: wheels, gyro, gps):
//! - `{"kind":"wheels","t":0.1,"left":152.0,"right":148.0}`: encoder speeds, mm/s, uncalibrated, quantized, the
//!   mean over the 100 ms before `t` (what a SIP carries), 10 Hz;
//! - `{"kind":"gyro","t":0.11,"rate":0.52}`: yaw rate, deg/s, counter-clockwise positive, raw (bias included),
//!   100 Hz;
//! - `{"kind":"gps","t":0.2,"lat":..,"lon":..,"sigma":0.8,"quality":"good"}`: WGS-84 degrees, the receiver's
//!   reported 1-sigma error in metres, quality `good`, `degraded` or `none` (no fix: lat/lon repeat the last fix
//!   and must not be used), 10 Hz.
//!
//! The gyro is the emulated QRS14 ([`crate::sensors::gyro::GyroSensor`], set by the scenario's `[gyro]` section,
//! read through the ADC conversion the driver uses); the GPS is the receiver's error model
//! ([`crate::sensors::gps::GpsErrorModel`], the `[gps.errors]` section) through the reference geodesy, with the
//! quality a driver would give from what the receiver reports.

use std::io;
use std::path::Path;

use rand::rngs::StdRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::geodesy_ref::local_to_geodetic;
use crate::scenario::{CalibrationSettings, Scenario};
use crate::sensors::encoders::wheel_speeds;
use crate::sensors::gps::{GpsErrorModel, GpsObservation, GpsRegime};
use crate::sensors::gyro::GyroSensor;
use crate::trajectory::{Segment, Trajectory};
use crate::world::World;
use locd_types::{GpsFix, GpsQuality, GyroRate, GyroSource, Measurement, Truth, WheelSpeeds};

/// The driver's verdict on an observation, from what the receiver reports (not from the zone the world knows):
/// no solution is `none`; few satellites or a large reported error is `degraded`; otherwise `good`, even during a
/// multipath jump the receiver does not notice.
fn gps_quality(o: &GpsObservation) -> GpsQuality {
    match o.regime {
        GpsRegime::Outage => GpsQuality::None,
        _ if o.satellites_used < 5 || o.reported_sigma > 2.0 => GpsQuality::Degraded,
        _ => GpsQuality::Good,
    }
}

/// Seconds the generator keeps running after the trajectory ends, so the final rest is in the record.
const TAIL: f64 = 1.0;

/// Derives an independent stream seed for one sensor.
fn stream_seed(seed: u64, stream: u64) -> u64 {
    seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15)
}

/// Runs `scenario` offline: measurements (wheels 10 Hz, gyro 100 Hz, GPS 10 Hz) and ground truth at 100 Hz.
/// Deterministic in `seed`. A scenario without a trajectory (or a tachometer bench) gives a robot at rest for
/// [`TAIL`] seconds.
pub fn generate(scenario: &Scenario, seed: u64) -> (Vec<Measurement>, Vec<Truth>) {
    let trajectory = scenario.trajectory.clone().unwrap_or_default();
    let duration = trajectory.duration() + TAIL;
    let mut world = World::scripted(scenario.robot, trajectory, seed);
    // A scenario's [gyro] section was checked when it was parsed.
    let mut gyro_params = scenario.gyro_board_params().unwrap_or_default().sensor;
    gyro_params.seed = stream_seed(seed, 1);
    let conversion = gyro_params.electrical;
    let mut gyro = GyroSensor::new(gyro_params);
    let gps_settings = scenario.gps_receiver_settings().unwrap_or_default();
    let mut gps = GpsErrorModel::new(gps_settings.errors, stream_seed(seed, 2));
    let mut last_fix = (scenario.datum.lat, scenario.datum.lon);
    let quantum = scenario.robot.quantization_mm_s;
    let steps = (duration * 1000.0).ceil() as u64;
    let mut measurements = Vec::with_capacity(steps as usize / 7);
    let mut truth = Vec::with_capacity(steps as usize / 10 + 1);
    truth.push(world.truth());
    let mut last_snapshot = world.encoder_snapshot();
    for k in 1..=steps {
        world.advance_to(k as f64 * 0.001, 0.001);
        let now = world.truth();
        if k % 100 == 0 {
            let snapshot = world.encoder_snapshot();
            let speeds = wheel_speeds(&last_snapshot, &snapshot, quantum);
            last_snapshot = snapshot;
            measurements.push(Measurement::Wheels(WheelSpeeds {
                t: round_time(now.t),
                left: speeds.left,
                right: speeds.right,
                odometry: None,
            }));
        }
        if k % 10 == 0 {
            let counts = gyro.sample(now.t, now.yaw_rate);
            measurements.push(Measurement::Gyro(GyroRate {
                t: round_time(now.t),
                rate: conversion.reading(counts).dps,
                saturated: false,
                source: GyroSource::Adc,
            }));
            truth.push(Truth {
                t: round_time(now.t),
                ..now
            });
        }
        if k % 100 == 0 {
            let o = gps.observe(now.t, now.x, now.y, &scenario.gps_zones);
            let quality = gps_quality(&o);
            if quality != GpsQuality::None {
                let (lat, lon, _) = local_to_geodetic(&scenario.datum, o.x, o.y, o.up_error);
                last_fix = (lat, lon);
            }
            measurements.push(Measurement::Gps(GpsFix::position(
                round_time(now.t),
                last_fix.0,
                last_fix.1,
                o.reported_sigma,
                quality,
            )));
        }
    }
    (measurements, truth)
}

/// Times on the millisecond grid, free of the float noise of summed steps.
fn round_time(t: f64) -> f64 {
    (t * 1000.0).round() / 1000.0
}

/// A robot side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Left,
    Right,
}

/// One tachometer reading next to the encoders' mean speed over the same second (mm/s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TachometerPair {
    pub side: Side,
    /// Mean encoder speed, mm/s, as the SIPs report it.
    pub encoder: f64,
    /// Tachometer speed (wheel rpm times circumference), mm/s.
    pub tachometer: f64,
}

/// One turn: what the encoders predicted and what was measured on the floor (degrees, counter-clockwise positive).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeasuredTurn {
    /// Integral of (right - left) / axle over the turn, from the reported wheel speeds, degrees.
    pub encoder_deg: f64,
    /// Measured true angle, degrees.
    pub measured_deg: f64,
    /// The nominal axle the prediction used, metres.
    pub axle_m: f64,
}

/// Calibration data of one calibration scenario.
#[derive(Clone, Debug, PartialEq)]
pub enum CalibrationData {
    Tachometer(Vec<TachometerPair>),
    Turns(Vec<MeasuredTurn>),
    /// The measurement lines of the still spell (gyro and wheels).
    Stationary(Vec<Measurement>),
}

impl CalibrationData {
    /// The file name `locd-emu offline` gives this kind of data.
    pub fn file_name(&self) -> &'static str {
        match self {
            CalibrationData::Tachometer(_) => "tachometer.txt",
            CalibrationData::Turns(_) => "turns.txt",
            CalibrationData::Stationary(_) => "stationary.jsonl",
        }
    }

    /// The file `locd calibrate` reads: for alpha, `left|right ENCODER_MM_S TACHOMETER_MM_S` per line; for beta,
    /// `PREDICTED_DEG MEASURED_DEG` per line (both with `#` comment lines first); for the gyro bias, measurement
    /// JSON lines.
    pub fn to_text(&self) -> String {
        use std::fmt::Write as _;
        let mut out = String::new();
        match self {
            CalibrationData::Tachometer(rows) => {
                out.push_str("# locd-emu tachometer bench: wheels in the air, one reading per side per second\n");
                out.push_str("# side encoder_mm_s tachometer_mm_s\n");
                for r in rows {
                    let side = match r.side {
                        Side::Left => "left",
                        Side::Right => "right",
                    };
                    let _ = writeln!(out, "{side} {} {}", r.encoder, r.tachometer);
                }
            }
            CalibrationData::Turns(rows) => {
                let axle = rows.first().map_or(0.0, |r| r.axle_m);
                let _ = writeln!(
                    out,
                    "# locd-emu measured turns: encoder-predicted angle (axle {axle} m) and measured angle"
                );
                out.push_str("# predicted_deg measured_deg\n");
                for r in rows {
                    let _ = writeln!(out, "{} {}", r.encoder_deg, r.measured_deg);
                }
            }
            CalibrationData::Stationary(rows) => {
                for r in rows {
                    // Serialising plain numbers and enums cannot fail.
                    out.push_str(&serde_json::to_string(r).unwrap_or_default());
                    out.push('\n');
                }
            }
        }
        out
    }

    /// Writes [`CalibrationData::to_text`] to `path`.
    pub fn write(&self, path: &Path) -> io::Result<()> {
        std::fs::write(path, self.to_text())
    }
}

/// The calibration data a calibration scenario produces, or `None` for other scenarios.
pub fn calibration_data(scenario: &Scenario, seed: u64) -> Option<CalibrationData> {
    match scenario.calibration.as_ref()? {
        CalibrationSettings::Tachometer {
            speeds_mm_s,
            hold_s,
            tachometer_noise,
        } => Some(CalibrationData::Tachometer(tachometer_bench(
            scenario,
            speeds_mm_s,
            *hold_s,
            *tachometer_noise,
            seed,
        ))),
        CalibrationSettings::Turns { measurement_noise_deg } => Some(CalibrationData::Turns(measured_turns(
            scenario,
            *measurement_noise_deg,
            seed,
        ))),
        CalibrationSettings::Stationary => Some(CalibrationData::Stationary(generate(scenario, seed).0)),
    }
}

/// Wheels in the air: no slip, so each encoder reads the wheel's true surface speed divided by its alpha, rounded
/// to the SIP quantum, ten times a second; the tachometer reads the true speed once a second with its own error.
fn tachometer_bench(scenario: &Scenario, speeds: &[f64], hold_s: f64, noise: f64, seed: u64) -> Vec<TachometerPair> {
    let r = &scenario.robot;
    let mut rng = StdRng::seed_from_u64(stream_seed(seed, 3));
    // The motor controller holds speed to within a fraction of a percent from one SIP to the next.
    let ripple = Normal::new(0.0, 0.003).expect("finite");
    let tach = Normal::new(0.0, noise.max(0.0)).expect("finite");
    let q = |v: f64| {
        if r.quantization_mm_s > 0.0 {
            (v / r.quantization_mm_s).round() * r.quantization_mm_s
        } else {
            v
        }
    };
    let mut out = Vec::new();
    for &speed in speeds {
        for _second in 0..hold_s.floor() as usize {
            for (side, alpha) in [(Side::Left, r.alpha_left), (Side::Right, r.alpha_right)] {
                let true_speeds: Vec<f64> = (0..10).map(|_| speed * (1.0 + ripple.sample(&mut rng))).collect();
                let encoder = true_speeds.iter().map(|v| q(v / alpha)).sum::<f64>() / 10.0;
                let mean_true = true_speeds.iter().sum::<f64>() / 10.0;
                out.push(TachometerPair {
                    side,
                    encoder,
                    tachometer: mean_true * (1.0 + tach.sample(&mut rng)),
                });
            }
        }
    }
    out
}

/// Turn segments of the trajectory with their start and end times.
fn turn_windows(trajectory: &Trajectory) -> Vec<(f64, f64)> {
    let mut t = 0.0;
    let mut out = Vec::new();
    for s in &trajectory.segments {
        let d = s.duration(&trajectory.limits);
        if matches!(s, Segment::Turn { .. }) {
            out.push((t, t + d));
        }
        t += d;
    }
    out
}

fn measured_turns(scenario: &Scenario, noise_deg: f64, seed: u64) -> Vec<MeasuredTurn> {
    let Some(trajectory) = &scenario.trajectory else {
        return Vec::new();
    };
    let (measurements, truth) = generate(scenario, seed);
    let mut rng = StdRng::seed_from_u64(stream_seed(seed, 4));
    let measure = Normal::new(0.0, noise_deg.max(0.0)).expect("finite");
    let axle = scenario.robot.axle_m;
    let theta_at = |t: f64| {
        let i = truth.partition_point(|r| r.t < t - 1e-9).min(truth.len() - 1);
        truth[i].theta
    };
    turn_windows(trajectory)
        .into_iter()
        .map(|(start, end)| {
            // SIP intervals are the 100 ms before each report: take every report whose interval overlaps the turn.
            let predicted_rad: f64 = measurements
                .iter()
                .filter_map(|m| match *m {
                    Measurement::Wheels(WheelSpeeds { t, left, right, .. }) if t > start && t - 0.1 < end => {
                        Some((right - left) / 1000.0 * 0.1 / axle)
                    }
                    _ => None,
                })
                .sum();
            let sip_before = (start * 10.0).floor() / 10.0;
            let sip_after = (end * 10.0).ceil() / 10.0;
            let true_deg = (theta_at(sip_after) - theta_at(sip_before)).to_degrees();
            MeasuredTurn {
                encoder_deg: predicted_rad.to_degrees(),
                measured_deg: true_deg + measure.sample(&mut rng),
                axle_m: axle,
            }
        })
        .collect()
}
