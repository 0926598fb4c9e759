//! Time integration of a whole switch.
//!
//! # Why this integrator
//!
//! The drivetrain is stiff: the armature's `L/R` is a few ms, the motor-gearhead
//! shaft rings at kHz, and tooth and groove contacts are stiffer still, while a
//! twin must advance one step per 1 kHz telemetry sample. Explicit schemes would
//! need sub-steps of microseconds. So each bearer's drivetrain (armature, rotor,
//! shaft, gearhead, backlash contact, rack and cams, end stops) is advanced by
//! **linearly implicit (backward) Euler**: L-stable, so the stiff modes are damped
//! rather than amplified at any step, and for this chain the implicit system is
//! tridiagonal in `(I_a, ω_m, ω_gi, ω_c)` and solved exactly in a few dozen flops
//! (no pivoting needed: every diagonal carries `J/h` or `L/h`, which dominates).
//! Contacts are piecewise linear; their mode (free, or in contact on either flank)
//! is chosen by an active-set pass: solve, check the mode at the end of the step,
//! re-solve if it changed.
//!
//! The rail couples the bearers but is soft by comparison (its torsional stiffness
//! at a cam is ~10² N·m/rad), so its load enters each bearer's solve from the start
//! of the step, corrected by half its stiffness times the step's rotation, which
//! makes the rail's work over a step equal its change in potential energy to third
//! order (the energy balance test checks this). Temperatures change over minutes
//! and are advanced explicitly.

use serde::{Deserialize, Serialize};

use crate::cam::{CamHopperParams, LockState, NORMAL_RAD, REVERSE_RAD};
use crate::condition::Condition;
use crate::control::{ControlInputs, ControllerState, Trajectory, cascade};
use crate::error::ParamError;
use crate::gearhead::{GearheadState, LossBand};
use crate::linkage::LinkageParams;
use crate::motor::MotorState;
use crate::quasi_static::{Direction, profile, stroke_angles};
use crate::rail::Supports;
use crate::rail_modes::{PlaneState, RailModes};
use crate::switch::{Bearer, FailedBearer, LoadState, Switch};

/// The numerical loss a drivetrain step may have before it is refined, as a
/// fraction of the drive's largest electrical power (supply times current limit):
/// 0.1 %, so that even a throw refined nowhere could lose at most a few percent,
/// and in practice only impacts come near it.
const STEP_LOSS_FRACTION: f64 = 1e-3;

/// The longest step a caller may ask for, s (10 Hz telemetry); longer steps than
/// `SwitchSim::stable_step_s` are cut into sub-steps.
pub const MAX_STEP_S: f64 = 0.1;

/// The shortest, s: the drivetrain's step is implicit and needs nothing finer, so
/// a shorter one only costs time (a 2 s throw at 10 µs is 200,000 steps, a
/// second's work; at 1 ns it would be hours).
pub const MIN_STEP_S: f64 = 1e-5;

/// Stiffness and damping tying a back-driven failed bearer's cam to the working
/// bearers' through the rail, N·m/rad and N·m·s/rad. The rail is locally much
/// stiffer than the failed drivetrain's drag, so the exact value matters little.
const BACK_DRIVE_TIE_NM_PER_RAD: f64 = 2.0e4;
const BACK_DRIVE_TIE_DAMPING_NM_S_PER_RAD: f64 = 50.0;

/// Passes of the cams and the rail's modes over one sub-step, at most, and the
/// change in the modal load between passes that ends them early (relative to the
/// largest load, or 1 N). Three passes converge the case study to 1e-9.
const RAIL_COUPLING_PASSES: usize = 8;
const RAIL_COUPLING_TOLERANCE: f64 = 1e-9;
/// A sub-step whose cams and rail modes do not agree is taken again in halves, at
/// most this many times (down to a sixteenth).
const RAIL_COUPLING_HALVINGS: usize = 4;

/// The state of one actuator-bearer.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BearerState {
    pub motor: MotorState,
    pub gear: GearheadState,
    pub cam_angle_rad: f64,
    pub cam_speed_rad_s: f64,
    pub controller: ControllerState,
    /// Terminal voltage over the last step, V (0 when open circuit).
    pub voltage_v: f64,
    /// Rack contact force at the end of the last step, N (sets the size of the
    /// gearhead's efficiency loss on the next).
    pub contact_force_n: f64,
}

/// Quantities derived at the end of a step, per bearer (zero for a failed one
/// where they do not apply).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BearerOutputs {
    pub shaft_torque_nm: f64,
    pub contact_force_n: f64,
    /// Eq. (10): static cam torque plus cam/hopper inertia and friction, N·m.
    pub cam_torque_nm: f64,
    /// The static part of eq. (10), N·m.
    pub static_cam_torque_nm: f64,
    pub p_v_n: f64,
    pub p_h_n: f64,
}

/// A measurement correction of one bearer's state, added to it (`SwitchSim::correct`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StateCorrection {
    pub current_a: f64,
    pub motor_speed_rad_s: f64,
    pub cam_angle_rad: f64,
}

/// Energy that entered or left the drivetrains since the simulation began, J.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EnergyLedger {
    pub electrical_in_j: f64,
    pub copper_j: f64,
    pub motor_friction_j: f64,
    pub shaft_damping_j: f64,
    pub gear_viscous_j: f64,
    pub gear_efficiency_j: f64,
    pub contact_damping_j: f64,
    pub cam_friction_j: f64,
    pub end_stop_damping_j: f64,
    /// The rail's modal damping (`rail.dynamics`), J.
    #[serde(default)]
    pub rail_damping_j: f64,
    /// Electrical power the back-emf takes beyond the mechanical power the torque
    /// gives, `(K_e − K_t) ω I`, J: zero for an ideal machine (`K_t = K_e` in SI),
    /// the books of a motor whose two constants are given apart.
    #[serde(default)]
    pub motor_conversion_j: f64,
    /// The winding's `½ L I²` when its bridge opens with current in it (an open
    /// circuit holds the current at zero): spent in the bridge's freewheel path, J.
    #[serde(default)]
    pub bridge_open_j: f64,
    /// The back-drive tie's damping (a back-driven failed bearer's cam held to
    /// the working ones'), J.
    #[serde(default)]
    pub tie_damping_j: f64,
    /// Work done on the drivetrains by disturbances (ripple, obstructions), J.
    pub disturbance_work_j: f64,
}

impl EnergyLedger {
    pub fn losses_j(&self) -> f64 {
        self.copper_j
            + self.motor_friction_j
            + self.shaft_damping_j
            + self.gear_viscous_j
            + self.gear_efficiency_j
            + self.contact_damping_j
            + self.cam_friction_j
            + self.end_stop_damping_j
            + self.rail_damping_j
            + self.motor_conversion_j
            + self.bridge_open_j
            + self.tie_damping_j
    }
}

/// Where the terminal voltages come from on a step.
#[derive(Debug, Clone, Copy)]
enum Voltages<'a> {
    /// The switch's own drives and throw controller.
    Controller,
    /// Measured terminal voltages, one per bearer, `None` for a bridge that is off
    /// (a twin replaying telemetry).
    Given(&'a [Option<f64>]),
}

/// Inputs to one implicit step of one drivetrain: what the drive and the rail do
/// to it over the step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DrivetrainInputs {
    /// Terminal voltage, or `None` for an open circuit (drive off or failed).
    pub voltage_v: Option<f64>,
    /// Load torque the rail puts on the cam at the start of the step, N·m.
    pub load_nm: f64,
    /// Coefficient of the cam speed in the load torque over the step, N·m·s/rad.
    pub load_damping: f64,
    /// Inertia the load adds at the cam (the rail's, with `rail.dynamics`), kg·m².
    pub load_inertia_kg_m2: f64,
    /// Numerical loss per second a step may have before it is taken in pieces
    /// (see `step_drivetrain`), W; 0 takes every step whole.
    pub energy_tolerance_w: f64,
    /// Torque on the cam not from the rail (back-drive tie), constant part and
    /// coefficient of the cam speed.
    pub extra_nm: f64,
    pub extra_damping: f64,
    /// Torque on the rotor besides the motor's and the shaft's (ripple), N·m.
    pub motor_disturbance_nm: f64,
    /// Torque on the cam besides the rail's (an obstruction), N·m.
    pub cam_disturbance_nm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThrowSummary {
    pub to: LockState,
    pub commanded_at_s: f64,
    /// Time from command until every working bearer was locked at the target, for
    /// the last time (a bounce out of the zone restarts it), at the end of the
    /// sub-step they were, whatever the caller's step, s. `None` unless the run
    /// ended with them at rest there (`REST_SPEED_FRACTION`, for `REST_DWELL_S`)
    /// before its timeout.
    pub duration_s: Option<f64>,
    /// Where the run ended locked: how far the rail's toe stands from its route
    /// (`Switch::toe_gap_m`), m. Beyond `TOE_GAP_TOLERANCE_M` the cams locked but
    /// the route is not set (no seated hopper holds the rail near the toe).
    #[serde(default)]
    pub toe_gap_m: Option<f64>,
    pub electrical_energy_j: f64,
    /// Per bearer (0 for failed ones): the largest eq. (10) cam torque in the
    /// direction of travel while the cam was on its stroke, N·m: what the drive had
    /// to deliver. At the ends the grooves, not the cam, hold the rail, and tooth
    /// impacts there are not a drive requirement.
    pub peak_cam_torque_nm: Vec<f64>,
    /// Per bearer: the largest cam torque against the direction of travel on the
    /// stroke, N·m: where the rail drives the cam and the drive holds it back
    /// (0 if the rail never does).
    #[serde(default)]
    pub peak_braking_torque_nm: Vec<f64>,
    /// Per bearer: the largest motor current magnitude, A.
    pub peak_current_a: Vec<f64>,
    /// Per bearer (None for failed ones and any that did not get there): the
    /// cam's speed as it came into its lock zone (at the end of the sub-step it
    /// did, whatever the caller's step), rad/s, beside the speed the
    /// trajectory brings it in at (`planned_lock_speed_rad_s`). Far above it, the
    /// drive did not hold the cam back (the rail ran it into its groove). The
    /// planned speed is taken as at least `PLANNED_LOCK_SPEED_FLOOR` of the
    /// trajectory's peak: with a narrow lock zone the plan's speed at its edge
    /// tends to zero, and a tracking drive's few hundredths of a rad/s over it
    /// are not a cam run in.
    #[serde(default)]
    pub lock_speed_rad_s: Vec<Option<f64>>,
    #[serde(default)]
    pub planned_lock_speed_rad_s: Vec<f64>,
    /// Per bearer: whether its cam was ever on its stroke (out of both lock zones)
    /// while the drives threw. The peaks of one that never was (stalled in its
    /// starting groove) are zeros that measure nothing.
    #[serde(default)]
    pub on_stroke: Vec<bool>,
    /// Per bearer: how long its drive's current stood at its limit during the
    /// run, s (`AT_LIMIT_FRACTION`; sub-step by sub-step).
    #[serde(default)]
    pub at_current_limit_s: Vec<f64>,
    /// Per bearer: how long its drive's voltage stood at the supply while the
    /// drives threw, motoring (current with the voltage), s: a trajectory faster
    /// than the motor on that supply. (At the supply with the current against
    /// it, the rail overhauls the motor past its no-load speed, which the drive
    /// cannot brake with its voltage pinned: not a motor short of speed.)
    #[serde(default)]
    pub at_supply_voltage_s: Vec<f64>,
    /// Why this run is not a throw, if it is not: the simulation left its
    /// validity (see `SimFailure`). Its other fields are then not results.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<SimFailure>,
}

/// A cam that comes into its lock zone faster than this multiple of the speed its
/// trajectory brings it in at was not held to the trajectory: the rail (or a drive
/// gone idle short of the zone) ran it in. Assumed: a tracking drive arrives
/// within tens of percent of the plan (the case study: 0.29 against 0.29 rad/s),
/// and its cam's impact energy grows with the square, 4x at twice the speed.
pub const LOCK_SPEED_OVERRUN_X: f64 = 2.0;

/// The least planned lock speed the overrun is judged against, as a fraction of
/// the trajectory's peak speed. Assumed: a drive tracks to within a few percent
/// of its peak speed (the case study's zone edge is planned at 10 % of peak).
pub const PLANNED_LOCK_SPEED_FLOOR: f64 = 0.05;

/// A current at this fraction of the drive's limit is at the limit: the current
/// loop holds it a hair under.
pub const AT_LIMIT_FRACTION: f64 = 0.99;

/// A drive at its current limit for more than this share of a throw's duration
/// was short of torque for a good part of it, though the cams locked (a load at
/// the edge of the drive, or two drives fighting through the rail). Assumed: a
/// drive sized for its load touches its limit only at breakaway, briefly.
pub const AT_LIMIT_SHARE: f64 = 0.1;

/// A throw is over when the drives are idle and every working cam (and its motor,
/// referred to the cam) is slower than this fraction of a full stroke's peak
/// speed at the throw time, in the target's lock zone. Assumed: 1 %, 0.029 rad/s
/// at the case study's 2.9 rad/s peak (a hopper on the 80 mm cam creeping at
/// 2.3 mm/s), far above what the drive's settling leaves of a tracked throw, so
/// that only a cam still moving when the drive went idle runs on. Of a full
/// stroke, so that a throw to where the cams already are ends too.
const REST_SPEED_FRACTION: f64 = 0.01;

