//! The limit on `?MARK` across all clients. Each client's request limit still lets a few clients together send more
//! marks than any use needs, each one a write and a sync of the landmark store; beyond this limit a mark gets an
//! ERROR without reaching the estimator's task. Refusals are counted and logged once per
//! [`super::log_rate::LOG_INTERVAL`], with the count of the others.

use super::log_rate::{with_unlogged, LogRate};
use super::token_bucket::TokenBucket;
use tokio::time::Instant;

#[derive(Debug)]
pub struct MarkRate {
    per_second: u32,
    bucket: TokenBucket,
    log: LogRate,
    refused: u64,
}

impl MarkRate {
    /// `per_second` marks sustained, bursts of twice that.
    pub fn new(per_second: u32) -> Self {
        MarkRate {
            per_second,
            bucket: TokenBucket::new(per_second),
            log: LogRate::default(),
            refused: 0,
        }
    }

    /// Takes a mark at `now`: `Ok` within the limit, else the refusal to send back (counted, and logged at most once
    /// per interval).
    pub fn admit(&mut self, now: Instant) -> Result<(), String> {
        if self.bucket.take(now) {
            return Ok(());
        }
        self.refused += 1;
        let refusal = format!(
            "too many marks: at most {} per second across all clients; try again",
            self.per_second
        );
        if let Some(unlogged) = self.log.event(now) {
            tracing::warn!("{}", with_unlogged(format_args!("MARK refused ({refusal})"), unlogged));
        }
        Err(refusal)
    }

    /// Marks refused so far.
    pub fn refused(&self) -> u64 {
        self.refused
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn marks_beyond_the_rate_are_refused_and_counted() {
        let start = Instant::now();
        let mut rate = MarkRate::new(5);
        // 40 marks in one second: the burst of 10, then 5 more as the second passes.
        let admitted = (0..40)
            .filter(|i| rate.admit(start + Duration::from_millis(25 * i)).is_ok())
            .count();
        assert!((14..=15).contains(&admitted), "{admitted}");
        assert_eq!(rate.refused(), 40 - admitted as u64);
        let refusal = rate.admit(start + Duration::from_millis(980)).unwrap_err();
        assert_eq!(
            refusal,
            "too many marks: at most 5 per second across all clients; try again"
        );
    }
}
