//! Wall-clock times as the ISO 8601 UTC strings gpsd clients expect (`2026-12-12T10:05:46.123Z`).
//!
//! The civil date is [`locd_types::civil`]'s, the same arithmetic the emulated receiver's UTC sentences use.

use locd_types::civil::civil_from_days;
use std::time::{SystemTime, UNIX_EPOCH};

/// Formats `time` as `YYYY-MM-DDTHH:MM:SS.mmmZ`; `None` for times before 1970 (never produced by a sane clock).
pub fn iso8601_utc(time: SystemTime) -> Option<String> {
    let since = time.duration_since(UNIX_EPOCH).ok()?;
    let secs = since.as_secs();
    let millis = since.subsec_millis();
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let (year, month, day) = civil_from_days(days);
    Some(format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{millis:03}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn at(secs: u64, millis: u64) -> String {
        iso8601_utc(UNIX_EPOCH + Duration::from_secs(secs) + Duration::from_millis(millis)).unwrap()
    }

    #[test]
    fn known_instants() {
        assert_eq!(at(0, 0), "1970-01-01T00:00:00.000Z");
        // 2000-02-29 (a leap day of a century leap year) 12:34:56
        assert_eq!(at(951_827_696, 789), "2000-02-29T12:34:56.789Z");
        // 2026-12-12T10:05:46Z
        assert_eq!(at(1_797_069_946, 5), "2026-12-12T10:05:46.005Z");
        // 2100-03-01 (2100 is not a leap year)
        assert_eq!(at(4_107_542_400, 0), "2100-03-01T00:00:00.000Z");
    }
}
