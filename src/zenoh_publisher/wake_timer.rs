//! The publisher's timer: a Linux timerfd that the runtime's reactor watches, so that a deadline costs the thread
//! one wake-up.
//!
//! Tokio's own timer costs more at the publisher's periods. Its wheel files a deadline more than 64 ms ahead in a
//! coarser level, whose slot fires at its start and moves the entry to the finer level, so a 100 ms deadline wakes
//! the thread twice; and arming a deadline earlier than the runtime's next one writes the runtime's eventfd to
//! wake its own driver. At 10 Hz that doubled the publisher thread's wake-ups (docs/fleet.md, "What it costs").
//! Should the timerfd fail (it cannot be made, or an operation on it errs), the timer says so once in the log and
//! goes on with tokio's.

use rustix::time::{
    timerfd_create, timerfd_settime, Itimerspec, TimerfdClockId, TimerfdFlags, TimerfdTimerFlags, Timespec,
};
use std::os::fd::OwnedFd;
use std::time::{Duration, Instant};
use tokio::io::unix::AsyncFd;
use tokio::io::Interest;

/// A one-shot timer, armed anew by each [`WakeTimer::sleep_until`].
pub enum WakeTimer {
    Fd(AsyncFd<OwnedFd>),
    Tokio,
}

impl WakeTimer {
    /// A timerfd on the current runtime's reactor, or tokio's timer if that cannot be had. Within a runtime.
    pub fn on_current_runtime() -> WakeTimer {
        let made = timerfd_create(
            TimerfdClockId::Monotonic,
            TimerfdFlags::NONBLOCK | TimerfdFlags::CLOEXEC,
        )
        .map_err(std::io::Error::from)
        // SAFETY: an OwnedFd is one open descriptor until it is dropped, which only the AsyncFd does.
        .and_then(|fd| Ok(unsafe { AsyncFd::register_with_interest(fd, Interest::READABLE) }?));
        match made {
            Ok(fd) => WakeTimer::Fd(fd),
            Err(e) => {
                tracing::warn!("zenoh: no timerfd ({e}); the publisher wakes by tokio's timer");
                WakeTimer::Tokio
            }
        }
    }

    /// Returns at `deadline`, or at once if it has passed. Cancel-safe: a wait given up leaves nothing behind that
    /// the next one could take for its own expiry.
    pub async fn sleep_until(&mut self, deadline: Instant) {
        if let WakeTimer::Fd(fd) = self {
            match wait_fd(fd, deadline).await {
                Ok(()) => return,
                Err(e) => {
                    tracing::warn!("zenoh: the publisher's timerfd failed ({e}); it wakes by tokio's timer from now");
                    *self = WakeTimer::Tokio;
                }
            }
        }
        tokio::time::sleep_until(tokio::time::Instant::from_std(deadline)).await;
    }
}

async fn wait_fd(fd: &AsyncFd<OwnedFd>, deadline: Instant) -> std::io::Result<()> {
    // Arming resets the expiry count, so an expiry of a wait that was given up is not read as this one's. An
    // it_value of zero would disarm the timer: a deadline that has passed waits one nanosecond.
    let wait = deadline
        .saturating_duration_since(Instant::now())
        .max(Duration::from_nanos(1));
    let once = Itimerspec {
        it_interval: Timespec { tv_sec: 0, tv_nsec: 0 },
        it_value: Timespec {
            tv_sec: i64::try_from(wait.as_secs()).unwrap_or(i64::MAX),
            tv_nsec: i64::from(wait.subsec_nanos()),
        },
    };
    timerfd_settime(fd.get_ref(), TimerfdTimerFlags::empty(), &once)?;
    loop {
        let mut ready = fd.readable().await?;
        let mut expirations = [0u8; 8];
        match rustix::io::read(ready.get_inner(), &mut expirations) {
            // The read took the only expiry a one-shot timer has: its readiness is spent, and forgetting it now
            // spares the next wait a read that would only find nothing (EAGAIN) before waiting.
            Ok(_) => {
                ready.clear_ready();
                return Ok(());
            }
            // Readiness left from an expiry before the timer was armed again.
            Err(rustix::io::Errno::AGAIN) => ready.clear_ready(),
            Err(e) => return Err(e.into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn wakes_at_the_deadline_not_before_and_again_after_a_wait_given_up() {
        let mut timer = WakeTimer::on_current_runtime();
        assert!(matches!(timer, WakeTimer::Fd(_)), "Linux has timerfds");
        let start = Instant::now();
        timer.sleep_until(start + Duration::from_millis(30)).await;
        let took = start.elapsed();
        assert!(took >= Duration::from_millis(30), "{took:?}");
        // A deadline that has passed returns at once.
        let past = Instant::now();
        timer.sleep_until(start).await;
        assert!(past.elapsed() < Duration::from_millis(500), "{:?}", past.elapsed());
        // A wait given up (a select's other branch won) whose expiry then comes while nobody waits: the next wait is
        // for its own deadline, not satisfied by the old expiry.
        tokio::select! {
            biased;
            _ = tokio::time::sleep(Duration::from_millis(1)) => {}
            _ = timer.sleep_until(Instant::now() + Duration::from_millis(50)) => panic!("the 50 ms timer won"),
        }
        tokio::time::sleep(Duration::from_millis(60)).await;
        let again = Instant::now();
        timer.sleep_until(again + Duration::from_millis(25)).await;
        assert!(again.elapsed() >= Duration::from_millis(25), "{:?}", again.elapsed());
        assert!(matches!(timer, WakeTimer::Fd(_)));
    }
}
