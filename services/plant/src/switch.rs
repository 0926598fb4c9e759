//! The switch assembly: N actuator-bearers coupled through the rail pair.
//!
//! A switch file (TOML) gives the rail pair, the layout, one actuator design shared
//! by every bearer (motor, gearhead, linkage, cam and hopper), and each bearer's
//! position. A bearer's cam radius defaults to half the reverse route's offset at
//! its position, so that every working bearer lands the rail on both routes; an
//! explicit radius that would not (more than 10% off) is refused.

use serde::{Deserialize, Serialize};

use crate::cam::CamHopperParams;
use crate::control::{ControlParams, DriveParams};
use crate::error::{ParamError, in_range};
use crate::gearhead::GearheadParams;
use crate::linkage::LinkageParams;
use crate::motor::MotorParams;
use crate::rail::{Layout, RailLoads, RailPair, RailPairParams, Supports};

/// The parts every actuator-bearer of a switch has in common.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorParams {
    pub motor: MotorParams,
    pub gearhead: GearheadParams,
    pub linkage: LinkageParams,
    pub cam: CamHopperParams,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BearerSpec {
    /// Distance from the rail anchor, m.
    pub position_m: f64,
    /// Cam radius override, m; by default half the reverse route's offset here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cam_radius_m: Option<f64>,
}

/// How an unpowered (failed) bearer behaves mechanically.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailedBearer {
    /// Its hopper rides with the rail and its drivetrain offers no resistance (a
    /// sheared or declutched linkage): the paper's case-study assumption.
    #[default]
    Free,
    /// Its drivetrain stays meshed and is dragged through cam, rack, gearhead and
    /// motor by the rail; its friction, gear loss and inertia load the working bearers.
    BackDriven,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchParams {
    pub name: String,
    pub layout: Layout,
    /// Ambient temperature, °C.
    pub ambient_temperature_c: f64,
    #[serde(default)]
    pub failed_bearer: FailedBearer,
    pub rail: RailPairParams,
    pub actuator: ActuatorParams,
    pub drive: DriveParams,
    pub control: ControlParams,
    pub bearers: Vec<BearerSpec>,
}

impl SwitchParams {
    pub fn from_toml(text: &str) -> Result<Self, ParamError> {
        toml::from_str(text).map_err(|e| {
            let path = e.span().map(|s| locate(text, s.start)).unwrap_or_default();
            ParamError::new(
                if path.is_empty() { "file".to_string() } else { path },
                e.message().to_string(),
            )
        })
    }
}

/// Best-effort "table.key" of the TOML key at byte `at`, for error messages.
fn locate(text: &str, at: usize) -> String {
    let before = &text[..at.min(text.len())];
    let table = before
        .lines()
        .rev()
        .find_map(|l| {
            let l = l.trim();
            l.starts_with('[')
                .then(|| l.trim_matches(|c| c == '[' || c == ']').to_string())
        })
        .unwrap_or_default();
    let line = text[before.rfind('\n').map_or(0, |i| i + 1)..]
        .lines()
        .next()
        .unwrap_or("");
    let key = line.split('=').next().unwrap_or("").trim();
    match (table.is_empty(), key.is_empty() || key.starts_with('[')) {
        (true, _) => key.to_string(),
        (false, true) => table,
        (false, false) => format!("{table}.{key}"),
    }
}

/// One actuator-bearer's validated parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Bearer {
    pub position_m: f64,
    pub motor: MotorParams,
    pub gearhead: GearheadParams,
    pub linkage: LinkageParams,
    pub cam: CamHopperParams,
}

impl Bearer {
    /// Inertia of cams, hopper and rack at the cam axis, kg·m².
    pub fn cam_side_inertia_kg_m2(&self) -> f64 {
        let r = self.linkage.cam_gear_radius_m;
        self.cam.inertia_kg_m2 + self.linkage.rack_mass_kg * r * r
    }

    /// Viscous friction of cams, hopper and rack at the cam axis, N·m·s/rad.
    pub fn cam_side_friction_nm_s_per_rad(&self) -> f64 {
        let r = self.linkage.cam_gear_radius_m;
        self.cam.friction_nm_s_per_rad + self.linkage.rack_friction_n_s_per_m * r * r
    }

    /// Cam speed per motor speed through gearhead and linkage.
    pub fn cam_per_motor(&self) -> f64 {
        self.linkage.pinion_radius_m / (self.gearhead.ratio * self.linkage.cam_gear_radius_m)
    }
}

/// A validated switch: its rail pair and bearers.
#[derive(Debug, Clone, PartialEq)]
pub struct Switch {
    pub params: SwitchParams,
    pub rail: RailPair,
    pub bearers: Vec<Bearer>,
}

/// Rail loads and the cam torques they need at one set of cam angles, for the
/// working bearers of a `Supports` (in its order).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LoadState {
    pub loads: RailLoads,
    /// Static cam torque, eq. (10) without inertia and friction, N·m.
    pub cam_torque_nm: Vec<f64>,
    /// `∂T_i/∂θ_j`, row-major: the rail's torsional stiffness seen by the cams, N·m/rad.
    pub stiffness_nm_per_rad: Vec<f64>,
    vertical_m: Vec<f64>,
    lateral_m: Vec<f64>,
}

