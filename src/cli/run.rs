//! `locd run` and `locd check-config`.

use super::output;
use crate::config::Config;
use crate::daemon::{self, RunOptions};
use anyhow::Context;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, clap::Args)]
pub struct RunArgs {
    /// The configuration file (see config/locd.toml).
    #[arg(long, short)]
    pub config: PathBuf,
    /// Record every byte each device sends into a new file in this directory (see docs/recording.md).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let config = Config::load_for_this_host(&args.config)?;
    tracing::info!("locd {} with {}", env!("CARGO_PKG_VERSION"), args.config.display());
    if config.device_paths().is_empty() {
        tracing::warn!(
            "no device configured in {}: every device is disabled",
            args.config.display()
        );
    }
    // One thread: the daemon's work per frame is microseconds, and on a multi-thread runtime each frame's chain of
    // wake-ups (device task, fusion task, client tasks) crossed threads, unparking idle workers, which cost more than
    // the work itself (docs/benchmarks.md). File I/O goes to tokio's blocking pool as before.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(daemon::run(
        config,
        RunOptions {
            record: args.record,
            ..RunOptions::default()
        },
    ))?;
    // Device tasks that ignored cancellation must not hold the exit back.
    runtime.shutdown_timeout(std::time::Duration::from_millis(200));
    Ok(())
}

#[derive(Clone, Debug, clap::Args)]
pub struct CheckConfigArgs {
    /// The configuration file to validate.
    pub file: PathBuf,
}

/// Validates a config file without starting anything, with the checks `run` makes on this machine; prints a summary
/// when it is valid.
pub fn check_config(args: CheckConfigArgs) -> anyhow::Result<()> {
    let config = Config::load_for_this_host(&args.file)?;
    output::print(&summary(&args.file, &config))?;
    Ok(())
}

fn summary(file: &Path, config: &Config) -> String {
    let mut out = format!("{}: ok\n", file.display());
    let devices = config.device_paths();
    for (key, path) in &devices {
        let device = key.trim_end_matches(".path");
        out += &format!("  {device} {}\n", path.display());
    }
    if devices.is_empty() {
        // Valid, but the daemon would only ever report every device disabled.
        out += "  no device configured: add a [robot], [gyro] or [gps] section\n";
    }
    out += &format!(
        "  socket {} (mode 0o{:o})\n",
        config.server.socket.display(),
        config.server.mode
    );
    if let Some(tcp) = config.server.tcp {
        out += &format!("  gpsd-compatible tcp {tcp}\n");
    }
    out += &format!("  state in {}\n", config.state.dir.display());
    out
}
