//! sd_notify: READY, STATUS, STOPPING, and a watchdog that only pings while the fusion loop is alive.
//! Every call is a no-op outside systemd (no NOTIFY_SOCKET).

use super::fusion_task::Heartbeat;
use crate::clock::Clock;
use sd_notify::NotifyState;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

pub fn ready(status: &str) {
    let _ = sd_notify::notify(&[NotifyState::Ready, NotifyState::Status(status)]);
}

pub fn status(status: &str) {
    let _ = sd_notify::notify(&[NotifyState::Status(status)]);
}

pub fn stopping() {
    let _ = sd_notify::notify(&[NotifyState::Stopping, NotifyState::Status("stopping")]);
}

/// If systemd set WatchdogSec, pings at half the interval, but only while the fusion loop's heartbeat is fresher than
/// the interval: a stuck estimator stops the pings and systemd restarts the service.
pub fn spawn_watchdog(heartbeat: Heartbeat, clock: Clock, cancel: CancellationToken, tracker: &TaskTracker) {
    let Some(interval) = sd_notify::watchdog_enabled() else {
        return;
    };
    tracing::debug!("systemd watchdog every {interval:?}");
    tracker.spawn(async move {
        let mut tick = tokio::time::interval(interval / 2);
        let mut warned = false;
        loop {
            tokio::select! {
                _ = cancel.cancelled() => break,
                _ = tick.tick() => {}
            }
            let age = heartbeat.age(&clock);
            if age < interval {
                let _ = sd_notify::notify(&[NotifyState::Watchdog]);
                warned = false;
            } else if !warned {
                tracing::error!("fusion loop silent for {age:?}: withholding the watchdog ping");
                warned = true;
            }
        }
    });
}
