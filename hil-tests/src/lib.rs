//! The emulated robot world: ground truth, device emulators on pseudo-terminals, and scenarios.

pub mod emu;
pub mod geo_frame;
pub mod sensors;
pub mod truth;
