//! Wall-clock times as the ISO 8601 UTC strings gpsd clients expect (`2026-12-12T10:05:46.123Z`).
//!
//! Hand-written rather than pulling in a date crate: converting a Unix time to a civil UTC date is a few lines of
//! integer arithmetic (the proleptic Gregorian calendar, days counted in 400-year eras).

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

/// Year, month (1-12) and day (1-31) of the day `days` after 1970-01-01.
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    // Shift the epoch to 0000-03-01 so that leap days fall at the end of each cycle.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let day_of_era = z.rem_euclid(146_097);
    let year_of_era = (day_of_era - day_of_era / 1460 + day_of_era / 36_524 - day_of_era / 146_096) / 365;
    let day_of_year = day_of_era - (365 * year_of_era + year_of_era / 4 - year_of_era / 100);
    let month_index = (5 * day_of_year + 2) / 153; // 0 = March
    let day = (day_of_year - (153 * month_index + 2) / 5 + 1) as u32;
    let month = if month_index < 10 {
        month_index + 3
    } else {
        month_index - 9
    } as u32;
    let year = year_of_era + era * 400 + i64::from(month <= 2);
    (year, month, day)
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

    #[test]
    fn every_day_boundary_is_consistent_over_decades() {
        // Walking day by day, the date must advance by exactly one calendar day each time.
        let mut prev = civil_from_days(0);
        for d in 1..40_000 {
            let cur = civil_from_days(d);
            let next_expected = if cur.2 == 1 {
                assert!(
                    cur.1 == prev.1 % 12 + 1,
                    "month rolls over at day {d}: {prev:?} -> {cur:?}"
                );
                assert!(prev.2 >= 28);
                true
            } else {
                assert_eq!((cur.0, cur.1, cur.2), (prev.0, prev.1, prev.2 + 1));
                true
            };
            assert!(next_expected);
            prev = cur;
        }
    }
}
