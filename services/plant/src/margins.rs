//! Torque margins: could the switch still throw in its target time, and how close
//! to the limit does each bearer come, for each failure scenario?
//!
//! For a working set, along the throw trajectory (the controller's minimum-jerk
//! move over the target time) each working bearer must give the quasi-static
//! motor torque for its share of the rail load (times the bearer's rail-load
//! factor, 1 as designed), plus the trajectory's inertia torque and the viscous
//! friction of motor, gearhead, rack and cams at the trajectory's speed. Its drive can give `K_t · min(I_limit, (V_supply − K_v ω_m) / R(τ))`
//! at the trajectory's motor speed `ω_m` (the supply, less back-emf, across the hot
//! winding). The margin is available minus required; its minimum over the stroke,
//! and where it occurs, is the answer. A negative minimum means the throw in the
//! target time is not possible (the drive saturates and the throw runs late).
//!
//! With a twin's estimates, each margin carries the standard uncertainty its
//! bearer's factors give it and, for what is not estimated, the switch file's
//! tolerances (`margins_with_uncertainty`); a scenario whose verdict that does
//! not support either way is `uncertain`.

use serde::Serialize;

use crate::condition::{Condition, FRICTION_FACTOR_RANGE, MOTOR_CONSTANT_FACTOR_RANGE, RESISTANCE_FACTOR_RANGE};
use crate::control::Trajectory;
use crate::error::ParamError;
use crate::quasi_static::{Direction, profile};
use crate::switch::{Bearer, Switch};

/// A failure scenario: which bearers work.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Scenario {
    /// `all`, `without bearer N`, `only bearer N`.
    pub name: String,
    /// Working bearers, numbered from 1.
    pub working: Vec<usize>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BearerMargin {
    pub bearer: usize,
    /// Minimum over the stroke of available minus required motor torque, N·m.
    pub min_margin_nm: f64,
    /// Cam angle where the minimum occurs, rad.
    pub at_cam_angle_rad: f64,
    pub required_nm: f64,
    pub available_nm: f64,
    /// The minimum's standard uncertainty from the bearer's estimated factors and
    /// the definition's tolerances (`DefinitionTolerance`), N·m; none as designed
    /// (and, in JSON, where the estimates give no finite one: its scenario is then
    /// `uncertain`).
    pub sigma_nm: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioMargin {
    pub scenario: Scenario,
    pub bearers: Vec<BearerMargin>,
    /// Every working bearer keeps a positive margin along the whole stroke.
    pub throw_in_target_time: bool,
    /// With the working cams locked reverse, how far the rail's toe stands from
    /// its route, m (`Switch::toe_gap_m`).
    pub toe_gap_m: f64,
    /// The toe within `TOE_GAP_TOLERANCE_M`: a throw in this scenario sets the
    /// route (else the cams lock but the toe stands open, whatever the torques:
    /// no hopper, working or failed in its groove, holds the rail near the toe).
    pub sets_route: bool,
    /// Neither is every working bearer's margin more than `DECIDED_SIGMAS` of its σ
    /// above zero, nor any one's that far below: its σ does not support
    /// `throw_in_target_time` either way.
    pub uncertain: bool,
}

/// How many standard uncertainties from zero a margin must be for it to decide a
/// scenario's verdict (about 95 % two-sided, for a normal error).
pub const DECIDED_SIGMAS: f64 = 2.0;

/// The standard uncertainty of a bearer's `AsFound` factors (its estimates' σ,
/// or how far they move from throw to throw: `Monitor::scatter`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct FoundSigma {
    pub friction_factor: f64,
    pub resistance_factor: f64,
    pub motor_constant_factor: f64,
    pub load_factor: f64,
}

impl FoundSigma {
    /// Factor by factor, the wider of the two.
    pub fn wider(self, o: Self) -> Self {
        Self {
            friction_factor: self.friction_factor.max(o.friction_factor),
            resistance_factor: self.resistance_factor.max(o.resistance_factor),
            motor_constant_factor: self.motor_constant_factor.max(o.motor_constant_factor),
            load_factor: self.load_factor.max(o.load_factor),
        }
    }
}

