//! A switch's health as the REST API reports it.

use serde::{Deserialize, Serialize};

/// The worst of a switch's condition causes and data-quality findings, or why
/// there is no judgement yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HealthStatus {
    /// No telemetry heard yet.
    Unknown,
    /// Telemetry heard and nothing wrong, but the baseline is not learnt yet, so
    /// a wearing part could not be named: not a clean bill of health.
    Learning,
    Ok,
    Degraded,
    Fault,
}

impl HealthStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Unknown => "unknown",
            Self::Learning => "learning",
            Self::Ok => "ok",
            Self::Degraded => "degraded",
            Self::Fault => "fault",
        }
    }

    /// From the three condition levels (ok, degraded, fault as 0, 1, 2) and
    /// whether the baseline is complete.
    pub fn judged(level: usize, baseline_complete: bool) -> Self {
        match level {
            0 if !baseline_complete => Self::Learning,
            0 => Self::Ok,
            1 => Self::Degraded,
            _ => Self::Fault,
        }
    }
}

impl std::fmt::Display for HealthStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clean_switch_is_learning_until_its_baseline_is_complete() {
        assert_eq!(HealthStatus::judged(0, false), HealthStatus::Learning);
        assert_eq!(HealthStatus::judged(0, true), HealthStatus::Ok);
        // A fault is a fault whether or not the baseline is complete.
        assert_eq!(HealthStatus::judged(2, false), HealthStatus::Fault);
        assert_eq!(
            serde_json::to_string(&HealthStatus::Learning).ok().as_deref(),
            Some("\"learning\"")
        );
    }
}
