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

/// What a twin names as the cause of a switch's condition: a wearing part, a
/// failed bearer, a supply or data problem. The same names in JSON, in the store
/// and in the log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CauseKind {
    /// Friction in a bearer's drivetrain above its baseline.
    FrictionRise,
    /// The rail's load on a bearer above its baseline (fixings, debris, misalignment).
    RailLoadRise,
    /// The rack-and-pinion's backlash grown beyond its baseline.
    BacklashGrowth,
    /// A motor winding's resistance above its baseline (connections, insulation).
    ResistanceRise,
    /// Something in the way: an excess torque at one point of the stroke.
    Obstruction,
    /// A bearer that carried nothing while the others threw.
    NotContributing,
    /// The drives' supply voltage below what a throw needs.
    SupplySag,
    /// A bearer's telemetry missing.
    TelemetryMissing,
    CurrentSensorStuck,
    SpeedSensorStuck,
    PositionSensorStuck,
    /// A commanded throw that did not move, with nothing else to explain it.
    ThrowFailed,
}

impl CauseKind {
    pub const ALL: [Self; 12] = [
        Self::FrictionRise,
        Self::RailLoadRise,
        Self::BacklashGrowth,
        Self::ResistanceRise,
        Self::Obstruction,
        Self::NotContributing,
        Self::SupplySag,
        Self::TelemetryMissing,
        Self::CurrentSensorStuck,
        Self::SpeedSensorStuck,
        Self::PositionSensorStuck,
        Self::ThrowFailed,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::FrictionRise => "friction_rise",
            Self::RailLoadRise => "rail_load_rise",
            Self::BacklashGrowth => "backlash_growth",
            Self::ResistanceRise => "resistance_rise",
            Self::Obstruction => "obstruction",
            Self::NotContributing => "not_contributing",
            Self::SupplySag => "supply_sag",
            Self::TelemetryMissing => "telemetry_missing",
            Self::CurrentSensorStuck => "current_sensor_stuck",
            Self::SpeedSensorStuck => "speed_sensor_stuck",
            Self::PositionSensorStuck => "position_sensor_stuck",
            Self::ThrowFailed => "throw_failed",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.as_str() == name)
    }
}

impl std::fmt::Display for CauseKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_has_one_name_in_json_and_in_the_store() {
        for c in CauseKind::ALL {
            let json = serde_json::to_string(&c).ok();
            assert_eq!(json, Some(format!("\"{}\"", c.as_str())), "{c:?}");
            assert_eq!(CauseKind::from_name(c.as_str()), Some(c));
        }
        assert_eq!(CauseKind::from_name("Friction_Rise"), None);
        assert!(serde_json::from_str::<CauseKind>("\"wear\"").is_err());
    }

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
