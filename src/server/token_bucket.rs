//! A token bucket: a sustained rate of events with bursts allowed, for the server's flood limits (one per client
//! for requests, one across all clients for marks).

use tokio::time::Instant;

/// Events allowed at `rate` per second sustained, in bursts of up to twice that.
#[derive(Debug)]
pub struct TokenBucket {
    tokens: f64,
    rate: f64,
    capacity: f64,
    last: Instant,
}

impl TokenBucket {
    pub fn new(rate: u32) -> Self {
        let rate = f64::from(rate.max(1));
        TokenBucket {
            tokens: 2.0 * rate,
            rate,
            capacity: 2.0 * rate,
            last: Instant::now(),
        }
    }

    pub fn take(&mut self, now: Instant) -> bool {
        let elapsed = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + elapsed * self.rate).min(self.capacity);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_burst_of_twice_the_rate_then_the_rate() {
        let start = Instant::now();
        let mut bucket = TokenBucket::new(10);
        assert_eq!((0..25).filter(|_| bucket.take(start)).count(), 20);
        // 10 per second: one token per 100 ms.
        let taken = (1..=21)
            .filter(|i| bucket.take(start + Duration::from_millis(50 * i)))
            .count();
        assert_eq!(taken, 10);
    }
}
