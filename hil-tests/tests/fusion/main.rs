//! Tests of the estimator as a whole: the filter against an independent implementation, GPS switching, the paper's
//! experiments in the emulated world, replay determinism and the calibration commands.

mod accuracy;
mod calibrate;
mod capture;
mod effective_axle;
mod eval_cli;
mod filter;
mod golden;
mod gps;
mod heading;
mod replay;
mod scenarios;
mod support;
