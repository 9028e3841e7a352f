//! `locd replay --config FILE INPUT`: the estimator run offline over a recording or a measurement file, one pose per
//! line on standard output ([`crate::offline::replay`], docs/replay.md).

use super::output;
use crate::config::Config;
use crate::fusion::EstimatorConfig;
use crate::offline::replay::{recorded_measurements, replay};
use crate::recorder::is_recording;
use crate::recorder::sequence::{open_sequence, recording_files};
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
    /// Recordings (`locd run --record`: files, or directories of them, replayed one after the other as one run),
    /// or one measurement file, one JSON object per line; `-` for standard input.
    #[arg(required = true, num_args = 1..)]
    pub inputs: Vec<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut out = BufWriter::new(output::stdout());
    let stdin = args.inputs.len() == 1 && args.inputs[0].as_os_str() == "-";
    let files = if stdin {
        Vec::new()
    } else {
        recording_files(&args.inputs)?
    };
    let mut recordings = 0;
    for file in &files {
        recordings += usize::from(is_recording(file).with_context(|| format!("{}: cannot open", file.display()))?);
    }
    if recordings > 0 && recordings < files.len() || recordings == 0 && files.len() > 1 {
        anyhow::bail!("several inputs must all be recordings; a measurement file is replayed alone");
    }
    let shown = args
        .inputs
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(" ");
    let est = if recordings > 0 {
        let config = Config::load(&args.config)?;
        let chunks = open_sequence(files);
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
        let input = &files[0];
        let f = std::fs::File::open(input).with_context(|| format!("{}: cannot open", input.display()))?;
        replay(
            cfg,
            read_measurements(std::io::BufReader::new(f)),
            args.states,
            &mut out,
        )
    }
    .with_context(|| shown.clone())?;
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
