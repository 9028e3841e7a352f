//! The measurement and truth files: one JSON object per line (docs/replay.md). `locd-emu offline` writes them,
//! `locd replay`, `locd eval` and `locd calibrate gyro-bias` read them. Blank lines and lines starting with `#` are
//! skipped on reading.

use crate::measurement::Measurement;
use crate::truth::Truth;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::io::{self, BufRead, BufWriter, Write};
use std::path::Path;
use thiserror::Error;

/// A line of a JSON-lines file that could not be read, with its 1-based number.
#[derive(Debug, Error)]
pub enum LineError {
    #[error("line {line}")]
    Read {
        line: usize,
        #[source]
        source: io::Error,
    },
    #[error("line {line}: not {what}")]
    Parse {
        line: usize,
        /// What the line should have held, with its article (`a measurement`).
        what: &'static str,
        #[source]
        source: serde_json::Error,
    },
}

/// Reads one `T` per line; `what` names a `T` in errors.
pub fn read_json_lines<T: DeserializeOwned, R: BufRead>(
    reader: R,
    what: &'static str,
) -> impl Iterator<Item = Result<T, LineError>> {
    reader.lines().enumerate().filter_map(move |(i, line)| {
        let line = match line {
            Ok(l) => l,
            Err(source) => return Some(Err(LineError::Read { line: i + 1, source })),
        };
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            return None;
        }
        Some(serde_json::from_str::<T>(l).map_err(|source| LineError::Parse {
            line: i + 1,
            what,
            source,
        }))
    })
}

/// Reads measurement lines.
pub fn read_measurements<R: BufRead>(reader: R) -> impl Iterator<Item = Result<Measurement, LineError>> {
    read_json_lines(reader, "a measurement")
}

/// Reads a truth file: one [`Truth`] per line.
pub fn read_truth(text: &str) -> Result<Vec<Truth>, LineError> {
    read_json_lines(text.as_bytes(), "a truth record").collect()
}

/// Writes one JSON object per line.
pub fn write_json_lines<T: Serialize>(path: &Path, rows: &[T]) -> io::Result<()> {
    let mut w = BufWriter::new(std::fs::File::create(path)?);
    for row in rows {
        serde_json::to_writer(&mut w, row)?;
        w.write_all(b"\n")?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::measurement::{GpsQuality, GyroRate, GyroSource};

    #[test]
    fn comments_and_blank_lines_are_skipped_and_errors_name_the_line() {
        let text = "# a comment\n\n{\"kind\":\"gyro\",\"t\":0.11,\"rate\":0.52}\n{\"kind\":\"gyro\"}\n";
        let read: Vec<_> = read_measurements(text.as_bytes()).collect();
        assert_eq!(read.len(), 2);
        assert_eq!(
            read[0].as_ref().unwrap(),
            &Measurement::Gyro(GyroRate {
                t: 0.11,
                rate: 0.52,
                saturated: false,
                source: GyroSource::Adc,
            })
        );
        let e = read[1].as_ref().unwrap_err();
        assert!(matches!(e, LineError::Parse { line: 4, .. }), "{e:?}");
        assert_eq!(e.to_string(), "line 4: not a measurement");
        let e = read_truth("{\"t\":0.0}\n").unwrap_err();
        assert_eq!(e.to_string(), "line 1: not a truth record");
        assert_eq!(GpsQuality::default(), GpsQuality::Good);
    }

    #[test]
    fn the_emulators_measurement_lines_keep_their_shape() {
        // What `locd-emu offline` writes: no default field spelled out.
        for line in [
            r#"{"kind":"wheels","t":0.1,"left":152.0,"right":148.0}"#,
            r#"{"kind":"gyro","t":0.11,"rate":0.52}"#,
            r#"{"kind":"gps","t":0.2,"lat":34.018552,"lon":-118.289507,"sigma":0.8,"quality":"good"}"#,
        ] {
            let m: Measurement = serde_json::from_str(line).unwrap();
            assert_eq!(serde_json::to_string(&m).unwrap(), line);
        }
    }
}
