//! The estimator of the paper: calibrated odometry, the Kalman filter with the gyro, the gyro's bias, and GPS
//! switched in time; beside it GPS fused in an EKF (`estimator.mode = "fuse"`). Pure math on nalgebra static
//! matrices: no I/O, no clock.

pub mod config;
pub mod dead_reckoning;
pub mod effective_axle;
pub mod estimator;
pub mod fused_global;
pub mod gps_switch;
pub mod gyro_bias;
pub mod heading_alignment;
pub mod kalman;
pub mod odometry;
pub mod rest_correction;

pub use config::{EstimatorConfig, EstimatorMode};
pub use effective_axle::EffectiveAxleStatus;
pub use estimator::{Estimator, EstimatorStatus, FilterState};
pub use fused_global::FusedStatus;
pub use gps_switch::{GpsState, GpsStatus};
pub use gyro_bias::{GyroBiasState, GyroBiasStatus};
