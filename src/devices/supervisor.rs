//! The one loop every device task runs: open the port through an injectable opener, run a session on it, and on
//! its loss publish why and reopen with [`Backoff`], until shutdown.
//!
//! A device supplies only its opener and its [`DeviceSession`]. The supervisor owns the status fields every device
//! shares (state, message, reconnects, the frame rate and the counters' totals across sessions) and, for devices
//! whose decoders start afresh with each session, the recording's session-start marker that replay follows.

use crate::device_kind::DeviceKind;
use crate::devices::backoff::Backoff;
use crate::devices::status::{DeviceState, DeviceStatus};
use crate::devices::{DeviceContext, FusionGone};
use crate::measurement::{Measurement, Seconds};
use std::collections::VecDeque;
use std::fmt::Display;
use std::future::Future;
use std::io;
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

/// Longest wait between looks for an absent device (other failures back off to the [`Backoff`] maximum). A look
/// costs one stat, so a replugged device is back within about a second however long it was away.
pub const MISSING_RETRY_MAX: Duration = Duration::from_secs(1);
/// A write that takes longer than this means the line is stuck (nobody reads the other end).
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);
/// Window over which the frame rate is measured, seconds.
const RATE_WINDOW: Seconds = 3.0;

/// How a session ended.
#[derive(Debug, PartialEq)]
pub enum SessionEnd<E> {
    /// Shutdown: the daemon cancelled the task, or the fusion task is gone.
    Shutdown,
    /// The device was lost (or never came up), for this reason; the supervisor reconnects.
    Lost(E),
}

impl<E> SessionEnd<E> {
    /// The same end with the loss's reason in a wider error type.
    pub fn widen<F: From<E>>(self) -> SessionEnd<F> {
        match self {
            SessionEnd::Shutdown => SessionEnd::Shutdown,
            SessionEnd::Lost(e) => SessionEnd::Lost(e.into()),
        }
    }
}

impl<E> From<FusionGone> for SessionEnd<E> {
    fn from(_: FusionGone) -> Self {
        SessionEnd::Shutdown
    }
}

/// What can go wrong with the line itself, on any device.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("the port closed (0-byte read)")]
    Closed,
    #[error("reading: {0}")]
    Read(io::Error),
    #[error("writing: {0}")]
    Write(io::Error),
    #[error("write timed out (nobody reads the line?)")]
    WriteTimedOut,
    /// No valid frame for this many seconds.
    #[error("no frame for {0} s")]
    Silent(f64),
    /// Not one byte since the port was opened, for this many seconds.
    #[error("no data yet (not a byte in {0} s)")]
    NoData(f64),
}

/// One device's side of a connection: everything from an open port to its loss or shutdown.
pub trait DeviceSession<S> {
    /// Why a session was lost, for the log and the status message.
    type Lost: Display;
    const KIND: DeviceKind;
    /// Each session starts the device's decoders afresh. The recording then marks each session's start so that
    /// replay starts its decoders afresh too, and the status totals add each session's counts to the earlier ones.
    const FRESH_DECODERS: bool;

    /// Runs one session over `port` until the device is lost or the daemon shuts down.
    fn run_session(&mut self, port: S, link: &mut Link<'_>) -> impl Future<Output = SessionEnd<Self::Lost>>;
}

/// A device's counters as its decoders count them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub frames: u64,
    pub rejects: u64,
    pub lost: u64,
}

/// Frame rate over the last few seconds.
#[derive(Debug, Default)]
struct RateMeter {
    times: VecDeque<Seconds>,
}

impl RateMeter {
    fn add(&mut self, t: Seconds) {
        self.times.push_back(t);
        while self.times.front().is_some_and(|f| t - f > RATE_WINDOW) {
            self.times.pop_front();
        }
    }

    fn hz(&self) -> f64 {
        match (self.times.front(), self.times.back()) {
            (Some(a), Some(b)) if b > a => (self.times.len() - 1) as f64 / (b - a),
            _ => 0.0,
        }
    }
}

