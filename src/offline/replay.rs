//! The estimator run offline over recorded measurements, one pose per line (`locd replay`, docs/replay.md).
//!
//! The input is either a raw-byte recording of `locd run --record` (MCAP or `LOCDREC1`, told by their magic), decoded by the
//! device sections of the daemon's config, which set up the very decoders the daemon ran, so the poses equal the
//! daemon's bit for bit; or one [`Measurement`] per line as JSON ([`locd_types::json_lines`]).

use crate::config::Config;
use crate::devices::gps::ingest::GpsEvent;
use crate::devices::gyro::{GyroIngest, IngestEvent};
use crate::devices::robot::RobotIngest;
use crate::devices::DeviceKind;
use crate::fusion::{Estimator, EstimatorConfig, FilterState};
use crate::measurement::Measurement;
use crate::pose::Pose;
use crate::recorder::{RecordedChunk, RecordingError};
use locd_types::json_lines::LineError;
use serde::Serialize;
use std::io::{self, Write};
use thiserror::Error;

/// Why a replay stopped.
#[derive(Debug, Error)]
pub enum ReplayError {
    #[error(transparent)]
    Line(#[from] LineError),
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("the recording has {0} bytes but the config no [{0}]")]
    DeviceNotConfigured(DeviceKind),
    #[error("writing a pose")]
    Write(#[from] io::Error),
    #[error("writing a pose")]
    Serialize(#[from] serde_json::Error),
}

/// One output line: the pose, and with `states` the filter.
#[derive(Serialize)]
struct ReplayLine<'a> {
    #[serde(flatten)]
    pose: &'a Pose,
    #[serde(skip_serializing_if = "Option::is_none")]
    filter: Option<FilterState>,
}

/// Runs the estimator over `measurements`, writing one pose line per measurement. Returns the estimator.
///
/// `measurements` are measurement-file lines ([`locd_types::json_lines::read_measurements`]) or a recording's
/// ([`recorded_measurements`]); the first error ends the replay.
pub fn replay<W: Write, E>(
    cfg: EstimatorConfig,
    measurements: impl IntoIterator<Item = Result<Measurement, E>>,
    states: bool,
    out: &mut W,
) -> Result<Estimator, ReplayError>
where
    ReplayError: From<E>,
{
    let mut est = Estimator::new(cfg);
    for m in measurements {
        est.handle(&m?);
        let pose = est.pose();
        let line = ReplayLine {
            pose: &pose,
            filter: if states { est.filter_state() } else { None },
        };
        serde_json::to_writer(&mut *out, &line)?;
        out.write_all(b"\n")?;
    }
    Ok(est)
}

/// The measurements of a raw-byte recording: each chunk through its device's decoder, set up from `config` as the
/// daemon's device task sets it up. Chunks of a device the config leaves out are an error.
pub fn recorded_measurements(
    config: &Config,
    chunks: impl IntoIterator<Item = Result<RecordedChunk, RecordingError>>,
) -> impl Iterator<Item = Result<Measurement, ReplayError>> {
    let mut robot = config.robot.as_ref().map(RobotIngest::new);
    let mut gyro = config.gyro.as_ref().map(|g| GyroIngest::new(g.conversion, g.channel));
    let mut gps = config.gps.as_ref().map(|g| g.ingest());
    let mut events = Vec::new();
    let (gyro_config, gps_config) = (config.gyro.clone(), config.gps.clone());
    chunks.into_iter().flat_map(move |chunk| {
        let decoded: Vec<Result<Measurement, ReplayError>> = match chunk {
            Err(e) => vec![Err(e.into())],
            // A new session of the gyro or GPS task (`DeviceContext::start_session`): its decoders start afresh,
            // as the task's did. The robot task keeps its decoder across reconnects, and so does replay.
            Ok(c) if c.bytes.is_empty() => {
                match c.device {
                    DeviceKind::Robot => {}
                    DeviceKind::Gyro => gyro = gyro_config.as_ref().map(|g| GyroIngest::new(g.conversion, g.channel)),
                    DeviceKind::Gps => gps = gps_config.as_ref().map(|g| g.ingest()),
                }
                Vec::new()
            }
            Ok(c) => {
                let mut out = Vec::new();
                match c.device {
                    DeviceKind::Robot => robot.as_mut().map(|r| r.push(c.t, &c.bytes, &mut out)),
                    DeviceKind::Gyro => gyro.as_mut().map(|g| {
                        events.clear();
                        g.push(c.t, &c.bytes, &mut events);
                        out.extend(events.drain(..).filter_map(|e| match e {
                            IngestEvent::Rate(r) => Some(Measurement::Gyro(r)),
                            _ => None,
                        }));
                    }),
                    DeviceKind::Gps => gps.as_mut().map(|g| {
                        out.extend(g.push(c.t, &c.bytes).into_iter().filter_map(|e| match e {
                            GpsEvent::Fix(f) => Some(Measurement::Gps(f)),
                            _ => None,
                        }));
                    }),
                }
                .map_or_else(
                    || vec![Err(ReplayError::DeviceNotConfigured(c.device))],
                    |()| out.into_iter().map(Ok).collect(),
                )
            }
        };
        decoded
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use gyro_adc::frame::{Flags, SampleFrame};
    use std::path::Path;

    /// `n` gyro frames 10 ms apart, one chunk each: board clock from `board_us`, daemon time from `t0`.
    fn gyro_chunks(board_us: u32, t0: f64, n: u32) -> Vec<RecordedChunk> {
        (0..n)
            .map(|i| RecordedChunk {
                device: DeviceKind::Gyro,
                t: t0 + 0.01 * f64::from(i),
                bytes: SampleFrame::new(
                    i as u8,
                    Flags::new(false, false),
                    board_us + 10_000 * i,
                    &[2048 + i as u16 % 7],
                )
                .unwrap()
                .to_bytes(),
            })
            .collect()
    }

    /// The (time, rate) bits of the gyro measurements replay decodes from `chunks`.
    fn rates(config: &Config, chunks: Vec<RecordedChunk>) -> Vec<(u64, u64)> {
        recorded_measurements(config, chunks.into_iter().map(Ok))
            .map(|m| match m.unwrap() {
                Measurement::Gyro(g) => (g.t.to_bits(), g.rate.to_bits()),
                other => panic!("not a gyro rate: {other:?}"),
            })
            .collect()
    }

    #[test]
    fn a_session_marker_starts_the_gyro_decoding_afresh_as_the_task_does() {
        let config = Config::parse("[gyro]\n", Path::new("test.toml")).unwrap();
        // A session, then, 6 s later, a reconnection to a board whose clock stood still meanwhile (powered off).
        let first = gyro_chunks(5_000_000, 1.0, 300);
        let second = gyro_chunks(8_000_000, 10.0, 300);
        let marker = RecordedChunk {
            device: DeviceKind::Gyro,
            t: 9.9,
            bytes: Vec::new(),
        };
        let fresh = rates(&config, second.clone());
        assert_eq!(fresh.len(), 300);
        let marked = rates(
            &config,
            first.iter().cloned().chain([marker]).chain(second.clone()).collect(),
        );
        assert_eq!(marked[marked.len() - fresh.len()..], fresh[..]);
        // Without the marker the old board clock maps the new session's samples elsewhere.
        let unmarked = rates(&config, first.into_iter().chain(second).collect());
        assert_ne!(unmarked[unmarked.len() - fresh.len()..], fresh[..]);
    }
}
