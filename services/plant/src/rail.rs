//! Rail pair, paper eq. (11)-(14) generalised.
//!
//! The two switch rails move together and are lumped into one beam (bending
//! stiffness `rails · E I`), a cantilever anchored at `x = 0` (`y = y' = 0`, so the
//! paper's `C1 = C2 = 0`) and free at the movable length `L`. It carries its self
//! weight `q` and the fixing weights at every bearer, and is held by the hoppers
//! of the working bearers only. Macaulay's closed forms give the influence
//! (compliance) of a point load at `a` on the deflection at `x`,
//!
//! `w(x; a) = x² (3a - x) / 6EI` for `x ≤ a`, `a² (3x - a) / 6EI` for `x > a`,
//!
//! and the sag under uniform load `q`, `-q x² (6L² - 4Lx + x²) / 24EI`. With several
//! working bearers the loads are statically indeterminate: the hoppers impose the
//! rail's position at their `x`, so the loads are `P = C⁻¹ (y_imposed - y_free)`,
//! with `C` the compliance matrix between the working bearers. The same beam
//! serves the vertical plane (second moment `I_vertical`) and the lateral plane
//! (`I_lateral`); in the lateral plane there is no gravity and the free shape is
//! the rail's unstressed line, which the layout sets.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::error::{ParamError, Unit, plausible};
use crate::rail_modes::{RailDynamicsParams, RailModes, plane_modes};
use crate::units::GRAVITY_M_S2;

/// A flat-bottom rail section from EN 13674-1.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RailSection {
    pub name: &'static str,
    pub mass_kg_per_m: f64,
    pub area_m2: f64,
    /// Second moment for bending in the vertical plane (about the horizontal axis), m⁴.
    pub i_vertical_m4: f64,
    /// Second moment for bending in the lateral plane (about the vertical axis), m⁴.
    pub i_lateral_m4: f64,
    pub height_m: f64,
    pub foot_width_m: f64,
    pub head_width_m: f64,
    pub web_thickness_m: f64,
    pub source: &'static str,
}

const CM2: f64 = 1e-4;
const CM4: f64 = 1e-8;
const MM: f64 = 1e-3;

/// The section catalogue. Values as tabulated in EN 13674-1:2011 Annex A
/// (profile drawings with their section properties).
pub const SECTIONS: &[RailSection] = &[
    RailSection {
        name: "60E1",
        mass_kg_per_m: 60.21,
        area_m2: 76.70 * CM2,
        i_vertical_m4: 3038.3 * CM4,
        i_lateral_m4: 512.3 * CM4,
        height_m: 172.0 * MM,
        foot_width_m: 150.0 * MM,
        head_width_m: 72.0 * MM,
        web_thickness_m: 16.5 * MM,
        source: "EN 13674-1:2011 Annex A, profile 60E1 (UIC 60)",
    },
    RailSection {
        name: "56E1",
        mass_kg_per_m: 56.30,
        area_m2: 71.69 * CM2,
        i_vertical_m4: 2321.0 * CM4,
        i_lateral_m4: 421.8 * CM4,
        height_m: 158.75 * MM,
        foot_width_m: 139.7 * MM,
        head_width_m: 69.85 * MM,
        web_thickness_m: 20.0 * MM,
        source: "EN 13674-1:2011 Annex A, profile 56E1 (BS 113A)",
    },
    RailSection {
        name: "54E1",
        mass_kg_per_m: 54.77,
        area_m2: 69.77 * CM2,
        i_vertical_m4: 2337.9 * CM4,
        i_lateral_m4: 419.2 * CM4,
        height_m: 159.0 * MM,
        foot_width_m: 140.0 * MM,
        head_width_m: 70.0 * MM,
        web_thickness_m: 16.0 * MM,
        source: "EN 13674-1:2011 Annex A, profile 54E1 (UIC 54)",
    },
];

pub fn section(name: &str) -> Option<&'static RailSection> {
    SECTIONS.iter().find(|s| s.name.eq_ignore_ascii_case(name))
}

/// The bending stress a switch rail may take on its routes, Pa. Assumed: the 0.2 %
/// proof stress of grade R260, the commonest, about 500 MPa (EN 13674-1 gives its
/// tensile strength, at least 880 MPa, not its proof stress); switch rails are
/// planed and bent elastically, so a route past it cannot be thrown to.
pub const RAIL_YIELD_STRESS_PA: f64 = 500e6;

