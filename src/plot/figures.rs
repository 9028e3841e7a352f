//! The figures of one evaluation written together: `locd eval` and `locd demo` take the same options and call
//! [`write`].

use super::error::ErrorFigure;
use super::map::{fixes_in_datum_frame, MapFigure};
use super::signals::SignalsFigure;
use super::{save, PlotError};
use crate::fusion::EstimatorConfig;
use crate::landmarks::Landmark;
use crate::measurement::Measurement;
use crate::offline::eval::Evaluation;
use crate::offline::signals::Signals;
use std::path::{Path, PathBuf};

/// Where the figures go.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct FigureArgs {
    /// Writes the map of the tracks against the truth here (.svg or .png; may be given more than once).
    #[arg(long)]
    pub plot: Vec<PathBuf>,
    /// Writes all the figures as PREFIX-map, PREFIX-signals and PREFIX-error, each as .svg and .png.
    #[arg(long, value_name = "PREFIX")]
    pub figures: Option<PathBuf>,
    /// The figures' title (default: the input's name).
    #[arg(long)]
    pub title: Option<String>,
    /// The daemon's marks (`marks.json` in its state directory) to draw on the map.
    #[arg(long)]
    pub marks: Option<PathBuf>,
}

impl FigureArgs {
    fn paths(&self, figure: &str) -> Vec<PathBuf> {
        let mut paths = if figure == "map" { self.plot.clone() } else { Vec::new() };
        if let Some(prefix) = &self.figures {
            let stem = prefix
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            for ext in ["svg", "png"] {
                paths.push(prefix.with_file_name(format!("{stem}-{figure}.{ext}")));
            }
        }
        paths
    }

    /// Whether any figure is asked for.
    pub fn any(&self) -> bool {
        !self.plot.is_empty() || self.figures.is_some()
    }
}

/// What the figures show besides the evaluation.
#[derive(Clone, Debug, Default)]
pub struct Extras {
    /// (x, y) in the truth's frame
    pub waypoints: Vec<(f64, f64)>,
}

/// Reads a `marks.json` as (label, x, y) in the frame the evaluation scores: the global pose where the mark has
/// one, else the local.
pub fn read_marks(path: &Path) -> anyhow::Result<Vec<(String, f64, f64)>> {
    let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let marks: Vec<Landmark> =
        serde_json::from_slice(&bytes).map_err(|e| anyhow::anyhow!("{}: not a marks file: {e}", path.display()))?;
    Ok(marks
        .into_iter()
        .map(|m| {
            let p = m.global.map_or(m.local, |g| g.pose);
            (m.label, p.x, p.y)
        })
        .collect())
}

/// Writes the figures `args` asks for; returns the paths written.
pub fn write(
    args: &FigureArgs,
    title: &str,
    eval: &Evaluation,
    cfg: &EstimatorConfig,
    measurements: &[Measurement],
    extras: &Extras,
) -> anyhow::Result<Vec<PathBuf>> {
    let title = args.title.as_deref().unwrap_or(title);
    let marks = match &args.marks {
        Some(path) => read_marks(path)?,
        None => Vec::new(),
    };
    let mut written = Vec::new();
    let mut emit = |paths: Vec<PathBuf>, f: &dyn Fn(&Path) -> Result<(), PlotError>| -> anyhow::Result<()> {
        for p in paths {
            f(&p)?;
            written.push(p);
        }
        Ok(())
    };
    let map = MapFigure {
        eval,
        title: format!("{title}: tracks against the truth"),
        gps_fixes: fixes_in_datum_frame(cfg, measurements),
        waypoints: extras.waypoints.clone(),
        marks,
    };
    emit(args.paths("map"), &|p| save(&map, p))?;
    let signal_paths = args.paths("signals");
    if !signal_paths.is_empty() {
        let signals = Signals::of_run(cfg, measurements);
        let figure = SignalsFigure {
            signals: &signals,
            truth: &eval.truth,
            title: format!("{title}: wheel speeds and yaw rate, measured and filtered"),
        };
        emit(signal_paths, &|p| save(&figure, p))?;
    }
    let error = ErrorFigure {
        eval,
        title: format!("{title}: position error against distance travelled"),
    };
    emit(args.paths("error"), &|p| save(&error, p))?;
    Ok(written)
}
