//! What a twin hands on to be stored: telemetry rows with the model beside them,
//! and throw summaries.

use repoint_api::Sample;
use repoint_estimator::ThrowOutcome;
use serde::Serialize;

/// One stored telemetry row: a measured sample and the model's values at it
/// (`None`: the sample came after its instant was stepped, so the model never
/// saw it).
#[derive(Debug, Clone, PartialEq)]
pub struct TelemetryRow {
    /// The switch's key in the store.
    pub switch_key: i64,
    pub bearer: u8,
    pub sample: Sample,
    pub model: Option<ModelValues>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelValues {
    pub current_a: f64,
    pub motor_speed_rad_s: f64,
    pub cam_angle_rad: f64,
    pub cam_torque_nm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct ThrowRecord {
    pub site: String,
    pub switch: String,
    pub started_ns: i64,
    pub ended_ns: i64,
    /// `normal_to_reverse` or `reverse_to_normal`.
    pub direction: String,
    /// How it ended: `locked`, `not_locked`, `reversed`, `did_not_move` or
    /// `incomplete` (telemetry lost while it was under way).
    #[schema(value_type = String)]
    pub outcome: ThrowOutcome,
    pub duration_s: f64,
    /// Whether it ended locked at the far end, by the twin's reading of the cam angles.
    pub locked: bool,
    /// Whether the switch's own detection reported it locked at the far end
    /// (`detection` event), if it reported.
    pub detected_locked: Option<bool>,
    /// When the switch reported the throw commanded (`throw_commanded` event), ns,
    /// and the request it answered.
    pub commanded_ns: Option<i64>,
    pub request_id: Option<String>,
    pub peak_current_a: f64,
    pub electrical_energy_j: f64,
    /// Per bearer: peak current, electrical energy, peak model cam torque, and the
    /// share of the throw without its samples.
    pub bearers: Vec<ThrowBearer>,
}

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct ThrowBearer {
    pub bearer: u8,
    pub peak_current_a: f64,
    pub electrical_energy_j: f64,
    pub peak_model_cam_torque_nm: f64,
    #[serde(default)]
    pub missing_fraction: f64,
}
