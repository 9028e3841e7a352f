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
pub mod status;
pub mod supervisor;

pub use crate::device_kind::DeviceKind;

use crate::clock::Clock;
use crate::measurement::{Measurement, Seconds};
use crate::recorder::RecordedChunk;
use status::DeviceStatus;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

/// What every device task is handed by the daemon. Each task's own settings come as its own config struct
/// (`devices::robot::RobotConfig`, ...), which the daemon's config file embeds as a section.
pub struct DeviceContext {
    pub clock: Clock,
    /// To the fusion task. Bounded: a task waits rather than drops when fusion is momentarily behind.
    pub measurements: mpsc::Sender<DeviceBatch>,
    pub status: watch::Sender<DeviceStatus>,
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
