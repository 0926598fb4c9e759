//! Fault scenarios (TOML): what goes wrong, on which switch and bearer, from when,
//! and how badly.
//!
//! ```toml
//! [[fault]]
//! switch = "sw-002"        # switch id
//! bearer = 2               # from 1; not needed for supply_sag
//! kind = "friction_rise"
//! start_throw = 3          # from the 4th throw (0-based count of throws)
//! ramp_throws = 10         # reaching its magnitude 10 throws later
//! magnitude = 2.0          # kind-specific, see `FaultKind`
//! ```

use repoint_api::{BearerNumber, SwitchId};
use serde::{Deserialize, Serialize};

use crate::sensors::Channel;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// Friction factor (cams, rack, gearhead) rising to `magnitude` (e.g. 2.0).
    FrictionRise,
    /// Backlash growing by `magnitude` metres (e.g. 0.002).
    BacklashGrowth,
    /// The bearer's drive trips: it stops working (magnitude unused), until
    /// `duration_s` has passed if given.
    BearerFailure,
    /// An obstruction of `magnitude` N·m at `at_deg` of cam travel.
    Obstruction,
    /// Winding resistance factor rising to `magnitude` (e.g. 1.15).
    ResistanceRise,
    /// Supply voltage falling by `magnitude` volts, for the whole switch.
    SupplySag,
    /// The bearer's telemetry stops for `duration_s`.
    SensorDropout,
    /// `channel` freezes at its value for `duration_s`.
    SensorStuck,
    /// The rail's load on the bearer's cam multiplied by `magnitude` (e.g. 1.5):
    /// something binding on the slide chairs near it.
    RailLoadRise,
}

impl FaultKind {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::FrictionRise => "friction_rise",
            Self::RailLoadRise => "rail_load_rise",
            Self::BacklashGrowth => "backlash_growth",
            Self::BearerFailure => "bearer_failure",
            Self::Obstruction => "obstruction",
            Self::ResistanceRise => "resistance_rise",
            Self::SupplySag => "supply_sag",
            Self::SensorDropout => "sensor_dropout",
            Self::SensorStuck => "sensor_stuck",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// The switch's id (a plan's further fault may leave it out: the case's).
    #[serde(default)]
    pub switch: String,
    #[serde(default)]
    pub bearer: Option<BearerNumber>,
    pub kind: FaultKind,
    #[serde(default)]
    pub start_throw: u32,
    #[serde(default)]
    pub ramp_throws: u32,
    #[serde(default)]
    pub magnitude: f64,
    /// Obstruction centre, degrees of cam travel.
    #[serde(default)]
    pub at_deg: Option<f64>,
    /// Obstruction width, degrees (default 10).
    #[serde(default)]
    pub width_deg: Option<f64>,
    /// Sensor faults and bearer failures: how long, s (default: to the end); a
    /// failed bearer is repaired at the first throw after it.
    #[serde(default)]
    pub duration_s: Option<f64>,
    #[serde(default)]
    pub channel: Option<Channel>,
    /// An intermittent fault: once started, present for `on_throws` throws, then
    /// absent for `off_throws`, and again (both needed; none: always present).
    #[serde(default)]
    pub on_throws: Option<u32>,
    #[serde(default)]
    pub off_throws: Option<u32>,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default, rename = "fault")]
    pub faults: Vec<Fault>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("scenario `{field}`: {reason}")]
pub struct ScenarioError {
    pub field: String,
    pub reason: String,
}

