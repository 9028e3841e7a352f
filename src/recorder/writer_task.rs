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
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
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

impl RecorderError {
    /// What went wrong, for an operator: the OS's words for an I/O error ("No space left on device").
    pub fn reason(&self) -> String {
        match self {
            RecorderError::Io(e) | RecorderError::Mcap(McapError::Io(e)) => e.to_string(),
            other => other.to_string(),
        }
    }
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
    pub rx: mpsc::Receiver<Entry>,
    /// Messages the queue refused since the last look (the [`super::Recorder`] counts them).
    pub overflow: Arc<AtomicU64>,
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
        rx: mpsc::Receiver<Entry>,
        overflow: Arc<AtomicU64>,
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
            overflow,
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
                _ = flush.tick() => {
                    self.count_overflow();
                    if self.file.is_none() {
                        continue;
                    }
                    // Rotating only when there is something for the next file leaves no empty file at the end.
                    if !batch.is_empty() {
                        self.rotate_if_due().await;
                    }
                    batch = self.write(batch).await;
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
        self.count_overflow();
        if let Some(file) = self.file.take() {
            let path = file.path.clone();
            if let Err(e) = finish(file).await {
                tracing::error!("recording {}: finishing the file failed: {e}", path.display());
            }
        }
    }

    /// Adds the messages the full queue refused to the status's `dropped`, with one log line per flush interval.
    fn count_overflow(&self) {
        let lost = self.overflow.swap(0, Ordering::Relaxed);
        if lost > 0 {
            tracing::warn!(
                "recording: the queue to the file was full (the disk is slower than the data): {lost} message(s) lost"
            );
            self.status.send_modify(|s| s.dropped += lost);
        }
    }