/// Where the rail pair is unstressed, as a fraction of the reverse route's offset:
/// the paper's first configuration is straight on the normal route (0), the Y
/// configuration lies midway between the routes (0.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    Offset,
    #[serde(alias = "Y")]
    Y,
}

impl Layout {
    pub fn neutral_fraction(self) -> f64 {
        match self {
            Layout::Offset => 0.0,
            Layout::Y => 0.5,
        }
    }
}

impl std::str::FromStr for Layout {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "offset" | "first" => Ok(Layout::Offset),
            "y" => Ok(Layout::Y),
            other => Err(format!("unknown layout `{other}` (expected `offset` or `y`)")),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RailPairParams {
    /// Section name from the catalogue, e.g. "60E1".
    pub section: String,
    /// Number of rails moved together (2 for a switch rail pair).
    pub rails: u32,
    /// Young's modulus of rail steel, Pa.
    pub youngs_modulus_pa: f64,
    /// Anchor to free end of the movable rails, m.
    pub movable_length_m: f64,
    /// Lateral offset of the reverse route from the normal route at the free end, m.
    pub tip_throw_m: f64,
    /// Mass of the fixings (baseplates, clips, pads) of both rails at each bearer, kg.
    pub fixing_mass_per_bearer_kg: f64,
    /// The rail's inertia as bending modes (`rail_modes`); absent, the rail is
    /// massless between static states, as the paper assumes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamics: Option<RailDynamicsParams>,
}

impl RailPairParams {
    pub fn validate(&self) -> Result<&'static RailSection, ParamError> {
        let sec = section(&self.section).ok_or_else(|| {
            let names: Vec<_> = SECTIONS.iter().map(|s| s.name).collect();
            ParamError::new(
                "section",
                format!("unknown section `{}` (catalogue: {})", self.section, names.join(", ")),
            )
        })?;
        if self.rails == 0 || self.rails > 4 {
            return Err(ParamError::new("rails", format!("must be 1 to 4, got {}", self.rails)));
        }
        plausible("youngs_modulus_pa", self.youngs_modulus_pa, 1e9, 1e12, Unit::Pascal)?;
        // From a lab rig to the longest switch rails (high-speed turnouts, ~60 m).
        plausible("movable_length_m", self.movable_length_m, 0.5, 60.0, Unit::Metre)?;
        plausible("tip_throw_m", self.tip_throw_m, 0.005, 0.5, Unit::Metre)?;
        plausible(
            "fixing_mass_per_bearer_kg",
            self.fixing_mass_per_bearer_kg,
            0.0,
            1000.0,
            Unit::Kilogram,
        )?;
        if let Some(d) = &self.dynamics {
            d.validate().map_err(|e| e.within("dynamics"))?;
        }
        Ok(sec)
    }
}

/// A uniform cantilever in one plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cantilever {
    pub ei_n_m2: f64,
    pub length_m: f64,
}

impl Cantilever {
    /// Deflection at `x` per newton of a point load at `a` (same direction), m/N.
    pub fn influence_m_per_n(&self, x: f64, a: f64) -> f64 {
        let (lo, hi) = if x <= a { (x, a) } else { (a, x) };
        lo * lo * (3.0 * hi - lo) / (6.0 * self.ei_n_m2)
    }

    /// Slope at `x` per newton of a point load at `a`, rad/N.
    pub fn influence_slope_per_n(&self, x: f64, a: f64) -> f64 {
        if x <= a {
            x * (2.0 * a - x) / (2.0 * self.ei_n_m2)
        } else {
            a * a / (2.0 * self.ei_n_m2)
        }
    }

    /// Deflection at `x` under a uniform load `q` over the whole length (same direction), m.
    pub fn uniform_deflection_m(&self, x: f64, q_n_per_m: f64) -> f64 {
        let l = self.length_m;
        q_n_per_m * x * x * (6.0 * l * l - 4.0 * l * x + x * x) / (24.0 * self.ei_n_m2)
    }

    /// Shape of a cantilever bent by a tip load, normalised to 1 at the tip.
    pub fn tip_load_shape(&self, x: f64) -> f64 {
        let l = self.length_m;
        x * x * (3.0 * l - x) / (2.0 * l * l * l)
    }
}

