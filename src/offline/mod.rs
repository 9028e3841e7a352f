//! The estimator away from the devices: replaying recordings and measurement files, and scoring the paper's three
//! techniques against ground truth. `locd replay` and `locd eval` print what these compute.

pub mod capture;
pub mod eval;
pub mod replay;
pub mod signals;
