//! What a twin hands on to be stored: telemetry rows with the model beside them,
//! and throw summaries.

use repoint_api::{BearerNumber, Sample, SiteId, SwitchId, ThrowDirection};
use repoint_estimator::ThrowOutcome;
use serde::Serialize;

/// One stored telemetry row: a measured sample and the model's values at it
/// (`None`: the sample came after its instant was stepped, so the model never
/// saw it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TelemetryRow {
    /// The switch's key in the store.
    pub switch_key: i64,
    pub bearer: BearerNumber,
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

impl ModelValues {
    /// From the four values as stored; `None` unless every one is there.
    pub fn from_parts(
        current_a: Option<f64>,
        speed: Option<f64>,
        cam: Option<f64>,
        torque: Option<f64>,
    ) -> Option<Self> {
        Some(Self {
            current_a: current_a?,
            motor_speed_rad_s: speed?,
            cam_angle_rad: cam?,
            cam_torque_nm: torque?,
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct ThrowRecord {
    /// The throw's number in the store (`.../throws/{id}/curves`); none until stored.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub id: Option<i64>,
    #[schema(value_type = String)]
    pub site: SiteId,
    #[schema(value_type = String)]
    pub switch: SwitchId,
    pub started_ns: i64,
    pub ended_ns: i64,
    /// `normal_to_reverse` or `reverse_to_normal`.
    #[schema(value_type = String)]
    pub direction: ThrowDirection,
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
    /// Over the samples seen: of an `incomplete` throw, only its part (whose
    /// energy is negative where that part was braking), never the throw's.
    pub peak_current_a: f64,
    pub electrical_energy_j: f64,
    /// Per bearer: peak current, electrical energy, peak model cam torque, and the
    /// share of the throw without its samples.
    pub bearers: Vec<ThrowBearer>,
    /// Learnt into the switch's baseline: one of the throws its reference
    /// curves are drawn from.
    pub reference: bool,
    /// Whether its samples are kept at full rate (`.../curves`).
    pub recorded: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct ThrowBearer {
    #[schema(value_type = u8)]
    pub bearer: BearerNumber,
    pub peak_current_a: f64,
    pub electrical_energy_j: f64,
    pub peak_model_cam_torque_nm: f64,
    /// The share of the throw with no sample of this bearer, the service's own
    /// gaps after a restart included: its peak and energy rest on the rest.
    #[serde(default)]
    pub missing_fraction: f64,
}

/// The channels a bearer's row carries, in one order for every form they are
/// kept in (throw recordings, summaries, history, CSV): the measured ones, then
/// the model's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    TerminalVoltage,
    Current,
    MotorSpeed,
    MotorAngle,
    CamAngle,
    MotorTemperature,
    GearheadTemperature,
    SupplyVoltage,
    DriveStatus,
    ModelCurrent,
    ModelMotorSpeed,
    ModelCamAngle,
    ModelCamTorque,
}

/// How a channel's values are kept at full rate: what the wire carries (the
/// measurements are `f32`, the encoder's angle `f64`, the status a byte), and
/// the model's values to `f32` as well: seven digits, far finer than the model's
/// own error (about 1 %), at half the bytes of a throw's model columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Width {
    U8,
    F32,
    F64,
}

impl Channel {
    pub const ALL: [Channel; 13] = [
        Channel::TerminalVoltage,
        Channel::Current,
        Channel::MotorSpeed,
        Channel::MotorAngle,
        Channel::CamAngle,
        Channel::MotorTemperature,
        Channel::GearheadTemperature,
        Channel::SupplyVoltage,
        Channel::DriveStatus,
        Channel::ModelCurrent,
        Channel::ModelMotorSpeed,
        Channel::ModelCamAngle,
        Channel::ModelCamTorque,
    ];

    /// The name it has in the store, the REST API and CSV (its unit in it).
    pub fn name(self) -> &'static str {
        match self {
            Channel::TerminalVoltage => "terminal_voltage_v",
            Channel::Current => "current_a",
            Channel::MotorSpeed => "motor_speed_rad_s",
            Channel::MotorAngle => "motor_angle_rad",
            Channel::CamAngle => "cam_angle_rad",
            Channel::MotorTemperature => "motor_temperature_c",
            Channel::GearheadTemperature => "gearhead_temperature_c",
            Channel::SupplyVoltage => "supply_voltage_v",
            Channel::DriveStatus => "drive_status",
            Channel::ModelCurrent => "model_current_a",
            Channel::ModelMotorSpeed => "model_motor_speed_rad_s",
            Channel::ModelCamAngle => "model_cam_angle_rad",
            Channel::ModelCamTorque => "model_cam_torque_nm",
        }
    }

    pub fn from_name(name: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| c.name() == name)
    }

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn is_model(self) -> bool {
        self >= Channel::ModelCurrent
    }

    pub fn width(self) -> Width {
        match self {
            Channel::DriveStatus => Width::U8,
            Channel::MotorAngle => Width::F64,
            c if c.is_model() => Width::F32,
            _ => Width::F32,
        }
    }

    /// The channels measured in every sample; the model's follow them in `ALL`.
    pub const MEASURED: usize = 9;

    /// The measured channels' values in `ALL`'s order (all finite in a validated sample).
    pub fn measured_values(sample: &Sample) -> [f64; Self::MEASURED] {
        let [v, i, w, motor, cam, winding, gear, supply] = sample.values();
        let status = f64::from(sample.drive_status as u8);
        [v, i, w, motor, cam, winding, gear, supply, status]
    }

    /// The model's channels' values in `ALL`'s order.
    pub fn model_values(m: &ModelValues) -> [f64; 13 - Self::MEASURED] {
        [m.current_a, m.motor_speed_rad_s, m.cam_angle_rad, m.cam_torque_nm]
    }

    /// The channel's value in a row (`None`: a model value the model never gave,
    /// or gave as NaN). Only the channel's own group is read (the measured nine
    /// or the model's four).
    pub fn of(self, sample: &Sample, model: Option<&ModelValues>) -> Option<f64> {
        let i = self.index();
        let v = if i < Self::MEASURED {
            Some(Self::measured_values(sample)[i])
        } else {
            model.map(|m| Self::model_values(m)[i - Self::MEASURED])
        };
        v.filter(|v| !v.is_nan())
    }
}

/// Mean, least and greatest of one channel over an interval (`None` where no
/// sample of the interval had the channel: a model value on late samples only).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stat {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
}