/// The rail pair of one switch, with its bearer positions.
#[derive(Debug, Clone, PartialEq)]
pub struct RailPair {
    pub vertical: Cantilever,
    pub lateral: Cantilever,
    /// Self weight of the rails, N/m (downward).
    pub self_weight_n_per_m: f64,
    pub fixing_weight_n: f64,
    /// Mass of the rails per metre, kg/m.
    pub mass_kg_per_m: f64,
    pub bearer_x_m: Vec<f64>,
    /// Reverse route's lateral offset at the free end, m.
    pub tip_throw_m: f64,
    /// Lateral position of the unstressed rail, as a fraction of the reverse offset.
    pub neutral_fraction: f64,
}

impl RailPair {
    pub fn new(params: &RailPairParams, bearer_x_m: Vec<f64>, layout: Layout) -> Result<Self, ParamError> {
        let sec = params.validate()?;
        for (i, &x) in bearer_x_m.iter().enumerate() {
            if !(x > 0.0 && x <= params.movable_length_m) {
                return Err(ParamError::new(
                    format!("bearers[{i}].position_m"),
                    format!(
                        "must be in (0, movable_length_m = {}] m, got {x}{}",
                        params.movable_length_m,
                        // A slip only where it lands a bearer pitch or more from the
                        // anchor (assumed: nearer, a mainline route's offset is a
                        // millimetre or so, too little for a cam).
                        crate::error::slip_hint(
                            x,
                            crate::switch::MIN_BEARER_SPACING_M,
                            params.movable_length_m,
                            Unit::Metre
                        )
                    ),
                ));
            }
        }
        // The route is a tip-loaded cantilever's shape, y = δ x²(3L − x)/2L³, and
        // the bearers hold the rail on it out to the outermost, at a; beyond, the
        // rail runs straight. Held at a, its curvature at the anchor is 3 y(a)/a²
        // = 3δ(3L − a)/2L³ per unit of offset from the unstressed line (f of the
        // route's, the larger side in Y), and the foot's edge is the farthest fibre
        // in lateral bending.
        let (l, delta) = (params.movable_length_m, params.tip_throw_m);
        let a = bearer_x_m.iter().copied().fold(0.0f64, f64::max);
        let bent_fraction = layout.neutral_fraction().max(1.0 - layout.neutral_fraction());
        let stress_per_m = params.youngs_modulus_pa * 3.0 * bent_fraction * (3.0 * l - a) / (2.0 * l * l * l)
            * (0.5 * sec.foot_width_m);
        if delta * stress_per_m > RAIL_YIELD_STRESS_PA {
            return Err(ParamError::new(
                "tip_throw_m",
                format!(
                    "the reverse route, {:.0} mm off at the toe, bends the {} rails (held on it out to the bearer at {a} m) to {:.0} MPa at the anchor, past rail steel's yield ({:.0} MPa): this rail and these bearers take at most {:.0} mm of throw (a longer movable_length_m takes more)",
                    1e3 * delta,
                    sec.name,
                    1e-6 * delta * stress_per_m,
                    1e-6 * RAIL_YIELD_STRESS_PA,
                    1e3 * RAIL_YIELD_STRESS_PA / stress_per_m
                ),
            ));
        }
        let n = f64::from(params.rails);
        Ok(Self {
            vertical: Cantilever {
                ei_n_m2: n * params.youngs_modulus_pa * sec.i_vertical_m4,
                length_m: params.movable_length_m,
            },
            lateral: Cantilever {
                ei_n_m2: n * params.youngs_modulus_pa * sec.i_lateral_m4,
                length_m: params.movable_length_m,
            },
            self_weight_n_per_m: n * sec.mass_kg_per_m * GRAVITY_M_S2,
            mass_kg_per_m: n * sec.mass_kg_per_m,
            fixing_weight_n: params.fixing_mass_per_bearer_kg * GRAVITY_M_S2,
            bearer_x_m,
            tip_throw_m: params.tip_throw_m,
            neutral_fraction: layout.neutral_fraction(),
        })
    }

    /// Lateral offset of the reverse route at `x`, m.
    pub fn reverse_offset_m(&self, x: f64) -> f64 {
        self.tip_throw_m * self.lateral.tip_load_shape(x)
    }

    /// The unstressed lateral line at `x`, m from the normal route.
    pub fn neutral_lateral_m(&self, x: f64) -> f64 {
        self.neutral_fraction * self.reverse_offset_m(x)
    }

