//! Durations given on the command line (`--seconds`, `--window`): finite, positive and below a
//! year, checked where they are read, so that no later conversion to a `Duration` can panic and
//! no negative or NaN time is taken for a real one.

/// The longest duration taken, s: a year.
pub const MAX_SECONDS: f64 = 365.25 * 86400.0;

/// `seconds` when it is a usable duration, else why not.
pub fn check_seconds(seconds: f64) -> Result<f64, String> {
    if !seconds.is_finite() {
        Err("must be a finite number of seconds".into())
    } else if seconds <= 0.0 {
        Err("must be positive".into())
    } else if seconds > MAX_SECONDS {
        Err(format!("must be at most {MAX_SECONDS} s (a year)"))
    } else {
        Ok(seconds)
    }
}

/// A clap value parser for a number of seconds (clap names the flag and the value, exit 2).
pub fn seconds(text: &str) -> Result<f64, String> {
    let value: f64 = text
        .trim()
        .parse()
        .map_err(|_| "not a number of seconds".to_string())?;
    check_seconds(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_what_no_duration_can_hold() {
        for bad in ["inf", "1e300", "1e30", "-1", "0", "NaN", "x"] {
            assert!(seconds(bad).is_err(), "{bad}");
        }
        assert_eq!(seconds("2.5"), Ok(2.5));
    }
}
