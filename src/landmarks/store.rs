//! The landmark store on disk, in the state directory: `marks.json`, a snapshot (a JSON array, oldest mark first),
//! and `marks.journal`, the marks added since, one JSON object per line.
//!
//! Adding marks appends their lines in one write and syncs the journal's data: one small write per batch, whatever
//! the number of marks stored, and a mark acknowledged after it survives kill -9 or a power cut. A crash mid-append
//! leaves a last line without its newline; that mark was never acknowledged, and opening drops it. A failed append is
//! cut off before the next one, so every complete line is a mark.
//!
//! Compaction writes the whole set to `marks.json.tmp`, syncs it, renames it over the snapshot, syncs the directory,
//! and only then empties the journal. A crash at any point leaves a snapshot and a journal that load to the same set:
//! replaying a journal over a snapshot that already holds its marks gives that snapshot again, since a replayed mark
//! replaces its own earlier copy and moves to the end in the order the journal last wrote it.

use super::{validate_label, Landmark, LandmarkError};
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Journal lines after which compaction is due: at most a few hundred lines to replay at start-up, and a compaction
/// (the whole set rewritten) at most once per this many marks.
pub const COMPACT_AFTER: usize = 256;

const SNAPSHOT: &str = "marks.json";
const SNAPSHOT_TMP: &str = "marks.json.tmp";
const JOURNAL: &str = "marks.journal";

/// The persisted set of marks, at most `max_marks` of them.
#[derive(Debug)]
pub struct LandmarkStore {
    dir: PathBuf,
    marks: Vec<Landmark>,
    max_marks: usize,
    journal: File,
    /// Bytes of the journal that are complete, synced lines.
    journal_len: u64,
    /// Lines in the journal.
    journaled: usize,
    /// An append failed part-way: the journal may end in a torn line to cut off before the next append.
    torn: bool,
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> LandmarkError {
    let path = path.to_path_buf();
    move |source| LandmarkError::Io { path, source }
}

fn sync_dir(dir: &Path) -> Result<(), LandmarkError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(io_error(dir))
}

/// Puts `mark` last, replacing a mark of the same label.
fn apply(marks: &mut Vec<Landmark>, mark: Landmark) {
    marks.retain(|m| m.label != mark.label);
    marks.push(mark);
}

impl LandmarkStore {
    /// Opens (creating the directory if needed) and loads the marks of a state directory; new labels are refused
    /// once `max_marks` are stored.
    pub fn open(dir: impl AsRef<Path>, max_marks: usize) -> Result<Self, LandmarkError> {
        let dir = dir.as_ref().to_path_buf();
        fs::create_dir_all(&dir).map_err(io_error(&dir))?;
        let snapshot = dir.join(SNAPSHOT);
        let mut marks: Vec<Landmark> = match fs::read(&snapshot) {
            Ok(bytes) => serde_json::from_slice(&bytes).map_err(|source| LandmarkError::Corrupt {
                path: snapshot.clone(),
                source,
            })?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(source) => return Err(LandmarkError::Io { path: snapshot, source }),
        };
        let path = dir.join(JOURNAL);
        let (bytes, existed) = match fs::read(&path) {
            Ok(bytes) => (bytes, true),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => (Vec::new(), false),
            Err(source) => return Err(LandmarkError::Io { path, source }),
        };
        let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        let mut journaled = 0;
        for (i, line) in bytes[..complete].split(|&b| b == b'\n').enumerate() {
            if line.is_empty() {
                continue;
            }
            let mark = serde_json::from_slice(line).map_err(|source| LandmarkError::CorruptJournal {
                path: path.clone(),
                line: i + 1,
                source,
            })?;
            apply(&mut marks, mark);
            journaled += 1;
        }
        let journal = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io_error(&path))?;
        if complete < bytes.len() {
            tracing::warn!(
                "{}: dropping a torn last line of {} bytes (a mark never acknowledged)",
                path.display(),
                bytes.len() - complete
            );
            journal.set_len(complete as u64).map_err(io_error(&path))?;
            journal.sync_data().map_err(io_error(&path))?;
        }
        if !existed {
            sync_dir(&dir)?;
        }
        Ok(LandmarkStore {
            dir,
            marks,
            max_marks,
            journal,
            journal_len: complete as u64,
            journaled,
            torn: false,
        })
    }

    fn journal_path(&self) -> PathBuf {
        self.dir.join(JOURNAL)
    }

    /// Whether `mark` may join the marks stored plus `accepted`, and its journal line if so.
    fn admit(&self, mark: &Landmark, accepted: &[Landmark]) -> Result<Vec<u8>, LandmarkError> {
        validate_label(&mark.label)?;
        let stored = |label: &str| self.marks.iter().any(|m| m.label == label);
        if !stored(&mark.label) && !accepted.iter().any(|a| a.label == mark.label) {
            let mut new_labels: Vec<&str> = accepted
                .iter()
                .map(|m| m.label.as_str())
                .filter(|label| !stored(label))
                .collect();
            new_labels.sort_unstable();
            new_labels.dedup();
            if self.marks.len() + new_labels.len() >= self.max_marks {
                return Err(LandmarkError::Full { max: self.max_marks });
            }
        }
        let mut line = serde_json::to_vec(mark).map_err(|_| LandmarkError::Unstorable)?;
        // serde_json writes a non-finite number as null, which would not load again.
        if serde_json::from_slice::<Landmark>(&line).is_err() {
            return Err(LandmarkError::Unstorable);
        }
        line.push(b'\n');
        Ok(line)
    }

    /// Appends `lines` and syncs them; on failure the journal is cut back to its last complete line.
    fn append(&mut self, lines: &[u8]) -> std::io::Result<()> {
        if self.torn {
            self.journal.set_len(self.journal_len)?;
            self.torn = false;
        }
        let written = self.journal.write_all(lines).and_then(|()| self.journal.sync_data());
        if written.is_err() {
            self.torn = true;
            if self.journal.set_len(self.journal_len).is_ok() {
                self.torn = false;
            }
        }
        written
    }
}