    /// Vertical deflection at `x` of the rail with no hopper holding it (upward
    /// positive), m, under its self weight, the fixings at every bearer and
    /// `carried_n[i]` more at bearer `i` (a failed bearer's hopper riding on it).
    pub fn free_sag_m(&self, x: f64, carried_n: &[f64]) -> f64 {
        let mut y = -self.vertical.uniform_deflection_m(x, self.self_weight_n_per_m);
        for (i, &a) in self.bearer_x_m.iter().enumerate() {
            let w = self.fixing_weight_n + carried_n.get(i).copied().unwrap_or(0.0);
            y -= w * self.vertical.influence_m_per_n(x, a);
        }
        y
    }

    /// Stiffness of the rail as seen by a working set of bearers, carrying
    /// `carried_n` (per bearer, N) besides its own weight and the fixings', with
    /// the groove floors of the bearers `grooves` under it (see `Supports`).
    pub fn supports(&self, working: &[usize], carried_n: &[f64], grooves: &[usize]) -> Result<Supports, ParamError> {
        if working.is_empty() {
            return Err(ParamError::new("working", "at least one bearer must work"));
        }
        for &w in working.iter().chain(grooves) {
            if w >= self.bearer_x_m.len() {
                return Err(ParamError::new(
                    "working",
                    format!("bearer {} does not exist (switch has {})", w + 1, self.bearer_x_m.len()),
                ));
            }
        }
        if grooves.len() > 31 {
            return Err(ParamError::new("working", "at most 31 failed bearers"));
        }
        if grooves.iter().any(|g| working.contains(g)) {
            return Err(ParamError::new("working", "a working bearer cannot also be failed"));
        }
        let x: Vec<f64> = working.iter().map(|&w| self.bearer_x_m[w]).collect();
        for (i, a) in x.iter().enumerate() {
            if x[..i].iter().any(|b| (a - b).abs() < 1e-6) {
                return Err(ParamError::new("working", "two working bearers at the same position"));
            }
        }
        let invert = |beam: &Cantilever| -> Result<Vec<f64>, ParamError> {
            let k = compliance(beam, &x)
                .cholesky()
                .ok_or_else(|| ParamError::new("working", "rail compliance matrix is singular"))?
                .inverse();
            Ok(k.iter().copied().collect()) // column-major; K is symmetric
        };
        let groove_x_m: Vec<f64> = grooves.iter().map(|&g| self.bearer_x_m[g]).collect();
        // Every set of supporting points is taken from these: their compliance must
        // be positive definite (no two at one place).
        let every: Vec<f64> = x.iter().chain(&groove_x_m).copied().collect();
        if compliance(&self.vertical, &every).cholesky().is_none() {
            return Err(ParamError::new(
                "working",
                "two bearers at the same position (the rail's compliance between them is singular)",
            ));
        }
        let free_sag_m: Vec<f64> = x.iter().map(|&a| self.free_sag_m(a, carried_n)).collect();
        let groove_free_sag_m: Vec<f64> = groove_x_m.iter().map(|&a| self.free_sag_m(a, carried_n)).collect();
        // What a `VerticalSupport` depends on, so one made for other supports is
        // never taken for these.
        let key = {
            use std::hash::{Hash, Hasher};
            let mut h = std::hash::DefaultHasher::new();
            let all = [&x, &groove_x_m, &free_sag_m, &groove_free_sag_m];
            for v in all.iter().flat_map(|v| v.iter()).chain([&self.vertical.ei_n_m2]) {
                v.to_bits().hash(&mut h);
            }
            all.map(|v| v.len()).hash(&mut h);
            h.finish()
        };
        Ok(Supports {
            key,
            working: working.to_vec(),
            x_m: x.clone(),
            vertical: self.vertical,
            k_vertical: invert(&self.vertical)?,
            k_lateral: invert(&self.lateral)?,
            free_sag_m,
            carried_n: carried_n.to_vec(),
            neutral_lateral_m: x.iter().map(|&a| self.neutral_lateral_m(a)).collect(),
            grooves: grooves.to_vec(),
            groove_free_sag_m,
            groove_x_m,
        })
    }

