//! The recorder task: collects what the daemon queues, writes it every [`FLUSH_INTERVAL`] on the blocking pool,
//! publishes the recording's state for `?STATUS;`, and survives a failing disk.
//!
//! A write error (a full filesystem, typically) ends the file where it is: the task reports `failed` with the
//! reason, drops what arrives while it cannot write (counted), and every [`RETRY_INTERVAL`] tries a new file; the
//! first that takes its header resumes the recording. A new file is also started when the current one reaches the
//! configured size or age ([`Rotation`]); the old one is finished (summary, footer, fsync) first.

use super::json_channel::JsonMessage;
use super::mcap_file::{McapRecordingWriter, RecordingSink};
use super::RecordedChunk;
use mcap::McapError;
use serde::Serialize;
use std::io;
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

/// The longest the recorder keeps data in memory before handing it to the OS.
pub const FLUSH_INTERVAL: Duration = Duration::from_millis(500);
/// How often a failed recording tries a new file.
pub const RETRY_INTERVAL: Duration = Duration::from_secs(1);
/// After shutdown starts, the fusion task gets this long to hand over its last data before the file is closed.
const SHUTDOWN_GRACE: Duration = Duration::from_millis(800);

/// One item for the file.
pub enum Entry {
    Chunk(RecordedChunk),
    Json(Box<dyn JsonMessage>),
}

/// The recording's state, as `?STATUS;` reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RecordingState {
    /// No `--record`.
    #[default]
    Off,
    Recording,
    /// The last write failed; a new file is tried every second.
    Failed,
}

/// What `?STATUS;` says about the recording.
#[derive(Clone, Debug, PartialEq, Serialize, Default)]
pub struct RecordingStatus {
    pub state: RecordingState,
    /// The file being written, or the last one while failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// Bytes of that file handed to the kernel.
    pub bytes: u64,
    /// Bytes written to every file of this run.
    pub total_bytes: u64,
    /// Files started in this run.
    pub files: u64,
    /// Messages lost because they could not be written.
    pub dropped: u64,
    /// Why the recording failed (while failed), or why it last failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// When to start a new file; `None` fields never rotate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Rotation {
    pub max_bytes: Option<u64>,
    pub max_age: Option<Duration>,
}

/// Where the recorder's files come from: new files in a directory for the daemon, failing writers in tests.
pub trait RecordingFiles: Send + 'static {
    type Sink: RecordingSink;
    /// A new, empty file (blocking; called on the blocking pool).
    fn create(&mut self) -> io::Result<(PathBuf, Self::Sink)>;
    /// Removes a file that never got its header written.
    fn discard(&mut self, path: &Path);
}

