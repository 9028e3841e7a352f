//! Device emulators: each speaks its device's protocol on a pseudo-terminal, reading the shared world.

pub mod gps_pty;
pub mod gps_receiver;
pub mod robot;
