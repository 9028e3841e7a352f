//! What the device tasks hand to the estimator: timestamped, decoded, still uncalibrated measurements. The types are
//! [`locd_types::measurement`]'s, shared with the emulated world that writes measurement files.

pub use locd_types::measurement::*;
