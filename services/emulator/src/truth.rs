//! A real switch is not its datasheet: the physics of an emulated switch drawn
//! around a definition by a seeded spread, its sensors' errors, its grease's
//! temperature law and the day's ambient cycle. The twin is told only the
//! definition; what it finds out for itself is then measured against this truth.
//!
//! ```toml
//! [truth.spread]            # uniform ±, relative unless the key says otherwise
//! torque_constant = 0.07    # K_t and K_e together, per bearer
//! resistance = 0.05
//! inductance = 0.1
//! friction = 0.3            # every viscous friction and damping of a drivetrain
//! gearhead_efficiency_abs = 0.04
//! hopper_mass = 0.2
//! rail_stiffness = 0.1      # the switch's rail (one draw per switch)
//! backlash_m_abs = 0.0002
//! [truth.sensors]
//! current_gain = 0.03       # uniform ± per bearer
//! current_offset_a = 0.1
//! temperature_lag_s = 120   # first-order lag of the temperature readings
//! [truth.grease]            # viscous friction × exp(−k (T − 20 °C)), k per switch
//! k_per_k = [0.01, 0.03]
//! [truth.ambient]           # a daily cycle
//! mean_c = 10
//! swing_c = 15
//! ```

use repoint_plant::switch::Bearer;
use repoint_plant::{ParamError, Switch};
use serde::{Deserialize, Serialize};

use crate::rng::Rng;

/// Relative spreads (uniform ±) of the physics, per bearer unless said.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Spread {
    pub torque_constant: f64,
    pub resistance: f64,
    pub inductance: f64,
    pub friction: f64,
    /// Absolute, on the gearhead efficiency.
    pub gearhead_efficiency_abs: f64,
    pub hopper_mass: f64,
    /// The rail pair's bending stiffness (Young's modulus), per switch.
    pub rail_stiffness: f64,
    /// Absolute, m, on the rack's backlash.
    pub backlash_m_abs: f64,
}

/// Sensor errors, drawn per bearer.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorErrors {
    /// Current sensor gain error, uniform ±, relative.
    pub current_gain: f64,
    /// Current sensor offset, uniform ±, A.
    pub current_offset_a: f64,
    /// First-order lag of the temperature readings (a sensor on the frame, not
    /// in the winding), s.
    pub temperature_lag_s: f64,
}

/// The grease's temperature law, drawn per switch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grease {
    /// `k` uniform in `[low, high]`, 1/K: viscous friction × `exp(−k (T − 20 °C))`.
    pub k_per_k: [f64; 2],
}

/// A daily cycle of the air temperature.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ambient {
    pub mean_c: f64,
    /// Amplitude: the day runs from `mean − swing` to `mean + swing`.
    pub swing_c: f64,
    #[serde(default = "day_h")]
    pub period_h: f64,
    /// Hour of the cycle at the start (0: the mean, warming).
    #[serde(default)]
    pub start_h: f64,
}

fn day_h() -> f64 {
    24.0
}

impl Ambient {
    pub fn at_c(&self, t_s: f64) -> f64 {
        let phase = (t_s / 3600.0 + self.start_h) / self.period_h;
        self.mean_c + self.swing_c * (std::f64::consts::TAU * phase).sin()
    }
}

/// What a plan says about how the true switch differs from its definition.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TruthSpec {
    pub spread: Spread,
    pub sensors: SensorErrors,
    pub grease: Option<Grease>,
    pub ambient: Option<Ambient>,
}

/// One bearer's drawn sensor errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BearerSensorErrors {
    pub current_gain: f64,
    pub current_offset_a: f64,
    pub temperature_lag_s: f64,
}

impl Default for BearerSensorErrors {
    fn default() -> Self {
        Self {
            current_gain: 1.0,
            current_offset_a: 0.0,
            temperature_lag_s: 0.0,
        }
    }
}

/// A drawn switch: its physics and its sensors' errors.
#[derive(Debug, Clone)]
pub struct DrawnSwitch {
    pub switch: Switch,
    pub sensors: Vec<BearerSensorErrors>,
}

fn check(at: &str, key: &str, v: f64, max: f64) -> Result<(), ParamError> {
    if v.is_finite() && (0.0..=max).contains(&v) {
        Ok(())
    } else {
        Err(ParamError::new(
            format!("{at}.{key}"),
            format!("must be 0 to {max}, got {v}"),
        ))
    }
}

