//! Models of the physical sensors: each turns the world's ground truth into what the real sensor would output.
//! Pure and seeded, so a scenario replays identically.

pub mod encoders;
pub mod gps;
pub mod gyro;
pub mod sonar;
