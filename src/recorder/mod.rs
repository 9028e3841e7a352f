//! Recording (`locd run --record DIR`): every device's raw bytes and the daemon's state, and reading recordings
//! back (`locd replay`).
//!
//! Device tasks send each chunk they read to the fusion task together with the measurements decoded from it
//! ([`crate::devices::DeviceBatch`]); the fusion task hands the chunk to the [`Recorder`] just before handling those
//! measurements, so the file holds the chunks in the order the estimator saw them. The daemon's state (poses,
//! device status, navigation, marks) goes to [`json_channel`]s through the same queue. The recorder task
//! ([`writer_task`]) batches them and, every [`FLUSH_INTERVAL`], writes the batch to an MCAP file ([`mcap_file`]) on
//! the blocking pool and hands it to the kernel, so a crash loses at most that much.
//! [`open_recording`] reads a file of either format (MCAP, or the older [`locdrec1`]) back as [`RecordedChunk`]s.

pub mod config;
pub mod json_channel;
pub mod locdrec1;
pub mod mcap_file;
mod mcap_framing;
pub mod sequence;
pub mod writer_task;

use crate::device_kind::DeviceKind;
use crate::measurement::Seconds;
use json_channel::JsonMessage;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use tokio::sync::mpsc::error::TrySendError;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;
use writer_task::Entry;
pub use writer_task::{
    RecorderError, RecordingFiles, RecordingState, RecordingStatus, Rotation, FLUSH_INTERVAL, RETRY_INTERVAL,
};

/// One chunk of bytes as read from a device.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedChunk {
    pub device: DeviceKind,
    pub t: Seconds,
    pub bytes: Vec<u8>,
}

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("{path}: not a locd recording (neither MCAP nor LOCDREC1)")]
    NotARecording { path: PathBuf },
    #[error("{path}: a directory without recordings")]
    NoRecordings { path: PathBuf },
    #[error("{path}: byte {offset}: unknown device code {code}")]
    BadDevice { path: PathBuf, offset: u64, code: u8 },
    #[error("{path}: byte {offset}: chunk of {len} bytes is implausibly long")]
    BadLength { path: PathBuf, offset: u64, len: u32 },
    #[error("{path}: {topic} message {sequence} is shorter than its 8-byte time")]
    BadMessage {
        path: PathBuf,
        topic: String,
        sequence: u32,
    },
    #[error("{path}: {source}")]
    Mcap { path: PathBuf, source: mcap::McapError },
    /// A length inside the MCAP record at byte `offset` runs past the record's end. Everything before it was read.
    #[error("{path}: malformed record at byte {offset}: a length inside it runs past its end")]
    BadRecord { path: PathBuf, offset: u64 },
    /// The file ends inside the record that starts at byte `offset` (a writer that was killed, or whose disk
    /// filled, mid-write). Everything before it was read.
    #[error("{path}: truncated record at byte {offset}: the file ends inside it")]
    Truncated { path: PathBuf, offset: u64 },
}

/// A recording's chunks, in the order the daemon received them; after the first error, nothing more.
pub type Chunks = Box<dyn Iterator<Item = Result<RecordedChunk, RecordingError>>>;

/// Opens a recording of either format, told by its first bytes.
pub fn open_recording(path: &Path) -> Result<Chunks, RecordingError> {
    let io = |source| RecordingError::Io {
        path: path.to_path_buf(),
        source,
    };
    let head = first_bytes(path).map_err(io)?;
    if mcap_file::is_mcap(&head) {
        let file = std::fs::read(path).map_err(io)?;
        Ok(Box::new(mcap_file::read_mcap(&file, path).into_iter()))
    } else {
        Ok(Box::new(locdrec1::RecordingReader::open(path)?))
    }
}

/// Whether `path` starts like a recording of either format.
pub fn is_recording(path: &Path) -> io::Result<bool> {
    let head = first_bytes(path)?;
    Ok(head == locdrec1::MAGIC || mcap_file::is_mcap(&head))
}

/// Up to the first 8 bytes of `path`.
fn first_bytes(path: &Path) -> io::Result<Vec<u8>> {
    let mut head = [0u8; 8];
    let got = locdrec1::read_full(&mut std::fs::File::open(path)?, &mut head)?;
    Ok(head[..got].to_vec())
}

/// The chunks up to a truncated tail, which ends them with a warning (a recording the daemon never finished);
/// other errors are passed on.
pub fn up_to_truncation(chunks: Chunks) -> impl Iterator<Item = Result<RecordedChunk, RecordingError>> {
    chunks.map_while(|c| match c {
        Err(e @ RecordingError::Truncated { .. }) => {
            tracing::warn!("{e}: replaying the complete records before it");
            None
        }
        other => Some(other),
    })
}

/// A running recorder, held by the fusion task (and the tasks that record the daemon's state). The recorder task
/// ends once every handle is dropped (or shortly after shutdown), having written the file's summary, flushed and
/// synced it.
#[derive(Clone)]
pub struct Recorder {
    tx: mpsc::Sender<Entry>,
    status: watch::Receiver<RecordingStatus>,
    /// Messages refused because the queue was full, not yet in the status (the recorder task adds them).
    overflow: Arc<AtomicU64>,
}

/// Messages the queue to the recorder task holds: about three minutes of a busy daemon's traffic (gyro at 100 Hz,
/// its poses, the robot and the GPS). A disk that stalls for longer costs the newest messages, counted in the
/// status's `dropped`, and never the daemon's memory or the fusion task's time.
pub const QUEUE_CAPACITY: usize = 65_536;

