//! A bearer's condition: how the real one differs from its design. Wear and faults
//! (friction, backlash, winding resistance, an obstruction) and effects the
//! twin's model leaves out (commutation torque ripple). The emulator sets these;
//! the estimator of a twin tries to recover them.

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, in_range, non_negative};
use crate::switch::Bearer;

/// Something in the way of the hopper near one cam angle (ballast, a fallen
/// object, ice): a resisting torque over a window of cam travel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstruction {
    /// Centre of the window, rad of cam angle.
    pub at_rad: f64,
    /// Full width of the window, rad.
    pub width_rad: f64,
    /// Peak resisting torque at the cam, N·m.
    pub torque_nm: f64,
}

/// Speed below which the obstruction's resistance is regularised, rad/s at the cam.
const OBSTRUCTION_SPEED_RAD_S: f64 = 0.05;

/// Electrical cycles of torque ripple per motor revolution (4 pole pairs, 6-step).
const RIPPLE_PER_REV: f64 = 24.0;

/// The ranges `Condition::validate` allows its factors, (lowest, highest): a
/// twin's estimates are held to them before they are applied.
pub const FRICTION_FACTOR_RANGE: (f64, f64) = (0.1, 100.0);
pub const RESISTANCE_FACTOR_RANGE: (f64, f64) = (0.5, 10.0);
pub const MOTOR_CONSTANT_FACTOR_RANGE: (f64, f64) = (0.5, 2.0);

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Condition {
    /// Multiplies the viscous friction of cams, rack and gearhead (1: as designed).
    pub friction_factor: f64,
    /// Added to the linkage backlash, m.
    pub extra_backlash_m: f64,
    /// Multiplies the winding resistance (1: as designed).
    pub resistance_factor: f64,
    pub obstruction: Option<Obstruction>,
    /// Commutation torque ripple, a fraction of the motor torque.
    pub torque_ripple_fraction: f64,
    /// Multiplies the rail's static load on the bearer's cam (1: as designed):
    /// something binding on the slide chairs near it, or a support packed stiffer,
    /// makes the rail resist the hopper more there.
    pub rail_load_factor: f64,
    /// Multiplies the motor's torque constant and back-emf constant together (1:
    /// the datasheet's; real motors carry ±5-10 %, K_t = K_e in SI).
    pub motor_constant_factor: f64,
}

impl Default for Condition {
    fn default() -> Self {
        Self {
            friction_factor: 1.0,
            extra_backlash_m: 0.0,
            resistance_factor: 1.0,
            obstruction: None,
            torque_ripple_fraction: 0.0,
            rail_load_factor: 1.0,
            motor_constant_factor: 1.0,
        }
    }
}

impl Condition {
    pub fn validate(&self) -> Result<(), ParamError> {
        let ((f0, f1), (r0, r1), (k0, k1)) = (
            FRICTION_FACTOR_RANGE,
            RESISTANCE_FACTOR_RANGE,
            MOTOR_CONSTANT_FACTOR_RANGE,
        );
        in_range("friction_factor", self.friction_factor, f0, f1)?;
        in_range("extra_backlash_m", self.extra_backlash_m, 0.0, 0.02)?;
        in_range("resistance_factor", self.resistance_factor, r0, r1)?;
        in_range("torque_ripple_fraction", self.torque_ripple_fraction, 0.0, 0.5)?;
        in_range("rail_load_factor", self.rail_load_factor, 0.1, 20.0)?;
        in_range("motor_constant_factor", self.motor_constant_factor, k0, k1)?;
        if let Some(o) = &self.obstruction {
            in_range("obstruction.at_rad", o.at_rad, 0.0, std::f64::consts::PI)?;
            in_range("obstruction.width_rad", o.width_rad, 1e-3, std::f64::consts::PI)?;
            non_negative("obstruction.torque_nm", o.torque_nm)?;
        }
        Ok(())
    }

    /// The bearer as it is: its design `base` with this condition applied, its
    /// grease at `gear_temperature_c`.
    pub fn apply(&self, base: &Bearer, gear_temperature_c: f64) -> Bearer {
        let (mut motor, mut gear, mut linkage, mut cam) = (
            base.motor.clone(),
            base.gearhead.clone(),
            base.linkage.clone(),
            base.cam.clone(),
        );
        motor.resistance_ohm_20c *= self.resistance_factor;
        motor.torque_constant_nm_per_a *= self.motor_constant_factor;
        motor.back_emf_v_s_per_rad *= self.motor_constant_factor;
        let friction = self.friction_factor * base.gearhead.friction_temperature_factor(gear_temperature_c);
        gear.viscous_damping_nm_s_per_rad *= friction;
        linkage.rack_friction_n_s_per_m *= friction;
        cam.friction_nm_s_per_rad *= friction;
        linkage.backlash_m += self.extra_backlash_m;
        Bearer::new(base.position_m, motor, gear, linkage, cam)
    }

    /// Torque the obstruction puts on the cam (opposing its motion), N·m.
    pub fn obstruction_torque_nm(&self, cam_angle_rad: f64, cam_speed_rad_s: f64) -> f64 {
        let Some(o) = &self.obstruction else { return 0.0 };
        let x = (cam_angle_rad - o.at_rad) / (0.5 * o.width_rad);
        if x.abs() >= 1.0 {
            return 0.0;
        }
        let bump = 0.5 * (1.0 + (std::f64::consts::PI * x).cos()); // smooth in and out
        -o.torque_nm * bump * (cam_speed_rad_s / OBSTRUCTION_SPEED_RAD_S).tanh()
    }

    /// Ripple torque on the rotor for a motor torque and rotor angle, N·m.
    pub fn ripple_nm(&self, motor_torque_nm: f64, motor_angle_rad: f64) -> f64 {
        if self.torque_ripple_fraction == 0.0 {
            return 0.0; // the common case, without its sine
        }
        self.torque_ripple_fraction * motor_torque_nm * (RIPPLE_PER_REV * motor_angle_rad).sin()
    }
}
