//! `locd replay --config FILE INPUT...`: the estimator run offline over recordings, raw device captures or a
//! measurement file, one pose (or, with `--measurements`, one decoded measurement) per line on standard output
//! ([`crate::offline::replay`], [`crate::offline::capture`], docs/replay.md).

use super::output;
use crate::config::Config;
use crate::fusion::EstimatorConfig;
use crate::measurement::Measurement;
use crate::offline::capture::{capture_chunks, CaptureSpec};
use crate::offline::replay::{recorded_measurements, replay, ReplayError};
use crate::recorder::is_recording;
use crate::recorder::sequence::{open_sequence, recording_files};
use anyhow::Context;
use locd_types::json_lines::read_measurements;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Config file: the daemon's config for a recording or a capture; for a measurement file, a daemon config or
    /// the estimator's tables alone.
    #[arg(long)]
    pub config: PathBuf,
    /// Adds the filter's state and covariance to each line (while the filter runs).
    #[arg(long)]
    pub states: bool,
    /// A raw capture of one device's bytes instead of a recording, decoded by the config's section for it
    /// (NovAtel binary or ASCII logs and NMEA for gps, a P2OS stream for robot, the board's frames for gyro);
    /// once per device.
    #[arg(long, value_name = "DEVICE=FILE")]
    pub capture: Vec<CaptureSpec>,
    /// Print the measurements decoded from the input (the measurement-file format) instead of poses.
    #[arg(long)]
    pub measurements: bool,
    /// Recordings (`locd run --record`: files, or directories of them, replayed one after the other as one run),
    /// or one measurement file, one JSON object per line; `-` for standard input.
    #[arg(required_unless_present = "capture", conflicts_with = "capture", num_args = 1..)]
    pub inputs: Vec<PathBuf>,
}

/// Measurements in time order, the first error ending them.
pub type MeasurementStream = Box<dyn Iterator<Item = Result<Measurement, ReplayError>>>;

/// The estimator's config and the measurements of `inputs`: recordings (files or directories, one run, decoded by
/// the daemon config at `config`), or one measurement file (`-` for standard input; `config` a daemon config or the
/// estimator's tables alone).
pub fn open_measurements(inputs: &[PathBuf], config: &Path) -> anyhow::Result<(EstimatorConfig, MeasurementStream)> {
    let stdin = inputs.len() == 1 && inputs[0].as_os_str() == "-";
    let files = if stdin { Vec::new() } else { recording_files(inputs)? };
    let mut recordings = 0;
    for file in &files {
        recordings += usize::from(is_recording(file).with_context(|| format!("{}: cannot open", file.display()))?);
    }
    if recordings > 0 && recordings < files.len() || recordings == 0 && files.len() > 1 {
        anyhow::bail!("several inputs must all be recordings; a measurement file is replayed alone");
    }
    Ok(if recordings > 0 {
        let config = Config::load(config)?;
        let estimator = config.estimator.clone();
        (
            estimator,
            Box::new(recorded_measurements(&config, open_sequence(files))),
        )
    } else if stdin {
        let lines = read_measurements(std::io::stdin().lock()).map(|m| m.map_err(ReplayError::from));
        (Config::load_estimator(config)?, Box::new(lines))
    } else {
        let input = &files[0];
        let f = std::fs::File::open(input).with_context(|| format!("{}: cannot open", input.display()))?;
        let lines = read_measurements(std::io::BufReader::new(f)).map(|m| m.map_err(ReplayError::from));
        (Config::load_estimator(config)?, Box::new(lines))
    })
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut out = BufWriter::new(output::stdout());
    let shown: Vec<String> = match args.capture.is_empty() {
        true => args.inputs.iter().map(|p| p.display().to_string()).collect(),
        false => args
            .capture
            .iter()
            .map(|c| format!("{}={}", c.device, c.path.display()))
            .collect(),
    };
    let shown = shown.join(" ");
    let (estimator, measurements): (_, MeasurementStream) = if !args.capture.is_empty() {
        let config = Config::load(&args.config)?;
        let chunks = capture_chunks(&config, &args.capture)?;
        let estimator = config.estimator.clone();
        (
            estimator,
            Box::new(recorded_measurements(&config, chunks.into_iter().map(Ok))),
        )
    } else {
        open_measurements(&args.inputs, &args.config)?
    };
    if args.measurements {
        let mut n = 0u64;
        for m in measurements {
            let m = m.with_context(|| shown.clone())?;
            serde_json::to_writer(&mut out, &m)?;
            out.write_all(b"\n")?;
            n += 1;
        }
        out.flush()?;
        tracing::info!(measurements = n, "decoded");
        return Ok(());
    }
    let est = replay(estimator, measurements, args.states, &mut out).with_context(|| shown.clone())?;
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
