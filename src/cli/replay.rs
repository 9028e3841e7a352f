//! `locd replay --config FILE INPUT`: the estimator run offline over a measurement file, one pose per line.
//!
//! INPUT holds one [`Measurement`] per line as JSON (docs/replay.md). The estimator is driven through an iterator of
//! measurements, so any other source (a raw-byte recording run through the decoders) plugs into [`replay`].

use super::load_estimator_config;
use crate::fusion::{Estimator, EstimatorConfig, FilterState};
use crate::measurement::Measurement;
use crate::pose::Pose;
use anyhow::Context;
use serde::Serialize;
use std::io::{BufRead, BufWriter, Write};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Config file: a daemon config with an [estimator] table, or the estimator table alone.
    #[arg(long)]
    pub config: PathBuf,
    /// Adds the filter's state and covariance to each line (while the filter runs).
    #[arg(long)]
    pub states: bool,
    /// Measurement file, one JSON object per line; `-` for standard input.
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

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = load_estimator_config(&args.config)?;
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    let est = if args.input.as_os_str() == "-" {
        replay(cfg, read_measurements(std::io::stdin().lock()), args.states, &mut out)
    } else {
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
