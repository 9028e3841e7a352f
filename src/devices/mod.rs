//! The device tasks: one per serial device, each the only owner of its port.
//!
//! Every task is [`supervisor::supervise`] over the device's opener and its [`supervisor::DeviceSession`]: the
//! supervisor opens the port, keeps the shared part of the [`status::DeviceStatus`] current and on any loss reopens
//! with [`backoff::Backoff`]; the session runs the device's handshake or set-up (a sans-IO state machine of its
//! driver crate), feeds every chunk it reads into the device's sans-IO codec, and stamps what comes out with the
//! daemon clock as [`crate::measurement::Measurement`]s for the fusion task. Each read goes to the
//! fusion task as one [`DeviceBatch`]: the chunk (when recording) with the measurements decoded from it.

pub mod backoff;
pub mod gps;
pub mod gyro;
pub mod port;
pub mod robot;
pub mod serial_port;
pub mod status;
pub mod supervisor;

pub use crate::device_kind::DeviceKind;

use crate::clock::Clock;
use crate::measurement::{Measurement, Seconds};
use crate::recorder::RecordedChunk;
use status::DeviceStatus;
use std::sync::Arc;
use tokio::sync::{mpsc, watch, Notify};
use tokio_util::sync::CancellationToken;

/// What every device task is handed by the daemon. Each task's own settings come as its own config struct
/// (`devices::robot::RobotConfig`, ...), which the daemon's config file embeds as a section.
pub struct DeviceContext {
    pub clock: Clock,
    /// To the fusion task. Bounded: a task waits rather than drops when fusion is momentarily behind.
    pub measurements: mpsc::Sender<DeviceBatch>,
    /// Every change, counters and rates included (several per second while the device streams).
    pub status: watch::Sender<DeviceStatus>,
    /// Woken when the device's [`status::DeviceState`] changes, and only then: the fusion task, which puts every
    /// device's state into the pose, waits on it instead of on every counter update. Shared by all device tasks.
    pub state_changed: Arc<Notify>,
    /// `locd run --record`: every chunk read goes to the fusion task with its measurements, for the recorder.
    pub record: bool,
    /// Cancelled at shutdown: the task finishes its device's goodbye (the robot: stop and CLOSE) and returns.
    pub cancel: CancellationToken,
}

/// What one read from a device produced. One message on the one channel to the fusion task, which hands `chunk` to
/// the recorder just before handling `measurements`: a recording therefore holds the chunks in the very order the
/// estimator saw their measurements, and replaying it through the same decoders reproduces the daemon's poses.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceBatch {
    /// The bytes read, when recording.
    pub chunk: Option<RecordedChunk>,
    pub measurements: Vec<Measurement>,
}

/// The fusion task has gone (shutdown).
#[derive(Debug)]
pub struct FusionGone;

impl DeviceContext {
    /// Updates the status with `update` and, if that changed the device's state, wakes [`Self::state_changed`].
    pub fn update_state(&self, update: impl FnOnce(&mut DeviceStatus)) {
        let mut changed = false;
        self.status.send_modify(|s| {
            let before = s.state;
            update(s);
            changed = s.state != before;
        });
        if changed {
            self.state_changed.notify_one();
        }
    }

    /// Sends what the read of `bytes` at `t` produced. Nothing is sent for a read without measurements unless
    /// recording (the recording must hold every byte, handshakes included).
    pub async fn deliver(
        &self,
        device: DeviceKind,
        t: Seconds,
        bytes: &[u8],
        measurements: Vec<Measurement>,
    ) -> Result<(), FusionGone> {
        if measurements.is_empty() && (!self.record || bytes.is_empty()) {
            return Ok(());
        }
        let chunk = self.record.then(|| RecordedChunk {
            device,
            t,
            bytes: bytes.to_vec(),
        });
        self.measurements
            .send(DeviceBatch { chunk, measurements })
            .await
            .map_err(|_| FusionGone)
    }
}

impl DeviceContext {
    /// Marks in the recording (when recording) that this device's task starts a new session at `t` with fresh
    /// decoders, as the supervisor does at each (re)connection of a device whose decoders start afresh (the gyro and
    /// the GPS): an empty chunk, on which `locd replay` starts that device's decoders afresh too, so a run with
    /// reconnects replays exactly.
    pub async fn start_session(&self, device: DeviceKind, t: Seconds) -> Result<(), FusionGone> {
        if !self.record {
            return Ok(());
        }
        let chunk = RecordedChunk {
            device,
            t,
            bytes: Vec::new(),
        };
        self.measurements
            .send(DeviceBatch {
                chunk: Some(chunk),
                measurements: Vec::new(),
            })
            .await
            .map_err(|_| FusionGone)
    }
}

/// Test plumbing: splits the batches a device task sends into its measurements and its recorded chunks.
#[cfg(test)]
pub(crate) fn split_batches(
    mut batches: mpsc::Receiver<DeviceBatch>,
) -> (mpsc::Receiver<Measurement>, mpsc::UnboundedReceiver<RecordedChunk>) {
    let (mtx, mrx) = mpsc::channel(1024);
    let (ctx, crx) = mpsc::unbounded_channel();
    tokio::spawn(async move {
        while let Some(batch) = batches.recv().await {
            if let Some(chunk) = batch.chunk {
                let _ = ctx.send(chunk);
            }
            for m in batch.measurements {
                if mtx.send(m).await.is_err() {
                    return;
                }
            }
        }
    });
    (mrx, crx)
}

#[cfg(test)]
mod tests {
    use super::*;
    use status::DeviceState;
    use std::time::Duration;

    fn context() -> (
        DeviceContext,
        mpsc::Receiver<DeviceBatch>,
        watch::Receiver<DeviceStatus>,
    ) {
        let (measurements, batches) = mpsc::channel(4);
        let (status, status_rx) = watch::channel(DeviceStatus::new(DeviceKind::Gyro, "pipe"));
        let ctx = DeviceContext {
            clock: Clock::new(),
            measurements,
            status,
            state_changed: Default::default(),
            record: false,
            cancel: CancellationToken::new(),
        };
        (ctx, batches, status_rx)
    }

    /// Whether `notify` holds a wake-up (it is consumed).
    async fn woken(notify: &Notify) -> bool {
        tokio::time::timeout(Duration::from_millis(20), notify.notified())
            .await
            .is_ok()
    }

    #[tokio::test]
    async fn only_a_change_of_state_wakes_the_state_follower() {
        let (ctx, _batches, mut status) = context();
        status.borrow_and_update();
        ctx.update_state(|s| s.state = DeviceState::Connecting);
        assert!(woken(&ctx.state_changed).await, "absent -> connecting");
        ctx.update_state(|s| {
            s.state = DeviceState::Connecting;
            s.message = Some("still connecting".into());
        });
        assert!(!woken(&ctx.state_changed).await, "the same state again");
        // Counters go to the status watch alone.
        ctx.status.send_modify(|s| s.frames += 1);
        assert!(!woken(&ctx.state_changed).await, "a counter");
        assert!(status.has_changed().unwrap());
        ctx.update_state(|s| s.state = DeviceState::Connected);
        assert!(woken(&ctx.state_changed).await, "connecting -> connected");
        assert_eq!(status.borrow_and_update().state, DeviceState::Connected);
    }
}
