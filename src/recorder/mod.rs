//! Raw-byte recording of every device (`locd run --record DIR`), and reading recordings back (`locd replay`).
//!
//! Device tasks send each chunk they read to the fusion task together with the measurements decoded from it
//! ([`crate::devices::DeviceBatch`]); the fusion task hands the chunk to the [`Recorder`] just before handling those
//! measurements, so the file holds the chunks in the order the estimator saw them. The recorder task
//! ([`spawn_recorder`]) batches them and, every [`FLUSH_INTERVAL`], writes the batch to an MCAP file
//! ([`mcap_file`]) on the blocking pool and hands it to the kernel, so a crash loses at most that much.
//! [`open_recording`] reads a file of either format (MCAP, or the older [`locdrec1`]) back as [`RecordedChunk`]s.

pub mod locdrec1;
pub mod mcap_file;
mod mcap_framing;

use crate::device_kind::DeviceKind;
use crate::measurement::Seconds;
use mcap_file::McapRecordingWriter;
use std::io;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;

/// One chunk of bytes as read from a device.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedChunk {
    pub device: DeviceKind,
    pub t: Seconds,
    pub bytes: Vec<u8>,
}

/// The longest the recorder keeps bytes in memory before handing them to the OS.
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(500);

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("{path}: not a locd recording (neither MCAP nor LOCDREC1)")]
    NotARecording { path: PathBuf },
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
    /// The file ends inside a record: the daemon was killed mid-write. Everything before it was read.
    #[error("{path}: recording ends inside a record{} (the daemon stopped mid-write)",
        offset.map(|o| format!(" at byte {o}")).unwrap_or_default())]
    Truncated { path: PathBuf, offset: Option<u64> },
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

/// A running recorder, held by the fusion task. The recorder task ends once it is dropped (or shortly after
/// shutdown), having written the file's summary, flushed and synced it.
pub struct Recorder {
    tx: mpsc::UnboundedSender<RecordedChunk>,
    /// The recording being written.
    pub path: PathBuf,
}

impl Recorder {
    /// Queues `chunk` for the file.
    pub fn record(&self, chunk: RecordedChunk) {
        // The writer only goes away at shutdown or after a write error (logged); nothing to do then.
        let _ = self.tx.send(chunk);
    }
}

/// Why the recorder task stopped writing.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error(transparent)]
    Mcap(#[from] mcap::McapError),
    #[error(transparent)]
    Io(#[from] io::Error),
    #[error("the blocking write task failed: {0}")]
    Join(#[from] tokio::task::JoinError),
}

/// Creates `dir` if needed and a new recording in it named after the wall-clock start (`locd-<UTC>.mcap`), and
/// spawns the writer task on `tracker`.
pub async fn spawn_recorder(
    dir: &Path,
    cancel: CancellationToken,
    tracker: &TaskTracker,
) -> Result<Recorder, RecorderError> {
    tokio::fs::create_dir_all(dir).await?;
    let stamp = crate::wall_time::iso8601_utc(std::time::SystemTime::now())
        .unwrap_or_else(|| "unknown".into())
        .replace([':', '-'], "");
    let mut path = dir.join(format!("locd-{stamp}.mcap"));
    let mut n = 1;
    while path.exists() {
        n += 1;
        path = dir.join(format!("locd-{stamp}-{n}.mcap"));
    }
    let file = tokio::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&path)
        .await?
        .into_std()
        .await;
    let writer = tokio::task::spawn_blocking(move || McapRecordingWriter::create(file)).await??;
    let (tx, rx) = mpsc::unbounded_channel();
    let shown = path.clone();
    tracker.spawn(async move {
        if let Err(e) = write_recording(writer, rx, cancel).await {
            tracing::error!("recording {} failed: {e}", shown.display());
        }
    });
    Ok(Recorder { tx, path })
}

/// Writes `batch` and hands it to the kernel, on the blocking pool.
async fn write_batch(
    mut writer: McapRecordingWriter,
    batch: Vec<RecordedChunk>,
) -> Result<(McapRecordingWriter, Vec<RecordedChunk>), RecorderError> {
    tokio::task::spawn_blocking(move || {
        let mut batch = batch;
        for chunk in &batch {
            writer.write(chunk)?;
        }
        writer.flush()?;
        batch.clear();
        Ok((writer, batch))
    })
    .await?
}

async fn write_recording(
    writer: McapRecordingWriter,
    mut rx: mpsc::UnboundedReceiver<RecordedChunk>,
    cancel: CancellationToken,
) -> Result<(), RecorderError> {
    let mut writer = writer;
    let mut batch = Vec::with_capacity(1024);
    let mut flush = tokio::time::interval(FLUSH_INTERVAL);
    // After shutdown starts, the fusion task gets this long to hand over its last chunks before the file is closed.
    let mut grace: Option<tokio::time::Instant> = None;
    loop {
        tokio::select! {
            chunk = rx.recv() => match chunk {
                Some(c) => batch.push(c),
                None => break,
            },
            _ = flush.tick() => {
                (writer, batch) = write_batch(writer, batch).await?;
            }
            _ = cancel.cancelled(), if grace.is_none() => {
                grace = Some(tokio::time::Instant::now() + Duration::from_millis(800));
            }
            _ = sleep_until(grace), if grace.is_some() => break,
        }
    }
    // Whatever is still queued goes in too.
    while let Ok(chunk) = rx.try_recv() {
        batch.push(chunk);
    }
    let (writer, _) = write_batch(writer, batch).await?;
    tokio::task::spawn_blocking(move || writer.finish()).await??;
    Ok(())
}

async fn sleep_until(at: Option<tokio::time::Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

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
        let recorder = spawn_recorder(&dir, cancel.clone(), &tracker).await.unwrap();
        let path = recorder.path.clone();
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
