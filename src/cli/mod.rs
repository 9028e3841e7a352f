//! Offline subcommands of `locd`: calibration, replay and evaluation. Each module has a clap `Args` and a `run`.

pub mod calibrate;
pub mod eval;
pub mod replay;

use crate::fusion::EstimatorConfig;
use anyhow::Context;
use std::path::Path;

/// Loads an estimator configuration: the `[estimator]` table of a daemon config, or a file holding only it.
pub fn load_estimator_config(path: &Path) -> anyhow::Result<EstimatorConfig> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    EstimatorConfig::from_toml_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}