    /// The rail's bending modes between the `working` bearers (cam radii
    /// `cam_radius_m`, one each), carrying `carried_kg` (per bearer) besides its
    /// fixings, as `d` asks for them.
    pub fn modes(
        &self,
        d: &RailDynamicsParams,
        working: &[usize],
        cam_radius_m: &[f64],
        carried_kg: &[f64],
    ) -> Result<RailModes, ParamError> {
        let fixing_kg = self.fixing_weight_n / GRAVITY_M_S2;
        let lumped: Vec<(f64, f64)> = self
            .bearer_x_m
            .iter()
            .enumerate()
            .map(|(i, &x)| (x, fixing_kg + carried_kg.get(i).copied().unwrap_or(0.0)))
            .collect();
        let x: Vec<f64> = working.iter().map(|&w| self.bearer_x_m[w]).collect();
        let plane = |beam: &Cantilever| {
            plane_modes(
                beam.ei_n_m2,
                self.mass_kg_per_m,
                beam.length_m,
                &lumped,
                &x,
                cam_radius_m,
                d.modes,
            )
        };
        Ok(RailModes {
            vertical: plane(&self.vertical)?,
            lateral: plane(&self.lateral)?,
            damping_ratio: d.damping_ratio,
        })
    }

    /// The rail's lateral position at `x`, m from the normal route, where it is
    /// held at `pins` (each a position and the lateral position there, m) and
    /// free of load elsewhere: beyond the last pin it runs straight.
    pub fn lateral_through_m(&self, pins: &[(f64, f64)], x: f64) -> Result<f64, ParamError> {
        let at: Vec<f64> = pins.iter().map(|p| p.0).collect();
        let offset = DVector::from_iterator(pins.len(), pins.iter().map(|&(a, y)| y - self.neutral_lateral_m(a)));
        let force_n = self.lateral_forces_n(&at, &offset)?;
        let bent: f64 = (at.iter().zip(force_n.iter()))
            .map(|(&a, f)| f * self.lateral.influence_m_per_n(x, a))
            .sum();
        Ok(self.neutral_lateral_m(x) + bent)
    }

    /// The rail's lateral stiffness at `x` where it is held at `pins_x` (a force
    /// at `x` over the deflection it makes there), N/m.
    pub fn lateral_stiffness_at(&self, pins_x: &[f64], x: f64) -> Result<f64, ParamError> {
        let own = self.lateral.influence_m_per_n(x, x);
        if pins_x.is_empty() {
            return Ok(1.0 / own);
        }
        let cross = DVector::from_iterator(
            pins_x.len(),
            pins_x.iter().map(|&a| self.lateral.influence_m_per_n(x, a)),
        );
        let held = self.lateral_forces_n(pins_x, &cross)?;
        Ok(1.0 / (own - cross.dot(&held)))
    }

    /// The lateral forces at `pins_x` that deflect the rail there by `deflection_m`.
    fn lateral_forces_n(&self, pins_x: &[f64], deflection_m: &DVector<f64>) -> Result<DVector<f64>, ParamError> {
        Ok(compliance(&self.lateral, pins_x)
            .cholesky()
            .ok_or_else(|| ParamError::new("working", "two bearers at the same position"))?
            .solve(deflection_m))
    }

    /// Deflected shape at `x` under the support loads of `sup` (vertical up, lateral
    /// from the normal route), m.
    pub fn shape_at(&self, sup: &Supports, loads: &RailLoads, x: f64) -> (f64, f64) {
        let mut v = self.free_sag_m(x, &sup.carried_n);
        let mut h = self.neutral_lateral_m(x);
        for (j, &a) in sup.x_m.iter().enumerate() {
            v += loads.vertical_n[j] * self.vertical.influence_m_per_n(x, a);
            h += loads.lateral_n[j] * self.lateral.influence_m_per_n(x, a);
        }
        for (g, &a) in sup.groove_x_m.iter().enumerate() {
            v += loads.groove_n.get(g).copied().unwrap_or(0.0) * self.vertical.influence_m_per_n(x, a);
        }
        (v, h)
    }
}

/// Loads on the working bearers (in the order of `Supports::working`): the rail's
/// push down on each hopper `P_v` and towards its unstressed line `P_h`, N; and
/// the push of each groove floor up on the rail (in the order of
/// `Supports::grooves`, 0 where it does not touch), N.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RailLoads {
    pub vertical_n: Vec<f64>,
    pub lateral_n: Vec<f64>,
    pub groove_n: Vec<f64>,
}

/// Compliance matrix of a cantilever between points `x`, m/N.
fn compliance(beam: &Cantilever, x: &[f64]) -> DMatrix<f64> {
    DMatrix::from_fn(x.len(), x.len(), |i, j| beam.influence_m_per_n(x[i], x[j]))
}

