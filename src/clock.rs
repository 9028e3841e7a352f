//! The daemon's single monotonic clock: seconds since start-up as f64.
//!
//! Only the async shell reads it; the estimator and the protocol crates are handed times. It reads tokio's clock,
//! which is the system's monotonic clock in the daemon and the simulated one in a test runtime with paused time, so
//! in-process tests run minutes of device time in a moment with every device task on this one clock.

use crate::measurement::Seconds;
use tokio::time::Instant;

#[derive(Clone, Copy, Debug)]
pub struct Clock {
    start: Instant,
}

impl Clock {
    /// A clock starting now. A test that pauses time makes its clock before the runtime, so the paused clock never
    /// reads before the start.
    pub fn new() -> Self {
        Clock { start: Instant::now() }
    }

    pub fn now(&self) -> Seconds {
        Instant::now().saturating_duration_since(self.start).as_secs_f64()
    }

    /// The instant of the clock's reading `t`, for sleeping until a deadline given in daemon time.
    pub fn instant(&self, t: Seconds) -> Instant {
        self.start + std::time::Duration::from_secs_f64(t.max(0.0))
    }
}

impl Default for Clock {
    fn default() -> Self {
        Self::new()
    }
}