/// Why the recorder gave up on a file.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error(transparent)]
    Mcap(#[from] McapError),
    #[error(transparent)]
    Io(#[from] io::Error),
    #[error("the blocking write task failed: {0}")]
    Join(#[from] tokio::task::JoinError),
}

/// The file being written.
pub(super) struct OpenFile<S: RecordingSink> {
    path: PathBuf,
    writer: McapRecordingWriter<S>,
    opened: Instant,
}

/// Creates a file and writes its header, on the blocking pool; a file that fails its header is removed.
pub(super) async fn open_file<F: RecordingFiles>(mut files: F) -> (F, Result<OpenFile<F::Sink>, RecorderError>) {
    let result = tokio::task::spawn_blocking(move || {
        let opened = files.create().map_err(RecorderError::from).and_then(|(path, sink)| {
            McapRecordingWriter::create(sink)
                .map(|writer| (path.clone(), writer))
                .map_err(|e| {
                    files.discard(&path);
                    RecorderError::from(e)
                })
        });
        (files, opened)
    })
    .await;
    match result {
        Ok((files, opened)) => (
            files,
            opened.map(|(path, writer)| OpenFile {
                path,
                writer,
                opened: Instant::now(),
            }),
        ),
        // The closure does not panic; if the pool is gone the runtime is shutting down.
        Err(e) => panic!("the recorder's blocking task failed: {e}"),
    }
}

/// Writes `batch` and hands it to the kernel, on the blocking pool; on an error the file is dropped there too.
async fn write_batch<S: RecordingSink>(
    mut file: OpenFile<S>,
    mut batch: Vec<Entry>,
) -> (Result<OpenFile<S>, RecorderError>, Vec<Entry>) {
    let joined = tokio::task::spawn_blocking(move || {
        let written = (|| {
            for entry in &batch {
                match entry {
                    Entry::Chunk(chunk) => file.writer.write(chunk)?,
                    Entry::Json(message) => file.writer.write_json(message.as_ref())?,
                }
            }
            file.writer.flush()
        })();
        batch.clear();
        (written.map(|()| file).map_err(RecorderError::from), batch)
    })
    .await;
    match joined {
        Ok(done) => done,
        Err(e) => (Err(e.into()), Vec::new()),
    }
}

/// Finishes `file` (summary, footer, fsync) on the blocking pool.
async fn finish<S: RecordingSink>(file: OpenFile<S>) -> Result<(), RecorderError> {
    tokio::task::spawn_blocking(move || file.writer.finish()).await??;
    Ok(())
}

/// The recorder task's state between turns.
pub(super) struct WriterTask<F: RecordingFiles> {
    /// Out only while a file is being opened on the blocking pool.
    pub files: Option<F>,
    pub file: Option<OpenFile<F::Sink>>,
    pub rx: mpsc::UnboundedReceiver<Entry>,
    pub status: watch::Sender<RecordingStatus>,
    pub rotation: Rotation,
    /// Bytes of the files finished or failed in this run.
    pub done_bytes: u64,
}

impl<F: RecordingFiles> WriterTask<F> {
    /// Starts the status of a recording that has just opened `file`.
    pub fn new(
        files: F,
        file: OpenFile<F::Sink>,
        rx: mpsc::UnboundedReceiver<Entry>,
        rotation: Rotation,
    ) -> (Self, watch::Receiver<RecordingStatus>) {
        let (status, status_rx) = watch::channel(RecordingStatus {
            state: RecordingState::Recording,
            file: Some(file.path.clone()),
            bytes: file.writer.bytes_written(),
            total_bytes: file.writer.bytes_written(),
            files: 1,
            ..RecordingStatus::default()
        });
        let task = WriterTask {
            files: Some(files),
            file: Some(file),
            rx,
            status,
            rotation,
            done_bytes: 0,
        };
        (task, status_rx)
    }

    pub async fn run(mut self, cancel: CancellationToken) {
        let mut batch = Vec::with_capacity(1024);
        let mut flush = tokio::time::interval(FLUSH_INTERVAL);
        flush.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut retry_at: Option<Instant> = None;
        let mut grace: Option<Instant> = None;
        loop {
            tokio::select! {
                entry = self.rx.recv() => match entry {
                    Some(e) if self.file.is_some() => batch.push(e),
                    Some(_) => self.status.send_modify(|s| s.dropped += 1),
                    None => break,
                },
                _ = flush.tick(), if self.file.is_some() => {
                    batch = self.write(batch).await;
                    self.rotate_if_due().await;
                    if self.file.is_none() {
                        retry_at = Some(Instant::now() + RETRY_INTERVAL);
                    }
                }
                _ = sleep_until(retry_at), if retry_at.is_some() => {
                    retry_at = (!self.reopen().await).then(|| Instant::now() + RETRY_INTERVAL);
                }
                _ = cancel.cancelled(), if grace.is_none() => grace = Some(Instant::now() + SHUTDOWN_GRACE),
                _ = sleep_until(grace), if grace.is_some() => break,
            }
        }
        // Whatever is still queued goes in too.
        while let Ok(entry) = self.rx.try_recv() {
            batch.push(entry);
        }
        if self.file.is_some() {
            self.write(batch).await;
        }
        if let Some(file) = self.file.take() {
            let path = file.path.clone();
            if let Err(e) = finish(file).await {
                tracing::error!("recording {}: finishing the file failed: {e}", path.display());
            }
        }
    }

    /// Writes `batch` to the open file; on an error the file is given up and the state is `failed`.
    async fn write(&mut self, batch: Vec<Entry>) -> Vec<Entry> {
        let Some(file) = self.file.take() else {
            return batch;
        };
        let path = file.path.clone();
        let pending = batch.len() as u64;
        let (written, batch) = write_batch(file, batch).await;
        match written {
            Ok(file) => {
                let bytes = file.writer.bytes_written();
                let total = self.done_bytes + bytes;
                self.status.send_if_modified(|s| {
                    let changed = s.bytes != bytes;
                    s.bytes = bytes;
                    s.total_bytes = total;
                    changed
                });
                self.file = Some(file);
            }
            Err(e) => {
                let reason = e.to_string();
                tracing::error!(
                    "recording {} failed: {reason}; {pending} message(s) lost, trying a new file every {:?}",
                    path.display(),
                    RETRY_INTERVAL
                );
                self.status.send_modify(|s| {
                    self.done_bytes = s.total_bytes;
                    s.state = RecordingState::Failed;
                    s.dropped += pending;
                    s.reason = Some(reason);
                });
            }
        }
        batch
    }

    /// Finishes the current file and starts the next once it is as big or as old as [`Rotation`] allows.
    async fn rotate_if_due(&mut self) {
        let Some(file) = &self.file else { return };
        let too_big = self
            .rotation
            .max_bytes
            .is_some_and(|max| file.writer.bytes_written() >= max);
        let too_old = self.rotation.max_age.is_some_and(|max| file.opened.elapsed() >= max);
        if !(too_big || too_old) {
            return;
        }
        let file = self.file.take().expect("checked above");
        let (path, bytes) = (file.path.clone(), file.writer.bytes_written());
        if let Err(e) = finish(file).await {
            tracing::error!("recording {}: finishing the file failed: {e}", path.display());
        }
        self.done_bytes += bytes;
        tracing::info!("recording {}: finished at {bytes} bytes", path.display());
        if !self.reopen().await {
            // The retry timer takes over.
            self.status.send_modify(|s| s.state = RecordingState::Failed);
        }
    }

    /// Tries a new file; returns whether the recording runs again.
    async fn reopen(&mut self) -> bool {
        let files = self.files.take().expect("every open hands the files back");
        let (files, opened) = open_file(files).await;
        self.files = Some(files);
        match opened {
            Ok(file) => {
                tracing::info!("recording into {}", file.path.display());
                let (path, bytes) = (file.path.clone(), file.writer.bytes_written());
                let total = self.done_bytes + bytes;
                self.status.send_modify(|s| {
                    s.state = RecordingState::Recording;
                    s.file = Some(path);
                    s.bytes = bytes;
                    s.total_bytes = total;
                    s.files += 1;
                });
                self.file = Some(file);
                true
            }
            Err(e) => {
                let reason = e.to_string();
                self.status.send_if_modified(|s| {
                    let changed = s.reason.as_deref() != Some(reason.as_str());
                    s.reason = Some(reason);
                    changed
                });
                false
            }
        }
    }
}

async fn sleep_until(at: Option<Instant>) {
    match at {
        Some(at) => tokio::time::sleep_until(at).await,
        None => std::future::pending().await,
    }
}
