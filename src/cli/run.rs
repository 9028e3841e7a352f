//! `locd run` and `locd check-config`.

use super::output;
use crate::config::Config;
use crate::daemon::{self, RunOptions};
use crate::recorder::config::{MIN_FILE_BYTES, MIN_FILE_SECONDS};
use anyhow::Context;
use std::path::{Path, PathBuf};

#[derive(Clone, Debug, clap::Args)]
pub struct RunArgs {
    /// The configuration file (see config/locd.toml).
    #[arg(long, short)]
    pub config: PathBuf,
    /// Record every byte each device sends, and the daemon's state, into a new file in this directory (over
    /// `[recording] dir`; see docs/recording.md).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Start a new recording file once the current one holds this many bytes (over `[recording] max_file_bytes`).
    #[arg(long, value_name = "BYTES", value_parser = clap::value_parser!(u64).range(MIN_FILE_BYTES..))]
    pub record_max_bytes: Option<u64>,
    /// Start a new recording file once the current one is this many seconds old (over `[recording]
    /// max_file_seconds`).
    #[arg(long, value_name = "SECONDS", value_parser = file_seconds)]
    pub record_max_seconds: Option<f64>,
}

fn file_seconds(text: &str) -> Result<f64, String> {
    let seconds: f64 = text.parse().map_err(|e| format!("{e}"))?;
    if (MIN_FILE_SECONDS..=1e9).contains(&seconds) {
        Ok(seconds)
    } else {
        Err(format!("must be {MIN_FILE_SECONDS} to 1e9 seconds"))
    }
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let mut config = Config::load_for_this_host(&args.config)?;
    tracing::info!("locd {} with {}", env!("CARGO_PKG_VERSION"), args.config.display());
    let recording = &mut config.recording;
    recording.max_file_bytes = args.record_max_bytes.or(recording.max_file_bytes);
    recording.max_file_seconds = args.record_max_seconds.or(recording.max_file_seconds);
    if config.device_paths().is_empty() {
        tracing::warn!(
            "no device configured in {}: every device is disabled",
            args.config.display()
        );
    }
    // Zenoh reads its runtimes' shape from the environment, which is safe to change only while the process still
    // has one thread: before the async runtime starts.
    #[cfg(feature = "zenoh")]
    if config.zenoh.is_some() {
        let setting = crate::zenoh_publisher::runtimes::share_one_thread();
        tracing::debug!("zenoh: its runtimes as {setting}");
    }
    // One thread: the daemon's work per frame is microseconds, and on a multi-thread runtime each frame's chain of
    // wake-ups (device task, fusion task, client tasks) crossed threads, unparking idle workers, which cost more than
    // the work itself (docs/benchmarks.md). File I/O goes to tokio's blocking pool.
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
    if let Some(dir) = &config.recording.dir {
        let mut limits = Vec::new();
        if let Some(bytes) = config.recording.max_file_bytes {
            limits.push(format!("{bytes} bytes"));
        }
        if let Some(seconds) = config.recording.max_file_seconds {
            limits.push(format!("{seconds} s"));
        }
        let rotation = match limits.is_empty() {
            true => String::new(),
            false => format!(", a new file every {}", limits.join(" or ")),
        };
        out += &format!("  recording into {}{rotation}\n", dir.display());
    }
    out
}
