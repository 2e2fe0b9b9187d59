//! The clock the run is stamped with: `run.json`'s start, the run directory's name and the
//! `run.log` lines at each start and stop, all in UTC, RFC 3339 to the second.

use std::time::{SystemTime, UNIX_EPOCH};

/// The time now in UTC, RFC 3339 to the second.
pub fn utc_now() -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs() as i64;
    utc(secs)
}

/// `secs` after 1970-01-01T00:00:00Z as RFC 3339.
fn utc(secs: i64) -> String {
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::utc;

    #[test]
    fn dates_worked_from_the_calendar() {
        assert_eq!(utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc(-1), "1969-12-31T23:59:59Z");
        // 2000 is a leap year (divisible by 400): 30 years of 365 days, 7 leap days, 59 more
        // to 29 February; 10,957 + 59 = 11,016 days.
        assert_eq!(utc(11_016 * 86_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc(11_016 * 86_400 + 86_399), "2000-02-29T23:59:59Z");
        // 2100 is not (divisible by 100, not by 400): the day after 28 February is 1 March.
        // 1970..2099 holds 130 years and 32 leap days (1972 to 2096): 47,482 days, then
        // 31 + 28 = 59 more.
        assert_eq!(utc(47_541 * 86_400), "2100-03-01T00:00:00Z");
        assert_eq!(utc(47_540 * 86_400 + 3_661), "2100-02-28T01:01:01Z");
    }
}
