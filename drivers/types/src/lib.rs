//! The types the locd daemon and the emulated world (`hil-tests`) share, defined once: the measurements the devices
//! hand to the estimator, the ground truth of the emulated robot, the datum that anchors the local frame, and the
//! JSON-lines files that carry measurements and truth between `locd-emu`, `locd replay` and `locd eval`.
//!
//! No I/O beyond reading and writing those files, no clock, no randomness.

pub mod civil;
pub mod datum;
pub mod json_lines;
pub mod measurement;
pub mod serial_line;
pub mod truth;

pub use datum::Datum;
pub use measurement::{
    GpsFix, GpsQuality, GpsReport, GyroRate, GyroSource, Measurement, Seconds, WheelOdometry, WheelSpeeds,
};
pub use truth::Truth;
