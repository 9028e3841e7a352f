//! `locd replay --config FILE INPUT`: the estimator run offline over a recording or a measurement file, one pose per
//! line on standard output ([`crate::offline::replay`], docs/replay.md).

use super::output;
use crate::config::Config;
use crate::fusion::EstimatorConfig;
use crate::offline::replay::{recorded_measurements, replay};
use crate::recorder::{is_recording, open_recording, up_to_truncation};
use anyhow::Context;
use locd_types::json_lines::read_measurements;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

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

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut out = BufWriter::new(output::stdout());
    let stdin = args.input.as_os_str() == "-";
    let recording =
        !stdin && is_recording(&args.input).with_context(|| format!("{}: cannot open", args.input.display()))?;
    let est = if recording {
        let config = Config::load(&args.config)?;
        let chunks = up_to_truncation(open_recording(&args.input)?);
        replay(
            config.estimator.clone(),
            recorded_measurements(&config, chunks),
            args.states,
            &mut out,
        )
    } else if stdin {
        let cfg = EstimatorConfig::load(&args.config)?;
        replay(cfg, read_measurements(std::io::stdin().lock()), args.states, &mut out)
    } else {
        let cfg = EstimatorConfig::load(&args.config)?;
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
