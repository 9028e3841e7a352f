//! `locd replay --config FILE INPUT`: the estimator run offline over a measurement file, one pose per line.
//!
//! INPUT is either a raw-byte recording of `locd run --record` (told by its `LOCDREC1` magic; `--config` is then the
//! daemon's config, whose device sections set up the very decoders the daemon ran, so the poses equal the daemon's
//! bit for bit) or one [`Measurement`] per line as JSON (docs/replay.md).

use super::load_estimator_config;
use crate::config::Config;
use crate::devices::gps::ingest::GpsEvent;
use crate::devices::gyro::{GyroIngest, IngestEvent};
use crate::devices::robot::RobotIngest;
use crate::devices::DeviceKind;
use crate::fusion::{Estimator, EstimatorConfig, FilterState};
use crate::measurement::Measurement;
use crate::pose::Pose;
use crate::recorder::{RecordedChunk, RecordingError, RecordingReader, MAGIC};
use anyhow::Context;
use serde::Serialize;
use std::io::{BufRead, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Config file: the daemon's config for a recording; for a measurement file, a daemon config or the estimator
    /// table alone.
    #[arg(long)]
    pub config: PathBuf,
    /// Adds the filter's state and covariance to each line (while the filter runs).
    #[arg(long)]
    pub states: bool,
    /// Recording (`locd run --record`) or measurement file, one JSON object per line; `-` for standard input.
    pub input: PathBuf,
}

/// One output line: the pose, and with `--states` the filter.
#[derive(Serialize)]
struct ReplayLine<'a> {
    #[serde(flatten)]
    pose: &'a Pose,
    #[serde(skip_serializing_if = "Option::is_none")]
    filter: Option<FilterState>,
}

/// Reads measurement lines; blank lines and lines starting with `#` are skipped. Errors name the line.
pub fn read_measurements<R: BufRead>(reader: R) -> impl Iterator<Item = anyhow::Result<Measurement>> {
    reader.lines().enumerate().filter_map(|(i, line)| {
        let line = match line {
            Ok(l) => l,
            Err(e) => return Some(Err(anyhow::Error::new(e).context(format!("line {}", i + 1)))),
        };
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            return None;
        }
        Some(serde_json::from_str::<Measurement>(l).with_context(|| format!("line {}: not a measurement", i + 1)))
    })
}

/// Runs the estimator over `measurements`, writing one pose line per measurement. Returns the estimator.
pub fn replay<W: Write>(
    cfg: EstimatorConfig,
    measurements: impl IntoIterator<Item = anyhow::Result<Measurement>>,
    states: bool,
    out: &mut W,
) -> anyhow::Result<Estimator> {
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
) -> impl Iterator<Item = anyhow::Result<Measurement>> {
    let mut robot = config.robot.as_ref().map(RobotIngest::new);
    let mut gyro = config.gyro.as_ref().map(|g| GyroIngest::new(g.conversion, g.channel));
    let mut gps = config.gps.as_ref().map(|g| g.ingest());
    let mut events = Vec::new();
    let (gyro_config, gps_config) = (config.gyro.clone(), config.gps.clone());
    chunks.into_iter().flat_map(move |chunk| {
        let decoded: Vec<anyhow::Result<Measurement>> = match chunk {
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
                    || {
                        vec![Err(anyhow::anyhow!(
                            "the recording has {} bytes but the config no [{}]",
                            c.device,
                            c.device
                        ))]
                    },
                    |()| out.into_iter().map(Ok).collect(),
                )
            }
        };
        decoded
    })
}

/// Whether `path` starts with the recording magic.
fn is_recording(path: &Path) -> anyhow::Result<bool> {
    let mut head = [0u8; 8];
    let mut f = std::fs::File::open(path).with_context(|| format!("{}: cannot open", path.display()))?;
    let mut got = 0;
    while got < head.len() {
        match f.read(&mut head[got..])? {
            0 => break,
            n => got += n,
        }
    }
    Ok(got == head.len() && &head == MAGIC)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let recording = args.input.as_os_str() != "-" && is_recording(&args.input)?;
    let est = if recording {
        let config = Config::load(&args.config)?;
        let chunks = RecordingReader::open(&args.input)?;
        replay(
            config.estimator.clone(),
            recorded_measurements(&config, chunks),
            args.states,
            &mut out,
        )
    } else if args.input.as_os_str() == "-" {
        let cfg = load_estimator_config(&args.config)?;
        replay(cfg, read_measurements(std::io::stdin().lock()), args.states, &mut out)
    } else {
        let cfg = load_estimator_config(&args.config)?;
        let f = std::fs::File::open(&args.input).with_context(|| format!("{}: cannot open", args.input.display()))?;
        replay(
            cfg,
            read_measurements(std::io::BufReader::new(f)),
            args.states,
            &mut out,
        )
    }
    .with_context(|| format!("{}", args.input.display()))?;
    out.flush()?;
    let s = est.status();
    tracing::info!(
        measurements = s.measurements,
        rejected = s.rejected,
        late = s.late,
        gaps = s.gaps,
        distance_m = s.distance,
        "replay done"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use gyro_adc::frame::{Flags, SampleFrame};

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
