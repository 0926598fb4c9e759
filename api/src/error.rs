//! Why a message was refused: a field path, a reason, and a reason code to count by.

use std::fmt;

/// Reason codes, stable strings for metrics (`rejects_total{reason="..."}`).
/// `strum::EnumCount` and `EnumIter`: a counter per variant, every variant listed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, strum::EnumCount, strum::EnumIter)]
pub enum Reason {
    /// Bytes that do not parse: bad JSON, wrong types, missing fields, bad magic.
    Malformed,
    /// The binary message ends before its declared length.
    Truncated,
    UnknownVersion,
    /// A key expression outside the contract, or a key that disagrees with the body.
    MalformedKey,
    /// NaN or infinity.
    NotFinite,
    OutOfRange,
    /// Timestamps or sequence numbers not increasing inside a batch.
    TimeBackwards,
    Oversize,
    UnknownEncoding,
    /// Stamped further ahead of the receiver's clock than `MAX_AHEAD_NS`: a
    /// publisher's clock that is wrong (checked on receipt, against the clock).
    FutureTime,
}

impl Reason {
    pub fn as_str(self) -> &'static str {
        match self {
            Reason::Malformed => "malformed",
            Reason::Truncated => "truncated",
            Reason::UnknownVersion => "unknown_version",
            Reason::MalformedKey => "malformed_key",
            Reason::NotFinite => "not_finite",
            Reason::OutOfRange => "out_of_range",
            Reason::TimeBackwards => "time_backwards",
            Reason::Oversize => "oversize",
            Reason::UnknownEncoding => "unknown_encoding",
            Reason::FutureTime => "future_time",
        }
    }
}

/// A refused message: which field, why, and the reason code.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub struct ApiError {
    pub reason: Reason,
    /// Dotted path of the offending field (`samples[3].current_a`), or `key`,
    /// `payload`, `version`.
    pub field: String,
    pub detail: String,
}

impl fmt::Display for ApiError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} in `{}`: {}", self.reason.as_str(), self.field, self.detail)
    }
}

impl ApiError {
    pub fn new(reason: Reason, field: impl Into<String>, detail: impl Into<String>) -> Self {
        Self {
            reason,
            field: field.into(),
            detail: detail.into(),
        }
    }
}
