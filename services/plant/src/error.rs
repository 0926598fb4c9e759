//! Parameter validation: one error type, one set of checks, used by every submodel.

use std::fmt;

/// A parameter that failed validation, with the dotted path of the field
/// (e.g. `bearers[2].motor.inductance_h`) and why it was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ParamError {
    pub field: String,
    pub reason: String,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid `{}`: {}", self.field, self.reason)
    }
}

impl ParamError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Prefix the field path, so nested validators report the full path.
    pub fn within(mut self, prefix: &str) -> Self {
        self.field = format!("{prefix}.{}", self.field);
        self
    }
}

/// Strictly positive and finite.
pub fn positive(field: &str, value: f64) -> Result<(), ParamError> {
    if !value.is_finite() {
        return Err(ParamError::new(field, format!("must be finite, got {value}")));
    }
    if value <= 0.0 {
        return Err(ParamError::new(field, format!("must be > 0, got {value}")));
    }
    Ok(())
}

/// Zero or positive and finite.
pub fn non_negative(field: &str, value: f64) -> Result<(), ParamError> {
    if !value.is_finite() {
        return Err(ParamError::new(field, format!("must be finite, got {value}")));
    }
    if value < 0.0 {
        return Err(ParamError::new(field, format!("must be >= 0, got {value}")));
    }
    Ok(())
}

/// Finite and inside `[lo, hi]`.
pub fn in_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), ParamError> {
    if !value.is_finite() || value < lo || value > hi {
        return Err(ParamError::new(field, format!("must be in [{lo}, {hi}], got {value}")));
    }
    Ok(())
}
