//! Self-calibration: what a switch's datasheet gets wrong, found from its own
//! healthy throws while the baseline is learnt (and, for the grease's temperature
//! law, from every healthy throw after).
//!
//! The armature filter gives the winding resistance at 20 °C and the motor
//! constant (K_e, with K_t = K_e in SI) per bearer; the drivetrain filter the
//! friction and the rail-load factor. Friction also depends on temperature: the
//! grease's viscosity falls roughly exponentially, so a bearer's friction factor
//! follows `ln f = a − k (T − 20 °C)` at its gearhead temperature `T`. `a` and `k`
//! are a Bayesian linear regression over healthy throws, with the definition's `k`
//! as the prior (σ `PRIOR_SIGMA_PER_K`): a switch seen only at one temperature
//! keeps the prior's uncertainty, and its health widens its friction threshold by
//! what that uncertainty makes of the temperature difference.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// Prior uncertainty of the grease's temperature coefficient, 1/K: greases span
/// about 0.01-0.04 /K of viscous friction near room temperature.
pub const PRIOR_SIGMA_PER_K: f64 = 0.015;
/// Scatter of one throw's ln friction factor about the law: the filter's
/// throw-to-throw wander on healthy throws (σ ≈ 0.03), doubled because
/// consecutive throws' estimates are correlated.
const THROW_SIGMA: f64 = 0.06;
/// Prior on `a` (ln f at 20 °C): wide, the first throws fix it.
const PRIOR_A_SIGMA: f64 = 1.0;

/// A bearer's friction against temperature, in information form.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrictionLaw {
    /// Information matrix and vector over `(a, k)`.
    info: [[f64; 2]; 2],
    vector: [f64; 2],
    pub throws: u32,
    /// Range of gearhead temperatures seen, °C.
    pub temperature_range_c: Option<(f64, f64)>,
}

impl FrictionLaw {
    pub fn new(prior_k_per_k: f64) -> Self {
        let (ia, ik) = (PRIOR_A_SIGMA.powi(-2), PRIOR_SIGMA_PER_K.powi(-2));
        Self {
            info: [[ia, 0.0], [0.0, ik]],
            vector: [0.0, ik * prior_k_per_k],
            throws: 0,
            temperature_range_c: None,
        }
    }

    /// One healthy throw: friction factor `f` at gearhead temperature `t_c`.
    pub fn observe(&mut self, f: f64, t_c: f64) {
        if !(f > 0.0 && f.is_finite() && t_c.is_finite()) {
            return;
        }
        let h = [1.0, -(t_c - 20.0)];
        let w = THROW_SIGMA.powi(-2);
        for i in 0..2 {
            for j in 0..2 {
                self.info[i][j] += w * h[i] * h[j];
            }
            self.vector[i] += w * h[i] * f.ln();
        }
        self.throws += 1;
        self.temperature_range_c = Some(match self.temperature_range_c {
            Some((lo, hi)) => (lo.min(t_c), hi.max(t_c)),
            None => (t_c, t_c),
        });
    }

    fn solve(&self) -> (Vector2<f64>, Matrix2<f64>) {
        let i = Matrix2::new(self.info[0][0], self.info[0][1], self.info[1][0], self.info[1][1]);
        let cov = i.try_inverse().unwrap_or_else(|| Matrix2::from_diagonal_element(1e6));
        (cov * Vector2::new(self.vector[0], self.vector[1]), cov)
    }

    /// The friction factor expected at `t_c` and the σ of its logarithm.
    pub fn expected(&self, t_c: f64) -> (f64, f64) {
        let (x, cov) = self.solve();
        let h = Vector2::new(1.0, -(t_c - 20.0));
        ((h.dot(&x)).exp(), h.dot(&(cov * h)).max(0.0).sqrt())
    }

    /// The temperature coefficient `k`, 1/K, with its σ.
    pub fn coefficient_per_k(&self) -> (f64, f64) {
        let (x, cov) = self.solve();
        (x[1], cov[(1, 1)].max(0.0).sqrt())
    }

    /// The friction factor at 20 °C, with its σ (relative).
    pub fn at_reference(&self) -> (f64, f64) {
        self.expected(20.0)
    }
}

