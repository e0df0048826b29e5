//! Value parsers for numeric flags: a number that must be positive, finite or a fraction is
//! refused by clap with one line naming the flag (NaN and ±inf are never accepted).

/// A finite number.
pub fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("must be a finite number, got {s}"))
    }
}

/// A finite number ≥ 0.
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("must be >= 0, got {s}"))
    }
}

/// A finite number > 0.
pub fn positive(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("must be > 0, got {s}"))
    }
}

/// A damping ratio in (0, 1].
pub fn damping(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 && v <= 1.0 {
        Ok(v)
    } else {
        Err(format!("must be a damping ratio in (0, 1], got {s}"))
    }
}

/// A fraction in [0, 1).
pub fn fraction(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if (0.0..1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must be in [0, 1), got {s}"))
    }
}

/// A count, horizon or order: a whole number >= 1 (clap value parser; 0, negative numbers and
/// anything else are refused with one line naming the flag).
pub fn count(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(0) => Err("must be at least 1, got 0".into()),
        Ok(n) => Ok(n),
        Err(_) => Err(format!("must be a whole number >= 1, got `{s}`")),
    }
}

/// A fraction strictly between 0 and 1 (clap value parser; NaN and infinities refused).
pub fn open_fraction(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 && v < 1.0 {
        Ok(v)
    } else {
        Err(format!("must be between 0 and 1 (exclusive), got {s}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_nan_infinities_and_out_of_range() {
        for bad in ["NaN", "nan", "inf", "-inf", "1e400", "x", ""] {
            assert!(finite(bad).is_err(), "{bad}");
            assert!(non_negative(bad).is_err(), "{bad}");
        }
        assert_eq!(non_negative("0").unwrap(), 0.0);
        assert!(non_negative("-1e-300").is_err());
        assert!(positive("0").is_err());
        assert_eq!(positive("2.5").unwrap(), 2.5);
        assert!(damping("0").is_err() && damping("1.0000001").is_err());
        assert_eq!(damping("1").unwrap(), 1.0);
        assert!(fraction("1").is_err() && fraction("-0.1").is_err());
        assert_eq!(fraction("0").unwrap(), 0.0);
    }
}