impl super::MarkStore for LandmarkStore {
    /// Appends every admissible mark in one write, synced before it returns.
    fn add(&mut self, marks: Vec<Landmark>) -> Vec<Result<(), LandmarkError>> {
        let mut results = Vec::with_capacity(marks.len());
        let mut accepted = Vec::new();
        let mut lines = Vec::new();
        for mark in marks {
            match self.admit(&mark, &accepted) {
                Ok(line) => {
                    lines.extend_from_slice(&line);
                    accepted.push(mark);
                    results.push(Ok(()));
                }
                Err(e) => results.push(Err(e)),
            }
        }
        if accepted.is_empty() {
            return results;
        }
        if let Err(e) = self.append(&lines) {
            let path = self.journal_path();
            return results
                .into_iter()
                .map(|r| {
                    r.and(Err(LandmarkError::Io {
                        path: path.clone(),
                        source: std::io::Error::new(e.kind(), e.to_string()),
                    }))
                })
                .collect();
        }
        self.journal_len += lines.len() as u64;
        self.journaled += accepted.len();
        for mark in accepted {
            apply(&mut self.marks, mark);
        }
        results
    }

    fn marks(&self) -> &[Landmark] {
        &self.marks
    }

    fn compact_due(&self) -> bool {
        self.journaled >= COMPACT_AFTER
    }

    fn compact(&mut self) -> Result<(), LandmarkError> {
        let tmp = self.dir.join(SNAPSHOT_TMP);
        let snapshot = self.dir.join(SNAPSHOT);
        let bytes = serde_json::to_vec_pretty(&self.marks).map_err(|_| LandmarkError::Unstorable)?;
        let mut f = File::create(&tmp).map_err(io_error(&tmp))?;
        f.write_all(&bytes).map_err(io_error(&tmp))?;
        f.sync_all().map_err(io_error(&tmp))?;
        drop(f);
        fs::rename(&tmp, &snapshot).map_err(io_error(&snapshot))?;
        // The rename is durable only once the directory entry is; until then the journal must stay.
        sync_dir(&self.dir)?;
        let path = self.journal_path();
        self.journal.set_len(0).map_err(io_error(&path))?;
        self.journal.sync_data().map_err(io_error(&path))?;
        self.journal_len = 0;
        self.journaled = 0;
        Ok(())
    }
}

#[cfg(test)]
mod tests;
