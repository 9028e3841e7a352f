//! Sensor models: what each device reports about the world's true state.

pub mod encoders;
pub mod gps;
