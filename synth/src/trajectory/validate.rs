//! The path specs' range checks: [`crate::validate`]'s, with errors naming `prefix.field` (or
//! the bare field when the prefix is empty), and the rectangle check.

use crate::error::{Result, SynthError};
pub(super) use crate::validate::field_path;

pub(super) fn check_positive(prefix: &str, name: &str, value: f64) -> Result<()> {
    crate::validate::check_positive(&field_path(prefix, name), value)
}

pub(super) fn check_non_negative(prefix: &str, name: &str, value: f64) -> Result<()> {
    crate::validate::check_non_negative(&field_path(prefix, name), value)
}

pub(super) fn check_at_most(prefix: &str, name: &str, value: f64, max: f64) -> Result<()> {
    crate::validate::check_at_most(&field_path(prefix, name), value, max)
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
