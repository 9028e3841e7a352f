//! The `locd` command line: each subcommand's arguments and entry point. `src/main.rs` only dispatches.

// Every command writes through `output::stdout`, so that a closed pipe ends it quietly.
#![deny(clippy::print_stdout)]

pub mod calibrate;
pub mod client;
pub mod convert_recording;
#[cfg(feature = "emulator")]
pub mod demo;
#[cfg(feature = "emulator")]
pub mod demo_route;
pub mod eval;
pub mod nav;
pub mod output;
pub mod replay;
pub mod run;

use crate::validation::ConfigError;
use std::process::ExitCode;

/// Global options.
#[derive(Clone, Debug, clap::Args)]
pub struct LogArgs {
    /// More log output (-v debug, -vv trace); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
}

/// Exit status for a configuration error (sysexits EX_CONFIG); the systemd unit does not restart on it.
pub const EXIT_CONFIG: u8 = 78;

/// Logs to stderr: with timestamps on a terminal, without them under systemd (the journal adds its own), no colours
/// unless stderr is a terminal.
///
/// `quiet` commands (the demo with its live view, the offline tools) show only warnings unless `-v` asks for more;
/// the daemon logs at info.
pub fn init_logging(args: &LogArgs, quiet: bool) {
    use std::io::IsTerminal;
    use tracing_subscriber::EnvFilter;
    let default = match args.verbose {
        0 if quiet => "warn",
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    let terminal = std::io::stderr().is_terminal();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(terminal)
        .with_target(args.verbose > 0);
    let result = if std::env::var_os("JOURNAL_STREAM").is_some() {
        builder.without_time().try_init()
    } else {
        builder.try_init()
    };
    // Only fails if a subscriber is already installed, which is then the one to use.
    let _ = result;
}

/// Turns a subcommand's result into the process exit status, printing the error: [`EXIT_CONFIG`] for a
/// configuration error wherever it arose (`run`, `check-config` and the offline tools alike); success, silently,
/// when the reader of standard output has gone ([`output::closed`]).
pub fn exit(result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if output::closed(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("locd: {e:#}");
            if e.chain().any(|cause| cause.is::<ConfigError>()) {
                ExitCode::from(EXIT_CONFIG)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
