//! Recordings as MCAP files (docs/recording.md): one raw channel per device, one message per read, and the JSON
//! channels of [`super::json_channel`].
//!
//! Each message's data is the read's daemon-clock time `t` as the exact little-endian f64 the device task used
//! (8 bytes), then the bytes exactly as read; a message with no bytes after `t` marks a new session of the device
//! task. The log and publish times are `t` in whole nanoseconds, for tools; replay uses the exact f64. Messages are
//! written unchunked, so a file the daemon never finished (no summary, no footer) reads back up to its last
//! complete record.

use super::json_channel::{JsonMessage, JSON_ENCODING, JSON_SCHEMA_ENCODING};
use super::mcap_framing::Framing;
use super::{RecordedChunk, RecordingError};
use crate::device_kind::DeviceKind;
use mcap::records::MessageHeader;
use mcap::{McapError, WriteOptions, Writer};
use std::collections::hash_map::Entry;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{self, BufWriter, Seek, Write};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// The message encoding of the raw device channels: `[f64 t, little-endian][bytes as read]`.
pub const RAW_ENCODING: &str = "locd.raw";
/// The MCAP profile of locd's recordings.
pub const PROFILE: &str = "locd";

/// The topic of a device's raw channel.
pub fn raw_topic(device: DeviceKind) -> &'static str {
    match device {
        DeviceKind::Robot => "/locd/raw/robot",
        DeviceKind::Gyro => "/locd/raw/gyro",
        DeviceKind::Gps => "/locd/raw/gps",
    }
}

const DEVICES: [DeviceKind; 3] = [DeviceKind::Robot, DeviceKind::Gyro, DeviceKind::Gps];

fn device_of_topic(topic: &str) -> Option<DeviceKind> {
    DEVICES.into_iter().find(|d| raw_topic(*d) == topic)
}

fn slot(device: DeviceKind) -> usize {
    match device {
        DeviceKind::Robot => 0,
        DeviceKind::Gyro => 1,
        DeviceKind::Gps => 2,
    }
}

/// Nanoseconds for MCAP's log time; negative or non-finite times become 0 (replay reads the exact `t` instead).
fn nanoseconds(t: f64) -> u64 {
    // `as` saturates: NaN and negatives give 0, huge values u64::MAX.
    (t * 1e9).round() as u64
}

/// Where a recording is written: a file, or in tests a writer that fails on demand.
pub trait RecordingSink: Write + Seek + Send + 'static {
    /// Makes everything written so far durable (`fsync`).
    fn sync(&mut self) -> io::Result<()>;
}

impl RecordingSink for File {
    fn sync(&mut self) -> io::Result<()> {
        self.sync_data()
    }
}

/// Counts the bytes handed to the sink (below the buffer: what reached the kernel).
struct Counted<S> {
    sink: S,
    written: Arc<AtomicU64>,
}

impl<S: Write> Write for Counted<S> {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.sink.write(buf)?;
        self.written.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.sink.flush()
    }
}

impl<S: Seek> Seek for Counted<S> {
    fn seek(&mut self, pos: io::SeekFrom) -> io::Result<u64> {
        self.sink.seek(pos)
    }
}

/// A JSON channel as registered in one file: its id and next sequence number.
struct OpenJsonChannel {
    id: u16,
    sequence: u32,
}

/// An MCAP recording being written. Blocking I/O: the recorder task drives it on the blocking pool.
pub struct McapRecordingWriter<S: RecordingSink = File> {
    writer: Writer<BufWriter<Counted<S>>>,
    channels: [u16; 3],
    sequence: [u32; 3],
    /// JSON channels by topic, each registered (schema and channel records) before its first message.
    json: HashMap<&'static str, OpenJsonChannel>,
    payload: Vec<u8>,
    written: Arc<AtomicU64>,
}

impl<S: RecordingSink> McapRecordingWriter<S> {
    /// Starts a recording in `sink` (header and channel records, handed to the kernel before this returns).
    pub fn create(sink: S) -> Result<Self, McapError> {
        let options = WriteOptions::new()
            .profile(PROFILE)
            .library(concat!("locd ", env!("CARGO_PKG_VERSION")))
            .use_chunks(false)
            .compression(None);
        let written = Arc::new(AtomicU64::new(0));
        let counted = Counted {
            sink,
            written: written.clone(),
        };
        let mut writer = options.create(BufWriter::with_capacity(256 * 1024, counted))?;
        let mut channels = [0u16; 3];
        for device in DEVICES {
            let metadata = BTreeMap::from([
                ("device".to_string(), device.to_string()),
                (
                    "payload".to_string(),
                    "f64 t (daemon clock, s, little-endian), then the bytes as read; none: new session".to_string(),
                ),
            ]);
            channels[slot(device)] = writer.add_channel(0, raw_topic(device), RAW_ENCODING, &metadata)?;
        }
        writer.flush()?;
        Ok(McapRecordingWriter {
            writer,
            channels,
            sequence: [0; 3],
            json: HashMap::new(),
            payload: Vec::with_capacity(4096),
            written,
        })
    }

