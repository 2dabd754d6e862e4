//! Timestamps: integer nanoseconds on the host clock's epoch ([`crate::clock`]), stored as `u64`
//! and named `t_ns` wherever one is kept, from a driver's reading to a sink. A duration used in
//! arithmetic (a filter's time step, a lag) is f64 seconds, taken once from the signed
//! difference of two timestamps ([`secs_since`]). Text files carry decimal seconds, converted
//! exactly at the edge: [`parse_seconds`] reads them to the nearest nanosecond and
//! [`format_seconds`] writes every nanosecond digit.

const NS_PER_S: u64 = 1_000_000_000;

/// `t_ns - earlier_ns` in seconds: negative when `t_ns` is the earlier of the two (the unsigned
/// difference would wrap around).
pub fn secs_since(t_ns: u64, earlier_ns: u64) -> f64 {
    if t_ns >= earlier_ns {
        (t_ns - earlier_ns) as f64 / 1e9
    } else {
        -((earlier_ns - t_ns) as f64 / 1e9)
    }
}

/// Decimal seconds to nanoseconds, rounded to the nearest (half up), without going through a
/// binary float: `"0.008"` is 8_000_000 ns exactly, `"1797000000.123456789"` keeps its last
/// digit. Accepts what a CSV writer prints: digits with an optional fraction and exponent
/// (`"1e-3"`). A time before the epoch, not a number, or past `u64` ns is an error that says so.
pub fn parse_seconds(text: &str) -> Result<u64, String> {
    let bad = |why: &str| format!("{text:?} is not a time in seconds ({why})");
    let (mantissa, exponent) = match text.find(['e', 'E']) {
        Some(at) => (
            &text[..at],
            text[at + 1..]
                .parse::<i64>()
                .map_err(|_| bad("bad exponent"))?,
        ),
        None => (text, 0),
    };
    let unsigned = mantissa.strip_prefix('+').unwrap_or(mantissa);
    let negative = unsigned.starts_with('-');
    let unsigned = unsigned.strip_prefix('-').unwrap_or(unsigned);
    let (whole, fraction) = unsigned.split_once('.').unwrap_or((unsigned, ""));
    let digits_only = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    if (whole.is_empty() && fraction.is_empty()) || !digits_only(whole) || !digits_only(fraction) {
        return Err(bad("not a decimal number"));
    }
    let digits: Vec<u8> = whole
        .bytes()
        .chain(fraction.bytes())
        .map(|b| b - b'0')
        .collect();
    if digits.iter().all(|&d| d == 0) {
        return Ok(0);
    }
    if negative {
        return Err(bad("before the epoch: times are not negative"));
    }
    // The nanosecond point's place among the digits; beyond ±40 the value is 0 or too large.
    let point = whole.len() as i64 + exponent.clamp(-40, 40) + 9;
    let mut ns: u64 = 0;
    for k in 0..point.max(0) {
        let digit = digits.get(k as usize).copied().unwrap_or(0);
        ns = ns
            .checked_mul(10)
            .and_then(|v| v.checked_add(u64::from(digit)))
            .ok_or_else(|| bad("too large"))?;
    }
    let round_up = point >= 0 && digits.get(point as usize).is_some_and(|&d| d >= 5);
    ns.checked_add(u64::from(round_up))
        .ok_or_else(|| bad("too large"))
}

/// Nanoseconds as decimal seconds with every digit that is not a trailing zero: the exact
/// inverse of [`parse_seconds`] (`8_000_000` is `"0.008"`, `3 s` is `"3"`).
pub fn format_seconds(t_ns: u64) -> String {
    let (seconds, ns) = (t_ns / NS_PER_S, t_ns % NS_PER_S);
    if ns == 0 {
        return seconds.to_string();
    }
    let fraction = format!("{ns:09}");
    format!("{seconds}.{}", fraction.trim_end_matches('0'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_are_signed() {
        assert_eq!(secs_since(8_000_000, 0), 0.008);
        assert_eq!(secs_since(0, 8_000_000), -0.008);
        assert_eq!(secs_since(u64::MAX, u64::MAX), 0.0);
        // An older frame does not wrap around to 584 years.
        assert!((secs_since(1_000, 3_000) + 2e-6).abs() < 1e-18);
    }

    #[test]
    fn decimal_seconds_are_read_to_the_nanosecond() {
        for (text, ns) in [
            ("0", 0),
            ("0.0", 0),
            ("-0", 0),
            ("0.008", 8_000_000),
            (".5", 500_000_000),
            ("3", 3_000_000_000),
            ("3.", 3_000_000_000),
            ("+1.25", 1_250_000_000),
            ("1797000000.123456789", 1_797_000_000_123_456_789),
            ("1e-3", 1_000_000),
            ("2.5E2", 250_000_000_000),
            ("1e-9", 1),
            ("1e-10", 0),
            ("1e-50", 0),
            // What `{}` of f64 prints for 3 * 0.008.
            ("0.024000000000000004", 24_000_000),
            // Rounded to the nearest nanosecond, half up.
            ("0.0000000014", 1),
            ("0.0000000015", 2),
            ("18446744073.709551615", u64::MAX),
        ] {
            assert_eq!(parse_seconds(text), Ok(ns), "{text}");
        }
        for text in [
            "",
            ".",
            "e3",
            "1e",
            "abc",
            "nan",
            "inf",
            "1,5",
            "1.2.3",
            "-1",
            "-0.001",
            "1e400",
            "18446744073.709551616",
            "18446744074",
        ] {
            let e = parse_seconds(text).unwrap_err();
            assert!(e.contains(&format!("{text:?}")), "{e}");
        }
    }

    #[test]
    fn written_seconds_read_back_exactly() {
        for ns in [
            0,
            1,
            8_000_000,
            3_000_000_000,
            1_797_000_000_123_456_789,
            u64::MAX,
        ] {
            assert_eq!(parse_seconds(&format_seconds(ns)), Ok(ns), "{ns}");
        }
        assert_eq!(format_seconds(8_000_000), "0.008");
        assert_eq!(format_seconds(3_000_000_000), "3");
        assert_eq!(format_seconds(1_500_000_001), "1.500000001");
    }
}
