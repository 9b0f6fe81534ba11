//! Range checks for the path specs: errors name `prefix.field` (or the bare field when the prefix
//! is empty).

use crate::error::{Result, SynthError};

pub(super) fn field_path(prefix: &str, name: &str) -> String {
    if prefix.is_empty() { name.to_owned() } else { format!("{prefix}.{name}") }
}

pub(super) fn check_positive(prefix: &str, name: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SynthError::invalid(field_path(prefix, name), format!("must be finite and > 0, got {value}")))
    }
}

pub(super) fn check_non_negative(prefix: &str, name: &str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SynthError::invalid(field_path(prefix, name), format!("must be finite and >= 0, got {value}")))
    }
}

pub(super) fn check_at_most(prefix: &str, name: &str, value: f64, max: f64) -> Result<()> {
    if value <= max {
        Ok(())
    } else {
        Err(SynthError::invalid(field_path(prefix, name), format!("must be <= {max}, got {value}")))
    }
}

pub(super) fn check_rectangle(prefix: &str, min_m: [f64; 2], max_m: [f64; 2]) -> Result<()> {
    for axis in 0..2 {
        for (name, v) in [("min_m", min_m[axis]), ("max_m", max_m[axis])] {
            if v.abs() > crate::MAX_FLOOR_COORD_M {
                return Err(SynthError::invalid(
                    field_path(prefix, &format!("{name}[{axis}]")),
                    format!("{v} m lies beyond the floor's ±{:.0e} m", crate::MAX_FLOOR_COORD_M),
                ));
            }
        }
        if !min_m[axis].is_finite() {
            return Err(SynthError::invalid(
                field_path(prefix, &format!("min_m[{axis}]")),
                format!("must be finite, got {}", min_m[axis]),
            ));
        }
        if !(max_m[axis].is_finite() && max_m[axis] > min_m[axis]) {
            return Err(SynthError::invalid(
                field_path(prefix, &format!("max_m[{axis}]")),
                format!("must be finite and > min_m[{axis}] = {}, got {}", min_m[axis], max_m[axis]),
            ));
        }
    }
    Ok(())
}