/// The rail stiffness seen by one working set, precomputed so that each time step
/// costs two small matrix-vector products (and a rebuild when a floor touches
/// down or lifts off, below).
///
/// Besides the working hoppers, the rail may rest on the groove floors of failed
/// bearers whose hoppers ride with it (`FailedBearer::Free`): the hopper is clipped
/// to the rail and cannot sink below its groove. A floor is a rigid, frictionless,
/// one-sided support at the groove's height (vertical 0): it pushes up on the
/// rail where the working hoppers alone would let the rail sag below it, which
/// happens near the locked positions (mid-stroke the working hoppers hold the
/// rail tens of millimetres above it), and lets go, its push falling to zero, as
/// they lift the rail off. Its lateral hold is not modelled in the loads: the
/// working hoppers keep the rail on its route, and the floor takes only vertical
/// load (the groove's shape, which would say how much lateral load it takes, is
/// not given). Where the rail is locked, `Switch::toe_gap_m` counts a seated
/// failed hopper as holding the rail on its route, as its groove would.
/// Which floors touch is found per state (`settle`), so the rail's potential
/// energy stays continuous and smooth across a touch-down and a lift-off. (With
/// `rail.dynamics` the bending modes are the rail's between the working hoppers:
/// a floor holds the quasi-static shape, not the modes.)
#[derive(Debug, Clone, PartialEq)]
pub struct Supports {
    /// Identifies this set of supports (by content) to a `VerticalSupport` made for it.
    key: u64,
    pub working: Vec<usize>,
    pub x_m: Vec<f64>,
    vertical: Cantilever,
    /// Held by the working hoppers alone.
    k_vertical: Vec<f64>,
    k_lateral: Vec<f64>,
    free_sag_m: Vec<f64>,
    neutral_lateral_m: Vec<f64>,
    /// Loads the rail carries at each bearer besides its fixings, N.
    carried_n: Vec<f64>,
    /// The failed bearers whose groove floors may hold the rail, their positions
    /// and the rail's free sag there, m.
    pub grooves: Vec<usize>,
    pub groove_x_m: Vec<f64>,
    groove_free_sag_m: Vec<f64>,
}

/// The rail's vertical support with some groove floors touching: the stiffness
/// and shape the working hoppers see, condensed. With floors `G` holding the rail
/// at height 0 and the hoppers imposing `y` at the working bearers `W`, the loads
/// are `P_W = K_WW (y − f')`, where `K` inverts the compliance between all the
/// supporting points, and `f'` is the rail's shape at `W` with only the floors
/// holding it; its energy is `½ (y − f')ᵀ K_WW (y − f') + E_G`, `E_G` what
/// holding it on the floors alone stores.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VerticalSupport {
    /// The `Supports` this was made for.
    key: u64,
    /// Bit `g` set: `Supports::grooves[g]`'s floor touches.
    pub engaged: u32,
    n: usize,
    /// `K_WW`, row-major, N/m.
    k: Vec<f64>,
    /// `f'`, m.
    free_m: Vec<f64>,
    offset_j: f64,
    /// Per groove, affine in `y` (row `g` of `groove_row`, plus `groove_const[g]`):
    /// a touching floor's push up on the rail, N; an open one's gap to the rail, m.
    /// Either below zero means the set of touching floors must change.
    groove_row: Vec<f64>,
    groove_const: Vec<f64>,
}

impl VerticalSupport {
    pub fn k(&self, i: usize, j: usize) -> f64 {
        self.k[i * self.n + j]
    }

    /// `K_WW`, row-major, N/m.
    pub(crate) fn k_matrix(&self) -> &[f64] {
        &self.k
    }

    fn groove_value(&self, g: usize, vertical_m: &[f64]) -> f64 {
        let row = &self.groove_row[g * self.n..(g + 1) * self.n];
        self.groove_const[g] + row.iter().zip(vertical_m).map(|(a, y)| a * y).sum::<f64>()
    }
}

impl Supports {
    pub fn len(&self) -> usize {
        self.working.len()
    }

    pub fn is_empty(&self) -> bool {
        self.working.is_empty()
    }

    /// Vertical stiffness between working hoppers with no groove floor touching, N/m.
    pub fn k_vertical(&self, i: usize, j: usize) -> f64 {
        self.k_vertical[i * self.len() + j]
    }

