//! The range checks every config and spec of koala-synth validates with: one message format,
//! and no check lets NaN or an infinity through. Errors name the dotted field
//! ([`SynthError::InvalidParameter`]).

use crate::error::{Result, SynthError};

/// `prefix.name`, or the bare `name` when the prefix is empty.
pub(crate) fn field_path(prefix: &str, name: &str) -> String {
    if prefix.is_empty() { name.to_owned() } else { format!("{prefix}.{name}") }
}

/// Refuses `value` unless it is finite and in `[lo, hi]`.
pub(crate) fn check_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<()> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(SynthError::invalid(field, format!("must be finite and in [{lo}, {hi}], got {value}")))
    }
}

/// Refuses `value` unless it is finite and in `(lo, hi]`.
pub(crate) fn check_range_above(field: &str, value: f64, lo: f64, hi: f64) -> Result<()> {
    if value.is_finite() && value > lo && value <= hi {
        Ok(())
    } else {
        Err(SynthError::invalid(field, format!("must be finite and in ({lo}, {hi}], got {value}")))
    }
}

/// Refuses `value` unless it is finite and > 0.
pub(crate) fn check_positive(field: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SynthError::invalid(field, format!("must be finite and > 0, got {value}")))
    }
}

/// Refuses `value` unless it is finite and >= 0.
pub(crate) fn check_non_negative(field: &str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SynthError::invalid(field, format!("must be finite and >= 0, got {value}")))
    }
}

/// Refuses `value` unless it is finite and <= `max`.
pub(crate) fn check_at_most(field: &str, value: f64, max: f64) -> Result<()> {
    if value.is_finite() && value <= max {
        Ok(())
    } else {
        Err(SynthError::invalid(field, format!("must be finite and <= {max}, got {value}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_check_lets_nan_or_an_infinity_through() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert!(check_range("a", bad, f64::NEG_INFINITY, f64::INFINITY).is_err());
            assert!(check_range_above("a", bad, f64::NEG_INFINITY, f64::INFINITY).is_err());
            assert!(check_positive("a", bad).is_err());
            assert!(check_non_negative("a", bad).is_err());
            assert!(check_at_most("a", bad, f64::INFINITY).is_err());
        }
        assert!(check_range("a", 1.0, 0.0, 1.0).is_ok() && check_range("a", 0.0, 0.0, 1.0).is_ok());
        assert!(
            check_range_above("a", 0.0, 0.0, 1.0).is_err() && check_range_above("a", 1.0, 0.0, 1.0).is_ok()
        );
        let e = check_range("camera.optics.f_number", 9.0, 1.0, 8.0).unwrap_err().to_string();
        assert!(
            e.contains("camera.optics.f_number") && e.contains("must be finite and in [1, 8], got 9"),
            "{e}"
        );
        assert_eq!(field_path("", "x"), "x");
        assert_eq!(field_path("runs[0]", "x"), "runs[0].x");
    }
}
