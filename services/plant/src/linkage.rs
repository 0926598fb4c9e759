//! Rack-and-pinion linkage with backlash, paper eq. (9).
//!
//! The rack is driven by the gearhead pinion (radius `R_g`) and drives the two
//! cam gears (radius `R_h`, 1:1 with the pinion in the paper). Rack and cams are
//! one rigid body here, so the rack mass appears at the cam as `M R_h²` and its
//! friction as `B_ma R_h²`. Backlash sits between pinion and rack:
//! `d = R_g θ_go - R_h θ_c` is the relative displacement, and no force passes
//! while `|d| < b/2`.
//!
//! Contact follows Modelica's `ElastoBacklash`: a stiff spring and damper on the
//! penetration, continuous at first contact (the spring force is zero there) and
//! never pulling (a damper cannot hold the flanks together). A step function
//! contact (eq. 9 as printed) would make the integrator see infinite stiffness.

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, non_negative, positive};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkageParams {
    /// Gearhead pinion radius `R_g`, m.
    pub pinion_radius_m: f64,
    /// Cam gear radius `R_h`, m.
    pub cam_gear_radius_m: f64,
    /// Rack assembly mass `M_ma`, kg.
    pub rack_mass_kg: f64,
    /// Rack friction `B_ma`, N·s/m.
    pub rack_friction_n_s_per_m: f64,
    /// Total backlash (free play) measured along the rack, m.
    pub backlash_m: f64,
    /// Tooth contact stiffness, N/m.
    pub contact_stiffness_n_per_m: f64,
    /// Tooth contact damping, N·s/m.
    pub contact_damping_n_s_per_m: f64,
}

impl LinkageParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("pinion_radius_m", self.pinion_radius_m)?;
        positive("cam_gear_radius_m", self.cam_gear_radius_m)?;
        non_negative("rack_mass_kg", self.rack_mass_kg)?;
        non_negative("rack_friction_n_s_per_m", self.rack_friction_n_s_per_m)?;
        non_negative("backlash_m", self.backlash_m)?;
        if self.backlash_m > 0.05 {
            return Err(ParamError::new(
                "backlash_m",
                format!("must be <= 0.05 m, got {}", self.backlash_m),
            ));
        }
        positive("contact_stiffness_n_per_m", self.contact_stiffness_n_per_m)?;
        non_negative("contact_damping_n_s_per_m", self.contact_damping_n_s_per_m)?;
        Ok(())
    }

    /// Penetration beyond the free play: positive when the pinion pushes the
    /// rack forward, negative when it pushes it back, zero inside the gap.
    pub fn penetration_m(&self, relative_m: f64) -> f64 {
        let half = 0.5 * self.backlash_m;
        if relative_m > half {
            relative_m - half
        } else if relative_m < -half {
            relative_m + half
        } else {
            0.0
        }
    }

    /// Contact force on the rack (positive forward), from the penetration and its
    /// rate; zero inside the gap and never of the opposite sign to the penetration.
    pub fn contact_force_n(&self, relative_m: f64, relative_rate_m_s: f64) -> f64 {
        let pen = self.penetration_m(relative_m);
        if pen == 0.0 {
            return 0.0;
        }
        let f = self.contact_stiffness_n_per_m * pen + self.contact_damping_n_s_per_m * relative_rate_m_s;
        if pen > 0.0 { f.max(0.0) } else { f.min(0.0) }
    }

    /// Elastic energy stored in the tooth contact, J.
    pub fn contact_energy_j(&self, relative_m: f64) -> f64 {
        let pen = self.penetration_m(relative_m);
        0.5 * self.contact_stiffness_n_per_m * pen * pen
    }
}
