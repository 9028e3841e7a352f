//! Log lines for events that can repeat without end (accept failing at the file-descriptor limit, clients refused
//! at the client limit): the first one is logged, the rest of each interval only counted, and the next line logged
//! says how many there were.

use std::time::Duration;
use tokio::time::Instant;

/// How often a repeating event is logged at most.
pub const LOG_INTERVAL: Duration = Duration::from_secs(10);

/// Counts one kind of event between the log lines about it.
#[derive(Debug, Default)]
pub struct LogRate {
    /// When the last line was logged.
    logged: Option<Instant>,
    /// Events since then that were not logged.
    unlogged: u64,
}

impl LogRate {
    /// One event at `now`: `Some(n)` when it is to be logged, `n` being the events since the last line that were
    /// not; `None` when it is only counted.
    pub fn event(&mut self, now: Instant) -> Option<u64> {
        match self.logged {
            Some(at) if now.saturating_duration_since(at) < LOG_INTERVAL => {
                self.unlogged += 1;
                None
            }
            _ => {
                self.logged = Some(now);
                Some(std::mem::take(&mut self.unlogged))
            }
        }
    }
}

/// `message`, with the count of the same events that were not logged since the last line.
pub fn with_unlogged(message: impl std::fmt::Display, unlogged: u64) -> String {
    if unlogged == 0 {
        message.to_string()
    } else {
        format!(
            "{message} (and {unlogged} more times in the last {} s, not logged)",
            LOG_INTERVAL.as_secs()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_line_per_interval_with_the_count_of_the_others() {
        let start = Instant::now();
        let mut rate = LogRate::default();
        let at = |ms: u64| start + Duration::from_millis(ms);
        assert_eq!(rate.event(at(0)), Some(0));
        // An event every 100 ms for 25 s: the first, then one line every 10 s.
        let logged: Vec<(u64, u64)> = (1..250)
            .filter_map(|i| rate.event(at(i * 100)).map(|n| (i * 100, n)))
            .collect();
        assert_eq!(logged, vec![(10_000, 99), (20_000, 99)]);
        assert_eq!(
            with_unlogged("accept failed", 99),
            "accept failed (and 99 more times in the last 10 s, not logged)"
        );
        assert_eq!(with_unlogged("accept failed", 0), "accept failed");
    }
}
