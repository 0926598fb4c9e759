//! The switch assembly: N actuator-bearers coupled through the rail pair.
//!
//! A switch file (TOML) gives the rail pair, the layout, one actuator design shared
//! by every bearer (motor, gearhead, linkage, cam and hopper), and each bearer's
//! position. A bearer's cam radius defaults to half the reverse route's offset at
//! its position, so that every working bearer lands the rail on both routes; an
//! explicit radius that would not (more than 10% off) is refused.

use serde::{Deserialize, Serialize};

use crate::cam::{CamHopperParams, LockState};
use crate::control::{ControlParams, DriveParams};
use crate::error::ParamError;
use crate::gearhead::GearheadParams;
use crate::linkage::LinkageParams;
use crate::motor::MotorParams;
use crate::rail::{Layout, RailLoads, RailPair, RailPairParams, Supports, VerticalSupport};
use crate::rail_modes::{MAX_MODES, RailDynamicsParams, RailModes};
use crate::units::GRAVITY_M_S2;

/// The least distance between two bearers' centres, m. Assumption (the paper gives
/// no layout rule), from practice and from the model:
/// - an actuator-bearer sits inside a switch bearer, about 0.25 to 0.3 m wide,
///   and bearers are laid at about 0.6 to 0.7 m centres, a crib of ballast
///   between them for tamping;
/// - closer, the short rail between two hoppers pins their drives against each
///   other. Measured on the case study's rail with a bearer at the tip: 0.25 m
///   apart the drives fought past their current limit and the cams slammed into
///   their grooves at 16 times the planned speed, and three bearers 0.25 m apart
///   closed their energy ledger at a 1 ms step but not at 0.1 ms; 0.5 m and
///   0.6 m apart gave the same throw at every step from 20 µs to 10 ms (energy
///   within 0.03 %), the lock at its planned speed (within 9 % at 0.5 m).
pub const MIN_BEARER_SPACING_M: f64 = 0.5;

/// Whether a free failed bearer's hopper, clipped to the rail, comes down into
/// its groove at lock: `load_n` down on it (what its floor carries), the rail's
/// lateral stiffness there `k_n_per_m` against being pulled `gap_m` across to the
/// groove, its cam radius `r_m`. The hopper's path is its cam's semicircle, and a
/// free cam takes no torque, so only the forces along the path count. A distance
/// `ε` (rad) short of the groove the path runs down at slope `ε` to the rail's
/// side, where the rail, `δ − r ε²/2` from its free line, pulls back: gravity
/// wins all the way down while `W > k (δ − r ε²/2) ε` for every `ε`, whose
/// largest right side is `(2/3) k δ √(2δ / 3r)` (at `ε² = 2δ/3r`).
pub fn seats_free_hopper(load_n: f64, k_n_per_m: f64, gap_m: f64, r_m: f64) -> bool {
    load_n > 2.0 / 3.0 * k_n_per_m * gap_m * (2.0 * gap_m / (3.0 * r_m)).sqrt()
}

/// The largest gap between the switch rail's toe (its free end) and its route
/// there at which the route still counts as set, m. Assumed: 3.5 mm, the UK
/// obstruction test of point detection (detection must not be obtained with a
/// 3.5 mm gauge at the toe), so a toe standing further open would not be detected.
pub const TOE_GAP_TOLERANCE_M: f64 = 3.5e-3;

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
    /// How far the installed switch may be from this definition in what a twin
    /// does not estimate (`margins::margins_with_uncertainty`).
    #[serde(default)]
    pub tolerance: DefinitionTolerance,
}

