//! `locd`: thin dispatch to `locd::cli`.

use clap::{Parser, Subcommand};
use locd::cli;
use std::process::ExitCode;

/// Localization daemon for mobile robots (Pioneer AT odometry, rate gyro, NovAtel GPS).
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(flatten)]
    log: cli::LogArgs,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the daemon.
    Run(cli::run::RunArgs),
    /// The emulated robot, gyro and GPS with the daemon on them: live pose against truth, then Table 1.
    #[cfg(feature = "emulator")]
    Demo(cli::demo::DemoArgs),
    /// Validate a configuration file without starting.
    CheckConfig(cli::run::CheckConfigArgs),
    /// Print the current pose.
    Pose(cli::client::ClientArgs),
    /// Stream poses (or gpsd TPV reports).
    Watch(cli::client::WatchArgs),
    /// Print device and estimator status.
    Status(cli::client::ClientArgs),
    /// Mark the current pose as a landmark.
    Mark(cli::client::MarkArgs),
    /// List the landmarks.
    Marks(cli::client::ClientArgs),
    /// Drive to one waypoint (authorised users; follows it until arrival unless --detached).
    Goto(cli::nav::GotoArgs),
    /// Drive a route file (authorised users; follows it until arrival unless --detached).
    Route(cli::nav::RouteArgs),
    /// Stop the route in progress (authorised users).
    Stop(cli::client::ClientArgs),
    /// Print the navigator's status.
    Nav(cli::client::ClientArgs),
    /// Calibration fits on data files (docs/calibration.md).
    Calibrate(cli::calibrate::Args),
    /// The estimator offline over a measurement file, one pose per line as JSON (docs/replay.md).
    Replay(cli::replay::Args),
    /// A recording rewritten as MCAP (a `LOCDREC1` file, typically; docs/recording.md).
    ConvertRecording(cli::convert_recording::Args),
    /// The paper's three techniques against ground truth: Table 1 and a plot.
    Eval(cli::eval::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let quiet = !matches!(cli.command, Command::Run(_) | Command::CheckConfig(_));
    cli::init_logging(&cli.log, quiet);
    cli::exit(match cli.command {
        Command::Run(a) => cli::run::run(a),
        #[cfg(feature = "emulator")]
        Command::Demo(a) => cli::demo::demo(a),
        Command::CheckConfig(a) => cli::run::check_config(a),
        Command::Pose(a) => cli::client::pose(a),
        Command::Watch(a) => cli::client::watch(a),
        Command::Status(a) => cli::client::status(a),
        Command::Mark(a) => cli::client::mark(a),
        Command::Marks(a) => cli::client::marks(a),
        Command::Goto(a) => cli::nav::goto(a),
        Command::Route(a) => cli::nav::route(a),
        Command::Stop(a) => cli::nav::stop(a),
        Command::Nav(a) => cli::nav::nav(a),
        Command::Calibrate(a) => cli::calibrate::run(a),
        Command::Replay(a) => cli::replay::run(a),
        Command::ConvertRecording(a) => cli::convert_recording::run(a),
        Command::Eval(a) => cli::eval::run(a),
    })
}
