//! Motor shaft and planetary gearhead, paper eq. (5)-(8), with efficiency.
//!
//! - shaft (5): `T_s = c_s (ω_m - ω_gi) + k_s ∫(ω_m - ω_gi) dt` (the paper's
//!   `ω_g` in the integral is the gearhead input speed, see physics notes)
//! - gearhead (6): `T_s - T_ma / n - T_loss = J_g dω_gi/dt + B_g ω_gi`
//! - ratio (7): `ω_go = ω_gi / n` (a reduction; the paper prints the inverse)
//! - temperature (8): `C_g dτ_g/dt = P_loss - K_g (τ_g - τ_ambient)`
//!
//! The paper names efficiency but leaves it out of (6). Here the torque the
//! output demands from the input is `e T_ma / n` with `e = 1/η` while the motor
//! drives the load and `e = η` while the load back-drives the motor. Written as a
//! loss torque opposing the input speed (load-dependent Coulomb friction, as in
//! Modelica's `LossyGear`), regularised near zero speed, it never creates power.
//! Gear damping `B_g` acts at the input speed (the paper's `ω_go/n` is not a speed
//! the gearhead has).

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, Unit, plausible};
use crate::units::REFERENCE_TEMPERATURE_C;

/// Input speed below which the efficiency loss is regularised (made linear in
/// speed), rad/s. Small beside a throw's ~150 rad/s; it lets the implicit step
/// treat a stalled or reversing gearhead like stiff friction instead of chattering.
pub const LOSS_REGULARISATION_RAD_S: f64 = 0.5;

/// Which piece of the regularised loss law a speed lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LossBand {
    Negative,
    LowNegative,
    LowPositive,
    Positive,
}