/// How far an installed switch may stand from its definition in what its twin
/// does not estimate, each the half-width of a uniform spread. They widen the
/// margins' σ: the twin estimates friction, winding resistance, motor constant
/// and one rail-load factor per bearer, from throws with every bearer working, and
/// these three move the margins besides, most in the scenarios no throw has shown
/// (a bearer failed: the rail's load shared anew).
///
/// The defaults are assumptions, not measurements of a Repoint switch: a planetary
/// gearhead's datasheet gives one efficiency where units differ by a few points
/// (±0.04); a hopper's mass is its fabrication and whatever it carries (ballast,
/// debris, ice: ±20 %); the rail's bending stiffness is its section (EN 13674-1)
/// and its fixings and supports along the moving length (±10 %).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DefinitionTolerance {
    /// Each gearhead's efficiency, absolute.
    pub gearhead_efficiency_abs: f64,
    /// Each hopper's mass, relative.
    pub hopper_mass: f64,
    /// The rail's bending stiffness, relative (one for the switch).
    pub rail_stiffness: f64,
}

impl Default for DefinitionTolerance {
    fn default() -> Self {
        Self {
            gearhead_efficiency_abs: 0.04,
            hopper_mass: 0.2,
            rail_stiffness: 0.1,
        }
    }
}

impl DefinitionTolerance {
    pub fn validate(&self) -> Result<(), ParamError> {
        for (field, v, max) in [
            ("gearhead_efficiency_abs", self.gearhead_efficiency_abs, 0.5),
            ("hopper_mass", self.hopper_mass, 0.9),
            ("rail_stiffness", self.rail_stiffness, 0.9),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(ParamError::new(field, format!("must be 0 to {max}, got {v}")));
            }
        }
        Ok(())
    }
}

impl SwitchParams {
    /// The same switch but perhaps for `tolerance`, which says how sure the
    /// definition is and changes no estimate made against it.
    pub fn same_switch(&self, other: &SwitchParams) -> bool {
        let mut a = self.clone();
        a.tolerance = other.tolerance;
        a == *other
    }

    pub fn from_toml(text: &str) -> Result<Self, ParamError> {
        // A syntax error: its display names the line and column, with the line.
        let de = toml::Deserializer::parse(text).map_err(|e| ParamError::new("file", e.to_string().trim_end()))?;
        serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            let message = e.inner().message().to_string();
            ParamError::new(field_path(&path, &message), message)
        })
    }
}

/// The dotted path of the field an error is about: the path serde was at, with a
/// missing field's own name appended (serde reports it at its table).
fn field_path(path: &str, message: &str) -> String {
    let at = if path == "." { "" } else { path };
    let missing = message
        .strip_prefix("missing field `")
        .and_then(|m| m.split('`').next());
    match (at, missing) {
        ("", None) => "file".to_string(),
        ("", Some(m)) => m.to_string(),
        (at, Some(m)) => format!("{at}.{m}"),
        (at, None) => at.to_string(),
    }
}