/// One bearer's samples over one summary interval: every channel's mean, min and
/// max. Summaries cover all the time, throws included.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub switch_key: i64,
    pub bearer: BearerNumber,
    /// Start of the interval, ns (a multiple of the interval).
    pub t_ns: i64,
    pub interval_ns: i64,
    pub samples: u32,
    pub stats: [Option<Stat>; 13],
}

/// A throw as kept: its record, and every sample of every bearer from the margin
/// before it to the margin after it, at full rate, with the model beside each.
#[derive(Debug, Clone, PartialEq)]
pub struct ThrowRecording {
    pub record: ThrowRecord,
    pub from_ns: i64,
    pub to_ns: i64,
    /// By bearer, then time.
    pub rows: Vec<TelemetryRow>,
    /// Samples past the recording's length cap, left to the summaries.
    pub truncated: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use repoint_api::DriveStatus;

    #[test]
    fn a_channel_reads_its_own_value_and_the_model_follows_the_measured() {
        let sample = Sample {
            seq: 1,
            t_ns: 0,
            terminal_voltage_v: 1.0,
            current_a: 2.0,
            motor_speed_rad_s: 3.0,
            motor_angle_rad: 4.0,
            cam_angle_rad: 5.0,
            motor_temperature_c: 6.0,
            gearhead_temperature_c: 7.0,
            supply_voltage_v: 8.0,
            drive_status: DriveStatus::CurrentLimit,
        };
        let model = ModelValues {
            current_a: 10.0,
            motor_speed_rad_s: 11.0,
            cam_angle_rad: 12.0,
            cam_torque_nm: 13.0,
        };
        let status = f64::from(DriveStatus::CurrentLimit as u8);
        let want = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, status, 10.0, 11.0, 12.0, 13.0];
        for (i, c) in Channel::ALL.into_iter().enumerate() {
            assert_eq!(c.index(), i);
            assert_eq!(c.is_model(), i >= Channel::MEASURED, "{c:?}");
            assert_eq!(c.of(&sample, Some(&model)), Some(want[i]), "{c:?}");
            assert_eq!(c.of(&sample, None), (!c.is_model()).then_some(want[i]), "{c:?}");
        }
    }
}
