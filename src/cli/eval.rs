//! `locd eval --config FILE --truth TRUTH INPUT`: the paper's three techniques side by side on one input
//! ([`crate::offline::eval`]): Table 1 and the error over time printed, the Figure 4 style plot written.

use super::output;
use crate::fusion::EstimatorConfig;
use crate::measurement::Measurement;
use crate::offline::eval::evaluate;
use anyhow::Context;
use locd_types::json_lines::{read_measurements, read_truth};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub config: PathBuf,
    /// Ground truth, one `Truth` JSON object per line.
    #[arg(long)]
    pub truth: PathBuf,
    /// Writes the three traces and the truth as SVG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Leaves out the input's GPS fixes: the indoor runs of Table 1 (the emulator's measurement files carry a fix
    /// every 0.1 s whatever the scenario).
    #[arg(long)]
    pub without_gps: bool,
    /// Spacing of the error-over-time table, seconds.
    #[arg(long, default_value_t = 1.0)]
    pub interval: f64,
    /// Measurement file (docs/replay.md).
    pub input: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = EstimatorConfig::load(&args.config)?;
    let truth_text =
        std::fs::read_to_string(&args.truth).with_context(|| format!("{}: cannot read", args.truth.display()))?;
    let truth = read_truth(&truth_text).with_context(|| format!("{}", args.truth.display()))?;
    let f = std::fs::File::open(&args.input).with_context(|| format!("{}: cannot open", args.input.display()))?;
    let mut measurements = read_measurements(std::io::BufReader::new(f))
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("{}", args.input.display()))?;
    if args.without_gps {
        measurements.retain(|m| !matches!(m, Measurement::Gps(_)));
    }
    let ev = evaluate(&cfg, &measurements, truth, args.interval)?;
    output::print(&ev.table())?;
    if let Some(path) = &args.plot {
        std::fs::write(path, ev.svg()).with_context(|| format!("{}: cannot write", path.display()))?;
    }
    Ok(())
}
