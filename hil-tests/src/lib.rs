//! The emulated robot world: ground truth, device emulators on pseudo-terminals, and scenarios.

pub mod debian_packages;
pub mod emu;
pub mod geo_frame;
pub mod geodesy_ref;
pub mod motor_control;
pub mod obstacles;
pub mod offline;
pub mod pty;
pub mod rig;
pub mod scenario;
pub mod sensors;
pub mod trajectory;
pub mod world;
