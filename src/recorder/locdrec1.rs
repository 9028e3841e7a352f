//! The first recording format, `LOCDREC1` (docs/recording.md): read back by `locd replay` and converted to MCAP.
//!
//! The 8 bytes `LOCDREC1`, then records back to back, each `[u8 device][f64 t][u32 len][len bytes]`, little-endian;
//! device 1 robot, 2 gyro, 3 gps; `t` in seconds on the daemon's monotonic clock, stored as the exact f64 the device
//! task used, so a replay sees bit-identical times.

use super::{RecordedChunk, RecordingError};
use crate::device_kind::DeviceKind;
use std::io::{self, Read};
use std::path::{Path, PathBuf};

/// The first bytes of every recording.
pub const MAGIC: &[u8; 8] = b"LOCDREC1";
/// Chunks longer than this are refused when reading (no device read returns anything near it).
pub const MAX_CHUNK: usize = 1 << 20;
fn device_code(d: DeviceKind) -> u8 {
    match d {
        DeviceKind::Robot => 1,
        DeviceKind::Gyro => 2,
        DeviceKind::Gps => 3,
    }
}

fn device_from_code(c: u8) -> Option<DeviceKind> {
    match c {
        1 => Some(DeviceKind::Robot),
        2 => Some(DeviceKind::Gyro),
        3 => Some(DeviceKind::Gps),
        _ => None,
    }
}

/// Appends the wire form of `chunk` to `out`.
pub fn encode_chunk(chunk: &RecordedChunk, out: &mut Vec<u8>) {
    out.push(device_code(chunk.device));
    out.extend_from_slice(&chunk.t.to_le_bytes());
    out.extend_from_slice(&(chunk.bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(&chunk.bytes);
}

/// Reads a recording back, chunk by chunk, in the order the daemon received them.
pub struct RecordingReader<R> {
    input: R,
    path: PathBuf,
    offset: u64,
    done: bool,
}

impl RecordingReader<io::BufReader<std::fs::File>> {
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let file = std::fs::File::open(path).map_err(|source| RecordingError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        RecordingReader::new(io::BufReader::new(file), path)
    }
}

impl<R: Read> RecordingReader<R> {
    /// Reads from any byte source; `path` is only used in error messages.
    pub fn new(mut input: R, path: &Path) -> Result<Self, RecordingError> {
        let mut magic = [0u8; 8];
        match read_full(&mut input, &mut magic) {
            Ok(8) if &magic == MAGIC => {}
            Ok(_) => {
                return Err(RecordingError::NotARecording {
                    path: path.to_path_buf(),
                })
            }
            Err(source) => {
                return Err(RecordingError::Io {
                    path: path.to_path_buf(),
                    source,
                })
            }
        }
        Ok(RecordingReader {
            input,
            path: path.to_path_buf(),
            offset: 8,
            done: false,
        })
    }

    fn next_chunk(&mut self) -> Result<Option<RecordedChunk>, RecordingError> {
        let start = self.offset;
        let mut head = [0u8; 13];
        let got = read_full(&mut self.input, &mut head).map_err(|e| self.io(e))?;
        if got == 0 {
            return Ok(None);
        }
        if got < head.len() {
            return Err(self.truncated(start));
        }
        let device = device_from_code(head[0]).ok_or(RecordingError::BadDevice {
            path: self.path.clone(),
            offset: start,
            code: head[0],
        })?;
        let t = f64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
        let len = u32::from_le_bytes(head[9..13].try_into().expect("4 bytes"));
        if len as usize > MAX_CHUNK {
            return Err(RecordingError::BadLength {
                path: self.path.clone(),
                offset: start,
                len,
            });
        }
        let mut bytes = vec![0u8; len as usize];
        if read_full(&mut self.input, &mut bytes).map_err(|e| self.io(e))? < bytes.len() {
            return Err(self.truncated(start));
        }
        self.offset = start + 13 + u64::from(len);
        Ok(Some(RecordedChunk { device, t, bytes }))
    }

    fn io(&self, source: io::Error) -> RecordingError {
        RecordingError::Io {
            path: self.path.clone(),
            source,
        }
    }

    fn truncated(&self, offset: u64) -> RecordingError {
        RecordingError::Truncated {
            path: self.path.clone(),
            offset,
        }
    }
}

impl<R: Read> Iterator for RecordingReader<R> {
    type Item = Result<RecordedChunk, RecordingError>;

    /// Chunks in order; after the first error (a truncated tail, typically), nothing more.
    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.next_chunk() {
            Ok(Some(chunk)) => Some(Ok(chunk)),
            Ok(None) => {
                self.done = true;
                None
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

/// Reads until `buf` is full or the input ends; returns how many bytes were read.
pub(super) fn read_full<R: Read>(input: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match input.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::recorder::tests::sample_chunks as chunks;

    fn encoded(chunks: &[RecordedChunk]) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        for c in chunks {
            encode_chunk(c, &mut out);
        }
        out
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let file = encoded(&chunks());
        let back: Vec<RecordedChunk> = RecordingReader::new(&file[..], Path::new("mem"))
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        assert_eq!(back, chunks());
        assert_eq!(back[0].t.to_bits(), (0.1f64 + 0.2).to_bits());
    }

    #[test]
    fn truncated_tail_yields_everything_before_it() {
        let file = encoded(&chunks());
        for cut in 9..file.len() {
            let items: Vec<_> = RecordingReader::new(&file[..cut], Path::new("mem")).unwrap().collect();
            let good = items.iter().filter(|i| i.is_ok()).count();
            assert!(good < 3);
            // A cut exactly at a record boundary is a clean end; anywhere else it is reported.
            let boundary = [8, 8 + 13 + 6, 8 + 13 + 6 + 13 + 15].contains(&cut);
            assert_eq!(items.last().is_some_and(|i| i.is_err()), !boundary, "cut at {cut}");
        }
    }

    #[test]
    fn rejects_foreign_files_and_bad_records() {
        assert!(matches!(
            RecordingReader::new(&b"not a recording"[..], Path::new("x")),
            Err(RecordingError::NotARecording { .. })
        ));
        let mut file = MAGIC.to_vec();
        file.extend([9u8; 13]);
        let first = RecordingReader::new(&file[..], Path::new("x")).unwrap().next().unwrap();
        assert!(matches!(
            first,
            Err(RecordingError::BadDevice { code: 9, offset: 8, .. })
        ));
        let mut file = MAGIC.to_vec();
        file.push(1);
        file.extend(0.5f64.to_le_bytes());
        file.extend(u32::MAX.to_le_bytes());
        let first = RecordingReader::new(&file[..], Path::new("x")).unwrap().next().unwrap();
        assert!(matches!(first, Err(RecordingError::BadLength { .. })));
    }
}