/// The drive's cascade is digital, run every `T = drive.control_period_s`. With the
/// implicit armature, a proportional current loop `K_p = L ω_c` has its pole at
/// `(1 − ω_c T)/(1 + R T/L)`, stable while `ω_c T < 2 + R T/L`; the speed loop on
/// the rotor and gearhead input (the lightest the motor ever drives: backlash
/// open) has its pole at `1 − ω_s T`, `ω_s = K_t K_p,speed / (J_m + J_g)`, stable
/// below 2; the position loop likewise at `1 − K_pos T`. Each is held to half its
/// limit (`ω T ≤ 1`), the usual margin for a sampled loop, and refused beyond it
/// with the largest gain the period allows. The speed loop's integral: on the
/// inertia `J` through the closed current loop `ω_c/(s + ω_c)` the speed loop's
/// characteristic polynomial is `(J/ω_c) s³ + J s² + K_t K_p s + K_t K_i`,
/// stable (Routh) only while `K_i < K_p ω_c`, whatever the inertia; sampled, the
/// limit is lower (the presets' loop at 1 ms diverged from about 0.6 `K_p ω_c`),
/// so it is held to half, `K_i ≤ K_p ω_c / 2`, which also keeps the sampled
/// loop's own `K_i T < K_p` (with `ω_c T ≤ 1`). Beyond it the loop rings up: a
/// `K_i` of 1e5 with the case study's `K_p` drove its currents 45 % past their
/// limit and left a throw locked at 1 ms that a finer step did not lock.
fn discrete_loops_stable(params: &SwitchParams) -> Result<(), ParamError> {
    let (c, m, g) = (&params.control, &params.actuator.motor, &params.actuator.gearhead);
    let t = params.drive.control_period_s;
    let ms = t * 1e3;
    if c.current_bandwidth_rad_s * t > 1.0 {
        return Err(ParamError::new(
            "control.current_bandwidth_rad_s",
            format!(
                "{} rad/s is too fast for the drive's {ms} ms loop (drive.control_period_s): a sampled current loop needs ω_c·T ≤ 1, at most {:.0} rad/s",
                c.current_bandwidth_rad_s,
                1.0 / t
            ),
        ));
    }
    let j = m.rotor_inertia_kg_m2 + g.input_inertia_kg_m2;
    let omega_s = m.torque_constant_nm_per_a * c.speed_kp_a_s_per_rad / j;
    if omega_s * t > 1.0 {
        return Err(ParamError::new(
            "control.speed_kp_a_s_per_rad",
            format!(
                "{} A·s/rad closes the speed loop at {omega_s:.0} rad/s on the rotor and gearhead input, too fast for the drive's {ms} ms loop: at most {:.4} A·s/rad (ω_s·T ≤ 1)",
                c.speed_kp_a_s_per_rad,
                j / (m.torque_constant_nm_per_a * t)
            ),
        ));
    }
    let ki_max = 0.5 * c.speed_kp_a_s_per_rad * c.current_bandwidth_rad_s;
    if c.speed_ki_a_per_rad > ki_max {
        // Three figures, rounded down: the value named is itself accepted.
        let figures = 10f64.powi(2 - ki_max.log10().floor() as i32);
        return Err(ParamError::new(
            "control.speed_ki_a_per_rad",
            format!(
                "{} A/rad is too fast an integral for the speed loop's {} A·s/rad (control.speed_kp_a_s_per_rad) behind its {} rad/s current loop (control.current_bandwidth_rad_s): the loop needs K_i < K_p·ω_c, held to half, at most {} A/rad",
                c.speed_ki_a_per_rad,
                c.speed_kp_a_s_per_rad,
                c.current_bandwidth_rad_s,
                if ki_max > 0.0 {
                    (ki_max * figures).floor() / figures
                } else {
                    0.0
                }
            ),
        ));
    }
    if c.position_gain_per_s * t > 1.0 {
        return Err(ParamError::new(
            "control.position_gain_per_s",
            format!(
                "{} 1/s is too fast for the drive's {ms} ms loop: at most {:.0} 1/s",
                c.position_gain_per_s,
                1.0 / t
            ),
        ));
    }
    Ok(())
}

/// One actuator-bearer's validated parameters, with the constants the time step
/// uses derived once (the step runs a million times a second).
#[derive(Debug, Clone, PartialEq)]
pub struct Bearer {
    pub position_m: f64,
    pub motor: MotorParams,
    pub gearhead: GearheadParams,
    pub linkage: LinkageParams,
    pub cam: CamHopperParams,
    cam_per_motor: f64,
    motor_per_cam: f64,
    rack_m_per_gear_rad: f64,
    cam_side_inertia_kg_m2: f64,
    cam_side_friction_nm_s_per_rad: f64,
}

impl Bearer {
    pub fn new(
        position_m: f64,
        motor: MotorParams,
        gearhead: GearheadParams,
        linkage: LinkageParams,
        cam: CamHopperParams,
    ) -> Self {
        let r = linkage.cam_gear_radius_m;
        Self {
            cam_per_motor: linkage.pinion_radius_m / (gearhead.ratio * r),
            motor_per_cam: gearhead.ratio * r / linkage.pinion_radius_m,
            rack_m_per_gear_rad: linkage.pinion_radius_m / gearhead.ratio,
            // Rack and cams are one rigid body: the rack's mass and friction at the cam axis.
            cam_side_inertia_kg_m2: cam.inertia_kg_m2 + linkage.rack_mass_kg * r * r,
            cam_side_friction_nm_s_per_rad: cam.friction_nm_s_per_rad + linkage.rack_friction_n_s_per_m * r * r,
            position_m,
            motor,
            gearhead,
            linkage,
            cam,
        }
    }

