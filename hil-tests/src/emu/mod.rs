//! Device emulators: each device's protocol side as a sans-IO state machine, plus the async runners that serve
//! it on a byte stream (a pseudo-terminal in `locd-emu`, an in-memory pipe in unit tests).

pub mod gps_capture;
pub mod gps_pty;
pub mod gps_receiver;
pub mod gyro_board;
pub mod gyro_pty;
pub mod gyro_serve;
pub mod line;
pub mod robot;
