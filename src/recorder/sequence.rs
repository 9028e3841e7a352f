//! A recording in several files (rotated, or resumed after a failure) read as one: the files of a directory in the
//! order they were started, each read up to its last complete record.

use super::{is_recording, open_recording, up_to_truncation, Chunks, RecordingError};
use std::path::{Path, PathBuf};

/// `paths` with every directory replaced by the recordings in it, in the order they were started (by name:
/// `locd-<UTC start>.mcap`, then `locd-<UTC start>-2.mcap` and so on for files started in the same millisecond).
/// Files in a directory that are not recordings are left out; a directory without any is an error.
pub fn recording_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, RecordingError> {
    let mut out = Vec::new();
    for path in paths {
        let io = |source| RecordingError::Io {
            path: path.clone(),
            source,
        };
        if !path.is_dir() {
            out.push(path.clone());
            continue;
        }
        let mut found = Vec::new();
        for entry in std::fs::read_dir(path).map_err(io)? {
            let file = entry.map_err(io)?.path();
            if file.is_file() && is_recording(&file).unwrap_or(false) {
                found.push(file);
            }
        }
        if found.is_empty() {
            return Err(RecordingError::NoRecordings { path: path.clone() });
        }
        found.sort_by_cached_key(|f| start_order(f));
        out.extend(found);
    }
    Ok(out)
}

/// Sorts `locd-<stamp>.mcap` before `locd-<stamp>-2.mcap` before `locd-<stamp>-10.mcap`.
fn start_order(file: &Path) -> (String, u64) {
    let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
    match stem.rsplit_once('-') {
        Some((start, n)) if start.ends_with('Z') => match n.parse() {
            Ok(n) => (start.to_owned(), n),
            Err(_) => (stem.to_owned(), 1),
        },
        _ => (stem.to_owned(), 1),
    }
}

/// The chunks of `files`, one after the other; a file cut off inside a record ends with a warning and the next
/// one follows.
pub fn open_sequence(files: Vec<PathBuf>) -> Chunks {
    Box::new(files.into_iter().flat_map(|file| -> Chunks {
        match open_recording(&file) {
            Ok(chunks) => Box::new(up_to_truncation(chunks)),
            Err(e) => Box::new(std::iter::once(Err(e))),
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_started_in_the_same_millisecond_keep_their_order() {
        let mut files: Vec<PathBuf> = [
            "locd-20261216T211610.485Z-10.mcap",
            "locd-20261216T211610.485Z-2.mcap",
            "locd-20261216T211611.001Z.mcap",
            "locd-20261216T211610.485Z.mcap",
        ]
        .iter()
        .map(PathBuf::from)
        .collect();
        files.sort_by_cached_key(|f| start_order(f));
        let names: Vec<_> = files.iter().map(|f| f.to_str().unwrap()).collect();
        assert_eq!(
            names,
            [
                "locd-20261216T211610.485Z.mcap",
                "locd-20261216T211610.485Z-2.mcap",
                "locd-20261216T211610.485Z-10.mcap",
                "locd-20261216T211611.001Z.mcap",
            ]
        );
    }
}
