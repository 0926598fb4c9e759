//! Telemetry messages: a batch of consecutive samples of one actuator-bearer.

use serde::{Deserialize, Serialize};

use crate::error::{ApiError, Reason};
use crate::ids::{BearerNumber, SiteId, SwitchId};
use crate::keys::Key;

/// Most samples one batch may carry (1 s at 1 kHz).
pub const MAX_SAMPLES: usize = 1000;

/// Timestamps outside [2000-01-01, 2200-01-01) UTC are refused as implausible.
pub const MIN_T_NS: i64 = 946_684_800_000_000_000;
pub const MAX_T_NS: i64 = 7_258_118_400_000_000_000;

/// The drive's own view of itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum DriveStatus {
    /// Bridge off (between throws).
    Idle = 0,
    /// Bridge on, following a throw.
    Running = 1,
    /// At its current limit.
    CurrentLimit = 2,
    /// Tripped (over-current, over-temperature, motor open circuit).
    Tripped = 3,
}

impl DriveStatus {
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(DriveStatus::Idle),
            1 => Some(DriveStatus::Running),
            2 => Some(DriveStatus::CurrentLimit),
            3 => Some(DriveStatus::Tripped),
            _ => None,
        }
    }
}

/// One sample of one bearer. Measurements are `f32` (finer than any drive's ADC);
/// the motor angle is `f64` because a multi-turn encoder's count grows without bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sample {
    /// Per-bearer sequence number, +1 per sample, never reused.
    pub seq: u64,
    /// UTC time of the sample, ns since the Unix epoch.
    pub t_ns: i64,
    pub terminal_voltage_v: f32,
    pub current_a: f32,
    pub motor_speed_rad_s: f32,
    /// Multi-turn motor encoder position, rad.
    pub motor_angle_rad: f64,
    /// Cam angle: 0 normal, π reverse, rad.
    pub cam_angle_rad: f32,
    pub motor_temperature_c: f32,
    pub gearhead_temperature_c: f32,
    pub supply_voltage_v: f32,
    pub drive_status: DriveStatus,
}

/// A batch of consecutive samples of one bearer (default 10 ms at 1 kHz).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TelemetryBatch {
    pub version: u16,
    pub site: SiteId,
    pub switch: SwitchId,
    pub bearer: BearerNumber,
    pub samples: Vec<Sample>,
}

/// Physical ranges a sample must lie in: wide enough for any Repoint drive,
/// narrow enough to catch unit mistakes (mA for A, degrees for radians).
struct Range {
    field: &'static str,
    lo: f64,
    hi: f64,
}

const RANGES: [Range; 8] = [
    Range {
        field: "terminal_voltage_v",
        lo: -1000.0,
        hi: 1000.0,
    },
    Range {
        field: "current_a",
        lo: -1000.0,
        hi: 1000.0,
    },
    Range {
        field: "motor_speed_rad_s",
        lo: -2000.0,
        hi: 2000.0,
    },
    Range {
        field: "motor_angle_rad",
        lo: -1e12,
        hi: 1e12,
    },
    Range {
        field: "cam_angle_rad",
        lo: -0.5,
        hi: std::f64::consts::PI + 0.5,
    },
    Range {
        field: "motor_temperature_c",
        lo: -60.0,
        hi: 250.0,
    },
    Range {
        field: "gearhead_temperature_c",
        lo: -60.0,
        hi: 250.0,
    },
    Range {
        field: "supply_voltage_v",
        lo: 0.0,
        hi: 1000.0,
    },
];

impl Sample {
    /// A bearer at rest at normal, its drive idle and everything at 20 °C on a
    /// `supply_voltage_v` supply: a starting point for test clients.
    pub fn at_rest(seq: u64, t_ns: i64, supply_voltage_v: f32) -> Self {
        Self {
            seq,
            t_ns,
            terminal_voltage_v: 0.0,
            current_a: 0.0,
            motor_speed_rad_s: 0.0,
            motor_angle_rad: 0.0,
            cam_angle_rad: 0.0,
            motor_temperature_c: 20.0,
            gearhead_temperature_c: 20.0,
            supply_voltage_v,
            drive_status: DriveStatus::Idle,
        }
    }

    /// The measured values, in the order of `RANGES`: terminal voltage,
    /// current, motor speed and angle, cam angle, winding and gearhead
    /// temperatures, supply voltage.
    pub fn values(&self) -> [f64; 8] {
        [
            f64::from(self.terminal_voltage_v),
            f64::from(self.current_a),
            f64::from(self.motor_speed_rad_s),
            self.motor_angle_rad,
            f64::from(self.cam_angle_rad),
            f64::from(self.motor_temperature_c),
            f64::from(self.gearhead_temperature_c),
            f64::from(self.supply_voltage_v),
        ]
    }