    /// Writes `batch` to the open file; on an error the file is given up and the state is `failed`.
    async fn write(&mut self, batch: Vec<Entry>) -> Vec<Entry> {
        let Some(file) = self.file.take() else {
            return batch;
        };
        let path = file.path.clone();
        let pending = batch.len() as u64;
        let counter = file.writer.byte_counter();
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
                let reason = e.reason();
                tracing::error!(
                    "recording {} failed: {reason}; {pending} message(s) lost, trying a new file every {:?}",
                    path.display(),
                    RETRY_INTERVAL
                );
                // What reached the file before the error, the start of the cut record included.
                let bytes = counter.load(std::sync::atomic::Ordering::Relaxed);
                self.done_bytes += bytes;
                let total = self.done_bytes;
                self.status.send_modify(|s| {
                    s.bytes = bytes;
                    s.total_bytes = total;
                    s.state = RecordingState::Failed;
                    s.dropped += pending;
                    s.reason = Some(reason);
                });
            }
        }
        batch
    }

    /// Finishes the current file and starts the next if it is as big or as old as [`Rotation`] allows.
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
                let reason = e.reason();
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device_kind::DeviceKind;
    use crate::recorder::mcap_file::read_mcap;
    use crate::recorder::{spawn_recorder_with, RecordingError};
    use std::io::{Cursor, Seek, SeekFrom, Write};
    use std::sync::atomic::{AtomicI64, Ordering};
    use std::sync::{Arc, Mutex};
    use tokio_util::task::TaskTracker;

    /// One in-memory file's bytes.
    type Contents = Arc<Mutex<Cursor<Vec<u8>>>>;

    /// A disk of `space` bytes shared by every file: a write beyond it takes what fits, then fails with ENOSPC.
    #[derive(Clone, Default)]
    struct Disk {
        space: Arc<AtomicI64>,
        files: Arc<Mutex<Vec<(PathBuf, Contents)>>>,
        made: Arc<AtomicI64>,
    }

    struct MemFile {
        data: Contents,
        space: Arc<AtomicI64>,
    }

    impl Write for MemFile {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            let space = self.space.load(Ordering::SeqCst);
            if space <= 0 {
                return Err(io::Error::from_raw_os_error(28));
            }
            let n = buf.len().min(space as usize);
            self.space.fetch_sub(n as i64, Ordering::SeqCst);
            self.data.lock().unwrap().write(&buf[..n])
        }

        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl Seek for MemFile {
        fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
            self.data.lock().unwrap().seek(pos)
        }
    }

    impl RecordingSink for MemFile {
        fn sync(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl RecordingFiles for Disk {
        type Sink = MemFile;

        fn create(&mut self) -> io::Result<(PathBuf, MemFile)> {
            let n = self.made.fetch_add(1, Ordering::SeqCst);
            let path = PathBuf::from(format!("file-{n}.mcap"));
            let data = Arc::new(Mutex::new(Cursor::new(Vec::new())));
            self.files.lock().unwrap().push((path.clone(), data.clone()));
            Ok((
                path,
                MemFile {
                    data,
                    space: self.space.clone(),
                },
            ))
        }

        fn discard(&mut self, path: &Path) {
            self.files.lock().unwrap().retain(|(p, _)| p != path);
        }
    }

    impl Disk {
        fn contents(&self) -> Vec<(PathBuf, Vec<u8>)> {
            let files = self.files.lock().unwrap();
            files
                .iter()
                .map(|(p, d)| (p.clone(), d.lock().unwrap().get_ref().clone()))
                .collect()
        }
    }

    fn chunk(t: f64) -> RecordedChunk {
        RecordedChunk {
            device: DeviceKind::Gyro,
            t,
            bytes: vec![0xA5; 40],
        }
    }

    async fn wait_for(
        status: &mut watch::Receiver<RecordingStatus>,
        what: &str,
        cond: impl Fn(&RecordingStatus) -> bool,
    ) {
        let waited = tokio::time::timeout(Duration::from_secs(5), status.wait_for(|s| cond(s)))
            .await
            .is_ok();
        assert!(waited, "{what}: {:?}", *status.borrow());
    }

    #[tokio::test]
    async fn a_full_queue_drops_the_newest_messages_counts_them_and_keeps_the_rest() {
        let disk = Disk::default();
        disk.space.store(1 << 20, Ordering::SeqCst);
        let (cancel, tracker) = (CancellationToken::new(), TaskTracker::new());
        let recorder = super::super::spawn_with_queue(disk.clone(), Rotation::default(), 4, cancel.clone(), &tracker)
            .await
            .unwrap();
        let mut status = recorder.status();
        // The test's runtime has one thread: the recorder task cannot take anything until this loop yields.
        for i in 0..7 {
            recorder.record(chunk(f64::from(i)));
        }
        wait_for(&mut status, "overflow counted", |s| s.dropped == 3).await;
        drop(recorder);
        tracker.close();
        tokio::time::timeout(Duration::from_secs(5), tracker.wait())
            .await
            .unwrap();
        let (path, bytes) = disk.contents().remove(0);
        let kept: Vec<f64> = read_mcap(&bytes, &path).into_iter().map(|c| c.unwrap().t).collect();
        assert_eq!(kept, [0.0, 1.0, 2.0, 3.0], "the first four, in order");
    }

    #[tokio::test]
    async fn a_full_disk_fails_the_file_and_the_recording_resumes_in_a_new_one_when_space_returns() {
        let disk = Disk::default();
        disk.space.store(1 << 20, Ordering::SeqCst);
        let (cancel, tracker) = (CancellationToken::new(), TaskTracker::new());
        let recorder = spawn_recorder_with(disk.clone(), Rotation::default(), cancel.clone(), &tracker)
            .await
            .unwrap();
        let mut status = recorder.status();
        let header = status.borrow().bytes;
        assert_eq!(status.borrow().state, RecordingState::Recording);
        recorder.record(chunk(1.0));
        wait_for(&mut status, "first chunk written", |s| s.bytes > header).await;
        let whole = status.borrow().bytes;

        // Ten bytes left: the next record is cut inside.
        disk.space.store(10, Ordering::SeqCst);
        recorder.record(chunk(2.0));
        wait_for(&mut status, "failed", |s| s.state == RecordingState::Failed).await;
        let failed = status.borrow().clone();
        assert!(
            failed.reason.as_deref().unwrap().contains("No space left on device"),
            "{failed:?}"
        );
        assert_eq!(failed.file, Some(PathBuf::from("file-0.mcap")));
        assert_eq!(failed.dropped, 1);
        assert_eq!(
            failed.bytes,
            whole + 10,
            "the cut record's first bytes reached the file"
        );
        // Written while failed: dropped, counted.
        recorder.record(chunk(3.0));
        wait_for(&mut status, "dropped while failed", |s| s.dropped == 2).await;
        // Retries while the disk is still full leave no file behind.
        tokio::time::sleep(RETRY_INTERVAL * 2).await;
        assert_eq!(status.borrow().state, RecordingState::Failed);
        assert_eq!(disk.contents().len(), 1);

        disk.space.store(1 << 20, Ordering::SeqCst);
        wait_for(&mut status, "resumed", |s| s.state == RecordingState::Recording).await;
        let resumed = status.borrow().clone();
        assert_eq!(resumed.files, 2, "{resumed:?}");
        assert_ne!(resumed.file, failed.file);
        recorder.record(chunk(4.0));
        drop(recorder);
        tracker.close();
        tokio::time::timeout(Duration::from_secs(5), tracker.wait())
            .await
            .unwrap();

        let files = disk.contents();
        assert_eq!(files.len(), 2, "{:?}", files.iter().map(|f| &f.0).collect::<Vec<_>>());
        // The failed file: the first chunk, then the cut record, reported where it starts.
        let first = read_mcap(&files[0].1, &files[0].0);
        assert_eq!(first.len(), 2, "{first:?}");
        assert_eq!(first[0].as_ref().unwrap(), &chunk(1.0));
        match &first[1] {
            Err(e @ RecordingError::Truncated { offset, .. }) => {
                assert_eq!(*offset, whole, "{e}");
                assert_eq!(files[0].1.len() as u64, whole + 10);
                assert!(
                    e.to_string().contains(&format!("truncated record at byte {whole}")),
                    "{e}"
                );
            }
            other => panic!("{other:?}"),
        }
        // The new file: what came after the resume, finished with its footer.
        assert!(mcap::read::footer(&files[1].1).is_ok());
        let second: Vec<_> = read_mcap(&files[1].1, &files[1].0)
            .into_iter()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(second, vec![chunk(4.0)]);
    }

    /// Records `bursts` bursts of `per_burst` chunks `gap` apart under `rotation`; returns the chunks sent and
    /// every file on the disk.
    async fn record_rotating(
        rotation: Rotation,
        bursts: usize,
        per_burst: usize,
        gap: Duration,
    ) -> (Vec<RecordedChunk>, Vec<(PathBuf, Vec<u8>)>) {
        let disk = Disk::default();
        disk.space.store(1 << 30, Ordering::SeqCst);
        let (cancel, tracker) = (CancellationToken::new(), TaskTracker::new());
        let recorder = spawn_recorder_with(disk.clone(), rotation, cancel, &tracker)
            .await
            .unwrap();
        let mut sent = Vec::new();
        for burst in 0..bursts {
            for i in 0..per_burst {
                let c = chunk(burst as f64 + i as f64 / 1000.0);
                recorder.record(c.clone());
                sent.push(c);
            }
            tokio::time::sleep(gap).await;
        }
        drop(recorder);
        tracker.close();
        tokio::time::timeout(Duration::from_secs(5), tracker.wait())
            .await
            .unwrap();
        (sent, disk.contents())
    }

    /// Every file is finished and reads alone; one after the other they hold every chunk, in order.
    fn assert_whole_sequence(sent: &[RecordedChunk], files: &[(PathBuf, Vec<u8>)]) {
        let mut all = Vec::new();
        for (path, bytes) in files {
            assert!(mcap::read::footer(bytes).is_ok(), "{} is finished", path.display());
            let chunks: Vec<_> = read_mcap(bytes, path).into_iter().collect::<Result<_, _>>().unwrap();
            assert!(!chunks.is_empty(), "{}", path.display());
            all.extend(chunks);
        }
        assert_eq!(all, sent);
    }

    #[tokio::test]
    async fn a_file_that_reaches_its_size_is_finished_and_the_next_one_takes_over_without_a_gap() {
        let rotation = Rotation {
            max_bytes: Some(2000),
            max_age: None,
        };
        let (sent, files) = record_rotating(rotation, 4, 40, FLUSH_INTERVAL + Duration::from_millis(150)).await;
        assert_eq!(files.len(), 4, "one file per burst of 40 x 74 bytes");
        for (path, bytes) in &files {
            // A file grows by one flush past the limit at most.
            assert!(
                bytes.len() < 2000 + 40 * 80 + 1000,
                "{}: {} bytes",
                path.display(),
                bytes.len()
            );
        }
        assert_whole_sequence(&sent, &files);
    }

    #[tokio::test]
    async fn a_file_that_reaches_its_age_is_finished_and_the_next_one_takes_over_without_a_gap() {
        let rotation = Rotation {
            max_bytes: None,
            max_age: Some(Duration::from_secs(1)),
        };
        let (sent, files) = record_rotating(rotation, 12, 2, Duration::from_millis(200)).await;
        // 2.4 s of recording: rotated at the first flush past 1 s and 2 s.
        assert!((2..=3).contains(&files.len()), "{} files", files.len());
        assert_whole_sequence(&sent, &files);
    }
}