/// A factor of `AsFound`, its σ in `FoundSigma`, and the largest value it takes.
type Factor = (fn(&mut AsFound) -> &mut f64, fn(&FoundSigma) -> f64, f64);

const FACTORS: [Factor; 4] = [
    (
        |f| &mut f.condition.friction_factor,
        |s| s.friction_factor,
        FRICTION_FACTOR_RANGE.1,
    ),
    (
        |f| &mut f.condition.resistance_factor,
        |s| s.resistance_factor,
        RESISTANCE_FACTOR_RANGE.1,
    ),
    (
        |f| &mut f.condition.motor_constant_factor,
        |s| s.motor_constant_factor,
        MOTOR_CONSTANT_FACTOR_RANGE.1,
    ),
    (|f| &mut f.load_factor, |s| s.load_factor, f64::INFINITY),
];

/// `margins_as_found`, each bearer's margin with its standard uncertainty from
/// `sigma[b]` (none for a bearer without one) and from the switch's
/// `params.tolerance` (what the twin does not estimate), to first order: each factor
/// moved a little on every bearer at once (the margins are near linear in it,
/// and a bearer's margin moves with its own factors only: the rail's shares do
/// not depend on them), the factors' errors taken as independent.
pub fn margins_with_uncertainty(
    switch: &Switch,
    at: Conditions,
    found: &[AsFound],
    sigma: &[FoundSigma],
) -> Result<Vec<ScenarioMargin>, ParamError> {
    let mut out = margins_as_found(switch, at, found)?;
    let mut variance: Vec<Vec<f64>> = out.iter().map(|s| vec![0.0; s.bearers.len()]).collect();
    for (factor, sigma_of, max) in FACTORS {
        let mut moved = found.to_vec();
        let steps: Vec<f64> = (moved.iter_mut())
            .map(|f| {
                let x = factor(f);
                // Inwards at the top of its range.
                let h = 0.01 * x.abs().max(0.1);
                let h = if *x + h <= max { h } else { -h };
                *x += h;
                h
            })
            .collect();
        let m = margins_as_found(switch, at, &moved)?;
        add_variance(&out, &m, &mut variance, |b| {
            Some((*steps.get(b)?, sigma_of(sigma.get(b)?)))
        });
    }
    // What is not estimated: the switch off its definition within its tolerances,
    // each a uniform spread (σ = half-width / √3), moved a hundredth of itself.
    let tol = switch.params.tolerance;
    let third = 1.0 / 3.0_f64.sqrt();
    let terms = [
        (tol.gearhead_efficiency_abs * third, Tolerance::GearheadEfficiency),
        (tol.hopper_mass * third, Tolerance::HopperMass),
        (tol.rail_stiffness * third, Tolerance::RailStiffness),
    ];
    for (sd, what) in terms.into_iter().filter(|t| t.0 > 0.0) {
        let (moved, h) = what.moved(switch, 0.01 * sd)?;
        let m = margins_as_found(&moved, at, found)?;
        add_variance(&out, &m, &mut variance, |_| Some((h, sd)));
    }
    for (s, v) in out.iter_mut().zip(variance) {
        for (b, v) in s.bearers.iter_mut().zip(v) {
            // Only for a bearer with both its factors and their σ.
            b.sigma_nm = (sigma.len().min(found.len()) >= b.bearer).then(|| v.sqrt());
        }
        // It throws only if every bearer can, and cannot if any one cannot: one
        // margin clearly below zero decides it whatever the others' σ. A σ that is
        // not finite (an estimate with no support) decides nothing.
        let beyond = |b: &BearerMargin, sign: f64| {
            sign * b.min_margin_nm > 0.0 && b.sigma_nm.is_none_or(|sd| b.min_margin_nm.abs() > DECIDED_SIGMAS * sd)
        };
        let cannot = s.bearers.iter().any(|b| beyond(b, -1.0));
        let can = s.bearers.iter().all(|b| beyond(b, 1.0));
        s.uncertain = !(cannot || can);
    }
    Ok(out)
}

