//! Landmarks (paper section 4.2): the current pose marked under a label, in both representations, kept in the state
//! directory so marks survive restarts.
//!
//! The store is one JSON file, `marks.json`, rewritten whole on every change: written to `marks.json.tmp`, synced,
//! renamed over the old file, and the directory synced, so a crash leaves either the old or the new set, never a
//! torn one. Marking a label again replaces its earlier mark.
//!
//! The store does blocking file I/O; the daemon keeps it off its runtime thread
//! ([`crate::daemon::landmark_writer`]).

use crate::measurement::Seconds;
use crate::pose::{GlobalPose, PlanarPose, PoseSource};
use serde::{Deserialize, Serialize};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Longest label accepted, in bytes.
pub const MAX_LABEL_BYTES: usize = 128;

/// One marked location.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Landmark {
    pub label: String,
    /// daemon time of the mark
    pub t: Seconds,
    /// wall-clock time of the mark, ISO 8601 UTC, where the caller knew it
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<String>,
    /// the dead-reckoned pose in the local frame
    pub local: PlanarPose,
    /// the global pose (datum frame and WGS-84), when a datum exists
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub global: Option<GlobalPose>,
    /// whether the global pose came from GPS or dead reckoning at the time
    pub source: PoseSource,
}

#[derive(Debug, Error)]
pub enum LandmarkError {
    #[error("label must be 1 to {MAX_LABEL_BYTES} bytes without control characters")]
    BadLabel,
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a marks file: {source}")]
    Corrupt { path: PathBuf, source: serde_json::Error },
}

/// Checks a label before it is used.
pub fn validate_label(label: &str) -> Result<(), LandmarkError> {
    if label.is_empty() || label.len() > MAX_LABEL_BYTES || label.chars().any(char::is_control) {
        return Err(LandmarkError::BadLabel);
    }
    Ok(())
}

/// Where marks are kept. [`LandmarkStore`] is the one the daemon uses; a test may stand in a slow or failing one.
pub trait MarkStore: Send + 'static {
    /// Adds a mark (replacing one of the same label); once this returns `Ok`, the mark survives a crash.
    fn add(&mut self, mark: Landmark) -> Result<(), LandmarkError>;
    /// Every stored mark, oldest first.
    fn marks(&self) -> &[Landmark];
}

/// The persisted set of marks.
#[derive(Debug)]
pub struct LandmarkStore {
    dir: PathBuf,
    marks: Vec<Landmark>,
}

impl LandmarkStore {
    /// Opens (creating the directory if needed) and loads the marks of a state directory.
    pub fn open(dir: impl AsRef<Path>) -> Result<Self, LandmarkError> {
        let dir = dir.as_ref().to_path_buf();
        fs::create_dir_all(&dir).map_err(|source| LandmarkError::Io {
            path: dir.clone(),
            source,
        })?;
        let path = dir.join("marks.json");
        let marks = match fs::read(&path) {
            Ok(bytes) => serde_json::from_slice(&bytes).map_err(|source| LandmarkError::Corrupt { path, source })?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(source) => return Err(LandmarkError::Io { path, source }),
        };
        Ok(LandmarkStore { dir, marks })
    }

    fn persist(&self, marks: &[Landmark]) -> Result<(), LandmarkError> {
        let tmp = self.dir.join("marks.json.tmp");
        let path = self.dir.join("marks.json");
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| LandmarkError::Io { path, source }
        };
        let bytes = serde_json::to_vec_pretty(marks).expect("marks serialise");
        let mut f = fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(&bytes).map_err(io(&tmp))?;
        f.sync_all().map_err(io(&tmp))?;
        drop(f);
        fs::rename(&tmp, &path).map_err(io(&path))?;
        // The rename is durable only once the directory entry is.
        fs::File::open(&self.dir)
            .and_then(|d| d.sync_all())
            .map_err(io(&self.dir))?;
        Ok(())
    }
}

impl MarkStore for LandmarkStore {
    /// Persists the new set (written, synced, renamed, directory synced) before returning.
    fn add(&mut self, mark: Landmark) -> Result<(), LandmarkError> {
        validate_label(&mark.label)?;
        let mut next = self.marks.clone();
        next.retain(|m| m.label != mark.label);
        next.push(mark);
        self.persist(&next)?;
        self.marks = next;
        Ok(())
    }

    fn marks(&self) -> &[Landmark] {
        &self.marks
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mark(label: &str, x: f64) -> Landmark {
        Landmark {
            label: label.into(),
            t: 12.5,
            time: Some("2026-12-12T10:00:00Z".into()),
            local: PlanarPose {
                x,
                y: 2.0,
                theta: 0.1,
                cov: [0.0; 9],
            },
            global: Some(GlobalPose {
                pose: PlanarPose {
                    x: x + 1.0,
                    y: 3.0,
                    theta: 0.2,
                    cov: [1.0; 9],
                },
                lat: 34.018552,
                lon: -118.289507,
                height: None,
            }),
            source: PoseSource::Gps,
        }
    }

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("locd-landmarks-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn marks_survive_a_restart_and_relabelling_replaces() {
        let dir = temp_dir("restart");
        {
            let mut s = LandmarkStore::open(&dir).unwrap();
            s.add(mark("mine", 1.0)).unwrap();
            s.add(mark("door", 5.0)).unwrap();
            s.add(mark("mine", 7.0)).unwrap();
        }
        let s = LandmarkStore::open(&dir).unwrap();
        assert_eq!(s.marks().len(), 2);
        assert_eq!(s.marks()[0], mark("door", 5.0));
        assert_eq!(s.marks()[1], mark("mine", 7.0));
        assert!(!dir.join("marks.json.tmp").exists());
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_labels_and_corrupt_files_are_errors() {
        let dir = temp_dir("bad");
        let mut s = LandmarkStore::open(&dir).unwrap();
        assert!(matches!(s.add(mark("", 0.0)), Err(LandmarkError::BadLabel)));
        assert!(matches!(s.add(mark("a\nb", 0.0)), Err(LandmarkError::BadLabel)));
        assert!(matches!(
            s.add(mark(&"x".repeat(129), 0.0)),
            Err(LandmarkError::BadLabel)
        ));
        assert!(s.marks().is_empty());
        fs::write(dir.join("marks.json"), b"{ torn").unwrap();
        let e = LandmarkStore::open(&dir).unwrap_err();
        assert!(e.to_string().contains("not a marks file"), "{e}");
        fs::remove_dir_all(&dir).unwrap();
    }
}
