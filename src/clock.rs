//! The daemon's single monotonic clock: seconds since start-up as f64.
//!
//! Only the async shell reads it; the estimator and the protocol crates are handed times.

use crate::measurement::Seconds;
use std::time::Instant;

#[derive(Clone, Copy, Debug)]
pub struct Clock {
    start: Instant,
}

impl Clock {
    pub fn new() -> Self {
        Clock { start: Instant::now() }
    }

    pub fn now(&self) -> Seconds {
        self.start.elapsed().as_secs_f64()
    }

    /// The clock's reading for an instant taken elsewhere (for example at a read's completion).
    pub fn at(&self, instant: Instant) -> Seconds {
        instant.saturating_duration_since(self.start).as_secs_f64()
    }
}

impl Default for Clock {
    fn default() -> Self {
        Self::new()
    }
}