impl Recorder {
    /// Queues `chunk` for the file.
    pub fn record(&self, chunk: RecordedChunk) {
        self.queue(Entry::Chunk(chunk));
    }

    /// Queues a message for its JSON channel; it is serialized on the blocking pool.
    pub fn record_json(&self, message: impl JsonMessage) {
        self.queue(Entry::Json(Box::new(message)));
    }

    fn queue(&self, entry: Entry) {
        match self.tx.try_send(entry) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.overflow.fetch_add(1, Ordering::Relaxed);
            }
            // The writer only goes away at shutdown; nothing to do then.
            Err(TrySendError::Closed(_)) => {}
        }
    }

    /// The recording's state, kept current by the recorder task.
    pub fn status(&self) -> watch::Receiver<RecordingStatus> {
        self.status.clone()
    }
}

/// New files in a directory, named after the wall-clock time they start (`locd-<UTC>.mcap`).
pub struct RecordingDir {
    dir: PathBuf,
}

impl RecordingFiles for RecordingDir {
    type Sink = std::fs::File;

    fn create(&mut self) -> io::Result<(PathBuf, std::fs::File)> {
        std::fs::create_dir_all(&self.dir)?;
        let stamp = crate::wall_time::iso8601_utc(std::time::SystemTime::now())
            .unwrap_or_else(|| "unknown".into())
            .replace([':', '-'], "");
        let mut n = 1;
        loop {
            let name = match n {
                1 => format!("locd-{stamp}.mcap"),
                n => format!("locd-{stamp}-{n}.mcap"),
            };
            let path = self.dir.join(name);
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => return Ok((path, file)),
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => n += 1,
                Err(e) => return Err(e),
            }
        }
    }

    fn discard(&mut self, path: &Path) {
        let _ = std::fs::remove_file(path);
    }
}

/// Starts a recording in a new file in `dir` (created if needed) and spawns the recorder task on `tracker`. An
/// error here (the directory cannot be made, the first file not written) is the caller's; later ones are the
/// task's, reported in [`Recorder::status`].
pub async fn spawn_recorder(
    dir: &Path,
    rotation: Rotation,
    cancel: CancellationToken,
    tracker: &TaskTracker,
) -> Result<Recorder, RecorderError> {
    spawn_recorder_with(RecordingDir { dir: dir.to_path_buf() }, rotation, cancel, tracker).await
}

/// [`spawn_recorder`] with any source of files.
pub async fn spawn_recorder_with<F: RecordingFiles>(
    files: F,
    rotation: Rotation,
    cancel: CancellationToken,
    tracker: &TaskTracker,
) -> Result<Recorder, RecorderError> {
    spawn_with_queue(files, rotation, QUEUE_CAPACITY, cancel, tracker).await
}

/// [`spawn_recorder_with`] with a queue of `capacity` messages.
async fn spawn_with_queue<F: RecordingFiles>(
    files: F,
    rotation: Rotation,
    capacity: usize,
    cancel: CancellationToken,
    tracker: &TaskTracker,
) -> Result<Recorder, RecorderError> {
    let (files, first) = writer_task::open_file(files).await;
    let (tx, rx) = mpsc::channel(capacity);
    let overflow = Arc::new(AtomicU64::new(0));
    let (task, status) = writer_task::WriterTask::new(files, first?, rx, overflow.clone(), rotation);
    tracker.spawn(task.run(cancel));
    Ok(Recorder { tx, status, overflow })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::time::Duration;

    /// Three reads with awkward times (not exact in binary) and a session marker.
    pub(super) fn sample_chunks() -> Vec<RecordedChunk> {
        vec![
            RecordedChunk {
                device: DeviceKind::Robot,
                t: 0.1 + 0.2,
                bytes: vec![0xFA, 0xFB, 3, 0, 0, 0],
            },
            RecordedChunk {
                device: DeviceKind::Gps,
                t: 1.0 / 3.0,
                bytes: b"$GPGGA,...*00\r\n".to_vec(),
            },
            RecordedChunk {
                device: DeviceKind::Gyro,
                t: 12345.678901234,
                bytes: vec![],
            },
        ]
    }

    #[tokio::test]
    async fn recorder_task_writes_flushes_and_ends_with_its_handle() {
        let dir = std::env::temp_dir().join(format!("locd-recorder-{}", std::process::id()));
        let cancel = CancellationToken::new();
        let tracker = TaskTracker::new();
        let recorder = spawn_recorder(&dir, Rotation::default(), cancel.clone(), &tracker)
            .await
            .unwrap();
        let path = recorder.status().borrow().file.clone().unwrap();
        assert_eq!(path.extension().unwrap(), "mcap");
        let chunks = sample_chunks();
        for c in chunks.clone() {
            recorder.record(c);
        }
        // Flushed within the interval while still running (a crash now would lose nothing).
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        loop {
            let n = open_recording(&path).unwrap().filter(|c| c.is_ok()).count();
            if n == chunks.len() {
                break;
            }
            assert!(std::time::Instant::now() < deadline, "not flushed: {n} chunks on disk");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        drop(recorder);
        tracker.close();
        tokio::time::timeout(Duration::from_secs(5), tracker.wait())
            .await
            .unwrap();
        let file = std::fs::read(&path).unwrap();
        assert!(mcap::read::footer(&file).is_ok(), "a finished file has its footer");
        let back: Vec<_> = open_recording(&path).unwrap().collect::<Result<_, _>>().unwrap();
        assert_eq!(back, chunks);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
