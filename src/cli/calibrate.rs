//! `locd calibrate alpha|beta|gyro-bias FILE`: the calibration fits on data files (docs/calibration.md), printed
//! with their quality and as the config lines to paste into `[estimator.odometry]`; `locd calibrate beta
//! --from-recording REC --config CONFIG`: the effective axle the estimator learns from the gyro while turning, over
//! a daemon recording.

use super::output;
use super::replay::open_measurements;
use crate::calibration::{fit_alpha, fit_beta, fit_gyro_bias, parse_gyro_samples, parse_speed_pairs, parse_turn_pairs};
use crate::fusion::{EffectiveAxleStatus, Estimator};
use anyhow::Context;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand, Debug)]
pub enum What {
    /// Encoder vs tachometer speeds (wheels in the air) -> alpha per wheel pair.
    Alpha { file: PathBuf },
    /// Encoder-predicted vs measured turn angles -> beta; or, with --from-recording, beta learned from the gyro
    /// while turning over a daemon recording.
    Beta {
        #[arg(required_unless_present = "from_recording", conflicts_with = "from_recording")]
        file: Option<PathBuf>,
        /// A daemon recording (`locd run --record`: files or directories, one run) to learn beta from: the
        /// estimator replays it and reports the effective axle it learned from the gyro's turns.
        #[arg(long, value_name = "RECORDING", requires = "config", num_args = 1..)]
        from_recording: Vec<PathBuf>,
        /// The daemon config the recording was made with (its devices decode the recording; its alpha and axle
        /// length are what the printed beta is relative to).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The predicted angles were computed from encoder speeds already multiplied by this alpha (default 1: raw
        /// encoder speeds, as the robot's own odometry reports them).
        #[arg(long, default_value_t = 1.0)]
        prediction_alpha: f64,
    },
    /// A gyro recording while standing still -> bias (mean) and noise (spread).
    GyroBias { file: PathBuf },
}

fn read(path: &Path) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))
}

/// The report for one calibration, as printed.
pub fn report(what: &What) -> anyhow::Result<String> {
    let ctx = |p: &Path| format!("{}", p.display());
    Ok(match what {
        What::Alpha { file } => {
            let pairs = parse_speed_pairs(&read(file)?).with_context(|| ctx(file))?;
            let fits = fit_alpha(&pairs).with_context(|| ctx(file))?;
            let mut s = String::new();
            let line = |name: &str, f: &crate::calibration::Fit| {
                format!(
                    "# {name}: alpha = {:.5} +- {:.5} from {} pairs, residual RMS {:.3} mm/s\n",
                    f.factor, f.factor_sigma, f.n, f.residual_rms
                )
            };
            s += &line("both pairs", &fits.both);
            let (l, r) = (fits.left.unwrap_or(fits.both), fits.right.unwrap_or(fits.both));
            if let Some(f) = &fits.left {
                s += &line("left", f);
            }
            if let Some(f) = &fits.right {
                s += &line("right", f);
            }
            s += &format!(
                "[estimator.odometry]\nalpha_left = {:.6}\nalpha_right = {:.6}\n",
                l.factor, r.factor
            );
            s
        }
        What::Beta {
            from_recording,
            config: Some(config),
            ..
        } if !from_recording.is_empty() => {
            let learned = learn_beta(from_recording, config)?;
            let shown: Vec<String> = from_recording.iter().map(|p| p.display().to_string()).collect();
            if learned.turns == 0 {
                anyhow::bail!(
                    "{}: no turning spell the effective axle could be learned from (the gyro must be trusted and the \
                     robot turn at [estimator.axle] min_turn_rate_deg_s or faster through min_spell_turn_deg)",
                    shown.join(" ")
                );
            }
            format!(
                "# beta = {:.5} +- {:.5} (1-sigma) learned from the gyro over {} turning spells ({} refused as slip), \
                 effective axle {:.4} m\n[estimator.odometry]\nbeta = {:.6}\n",
                learned.beta, learned.beta_sigma, learned.turns, learned.rejected, learned.axle_m, learned.beta
            )
        }
        What::Beta {
            file: Some(file),
            prediction_alpha,
            ..
        } => {
            if !(prediction_alpha.is_finite() && *prediction_alpha > 0.0) {
                anyhow::bail!("--prediction-alpha must be > 0");
            }
            let turns = parse_turn_pairs(&read(file)?).with_context(|| ctx(file))?;
            let (beta, fit) = fit_beta(&turns, *prediction_alpha).with_context(|| ctx(file))?;
            format!(
                "# beta = {beta:.5} from {} turns (measured = {:.5} x predicted), residual RMS {:.3} deg\n\
                 [estimator.odometry]\nbeta = {beta:.6}\n",
                fit.n, fit.factor, fit.residual_rms
            )
        }
        What::Beta { .. } => anyhow::bail!("calibrate beta needs a turns FILE, or --from-recording with --config"),
        What::GyroBias { file } => {
            let samples = parse_gyro_samples(&read(file)?).with_context(|| ctx(file))?;
            let b = fit_gyro_bias(&samples).with_context(|| ctx(file))?;
            format!(
                "# gyro bias = {:.4} deg/s +- {:.4} (standard error), spread {:.4} deg/s, {} samples\n\
                 # the daemon estimates the bias itself while standing still at start-up; to trust the gyro from the\n\
                 # first sample instead (as the paper did), give it the bias:\n\
                 [estimator.gyro]\ninitial_bias_deg_s = {:.6}\n",
                b.mean, b.mean_sigma, b.spread, b.n, b.mean
            )
        }
    })
}

/// Replays a daemon recording (or a measurement file, `locd replay`'s input) through the estimator of its config,
/// learning the effective axle on, and returns what it learned.
fn learn_beta(recording: &[PathBuf], config: &Path) -> anyhow::Result<EffectiveAxleStatus> {
    let shown: Vec<String> = recording.iter().map(|p| p.display().to_string()).collect();
    let (mut cfg, measurements) = open_measurements(recording, config)?;
    cfg.axle.learn = true;
    let mut estimator = Estimator::new(cfg);
    for m in measurements {
        estimator.handle(&m.with_context(|| shown.join(" "))?);
    }
    Ok(estimator.status().effective_axle)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    output::print(&report(&args.what)?)?;
    Ok(())
}
