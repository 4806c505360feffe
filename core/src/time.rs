//! Calendar dates and MJD2000.
//!
//! MJD2000 is the number of days (86,400 s each, no leap seconds) since
//! 2000-01-01 00:00:00 in the proleptic Gregorian calendar; 2005-01-01 00:00 is 1827.0.
//! J2000 (2000-01-01 12:00) is MJD2000 0.5.

use core::fmt;

/// Why a date could not be built, parsed or converted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum TimeError {
    /// The text is not `YYYY-MM-DD` or `YYYY-MM-DDTHH:MM:SS[.fff]`.
    Syntax,
    /// A field is out of range (month 13, 30 February, hour 24, ...).
    FieldOutOfRange,
    /// The MJD2000 value is NaN, infinite, or beyond years -9999..=9999.
    NotRepresentable,
}

impl fmt::Display for TimeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TimeError::Syntax => "date: expected YYYY-MM-DD or YYYY-MM-DDTHH:MM:SS",
            TimeError::FieldOutOfRange => "date: a field is out of range",
            TimeError::NotRepresentable => "date: MJD2000 value is not finite or beyond years -9999..9999",
        })
    }
}

impl core::error::Error for TimeError {}

/// A UTC-like calendar date and time of day (no leap seconds), proleptic Gregorian.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalendarDate {
    /// Year, -9999..=9999 (astronomical numbering: year 0 exists).
    pub year: i32,
    /// Month, 1..=12.
    pub month: u8,
    /// Day of the month, 1..=31 (as the month allows).
    pub day: u8,
    /// Hour, 0..=23.
    pub hour: u8,
    /// Minute, 0..=59.
    pub minute: u8,
    /// Second, 0 <= s < 60.
    pub second: f64,
}

/// Days from 1970-01-01 to 2000-01-01.
const UNIX_TO_MJD2000_DAYS: i64 = 10_957;

fn is_leap(year: i64) -> bool {
    (year % 4 == 0 && year % 100 != 0) || year % 400 == 0
}