/// A TOML file of the emulator's or the evaluation's, read with the field an
/// error is about named by its path (`fault[0].bearer`; `file` for syntax).
pub fn from_toml_at<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, ScenarioError> {
    let de = toml::Deserializer::parse(text).map_err(|e| ScenarioError {
        field: "file".into(),
        reason: e.to_string().trim_end().to_string(),
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| ScenarioError {
        field: match e.path().to_string() {
            p if p == "." => "file".into(),
            p => p,
        },
        reason: e.inner().message().to_string(),
    })
}

impl Scenario {
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        from_toml_at(text)
    }

    /// Check every fault against the fleet's switch ids and bearer counts.
    pub fn validate(&self, switches: &[(SwitchId, usize)]) -> Result<(), ScenarioError> {
        for (i, f) in self.faults.iter().enumerate() {
            let err = |field: &str, reason: String| ScenarioError {
                field: format!("fault[{i}].{field}"),
                reason,
            };
            let Some((_, bearers)) = switches.iter().find(|(id, _)| *id == f.switch.as_str()) else {
                let ids: Vec<_> = switches.iter().map(|(id, _)| id.as_str()).collect();
                return Err(err(
                    "switch",
                    format!("no switch `{}` (have {})", f.switch, ids.join(", ")),
                ));
            };
            let needs_bearer = f.kind != FaultKind::SupplySag;
            match f.bearer {
                None if needs_bearer => return Err(err("bearer", format!("{} needs a bearer", f.kind.as_str()))),
                Some(b) if b.index() >= *bearers => {
                    return Err(err("bearer", format!("must be 1 to {bearers}, got {b}")));
                }
                _ => {}
            }
            let m = f.magnitude;
            // What each kind's magnitude means, and its sensible range.
            let range = match f.kind {
                FaultKind::FrictionRise => Some((1.0, 50.0, "x its friction")),
                FaultKind::RailLoadRise => Some((1.0, 10.0, "x the rail's load")),
                FaultKind::ResistanceRise => Some((1.0, 5.0, "x its winding's resistance")),
                FaultKind::BacklashGrowth => Some((0.0, 0.02, "m of added backlash")),
                FaultKind::Obstruction => Some((0.0, 5000.0, "N·m at the cam")),
                // Beyond the supply it is lost (the drives get 0 V).
                FaultKind::SupplySag => Some((0.0, 500.0, "V off the supply")),
                FaultKind::BearerFailure | FaultKind::SensorDropout | FaultKind::SensorStuck => None,
            };
            if !m.is_finite() {
                return Err(err("magnitude", format!("must be finite, got {m}")));
            }
            if let Some((lo, hi, unit)) = range
                && !(lo..=hi).contains(&m)
            {
                return Err(err(
                    "magnitude",
                    format!(
                        "{m} is not a sensible magnitude for {}: {lo} to {hi} {unit}",
                        f.kind.as_str()
                    ),
                ));
            }
            if f.kind == FaultKind::Obstruction && !f.at_deg.is_some_and(|a| (0.0..=180.0).contains(&a)) {
                return Err(err("at_deg", "an obstruction needs at_deg in [0, 180]".into()));
            }
            if f.kind == FaultKind::SensorStuck && f.channel.is_none() {
                return Err(err(
                    "channel",
                    "a stuck sensor needs `current`, `motor_speed` or `cam_angle`".into(),
                ));
            }
            if f.duration_s.is_some_and(|d| d.is_nan() || d <= 0.0) {
                return Err(err("duration_s", "must be > 0".into()));
            }
            if f.on_throws.is_some_and(|n| n > 100_000) || f.off_throws.is_some_and(|n| n > 100_000) {
                return Err(err("on_throws", "on_throws and off_throws: at most 100000".into()));
            }
            if f.start_throw > 1_000_000 || f.ramp_throws > 1_000_000 {
                return Err(err(
                    "start_throw",
                    "start_throw and ramp_throws: at most 1000000".into(),
                ));
            }
            match (f.on_throws, f.off_throws) {
                (None, None) => {}
                (Some(on), Some(_)) if on > 0 => {}
                (Some(0), Some(_)) => return Err(err("on_throws", "must be > 0".into())),
                (None, Some(_)) => return Err(err("on_throws", "an intermittent fault needs on_throws too".into())),
                _ => return Err(err("off_throws", "an intermittent fault needs off_throws too".into())),
            }
        }
        Ok(())
    }
}

impl Fault {
    /// How far the fault has developed at throw `throw` (0 before it starts, 1 at
    /// full magnitude).
    pub fn progress(&self, throw: u32) -> f64 {
        if throw < self.start_throw || !self.present(throw) {
            0.0
        } else if self.ramp_throws == 0 {
            1.0
        } else {
            (f64::from(throw - self.start_throw + 1) / f64::from(self.ramp_throws)).min(1.0)
        }
    }

    /// Whether an intermittent fault is present at throw `throw` (always for a
    /// fault that is not intermittent).
    pub fn present(&self, throw: u32) -> bool {
        match (self.on_throws, self.off_throws) {
            (Some(on), Some(off)) if throw >= self.start_throw && on > 0 => {
                (throw - self.start_throw) % on.saturating_add(off) < on
            }
            _ => true,
        }
    }
}