/// Each bearer's margin's variance from one quantity moved: `(Δm / h · σ)²` with
/// `step_sigma(b)` its step `h` and σ for bearer `b` (from 0), where it has them.
fn add_variance(
    out: &[ScenarioMargin],
    moved: &[ScenarioMargin],
    variance: &mut [Vec<f64>],
    step_sigma: impl Fn(usize) -> Option<(f64, f64)>,
) {
    for ((o, m), v) in out.iter().zip(moved).zip(variance) {
        for ((bo, bm), v) in o.bearers.iter().zip(&m.bearers).zip(v) {
            if let Some((h, s)) = step_sigma(bo.bearer - 1) {
                *v += ((bm.min_margin_nm - bo.min_margin_nm) / h * s).powi(2);
            }
        }
    }
}

/// A part of the switch its twin does not estimate (`DefinitionTolerance`).
#[derive(Debug, Clone, Copy)]
enum Tolerance {
    GearheadEfficiency,
    HopperMass,
    RailStiffness,
}

impl Tolerance {
    /// The switch with this part moved by about `step`, and the step taken:
    /// absolute for the efficiency, relative for the others. Every bearer's at
    /// once, as one shift of the switch: with every bearer working a bearer's
    /// margin moves with its own gearhead and hopper only (the rail's shares are
    /// set by where the hoppers are), but a failed bearer's hopper riding on the
    /// rail, or its drivetrain dragged, loads the others, and that part is added
    /// to theirs with its sign rather than in quadrature as independent units'
    /// would be.
    fn moved(self, switch: &Switch, step: f64) -> Result<(Switch, f64), ParamError> {
        let mut moved = switch.clone();
        match self {
            Self::GearheadEfficiency => {
                // Downwards where up would pass 1.
                let h = if switch.bearers.iter().all(|b| b.gearhead.efficiency + step <= 1.0) {
                    step
                } else {
                    -step
                };
                for b in &mut moved.bearers {
                    let mut g = b.gearhead.clone();
                    g.efficiency += h;
                    *b = Bearer::new(b.position_m, b.motor.clone(), g, b.linkage.clone(), b.cam.clone());
                }
                Ok((moved, h))
            }
            Self::HopperMass => {
                for b in &mut moved.bearers {
                    let mut c = b.cam.clone();
                    c.hopper_mass_kg *= 1.0 + step;
                    *b = Bearer::new(b.position_m, b.motor.clone(), b.gearhead.clone(), b.linkage.clone(), c);
                }
                Ok((moved, step))
            }
            Self::RailStiffness => {
                // The rail anew; the bearers as they are (their conditions in them).
                moved.params.rail.youngs_modulus_pa *= 1.0 + step;
                let x_m = switch.rail.bearer_x_m.clone();
                moved.rail = crate::rail::RailPair::new(&moved.params.rail, x_m, moved.params.layout)?;
                Ok((moved, step))
            }
        }
    }
}

/// Operating conditions the margins are computed at.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Conditions {
    pub supply_voltage_v: f64,
    pub winding_temperature_c: f64,
}

/// A bearer as found rather than as designed (a twin's estimates).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AsFound {
    /// Friction, backlash and winding resistance (`Condition::apply` to the design).
    pub condition: Condition,
    /// Multiplies the rail's static load on this bearer's cams (1 as designed).
    pub load_factor: f64,
    /// Its winding temperature, °C.
    pub winding_temperature_c: f64,
}

/// All scenarios of an N-bearer switch: all working, each N-1, each alone.
pub fn scenarios(n: usize) -> Vec<Scenario> {
    let mut out = vec![Scenario {
        name: "all".into(),
        working: (1..=n).collect(),
    }];
    if n > 1 {
        for b in 1..=n {
            out.push(Scenario {
                name: format!("without bearer {b}"),
                working: (1..=n).filter(|&k| k != b).collect(),
            });
        }
        for b in 1..=n {
            out.push(Scenario {
                name: format!("only bearer {b}"),
                working: vec![b],
            });
        }
    }
    out
}

/// Margins of every scenario for a throw normal to reverse, as designed.
pub fn margins(switch: &Switch, at: Conditions) -> Result<Vec<ScenarioMargin>, ParamError> {
    margins_as_found(switch, at, &[])
}