    /// Appends one read (to the buffer; [`Self::flush`] hands it to the kernel).
    pub fn write(&mut self, chunk: &RecordedChunk) -> Result<(), McapError> {
        let i = slot(chunk.device);
        self.payload.clear();
        self.payload.extend_from_slice(&chunk.t.to_le_bytes());
        self.payload.extend_from_slice(&chunk.bytes);
        let time = nanoseconds(chunk.t);
        let header = MessageHeader {
            channel_id: self.channels[i],
            sequence: self.sequence[i],
            log_time: time,
            publish_time: time,
        };
        self.sequence[i] = self.sequence[i].wrapping_add(1);
        self.writer.write_to_known_channel(&header, &self.payload)
    }

    /// Appends one JSON message, registering its channel first if this file has not seen it yet.
    pub fn write_json(&mut self, message: &dyn JsonMessage) -> Result<(), McapError> {
        let channel = message.channel();
        self.payload.clear();
        message
            .write_json(&mut self.payload)
            .map_err(|e| McapError::Io(io::Error::new(io::ErrorKind::InvalidData, e)))?;
        let open = match self.json.entry(channel.topic) {
            Entry::Occupied(o) => o.into_mut(),
            Entry::Vacant(v) => {
                let schema =
                    self.writer
                        .add_schema(channel.schema_name, JSON_SCHEMA_ENCODING, channel.schema.as_bytes())?;
                let id = self
                    .writer
                    .add_channel(schema, channel.topic, JSON_ENCODING, &BTreeMap::new())?;
                v.insert(OpenJsonChannel { id, sequence: 0 })
            }
        };
        let time = nanoseconds(message.t());
        let header = MessageHeader {
            channel_id: open.id,
            sequence: open.sequence,
            log_time: time,
            publish_time: time,
        };
        open.sequence = open.sequence.wrapping_add(1);
        self.writer.write_to_known_channel(&header, &self.payload)
    }

    /// Hands everything written so far to the kernel.
    pub fn flush(&mut self) -> Result<(), McapError> {
        self.writer.flush()
    }

    /// Bytes handed to the kernel so far.
    pub fn bytes_written(&self) -> u64 {
        self.written.load(Ordering::Relaxed)
    }

    /// The count behind [`Self::bytes_written`], readable after the writer is gone.
    pub fn byte_counter(&self) -> Arc<AtomicU64> {
        self.written.clone()
    }

    /// Writes the summary and footer, flushes and syncs the file.
    pub fn finish(mut self) -> Result<(), McapError> {
        self.writer.finish()?;
        let mut counted = self
            .writer
            .into_inner()
            .into_inner()
            .map_err(|e| McapError::Io(e.into_error()))?;
        counted.sink.sync()?;
        Ok(())
    }
}

/// Whether `head` (a file's first bytes) is the MCAP magic.
pub fn is_mcap(head: &[u8]) -> bool {
    head.starts_with(mcap::MAGIC)
}

/// Every read in an MCAP recording, in file order; a file that ends inside a record (the daemon was killed
/// mid-write) yields every complete message, then [`RecordingError::Truncated`]. Channels other than the raw
/// device channels are skipped.
pub fn read_mcap(file: &[u8], path: &Path) -> Vec<Result<RecordedChunk, RecordingError>> {
    let framing = super::mcap_framing::check(file);
    let readable = match framing {
        Framing::Whole => file,
        Framing::Cut { at } | Framing::BadChunk { at } => &file[..at],
    };
    let mut out = read_whole_records(readable, path);
    if out.last().is_some_and(Result::is_err) {
        return out;
    }
    match framing {
        Framing::Whole => {}
        Framing::Cut { at } => out.push(Err(RecordingError::Truncated {
            path: path.to_path_buf(),
            offset: at as u64,
        })),
        Framing::BadChunk { .. } => out.push(Err(RecordingError::Mcap {
            path: path.to_path_buf(),
            source: McapError::UnexpectedEoc,
        })),
    }
    out
}

/// [`read_mcap`] of a file whose records all lie inside it.
fn read_whole_records(file: &[u8], path: &Path) -> Vec<Result<RecordedChunk, RecordingError>> {
    let stream = match mcap::MessageStream::new_with_options(file, mcap::read::Options::IgnoreEndMagic.into()) {
        Ok(s) => s,
        Err(source) => return vec![Err(mcap_error(file, path, source))],
    };
    let mut out = Vec::new();
    for message in stream {
        let message = match message {
            Ok(m) => m,
            Err(source) => {
                out.push(Err(mcap_error(file, path, source)));
                break;
            }
        };
        if message.channel.message_encoding != RAW_ENCODING {
            continue;
        }
        let Some(device) = device_of_topic(&message.channel.topic) else {
            continue;
        };
        let Some((t, bytes)) = message.data.split_first_chunk::<8>() else {
            out.push(Err(RecordingError::BadMessage {
                path: path.to_path_buf(),
                topic: message.channel.topic.clone(),
                sequence: message.sequence,
            }));
            break;
        };
        out.push(Ok(RecordedChunk {
            device,
            t: f64::from_le_bytes(*t),
            bytes: bytes.to_vec(),
        }));
    }
    out
}