/// What a session is handed: the daemon's context, and the status bookkeeping that outlives a session.
pub struct Link<'a> {
    pub ctx: &'a DeviceContext,
    kind: DeviceKind,
    /// The totals of the sessions before this one (zero for a device whose decoders count since start).
    base: Counts,
    rate: RateMeter,
    last_frame: Option<Seconds>,
    ever_connected: bool,
    connected: bool,
}

impl<'a> Link<'a> {
    /// The link of a session on a port just opened: the device is connecting.
    fn new(ctx: &'a DeviceContext, kind: DeviceKind, fresh_decoders: bool, ever_connected: bool) -> Self {
        ctx.update_state(|s| {
            s.state = DeviceState::Connecting;
            s.message = None;
        });
        let base = if fresh_decoders {
            let s = ctx.status.borrow();
            Counts {
                frames: s.frames,
                rejects: s.rejects,
                lost: s.lost,
            }
        } else {
            Counts::default()
        };
        Link {
            ctx,
            kind,
            base,
            rate: RateMeter::default(),
            last_frame: None,
            ever_connected,
            connected: false,
        }
    }

    /// The link of a first session run on its own, for tests of one session.
    #[cfg(test)]
    pub(crate) fn first(ctx: &'a DeviceContext, kind: DeviceKind) -> Self {
        Link::new(ctx, kind, true, false)
    }

    /// The daemon time now.
    pub fn now(&self) -> Seconds {
        self.ctx.clock.now()
    }

    /// The session is up and delivering: state connected, the message cleared (then `update` adds the device's own
    /// fields, identity or a message of its own), and a reconnect counted if an earlier session was up.
    pub fn connected(&mut self, update: impl FnOnce(&mut DeviceStatus)) {
        let reconnect = self.ever_connected;
        self.ever_connected = true;
        self.connected = true;
        self.ctx.update_state(|s| {
            s.state = DeviceState::Connected;
            s.message = None;
            if reconnect {
                s.reconnects += 1;
            }
            update(s);
        });
    }

    /// This session has been up.
    pub fn is_connected(&self) -> bool {
        self.connected
    }

    /// A frame (or sample) at `t`, for the rate and the last frame's time.
    pub fn frame_at(&mut self, t: Seconds) {
        self.rate.add(t);
        self.last_frame = Some(t);
    }

    /// Publishes the session's counts (totals since start in the status), the rate and the last frame's time;
    /// `update` adds the device's own fields. Always notifies the status watch.
    pub fn publish(&self, counts: Counts, update: impl FnOnce(&mut DeviceStatus)) {
        let rate = self.rate.hz();
        self.ctx.status.send_modify(|s| {
            s.frames = self.base.frames + counts.frames;
            s.rejects = self.base.rejects + counts.rejects;
            s.lost = self.base.lost + counts.lost;
            s.rate_hz = rate;
            if self.last_frame.is_some() {
                s.last_frame = self.last_frame;
            }
            update(s);
        });
    }

    /// Sends what the read of `bytes` at `t` produced to the fusion task (see [`DeviceContext::deliver`]).
    pub async fn deliver(&self, t: Seconds, bytes: &[u8], measurements: Vec<Measurement>) -> Result<(), FusionGone> {
        self.ctx.deliver(self.kind, t, bytes, measurements).await
    }

