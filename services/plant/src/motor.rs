//! BLDC motor, paper eq. (1)-(4).
//!
//! Commutation is assumed ideal (balanced phases, handled by the drive), so the
//! motor is a DC machine seen from its terminals:
//!
//! - armature (1): `V_a = R_a(τ) I_a + K_v ω_m + L_a dI_a/dt`
//! - torque (2): `T_m = K_t I_a`
//! - rotor (3): `T_m - T_s = J_m dω_m/dt + B_m ω_m` (the paper's `T_g` is the shaft torque)
//! - winding temperature (4): `C_m dτ_m/dt = I_a² R_a(τ) - K_h (τ_m - τ_ambient)`
//!
//! Eq. (4) is written about ambient: the paper's `K_h τ_m` only makes sense with
//! `τ_m` a rise above ambient. Resistance follows copper,
//! `R(τ) = R_20 (1 + α (τ - 20 °C))`, so a hot motor draws less stall current and
//! has less torque available at a given supply voltage.

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, Unit, plausible, slip_hint};
use crate::units::{COPPER_ALPHA_PER_K, REFERENCE_TEMPERATURE_C};

/// The hottest a winding may run, °C. Assumed (the paper gives no insulation
/// class): class H, 180 °C (IEC 60085), the highest of an industrial motor's
/// usual classes; past it the insulation fails within hours, and the copper's
/// resistance law (linear from 20 °C) is no longer the motor's.
pub const WINDING_LIMIT_C: f64 = 180.0;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Terminal (line-to-line equivalent) resistance at 20 °C, Ω.
    pub resistance_ohm_20c: f64,
    /// Temperature coefficient of the winding resistance, 1/K (copper: 0.00393).
    #[serde(default = "copper_alpha")]
    pub resistance_alpha_per_k: f64,
    /// Armature inductance, H.
    pub inductance_h: f64,
    /// Torque constant `K_t`, N·m/A.
    pub torque_constant_nm_per_a: f64,
    /// Back-emf constant `K_v`, V·s/rad. Equal to `K_t` in SI for an ideal machine.
    pub back_emf_v_s_per_rad: f64,
    /// Rotor inertia `J_m`, kg·m².
    pub rotor_inertia_kg_m2: f64,
    /// Viscous friction `B_m`, N·m·s/rad.
    pub viscous_friction_nm_s_per_rad: f64,
    /// Heat capacity `C_m`, J/K.
    pub heat_capacity_j_per_k: f64,
    /// Heat dissipation `K_h`, W/K.
    pub heat_dissipation_w_per_k: f64,
}

fn copper_alpha() -> f64 {
    COPPER_ALPHA_PER_K
}