impl LossBand {
    pub fn of(input_speed_rad_s: f64) -> Self {
        let w0 = LOSS_REGULARISATION_RAD_S;
        if input_speed_rad_s <= -w0 {
            LossBand::Negative
        } else if input_speed_rad_s < 0.0 {
            LossBand::LowNegative
        } else if input_speed_rad_s < w0 {
            LossBand::LowPositive
        } else {
            LossBand::Positive
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearheadParams {
    /// Reduction ratio `n` (input speed / output speed).
    pub ratio: f64,
    /// Mechanical efficiency `η` in (0, 1], the same both ways.
    pub efficiency: f64,
    /// Inertia at the input `J_g`, kg·m².
    pub input_inertia_kg_m2: f64,
    /// Viscous damping at the input `B_g`, N·m·s/rad.
    pub viscous_damping_nm_s_per_rad: f64,
    /// Motor-to-gearhead shaft stiffness `k_s`, N·m/rad.
    pub shaft_stiffness_nm_per_rad: f64,
    /// Shaft damping `c_s`, N·m·s/rad.
    pub shaft_damping_nm_s_per_rad: f64,
    /// Heat capacity `C_g`, J/K.
    pub heat_capacity_j_per_k: f64,
    /// Heat dissipation `K_g`, W/K.
    pub heat_dissipation_w_per_k: f64,
    /// Temperature coefficient `k` of the bearer's grease: the viscous friction of
    /// gearhead, rack and cams is multiplied by `exp(−k (T_g − 20 °C))` at the
    /// gearhead temperature `T_g`, 1/K (0: none). Lubricant viscosity falls
    /// roughly exponentially with temperature (Andrade/Vogel).
    #[serde(default)]
    pub friction_temperature_coeff_per_k: f64,
}

impl GearheadParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        plausible("ratio", self.ratio, 1.0, 10_000.0, Unit::Ratio)?;
        plausible("efficiency", self.efficiency, 0.05, 1.0, Unit::Fraction)?;
        plausible(
            "friction_temperature_coeff_per_k",
            self.friction_temperature_coeff_per_k,
            0.0,
            0.1,
            Unit::PerKelvin,
        )?;
        plausible(
            "input_inertia_kg_m2",
            self.input_inertia_kg_m2,
            1e-8,
            1.0,
            Unit::KilogramSquareMetre,
        )?;
        plausible(
            "viscous_damping_nm_s_per_rad",
            self.viscous_damping_nm_s_per_rad,
            0.0,
            10.0,
            Unit::Other,
        )?;
        plausible(
            "shaft_stiffness_nm_per_rad",
            self.shaft_stiffness_nm_per_rad,
            1.0,
            1e9,
            Unit::Other,
        )?;
        plausible(
            "shaft_damping_nm_s_per_rad",
            self.shaft_damping_nm_s_per_rad,
            0.0,
            1e4,
            Unit::Other,
        )?;
        crate::thermal::validate(self.heat_capacity_j_per_k, self.heat_dissipation_w_per_k)?;
        Ok(())
    }

    /// Eq. (5) with the integral written as the shaft twist `φ = θ_m - θ_gi`.
    pub fn shaft_torque_nm(&self, twist_rad: f64, twist_rate_rad_s: f64) -> f64 {
        let (t0, k) = self.shaft_over_step(twist_rad, 0.0);
        t0 + k * twist_rate_rad_s
    }

    /// Eq. (5) over a backward-Euler step of `h` from the twist at its start: the
    /// shaft torque at the step's end is `t0 + k φ'` in the end's twist rate,
    /// N·m and N·m·s/rad.
    pub fn shaft_over_step(&self, twist_rad: f64, h: f64) -> (f64, f64) {
        let ks = self.shaft_stiffness_nm_per_rad;
        (ks * twist_rad, ks * h + self.shaft_damping_nm_s_per_rad)
    }

    /// The factor `e` for a steady motion: `1/η` if the motor drives the load
    /// (`driving_power` > 0), else `η`.
    pub fn steady_efficiency_factor(&self, driving_power: f64) -> f64 {
        if driving_power >= 0.0 {
            1.0 / self.efficiency
        } else {
            self.efficiency
        }
    }

    /// The efficiency loss as a torque at the input, `a + b ω_gi` on `band`, for an
    /// output demand `demand_nm` (the output torque referred to the input, `T_ma/n`).
    /// It opposes the motion, so it never creates power: `(1/η - 1)|T|` when the
    /// motor drives the load, `(1 - η)|T|` when the load drives the motor (eq. (6)
    /// with `e = 1/η` or `η`).
    pub fn loss_torque_nm(&self, demand_nm: f64, band: LossBand) -> (f64, f64) {
        let motoring = (1.0 / self.efficiency - 1.0) * demand_nm.abs();
        let driven = (1.0 - self.efficiency) * demand_nm.abs();
        let (pos, neg) = if demand_nm >= 0.0 {
            (motoring, driven)
        } else {
            (driven, motoring)
        };
        let w0 = LOSS_REGULARISATION_RAD_S;
        match band {
            LossBand::Positive => (pos, 0.0),
            LossBand::LowPositive => (0.0, pos / w0),
            LossBand::LowNegative => (0.0, neg / w0),
            LossBand::Negative => (-neg, 0.0),
        }
    }

    /// What the grease does to the viscous friction at `temperature_c`: a factor.
    pub fn friction_temperature_factor(&self, temperature_c: f64) -> f64 {
        (-self.friction_temperature_coeff_per_k * (temperature_c - REFERENCE_TEMPERATURE_C)).exp()
    }

    /// Eq. (8): rate of change of gearhead temperature, K/s.
    pub fn temperature_rate_k_s(&self, loss_w: f64, temperature_c: f64, ambient_c: f64) -> f64 {
        crate::thermal::rate_k_s(
            loss_w,
            temperature_c,
            ambient_c,
            self.heat_capacity_j_per_k,
            self.heat_dissipation_w_per_k,
        )
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GearheadState {
    /// Gearhead input angle `θ_gi`; the shaft twist is `θ_m - θ_gi`.
    pub input_angle_rad: f64,
    pub input_speed_rad_s: f64,
    pub temperature_c: f64,
}