/// Margins of every scenario with bearers as found (`found[b]` for bearer `b`
/// from 0; missing entries are as designed at `at.winding_temperature_c`).
pub fn margins_as_found(switch: &Switch, at: Conditions, found: &[AsFound]) -> Result<Vec<ScenarioMargin>, ParamError> {
    let mut switch = switch.clone();
    for (b, f) in found.iter().enumerate().take(switch.bearers.len()) {
        f.condition.validate()?;
        // The friction estimate is what the bearer shows now, temperature and all.
        switch.bearers[b] = f
            .condition
            .apply(&switch.bearers[b], crate::units::REFERENCE_TEMPERATURE_C);
    }
    let switch = &switch;
    let points = 181;
    let tr = Trajectory {
        from_rad: 0.0,
        to_rad: std::f64::consts::PI,
        start_s: 0.0,
        duration_s: switch.params.control.throw_time_s,
    };
    // Sample the trajectory in time; profile angles follow it.
    let samples: Vec<(f64, f64, f64)> = (0..points)
        .map(|k| tr.at(tr.duration_s * k as f64 / (points - 1) as f64))
        .collect();
    let angles: Vec<f64> = samples.iter().map(|s| s.0).collect();
    let limit = switch.params.drive.current_limit_a;
    let mut out = Vec::new();
    for sc in scenarios(switch.bearers.len()) {
        let working: Vec<usize> = sc.working.iter().map(|b| b - 1).collect();
        let prof = profile(switch, &working, &angles, Direction::NormalToReverse)?;
        let mut bearers = Vec::new();
        for bp in &prof.bearers {
            let b = &switch.bearers[bp.bearer - 1];
            let (m, k) = (&b.motor, b.motor_per_cam());
            let f = found.get(bp.bearer - 1);
            let load_factor = f.map_or(1.0, |f| f.load_factor);
            let r = m.resistance_ohm(f.map_or(at.winding_temperature_c, |f| f.winding_temperature_c));
            // Viscous friction at the motor: motor and gearhead at ω_m, cams and rack
            // at ω_c through the gearhead (which they load, so over η).
            let friction_nm_s = m.viscous_friction_nm_s_per_rad
                + b.gearhead.viscous_damping_nm_s_per_rad
                + b.cam_side_friction_nm_s_per_rad() / (k * k * b.gearhead.efficiency);
            let inertia = m.rotor_inertia_kg_m2 + b.gearhead.input_inertia_kg_m2 + b.cam_side_inertia_kg_m2() / (k * k);
            let mut best = BearerMargin {
                bearer: bp.bearer,
                min_margin_nm: f64::INFINITY,
                at_cam_angle_rad: 0.0,
                required_nm: 0.0,
                available_nm: 0.0,
                sigma_nm: None,
            };
            for (i, &(theta, omega, alpha)) in samples.iter().enumerate() {
                let speed = omega * k;
                let required = load_factor * bp.motor_torque_nm[i] + inertia * alpha * k + friction_nm_s * speed;
                let available =
                    m.torque_constant_nm_per_a * limit.min((at.supply_voltage_v - m.back_emf_v_s_per_rad * speed) / r);
                let margin = available - required;
                if margin < best.min_margin_nm {
                    best = BearerMargin {
                        bearer: bp.bearer,
                        min_margin_nm: margin,
                        at_cam_angle_rad: theta,
                        required_nm: required,
                        available_nm: available,
                        sigma_nm: None,
                    };
                }
            }
            bearers.push(best);
        }
        let ok = bearers.iter().all(|b| b.min_margin_nm > 0.0);
        let (toe_gap_m, _) = switch.locked_toe_gaps_m(&working, crate::cam::LockState::Reverse)?;
        out.push(ScenarioMargin {
            scenario: sc,
            bearers,
            throw_in_target_time: ok,
            toe_gap_m,
            sets_route: toe_gap_m <= crate::switch::TOE_GAP_TOLERANCE_M,
            uncertain: false,
        });
    }
    Ok(out)
}