/// And stays so at every step's end for this long, s: a cam bouncing in its
/// groove passes through zero speed at each turning point, below the rest
/// speed for a few milliseconds, and a run that ended there timed a lock the
/// bounce then left (a 0.5 s one-bearer throw read 0.715 s at 0.1 ms steps
/// against 0.776 s at 1 ms). Assumed: 50 ms, longer than a turning point and
/// short beside a throw; at least two steps' ends at any step.
const REST_DWELL_S: f64 = 0.05;

/// The bearers (from 1) with more than `AT_LIMIT_SHARE` of `over_s` in `times_s`.
fn limited(times_s: &[f64], over_s: f64) -> Vec<(usize, f64)> {
    (times_s.iter().enumerate())
        .filter(|&(_, &t)| t > AT_LIMIT_SHARE * over_s)
        .map(|(w, &t)| (w + 1, t))
        .collect()
}

impl ThrowSummary {
    /// The bearers (from 1) whose cams came into the lock zone faster than
    /// `LOCK_SPEED_OVERRUN_X` times the planned speed, with the two speeds.
    pub fn overrun_bearers(&self) -> Vec<(usize, f64, f64)> {
        (self.lock_speed_rad_s.iter().zip(&self.planned_lock_speed_rad_s))
            .enumerate()
            .filter_map(|(w, (got, planned))| {
                got.filter(|g| *g > LOCK_SPEED_OVERRUN_X * planned)
                    .map(|g| (w + 1, g, *planned))
            })
            .collect()
    }

    /// The bearers (from 1) whose drive stood at its current limit for more than
    /// `AT_LIMIT_SHARE` of `over_s` (the throw's duration, or how long a run that
    /// did not lock ran), with that time, s.
    pub fn current_limited_bearers(&self, over_s: f64) -> Vec<(usize, f64)> {
        limited(&self.at_current_limit_s, over_s)
    }

    /// The same for the voltage at the supply: the motor short of speed.
    pub fn voltage_limited_bearers(&self, over_s: f64) -> Vec<(usize, f64)> {
        limited(&self.at_supply_voltage_s, over_s)
    }

    /// Whether the run ended with the route set: locked, the toe within
    /// `TOE_GAP_TOLERANCE_M` of its route.
    pub fn sets_route(&self) -> bool {
        self.toe_gap_m.is_some_and(|g| g <= crate::switch::TOE_GAP_TOLERANCE_M)
    }

    /// The summary as a result: an error if the run left its validity.
    pub fn checked(self) -> Result<ThrowSummary, SimFailure> {
        match self.failure {
            Some(f) => Err(f),
            None => Ok(self),
        }
    }
}

/// How much shorter the steps `SwitchSim::check_peaks` takes the throw again at
/// are: this and its square.
pub const STEP_CHECK_FACTOR: usize = 4;

/// Peaks whose estimated step error is within this fraction of the peak (or of
/// `STEP_CHECK_FLOOR` of the throw's largest peak, for small ones) are converged.
pub const STEP_CHECK_TOLERANCE: f64 = 0.02;
const STEP_CHECK_FLOOR: f64 = 0.01;
/// An energy's error is relative to at least this, J (a throw the rail drives
/// can take almost none from the supply).
const ENERGY_CHECK_FLOOR_J: f64 = 1.0;

/// A throw's peaks checked against the same throw at steps `STEP_CHECK_FACTOR`
/// and its square times shorter. The ledger closes at any step, but a peak taken
/// where the backlash flanks meet rings at the contact's frequency (about 170 Hz
/// in the case study), which backward Euler damps unless the step resolves it: at
/// 1 ms such peaks came out up to half their value. The integrator is first
/// order, so the limit is about the finest value plus `1/(k−1)` of its last
/// change (Richardson), and the coarse step's error is its distance from that.
/// Two finer runs, not one: a peak can stand still over a step range and move
/// again below it (the case study thrown to normal: bearer 1's braking peak
/// 125.2, 126.4 and 127.3 N·m at 1, 0.25 and 0.1 ms, 131.1 at 10 µs), where the
/// first difference alone passed the 1 ms value 4.5 % off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeakCheck {
    /// The check's finest sub-step, s.
    pub check_step_s: f64,
    /// The largest estimated error of a reported peak, torque or current (its
    /// distance from the finer runs' limit), relative to the larger of it and the
    /// limit (floored as `STEP_CHECK_FLOOR` of the largest of its kind), and the
    /// bearer it is on (from 1). Currents since 2026-12-24: with 3 mm of backlash
    /// a peak current read 6.9 A at 1 ms against 7.6 at 0.1 ms with the torques
    /// converged.
    pub worst_relative_error: f64,
    pub worst_bearer: usize,
    /// Whether every peak is within `STEP_CHECK_TOLERANCE`.
    pub converged: bool,
    /// The electrical energy's estimated error, relative as the peaks' (to at
    /// least `ENERGY_CHECK_FLOOR_J`): converged within `STEP_CHECK_TOLERANCE`.
    /// A throw whose cams crash through the backlash and into their grooves can
    /// read its energy 14 % low at 1 ms with the ledger closed (the step damps
    /// what the impacts take, and the drive then puts in less). Unknown (absent)
    /// is infinite: never converged.
    #[serde(default = "unresolved")]
    pub energy_relative_error: f64,
    /// The lock time's, the same way; infinite where a finer run did not lock.
    #[serde(default = "unresolved")]
    pub duration_relative_error: f64,
    /// The bearers (from 1) whose cams came in too fast (`overrun_bearers`) at
    /// each of the two finer steps, where that is not what the throw found: its
    /// verdict on the trajectory depends on the step. `None` when they agree.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overrun_at_finer: Option<(Vec<usize>, Vec<usize>)>,
}

fn unresolved() -> f64 {
    f64::INFINITY
}

impl PeakCheck {
    /// Whether the electrical energy is resolved by the step.
    pub fn energy_converged(&self) -> bool {
        self.energy_relative_error <= STEP_CHECK_TOLERANCE
    }

    /// Whether both finer runs locked too: where one did not, the throw's lock
    /// at this step is not a result (its timing aside).
    pub fn lock_resolved(&self) -> bool {
        self.duration_relative_error.is_finite()
    }

    /// Whether the lock time is resolved by the step.
    pub fn duration_converged(&self) -> bool {
        self.duration_relative_error <= STEP_CHECK_TOLERANCE
    }

    /// The check of the throw `coarse` from the same throw at `factor` (`fine`)
    /// and `factor²` (`finest`) times shorter sub-steps, the finest `check_step_s`.
    pub fn of(
        coarse: &ThrowSummary,
        fine: &ThrowSummary,
        finest: &ThrowSummary,
        factor: usize,
        check_step_s: f64,
    ) -> Self {
        let k = factor as f64;
        // The coarse value's distance from the finer runs' limit, relative.
        let error = |c: f64, f: f64, ff: f64, floor: f64| {
            let limit = ff + (ff - f) / (k - 1.0);
            (c - limit).abs() / c.abs().max(limit.abs()).max(floor).max(f64::MIN_POSITIVE)
        };
        let largest = |v: &[f64]| v.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let torque_floor =
            STEP_CHECK_FLOOR * largest(&coarse.peak_cam_torque_nm).max(largest(&coarse.peak_braking_torque_nm));
        let current_floor = STEP_CHECK_FLOOR * largest(&coarse.peak_current_a);
        let (mut worst, mut worst_bearer) = (0.0f64, 0);
        for (a, b, bb, floor) in [
            (
                &coarse.peak_cam_torque_nm,
                &fine.peak_cam_torque_nm,
                &finest.peak_cam_torque_nm,
                torque_floor,
            ),
            (
                &coarse.peak_braking_torque_nm,
                &fine.peak_braking_torque_nm,
                &finest.peak_braking_torque_nm,
                torque_floor,
            ),
            (
                &coarse.peak_current_a,
                &fine.peak_current_a,
                &finest.peak_current_a,
                current_floor,
            ),
        ] {
            for (w, ((c, f), ff)) in a.iter().zip(b).zip(bb).enumerate() {
                let e = error(*c, *f, *ff, floor);
                // A NaN (a peak that is not a number) is never converged.
                if e.is_nan() || e > worst {
                    (worst, worst_bearer) = (if e.is_nan() { f64::INFINITY } else { e }, w + 1);
                }
            }
        }
        let overrun = |s: &ThrowSummary| -> Vec<usize> { s.overrun_bearers().iter().map(|o| o.0).collect() };
        let (at_coarse, at_fine, at_finest) = (overrun(coarse), overrun(fine), overrun(finest));
        let energy_relative_error = error(
            coarse.electrical_energy_j,
            fine.electrical_energy_j,
            finest.electrical_energy_j,
            ENERGY_CHECK_FLOOR_J,
        );
        let duration_relative_error = match (coarse.duration_s, fine.duration_s, finest.duration_s) {
            (Some(c), Some(f), Some(ff)) => error(c, f, ff, 0.0),
            _ => f64::INFINITY,
        };
        PeakCheck {
            check_step_s,
            worst_relative_error: worst,
            worst_bearer,
            converged: worst <= STEP_CHECK_TOLERANCE,
            energy_relative_error: if energy_relative_error.is_nan() {
                f64::INFINITY
            } else {
                energy_relative_error
            },
            duration_relative_error,
            overrun_at_finer: (at_fine != at_coarse || at_finest != at_coarse).then_some((at_fine, at_finest)),
        }
    }
}

/// A simulated throw outside the model's validity: never reported as a throw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SimFailure {
    #[error("the state stopped being finite at t = {t_s:.3} s")]
    NotFinite { t_s: f64 },
    /// `bearer` counts from 1.
    #[error(
        "bearer {bearer}'s current reached {} A at t = {t_s:.3} s, beyond {} A (1.5 x the drive's limit, where a drive trips)",
        apart(.current_a, .bound_a).0,
        apart(.current_a, .bound_a).1
    )]
    Overcurrent {
        bearer: usize,
        t_s: f64,
        current_a: f64,
        bound_a: f64,
    },
    #[error(
        "bearer {bearer}'s motor reached {} rad/s at t = {t_s:.3} s, beyond {} rad/s (1.5 x its no-load speed on the supply: past that speed an open bridge's freewheel diodes, which the model does not have, conduct and brake it, so well past it the run is outside the model)",
        apart(.speed_rad_s, .bound_rad_s).0,
        apart(.speed_rad_s, .bound_rad_s).1
    )]
    Overspeed {
        bearer: usize,
        t_s: f64,
        speed_rad_s: f64,
        bound_rad_s: f64,
    },
    /// Backward Euler's numerical damping is not in the ledger: at a step too
    /// long for an impact's ringing it is what goes missing (a positive residual;
    /// a negative one is energy no source supplied, as the explicit couplings
    /// can leave).
    #[error(
        "the energy ledger does not close: {residual_j:.2} J of {scale_j:.1} J unaccounted for (more than 1 %): {}",
        ledger_cause(.residual_j)
    )]
    EnergyLedger { residual_j: f64, scale_j: f64 },
    /// Which failed bearers' groove floors hold the rail was not found
    /// (`rail::Supports::settle`; a defect, never expected).
    #[error("the rail's contact with the failed bearers' groove floors did not settle at t = {t_s:.3} s")]
    FloorsUnsettled { t_s: f64 },
    /// The cams and the rail's bending modes (`rail.dynamics`) did not agree
    /// within a sub-step's passes: the step is too long for their coupling.
    #[error(
        "the cams and the rail's bending modes did not agree within a sub-step at t = {t_s:.3} s: the sub-step is too long for their coupling (a shorter step resolves it: `--dt` for a throw)"
    )]
    RailCouplingUnsettled { t_s: f64 },
    /// `bearer` counts from 1.
    #[error(
        "bearer {bearer}'s motor winding reached {} °C at t = {t_s:.3} s, beyond {} °C (class H insulation, which the winding would not survive): its losses outran its heat capacity and dissipation (motor.heat_capacity_j_per_k, heat_dissipation_w_per_k)",
        apart(.temperature_c, .bound_c).0,
        apart(.temperature_c, .bound_c).1
    )]
    Overheated {
        bearer: usize,
        t_s: f64,
        temperature_c: f64,
        bound_c: f64,
    },
}

/// What a ledger's residual (input less losses and stored energy) points to.
fn ledger_cause(residual_j: &f64) -> &'static str {
    if residual_j.is_nan() {
        "the ledger is not a number (the state stopped being finite)"
    } else if *residual_j > 0.0 {
        "energy was lost that no loss accounts for, most likely the step's numerical damping at impacts it does not resolve (a shorter step resolves that: `--dt` for a throw)"
    } else {
        "the losses and stored energy exceed what went in, energy no source supplied: not the step's numerical damping (which only loses energy) but the explicit parts of the coupling (the rail's load from the other cams' last speeds, a back-driven bearer's tie) in a case they do not resolve, which a shorter step may or may not"
    }
}