fn mcap_error(file: &[u8], path: &Path, source: McapError) -> RecordingError {
    match source {
        // A cut record: its length runs past the end of the file, or the file ends inside its length.
        McapError::UnexpectedEof | McapError::RecordTooLarge { .. } => RecordingError::Truncated {
            path: path.to_path_buf(),
            offset: super::mcap_framing::first_cut_record(file),
        },
        source => RecordingError::Mcap {
            path: path.to_path_buf(),
            source,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::recorder::tests::sample_chunks as chunks;

    fn written(dir: &Path, finish: bool) -> Vec<u8> {
        std::fs::create_dir_all(dir).unwrap();
        let path = dir.join(format!("{finish}.mcap"));
        let mut w = McapRecordingWriter::create(File::create(&path).unwrap()).unwrap();
        for c in chunks() {
            w.write(&c).unwrap();
        }
        if finish {
            w.finish().unwrap();
        } else {
            w.flush().unwrap();
            // A killed daemon: no summary, no footer.
            std::mem::forget(w);
        }
        std::fs::read(&path).unwrap()
    }

    #[test]
    fn finished_and_unfinished_files_read_back_bit_exact() {
        let dir = std::env::temp_dir().join(format!("locd-mcap-{}", std::process::id()));
        for finish in [true, false] {
            let file = written(&dir, finish);
            let back: Vec<_> = read_mcap(&file, Path::new("mem"))
                .into_iter()
                .collect::<Result<_, _>>()
                .unwrap();
            assert_eq!(back, chunks(), "finished: {finish}");
            assert_eq!(back[0].t.to_bits(), (0.1f64 + 0.2).to_bits());
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Found by the `recording` fuzz target: a record length near `u64::MAX` made the mcap crate overflow.
    #[test]
    fn a_record_length_past_the_end_is_a_truncation_and_a_chunk_overrun_an_error_never_a_panic() {
        let dir = std::env::temp_dir().join(format!("locd-mcap-overflow-{}", std::process::id()));
        let mut file = written(&dir, false);
        let end = file.len();
        let mut huge = vec![0x05];
        huge.extend_from_slice(&(u64::MAX - 3).to_le_bytes());
        file.extend_from_slice(&huge);
        let items = read_mcap(&file, Path::new("mem"));
        let good: Vec<_> = items.iter().filter_map(|i| i.as_ref().ok()).cloned().collect();
        assert_eq!(good, chunks());
        assert!(
            matches!(items.last(), Some(Err(RecordingError::Truncated { offset, .. })) if *offset == end as u64),
            "{:?}",
            items.last()
        );

        // The same record inside an uncompressed chunk: the chunk is refused, what came before it is read.
        let mut body = vec![0u8; 28];
        body.extend_from_slice(&0u32.to_le_bytes());
        body.extend_from_slice(&(huge.len() as u64).to_le_bytes());
        body.extend_from_slice(&huge);
        file.truncate(end);
        file.push(0x06);
        file.extend_from_slice(&(body.len() as u64).to_le_bytes());
        file.extend_from_slice(&body);
        let items = read_mcap(&file, Path::new("mem"));
        assert_eq!(items.len(), chunks().len() + 1);
        assert!(
            matches!(
                items.last(),
                Some(Err(RecordingError::Mcap {
                    source: McapError::UnexpectedEoc,
                    ..
                }))
            ),
            "{:?}",
            items.last()
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_cut_file_yields_the_complete_messages_then_truncated() {
        let dir = std::env::temp_dir().join(format!("locd-mcap-cut-{}", std::process::id()));
        let file = written(&dir, false);
        let whole = read_mcap(&file, Path::new("mem")).len();
        assert_eq!(whole, 3);
        let mut seen_truncated = 0;
        for cut in mcap::MAGIC.len()..file.len() {
            let items = read_mcap(&file[..cut], Path::new("mem"));
            let good: Vec<_> = items.iter().filter_map(|i| i.as_ref().ok()).cloned().collect();
            assert_eq!(good[..], chunks()[..good.len()], "cut at {cut}");
            match items.last() {
                Some(Err(RecordingError::Truncated { offset, .. })) => {
                    // The cut record starts at or before the cut, after every record read whole.
                    assert!(*offset <= cut as u64, "cut at {cut}: record at {offset}");
                    let whole = read_mcap(&file[..*offset as usize], Path::new("mem"));
                    assert!(
                        whole.iter().all(|i| i.is_ok()) && whole.len() == good.len(),
                        "cut at {cut}: the file up to byte {offset} reads whole"
                    );
                    seen_truncated += 1
                }
                Some(Err(e)) => panic!("cut at {cut}: {e}"),
                _ => {}
            }
        }
        assert!(
            seen_truncated > file.len() / 2,
            "{seen_truncated} of {} cuts",
            file.len()
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn log_times_are_nanoseconds_and_never_wrap() {
        assert_eq!(nanoseconds(1.5), 1_500_000_000);
        assert_eq!(nanoseconds(-1.0), 0);
        assert_eq!(nanoseconds(f64::NAN), 0);
    }
}
