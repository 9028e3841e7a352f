//! The robot's device task: a Pioneer AT over P2OS.
//!
//! Opens the port, runs the P2OS handshake with [`p2os::Client`], logs and publishes who the robot says it is,
//! turns every SIP into a [`Measurement::Wheels`](crate::measurement::Measurement) (and, when enabled, every
//! GYROpac into [`Measurement::Gyro`](crate::measurement::Measurement)), sends the motion commands the daemon queues
//! (re-sent every 500 ms as ARIA does), keeps the robot's watchdog fed with PULSEs, and on any loss (end of file,
//! an I/O error, SIP silence) the supervisor reopens the port. On cancellation it commands zero velocity, STOP and
//! CLOSE, flushes, and releases the port.
//!
//! The bytes-to-measurements step is [`RobotIngest`], a pure struct that `locd replay` runs on a raw recording and
//! gets the same measurements the live task produced.

mod ingest;
mod motion;
mod session;
mod sonar;
#[cfg(test)]
mod tests;

pub use ingest::{gyropac_rate, RobotIngest};
pub use motion::MotionCommand;
pub use session::RobotLost;
pub use sonar::{DiscReading, SonarRing};

use crate::devices::port::{check_port, serial_opener};
use crate::devices::supervisor::supervise;
use crate::devices::DeviceContext;
use crate::validation::{Checker, Validate};
use p2os::ModelOverrides;
use serde::{Deserialize, Serialize};
use std::future::Future;
use std::io;
use std::path::PathBuf;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::sync::{mpsc, watch};

/// The `[robot]` section of the daemon's config.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    /// Serial device of the robot. Default `/dev/ttyUSB0`.
    pub path: PathBuf,
    /// Baud rate. Default 9600, every Pioneer's rate at connection.
    pub baud: u32,
    /// Model (subclass) whose conversion factors to use instead of the one the robot names in its SYNC2 reply, for
    /// example `pionat` or `p2at`. Default: the robot's own.
    pub model: Option<String>,
    /// Replacements for single conversion factors of the model. Default: none.
    pub factors: ModelOverrides,
    /// Seconds without a SIP after which the robot counts as lost and the port is reopened. Default 1.0.
    pub sip_timeout: f64,
    /// Ask for the CONFIG packet after OPEN (logged: firmware, watchdog, gyro type). Default true.
    pub request_config: bool,
    /// Send GYRO 1 and emit the factory gyro's GYROpac readings as yaw-rate measurements. Default false.
    pub gyropac: bool,
    /// Keep the sonar running (SONAR 1 after OPEN) and publish its readings. Default false, and SONAR 0 after
    /// OPEN: 16 readings per SIP fill most of a 9600-baud line. A configured `[navigation]` turns it on, since
    /// obstacle avoidance needs it.
    pub sonar: bool,
    /// How GYROpac readings become deg/s.
    pub gyropac_constants: GyropacConstants,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            path: PathBuf::from("/dev/ttyUSB0"),
            baud: 9600,
            model: None,
            factors: ModelOverrides::default(),
            sip_timeout: 1.0,
            request_config: true,
            gyropac: false,
            sonar: false,
            gyropac_constants: GyropacConstants::default(),
        }
    }
}

/// Every factor of `[robot.factors]` with its key, for validation.
fn factor_values(f: &ModelOverrides) -> [(&'static str, Option<f64>); 8] {
    [
        ("angle_conv", f.angle_conv),
        ("dist_conv", f.dist_conv),
        ("vel_conv", f.vel_conv),
        ("range_conv", f.range_conv),
        ("diff_conv", f.diff_conv),
        ("vel2_divisor", f.vel2_divisor),
        ("max_vel", f.max_vel),
        ("max_rot_vel", f.max_rot_vel),
    ]
}

/// GYROpac conversion (`[robot.gyropac_constants]`), ARIA's by default:
/// `rate (deg/s) = -(reading - centre) × volts_per_count × deg_s_per_volt × scaler`, counter-clockwise positive.
///
/// The centre is the nominal rest value; the real rest value drifts with temperature, and that bias is the
/// estimator's to remove, so the rates are emitted relative to this fixed centre.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GyropacConstants {
    /// Volts per ADC count. Default 5.0 / 1023 (10 bits over 0-5 V).
    pub volts_per_count: f64,
    /// deg/s per volt before the scaler. Default 300 / 2.5 = 120.
    pub deg_s_per_volt: f64,
    /// ARIA's GyroScaler. Default 1.626, the value of every Pioneer parameter file.
    pub scaler: f64,
    /// Nominal rest reading, counts. Default 512.
    pub centre: f64,
}

impl Default for GyropacConstants {
    fn default() -> Self {
        GyropacConstants {
            volts_per_count: 5.0 / 1023.0,
            deg_s_per_volt: 300.0 / 2.5,
            scaler: 1.626,
            centre: 512.0,
        }
    }
}

impl Validate for RobotConfig {
    fn validate(&self, check: &mut Checker) {
        check_port(check, &self.path, self.baud, 300);
        check.range("sip_timeout", self.sip_timeout, 0.05, 60.0, "s");
        if let Some(m) = &self.model {
            check.require("model", p2os::ModelParams::lookup(m).is_some(), || {
                let known: Vec<_> = p2os::model::MODELS.iter().map(|m| m.subclass).collect();
                format!("unknown model {m:?}; known: {}", known.join(", "))
            });
        }
        check.section("factors", |c| {
            for (key, value) in factor_values(&self.factors) {
                if let Some(v) = value {
                    c.positive(key, v, "robot units");
                }
            }
        });
        check.section("gyropac_constants", |c| {
            let g = &self.gyropac_constants;
            c.positive("volts_per_count", g.volts_per_count, "V per count");
            c.positive("deg_s_per_volt", g.deg_s_per_volt, "deg/s per V");
            c.positive("scaler", g.scaler, "(a ratio)");
            c.range("centre", g.centre, 0.0, 1023.0, "counts");
        });
    }
}

/// The robot task's channels beyond its [`DeviceContext`].
pub struct RobotChannels {
    /// Motion commands from the rest of the daemon; the latest stays in force.
    pub commands: mpsc::Receiver<MotionCommand>,
    /// Each disc's newest sonar reading, replaced after every SIP with readings while the sonar is on.
    pub sonar: watch::Sender<SonarRing>,
}

impl RobotChannels {
    /// The channels around `commands`, with the receiving end of the sonar's.
    pub fn new(commands: mpsc::Receiver<MotionCommand>) -> (Self, watch::Receiver<SonarRing>) {
        let (sonar, rx) = watch::channel(SonarRing::default());
        (RobotChannels { commands, sonar }, rx)
    }
}

/// Runs the robot task on the configured serial port until `ctx.cancel` fires.
pub async fn run(config: RobotConfig, ctx: DeviceContext, channels: RobotChannels) {
    let open = serial_opener(config.path.clone(), config.baud);
    run_with(config, ctx, channels, open).await
}

/// Runs the robot task over whatever `connect` opens (the serial port, a TCP bridge to a simulator, an in-memory
/// pipe in tests). A `NotFound` error means the device is absent.
pub async fn run_with<S, F, C>(config: RobotConfig, ctx: DeviceContext, mut channels: RobotChannels, connect: C)
where
    S: AsyncRead + AsyncWrite + Unpin,
    F: Future<Output = io::Result<S>>,
    C: FnMut() -> F,
{
    let mut robot = session::Robot::new(&config, &mut channels);
    supervise(&ctx, None, connect, &mut robot).await
}