/// A run of `SwitchSim::check_peaks` at shorter sub-steps that left the model's
/// validity where the throw it checks did not.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("its check, the same throw at {} ms sub-steps, failed: {failure}", ms(.substep_s))]
pub struct FinerFailure {
    pub substep_s: f64,
    pub failure: SimFailure,
}

/// A time in ms as short as it reads exactly (0.25, 0.0625).
fn ms(t_s: &f64) -> String {
    let s = format!("{:.6}", t_s * 1e3);
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// A value past its bound and the bound, to one decimal or as many more (up to
/// six) as it takes for the two to read apart.
fn apart(value: &f64, bound: &f64) -> (String, String) {
    let mut decimals = 1;
    while decimals < 6 && format!("{value:.decimals$}") == format!("{bound:.decimals$}") {
        decimals += 1;
    }
    (format!("{value:.decimals$}"), format!("{bound:.decimals$}"))
}

/// How far a run's energy ledger may be from closing, relative (and an absolute
/// floor for runs with almost no energy), before it is not a result.
pub const LEDGER_TOLERANCE: f64 = 0.01;
const LEDGER_FLOOR_J: f64 = 0.01;

/// How many times shorter than chosen a throw's sub-steps are taken, at most,
/// for its energy ledger to close (`SwitchSim::run_resolving_ledger`): 31 µs
/// at the 1 ms step, for 63 times the work over the tries, paid only by a throw
/// that needs them; a run that needs more fails, naming the step to take. (At
/// 8, a 0.1 s throw on a 1 kV drive failed at 0.125 ms and threw at 62.5 µs.)
pub const LEDGER_REFINEMENT_MAX: usize = 32;

/// Overcurrent and overspeed bounds, as multiples of the drive's current limit and
/// of the motor's no-load speed on the supply. A controlled drive keeps inside its
/// limit but for short overshoots; a drive's overcurrent trip sits at about 1.5x.
const CURRENT_BOUND_X: f64 = 1.5;
const SPEED_BOUND_X: f64 = 1.5;

/// What a twin checkpoints: the state, not the switch's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimSnapshot {
    pub t_s: f64,
    pub working: Vec<usize>,
    pub bearers: Vec<BearerState>,
    pub conditions: Vec<Condition>,
    pub ledger: EnergyLedger,
    /// The gearhead temperature each bearer's grease friction was last taken at, °C.
    #[serde(default)]
    pub grease_c: Vec<f64>,
    /// The rail's modal state, vertical and lateral, with `rail.dynamics`. Without
    /// it (an older snapshot), or with another number of modes or hoppers than
    /// the switch has now, the rail restores still in its modes, and `restore`
    /// says so. (The modes'
    /// shapes are not kept: a rail whose parameters changed between snapshot and
    /// restore takes the coordinates as they were.)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rail_modes: Option<(PlaneState, PlaneState)>,
}

/// A part of a snapshot that `SwitchSim::restore` did not carry over, because
/// it does not fit the switch or the snapshot predates it: it is left as a fresh
/// simulation has it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LeftFresh {
    pub field: &'static str,
    pub reason: String,
}

impl LeftFresh {
    pub fn new(field: &'static str, reason: impl Into<String>) -> Self {
        Self {
            field,
            reason: reason.into(),
        }
    }
}

