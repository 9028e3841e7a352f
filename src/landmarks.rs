//! Landmarks (paper section 4.2): the current pose marked under a label, in both representations, kept in the state
//! directory so marks survive restarts.
//!
//! Marking a label again replaces its earlier mark. The store ([`store::LandmarkStore`]) is an append-only journal
//! over a snapshot, compacted now and then; it does blocking file I/O, which the daemon keeps off its runtime thread
//! ([`crate::daemon::landmark_writer`]).

pub mod store;

use crate::measurement::Seconds;
use crate::pose::{GlobalPose, PlanarPose, PoseSource};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use thiserror::Error;

pub use store::LandmarkStore;

/// The longest label, in characters.
pub const MAX_LABEL_LEN: usize = 128;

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
    #[error(transparent)]
    BadLabel(#[from] LabelError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: not a marks file: {source}")]
    Corrupt { path: PathBuf, source: serde_json::Error },
    #[error("{path}:{line}: not a mark: {source}")]
    CorruptJournal {
        path: PathBuf,
        line: usize,
        source: serde_json::Error,
    },
    /// The store holds its configured maximum; a new label is refused (marking a stored label again is not).
    #[error("landmark store full ({max} marks)")]
    Full { max: usize },
    /// serde_json writes a non-finite number as `null`, which would not load again.
    #[error("the pose has a number that is not finite; not stored")]
    Unstorable,
}

/// Why a label is refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum LabelError {
    #[error("label must be 1 to {MAX_LABEL_LEN} printable characters")]
    Length,
    #[error(
        "label must be printable: U+{:04X} is a control, format or line/paragraph separator character",
        u32::from(*.0)
    )]
    Invisible(char),
}

/// Checks a label before it is used: the one rule for every label, the socket's, a route's and the store's.
pub fn validate_label(label: &str) -> Result<(), LabelError> {
    if label.is_empty() || label.chars().count() > MAX_LABEL_LEN {
        return Err(LabelError::Length);
    }
    match label.chars().find(|&c| !shows_as_itself(c)) {
        Some(c) => Err(LabelError::Invisible(c)),
        None => Ok(()),
    }
}

/// Whether `c` may be in a label. Control characters (Cc), format characters (Cf: bidirectional overrides such as
/// U+202E, zero-width ones such as U+200B and U+FEFF) and line and paragraph separators (Zl, Zp) are refused: they
/// are invisible or reorder what follows, so two labels that look identical could differ.
fn shows_as_itself(c: char) -> bool {
    use unicode_properties::{GeneralCategory, UnicodeGeneralCategory};
    !matches!(
        c.general_category(),
        GeneralCategory::Control
            | GeneralCategory::Format
            | GeneralCategory::LineSeparator
            | GeneralCategory::ParagraphSeparator
    )
}

/// Where marks are kept. [`LandmarkStore`] is the one the daemon uses; a test may stand in a slow or failing one.
pub trait MarkStore: Send + 'static {
    /// Adds `marks` in order (each replacing a stored one of the same label), one result per mark; a mark whose
    /// result is `Ok` survives a crash once this returns.
    fn add(&mut self, marks: Vec<Landmark>) -> Vec<Result<(), LandmarkError>>;
    /// Every stored mark, oldest first.
    fn marks(&self) -> &[Landmark];
    /// Whether [`MarkStore::compact`] has work worth doing.
    fn compact_due(&self) -> bool {
        false
    }
    /// Rewrites what is stored in its shortest form; slower than [`MarkStore::add`], so it is called after the marks
    /// added were answered. A failure loses nothing: the marks stay where they were.
    fn compact(&mut self) -> Result<(), LandmarkError> {
        Ok(())
    }
}
