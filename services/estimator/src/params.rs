//! Noise levels and rates the estimator assumes. None is in the paper; each is
//! derived from the sensor characteristics of a typical servo drive (the
//! emulator's defaults) or from how fast wear can plausibly change, and checked by
//! the filters' normalised innovation squared on healthy telemetry (about 1).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorParams {
    /// Half-width of the central-difference window, samples (10: 20 ms at 1 kHz,
    /// short beside a 2 s throw, long enough that encoder quantisation (1.5 mrad)
    /// puts under 30 rad/s² of noise on the acceleration).
    pub half_window: usize,
    /// Armature equation error (1 σ), V: terminal voltage noise 0.2 V with the
    /// back-emf of the window's speed error (checked: NIS about 1 on healthy throws).
    pub electrical_noise_v: f64,
    /// Drivetrain equation error (1 σ), N·m at the motor: what is left of the
    /// commutation ripple (2% of the motor torque at ~560 Hz, mostly averaged out by
    /// the window) and acceleration noise (checked: NIS about 1 on healthy throws).
    pub mechanical_noise_nm: f64,
    /// Random walk of the resistance, friction and rail-load factors, per second of
    /// driving (wear follows use, not the calendar): about 0.01, 0.03 and 0.02 of
    /// drift allowed per throw.
    pub resistance_q_per_s: f64,
    pub friction_q_per_s: f64,
    pub load_q_per_s: f64,
    /// Random walk of the motor-constant factor per second of driving: magnets
    /// age slowly (0.001 per throw allowed).
    pub motor_constant_q_per_s: f64,
    /// Random walk of the flank gap (backlash) per throw, m² (0.05 mm per throw).
    pub flank_gap_var_per_throw_m2: f64,
    /// Updates whose NIS exceeds this are refused as outliers (χ²₁ beyond 5 σ).
    pub gate_nis: f64,
    /// Below this current the armature equation carries little information, A.
    pub min_current_a: f64,
    /// Below this motor speed the drivetrain equation is left out: the gearhead's
    /// loss law is regularised there, rad/s.
    pub min_motor_speed_rad_s: f64,
    /// State correction, per channel: the model's error per step (1 σ) and the
    /// sensor's noise (1 σ). Sensors: current 0.05 A noise; speed from a 4096-count
    /// encoder (0.3 rad/s after the drive's filter); cam angle from a 16384-count
    /// encoder (0.11 mrad rms quantisation). Model errors: what unmodelled ripple
    /// and noise on the measured voltage do to one step.
    pub current_model_noise_a: f64,
    pub current_sensor_noise_a: f64,
    pub speed_model_noise_rad_s: f64,
    pub speed_sensor_noise_rad_s: f64,
    pub cam_model_noise_rad: f64,
    pub cam_sensor_noise_rad: f64,
}

impl Default for EstimatorParams {
    fn default() -> Self {
        Self {
            half_window: 10,
            electrical_noise_v: 0.23,
            mechanical_noise_nm: 0.07,
            resistance_q_per_s: 5e-5,
            friction_q_per_s: 5e-4,
            load_q_per_s: 2e-4,
            motor_constant_q_per_s: 5e-7,
            flank_gap_var_per_throw_m2: 2.5e-9,
            gate_nis: 25.0,
            min_current_a: 2.0,
            min_motor_speed_rad_s: 10.0,
            current_model_noise_a: 0.3,
            current_sensor_noise_a: 0.05,
            speed_model_noise_rad_s: 0.5,
            speed_sensor_noise_rad_s: 0.3,
            cam_model_noise_rad: 2e-4,
            cam_sensor_noise_rad: 1.1e-4,
        }
    }
}