impl Switch {
    pub fn new(params: SwitchParams) -> Result<Self, ParamError> {
        let a = &params.actuator;
        a.motor.validate().map_err(|e| e.within("actuator.motor"))?;
        a.gearhead.validate().map_err(|e| e.within("actuator.gearhead"))?;
        a.linkage.validate().map_err(|e| e.within("actuator.linkage"))?;
        a.cam.validate().map_err(|e| e.within("actuator.cam"))?;
        params.drive.validate().map_err(|e| e.within("drive"))?;
        params.control.validate().map_err(|e| e.within("control"))?;
        in_range("ambient_temperature_c", params.ambient_temperature_c, -50.0, 80.0)?;
        if params.bearers.is_empty() || params.bearers.len() > 16 {
            return Err(ParamError::new(
                "bearers",
                format!("must list 1 to 16 bearers, got {}", params.bearers.len()),
            ));
        }
        let xs: Vec<f64> = params.bearers.iter().map(|b| b.position_m).collect();
        for (i, x) in xs.iter().enumerate() {
            if xs[..i].iter().any(|y| (x - y).abs() < 0.05) {
                return Err(ParamError::new(
                    format!("bearers[{i}].position_m"),
                    "closer than 0.05 m to another bearer",
                ));
            }
        }
        let rail = RailPair::new(&params.rail, xs, params.layout).map_err(|e| {
            if e.field.starts_with("bearers") {
                e
            } else {
                e.within("rail")
            }
        })?;
        let mut bearers = Vec::with_capacity(params.bearers.len());
        for (i, spec) in params.bearers.iter().enumerate() {
            let route_r = 0.5 * rail.reverse_offset_m(spec.position_m);
            let r = match spec.cam_radius_m {
                None => route_r,
                Some(r) => {
                    let field = format!("bearers[{i}].cam_radius_m");
                    crate::error::positive(&field, r)?;
                    if (r - route_r).abs() > 0.1 * route_r {
                        return Err(ParamError::new(
                            field,
                            format!(
                                "{r} m would not land the rail on the reverse route: half its offset at x = {} m is {route_r:.4} m (10% allowed)",
                                spec.position_m
                            ),
                        ));
                    }
                    r
                }
            };
            let mut cam = a.cam.clone();
            cam.cam_radius_m = r;
            bearers.push(Bearer {
                position_m: spec.position_m,
                motor: a.motor.clone(),
                gearhead: a.gearhead.clone(),
                linkage: a.linkage.clone(),
                cam,
            });
        }
        Ok(Self { params, rail, bearers })
    }

    pub fn from_toml(text: &str) -> Result<Self, ParamError> {
        Self::new(SwitchParams::from_toml(text)?)
    }

    /// All bearers, as a working set.
    pub fn all_bearers(&self) -> Vec<usize> {
        (0..self.bearers.len()).collect()
    }

    pub fn supports(&self, working: &[usize]) -> Result<Supports, ParamError> {
        self.rail.supports(working)
    }

    /// Loads, static cam torques and the rail's torsional stiffness at the cams for
    /// `cam_angle_rad` (one per working bearer), written into `out`.
    pub fn load_state_into(&self, sup: &Supports, cam_angle_rad: &[f64], out: &mut LoadState) {
        let n = sup.len();
        out.vertical_m.resize(n, 0.0);
        out.lateral_m.resize(n, 0.0);
        out.cam_torque_nm.resize(n, 0.0);
        out.stiffness_nm_per_rad.resize(n * n, 0.0);
        for (j, &b) in sup.working.iter().enumerate() {
            let cam = &self.bearers[b].cam;
            out.vertical_m[j] = cam.vertical_m(cam_angle_rad[j]);
            out.lateral_m[j] = cam.lateral_m(cam_angle_rad[j]);
        }
        sup.loads_into(&out.vertical_m, &out.lateral_m, &mut out.loads);
        for (i, &bi) in sup.working.iter().enumerate() {
            let cam_i = &self.bearers[bi].cam;
            let (si, ci) = cam_angle_rad[i].sin_cos();
            let (pv, ph) = (out.loads.vertical_n[i], out.loads.lateral_n[i]);
            out.cam_torque_nm[i] = cam_i.static_torque_nm(cam_angle_rad[i], pv, ph);
            let ri = cam_i.cam_radius_m;
            for (j, &bj) in sup.working.iter().enumerate() {
                let rj = self.bearers[bj].cam.cam_radius_m;
                let (sj, cj) = cam_angle_rad[j].sin_cos();
                // dP_v,i/dθ_j = K_v,ij r_j cos θ_j ; dP_h,i/dθ_j = K_h,ij r_j sin θ_j
                let mut k = ri * rj * (sup.k_vertical(i, j) * ci * cj + sup.k_lateral(i, j) * si * sj);
                if i == j {
                    k += ri * (-(pv + cam_i.hopper_weight_n()) * si + ph * ci);
                }
                out.stiffness_nm_per_rad[i * n + j] = k;
            }
        }
    }

    pub fn load_state(&self, sup: &Supports, cam_angle_rad: &[f64]) -> LoadState {
        let mut out = LoadState::default();
        self.load_state_into(sup, cam_angle_rad, &mut out);
        out
    }

    /// Gravitational and elastic energy of the rail and the working hoppers, J.
    pub fn potential_energy_j(&self, sup: &Supports, state: &LoadState) -> f64 {
        let hoppers: f64 = sup
            .working
            .iter()
            .enumerate()
            .map(|(j, &b)| self.bearers[b].cam.hopper_weight_n() * state.vertical_m[j])
            .sum();
        sup.energy_j(&state.vertical_m, &state.lateral_m) + hoppers
    }

    /// Hopper positions (vertical, lateral) of the working bearers in `state`.
    pub fn hopper_positions(state: &LoadState) -> (&[f64], &[f64]) {
        (&state.vertical_m, &state.lateral_m)
    }
}