    /// Inertia of cams, hopper and rack at the cam axis, kg·m².
    pub fn cam_side_inertia_kg_m2(&self) -> f64 {
        self.cam_side_inertia_kg_m2
    }

    /// Viscous friction of cams, hopper and rack at the cam axis, N·m·s/rad.
    pub fn cam_side_friction_nm_s_per_rad(&self) -> f64 {
        self.cam_side_friction_nm_s_per_rad
    }

    /// Cam speed per motor speed through gearhead and linkage.
    pub fn cam_per_motor(&self) -> f64 {
        self.cam_per_motor
    }

    /// Motor speed per cam speed.
    pub fn motor_per_cam(&self) -> f64 {
        self.motor_per_cam
    }

    /// Rack travel per radian of the gearhead input, `R_g / n`, m/rad.
    pub fn rack_m_per_gear_rad(&self) -> f64 {
        self.rack_m_per_gear_rad
    }
}

/// Each working cam's share of what the back-driven failed bearers take to turn
/// (`total_nm`), N·m: shared equally among the `working` (assumed: the rail
/// couples them all alike; the model's tie, its quasi-static profile and the
/// twin's estimator share it so).
pub fn tie_share_nm(total_nm: f64, working: usize) -> f64 {
    total_nm * (1.0 / working as f64)
}

/// The most bearers a switch has: the telemetry contract's limit too
/// (`repoint_api::ids::MAX_BEARERS`), so every bearer has a number there.
pub const MAX_BEARERS: usize = 16;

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
    /// `∂T_j/∂θ_j`: the rail's torsional stiffness at each cam against its own
    /// rotation, N·m/rad.
    pub own_stiffness_nm_per_rad: Vec<f64>,
    /// The rail's vertical support at these angles: which failed bearers' groove
    /// floors it rests on (see `Supports`).
    pub vertical: VerticalSupport,
    /// Whether `Supports::settle` found the floors' consistent set (it always
    /// should; a run where it did not is not a result).
    pub floors_settled: bool,
    vertical_m: Vec<f64>,
    lateral_m: Vec<f64>,
    pub(crate) sin_cos: Vec<(f64, f64)>,
    pub(crate) radius_m: Vec<f64>,
    scratch: Vec<f64>,
}

