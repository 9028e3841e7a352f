//! Civil (proleptic Gregorian) dates of Unix day numbers: what the daemon's gpsd-style timestamps and the emulated
//! receiver's UTC sentences both print. A few lines of integer arithmetic rather than a date crate.

/// Year, month (1-12) and day (1-31) of the day `days` after 1970-01-01, counted in 400-year eras.
pub fn civil_from_days(days: i64) -> (i64, u32, u32) {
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

    #[test]
    fn known_days() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
        // 2000-02-29, a leap day of a century leap year.
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
        // 2100 is not a leap year.
        assert_eq!(civil_from_days(47_540), (2100, 2, 28));
        assert_eq!(civil_from_days(47_541), (2100, 3, 1));
    }

    #[test]
    fn every_day_boundary_is_consistent_over_decades() {
        // Walking day by day, the date advances by exactly one calendar day each time.
        let mut prev = civil_from_days(0);
        for d in 1..40_000 {
            let cur = civil_from_days(d);
            if cur.2 == 1 {
                assert_eq!(
                    cur.1,
                    prev.1 % 12 + 1,
                    "month rolls over at day {d}: {prev:?} -> {cur:?}"
                );
                assert!(prev.2 >= 28);
            } else {
                assert_eq!(cur, (prev.0, prev.1, prev.2 + 1));
            }
            prev = cur;
        }
    }
}
