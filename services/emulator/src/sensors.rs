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

/// A resolution and its reciprocal: `x` to the nearest multiple of `lsb`, half
/// away from zero, by a multiply and a cast (a divide and libm's `round` cost
/// tens of cycles each, and a sample quantises seven values). At an exact half
/// the product may round to either neighbour, which no sensor could tell.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Quantiser {
    lsb: f64,
    per_lsb: f64,
}

impl Quantiser {
    fn new(lsb: f64) -> Self {
        let lsb = if lsb > 0.0 { lsb } else { 0.0 };
        Self {
            lsb,
            per_lsb: if lsb > 0.0 { 1.0 / lsb } else { 0.0 },
        }
    }

    fn of(self, x: f64) -> f64 {
        if self.lsb > 0.0 {
            let q = x * self.per_lsb;
            // Far below 2^63 counts for every value a sensor reads.
            (q + 0.5f64.copysign(q)) as i64 as f64 * self.lsb
        } else {
            x
        }
    }
}

/// `SensorParams` and the sample period as the per-sample path uses them,
/// worked out once per switch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorScales {
    current: Quantiser,
    voltage: Quantiser,
    temperature: Quantiser,
    motor_encoder: Quantiser,
    cam_encoder: Quantiser,
    current_noise_a: f64,
    voltage_noise_v: f64,
    temperature_noise_k: f64,
    jitter_ns: f64,
    per_period_s: f64,
}

impl SensorScales {
    pub fn new(p: &SensorParams, period_s: f64) -> Self {
        Self {
            current: Quantiser::new(p.current_lsb_a),
            voltage: Quantiser::new(p.voltage_lsb_v),
            temperature: Quantiser::new(p.temperature_lsb_k),
            motor_encoder: Quantiser::new(TAU / f64::from(p.motor_encoder_counts.max(1))),
            cam_encoder: Quantiser::new(TAU / f64::from(p.cam_encoder_counts.max(1))),
            current_noise_a: p.current_noise_a,
            voltage_noise_v: p.voltage_noise_v,
            temperature_noise_k: p.temperature_noise_k,
            jitter_ns: p.jitter_ns.max(0) as f64,
            per_period_s: 1.0 / period_s,
        }
    }
}

/// A channel a stuck-sensor fault can freeze (its index in a reading of the three).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    Current = 0,
    MotorSpeed = 1,
    CamAngle = 2,
}

