//! What a drive measures: the plant's true state through noisy, quantised sensors
//! with finite encoder resolution and sampling jitter.

use std::f64::consts::TAU;

use repoint_api::{DriveStatus, Sample};
use repoint_plant::sim::BearerState;
use serde::{Deserialize, Serialize};

use crate::rng::Rng;
use crate::truth::BearerSensorErrors;

/// Sensor characteristics (assumed: typical of an industrial servo drive).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorParams {
    /// Current sensor noise (1 σ), A, and resolution, A.
    pub current_noise_a: f64,
    pub current_lsb_a: f64,
    /// Terminal and supply voltage noise (1 σ), V, and resolution, V.
    pub voltage_noise_v: f64,
    pub voltage_lsb_v: f64,
    /// Motor encoder counts per revolution (speed is derived from its counts).
    pub motor_encoder_counts: u32,
    /// Absolute cam encoder counts per revolution.
    pub cam_encoder_counts: u32,
    /// Temperature noise (1 σ) and resolution, K.
    pub temperature_noise_k: f64,
    pub temperature_lsb_k: f64,
    /// Sample time jitter, uniform ±, ns.
    pub jitter_ns: i64,
    /// Commutation torque ripple, a fraction of the motor torque (an effect the
    /// twin's model does not have).
    pub torque_ripple_fraction: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            current_noise_a: 0.05,
            current_lsb_a: 0.01,
            voltage_noise_v: 0.2,
            voltage_lsb_v: 0.05,
            motor_encoder_counts: 4096,
            cam_encoder_counts: 16384,
            temperature_noise_k: 0.1,
            temperature_lsb_k: 0.1,
            jitter_ns: 20_000,
            torque_ripple_fraction: 0.02,
        }
    }
}

/// `x` to the nearest multiple of `lsb`, half away from zero as `f64::round`
/// (but within an ulp of a half, where adding 0.5 rounds up);
/// by a cast, which compiles to one instruction where `round` is a libm call
/// (five per sample), for every value a sensor reads (far below 2^63 counts).
fn quantise(x: f64, lsb: f64) -> f64 {
    if lsb > 0.0 {
        let q = x / lsb;
        (q + 0.5f64.copysign(q)) as i64 as f64 * lsb
    } else {
        x
    }
}

/// A channel a stuck-sensor fault can freeze.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    Current,
    MotorSpeed,
    CamAngle,
}

/// One bearer's sensors, with the memory they need (last encoder count, stuck value).
#[derive(Debug, Clone)]
pub struct BearerSensors {
    last_motor_angle_q: Option<f64>,
    speed_filtered: f64,
    pub stuck: Option<(Channel, f64)>,
    /// The last sample measured (a stuck channel freezes at its value).
    pub last: Option<Sample>,
    /// This sensor set's own errors (gain, offset, lag).
    pub errors: BearerSensorErrors,
    /// The temperatures as the lagging sensors read them: winding, gearhead, °C.
    lagged_c: Option<(f64, f64)>,
}

impl BearerSensors {
    pub fn new() -> Self {
        Self {
            last_motor_angle_q: None,
            speed_filtered: 0.0,
            stuck: None,
            last: None,
            errors: BearerSensorErrors::default(),
            lagged_c: None,
        }
    }

    /// The temperatures the sensors read: the true ones through a first-order lag.
    fn temperatures_c(&mut self, b: &BearerState, period_s: f64) -> (f64, f64) {
        let truth = (b.motor.temperature_c, b.gear.temperature_c);
        let lag = self.errors.temperature_lag_s;
        let read = match self.lagged_c {
            Some((m, g)) if lag > 0.0 => {
                let a = (period_s / lag).min(1.0);
                (m + a * (truth.0 - m), g + a * (truth.1 - g))
            }
            _ => truth,
        };
        self.lagged_c = Some(read);
        read
    }

    /// Measure `b` at `t_ns`.
    #[allow(clippy::too_many_arguments)]
    pub fn measure(
        &mut self,
        p: &SensorParams,
        rng: &mut Rng,
        b: &BearerState,
        seq: u64,
        t_ns: i64,
        period_s: f64,
        supply_v: f64,
        drive_status: DriveStatus,
    ) -> Sample {
        let motor_q = quantise(b.motor.angle_rad, TAU / f64::from(p.motor_encoder_counts.max(1)));
        // Speed from encoder counts over one period, lightly filtered as a drive does.
        let raw_speed = self.last_motor_angle_q.map_or(0.0, |last| (motor_q - last) / period_s);
        self.last_motor_angle_q = Some(motor_q);
        self.speed_filtered += 0.25 * (raw_speed - self.speed_filtered);
        let cam_q = quantise(b.cam_angle_rad, TAU / f64::from(p.cam_encoder_counts.max(1)));
        let e = self.errors;
        let measured_a = e.current_gain * b.motor.current_a + e.current_offset_a;
        let mut current = quantise(measured_a + p.current_noise_a * rng.normal(), p.current_lsb_a);
        let (winding_c, gear_c) = self.temperatures_c(b, period_s);
        let mut speed = self.speed_filtered;
        let mut cam = cam_q;
        if let Some((channel, value)) = self.stuck {
            match channel {
                Channel::Current => current = value,
                Channel::MotorSpeed => speed = value,
                Channel::CamAngle => cam = value,
            }
        }
        let jitter = if p.jitter_ns > 0 {
            ((rng.uniform() * 2.0 - 1.0) * p.jitter_ns as f64) as i64
        } else {
            0
        };
        let sample = Sample {
            seq,
            t_ns: t_ns + jitter,
            terminal_voltage_v: quantise(b.voltage_v + p.voltage_noise_v * rng.normal(), p.voltage_lsb_v) as f32,
            current_a: current as f32,
            motor_speed_rad_s: speed as f32,
            motor_angle_rad: motor_q,
            cam_angle_rad: cam as f32,
            motor_temperature_c: quantise(winding_c + p.temperature_noise_k * rng.normal(), p.temperature_lsb_k) as f32,
            gearhead_temperature_c: quantise(gear_c + p.temperature_noise_k * rng.normal(), p.temperature_lsb_k) as f32,
            supply_voltage_v: quantise(supply_v + p.voltage_noise_v * rng.normal(), p.voltage_lsb_v).max(0.0) as f32,
            drive_status,
        };
        self.last = Some(sample);
        sample
    }

    /// The value a stuck channel freezes at: the last measured one.
    pub fn current_value(sample: &Sample, channel: Channel) -> f64 {
        match channel {
            Channel::Current => f64::from(sample.current_a),
            Channel::MotorSpeed => f64::from(sample.motor_speed_rad_s),
            Channel::CamAngle => f64::from(sample.cam_angle_rad),
        }
    }
}

impl Default for BearerSensors {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::quantise;

    #[test]
    fn quantise_rounds_half_away_from_zero_like_round() {
        for x in [
            0.0,
            0.004,
            0.005,
            0.0051,
            -0.005,
            -0.0049,
            1.234_567,
            -47.995,
            48.0,
            1e6 + 0.005,
        ] {
            let want = (x / 0.01_f64).round() * 0.01;
            assert_eq!(quantise(x, 0.01), want, "{x}");
        }
        assert_eq!(quantise(1.234, 0.0), 1.234);
    }
}