    /// Reads into `buf` until the daemon time `until` (forever when `None`): `Ok(Some(n))` for `n` bytes,
    /// `Ok(None)` when `until` came first.
    pub async fn read<R: AsyncRead + Unpin>(
        &self,
        io: &mut R,
        buf: &mut [u8],
        until: Option<Seconds>,
    ) -> Result<Option<usize>, SessionEnd<LinkError>> {
        let deadline = until.map(|t| self.ctx.clock.instant(t));
        let wake = async {
            match deadline {
                Some(d) => tokio::time::sleep_until(d).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            biased;
            _ = self.ctx.cancel.cancelled() => Err(SessionEnd::Shutdown),
            r = io.read(buf) => match r {
                Ok(0) => Err(SessionEnd::Lost(LinkError::Closed)),
                Ok(n) => Ok(Some(n)),
                Err(e) => Err(SessionEnd::Lost(LinkError::Read(e))),
            },
            _ = wake => Ok(None),
        }
    }
}

/// Writes all of `bytes`, giving up when the line is stuck.
pub async fn write<W: AsyncWrite + Unpin>(io: &mut W, bytes: &[u8]) -> Result<(), LinkError> {
    match tokio::time::timeout(WRITE_TIMEOUT, io.write_all(bytes)).await {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err(LinkError::Write(e)),
        Err(_) => Err(LinkError::WriteTimedOut),
    }
}

/// Runs `device` until `ctx.cancel` fires: opens its port with `open` (an `io::ErrorKind::NotFound` error means
/// the device is absent), runs a session, and on loss reopens with backoff. `problems` are the device config's:
/// with any, the task does not start and says why in the status.
pub async fn supervise<S, D, O, F>(ctx: &DeviceContext, problems: Option<String>, mut open: O, device: &mut D)
where
    D: DeviceSession<S>,
    O: FnMut() -> F,
    F: Future<Output = io::Result<S>>,
{
    let kind = D::KIND;
    if let Some(problems) = problems {
        tracing::error!(device = %kind, "{problems}; not starting");
        ctx.update_state(|s| {
            s.state = DeviceState::Disabled;
            s.message = Some(problems);
        });
        return;
    }
    let mut backoff = Backoff::default();
    let mut ever_connected = false;
    while !ctx.cancel.is_cancelled() {
        let mut missing = false;
        // Why the device is down, and its state unless an earlier session was up (then it is lost).
        let (message, never_up) = match open().await {
            Ok(port) => {
                tracing::debug!(device = %kind, "port open");
                let mut link = Link::new(ctx, kind, D::FRESH_DECODERS, ever_connected);
                let end = if D::FRESH_DECODERS && ctx.start_session(kind, ctx.clock.now()).await.is_err() {
                    SessionEnd::Shutdown
                } else {
                    device.run_session(port, &mut link).await
                };
                ever_connected = link.ever_connected;
                if link.connected {
                    backoff.reset();
                }
                let SessionEnd::Lost(reason) = end else {
                    return;
                };
                if ever_connected {
                    tracing::warn!(device = %kind, "lost: {reason}; reconnecting");
                } else {
                    tracing::warn!(device = %kind, "not up yet: {reason}; trying again");
                }
                // A device that never came up was not lost: it is still being connected to.
                (reason.to_string(), DeviceState::Connecting)
            }
            Err(e) => {
                missing = e.kind() == io::ErrorKind::NotFound;
                if missing {
                    tracing::debug!(device = %kind, "port absent: {e}");
                } else {
                    tracing::warn!(device = %kind, "port: {e}");
                }
                (e.to_string(), DeviceState::Absent)
            }
        };
        ctx.update_state(|s| {
            s.state = if ever_connected { DeviceState::Lost } else { never_up };
            s.message = Some(message);
            s.rate_hz = 0.0;
        });
        let mut delay = backoff.next_delay();
        if missing {
            delay = delay.min(MISSING_RETRY_MAX);
        }
        tokio::select! {
            _ = ctx.cancel.cancelled() => return,
            _ = tokio::time::sleep(delay) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rate_is_frames_per_second_over_the_window() {
        let mut r = RateMeter::default();
        assert_eq!(r.hz(), 0.0);
        r.add(0.0);
        assert_eq!(r.hz(), 0.0);
        for i in 1..=100 {
            r.add(f64::from(i) * 0.1);
        }
        assert!((r.hz() - 10.0).abs() < 1e-9, "{}", r.hz());
        // Only the last 3 s count: 2 Hz after the 10 Hz burst.
        for i in 1..=10 {
            r.add(10.0 + f64::from(i) * 0.5);
        }
        assert!((r.hz() - 2.0).abs() < 1e-9, "{}", r.hz());
    }
}