/// What is calibrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Winding resistance at 20 °C, Ω.
    #[serde(rename = "resistance_20c")]
    Resistance20c,
    /// Back-emf constant K_e, V·s/rad.
    BackEmfConstant,
    /// Torque constant K_t, N·m/A (= K_e in SI: calibrated with it).
    TorqueConstant,
    /// Viscous friction of the drivetrain at 20 °C against the definition's, a factor.
    #[serde(rename = "friction_factor_20c")]
    FrictionFactor20c,
    /// The grease's temperature coefficient of friction, 1/K.
    FrictionTemperatureCoeff,
    /// The rail's load on the bearer's cams against the definition's, a factor.
    RailLoadFactor,
    /// The current sensor's offset, A.
    CurrentOffset,
}

impl Quantity {
    pub const ALL: [Self; 7] = [
        Self::Resistance20c,
        Self::BackEmfConstant,
        Self::TorqueConstant,
        Self::FrictionFactor20c,
        Self::FrictionTemperatureCoeff,
        Self::RailLoadFactor,
        Self::CurrentOffset,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Resistance20c => "resistance_20c",
            Self::BackEmfConstant => "back_emf_constant",
            Self::TorqueConstant => "torque_constant",
            Self::FrictionFactor20c => "friction_factor_20c",
            Self::FrictionTemperatureCoeff => "friction_temperature_coeff",
            Self::RailLoadFactor => "rail_load_factor",
            Self::CurrentOffset => "current_offset",
        }
    }

    pub fn unit(self) -> &'static str {
        match self {
            Self::Resistance20c => "ohm",
            Self::BackEmfConstant => "V·s/rad",
            Self::TorqueConstant => "N·m/A",
            Self::FrictionFactor20c | Self::RailLoadFactor => "",
            Self::FrictionTemperatureCoeff => "1/K",
            Self::CurrentOffset => "A",
        }
    }
}

/// One calibrated factor or value as the monitor holds it: relative to the
/// definition for the first six quantities except the temperature coefficient
/// and the offset, which are absolute.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Calibrated {
    pub bearer: repoint_api::BearerNumber,
    pub quantity: Quantity,
    pub value: f64,
    pub sigma: f64,
    /// Throws it rests on.
    pub throws: u32,
    /// For friction's law: the gearhead temperatures those throws were at, °C (a
    /// coefficient from one temperature is its prior, as its σ says).
    pub temperature_range_c: Option<[f64; 2]>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantities_serialise_by_their_names() {
        for q in Quantity::ALL {
            assert_eq!(serde_json::to_value(q).ok(), Some(serde_json::Value::from(q.as_str())));
        }
    }

    #[test]
    fn the_law_recovers_a_coefficient_from_throws_at_different_temperatures() {
        let mut law = FrictionLaw::new(0.02);
        let (k0, s0) = law.coefficient_per_k();
        assert!((k0 - 0.02).abs() < 1e-12 && (s0 - PRIOR_SIGMA_PER_K).abs() < 1e-12);
        // f = 1.3 exp(−0.035 (T − 20)), from −20 to +40 °C.
        for i in 0..200 {
            let t = -20.0 + 60.0 * f64::from(i % 20) / 19.0;
            law.observe(1.3 * (-0.035 * (t - 20.0)).exp(), t);
        }
        let (k, s) = law.coefficient_per_k();
        assert!((k - 0.035).abs() < 1e-3 && s < 1e-3, "{k} ± {s}");
        let (f20, _) = law.at_reference();
        assert!((f20 - 1.3).abs() < 0.01, "{f20}");
    }

    #[test]
    fn at_one_temperature_the_coefficient_keeps_its_prior_and_extrapolation_is_uncertain() {
        let mut law = FrictionLaw::new(0.02);
        for _ in 0..50 {
            law.observe(1.0, 10.0);
        }
        let (_, s) = law.coefficient_per_k();
        assert!(s > 0.9 * PRIOR_SIGMA_PER_K, "{s}");
        let (_, near) = law.expected(10.0);
        let (_, far) = law.expected(-20.0);
        assert!(near < 0.02 && far > 0.4, "{near} {far}");
    }
}
