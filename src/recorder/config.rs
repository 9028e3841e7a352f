//! `[recording]`: where `locd run` records and when it starts a new file (docs/recording.md).

use super::Rotation;
use crate::validation::{Checker, Validate};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Duration;

/// The smallest `max_file_bytes`: below it a file would hold little more than its header and one flush.
pub const MIN_FILE_BYTES: u64 = 64 * 1024;
/// The shortest `max_file_seconds`: a file per flush at most.
pub const MIN_FILE_SECONDS: f64 = 1.0;

/// `[recording]`; `locd run --record DIR`, `--record-max-bytes` and `--record-max-seconds` override it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordingConfig {
    /// Record into a new file in this directory at every start. Absent: no recording unless `--record` asks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dir: Option<PathBuf>,
    /// Start a new file once the current one holds at least this many bytes (checked at every flush, so a file
    /// ends up to half a second of data beyond it). Absent: no limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_file_bytes: Option<u64>,
    /// Start a new file once the current one is this many seconds old (to the next flush). Absent: no limit.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_file_seconds: Option<f64>,
}

impl RecordingConfig {
    pub fn rotation(&self) -> Rotation {
        Rotation {
            max_bytes: self.max_file_bytes,
            max_age: self.max_file_seconds.and_then(|s| Duration::try_from_secs_f64(s).ok()),
        }
    }
}

impl Validate for RecordingConfig {
    fn validate(&self, check: &mut Checker) {
        if let Some(dir) = &self.dir {
            check.require("dir", !dir.as_os_str().is_empty(), || "must not be empty".into());
        }
        if let Some(bytes) = self.max_file_bytes {
            check.range("max_file_bytes", bytes, MIN_FILE_BYTES, u64::MAX, "bytes");
        }
        if let Some(seconds) = self.max_file_seconds {
            check.range("max_file_seconds", seconds, MIN_FILE_SECONDS, 1e9, "s");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problems(config: &RecordingConfig) -> Vec<String> {
        let mut check = Checker::default();
        config.validate(&mut check);
        check.problems().iter().map(|(k, m)| format!("{k}: {m}")).collect()
    }

    #[test]
    fn limits_are_checked_and_become_the_rotation() {
        let ok = RecordingConfig {
            dir: Some("/var/lib/locd/rec".into()),
            max_file_bytes: Some(100 << 20),
            max_file_seconds: Some(3600.0),
        };
        assert!(problems(&ok).is_empty());
        assert_eq!(
            ok.rotation(),
            Rotation {
                max_bytes: Some(100 << 20),
                max_age: Some(Duration::from_secs(3600))
            }
        );
        let bad = RecordingConfig {
            dir: Some("".into()),
            max_file_bytes: Some(1000),
            max_file_seconds: Some(f64::NAN),
        };
        let found = problems(&bad);
        assert_eq!(found.len(), 3, "{found:?}");
        assert!(
            found[1].starts_with("max_file_bytes: 1000 is out of range"),
            "{found:?}"
        );
        assert!(found[2].starts_with("max_file_seconds: NaN"), "{found:?}");
    }
}