impl TruthSpec {
    /// Check every value, naming it under `at` (e.g. `truth`).
    pub fn validate(&self, at: &str) -> Result<(), ParamError> {
        let s = &self.spread;
        let sp = format!("{at}.spread");
        for (k, v) in [
            ("torque_constant", s.torque_constant),
            ("resistance", s.resistance),
            ("inductance", s.inductance),
            ("friction", s.friction),
            ("hopper_mass", s.hopper_mass),
            ("rail_stiffness", s.rail_stiffness),
        ] {
            check(&sp, k, v, 0.9)?;
        }
        check(&sp, "gearhead_efficiency_abs", s.gearhead_efficiency_abs, 0.3)?;
        check(&sp, "backlash_m_abs", s.backlash_m_abs, 0.005)?;
        let se = format!("{at}.sensors");
        check(&se, "current_gain", self.sensors.current_gain, 0.5)?;
        check(&se, "current_offset_a", self.sensors.current_offset_a, 10.0)?;
        check(&se, "temperature_lag_s", self.sensors.temperature_lag_s, 86_400.0)?;
        if let Some(g) = &self.grease {
            let [lo, hi] = g.k_per_k;
            check(&format!("{at}.grease"), "k_per_k", lo, 0.1)?;
            check(&format!("{at}.grease"), "k_per_k", hi, 0.1)?;
            if lo > hi {
                return Err(ParamError::new(
                    format!("{at}.grease.k_per_k"),
                    format!("low {lo} is above high {hi}"),
                ));
            }
        }
        if let Some(a) = &self.ambient {
            let ok = |v: f64, lo: f64, hi: f64| v.is_finite() && (lo..=hi).contains(&v);
            if !ok(a.mean_c, -60.0, 70.0) {
                return Err(ParamError::new(format!("{at}.ambient.mean_c"), "must be -60 to 70 °C"));
            }
            if !ok(a.swing_c, 0.0, 40.0)
                || !ok(a.mean_c - a.swing_c, -60.0, 70.0)
                || !ok(a.mean_c + a.swing_c, -60.0, 70.0)
            {
                return Err(ParamError::new(
                    format!("{at}.ambient.swing_c"),
                    "must be 0 to 40 °C, keeping the day within -60 to 70 °C",
                ));
            }
            if !ok(a.period_h, 0.01, 1e4) {
                return Err(ParamError::new(
                    format!("{at}.ambient.period_h"),
                    "must be 0.01 to 10000 h",
                ));
            }
            if !a.start_h.is_finite() {
                return Err(ParamError::new(format!("{at}.ambient.start_h"), "must be finite"));
            }
        }
        Ok(())
    }

    /// A true switch around `definition`, drawn from `rng`.
    pub fn draw(&self, definition: &Switch, rng: &mut Rng) -> Result<DrawnSwitch, ParamError> {
        let s = &self.spread;
        let mut u = |spread: f64| 1.0 + spread * (2.0 * rng.uniform() - 1.0);
        let mut params = definition.params.clone();
        params.rail.youngs_modulus_pa *= u(s.rail_stiffness);
        if let Some(g) = &self.grease {
            let [lo, hi] = g.k_per_k;
            // u(1) is uniform on [0, 2).
            params.actuator.gearhead.friction_temperature_coeff_per_k = lo + (hi - lo) * 0.5 * u(1.0);
        }
        let mut switch = Switch::new(params)?;
        for (b, design) in definition.bearers.iter().enumerate() {
            let (mut m, mut g, mut l, mut c) = (
                design.motor.clone(),
                switch.bearers[b].gearhead.clone(),
                design.linkage.clone(),
                design.cam.clone(),
            );
            let k = u(s.torque_constant);
            m.torque_constant_nm_per_a *= k;
            m.back_emf_v_s_per_rad *= k;
            m.resistance_ohm_20c *= u(s.resistance);
            m.inductance_h *= u(s.inductance);
            let f = u(s.friction);
            m.viscous_friction_nm_s_per_rad *= f;
            g.viscous_damping_nm_s_per_rad *= f;
            g.shaft_damping_nm_s_per_rad *= f;
            l.rack_friction_n_s_per_m *= f;
            c.friction_nm_s_per_rad *= f;
            g.efficiency = (g.efficiency + (u(s.gearhead_efficiency_abs) - 1.0)).clamp(0.05, 1.0);
            c.hopper_mass_kg *= u(s.hopper_mass);
            l.backlash_m = (l.backlash_m + (u(s.backlash_m_abs) - 1.0)).max(1e-5);
            switch.bearers[b] = Bearer::new(design.position_m, m, g, l, c);
        }
        let e = &self.sensors;
        let sensors = (0..switch.bearers.len())
            .map(|_| BearerSensorErrors {
                current_gain: u(e.current_gain),
                current_offset_a: u(e.current_offset_a) - 1.0,
                temperature_lag_s: e.temperature_lag_s,
            })
            .collect();
        Ok(DrawnSwitch { switch, sensors })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_drawn_switch_stays_inside_its_spread_and_differs_per_bearer() {
        let def = repoint_plant::presets::case_study();
        let spec: TruthSpec = toml::from_str(
            "[spread]\ntorque_constant = 0.07\nresistance = 0.05\ngearhead_efficiency_abs = 0.04\n[grease]\nk_per_k = [0.01, 0.03]\n",
        )
        .expect("parses");
        spec.validate("truth").expect("valid");
        let d = spec.draw(&def, &mut Rng::new(3)).expect("draws");
        let ratio = |b: usize| {
            d.switch.bearers[b].motor.torque_constant_nm_per_a / def.bearers[b].motor.torque_constant_nm_per_a
        };
        for b in 0..3 {
            assert!((ratio(b) - 1.0).abs() <= 0.07, "{}", ratio(b));
            let m = &d.switch.bearers[b].motor;
            assert_eq!(m.torque_constant_nm_per_a, m.back_emf_v_s_per_rad, "K_t = K_e in SI");
            assert!((d.switch.bearers[b].gearhead.efficiency - 0.9).abs() <= 0.04 + 1e-12);
        }
        assert_ne!(ratio(0), ratio(1));
        let k = d.switch.params.actuator.gearhead.friction_temperature_coeff_per_k;
        assert!((0.01..=0.03).contains(&k), "{k}");
        // Nothing asked for, nothing drawn.
        let same = TruthSpec::default().draw(&def, &mut Rng::new(3)).expect("draws");
        assert_eq!(same.switch.bearers, def.bearers);
    }

    #[test]
    fn a_bad_value_is_refused_by_name() {
        let spec: TruthSpec = toml::from_str("[spread]\nresistance = -0.1\n").expect("parses");
        let e = spec.validate("truth").expect_err("refused");
        assert!(e.to_string().contains("truth.spread.resistance"), "{e}");
    }
}