impl std::fmt::Display for LeftFresh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}` not restored: {}", self.field, self.reason)
    }
}

/// The state a pass over the working bearers starts from (`SwitchSim::substep`),
/// kept in place so that a pass allocates nothing, and the modal loads at the
/// sub-step's start and end, N.
#[derive(Debug, Clone, Default)]
struct CouplingPass {
    bearers: Vec<BearerState>,
    ledger: EnergyLedger,
    extremes: Vec<StepExtremes>,
    rail_v: PlaneState,
    rail_h: PlaneState,
    start_v: Vec<f64>,
    start_h: Vec<f64>,
    end_v: Vec<f64>,
    end_h: Vec<f64>,
    /// The residual of this pass and the last.
    residual: Vec<f64>,
    residual_before: Vec<f64>,
    /// Whether a sub-step of the last step ran out of passes at its smallest
    /// half (`SwitchSim::substep_halving`).
    unsettled: bool,
}

impl CouplingPass {
    fn save(&mut self, b: &[BearerState], l: &EnergyLedger, e: &[StepExtremes], v: &PlaneState, h: &PlaneState) {
        self.bearers.clear();
        self.bearers.extend_from_slice(b);
        self.ledger = *l;
        self.extremes.clear();
        self.extremes.extend_from_slice(e);
        self.rail_v.clone_from(v);
        self.rail_h.clone_from(h);
    }

    fn restore(
        &self,
        b: &mut [BearerState],
        l: &mut EnergyLedger,
        e: &mut [StepExtremes],
        v: &mut PlaneState,
        h: &mut PlaneState,
    ) {
        b.copy_from_slice(&self.bearers);
        *l = self.ledger;
        e.copy_from_slice(&self.extremes);
        v.clone_from(&self.rail_v);
        h.clone_from(&self.rail_h);
    }
}

/// A switch and its state, advanced in fixed steps.
#[derive(Debug, Clone)]
pub struct SwitchSim {
    switch: Switch,
    powered: Vec<bool>,
    supports: Supports,
    dt_s: f64,
    /// Sub-steps per step, and their length `dt_s / substeps` (see `stable_step_s`).
    substeps: usize,
    h_s: f64,
    t_s: f64,
    supply_voltage_v: f64,
    bearers: Vec<BearerState>,
    outputs: Vec<BearerOutputs>,
    ledger: EnergyLedger,
    trajectory: Option<Trajectory>,
    load: LoadState,
    feedforward: FeedforwardTable,
    /// Each bearer as designed (what the controller knows) and its condition.
    design: Vec<Bearer>,
    conditions: Vec<Condition>,
    /// The gearhead temperature each bearer's grease friction was taken at, °C.
    grease_c: Vec<f64>,
    /// The bearers that are not powered.
    failed: Vec<usize>,
    angles: Vec<f64>,
    speeds: Vec<f64>,
    cross_rate: Vec<f64>,
    /// The rail's bending modes, if the switch has them (`rail_modes`), their
    /// state in each plane, and the explicit dynamic loads of a step.
    rail_modes: Option<RailModes>,
    rail_v: PlaneState,
    rail_h: PlaneState,
    dyn_v: Vec<f64>,
    dyn_h: Vec<f64>,
    /// What a pass over the working bearers starts from, when the rail's modes
    /// couple them (see `substep`).
    coupling: CouplingPass,
    /// A sub-step of the last step whose groove floors did not settle.
    floors_unsettled: bool,
    /// Take a sub-step whose rail coupling does not agree again in halves
    /// (`substep_halving`; off after `force_substeps`).
    halve_unsettled: bool,
    /// End a step at the sub-step that took a current or speed past its bound
    /// (`bound_failure`): `run_throw`'s, so that where and how far a run failed
    /// does not depend on the caller's step. Off for a twin, whose steps keep time.
    halt_past_bounds: bool,
    /// When the drives' cascade samples next, s (it runs every
    /// `drive.control_period_s`, holding its voltage between samples).
    control_next_s: f64,
    /// Per bearer, the extremes its sub-steps reached over the last step.
    extremes: Vec<StepExtremes>,
    /// The lock zone every working cam has been in at each sub-step's end since
    /// the last command, and the end of the first such sub-step, s: a throw's
    /// duration to the sub-step, whatever the caller's step.
    locked_since: Option<(LockState, f64)>,
}

/// What one bearer reached over the sub-steps of a step, so that peaks and the
/// guards of `run_throw` see every sub-step, not only the step's end.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StepExtremes {
    current_a: f64,
    /// How long the current stood at the drive's limit (`AT_LIMIT_FRACTION`), s.
    at_limit_s: f64,
    /// How long the drive's voltage stood at the supply while it threw, motoring
    /// (`AT_LIMIT_FRACTION`), s: the motor could not follow the trajectory.
    at_supply_s: f64,
    speed_rad_s: f64,
    /// The largest and smallest cam torque while the cam was on its stroke, N·m
    /// (NaN when it never was).
    torque_max_nm: f64,
    torque_min_nm: f64,
    /// The lock zone the cam came into in this step, and its speed at the end of
    /// the sub-step it did, rad/s: the first time only.
    lock_entry: Option<(LockState, f64)>,
}

impl Default for StepExtremes {
    fn default() -> Self {
        Self {
            current_a: 0.0,
            at_limit_s: 0.0,
            at_supply_s: 0.0,
            speed_rad_s: 0.0,
            torque_max_nm: f64::NAN,
            torque_min_nm: f64::NAN,
            lock_entry: None,
        }
    }
}

/// The quasi-static cam torque of each working bearer against cam angle, as the
/// throw controller stores it for its feedforward (a drive would hold the same
/// table, computed for the working set it has).
#[derive(Debug, Clone)]
struct FeedforwardTable {
    step_rad: f64,
    /// `torque_nm[j][k]`: working bearer `j` at angle `k · step_rad`.
    torque_nm: Vec<Vec<f64>>,
}

impl FeedforwardTable {
    const POINTS: usize = 361;

    fn new(switch: &Switch, working: &[usize]) -> Result<Self, ParamError> {
        let angles = stroke_angles(Self::POINTS);
        let p = profile(switch, working, &angles, Direction::NormalToReverse)?;
        Ok(Self {
            step_rad: angles[1] - angles[0],
            torque_nm: p.bearers.into_iter().map(|b| b.cam_torque_nm).collect(),
        })
    }

    /// Linear interpolation, clamped to the stroke.
    fn at(&self, j: usize, cam_angle_rad: f64) -> f64 {
        let t = &self.torque_nm[j];
        let x = (cam_angle_rad / self.step_rad).clamp(0.0, (t.len() - 1) as f64);
        let k = (x as usize).min(t.len() - 2);
        let f = x - k as f64;
        t[k] + f * (t[k + 1] - t[k])
    }
}

impl SwitchSim {
    /// A switch at rest, locked normal, with the `working` bearers powered.
    pub fn new(switch: Switch, working: &[usize], dt_s: f64) -> Result<Self, ParamError> {
        if !(MIN_STEP_S..=MAX_STEP_S).contains(&dt_s) {
            return Err(ParamError::new(
                "dt_s",
                format!(
                    "must be in [{MIN_STEP_S}, {MAX_STEP_S}] s (telemetry from 10 Hz to 100 kHz; a longer throw step is cut into sub-steps anyway, a shorter one buys no accuracy), got {dt_s}{}",
                    crate::error::slip_hint(dt_s, MIN_STEP_S, MAX_STEP_S, crate::error::Unit::Second)
                ),
            ));
        }
        let supports = switch.supports(working)?;
        let feedforward = FeedforwardTable::new(&switch, working)?;
        let n = switch.bearers.len();
        let mut powered = vec![false; n];
        for &w in working {
            powered[w] = true;
        }
        let amb = switch.params.ambient_temperature_c;
        let failed = switch.failed(working);
        let mut bearers = vec![BearerState::default(); n];
        for b in &mut bearers {
            b.motor.temperature_c = amb;
            b.gear.temperature_c = amb;
        }
        let mut sim = Self {
            supply_voltage_v: switch.params.drive.supply_voltage_v,
            design: switch.bearers.clone(),
            conditions: vec![Condition::default(); n],
            grease_c: vec![amb; n],
            switch,
            powered,
            supports,
            dt_s,
            substeps: 1,
            h_s: dt_s,
            t_s: 0.0,
            bearers,
            outputs: vec![BearerOutputs::default(); n],
            ledger: EnergyLedger::default(),
            trajectory: None,
            load: LoadState::default(),
            feedforward,
            failed,
            angles: Vec::new(),
            speeds: Vec::new(),
            cross_rate: Vec::new(),
            rail_modes: None,
            rail_v: PlaneState::default(),
            rail_h: PlaneState::default(),
            dyn_v: Vec::new(),
            dyn_h: Vec::new(),
            coupling: CouplingPass::default(),
            floors_unsettled: false,
            halve_unsettled: true,
            halt_past_bounds: false,
            control_next_s: 0.0,
            extremes: vec![StepExtremes::default(); n],
            locked_since: None,
        };
        let rail_modes = sim.switch.rail_modes(working)?;
        sim.take_rail_modes(rail_modes);
        sim.rest_at(NORMAL_RAD);
        sim.choose_substeps();
        Ok(sim)
    }

    /// The longest step this switch and working set can be integrated with: the
    /// drive's control period (its cascade is sampled there), and the explicit part
    /// of the rail's coupling. The rail's load on a cam enters each step from its
    /// start (the other cams' share wholly, the cam's own half), so across the
    /// hoppers it is an explicit spring network, stable while `h ω < 2` for its
    /// fastest mode `ω² ≤ max_j Σ_k |K_jk| / J_c,j` (Gershgorin, on the cam side's
    /// own inertia: the bound for a bearer whose backlash is open, and the
    /// back-drive tie's reaction counted with the rail). Held to `h ω ≤ 1`; and
    /// `h Ω ≤ 0.25` for the fastest of the rail's bending modes if it has them.
    pub fn stable_step_s(&self) -> f64 {
        let n = self.supports.len();
        // The tie's reaction on a working cam: its share of every tie's stiffness,
        // counted twice in the row (the reaction and its effect back through the
        // failed cam).
        let tie = if self.switch.params.failed_bearer == FailedBearer::BackDriven {
            2.0 * BACK_DRIVE_TIE_NM_PER_RAD * self.failed.len() as f64 / n as f64
        } else {
            0.0
        };
        let mut omega2 = 0.0f64;
        for k in 0..=8 {
            let angles = vec![REVERSE_RAD * f64::from(k) / 8.0; n];
            let ls = self.switch.load_state(&self.supports, &angles);
            let stiffness = self.switch.stiffness_matrix(&self.supports, &ls);
            for (j, &w) in self.supports.working.iter().enumerate() {
                // A rail-load factor (a condition) scales the rail's load on this cam.
                let f = self.conditions[w].rail_load_factor.max(1.0);
                let row: f64 = f * stiffness[j * n..(j + 1) * n].iter().map(|x| x.abs()).sum::<f64>();
                omega2 = omega2.max((row + tie) / self.switch.bearers[w].cam_side_inertia_kg_m2());
            }
        }
        // The rail's modes (with `rail.dynamics`) and the cams, solved in turn to
        // agreement (`substep`), are held to `h Ω ≤ 0.25` for the fastest mode:
        // where every layout of 3 and 8 bearers with 1 to 8 modes at damping
        // ratios from 1 % throws and closes its ledger at steps of 0.1 ms to
        // 0.1 s (at `h Ω` 0.5 the 8-mode ones at 1 % and 0.5 % ring up).
        if let Some(m) = &self.rail_modes {
            for w in m.vertical.omega_rad_s.iter().chain(&m.lateral.omega_rad_s) {
                omega2 = omega2.max(16.0 * w * w);
            }
        }
        let rail_s = if omega2 > 0.0 {
            1.0 / omega2.sqrt()
        } else {
            f64::INFINITY
        };
        rail_s.min(self.switch.params.drive.control_period_s)
    }

    /// Cut each step into as many equal sub-steps as `stable_step_s` needs.
    fn choose_substeps(&mut self) {
        // The tolerance keeps a step equal to the bound (1 ms at 1 ms) one sub-step.
        self.substeps = ((self.dt_s / self.stable_step_s()) * (1.0 - 1e-9)).ceil().max(1.0) as usize;
        self.h_s = self.dt_s / self.substeps as f64;
        // Chosen, not forced: an unsettled sub-step is taken again in halves.
        self.halve_unsettled = true;
    }

    /// Whether the last step left the model's validity, whatever drove it: its
    /// state stopped being finite, the groove floors did not settle, or the cams
    /// and the rail's modes did not agree. The failure's time counts from `since_s`.
    /// (A run's currents, speeds and energy ledger are judged by `run_throw`: a
    /// twin driven by measured voltages sees those in its measurements.)
    pub fn last_step_failure(&self, since_s: f64) -> Option<SimFailure> {
        let t_s = self.t_s - since_s;
        if !self.is_finite() {
            Some(SimFailure::NotFinite { t_s })
        } else if self.floors_unsettled {
            Some(SimFailure::FloorsUnsettled { t_s })
        } else if !self.last_step_settled() {
            Some(SimFailure::RailCouplingUnsettled { t_s })
        } else {
            None
        }
    }

    /// Whether the last step's every sub-step solved the cams and the rail's modes
    /// to agreement (always, without `rail.dynamics`): a step that did not is
    /// outside the model's validity (`SimFailure::RailCouplingUnsettled`).
    fn last_step_settled(&self) -> bool {
        !self.coupling.unsettled
    }

    /// Sub-steps per step (1 where the step is within `stable_step_s`).
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// The sub-step, s.
    pub fn substep_s(&self) -> f64 {
        self.h_s
    }

    /// Cut each step into `factor` times as many sub-steps as it has. Chosen ones
    /// stay chosen: an unsettled one is still taken again in halves.
    pub fn refine_substeps(&mut self, factor: usize) {
        self.substeps *= factor.max(1);
        self.h_s = self.dt_s / self.substeps as f64;
    }

    /// Integrate with `n` sub-steps per step whatever the bound, for tests that
    /// must see what an unstable step does to the guards of `run_throw`.
    #[doc(hidden)]
    pub fn force_substeps(&mut self, n: usize) {
        self.substeps = n.max(1);
        self.h_s = self.dt_s / self.substeps as f64;
        self.halve_unsettled = false;
    }

    pub fn snapshot(&self) -> SimSnapshot {
        SimSnapshot {
            t_s: self.t_s,
            working: self.supports.working.clone(),
            bearers: self.bearers.clone(),
            conditions: self.conditions.clone(),
            ledger: self.ledger,
            grease_c: self.grease_c.clone(),
            rail_modes: self
                .rail_modes
                .as_ref()
                .map(|_| (self.rail_v.clone(), self.rail_h.clone())),
        }
    }

    /// Continue from a snapshot of a simulation of the same switch. A snapshot
    /// that does not fit the switch (another bearer count or working set, a
    /// condition out of range) is refused and leaves this simulation as it was.
    /// Parts that an older version or another configuration of the switch left
    /// out or shaped otherwise are not guessed at: they are set as a fresh
    /// simulation has them, and each is named in the list returned.
    pub fn restore(&mut self, s: &SimSnapshot) -> Result<Vec<LeftFresh>, ParamError> {
        let n = self.bearers.len();
        if s.bearers.len() != n {
            return Err(ParamError::new(
                "snapshot.bearers",
                format!("{} bearers, the switch has {n}", s.bearers.len()),
            ));
        }
        // Into a copy, so that a snapshot refused half-way changes nothing.
        let mut next = self.clone();
        next.set_working(&s.working).map_err(|e| e.within("snapshot"))?;
        let mut left = Vec::new();
        next.grease_c = if s.grease_c.len() == n {
            s.grease_c.clone()
        } else {
            left.push(LeftFresh::new(
                "snapshot.grease_c",
                format!("{} values for {n} bearers", s.grease_c.len()),
            ));
            vec![next.switch.params.ambient_temperature_c; n]
        };
        let conditions = if s.conditions.len() == n {
            s.conditions.clone()
        } else {
            left.push(LeftFresh::new(
                "snapshot.conditions",
                format!("{} values for {n} bearers", s.conditions.len()),
            ));
            vec![Condition::default(); n]
        };
        // After the grease temperatures: a condition applies at them.
        for (b, c) in conditions.into_iter().enumerate() {
            next.set_condition(b, c).map_err(|e| e.within("snapshot"))?;
        }
        next.bearers = s.bearers.clone();
        next.t_s = s.t_s;
        next.ledger = s.ledger;
        next.follow_hopper_rates();
        match (&next.rail_modes, &s.rail_modes) {
            (Some(_), Some((v, h))) => {
                let shape = |p: &PlaneState| (p.eta.len(), p.u_rate.len());
                let fits = |now: &PlaneState, then: &PlaneState| {
                    let (modes, hoppers) = shape(now);
                    [&then.eta, &then.eta_rate, &then.eta_acc]
                        .iter()
                        .all(|v| v.len() == modes)
                        && [&then.u_rate, &then.u_acc].iter().all(|v| v.len() == hoppers)
                };
                if fits(&next.rail_v, v) && fits(&next.rail_h, h) {
                    (next.rail_v, next.rail_h) = (v.clone(), h.clone());
                } else {
                    let ((m, w), (m_then, w_then)) = (shape(&next.rail_v), shape(v));
                    left.push(LeftFresh::new(
                        "snapshot.rail_modes",
                        format!(
                            "{m_then} modes over {w_then} hoppers (or vectors of other lengths), the rail has \
                             {m} over {w}: the rail starts at rest in its modes"
                        ),
                    ));
                }
            }
            (Some(_), None) => left.push(LeftFresh::new(
                "snapshot.rail_modes",
                "none in the snapshot (taken without rail.dynamics): the rail starts at rest in its modes",
            )),
            (None, Some(_)) => left.push(LeftFresh::new(
                "snapshot.rail_modes",
                "the switch has no rail.dynamics now: the modal state is dropped",
            )),
            (None, None) => {}
        }
        *self = next;
        Ok(left)
    }

    /// Change which bearers are powered (a bearer fails, or is repaired). The rail's
    /// supports and the controller's feedforward follow the new working set.
    ///
    /// Nothing changes where it is refused. The rail's modes are the switch
    /// file's count if it holds this set, else the least larger one that does,
    /// else the quasi-static rail (`Switch::rail_modes_following`): the file was
    /// checked with every bearer in, and a trip must not leave a switch the
    /// drives still throw without a model (`rail_mode_count` tells which).
    pub fn set_working(&mut self, working: &[usize]) -> Result<(), ParamError> {
        let supports = self.switch.supports(working)?;
        let feedforward = FeedforwardTable::new(&self.switch, working)?;
        let rail_modes = self.switch.rail_modes_following(working)?;
        self.feedforward = feedforward;
        self.supports = supports;
        // A repaired bearer's drivetrain was left behind while its cam rode with
        // the rail: seat it on the cam again (backlash centred, shaft untwisted,
        // winding and controller at rest), so it rejoins without a tooth impact.
        let rejoining: Vec<usize> = self.failed.iter().copied().filter(|i| working.contains(i)).collect();
        for i in rejoining {
            let p = &self.switch.bearers[i];
            let b = &mut self.bearers[i];
            b.gear.input_angle_rad = b.cam_angle_rad / p.cam_per_motor();
            b.gear.input_speed_rad_s = b.cam_speed_rad_s / p.cam_per_motor();
            b.motor.angle_rad = b.gear.input_angle_rad;
            b.motor.speed_rad_s = b.gear.input_speed_rad_s;
            b.motor.current_a = 0.0;
            b.controller = ControllerState::default();
        }
        let n = self.bearers.len();
        self.powered = (0..n).map(|i| working.contains(&i)).collect();
        self.failed = self.switch.failed(working);
        self.take_rail_modes(rail_modes);
        self.choose_substeps();
        Ok(())
    }

    /// Modes a plane of the rail's inertia as the model has it for this working
    /// set (`set_working`), or `None` for the quasi-static rail.
    pub fn rail_mode_count(&self) -> Option<usize> {
        self.rail_modes.as_ref().map(RailModes::count)
    }

    /// Take the rail's modes for a new working set, the rail at rest in them.
    fn take_rail_modes(&mut self, modes: Option<RailModes>) {
        self.rail_modes = modes;
        let (n, q) = match &self.rail_modes {
            Some(m) => (self.supports.len(), m.count()),
            None => (0, 0),
        };
        self.rail_v = PlaneState::at_rest(n, q);
        self.rail_h = PlaneState::at_rest(n, q);
        self.dyn_v = vec![0.0; n];
        self.dyn_h = vec![0.0; n];
        self.follow_hopper_rates();
    }

    /// The modes' boundary velocities from the cams' speeds now, so a state set
    /// from outside (a new working set, a restore, a correction) is not taken for
    /// an acceleration of the hoppers.
    fn follow_hopper_rates(&mut self) {
        if self.rail_modes.is_none() {
            return;
        }
        for (j, &w) in self.supports.working.iter().enumerate() {
            let b = &self.bearers[w];
            let cam = &self.switch.bearers[w].cam;
            (self.rail_v.u_rate[j], self.rail_h.u_rate[j]) =
                cam.hopper_velocity_m_s(crate::trig::sin_cos(b.cam_angle_rad), b.cam_speed_rad_s);
            self.rail_v.u_acc[j] = 0.0;
            self.rail_h.u_acc[j] = 0.0;
        }
    }

    /// Set bearer `bearer`'s condition (wear, faults, ripple), replacing the last one.
    pub fn set_condition(&mut self, bearer: usize, condition: Condition) -> Result<(), ParamError> {
        if bearer >= self.bearers.len() {
            return Err(ParamError::new(
                "bearer",
                format!("bearer {} does not exist", bearer + 1),
            ));
        }
        condition
            .validate()
            .map_err(|e| e.within(&format!("bearers[{bearer}].condition")))?;
        self.switch.bearers[bearer] = condition.apply(&self.design[bearer], self.grease_c[bearer]);
        self.conditions[bearer] = condition;
        self.choose_substeps();
        Ok(())
    }

    /// Take the grease's friction at the bearers' present gearhead temperatures
    /// (it changes with them slowly; called at the start of each throw).
    fn follow_temperatures(&mut self) {
        for b in 0..self.bearers.len() {
            self.grease_c[b] = self.bearers[b].gear.temperature_c;
            self.switch.bearers[b] = self.conditions[b].apply(&self.design[b], self.grease_c[b]);
        }
    }

    /// The air around the switch, °C (a day's cycle, the weather).
    pub fn set_ambient_temperature_c(&mut self, ambient_c: f64) {
        self.switch.params.ambient_temperature_c = ambient_c;
    }

    /// The gearhead temperature bearer `bearer`'s grease friction was taken at, °C.
    pub fn grease_temperature_c(&self, bearer: usize) -> f64 {
        self.grease_c[bearer]
    }

    pub fn condition(&self, bearer: usize) -> &Condition {
        &self.conditions[bearer]
    }

    /// Correct bearer `bearer`'s state by a measurement update (a state estimator's
    /// correction): `current_a` to the winding, `motor_speed_rad_s` and
    /// `cam_angle_rad` to the drivetrain as a rigid body, so the shaft twist and the
    /// rack's mesh (internal spring states) are unchanged and no force jumps.
    pub fn correct(&mut self, bearer: usize, c: &StateCorrection) {
        let Some(b) = self.bearers.get_mut(bearer) else { return };
        let p = &self.switch.bearers[bearer];
        let motor_per_cam = p.motor_per_cam();
        b.motor.current_a += c.current_a;
        b.motor.speed_rad_s += c.motor_speed_rad_s;
        b.gear.input_speed_rad_s += c.motor_speed_rad_s;
        b.cam_speed_rad_s += c.motor_speed_rad_s / motor_per_cam;
        b.cam_angle_rad += c.cam_angle_rad;
        b.gear.input_angle_rad += c.cam_angle_rad * motor_per_cam;
        b.motor.angle_rad += c.cam_angle_rad * motor_per_cam;
        self.follow_hopper_rates();
    }

    /// Put every bearer at rest at `end` (normal or reverse), pressed into its end
    /// stop by the rail's static load, with the backlash centred.
    pub fn rest_at(&mut self, end_rad: f64) {
        let k = self.supports.len();
        let angles = vec![end_rad; k];
        let ls = self.switch.load_state(&self.supports, &angles);
        for (i, b) in self.bearers.iter_mut().enumerate() {
            let p = &self.switch.bearers[i];
            let t = self
                .supports
                .working
                .iter()
                .position(|&w| w == i)
                .map_or(0.0, |j| ls.cam_torque_nm[j]);
            b.cam_angle_rad = end_rad - t / p.cam.end_stop_stiffness_nm_per_rad;
            b.cam_speed_rad_s = 0.0;
            b.gear.input_angle_rad = b.cam_angle_rad / p.cam_per_motor();
            b.gear.input_speed_rad_s = 0.0;
            b.motor.angle_rad = b.gear.input_angle_rad;
            b.motor.speed_rad_s = 0.0;
            b.motor.current_a = 0.0;
            b.controller = ControllerState::default();
        }
        self.trajectory = None;
        self.rail_at_rest();
    }

    /// Start again at rest at `end` after a step that left the model's validity
    /// (`last_step_failure`), its parameters and conditions kept: `rest_at`, with
    /// every temperature that stopped being finite taken as ambient, the outputs
    /// and the last step's flags cleared, and a ledger that stopped being finite
    /// begun again.
    pub fn restart_at_rest(&mut self, end_rad: f64) {
        let amb = self.switch.params.ambient_temperature_c;
        let finite_or_ambient = |t: &mut f64| {
            if !t.is_finite() {
                *t = amb;
            }
        };
        for b in &mut self.bearers {
            finite_or_ambient(&mut b.motor.temperature_c);
            finite_or_ambient(&mut b.gear.temperature_c);
            b.contact_force_n = 0.0;
            b.voltage_v = 0.0;
        }
        if self.grease_c.iter().any(|t| !t.is_finite()) {
            self.grease_c.iter_mut().for_each(finite_or_ambient);
            for b in 0..self.bearers.len() {
                self.switch.bearers[b] = self.conditions[b].apply(&self.design[b], self.grease_c[b]);
            }
        }
        self.rest_at(end_rad);
        self.outputs.fill(BearerOutputs::default());
        self.coupling.unsettled = false;
        self.floors_unsettled = false;
        if !(self.ledger.electrical_in_j + self.ledger.disturbance_work_j + self.ledger.losses_j()).is_finite() {
            self.ledger = EnergyLedger::default();
        }
    }

    /// The rail's modes at rest (its static shape), as every hopper is.
    fn rail_at_rest(&mut self) {
        self.rail_v.stop();
        self.rail_h.stop();
    }

    /// Hold every drivetrain still where it stands, its bridge open: every speed
    /// and current zero, every angle (and so the shaft's twist and the rack's
    /// mesh) kept. For a twin whose measurements show the mechanism standing
    /// still: the gearhead's loss is regularised below
    /// [`crate::gearhead::LOSS_REGULARISATION_RAD_S`], so under a static load the model creeps
    /// where a real gearhead's Coulomb friction holds it.
    pub fn hold(&mut self) {
        for b in &mut self.bearers {
            b.motor.speed_rad_s = 0.0;
            b.motor.current_a = 0.0;
            b.gear.input_speed_rad_s = 0.0;
            b.cam_speed_rad_s = 0.0;
            b.voltage_v = 0.0;
        }
        self.rail_at_rest();
    }

    /// Whether nothing moves and no current flows: every bearer's motor, gearhead
    /// and cam speed below `speed_rad_s` and its current below `current_a`.
    pub fn at_rest(&self, speed_rad_s: f64, current_a: f64) -> bool {
        self.bearers.iter().all(|b| {
            b.motor.speed_rad_s.abs() < speed_rad_s
                && b.gear.input_speed_rad_s.abs() < speed_rad_s
                && b.cam_speed_rad_s.abs() < speed_rad_s
                && b.motor.current_a.abs() < current_a
        })
    }

    /// Advance `duration_s` at rest (see `at_rest`), every drive open: nothing
    /// moves, no loss heats anything, so each winding and gearhead relaxes to the
    /// ambient temperature exactly, `T − T_a ∝ exp(−h t / C)` (eq. 4's and the
    /// gearhead's thermal balance with no heat in). Stepping does the same to
    /// first order in the step, at the cost of the whole coupled model per step.
    pub fn rest(&mut self, duration_s: f64) {
        let amb = self.switch.params.ambient_temperature_c;
        for (st, p) in self.bearers.iter_mut().zip(&self.switch.bearers) {
            let (m, g) = (&p.motor, &p.gearhead);
            st.motor.temperature_c = crate::thermal::relaxed_c(
                st.motor.temperature_c,
                amb,
                m.heat_capacity_j_per_k,
                m.heat_dissipation_w_per_k,
                duration_s,
            );
            st.gear.temperature_c = crate::thermal::relaxed_c(
                st.gear.temperature_c,
                amb,
                g.heat_capacity_j_per_k,
                g.heat_dissipation_w_per_k,
                duration_s,
            );
            st.voltage_v = 0.0;
        }
        if let Some(m) = &self.rail_modes {
            let z = m.damping_ratio;
            self.ledger.rail_damping_j += m.vertical.ring_down(&mut self.rail_v, z, duration_s)
                + m.lateral.ring_down(&mut self.rail_h, z, duration_s);
        }
        self.t_s += duration_s;
    }

    pub fn switch(&self) -> &Switch {
        &self.switch
    }
    pub fn time_s(&self) -> f64 {
        self.t_s
    }
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }
    pub fn bearers(&self) -> &[BearerState] {
        &self.bearers
    }
    pub fn outputs(&self) -> &[BearerOutputs] {
        &self.outputs
    }
    pub fn ledger(&self) -> &EnergyLedger {
        &self.ledger
    }
    pub fn supports(&self) -> &Supports {
        &self.supports
    }
    pub fn trajectory(&self) -> Option<&Trajectory> {
        self.trajectory.as_ref()
    }
    /// Supply voltage seen by the drives (sags and surges), V.
    pub fn set_supply_voltage(&mut self, v: f64) {
        self.supply_voltage_v = v;
    }

    pub fn supply_voltage_v(&self) -> f64 {
        self.supply_voltage_v
    }

    /// Where the switch is: locked normal or reverse when every working bearer is.
    pub fn lock_state(&self) -> LockState {
        // Asked every step of a throw: the first cam still moving decides it.
        let mut state = LockState::Moving;
        for (k, &w) in self.supports.working.iter().enumerate() {
            let s = self.switch.bearers[w].cam.lock_state(self.bearers[w].cam_angle_rad);
            if s == LockState::Moving || (k > 0 && s != state) {
                return LockState::Moving;
            }
            state = s;
        }
        state
    }

    /// Start a throw to `to` now, over the configured throw time.
    pub fn command_throw(&mut self, to: LockState) {
        let target = to.end_rad();
        let from = self.mean_working(|b| b.cam_angle_rad);
        self.follow_temperatures();
        for b in &mut self.bearers {
            b.controller = ControllerState::default();
        }
        self.trajectory = Some(Trajectory {
            from_rad: from,
            to_rad: target,
            start_s: self.t_s,
            duration_s: self.switch.params.control.throw_time_s,
        });
        self.control_next_s = self.t_s;
        self.locked_since = None;
    }

    /// The mean of `of` over the working bearers.
    fn mean_working(&self, of: impl Fn(&BearerState) -> f64) -> f64 {
        let w = &self.supports.working;
        w.iter().map(|&i| of(&self.bearers[i])).sum::<f64>() / w.len() as f64
    }

    /// Whether every working bearer's cam, and its motor referred to the cam, is
    /// slower than `cam_speed_rad_s`.
    fn cams_at_rest(&self, cam_speed_rad_s: f64) -> bool {
        self.supports.working.iter().all(|&w| {
            let b = &self.bearers[w];
            let per_motor = self.switch.bearers[w].cam_per_motor();
            b.cam_speed_rad_s.abs() < cam_speed_rad_s && (b.motor.speed_rad_s * per_motor).abs() < cam_speed_rad_s
        })
    }

    /// Whether a throw is under way (drives on: the move and its settling time).
    pub fn is_throwing(&self) -> bool {
        self.drives_enabled()
    }

    /// Whether the drives are on: during a throw and its settling time.
    fn drives_enabled(&self) -> bool {
        self.trajectory
            .is_some_and(|tr| self.t_s < tr.end_s() + self.switch.params.control.settle_time_s)
    }

    /// Stored energy of every drivetrain and of the rail and hoppers, J.
    pub fn stored_energy_j(&self) -> f64 {
        let mut e = 0.0;
        let free = self.switch.params.failed_bearer == FailedBearer::Free;
        let ref_angle = self.mean_working(|b| b.cam_angle_rad);
        for (i, b) in self.bearers.iter().enumerate() {
            if free && !self.powered[i] {
                continue; // decoupled: its hopper only rides with the rail
            }
            let p = &self.switch.bearers[i];
            let phi = b.motor.angle_rad - b.gear.input_angle_rad;
            let d = relative_displacement(p, b);
            e += 0.5 * p.motor.inductance_h * b.motor.current_a.powi(2)
                + 0.5 * p.motor.rotor_inertia_kg_m2 * b.motor.speed_rad_s.powi(2)
                + 0.5 * p.gearhead.input_inertia_kg_m2 * b.gear.input_speed_rad_s.powi(2)
                + 0.5 * p.cam_side_inertia_kg_m2() * b.cam_speed_rad_s.powi(2)
                + 0.5 * p.gearhead.shaft_stiffness_nm_per_rad * phi * phi
                + p.linkage.contact_energy_j(d)
                + p.cam.end_stop_energy_j(b.cam_angle_rad);
            if !self.powered[i] {
                // Back-driven: its hopper rides on its own cam (a working one's is
                // in the rail's potential below).
                e += p.cam.hopper_weight_n() * p.cam.vertical_m(b.cam_angle_rad)
                    + 0.5 * BACK_DRIVE_TIE_NM_PER_RAD * (ref_angle - b.cam_angle_rad).powi(2);
            }
        }
        let angles: Vec<f64> = self
            .supports
            .working
            .iter()
            .map(|&w| self.bearers[w].cam_angle_rad)
            .collect();
        let ls = self.switch.load_state(&self.supports, &angles);
        if let Some(m) = &self.rail_modes {
            e += m.vertical.energy_j(&self.rail_v) + m.lateral.energy_j(&self.rail_h);
        }
        e + self.switch.potential_energy_j(&self.supports, &ls)
    }

    /// The rail's quasi-static shape at `x_m` now (vertical up, lateral from the
    /// normal route), m: held by the working hoppers where the cams have them and
    /// by any groove floor it rests on.
    pub fn rail_shape_m(&self, x_m: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let angles: Vec<f64> = (self.supports.working.iter())
            .map(|&w| self.bearers[w].cam_angle_rad)
            .collect();
        let ls = self.switch.load_state(&self.supports, &angles);
        x_m.iter()
            .map(|&x| self.switch.rail.shape_at(&self.supports, &ls.loads, x))
            .unzip()
    }

    /// How far the rail's ringing modes take it from its quasi-static shape, at
    /// most along it, (vertical, lateral), m; zero without `rail.dynamics`.
    pub fn rail_ringing_m(&self) -> (f64, f64) {
        match &self.rail_modes {
            Some(m) => (m.vertical.ringing_m(&self.rail_v), m.lateral.ringing_m(&self.rail_h)),
            None => (0.0, 0.0),
        }
    }

    /// One step under the switch's own throw controller.
    pub fn step(&mut self) {
        self.step_inner(Voltages::Controller);
    }

    /// One step with the terminal voltages given (one per bearer, `None` for an
    /// open circuit; failed bearers' entries are ignored).
    pub fn step_with_voltages(&mut self, voltages_v: &[Option<f64>]) {
        self.step_inner(Voltages::Given(voltages_v));
    }

    fn step_inner(&mut self, voltages: Voltages<'_>) {
        self.extremes.fill(StepExtremes::default());
        self.coupling.unsettled = false;
        self.floors_unsettled = false;
        for _ in 0..self.substeps {
            self.substep_halving(voltages, self.h_s, 0);
            self.locked_since = match (self.lock_state(), self.locked_since) {
                (LockState::Moving, _) => None,
                (now, Some((zone, t_s))) if zone == now => Some((zone, t_s)),
                (now, _) => Some((now, self.t_s)),
            };
            if self.halt_past_bounds && self.bound_failure(0.0).is_some() {
                break;
            }
        }
    }

    /// A current or speed past its physical bound in the last step's sub-steps
    /// (so far), or a winding past its temperature limit, the first bearer's; its
    /// time counts from `since_s`.
    fn bound_failure(&self, since_s: f64) -> Option<SimFailure> {
        let current_bound_a = CURRENT_BOUND_X * self.switch.params.drive.current_limit_a;
        let emf_bound_v = SPEED_BOUND_X * self.supply_voltage_v;
        let t_s = self.t_s - since_s;
        let bound_c = crate::motor::WINDING_LIMIT_C;
        (self.extremes.iter().zip(&self.switch.bearers).enumerate()).find_map(|(w, (e, p))| {
            let temperature_c = self.bearers[w].motor.temperature_c;
            // Compared as back-emf: no division every sub-step.
            let ke = p.motor.back_emf_v_s_per_rad;
            if e.current_a > current_bound_a {
                Some(SimFailure::Overcurrent {
                    bearer: w + 1,
                    t_s,
                    current_a: e.current_a,
                    bound_a: current_bound_a,
                })
            } else if e.speed_rad_s * ke > emf_bound_v {
                Some(SimFailure::Overspeed {
                    bearer: w + 1,
                    t_s,
                    speed_rad_s: e.speed_rad_s,
                    bound_rad_s: emf_bound_v / ke,
                })
            } else if temperature_c > bound_c {
                Some(SimFailure::Overheated {
                    bearer: w + 1,
                    t_s,
                    temperature_c,
                    bound_c,
                })
            } else {
                None
            }
        })
    }

    /// A sub-step of length `h`; one whose cams and rail modes do not agree is
    /// taken again from its start in two halves (their coupling converges in
    /// fewer passes), down to `RAIL_COUPLING_HALVINGS`; only one that still does
    /// not is unsettled. `force_substeps` turns the halving off.
    fn substep_halving(&mut self, voltages: Voltages<'_>, h: f64, depth: usize) {
        let (t0_s, control_next0_s) = (self.t_s, self.control_next_s);
        if self.substep(voltages, h) {
            return;
        }
        if depth == RAIL_COUPLING_HALVINGS || !self.halve_unsettled {
            self.coupling.unsettled = true;
            return;
        }
        // The pass state holds the sub-step's start.
        self.coupling.restore(
            &mut self.bearers,
            &mut self.ledger,
            &mut self.extremes,
            &mut self.rail_v,
            &mut self.rail_h,
        );
        (self.t_s, self.control_next_s) = (t0_s, control_next0_s);
        self.substep_halving(voltages, 0.5 * h, depth + 1);
        self.substep_halving(voltages, 0.5 * h, depth + 1);
    }

    /// Whether the cams and the rail's modes agreed (always, without modes).
    fn substep(&mut self, voltages: Voltages<'_>, h: f64) -> bool {
        let mut settled = true;
        let n_work = self.supports.len();
        self.angles.resize(n_work, 0.0);
        self.speeds.resize(n_work, 0.0);
        for ((angle, speed), &w) in self.angles.iter_mut().zip(&mut self.speeds).zip(&self.supports.working) {
            (*angle, *speed) = (self.bearers[w].cam_angle_rad, self.bearers[w].cam_speed_rad_s);
        }
        self.switch
            .load_state_into(&self.supports, &self.angles, &mut self.load);
        self.floors_unsettled |= !self.load.floors_settled;
        self.switch
            .cross_torque_rate_into(&self.supports, &mut self.load, &self.speeds, &mut self.cross_rate);
        let inv_n_work = 1.0 / n_work as f64;
        let ref_angle = self.angles.iter().sum::<f64>() * inv_n_work;
        let ref_speed = self.speeds.iter().sum::<f64>() * inv_n_work;

        // Back-driven failed bearers are tied to the working ones through the rail;
        // the tie's reaction is shared by the working cams.
        let back_driven = self.switch.params.failed_bearer == FailedBearer::BackDriven;
        let mut tie_reaction_nm = 0.0;
        if back_driven {
            for &i in &self.failed {
                let b = &self.bearers[i];
                tie_reaction_nm += BACK_DRIVE_TIE_NM_PER_RAD * (ref_angle - b.cam_angle_rad)
                    + BACK_DRIVE_TIE_DAMPING_NM_S_PER_RAD * (ref_speed - b.cam_speed_rad_s);
            }
        }

        let tie_share_nm = crate::switch::tie_share_nm(tie_reaction_nm, n_work);

        // The throw controller's reference this step, if the drives are on.
        let control = &self.switch.params.control;
        let reference = match (voltages, self.trajectory) {
            (Voltages::Controller, Some(tr)) if self.drives_enabled() => {
                Some((tr.at(self.t_s), tr.takeup(self.t_s, control.takeup_time_s)))
            }
            _ => None,
        };
        // The cascade samples at its own period; between samples its voltage holds.
        let period = self.switch.params.drive.control_period_s;
        let sample = reference.is_some() && self.t_s >= self.control_next_s - 1e-9 * period;
        if sample {
            // At most a few rounds: a sub-step is never longer than the period.
            while self.control_next_s <= self.t_s + 1e-9 * period {
                self.control_next_s += period;
            }
        }

        let amb = self.switch.params.ambient_temperature_c;
        let drive = &self.switch.params.drive;
        let at_limit_a = AT_LIMIT_FRACTION * drive.current_limit_a;
        let at_supply_v = if reference.is_some() {
            AT_LIMIT_FRACTION * self.supply_voltage_v
        } else {
            f64::INFINITY
        };
        let energy_tolerance_w = STEP_LOSS_FRACTION * drive.supply_voltage_v * drive.current_limit_a;
        if let Some(m) = &self.rail_modes {
            m.vertical
                .explicit_load_n(&self.rail_v, m.damping_ratio, &mut self.dyn_v);
            m.lateral
                .explicit_load_n(&self.rail_h, m.damping_ratio, &mut self.dyn_h);
        }
        // With the rail's modes, the cams and the modes are solved in turn until
        // the modal load the cams took over the step is the mean of its values at
        // the step's ends (at most `RAIL_COUPLING_PASSES`): the coupling is then
        // implicit, where taken from the step's start alone it pumps energy into
        // lightly damped modes (with no damping, at any step the drive allows).
        let passes = if self.rail_modes.is_some() {
            RAIL_COUPLING_PASSES
        } else {
            1
        };
        if passes > 1 {
            self.coupling
                .save(&self.bearers, &self.ledger, &self.extremes, &self.rail_v, &self.rail_h);
            self.coupling.start_v.clone_from(&self.dyn_v);
            self.coupling.start_h.clone_from(&self.dyn_h);
        }
        let mut relaxation = 1.0;
        for pass in 0..passes {
            if pass > 0 {
                self.coupling.restore(
                    &mut self.bearers,
                    &mut self.ledger,
                    &mut self.extremes,
                    &mut self.rail_v,
                    &mut self.rail_h,
                );
            }
            for (j, &i) in self.supports.working.iter().enumerate() {
                let p = &self.switch.bearers[i];
                let design = &self.design[i];
                let condition = &self.conditions[i];
                let b = &mut self.bearers[i];
                let voltage_v = match voltages {
                    Voltages::Given(v) => v[i],
                    Voltages::Controller if !sample => reference.map(|_| b.voltage_v),
                    Voltages::Controller => reference.map(|(r, takeup)| {
                        let u = ControlInputs {
                            reference: r,
                            cam_angle_rad: b.cam_angle_rad,
                            motor_speed_rad_s: b.motor.speed_rad_s,
                            current_a: b.motor.current_a,
                            feedforward_nm: takeup * feedforward_nm(design, self.feedforward.at(j, r.0), r),
                            motor_per_cam: design.motor_per_cam(),
                            resistance_ohm: design.motor.resistance_ohm(b.motor.temperature_c),
                            inductance_h: design.motor.inductance_h,
                            torque_constant_nm_per_a: design.motor.torque_constant_nm_per_a,
                            back_emf_v_s_per_rad: design.motor.back_emf_v_s_per_rad,
                            supply_voltage_v: self.supply_voltage_v,
                        };
                        cascade(control, &self.switch.params.drive, &mut b.controller, &u, period)
                    }),
                };
                // Rail load at the start of the step plus half its change over the step:
                // the other cams' part from their last speeds, this cam's implicitly.
                // A rail-load factor scales the rail's part, implicitly like the rest;
                // beyond the rail's potential, its extra is work done on the cam.
                let f = condition.rail_load_factor;
                let rail_nm = self.load.cam_torque_nm[j] + 0.5 * h * self.cross_rate[j];
                let rail_damping = 0.5 * h * self.load.own_stiffness_nm_per_rad[j];
                // The rail's inertia (with `rail.dynamics`): its explicit loads as a cam
                // torque, the residual inertia of this hopper's own motion implicitly.
                let (dyn_nm, dyn_inertia) = match &self.rail_modes {
                    Some(m) => {
                        let (s, c) = self.load.sin_cos[j];
                        let (r, w) = (self.load.radius_m[j], self.speeds[j]);
                        let (mv, mh) = (m.vertical.m_lumped[j], m.lateral.m_lumped[j]);
                        // v'' = r (cos θ α − sin θ ω²), h'' = r (sin θ α + cos θ ω²).
                        let pv = self.dyn_v[j] - mv * r * s * w * w;
                        let ph = self.dyn_h[j] + mh * r * c * w * w;
                        (r * (pv * c + ph * s), r * r * (mv * c * c + mh * s * s))
                    }
                    None => (0.0, 0.0),
                };
                let wc0 = b.cam_speed_rad_s;
                let lock_before = p.cam.lock_state(b.cam_angle_rad);
                let inputs = DrivetrainInputs {
                    voltage_v,
                    load_nm: f * rail_nm + tie_share_nm + dyn_nm,
                    load_damping: f * rail_damping,
                    load_inertia_kg_m2: dyn_inertia,
                    energy_tolerance_w,
                    motor_disturbance_nm: condition.ripple_nm(p.motor.torque_nm(b.motor.current_a), b.motor.angle_rad),
                    cam_disturbance_nm: condition.obstruction_torque_nm(b.cam_angle_rad, b.cam_speed_rad_s),
                    ..DrivetrainInputs::default()
                };
                let mut out = step_drivetrain(p, b, &inputs, h, amb, &mut self.ledger);
                let wc = b.cam_speed_rad_s;
                self.ledger.disturbance_work_j -= h * (f - 1.0) * (rail_nm + rail_damping * wc) * wc;
                out.static_cam_torque_nm = f * self.load.cam_torque_nm[j];
                // What this cam delivers: the rail's, the rail's inertia and its share
                // of dragging the back-driven failed cams along.
                out.cam_torque_nm += out.static_cam_torque_nm + dyn_nm + dyn_inertia * (wc - wc0) / h + tie_share_nm;
                out.p_v_n = self.load.loads.vertical_n[j];
                out.p_h_n = self.load.loads.lateral_n[j];
                let e = &mut self.extremes[i];
                e.current_a = e.current_a.max(b.motor.current_a.abs());
                if b.motor.current_a.abs() >= at_limit_a {
                    e.at_limit_s += h;
                }
                if b.voltage_v.abs() >= at_supply_v && b.voltage_v * b.motor.current_a > 0.0 {
                    e.at_supply_s += h;
                }
                e.speed_rad_s = e.speed_rad_s.max(b.motor.speed_rad_s.abs());
                let lock = p.cam.lock_state(b.cam_angle_rad);
                // While the drives throw: once they are idle the stroke is over,
                // however long the caller's last step runs on.
                if lock == LockState::Moving && (reference.is_some() || matches!(voltages, Voltages::Given(_))) {
                    e.torque_max_nm = e.torque_max_nm.max(out.cam_torque_nm);
                    e.torque_min_nm = e.torque_min_nm.min(out.cam_torque_nm);
                }
                if lock != LockState::Moving && lock != lock_before && e.lock_entry.is_none() {
                    e.lock_entry = Some((lock, wc.abs()));
                }
                self.outputs[i] = out;
            }
            if let Some(m) = &self.rail_modes {
                // The hoppers' velocities now, their accelerations over the step, and
                // the modes driven by them.
                for (j, &i) in self.supports.working.iter().enumerate() {
                    let b = &self.bearers[i];
                    let cam = &self.switch.bearers[i].cam;
                    let (uv, uh) = cam.hopper_velocity_m_s(crate::trig::sin_cos(b.cam_angle_rad), b.cam_speed_rad_s);
                    self.rail_v.u_acc[j] = (uv - self.rail_v.u_rate[j]) / h;
                    self.rail_h.u_acc[j] = (uh - self.rail_h.u_rate[j]) / h;
                    self.rail_v.u_rate[j] = uv;
                    self.rail_h.u_rate[j] = uh;
                }
                let zeta = m.damping_ratio;
                self.ledger.rail_damping_j +=
                    m.vertical.advance(&mut self.rail_v, zeta, h) + m.lateral.advance(&mut self.rail_h, zeta, h);
            }
            let Some(m) = &self.rail_modes else { break };
            let c = &mut self.coupling;
            c.end_v.resize(self.dyn_v.len(), 0.0);
            c.end_h.resize(self.dyn_h.len(), 0.0);
            m.vertical.explicit_load_n(&self.rail_v, m.damping_ratio, &mut c.end_v);
            m.lateral.explicit_load_n(&self.rail_h, m.damping_ratio, &mut c.end_h);
            // The residual: the step's mean modal load less the one the cams took.
            let (mut change, mut scale) = (0.0f64, 1.0f64);
            c.residual.clear();
            for (used, (start, end)) in (self.dyn_v.iter().zip(c.start_v.iter().zip(&c.end_v)))
                .chain(self.dyn_h.iter().zip(c.start_h.iter().zip(&c.end_h)))
            {
                let mean = 0.5 * (start + end);
                change = change.max((mean - used).abs());
                scale = scale.max(mean.abs());
                c.residual.push(mean - used);
            }
            if change <= RAIL_COUPLING_TOLERANCE * scale {
                break;
            }
            if pass + 1 == passes {
                settled = false;
                break;
            }
            // Aitken's relaxation (as partitioned fluid-structure solvers use it):
            // the cams' added inertia makes plain passes overshoot, by more the
            // longer the step.
            relaxation = if pass == 0 {
                1.0
            } else {
                let (mut num, mut den) = (0.0, 0.0);
                for (r, r0) in c.residual.iter().zip(&c.residual_before) {
                    num += r0 * (r - r0);
                    den += (r - r0) * (r - r0);
                }
                if den > 0.0 { -relaxation * num / den } else { relaxation }
            };
            for (used, r) in self.dyn_v.iter_mut().chain(self.dyn_h.iter_mut()).zip(&c.residual) {
                *used += relaxation * r;
            }
            std::mem::swap(&mut c.residual, &mut c.residual_before);
        }

        // The working cams' mean speed at the step's end, for the tie's damping.
        let ref_speed_end = if back_driven {
            self.mean_working(|b| b.cam_speed_rad_s)
        } else {
            0.0
        };
        for &i in &self.failed {
            let b = &mut self.bearers[i];
            if back_driven {
                let (k, c) = (BACK_DRIVE_TIE_NM_PER_RAD, BACK_DRIVE_TIE_DAMPING_NM_S_PER_RAD);
                // Its hopper's weight on its cam (eq. 10 with no rail load), with
                // half its change over the step, as the rail's on a working cam.
                let cam = &self.switch.bearers[i].cam;
                let (sin, cos) = crate::trig::sin_cos(b.cam_angle_rad);
                let hopper_nm = cam.static_torque_nm_sc((sin, cos), 0.0, 0.0);
                let inputs = DrivetrainInputs {
                    voltage_v: None,
                    load_nm: hopper_nm,
                    load_damping: -0.5 * h * cam.cam_radius_m * cam.hopper_weight_n() * sin,
                    extra_nm: k * (ref_angle + h * ref_speed - b.cam_angle_rad) + c * ref_speed,
                    extra_damping: k * h + c,
                    energy_tolerance_w,
                    ..DrivetrainInputs::default()
                };
                self.outputs[i] = step_drivetrain(&self.switch.bearers[i], b, &inputs, h, amb, &mut self.ledger);
                self.ledger.tie_damping_j += h * c * (ref_speed_end - b.cam_speed_rad_s).powi(2);
                let e = &mut self.extremes[i];
                e.speed_rad_s = e.speed_rad_s.max(b.motor.speed_rad_s.abs());
            } else {
                // Free: the hopper rides with the rail; the drivetrain is idle.
                b.cam_angle_rad = ref_angle;
                b.cam_speed_rad_s = ref_speed;
                b.voltage_v = 0.0;
                self.outputs[i] = BearerOutputs::default();
            }
        }
        self.t_s += h;
        settled
    }

    /// Command a throw and step until the drives have gone idle and every working
    /// bearer rests locked at the target (`REST_SPEED_FRACTION`, for
    /// `REST_DWELL_S`), or `timeout_s` passes. `on_step` sees every step.
    ///
    /// The run is checked as it goes and at its end: a state that stops being
    /// finite, a current or speed past its physical bound, or an energy ledger that
    /// does not close to `LEDGER_TOLERANCE` makes it a `SimFailure`, not a throw.
    pub fn run_throw(&mut self, to: LockState, timeout_s: f64, mut on_step: impl FnMut(&SwitchSim)) -> ThrowSummary {
        let start = self.t_s;
        let ledger0 = self.ledger;
        let stored0 = self.stored_energy_j();
        self.command_throw(to);
        let halt_before = std::mem::replace(&mut self.halt_past_bounds, true);
        let travel = if to == LockState::Reverse { 1.0 } else { -1.0 };
        let mut failure = None;
        let n = self.bearers.len();
        let (mut peak_torque, mut peak_braking, mut peak_current) = (vec![0.0f64; n], vec![0.0f64; n], vec![0.0f64; n]);
        let mut on_stroke = vec![false; n];
        let mut at_limit_s = vec![0.0f64; n];
        let mut at_supply_s = vec![0.0f64; n];
        let max_steps = (timeout_s / self.dt_s).ceil() as usize;
        let full_stroke = Trajectory {
            from_rad: NORMAL_RAD,
            to_rad: REVERSE_RAD,
            start_s: 0.0,
            duration_s: self.switch.params.control.throw_time_s,
        };
        let rest_cam_speed_rad_s = REST_SPEED_FRACTION * full_stroke.peak_speed_rad_s();
        let mut lock_speed: Vec<Option<f64>> = vec![None; n];
        let planned_lock_speed: Vec<f64> = match self.trajectory {
            Some(tr) => (self.switch.bearers.iter())
                .map(|p| {
                    let tol = p.cam.lock_tolerance_rad * (tr.to_rad - tr.from_rad).signum();
                    (tr.speed_at_angle_rad_s(tr.to_rad - tol).abs())
                        .max(PLANNED_LOCK_SPEED_FLOOR * tr.peak_speed_rad_s())
                })
                .collect(),
            None => vec![0.0; n],
        };
        let mut rested = false;
        let mut at_rest_since: Option<f64> = None;
        for _ in 0..max_steps {
            self.step();
            on_step(self);
            // Every sub-step's extremes: a long step hides nothing.
            for (w, e) in self.extremes.iter().enumerate() {
                peak_current[w] = peak_current[w].max(e.current_a);
                let (driving, braking) = if travel > 0.0 {
                    (e.torque_max_nm, -e.torque_min_nm)
                } else {
                    (-e.torque_min_nm, e.torque_max_nm)
                };
                // f64::max ignores the NaN of a step off the stroke.
                on_stroke[w] |= !driving.is_nan();
                at_limit_s[w] += e.at_limit_s;
                at_supply_s[w] += e.at_supply_s;
                peak_torque[w] = peak_torque[w].max(driving);
                peak_braking[w] = peak_braking[w].max(braking);
            }
            failure = failure
                .or_else(|| self.bound_failure(start))
                .or_else(|| self.last_step_failure(start));
            if failure.is_some() {
                break;
            }
            for (w, e) in self.extremes.iter().enumerate() {
                if let (None, Some((zone, speed))) = (lock_speed[w], e.lock_entry)
                    && zone == to
                {
                    lock_speed[w] = Some(speed);
                }
            }
            // Over once the drives are idle and every working cam has come to rest
            // in the target's zone: a cam that coasts in after its drive went idle
            // (a throw too fast for the drive) is followed through its impact and
            // any bounce, which a run that stopped as it entered the zone hid.
            let locked = self.locked_since.is_some_and(|(zone, _)| zone == to);
            if locked && !self.drives_enabled() && self.cams_at_rest(rest_cam_speed_rad_s) {
                let since = *at_rest_since.get_or_insert(self.t_s);
                // Half a step of tolerance: `t_s` is a sum of steps.
                if self.t_s - since >= REST_DWELL_S - 0.5 * self.dt_s {
                    rested = true;
                    break;
                }
            } else {
                at_rest_since = None;
            }
        }
        // From the last entry into the zone the cams then stayed in; none for a run
        // that timed out with them in the zone but still moving (bouncing, or
        // dragged): it has not ended, and its time would be a guess.
        // A cam resting past its groove (on an end stop that gave that far) is in
        // the zone but not seated: no lock.
        let seated = (self.supports.working.iter())
            .all(|&w| self.switch.bearers[w].cam.seated(self.bearers[w].cam_angle_rad, to));
        let locked_at = (self.locked_since)
            .filter(|&(zone, _)| rested && seated && zone == to)
            .map(|(_, t_s)| t_s - start);
        let toe_gap_m = locked_at.and_then(|_| {
            let angles: Vec<f64> = (self.supports.working.iter())
                .map(|&w| self.bearers[w].cam_angle_rad)
                .collect();
            // Validated bearer positions are never singular.
            self.switch.toe_gap_m(&self.supports, &angles, to).ok()
        });
        if failure.is_none() {
            failure = self.ledger_failure(&ledger0, stored0);
        }
        self.halt_past_bounds = halt_before;
        ThrowSummary {
            to,
            commanded_at_s: start,
            duration_s: locked_at,
            toe_gap_m,
            electrical_energy_j: self.ledger.electrical_in_j - ledger0.electrical_in_j,
            peak_cam_torque_nm: peak_torque,
            peak_braking_torque_nm: peak_braking,
            peak_current_a: peak_current,
            lock_speed_rad_s: lock_speed,
            planned_lock_speed_rad_s: planned_lock_speed,
            on_stroke,
            at_current_limit_s: at_limit_s,
            at_supply_voltage_s: at_supply_s,
            failure,
        }
    }

    /// A throw (`run`, e.g. `run_throw`) from this state; where its energy ledger
    /// does not close, the numerical damping of impacts its sub-step does not
    /// resolve (cams slamming into their grooves on a fast throw), the same throw
    /// again from the same state at 2, 4, ... `LEDGER_REFINEMENT_MAX` times
    /// shorter sub-steps, until one closes. The run kept, its summary and the
    /// factor it ran at; the state is that run's end (or the last's).
    pub fn run_resolving_ledger<T>(
        &mut self,
        mut run: impl FnMut(&mut SwitchSim) -> (ThrowSummary, T),
    ) -> (ThrowSummary, T, usize) {
        let start = self.clone();
        let mut factor = 1;
        loop {
            let (summary, t) = run(self);
            let open = matches!(summary.failure, Some(SimFailure::EnergyLedger { .. }));
            if !open || factor >= LEDGER_REFINEMENT_MAX {
                return (summary, t, factor);
            }
            factor *= 2;
            *self = start.clone();
            self.refine_substeps(factor);
        }
    }

    /// The throw `run_throw` would make from this state (taken by value: the
    /// check runs on it), again at sub-steps `STEP_CHECK_FACTOR` and its square
    /// times shorter (20 times the throw's work), checked against `coarse` (that
    /// throw's summary): whether its peaks are resolved by the step
    /// (`PeakCheck`). A finer run that leaves the model's validity is an error: the
    /// more accurate run says the coarse throw's numbers do not hold.
    pub fn check_peaks(self, coarse: &ThrowSummary, timeout_s: f64) -> Result<PeakCheck, FinerFailure> {
        let finer = |mut sim: SwitchSim, factor: usize| {
            sim.refine_substeps(factor);
            let summary = sim.run_throw(coarse.to, timeout_s, |_| {});
            match summary.failure {
                None => Ok((summary, sim.h_s)),
                Some(failure) => Err(FinerFailure {
                    substep_s: sim.h_s,
                    failure,
                }),
            }
        };
        let (fine, _) = finer(self.clone(), STEP_CHECK_FACTOR)?;
        let (finest, h_s) = finer(self, STEP_CHECK_FACTOR * STEP_CHECK_FACTOR)?;
        Ok(PeakCheck::of(coarse, &fine, &finest, STEP_CHECK_FACTOR, h_s))
    }

    /// Long enough for any throw the controller can make: its trajectory, half as
    /// long again for a slow one, the settling time and a second, s.
    pub fn throw_timeout_s(&self) -> f64 {
        let c = &self.switch.params.control;
        1.5 * c.throw_time_s + c.settle_time_s + 1.0
    }

    fn is_finite(&self) -> bool {
        // `x · 0` is zero for a finite `x` and NaN otherwise: one test a bearer,
        // as this runs every step.
        self.bearers.iter().all(|b| {
            [
                b.motor.current_a,
                b.motor.speed_rad_s,
                b.motor.temperature_c,
                b.cam_angle_rad,
                b.cam_speed_rad_s,
            ]
            .iter()
            .map(|x| x * 0.0)
            .sum::<f64>()
                == 0.0
        })
    }

    /// Energy in (electrical, disturbances) against losses and the change in
    /// stored energy since `ledger0` and `stored0_j`: a failure if it does not close.
    fn ledger_failure(&self, ledger0: &EnergyLedger, stored0_j: f64) -> Option<SimFailure> {
        let l = &self.ledger;
        let input = (l.electrical_in_j - ledger0.electrical_in_j) + (l.disturbance_work_j - ledger0.disturbance_work_j);
        let losses = l.losses_j() - ledger0.losses_j();
        let stored = self.stored_energy_j() - stored0_j;
        let residual_j = input - losses - stored;
        let scale_j = (l.electrical_in_j - ledger0.electrical_in_j).abs().max(losses.abs());
        (!residual_j.is_finite() || residual_j.abs() > LEDGER_TOLERANCE * scale_j + LEDGER_FLOOR_J)
            .then_some(SimFailure::EnergyLedger { residual_j, scale_j })
    }
}

/// Relative displacement across the backlash, pinion minus rack, m.
fn relative_displacement(p: &Bearer, b: &BearerState) -> f64 {
    p.rack_m_per_gear_rad() * b.gear.input_angle_rad - p.linkage.cam_gear_radius_m * b.cam_angle_rad
}

/// Motor torque the controller expects a bearer to need on its trajectory, N·m.
fn feedforward_nm(p: &Bearer, static_cam_nm: f64, reference: (f64, f64, f64)) -> f64 {
    let (_, omega, alpha) = reference;
    let (k, ik) = (p.cam_per_motor(), p.motor_per_cam());
    let cam_nm = static_cam_nm + p.cam_side_inertia_kg_m2() * alpha + p.cam_side_friction_nm_s_per_rad() * omega;
    let e = p.gearhead.steady_efficiency_factor(cam_nm * omega);
    e * cam_nm * k
        + ((p.motor.rotor_inertia_kg_m2 + p.gearhead.input_inertia_kg_m2) * alpha
            + (p.motor.viscous_friction_nm_s_per_rad + p.gearhead.viscous_damping_nm_s_per_rad) * omega)
            * ik
}

/// One step of one bearer's drivetrain (see module docs): armature, rotor, shaft,
/// gearhead, backlash, rack and cams, end stops, by linearly implicit Euler.
///
/// Backward Euler loses `½ a Δx²` of every quadratic energy `½ a x²` per step: its
/// numerical damping, which keeps the stiff modes stable and is negligible while
/// they are quiet, but at an impact (the flanks meeting, the cam dropping into its
/// groove) it takes a visible share of the impact's energy. So a step whose loss
/// exceeds `u.energy_tolerance_w · h` is taken again in 2, 4, ... 16 pieces until
/// each piece is within its share; only impacts pay for it.
pub fn step_drivetrain(
    p: &Bearer,
    s: &mut BearerState,
    u: &DrivetrainInputs,
    h: f64,
    ambient_c: f64,
    ledger: &mut EnergyLedger,
) -> BearerOutputs {
    let (s0, ledger0) = (*s, *ledger);
    let (mut out, defect) = implicit_step(p, s, u, h, ambient_c, ledger);
    if u.energy_tolerance_w > 0.0 && defect > u.energy_tolerance_w * h {
        for pieces in [2usize, 4, 8, 16] {
            (*s, *ledger) = (s0, ledger0);
            let hp = h / pieces as f64;
            let mut worst = 0.0f64;
            for _ in 0..pieces {
                let (o, d) = implicit_step(p, s, u, hp, ambient_c, ledger);
                out = o;
                worst = worst.max(d);
            }
            if worst <= u.energy_tolerance_w * hp {
                break;
            }
        }
    }
    // The cam's own inertia and friction torque over the whole step.
    let cam = &p.cam;
    out.cam_torque_nm = cam.inertia_kg_m2 * (s.cam_speed_rad_s - s0.cam_speed_rad_s) / h
        + cam.friction_nm_s_per_rad * s.cam_speed_rad_s;
    out
}

/// One linearly implicit Euler step; returns the outputs and the step's numerical
/// loss `Σ ½ a Δx²`, J.
fn implicit_step(
    p: &Bearer,
    s: &mut BearerState,
    u: &DrivetrainInputs,
    h: f64,
    ambient_c: f64,
    ledger: &mut EnergyLedger,
) -> (BearerOutputs, f64) {
    let (m, g, l, cam) = (&p.motor, &p.gearhead, &p.linkage, &p.cam);
    let r = p.rack_m_per_gear_rad();
    let rh = l.cam_gear_radius_m;
    let jc = p.cam_side_inertia_kg_m2();
    let bc = p.cam_side_friction_nm_s_per_rad();
    let res = m.resistance_ohm(s.motor.temperature_c);
    let ih = 1.0 / h;
    let phi0 = s.motor.angle_rad - s.gear.input_angle_rad;
    // Each component's law over the step, linear in the end's speeds: the shaft
    // (eq. 5), the armature (eq. 1); the contacts and the gear loss per mode below.
    let (shaft0, ksh) = g.shaft_over_step(phi0, h);
    let d0 = relative_displacement(p, s);
    let demand_nm = r * s.contact_force_n;
    let mut band = LossBand::of(s.gear.input_speed_rad_s);
    let (i0, wm0, wg0, wc0, th0) = (
        s.motor.current_a,
        s.motor.speed_rad_s,
        s.gear.input_speed_rad_s,
        s.cam_speed_rad_s,
        s.cam_angle_rad,
    );

    let (a11, a12, b1) = m.armature_over_step(i0, u.voltage_v, res, h);
    let q1 = 1.0 / a11; // the armature's row does not depend on the contact modes
    let mut contact = l.flank(d0);
    let mut stop = cam.stop_side(th0);
    let mut sol = [0.0; 4];
    // The modes `sol` was solved in: the step's laws and books are theirs.
    let mut solved = (contact, stop, band);
    let mut settled = false;
    for _pass in 0..4 {
        let (loss_a, loss_b) = g.loss_torque_nm(demand_nm, band);
        let (f0, kf) = l.contact_over_step(d0, contact, h);
        let (ts0, ksd) = cam.end_stop_over_step(th0, stop, h);
        // Tridiagonal system in (i, ω_m, ω_gi, ω_c).
        let (a21, a22, a23) = (
            -m.torque_constant_nm_per_a,
            m.rotor_inertia_kg_m2 * ih + m.viscous_friction_nm_s_per_rad + ksh,
            -ksh,
        );
        let b2 = m.rotor_inertia_kg_m2 * wm0 * ih - shaft0 + u.motor_disturbance_nm;
        let (a32, a33, a34) = (
            -ksh,
            g.input_inertia_kg_m2 * ih + g.viscous_damping_nm_s_per_rad + ksh + r * r * kf + loss_b,
            -r * rh * kf,
        );
        let b3 = g.input_inertia_kg_m2 * wg0 * ih + shaft0 - r * f0 - loss_a;
        let a43 = -rh * kf * r;
        let a44 = (jc + u.load_inertia_kg_m2) * ih + bc + rh * rh * kf + u.load_damping + ksd + u.extra_damping;
        let b4 = (jc + u.load_inertia_kg_m2) * wc0 * ih + rh * f0 - u.load_nm + ts0 + u.extra_nm + u.cam_disturbance_nm;
        // Eliminate from both ends and meet in the middle: the two outer pivots are
        // independent, so the divisions on the critical path are two, not four.
        let q4 = 1.0 / a44;
        let (aa, bb, e) = (a22 - a21 * a12 * q1, a23, b2 - a21 * b1 * q1);
        let (cc, dd, f) = (a32, a33 - a34 * a43 * q4, b3 - a34 * b4 * q4);
        let qd = 1.0 / (aa * dd - bb * cc);
        let wm = (e * dd - bb * f) * qd;
        let wg = (aa * f - cc * e) * qd;
        let i = (b1 - a12 * wm) * q1;
        let wc = (b4 - a43 * wg) * q4;
        sol = [i, wm, wg, wc];
        solved = (contact, stop, band);

        // Active set: the contact modes at the end of the step, each on where the
        // end penetrates unless its law there would pull: a damped contact parting
        // faster than its spring relaxes is clipped (no force), not made again
        // (which would pull, and flip on and off for every pass).
        let ddot = r * wg - rh * wc;
        let flank = l.flank(d0 + h * ddot);
        let (fe0, kfe) = l.contact_over_step(d0, flank, h);
        let new_contact = if LinkageParams::would_pull(fe0 + kfe * ddot, flank) {
            0
        } else {
            flank
        };
        let side = cam.stop_side(th0 + h * wc);
        let (te0, kse) = cam.end_stop_over_step(th0, side, h);
        let new_stop = if CamHopperParams::would_pull(te0 - kse * wc, side) {
            0
        } else {
            side
        };
        let new_band = LossBand::of(wg);
        if new_contact == contact && new_stop == stop && new_band == band {
            settled = true;
            break;
        }
        (contact, stop, band) = (new_contact, new_stop, new_band);
    }
    let [i, wm, wg, wc] = sol;
    let (contact, stop, band) = solved;
    let ddot = r * wg - rh * wc;
    // The law at the step's end: zero where the contact is off, clipped or in
    // the gap; where the active set ran out of passes, what its last solve left.
    let force = l.contact_force_n(d0 + h * ddot, ddot);

    s.motor.current_a = i;
    s.motor.speed_rad_s = wm;
    s.motor.angle_rad += h * wm;
    s.gear.input_speed_rad_s = wg;
    s.gear.input_angle_rad += h * wg;
    s.cam_speed_rad_s = wc;
    s.cam_angle_rad += h * wc;
    s.voltage_v = u.voltage_v.unwrap_or(0.0);
    s.contact_force_n = force;
    let (loss_a, loss_b) = g.loss_torque_nm(demand_nm, band);
    let efficiency_loss_w = (loss_a + loss_b * wg) * wg;

    let copper_w = res * i * i;
    let gear_loss_w = g.viscous_damping_nm_s_per_rad * wg * wg + efficiency_loss_w;
    let shaft_loss_w = g.shaft_damping_nm_s_per_rad * (wm - wg).powi(2);
    ledger.electrical_in_j += h * s.voltage_v * i;
    ledger.copper_j += h * copper_w;
    ledger.motor_friction_j += h * m.viscous_friction_nm_s_per_rad * wm * wm;
    ledger.motor_conversion_j += h * (m.back_emf_v_s_per_rad - m.torque_constant_nm_per_a) * wm * i;
    ledger.shaft_damping_j += h * shaft_loss_w;
    ledger.gear_viscous_j += h * g.viscous_damping_nm_s_per_rad * wg * wg;
    ledger.gear_efficiency_j += h * efficiency_loss_w;
    if contact != 0 {
        ledger.contact_damping_j += h * l.contact_damping_n_s_per_m * ddot * ddot;
    } else if settled {
        // Off: the elastic energy parting or clipped flanks give up without force
        // is the damper's (it outran the spring's relaxation); zero in the gap.
        ledger.contact_damping_j += l.contact_energy_j(d0) - l.contact_energy_j(d0 + h * ddot);
    }
    ledger.cam_friction_j += h * bc * wc * wc;
    ledger.disturbance_work_j += h * (u.motor_disturbance_nm * wm + u.cam_disturbance_nm * wc);
    if stop != 0 {
        ledger.end_stop_damping_j += h * cam.end_stop_damping_nm_s_per_rad * wc * wc;
    } else if settled {
        ledger.end_stop_damping_j += cam.end_stop_energy_j(th0) - cam.end_stop_energy_j(th0 + h * wc);
    }
    if u.voltage_v.is_none() {
        ledger.bridge_open_j += 0.5 * m.inductance_h * i0 * i0;
    }

    s.motor.temperature_c += h * m.temperature_rate_k_s(i, s.motor.temperature_c, ambient_c);
    s.gear.temperature_c += h * g.temperature_rate_k_s(gear_loss_w + shaft_loss_w, s.gear.temperature_c, ambient_c);

    let mut defect = 0.5
        * (m.rotor_inertia_kg_m2 * (wm - wm0).powi(2)
            + g.input_inertia_kg_m2 * (wg - wg0).powi(2)
            + (jc + u.load_inertia_kg_m2) * (wc - wc0).powi(2)
            + g.shaft_stiffness_nm_per_rad * (h * (wm - wg)).powi(2));
    if u.voltage_v.is_some() {
        defect += 0.5 * m.inductance_h * (i - i0).powi(2);
    }
    if contact != 0 {
        defect += 0.5 * l.contact_stiffness_n_per_m * (h * ddot).powi(2);
    }
    if stop != 0 {
        defect += 0.5 * cam.end_stop_stiffness_nm_per_rad * (h * wc).powi(2);
    }
    if !settled {
        // Modes that did not agree within the passes: the books are not closed,
        // so `step_drivetrain` takes the step again in pieces.
        defect = f64::INFINITY;
    }
    let out = BearerOutputs {
        shaft_torque_nm: g.shaft_torque_nm(s.motor.angle_rad - s.gear.input_angle_rad, wm - wg),
        contact_force_n: force,
        ..BearerOutputs::default()
    };
    (out, defect)
}
