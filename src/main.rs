//! The `locd` command line: one binary, one subcommand per job.

use clap::{Parser, Subcommand};
use locd::cli;

#[derive(Parser, Debug)]
#[command(name = "locd", version, about = "Localization daemon for mobile robots")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Calibration fits on data files (docs/calibration.md).
    Calibrate(cli::calibrate::Args),
    /// The estimator offline over a measurement file, one pose per line as JSON (docs/replay.md).
    Replay(cli::replay::Args),
    /// The paper's three techniques against ground truth: Table 1 and a plot.
    Eval(cli::eval::Args),
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()))
        .init();
    let result = match Cli::parse().command {
        Command::Calibrate(a) => cli::calibrate::run(a),
        Command::Replay(a) => cli::replay::run(a),
        Command::Eval(a) => cli::eval::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("locd: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
