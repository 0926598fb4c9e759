//! Motor shaft and planetary gearhead, paper eq. (5)-(8), with efficiency.
//!
//! - shaft (5): `T_s = c_s (ω_m - ω_gi) + k_s ∫(ω_m - ω_gi) dt` (the paper's
//!   `ω_g` in the integral is the gearhead input speed, see physics notes)
//! - gearhead (6): `T_s - e T_ma / n = J_g dω_gi/dt + B_g ω_gi`
//! - ratio (7): `ω_go = ω_gi / n` (a reduction; the paper prints the inverse)
//! - temperature (8): `C_g dτ_g/dt = P_loss - K_g (τ_g - τ_ambient)`
//!
//! The paper names efficiency but leaves it out of (6). Here the torque the
//! output demands from the input is `e T_ma / n` with `e = 1/η` while the motor
//! drives the load and `e = η` while the load back-drives the motor, so the
//! gear always loses `|T_ma ω_go| (1 - η)`-like power and never creates it.
//! Gear damping `B_g` acts at the input speed (the paper's `ω_go/n` is not a speed
//! the gearhead has).

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, in_range, non_negative, positive};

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
}

impl GearheadParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        in_range("ratio", self.ratio, 1.0, 10_000.0)?;
        in_range("efficiency", self.efficiency, 0.05, 1.0)?;
        positive("input_inertia_kg_m2", self.input_inertia_kg_m2)?;
        non_negative("viscous_damping_nm_s_per_rad", self.viscous_damping_nm_s_per_rad)?;
        positive("shaft_stiffness_nm_per_rad", self.shaft_stiffness_nm_per_rad)?;
        non_negative("shaft_damping_nm_s_per_rad", self.shaft_damping_nm_s_per_rad)?;
        positive("heat_capacity_j_per_k", self.heat_capacity_j_per_k)?;
        positive("heat_dissipation_w_per_k", self.heat_dissipation_w_per_k)?;
        Ok(())
    }

    /// Eq. (5) with the integral written as the shaft twist `φ = θ_m - θ_gi`.
    pub fn shaft_torque_nm(&self, twist_rad: f64, twist_rate_rad_s: f64) -> f64 {
        self.shaft_stiffness_nm_per_rad * twist_rad + self.shaft_damping_nm_s_per_rad * twist_rate_rad_s
    }

    /// The factor `e` of eq. (6): `1/η` when the output power `T_ma ω_go` is
    /// positive (motor drives load), `η` when the load drives the motor.
    pub fn efficiency_factor(&self, output_power_w: f64) -> f64 {
        if output_power_w >= 0.0 {
            1.0 / self.efficiency
        } else {
            self.efficiency
        }
    }

    /// Output torque a given output torque demand needs at the motor side,
    /// quasi-statically: `e T_out / n`, N·m.
    pub fn input_torque_nm(&self, output_torque_nm: f64, output_speed_sign: f64) -> f64 {
        let e = self.efficiency_factor(output_torque_nm * output_speed_sign);
        e * output_torque_nm / self.ratio
    }

    /// Eq. (8): rate of change of gearhead temperature, K/s.
    pub fn temperature_rate_k_s(&self, loss_w: f64, temperature_c: f64, ambient_c: f64) -> f64 {
        (loss_w - self.heat_dissipation_w_per_k * (temperature_c - ambient_c)) / self.heat_capacity_j_per_k
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GearheadState {
    /// Gearhead input angle `θ_gi`; the shaft twist is `θ_m - θ_gi`.
    pub input_angle_rad: f64,
    pub input_speed_rad_s: f64,
    pub temperature_c: f64,
}