    pub fn k_lateral(&self, i: usize, j: usize) -> f64 {
        self.k_lateral[i * self.len() + j]
    }

    /// Lateral stiffness between working hoppers, row-major, N/m.
    pub(crate) fn k_lateral_matrix(&self) -> &[f64] {
        &self.k_lateral
    }

    /// The vertical support with the floors `engaged` (bits of `grooves`) touching.
    pub fn vertical_support(&self, engaged: u32) -> VerticalSupport {
        let n = self.len();
        let ng = self.grooves.len();
        let on: Vec<usize> = (0..ng).filter(|g| engaged & (1 << g) != 0).collect();
        // The supporting points: working hoppers, then the touching floors.
        let mut xs = self.x_m.clone();
        xs.extend(on.iter().map(|&g| self.groove_x_m[g]));
        let beam = &self.vertical;
        let (k_all, reactions_g) = if on.is_empty() {
            (DMatrix::from_row_slice(n, n, &self.k_vertical), Vec::new())
        } else {
            // `supports` factored the compliance over every working and groove
            // point; any set of them is a principal submatrix of it, so positive
            // definite too.
            #[allow(clippy::expect_used)]
            let k_all = compliance(beam, &xs)
                .cholesky()
                .expect("a principal submatrix of a positive definite compliance (checked in `supports`)")
                .inverse();
            // The floors alone: their pushes R from C_GG R = −f_G.
            let xg: Vec<f64> = on.iter().map(|&g| self.groove_x_m[g]).collect();
            let fg = nalgebra::DVector::from_iterator(on.len(), on.iter().map(|&g| -self.groove_free_sag_m[g]));
            #[allow(clippy::expect_used)]
            let r = compliance(beam, &xg)
                .cholesky()
                .expect("a principal submatrix of a positive definite compliance (checked in `supports`)")
                .solve(&fg);
            (k_all, r.iter().copied().collect())
        };
        // f': the rail's shape at W on the floors alone; E_G = ½ Rᵀ (−f_G).
        let free_m: Vec<f64> = (0..n)
            .map(|i| {
                self.free_sag_m[i]
                    + on.iter()
                        .zip(&reactions_g)
                        .map(|(&g, r)| r * beam.influence_m_per_n(self.x_m[i], self.groove_x_m[g]))
                        .sum::<f64>()
            })
            .collect();
        let offset_j = 0.5
            * on.iter()
                .zip(&reactions_g)
                .map(|(&g, r)| -r * self.groove_free_sag_m[g])
                .sum::<f64>();
        let k: Vec<f64> = (0..n * n).map(|ij| k_all[(ij / n, ij % n)]).collect();
        // Every point's load, affine in y: P_s = Σ_j K_sj (y_j − f'_j) + R_s.
        let p_row = |s: usize, j: usize| k_all[(s, j)];
        let p_const = |s: usize| {
            let base = if s >= n { reactions_g[s - n] } else { 0.0 };
            base - (0..n).map(|j| k_all[(s, j)] * free_m[j]).sum::<f64>()
        };
        let mut groove_row = vec![0.0; ng * n];
        let mut groove_const = vec![0.0; ng];
        for g in 0..ng {
            let row = &mut groove_row[g * n..(g + 1) * n];
            if let Some(pos) = on.iter().position(|&o| o == g) {
                let s = n + pos;
                for (j, a) in row.iter_mut().enumerate() {
                    *a = p_row(s, j);
                }
                groove_const[g] = p_const(s);
            } else {
                // The gap: the rail's height over the floor, its free sag plus every
                // supporting point's load through the beam.
                let xg = self.groove_x_m[g];
                groove_const[g] = self.groove_free_sag_m[g];
                for (s, &xsup) in xs.iter().enumerate() {
                    let w = beam.influence_m_per_n(xg, xsup);
                    groove_const[g] += w * p_const(s);
                    for (j, a) in row.iter_mut().enumerate() {
                        *a += w * p_row(s, j);
                    }
                }
            }
        }
        VerticalSupport {
            key: self.key,
            engaged,
            n,
            k,
            free_m,
            offset_j,
            groove_row,
            groove_const,
        }
    }