impl MotorParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        // Plausible for a point actuator's motor, from a lab bench drive to a
        // mainline machine, wide enough for any datasheet and far from absurd.
        plausible("resistance_ohm_20c", self.resistance_ohm_20c, 1e-3, 100.0, Unit::Ohm)?;
        plausible(
            "resistance_alpha_per_k",
            self.resistance_alpha_per_k,
            0.0,
            0.01,
            Unit::PerKelvin,
        )?;
        plausible("inductance_h", self.inductance_h, 1e-6, 1.0, Unit::Henry)?;
        plausible(
            "torque_constant_nm_per_a",
            self.torque_constant_nm_per_a,
            1e-3,
            10.0,
            Unit::NewtonMetrePerAmpere,
        )?;
        plausible(
            "back_emf_v_s_per_rad",
            self.back_emf_v_s_per_rad,
            1e-3,
            10.0,
            Unit::VoltSecondPerRadian,
        )?;
        plausible(
            "rotor_inertia_kg_m2",
            self.rotor_inertia_kg_m2,
            1e-7,
            1.0,
            Unit::KilogramSquareMetre,
        )?;
        plausible(
            "viscous_friction_nm_s_per_rad",
            self.viscous_friction_nm_s_per_rad,
            0.0,
            1.0,
            Unit::Other,
        )?;
        crate::thermal::validate(self.heat_capacity_j_per_k, self.heat_dissipation_w_per_k)?;
        // Each plausible alone, together L and R give the armature's time
        // constant, which for a point motor's winding is tens of µs to tens of ms
        // (assumed range: 10 µs to 0.1 s; the presets' are 2.7 and 7.5 ms): an
        // inductance in mH typed as H lands in its own range but not here.
        let (lo_s, hi_s) = (1e-5, 0.1);
        let tau_s = self.inductance_h / self.resistance_ohm_20c;
        if !(lo_s..=hi_s).contains(&tau_s) {
            let r = self.resistance_ohm_20c;
            return Err(ParamError::new(
                "inductance_h",
                format!(
                    "{} H on {r} Ω (resistance_ohm_20c) is an armature time constant L/R of {tau_s:.3e} s, outside the [{lo_s}, {hi_s}] s a point motor's winding has{}",
                    self.inductance_h,
                    slip_hint(self.inductance_h, lo_s * r, hi_s * r, Unit::Henry)
                ),
            ));
        }
        // Energy conversion makes them one constant in SI; a datasheet's rounding
        // or a torque deficit from stray losses parts them by a few percent, more
        // is a unit slip (V/krpm, or line-to-line against phase values: √3).
        let ratio = self.torque_constant_nm_per_a / self.back_emf_v_s_per_rad;
        if !(0.9..=1.1).contains(&ratio) {
            return Err(ParamError::new(
                "torque_constant_nm_per_a",
                format!(
                    "K_t = {} N·m/A is {ratio:.3} x K_e = {} V·s/rad: in SI they are equal for a motor (within 10 % for a real one); check the units of both",
                    self.torque_constant_nm_per_a, self.back_emf_v_s_per_rad
                ),
            ));
        }
        Ok(())
    }

    /// Winding resistance at `temperature_c`, Ω. Clamped at a tenth of `R_20` so
    /// an absurd temperature cannot make it zero or negative.
    pub fn resistance_ohm(&self, temperature_c: f64) -> f64 {
        let factor = 1.0 + self.resistance_alpha_per_k * (temperature_c - REFERENCE_TEMPERATURE_C);
        self.resistance_ohm_20c * factor.max(0.1)
    }

    /// Eq. (1) over a backward-Euler step of `h` from the current `current0_a`, as
    /// the row `a_i I + a_ω ω_m = b` in the step's end current and speed. An open
    /// circuit (`voltage_v` is `None`: bridge off) holds the current at zero.
    pub fn armature_over_step(
        &self,
        current0_a: f64,
        voltage_v: Option<f64>,
        resistance_ohm: f64,
        h: f64,
    ) -> (f64, f64, f64) {
        match voltage_v {
            Some(v) => {
                let l_h = self.inductance_h / h;
                (l_h + resistance_ohm, self.back_emf_v_s_per_rad, l_h * current0_a + v)
            }
            None => (1.0, 0.0, 0.0),
        }
    }

    /// Eq. (2).
    pub fn torque_nm(&self, current_a: f64) -> f64 {
        self.torque_constant_nm_per_a * current_a
    }

    /// Closed form of eq. (1)-(3) at rest: stall current `V / R(τ)`, A.
    pub fn stall_current_a(&self, voltage_v: f64, temperature_c: f64) -> f64 {
        voltage_v / self.resistance_ohm(temperature_c)
    }

    /// Closed form of eq. (1)-(3) in steady state against a constant load torque:
    /// `ω = (K_t V - R T_load) / (K_t K_v + R B_m)`, rad/s.
    pub fn steady_speed_rad_s(&self, voltage_v: f64, load_nm: f64, temperature_c: f64) -> f64 {
        let r = self.resistance_ohm(temperature_c);
        let kt = self.torque_constant_nm_per_a;
        (kt * voltage_v - r * load_nm) / (kt * self.back_emf_v_s_per_rad + r * self.viscous_friction_nm_s_per_rad)
    }

    /// Eq. (4): rate of change of winding temperature, K/s.
    pub fn temperature_rate_k_s(&self, current_a: f64, temperature_c: f64, ambient_c: f64) -> f64 {
        let copper_w = current_a * current_a * self.resistance_ohm(temperature_c);
        crate::thermal::rate_k_s(
            copper_w,
            temperature_c,
            ambient_c,
            self.heat_capacity_j_per_k,
            self.heat_dissipation_w_per_k,
        )
    }
}

/// Motor state. The rotor angle is the motor encoder's angle.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MotorState {
    pub current_a: f64,
    pub angle_rad: f64,
    pub speed_rad_s: f64,
    pub temperature_c: f64,
}
