//! When the publisher wakes and what it publishes then: the pose topics every `rate_hz` period and the diagnostics
//! every `diagnostics_rate_hz` period, on one timer. Both start at the same instant, so at the default rates (10 Hz
//! and 1 Hz) every diagnostics tick is also a pose tick and the publisher wakes ten times a second, not eleven; a
//! wake-up costs more than the messages it sends (docs/fleet.md, "What it costs"). Pure: the caller passes the time.
//!
//! A tick that was missed (the thread did not run for longer than a period) is skipped, never made up for: the
//! next deadline is the first one of the original schedule after now.

use std::time::{Duration, Instant};

/// Two deadlines this close are one wake-up (tokio's timer has a resolution of one millisecond, so the later one
/// would fire in the same turn of the timer anyway).
const SAME_WAKE: Duration = Duration::from_millis(1);

/// What is due at a wake-up.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Due {
    pub pose: bool,
    pub diagnostics: bool,
}

/// One periodic deadline.
#[derive(Clone, Copy, Debug)]
struct Periodic {
    next: Instant,
    period: Duration,
}

impl Periodic {
    /// Whether the deadline has come at `now` (within [`SAME_WAKE`]); if so, moves it past `now`.
    fn take(&mut self, now: Instant) -> bool {
        if self.next > now + SAME_WAKE {
            return false;
        }
        let late = now.saturating_duration_since(self.next).as_nanos();
        let period = self.period.as_nanos().max(1);
        let ticks = late / period + 1;
        let ahead = Duration::from_nanos(u64::try_from(ticks * period).unwrap_or(u64::MAX));
        self.next += ahead;
        true
    }
}

/// The publisher's two periodic deadlines.
#[derive(Clone, Debug)]
pub struct Schedule {
    pose: Periodic,
    diagnostics: Periodic,
}

impl Schedule {
    /// Both first due at `start`.
    pub fn new(start: Instant, pose_period: Duration, diagnostics_period: Duration) -> Self {
        Schedule {
            pose: Periodic {
                next: start,
                period: pose_period,
            },
            diagnostics: Periodic {
                next: start,
                period: diagnostics_period,
            },
        }
    }

    /// When to wake next.
    pub fn next_wake(&self) -> Instant {
        self.pose.next.min(self.diagnostics.next)
    }

    /// What is due at `now`, moving each due deadline on.
    pub fn due(&mut self, now: Instant) -> Due {
        Due {
            pose: self.pose.take(now),
            diagnostics: self.diagnostics.take(now),
        }
    }
}

/// The period of a rate in Hz (the config keeps rates within 0.01 to 200 Hz).
pub fn period(rate_hz: f64) -> Duration {
    Duration::from_secs_f64(1.0 / rate_hz)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Wakes at each `next_wake` (plus `lag`) until `seconds` have passed: (wake-ups, pose ticks, diagnostics ticks,
    /// diagnostics ticks that were not also pose ticks).
    fn run(pose_hz: f64, diagnostics_hz: f64, seconds: f64, lag: Duration) -> (u32, u32, u32, u32) {
        let start = Instant::now();
        let end = start + Duration::from_secs_f64(seconds);
        let mut schedule = Schedule::new(start, period(pose_hz), period(diagnostics_hz));
        let (mut wakes, mut poses, mut diagnostics, mut alone) = (0, 0, 0, 0);
        loop {
            let now = schedule.next_wake() + lag;
            if now >= end {
                return (wakes, poses, diagnostics, alone);
            }
            let due = schedule.due(now);
            assert!(due.pose || due.diagnostics, "woke for nothing at {:?}", now - start);
            wakes += 1;
            poses += u32::from(due.pose);
            diagnostics += u32::from(due.diagnostics);
            alone += u32::from(due.diagnostics && !due.pose);
        }
    }

    #[test]
    fn at_the_default_rates_diagnostics_ride_on_pose_ticks() {
        for lag in [Duration::ZERO, Duration::from_micros(300), Duration::from_micros(900)] {
            assert_eq!(run(10.0, 1.0, 10.0, lag), (100, 100, 10, 0), "lag {lag:?}");
        }
        // Periods that are not whole nanoseconds drift apart by nanoseconds, still within one wake-up.
        assert_eq!(run(30.0, 1.0, 10.5, Duration::ZERO), (316, 316, 11, 0));
        assert_eq!(run(7.0, 0.5, 20.5, Duration::from_micros(200)), (144, 144, 11, 0));
    }

    #[test]
    fn rates_that_do_not_line_up_each_keep_their_own() {
        // 4 Hz and 0.3 Hz over 9 s: 36 pose ticks, diagnostics at 0, 3.33 and 6.67 s.
        let (wakes, poses, diagnostics, alone) = run(4.0, 0.3, 9.0, Duration::ZERO);
        assert_eq!((poses, diagnostics), (36, 3));
        assert_eq!(wakes, poses + alone);
        assert_eq!(alone, 2, "3.33 s and 6.67 s fall between pose ticks");
        // Diagnostics faster than poses.
        assert_eq!(run(0.5, 2.0, 10.0, Duration::ZERO), (20, 5, 20, 15));
    }

    #[test]
    fn a_stall_skips_the_missed_ticks_instead_of_bunching_them() {
        let start = Instant::now();
        let mut schedule = Schedule::new(start, period(10.0), period(1.0));
        assert_eq!(
            schedule.due(start),
            Due {
                pose: true,
                diagnostics: true
            }
        );
        // Nothing ran for 2.45 s: one tick of each now, then the schedule's own next instants.
        let late = start + Duration::from_millis(2450);
        assert_eq!(
            schedule.due(late),
            Due {
                pose: true,
                diagnostics: true
            }
        );
        assert_eq!(
            schedule.due(late),
            Due {
                pose: false,
                diagnostics: false
            }
        );
        assert_eq!(schedule.next_wake(), start + Duration::from_millis(2500));
        let next = schedule.next_wake();
        assert_eq!(
            schedule.due(next),
            Due {
                pose: true,
                diagnostics: false
            }
        );
        assert_eq!(schedule.next_wake(), start + Duration::from_millis(2600));
        // Before its deadline (beyond the one-wake margin) nothing is due.
        assert_eq!(
            schedule.due(start + Duration::from_millis(2590)),
            Due {
                pose: false,
                diagnostics: false
            }
        );
    }
}