fn days_in_month(year: i64, month: u8) -> u8 {
    match month {
        1 | 3 | 5 | 7 | 8 | 10 | 12 => 31,
        4 | 6 | 9 | 11 => 30,
        2 if is_leap(year) => 29,
        2 => 28,
        _ => 0,
    }
}

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's `days_from_civil`).
fn days_from_civil(year: i64, month: i64, day: i64) -> i64 {
    let y = if month <= 2 { year - 1 } else { year };
    let era = if y >= 0 { y } else { y - 399 } / 400;
    let yoe = y - era * 400;
    let mp = (month + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The date `(year, month, day)` of a day count since 1970-01-01 (`civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u8, u8) {
    let z = z + 719_468;
    let era = if z >= 0 { z } else { z - 146_096 } / 146_097;
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u8;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u8;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

impl CalendarDate {
    /// A validated date and time.
    pub fn new(year: i32, month: u8, day: u8, hour: u8, minute: u8, second: f64) -> Result<Self, TimeError> {
        let ok = (-9999..=9999).contains(&year)
            && (1..=12).contains(&month)
            && day >= 1
            && day <= days_in_month(i64::from(year), month)
            && hour < 24
            && minute < 60
            && second.is_finite()
            && (0.0..60.0).contains(&second);
        if ok {
            Ok(CalendarDate {
                year,
                month,
                day,
                hour,
                minute,
                second,
            })
        } else {
            Err(TimeError::FieldOutOfRange)
        }
    }

    /// Midnight at the start of a date.
    pub fn ymd(year: i32, month: u8, day: u8) -> Result<Self, TimeError> {
        Self::new(year, month, day, 0, 0, 0.0)
    }

    /// Days since 2000-01-01 00:00 (MJD2000), days.
    pub fn to_mjd2000(&self) -> f64 {
        let days =
            days_from_civil(i64::from(self.year), i64::from(self.month), i64::from(self.day)) - UNIX_TO_MJD2000_DAYS;
        let seconds = f64::from(self.hour) * 3600.0 + f64::from(self.minute) * 60.0 + self.second;
        days as f64 + seconds / 86_400.0
    }

    /// The calendar date of an MJD2000 epoch (days), to the nearest microsecond.
    pub fn from_mjd2000(mjd2000: f64) -> Result<Self, TimeError> {
        // Years -9999..=9999 span about +-4.4e6 days around 2000.
        if !mjd2000.is_finite() || libm::fabs(mjd2000) > 2.9e6 {
            return Err(TimeError::NotRepresentable);
        }
        let day_floor = libm::floor(mjd2000);
        let mut micros = libm::round((mjd2000 - day_floor) * 86_400e6) as i64;
        let mut day = day_floor as i64;
        if micros >= 86_400_000_000 {
            micros -= 86_400_000_000;
            day += 1;
        }
        let (year, month, dom) = civil_from_days(day + UNIX_TO_MJD2000_DAYS);
        let hour = (micros / 3_600_000_000) as u8;
        let minute = ((micros / 60_000_000) % 60) as u8;
        let second = (micros % 60_000_000) as f64 / 1e6;
        Self::new(year as i32, month, dom, hour, minute, second).map_err(|_| TimeError::NotRepresentable)
    }

    /// Parses `YYYY-MM-DD` or `YYYY-MM-DDTHH:MM:SS[.fraction]` (a space may replace `T`).
    pub fn parse(text: &str) -> Result<Self, TimeError> {
        let b = text.trim().as_bytes();
        let digits = |s: &[u8]| -> Result<u32, TimeError> {
            if s.is_empty() || !s.iter().all(u8::is_ascii_digit) {
                return Err(TimeError::Syntax);
            }
            Ok(s.iter().fold(0u32, |acc, d| acc * 10 + u32::from(d - b'0')))
        };
        if b.len() < 10 || b[4] != b'-' || b[7] != b'-' {
            return Err(TimeError::Syntax);
        }
        let year = digits(&b[0..4])? as i32;
        let month = digits(&b[5..7])? as u8;
        let day = digits(&b[8..10])? as u8;
        if b.len() == 10 {
            return Self::ymd(year, month, day);
        }
        if b.len() < 19 || !(b[10] == b'T' || b[10] == b' ') || b[13] != b':' || b[16] != b':' {
            return Err(TimeError::Syntax);
        }
        let hour = digits(&b[11..13])? as u8;
        let minute = digits(&b[14..16])? as u8;
        let mut second = f64::from(digits(&b[17..19])?);
        if b.len() > 19 {
            if b[19] != b'.' {
                return Err(TimeError::Syntax);
            }
            let frac = &b[20..];
            if frac.is_empty() || frac.len() > 9 {
                return Err(TimeError::Syntax);
            }
            second += f64::from(digits(frac)?) / libm::pow(10.0, frac.len() as f64);
        }
        Self::new(year, month, day, hour, minute, second)
    }
}

impl fmt::Display for CalendarDate {
    /// ISO 8601, `YYYY-MM-DDTHH:MM:SS` (fractional seconds to the microsecond when present).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:04}-{:02}-{:02}T{:02}:{:02}:",
            self.year, self.month, self.day, self.hour, self.minute
        )?;
        if self.second == libm::floor(self.second) {
            write!(f, "{:02}", self.second as u32)
        } else {
            write!(f, "{:09.6}", self.second)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn anchors() {
        assert_eq!(CalendarDate::ymd(2000, 1, 1).unwrap().to_mjd2000(), 0.0);
        assert_eq!(CalendarDate::ymd(2005, 1, 1).unwrap().to_mjd2000(), 1827.0);
        assert_eq!(CalendarDate::ymd(2006, 1, 1).unwrap().to_mjd2000(), 2192.0);
        assert_eq!(CalendarDate::new(2000, 1, 1, 12, 0, 0.0).unwrap().to_mjd2000(), 0.5);
        assert_eq!(CalendarDate::ymd(1800, 1, 1).unwrap().to_mjd2000(), -73_048.0);
        assert_eq!(CalendarDate::ymd(2050, 1, 1).unwrap().to_mjd2000(), 18_263.0);
    }

    #[test]
    fn parse_and_display() {
        let d = CalendarDate::parse("2005-07-04T06:30:15.25").unwrap();
        assert_eq!((d.year, d.month, d.day, d.hour, d.minute), (2005, 7, 4, 6, 30));
        assert_eq!(d.second, 15.25);
        assert_eq!(std::format!("{d}"), "2005-07-04T06:30:15.250000");
        let m = CalendarDate::parse("2004-02-29").unwrap();
        assert_eq!(std::format!("{m}"), "2004-02-29T00:00:00");
        for bad in [
            "",
            "2005-13-01",
            "2005-02-29",
            "2005-1-01",
            "2005-01-01T24:00:00",
            "2005-01-01T10:00",
            "abcd-ef-gh",
            "2005-01-01T10:00:00.",
            "2005-01-01X10:00:00",
        ] {
            assert!(CalendarDate::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn bad_mjd_is_an_error() {
        assert_eq!(CalendarDate::from_mjd2000(f64::NAN), Err(TimeError::NotRepresentable));
        assert_eq!(CalendarDate::from_mjd2000(1e300), Err(TimeError::NotRepresentable));
    }

    proptest! {
        #[test]
        fn round_trip(mjd in -1.0e6..1.0e6f64) {
            let d = CalendarDate::from_mjd2000(mjd).unwrap();
            prop_assert!((d.to_mjd2000() - mjd).abs() < 2e-11 * (1.0 + mjd.abs()) + 1e-11);
        }

        #[test]
        fn day_numbers_are_consecutive(day in -800_000i64..800_000) {
            let (y, m, d) = civil_from_days(day);
            prop_assert_eq!(days_from_civil(y, i64::from(m), i64::from(d)), day);
            let (y2, m2, d2) = civil_from_days(day + 1);
            prop_assert!((y2, m2, d2) > (y, m, d));
        }
    }
}