/// One bearer's sensors, with the memory they need (last encoder count, stuck value).
#[derive(Debug, Clone)]
pub struct BearerSensors {
    last_motor_angle_q: Option<f64>,
    speed_filtered: f64,
    pub stuck: Option<(Channel, f64)>,
    /// The last values measured of the channels that can stick (a stuck
    /// channel freezes at its value).
    last: Option<[f64; 3]>,
    /// This sensor set's own errors (gain, offset, lag).
    errors: BearerSensorErrors,
    /// The temperature lag's weight of a new reading, one period over the lag
    /// (1: no lag).
    lag_gain: f64,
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
            lag_gain: 1.0,
            lagged_c: None,
        }
    }

    /// The model re-seated the motor on its cam (a repaired bearer rejoining:
    /// `SwitchSim::set_working`), a jump the real encoder never makes: its next
    /// count starts the speed afresh instead of reading the jump as a speed.
    pub fn motor_reseated(&mut self) {
        self.last_motor_angle_q = None;
    }

    /// Give the sensors their own errors, sampled every `period_s`.
    pub fn set_errors(&mut self, errors: BearerSensorErrors, period_s: f64) {
        let lag = errors.temperature_lag_s;
        self.lag_gain = if lag > 0.0 { (period_s / lag).min(1.0) } else { 1.0 };
        self.errors = errors;
    }

    /// The temperatures the sensors read: the true ones through a first-order lag.
    fn temperatures_c(&mut self, b: &BearerState) -> (f64, f64) {
        let truth = (b.motor.temperature_c, b.gear.temperature_c);
        let a = self.lag_gain;
        let read = match self.lagged_c {
            Some((m, g)) => (m + a * (truth.0 - m), g + a * (truth.1 - g)),
            None => truth,
        };
        self.lagged_c = Some(read);
        read
    }

    /// Measure `b` at `t_ns`.
    #[allow(clippy::too_many_arguments)]
    pub fn measure(
        &mut self,
        p: &SensorScales,
        rng: &mut Rng,
        b: &BearerState,
        seq: u64,
        t_ns: i64,
        supply_v: f64,
        drive_status: DriveStatus,
    ) -> Sample {
        let motor_q = p.motor_encoder.of(b.motor.angle_rad);
        // Speed from encoder counts over one period, lightly filtered as a drive does.
        let raw_speed = self
            .last_motor_angle_q
            .map_or(0.0, |last| (motor_q - last) * p.per_period_s);
        self.last_motor_angle_q = Some(motor_q);
        self.speed_filtered += 0.25 * (raw_speed - self.speed_filtered);
        let e = self.errors;
        let measured_a = e.current_gain * b.motor.current_a + e.current_offset_a;
        let mut read = [
            p.current.of(measured_a + p.current_noise_a * rng.normal()),
            self.speed_filtered,
            p.cam_encoder.of(b.cam_angle_rad),
        ];
        if let Some((channel, value)) = self.stuck {
            read[channel as usize] = value;
        }
        self.last = Some(read);
        let [current, speed, cam] = read;
        let (winding_c, gear_c) = self.temperatures_c(b);
        let jitter = if p.jitter_ns > 0.0 {
            ((rng.uniform() * 2.0 - 1.0) * p.jitter_ns) as i64
        } else {
            0
        };
        let (v, t) = (p.voltage_noise_v, p.temperature_noise_k);
        Sample {
            seq,
            t_ns: t_ns + jitter,
            terminal_voltage_v: p.voltage.of(b.voltage_v + v * rng.normal()) as f32,
            current_a: current as f32,
            motor_speed_rad_s: speed as f32,
            motor_angle_rad: motor_q,
            cam_angle_rad: cam as f32,
            motor_temperature_c: p.temperature.of(winding_c + t * rng.normal()) as f32,
            gearhead_temperature_c: p.temperature.of(gear_c + t * rng.normal()) as f32,
            supply_voltage_v: p.voltage.of(supply_v + v * rng.normal()).max(0.0) as f32,
            drive_status,
        }
    }

    /// The value a channel freezes at when it sticks now: the last one measured.
    pub fn last_value(&self, channel: Channel) -> f64 {
        self.last.map_or(0.0, |read| read[channel as usize])
    }
}

impl Default for BearerSensors {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::Quantiser;

    #[test]
    fn quantiser_rounds_to_the_nearest_step_like_round() {
        let q = Quantiser::new(0.01);
        for x in [
            0.0,
            0.004,
            0.0051,
            -0.0049,
            1.234_567,
            -47.9951,
            48.0,
            1e6 + 0.0051,
            -3.3333,
        ] {
            let want = (x / 0.01_f64).round() * 0.01;
            assert!((q.of(x) - want).abs() < 1e-9, "{x}: {} against {want}", q.of(x));
        }
        // At an exact half either neighbour will do; never anything further.
        for x in [0.005, -0.005, -47.995] {
            let (lo, hi) = ((x / 0.01_f64).floor() * 0.01, (x / 0.01_f64).ceil() * 0.01);
            let got = q.of(x);
            assert!((got - lo).abs() < 1e-9 || (got - hi).abs() < 1e-9, "{x}: {got}");
        }
        assert_eq!(Quantiser::new(0.0).of(1.234), 1.234);
        assert_eq!(Quantiser::new(-1.0).of(1.234), 1.234);
    }
}
