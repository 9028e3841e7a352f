//! `locd eval --config FILE --truth TRUTH INPUT`: the paper's three techniques and the oracle side by side on one
//! input ([`crate::offline::eval`]): Table 1 and the error over time printed (or, with `--json`, one object per
//! technique), the figures (`crate::plot`) written.

use super::output;
use crate::config::Config;
use crate::measurement::Measurement;
use crate::offline::eval::{check_frames, evaluate_in, ScoredFrame};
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
    #[cfg(feature = "plots")]
    #[command(flatten)]
    pub figures: crate::plot::figures::FigureArgs,
    /// Leaves out the input's GPS fixes: the indoor runs of Table 1 (the emulator's measurement files carry a fix
    /// every 0.1 s whatever the scenario).
    #[arg(long)]
    pub without_gps: bool,
    /// The pose compared with the truth: `global` (the default: the global pose where it exists, which needs the
    /// truth's datum in `[estimator.datum]` when the input has good GPS) or `local` (the dead-reckoned pose, in the
    /// robot's start frame like the emulator's truth).
    #[arg(long, value_enum, default_value_t = FrameArg::Global)]
    pub frame: FrameArg,
    /// Prints one JSON object per technique and line (technique, distance_m, final_error_m, final_error_pct,
    /// max_error_m, rms_error_m, final_heading_error_deg), the oracle last, instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Spacing of the error-over-time table, seconds.
    #[arg(long, default_value_t = 1.0)]
    pub interval: f64,
    /// Measurement file (docs/replay.md).
    pub input: PathBuf,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FrameArg {
    Global,
    Local,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = Config::load_estimator(&args.config)?;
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
    let frame = match args.frame {
        FrameArg::Global => ScoredFrame::GlobalWhereKnown,
        FrameArg::Local => ScoredFrame::Local,
    };
    check_frames(&cfg, &measurements, frame).with_context(|| format!("{}", args.config.display()))?;
    let ev = evaluate_in(&cfg, &measurements, truth, args.interval, frame)?;
    if args.json {
        output::print(&ev.json_lines())?;
    } else {
        output::print(&ev.table())?;
    }
    #[cfg(feature = "plots")]
    if args.figures.any() {
        let title = args
            .input
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let extras = crate::plot::figures::Extras::default();
        for path in crate::plot::figures::write(&args.figures, &title, &ev, &cfg, &measurements, &extras)? {
            output::print(&format!("figure: {}\n", path.display()))?;
        }
    }
    Ok(())
}