impl LoadState {
    fn size(&mut self, n: usize) {
        if self.cam_torque_nm.len() != n {
            for v in [
                &mut self.vertical_m,
                &mut self.lateral_m,
                &mut self.cam_torque_nm,
                &mut self.own_stiffness_nm_per_rad,
                &mut self.radius_m,
                &mut self.scratch,
            ] {
                v.resize(n, 0.0);
            }
            self.sin_cos.resize(n, (0.0, 1.0));
        }
    }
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
        params.tolerance.validate().map_err(|e| e.within("tolerance"))?;
        crate::error::plausible(
            "ambient_temperature_c",
            params.ambient_temperature_c,
            -50.0,
            80.0,
            crate::error::Unit::Celsius,
        )?;
        discrete_loops_stable(&params)?;
        if params.bearers.is_empty() || params.bearers.len() > MAX_BEARERS {
            return Err(ParamError::new(
                "bearers",
                format!("must list 1 to {MAX_BEARERS} bearers, got {}", params.bearers.len()),
            ));
        }
        let xs: Vec<f64> = params.bearers.iter().map(|b| b.position_m).collect();
        for (i, x) in xs.iter().enumerate() {
            if let Some(j) = xs[..i].iter().position(|y| (x - y).abs() < MIN_BEARER_SPACING_M) {
                return Err(ParamError::new(
                    format!("bearers[{i}].position_m"),
                    format!(
                        "{x} m is closer than {MIN_BEARER_SPACING_M} m to bearers[{j}] at {} m ({:.4} m apart): \
                         bearers are laid at least that far apart, and closer the rail between them would pin their drives against each other",
                        xs[j],
                        (x - xs[j]).abs()
                    ),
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
            let (lo, hi) = crate::cam::CAM_RADIUS_M;
            let r = match spec.cam_radius_m {
                // The route's radius is checked as a given one is: a bearer at the
                // heel would otherwise carry the rail on a cam of micrometres.
                None if !(lo..=hi).contains(&route_r) => {
                    return Err(ParamError::new(
                        format!("bearers[{i}].position_m"),
                        format!(
                            "at x = {} m the reverse route is offset {:.3e} m, which needs a cam radius of {route_r:.3e} m \
                             (a cam radius must be {lo} to {hi} m): too near the heel, or too far, to throw the rail",
                            spec.position_m,
                            2.0 * route_r
                        ),
                    ));
                }
                None => route_r,
                Some(r) => {
                    let field = format!("bearers[{i}].cam_radius_m");
                    crate::error::plausible(&field, r, lo, hi, crate::error::Unit::Metre)?;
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
            bearers.push(Bearer::new(
                spec.position_m,
                a.motor.clone(),
                a.gearhead.clone(),
                a.linkage.clone(),
                cam,
            ));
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

    /// The rail held by the `working` bearers. A failed bearer whose hopper rides
    /// with the rail (`FailedBearer::Free`) puts the hopper's weight on it, and its
    /// groove floor holds the rail up where it comes down to it; a back-driven one
    /// holds its hopper on its own cam (and its groove is its cam's end stop).
    pub fn supports(&self, working: &[usize]) -> Result<Supports, ParamError> {
        let carried: Vec<f64> = (self.riding_hoppers_kg(working).iter())
            .map(|m| m * GRAVITY_M_S2)
            .collect();
        self.rail.supports(working, &carried, &self.riding_with_rail(working))
    }

    /// The rail's bending modes for the `working` bearers (with the hoppers of
    /// failed free bearers riding on it), if the switch file asks for them.
    ///
    /// The rail's mass left beside its modes is lumped at each bearer, where it
    /// moves with the cam; with too few modes for bearers close together it can
    /// be negative there, and a cam whose own inertia it then outweighs has none
    /// (negative: with one mode on four bearers 1.2 m apart at a 20 m rail's tip,
    /// a throw's first step ran a motor to 7,700 rad/s). Such a count is refused,
    /// with the least that holds.
    pub fn rail_modes(&self, working: &[usize]) -> Result<Option<RailModes>, ParamError> {
        let Some(d) = &self.params.rail.dynamics else {
            return Ok(None);
        };
        let (modes, negative) = self.rail_modes_counted(d, working, d.modes)?;
        let Some((j, inertia, lumped_kg)) = negative else {
            return Ok(Some(modes));
        };
        let w = working[j];
        Err(ParamError::new(
            "rail.dynamics.modes",
            format!(
                "with {} the rail's mass left beside its modes, lumped at bearers[{w}] (x = {} m), is {lumped_kg:.0} kg, which leaves its cam a negative inertia ({inertia:.3} kg·m²): too few modes for bearers this close; {}",
                d.modes,
                self.params.bearers[w].position_m,
                match self.rail_modes_holding(d, working, d.modes + 1) {
                    Some(m) => format!("take at least {}", m.count()),
                    None => format!("no count up to {MAX_MODES} holds them; leave rail.dynamics out"),
                }
            ),
        ))
    }

    /// The rail's modes for a working set a trip or a repair brought, where the
    /// switch file's count was checked only with every bearer in: that count if
    /// it holds them (`rail_modes`), else the least larger one that does (more
    /// modes only refine the rail; the holding counts need not be contiguous:
    /// with 2 modes four bearers 1.2 m apart at a 20 m rail's tip hold, the three
    /// left when the last trips need 5), else none: the quasi-static rail, the
    /// paper's, which a switch the drives still throw must have rather than none.
    pub fn rail_modes_following(&self, working: &[usize]) -> Result<Option<RailModes>, ParamError> {
        let Some(d) = &self.params.rail.dynamics else {
            return Ok(None);
        };
        Ok(match self.rail_modes_counted(d, working, d.modes)? {
            (modes, None) => Some(modes),
            _ => self.rail_modes_holding(d, working, d.modes + 1),
        })
    }

    /// The rail's modes at the least count from `from` (to `MAX_MODES`) that
    /// leaves every working cam a positive inertia, if any does.
    fn rail_modes_holding(&self, d: &RailDynamicsParams, working: &[usize], from: usize) -> Option<RailModes> {
        (from..=MAX_MODES).find_map(|count| match self.rail_modes_counted(d, working, count) {
            Ok((modes, None)) => Some(modes),
            _ => None,
        })
    }

    /// The rail's modes as `d` asks for them but `count` a plane, and the working cam left the
    /// least inertia by its lumped mass at its worst angle, if that is not
    /// positive: (its index in `working`, its inertia, the lumped mass).
    #[allow(clippy::type_complexity)]
    fn rail_modes_counted(
        &self,
        d: &RailDynamicsParams,
        working: &[usize],
        count: usize,
    ) -> Result<(RailModes, Option<(usize, f64, f64)>), ParamError> {
        let radii: Vec<f64> = working.iter().map(|&w| self.bearers[w].cam.cam_radius_m).collect();
        let carried = self.riding_hoppers_kg(working);
        let params = RailDynamicsParams {
            modes: count,
            ..d.clone()
        };
        let modes = self.rail.modes(&params, working, &radii, &carried)?;
        let least = (working.iter().enumerate())
            .map(|(j, &w)| {
                let lumped_kg = modes.vertical.m_lumped[j].min(modes.lateral.m_lumped[j]);
                (
                    j,
                    self.bearers[w].cam_side_inertia_kg_m2() + radii[j] * radii[j] * lumped_kg,
                    lumped_kg,
                )
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .filter(|l| l.1 <= 0.0);
        Ok((modes, least))
    }

    /// The failed bearers whose hoppers ride with the rail (`FailedBearer::Free`).
    fn riding_with_rail(&self, working: &[usize]) -> Vec<usize> {
        self.failed_as(working, FailedBearer::Free)
    }

    /// The bearers not in `working`.
    pub fn failed(&self, working: &[usize]) -> Vec<usize> {
        (0..self.bearers.len()).filter(|i| !working.contains(i)).collect()
    }

    /// The failed bearers, if they fail as `mode` (`failed_bearer`), else none.
    pub fn failed_as(&self, working: &[usize], mode: FailedBearer) -> Vec<usize> {
        if self.params.failed_bearer == mode {
            self.failed(working)
        } else {
            Vec::new()
        }
    }

    /// Per bearer, the mass of its hopper if it rides on the rail, else 0, kg.
    fn riding_hoppers_kg(&self, working: &[usize]) -> Vec<f64> {
        let mut kg = vec![0.0; self.bearers.len()];
        for i in self.riding_with_rail(working) {
            kg[i] = self.bearers[i].cam.hopper_mass_kg;
        }
        kg
    }

    /// Loads, static cam torques and the rail's own torsional stiffness at the cams
    /// for `cam_angle_rad` (one per working bearer), written into `out`.
    pub fn load_state_into(&self, sup: &Supports, cam_angle_rad: &[f64], out: &mut LoadState) {
        let n = sup.len();
        out.size(n);
        // Every slice cut to `n` first: the time step's loops without bounds checks.
        let (working, angle) = (&sup.working[..n], &cam_angle_rad[..n]);
        {
            let (sin_cos, radius) = (&mut out.sin_cos[..n], &mut out.radius_m[..n]);
            let (vertical, lateral) = (&mut out.vertical_m[..n], &mut out.lateral_m[..n]);
            for j in 0..n {
                let cam = &self.bearers[working[j]].cam;
                sin_cos[j] = crate::trig::sin_cos(angle[j]);
                radius[j] = cam.cam_radius_m;
                (vertical[j], lateral[j]) = cam.hopper_position_m(sin_cos[j]);
            }
        }
        out.floors_settled = sup.settle(&out.vertical_m, &mut out.vertical);
        sup.loads_into(&out.vertical, &out.vertical_m, &out.lateral_m, &mut out.loads);
        let (kv, kh) = (&out.vertical.k_matrix()[..n * n], &sup.k_lateral_matrix()[..n * n]);
        let (pv, ph) = (&out.loads.vertical_n[..n], &out.loads.lateral_n[..n]);
        let (sin_cos, radius) = (&out.sin_cos[..n], &out.radius_m[..n]);
        let (torque, stiffness) = (&mut out.cam_torque_nm[..n], &mut out.own_stiffness_nm_per_rad[..n]);
        for j in 0..n {
            let cam = &self.bearers[working[j]].cam;
            let (s, c) = sin_cos[j];
            torque[j] = cam.static_torque_nm_sc((s, c), pv[j], ph[j]);
            let r = radius[j];
            stiffness[j] = r * r * (kv[j * n + j] * c * c + kh[j * n + j] * s * s)
                + self.load_change_at_fixed_loads(r, (s, c), pv[j] + cam.hopper_weight_n(), ph[j]);
        }
    }

    /// `∂T_j/∂θ_j` with the loads held: the cam's geometry turning under them.
    fn load_change_at_fixed_loads(&self, r: f64, (s, c): (f64, f64), p_down_n: f64, p_h_n: f64) -> f64 {
        r * (-p_down_n * s + p_h_n * c)
    }

    /// `Σ_{k≠j} (∂T_j/∂θ_k) ω_k`: how fast each cam's static torque changes because
    /// the other cams move at `cam_speed_rad_s`, N·m/s. The rail's stiffness times
    /// the other hoppers' velocities, without forming the matrix.
    #[allow(clippy::needless_range_loop)] // matrix indices read clearer than zipped iterators
    pub fn cross_torque_rate_into(
        &self,
        sup: &Supports,
        state: &mut LoadState,
        cam_speed_rad_s: &[f64],
        out: &mut Vec<f64>,
    ) {
        let n = sup.len();
        out.resize(n, 0.0);
        // Every slice cut to `n` first: the time step's loop without bounds checks.
        let (out, speed, radius, sin_cos) = (
            &mut out[..n],
            &cam_speed_rad_s[..n],
            &state.radius_m[..n],
            &state.sin_cos[..n],
        );
        let rw = &mut state.scratch[..n];
        for j in 0..n {
            // r ω: the hopper velocities are dv = r ω cos θ and dh = r ω sin θ.
            rw[j] = speed[j] * radius[j];
        }
        let (kv, kh) = (&state.vertical.k_matrix()[..n * n], &sup.k_lateral_matrix()[..n * n]);
        for j in 0..n {
            let (kv, kh) = (&kv[j * n..][..n], &kh[j * n..][..n]);
            let (mut sv, mut sh) = (0.0, 0.0);
            for k in 0..n {
                if k != j {
                    let (s, c) = sin_cos[k];
                    sv += kv[k] * rw[k] * c;
                    sh += kh[k] * rw[k] * s;
                }
            }
            let (s, c) = sin_cos[j];
            out[j] = radius[j] * (c * sv + s * sh);
        }
    }

    /// The full matrix `∂T_i/∂θ_j`, row-major, N·m/rad (for analysis; the time
    /// step uses its diagonal and `cross_torque_rate_into`).
    pub fn stiffness_matrix(&self, sup: &Supports, state: &LoadState) -> Vec<f64> {
        let n = sup.len();
        let mut k = vec![0.0; n * n];
        for i in 0..n {
            let (si, ci) = state.sin_cos[i];
            for j in 0..n {
                let (sj, cj) = state.sin_cos[j];
                k[i * n + j] = if i == j {
                    state.own_stiffness_nm_per_rad[i]
                } else {
                    state.radius_m[i]
                        * state.radius_m[j]
                        * (state.vertical.k(i, j) * ci * cj + sup.k_lateral(i, j) * si * sj)
                };
            }
        }
        k
    }

    /// How far the rail's toe (its free end, `movable_length_m`) stands from its
    /// route at `to`, locked with the working cams of `sup` at `cam_angle_rad`, m:
    /// the route is set within `TOE_GAP_TOLERANCE_M`. The rail is held laterally
    /// where a hopper is seated: at every working hopper, at every back-driven
    /// failed one (its cam is dragged into the lock with the others), and at a
    /// free failed one that its floor's load seats in its groove
    /// (`seats_free_hopper`), since the groove that carries the rail also locates
    /// it (assumed). Beyond the last of them the rail runs straight, so a toe with
    /// no seated hopper at or near it stands off its route.
    pub fn toe_gap_m(&self, sup: &Supports, cam_angle_rad: &[f64], to: LockState) -> Result<f64, ParamError> {
        self.toe_gap_held_m(sup, cam_angle_rad, to, true)
    }

    /// `toe_gap_m` on the paper's assumption that a failed bearer holds nothing,
    /// its groove included: only the working hoppers hold the rail.
    pub fn unheld_toe_gap_m(&self, sup: &Supports, cam_angle_rad: &[f64], to: LockState) -> Result<f64, ParamError> {
        self.toe_gap_held_m(sup, cam_angle_rad, to, false)
    }

    fn toe_gap_held_m(
        &self,
        sup: &Supports,
        cam_angle_rad: &[f64],
        to: LockState,
        grooves_hold: bool,
    ) -> Result<f64, ParamError> {
        let rail = &self.rail;
        let x = rail.lateral.length_m;
        let route_m = match to {
            LockState::Reverse => rail.reverse_offset_m(x),
            _ => 0.0,
        };
        let state = self.load_state(sup, cam_angle_rad);
        let mut pins: Vec<(f64, f64)> = sup.x_m.iter().copied().zip(state.lateral_m.iter().copied()).collect();
        if grooves_hold {
            let seat_m = |b: usize| {
                self.bearers[b]
                    .cam
                    .hopper_position_m(crate::trig::sin_cos(to.end_rad()))
                    .1
            };
            for b in self.failed_as(&sup.working, FailedBearer::BackDriven) {
                pins.push((rail.bearer_x_m[b], seat_m(b)));
            }
            // Free hoppers whose floors carry the rail, each with the floor's load;
            // one that seats pulls the rail across, which may let another seat.
            let mut waiting: Vec<(usize, f64)> = (sup.grooves.iter().enumerate())
                .filter(|&(g, _)| state.vertical.engaged & (1 << g) != 0)
                .map(|(g, &b)| (b, state.loads.groove_n[g]))
                .collect();
            loop {
                let mut seated = None;
                for (k, &(b, load_n)) in waiting.iter().enumerate() {
                    let at = rail.bearer_x_m[b];
                    let pins_x: Vec<f64> = pins.iter().map(|p| p.0).collect();
                    let gap_m = (seat_m(b) - rail.lateral_through_m(&pins, at)?).abs();
                    let k_n_per_m = rail.lateral_stiffness_at(&pins_x, at)?;
                    if seats_free_hopper(load_n, k_n_per_m, gap_m, self.bearers[b].cam.cam_radius_m) {
                        seated = Some(k);
                        break;
                    }
                }
                let Some(k) = seated else { break };
                let (b, _) = waiting.remove(k);
                pins.push((rail.bearer_x_m[b], seat_m(b)));
            }
        }
        Ok((rail.lateral_through_m(&pins, x)? - route_m).abs())
    }

    /// `toe_gap_m` with every working cam locked at `to`, and with
    /// `unheld_toe_gap_m`'s assumption.
    pub fn locked_toe_gaps_m(&self, working: &[usize], to: LockState) -> Result<(f64, f64), ParamError> {
        let sup = self.supports(working)?;
        let angles = vec![to.end_rad(); working.len()];
        Ok((
            self.toe_gap_m(&sup, &angles, to)?,
            self.unheld_toe_gap_m(&sup, &angles, to)?,
        ))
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
        sup.energy_j(&state.vertical, &state.vertical_m, &state.lateral_m) + hoppers
    }
}