    /// The first field whose value is NaN or infinite.
    pub fn non_finite_field(&self) -> Option<&'static str> {
        (self.values().iter().zip(RANGES.iter()))
            .find(|(v, _)| !v.is_finite())
            .map(|(_, r)| r.field)
    }

    /// Check every value is finite and in range; `at` is the sample's index.
    pub fn validate(&self, at: usize) -> Result<(), ApiError> {
        for (v, r) in self.values().iter().zip(RANGES.iter()) {
            let field = || format!("samples[{at}].{}", r.field);
            if !v.is_finite() {
                return Err(ApiError::new(
                    Reason::NotFinite,
                    field(),
                    format!("{v} is not a finite number"),
                ));
            }
            if *v < r.lo || *v > r.hi {
                return Err(ApiError::new(
                    Reason::OutOfRange,
                    field(),
                    format!("{v} outside [{}, {}]", r.lo, r.hi),
                ));
            }
        }
        if !(MIN_T_NS..MAX_T_NS).contains(&self.t_ns) {
            return Err(ApiError::new(
                Reason::OutOfRange,
                format!("samples[{at}].t_ns"),
                format!("{} is not a UTC time between 2000 and 2200 in ns", self.t_ns),
            ));
        }
        Ok(())
    }
}

/// How far ahead of the receiver's clock a sample may be stamped, ns: NTP-synced
/// drives agree within milliseconds; a minute allows a drifting one, and refuses
/// a clock set to the wrong year (which would hide real ingest lag).
pub const MAX_AHEAD_NS: i64 = 60_000_000_000;

impl TelemetryBatch {
    /// On receipt: refused as `future_time` if a sample is stamped more than
    /// `MAX_AHEAD_NS` after `now_ns` (the receiver's UTC clock).
    pub fn check_received(&self, now_ns: i64) -> Result<(), ApiError> {
        let limit = now_ns.saturating_add(MAX_AHEAD_NS);
        match self.samples.iter().position(|s| s.t_ns > limit) {
            Some(i) => Err(ApiError::new(
                Reason::FutureTime,
                format!("samples[{i}].t_ns"),
                format!(
                    "{} is {:.1} s ahead of the receiver's clock (at most {} s)",
                    self.samples[i].t_ns,
                    self.samples[i].t_ns.saturating_sub(now_ns) as f64 * 1e-9,
                    MAX_AHEAD_NS / 1_000_000_000
                ),
            )),
            None => Ok(()),
        }
    }

    /// Check the whole batch, and that it belongs on `key` if one is given.
    pub fn validate(&self, key: Option<&Key>) -> Result<(), ApiError> {
        crate::codec::check_version(self.version)?;
        if let Some(k) = key {
            let matches = matches!(k, Key::Telemetry { site, switch, bearer }
                if *site == self.site && *switch == self.switch && *bearer == self.bearer);
            if !matches {
                return Err(ApiError::new(
                    Reason::MalformedKey,
                    "key",
                    format!(
                        "{k:?} does not match the batch's {}/{}/bearer {}",
                        self.site, self.switch, self.bearer
                    ),
                ));
            }
        }
        if self.samples.is_empty() {
            return Err(ApiError::new(
                Reason::Malformed,
                "samples",
                "a batch needs at least one sample",
            ));
        }
        if self.samples.len() > MAX_SAMPLES {
            return Err(ApiError::new(
                Reason::Oversize,
                "samples",
                format!("{} samples, at most {MAX_SAMPLES}", self.samples.len()),
            ));
        }
        for (i, s) in self.samples.iter().enumerate() {
            s.validate(i)?;
            if i > 0 {
                let p = &self.samples[i - 1];
                if s.t_ns <= p.t_ns {
                    return Err(ApiError::new(
                        Reason::TimeBackwards,
                        format!("samples[{i}].t_ns"),
                        format!("{} is not after the previous sample's {}", s.t_ns, p.t_ns),
                    ));
                }
                if s.seq <= p.seq {
                    return Err(ApiError::new(
                        Reason::TimeBackwards,
                        format!("samples[{i}].seq"),
                        format!("{} is not after the previous sample's {}", s.seq, p.seq),
                    ));
                }
            }
        }
        Ok(())
    }
}
