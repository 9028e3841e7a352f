//! locd: a localization daemon for mobile robots.
//!
//! The system of Goel, Roumeliotis and Sukhatme ("Robust localization using relative and absolute position
//! estimates"): calibrated Pioneer AT odometry fused with a rate gyro in a Kalman filter, GPS used while it is good and
//! bridged by dead reckoning while it is lost. See docs/architecture.md for the data flow.

pub mod calibration;
pub mod cli;
pub mod clock;
pub mod config;
pub mod daemon;
pub mod device_kind;
pub mod devices;
pub mod draining_read;
pub mod fusion;
pub mod geodesy;
pub mod landmarks;
pub mod live_view;
pub mod measurement;
pub mod navigation;
pub mod offline;
#[cfg(feature = "plots")]
pub mod plot;
pub mod pose;
pub mod protocol;
pub mod read_watched;
pub mod recorder;
pub mod server;
pub mod validation;
pub mod wall_time;
pub mod zenoh_publisher;
