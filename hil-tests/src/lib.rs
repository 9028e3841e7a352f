//! The emulated robot world: ground truth, device emulators on pseudo-terminals, and scenarios.

pub mod geo_frame;
pub mod pty;
pub mod truth;