    /// Make `vs` the vertical support for hoppers at heights `vertical_m`: the floors
    /// touching are those that push up on the rail or that it would sink below.
    /// This is a linear complementarity problem with a positive definite matrix
    /// (the compliance between the floors), so exactly one set of touching floors
    /// is consistent, and Murty's least-index rule finds it in finitely many flips
    /// from any start: flip the first floor whose push or gap is negative, again,
    /// until none is. From the last state's set (the warm start every time step
    /// has) that is none or one flip. A push below a micronewton or a gap below a
    /// picometre counts as zero, so rounding at a touch-down does not flip a
    /// floor back and forth. Returns whether it settled (it always does, within
    /// the bound that guards against a defect here).
    pub fn settle(&self, vertical_m: &[f64], vs: &mut VerticalSupport) -> bool {
        if vs.key != self.key {
            *vs = self.vertical_support(0);
        }
        let ng = self.grooves.len();
        for _ in 0..(8 * ng + (1 << ng.min(12))) {
            let violated = (0..ng).find(|&g| {
                let tolerance = if vs.engaged & (1 << g) != 0 { 1e-6 } else { 1e-12 };
                vs.groove_value(g, vertical_m) < -tolerance
            });
            let Some(g) = violated else { return true };
            *vs = self.vertical_support(vs.engaged ^ (1 << g));
        }
        false
    }

    /// Loads for imposed hopper positions (vertical up, lateral from the normal
    /// route) on the vertical support `vs` (settled for them), written into `out`
    /// (allocation-free; a change of touching floors in `settle` rebuilds `vs`).
    pub fn loads_into(&self, vs: &VerticalSupport, vertical_m: &[f64], lateral_m: &[f64], out: &mut RailLoads) {
        debug_assert_eq!(vs.key, self.key, "a vertical support made for other supports");
        let n = self.len();
        if out.vertical_n.len() != n || out.groove_n.len() != self.grooves.len() {
            out.vertical_n.resize(n, 0.0);
            out.lateral_n.resize(n, 0.0);
            out.groove_n.resize(self.grooves.len(), 0.0);
        }
        // Every slice cut to `n` first: the time step's loop without bounds checks.
        let (v, v0) = (&vertical_m[..n], &vs.free_m[..n]);
        let (h, h0) = (&lateral_m[..n], &self.neutral_lateral_m[..n]);
        let (kv, kh) = (&vs.k[..n * n], &self.k_lateral[..n * n]);
        let (pv_out, ph_out) = (&mut out.vertical_n[..n], &mut out.lateral_n[..n]);
        for i in 0..n {
            let (kv, kh) = (&kv[i * n..][..n], &kh[i * n..][..n]);
            let (mut pv, mut ph) = (0.0, 0.0);
            for j in 0..n {
                pv += kv[j] * (v[j] - v0[j]);
                ph += kh[j] * (h[j] - h0[j]);
            }
            (pv_out[i], ph_out[i]) = (pv, ph);
        }
        for (g, p) in out.groove_n.iter_mut().enumerate() {
            *p = if vs.engaged & (1 << g) != 0 {
                vs.groove_value(g, vertical_m)
            } else {
                0.0
            };
        }
    }

    /// Loads for imposed hopper positions, the touching floors found for them.
    pub fn loads(&self, vertical_m: &[f64], lateral_m: &[f64]) -> RailLoads {
        let mut vs = self.vertical_support(0);
        let settled = self.settle(vertical_m, &mut vs);
        debug_assert!(settled, "the floors' contact did not settle");
        let mut out = RailLoads::default();
        self.loads_into(&vs, vertical_m, lateral_m, &mut out);
        out
    }

    /// Elastic and gravitational energy of the rail relative to its free state on
    /// the vertical support `vs` (settled for these positions), J: a potential whose
    /// gradient is the loads.
    pub fn energy_j(&self, vs: &VerticalSupport, vertical_m: &[f64], lateral_m: &[f64]) -> f64 {
        debug_assert_eq!(vs.key, self.key, "a vertical support made for other supports");
        let n = self.len();
        let mut e = vs.offset_j;
        for i in 0..n {
            for j in 0..n {
                e += 0.5 * vs.k[i * n + j] * (vertical_m[i] - vs.free_m[i]) * (vertical_m[j] - vs.free_m[j]);
                e += 0.5
                    * self.k_lateral[i * n + j]
                    * (lateral_m[i] - self.neutral_lateral_m[i])
                    * (lateral_m[j] - self.neutral_lateral_m[j]);
            }
        }
        e
    }
}
