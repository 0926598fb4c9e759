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

use crate::cam::{LockState, NORMAL_RAD, REVERSE_RAD};
use crate::condition::Condition;
use crate::control::{ControlInputs, ControllerState, Trajectory, cascade};
use crate::error::ParamError;
use crate::gearhead::{GearheadState, LossBand};
use crate::motor::MotorState;
use crate::quasi_static::{Direction, profile, stroke_angles};
use crate::rail::Supports;
use crate::switch::{Bearer, FailedBearer, LoadState, Switch};

/// Stiffness and damping tying a back-driven failed bearer's cam to the working
/// bearers' through the rail, N·m/rad and N·m·s/rad. The rail is locally much
/// stiffer than the failed drivetrain's drag, so the exact value matters little.
const BACK_DRIVE_TIE_NM_PER_RAD: f64 = 2.0e4;
const BACK_DRIVE_TIE_DAMPING_NM_S_PER_RAD: f64 = 50.0;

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
    /// Time from command until every working bearer was locked at the target, s.
    pub duration_s: Option<f64>,
    pub electrical_energy_j: f64,
    /// Per bearer (0 for failed ones): the largest eq. (10) cam torque while the
    /// cam was on its stroke, N·m. At the ends the grooves, not the cam, hold the
    /// rail, and tooth impacts there are not a drive requirement.
    pub peak_cam_torque_nm: Vec<f64>,
    /// Per bearer: the largest motor current magnitude, A.
    pub peak_current_a: Vec<f64>,
}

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
}

/// A switch and its state, advanced in fixed steps.
#[derive(Debug, Clone)]
pub struct SwitchSim {
    switch: Switch,
    powered: Vec<bool>,
    supports: Supports,
    dt_s: f64,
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
        if !(dt_s > 0.0 && dt_s <= 0.01) {
            return Err(ParamError::new("dt_s", format!("must be in (0, 0.01] s, got {dt_s}")));
        }
        let supports = switch.supports(working)?;
        let feedforward = FeedforwardTable::new(&switch, working)?;
        let n = switch.bearers.len();
        let mut powered = vec![false; n];
        for &w in working {
            powered[w] = true;
        }
        let amb = switch.params.ambient_temperature_c;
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
            t_s: 0.0,
            bearers,
            outputs: vec![BearerOutputs::default(); n],
            ledger: EnergyLedger::default(),
            trajectory: None,
            load: LoadState::default(),
            feedforward,
            failed: (0..n).filter(|i| !working.contains(i)).collect(),
            angles: Vec::new(),
            speeds: Vec::new(),
            cross_rate: Vec::new(),
        };
        sim.rest_at(NORMAL_RAD);
        Ok(sim)
    }

    pub fn snapshot(&self) -> SimSnapshot {
        SimSnapshot {
            t_s: self.t_s,
            working: self.supports.working.clone(),
            bearers: self.bearers.clone(),
            conditions: self.conditions.clone(),
            ledger: self.ledger,
            grease_c: self.grease_c.clone(),
        }
    }

    /// Continue from a snapshot of a simulation of the same switch.
    pub fn restore(&mut self, s: &SimSnapshot) -> Result<(), ParamError> {
        if s.bearers.len() != self.bearers.len() {
            return Err(ParamError::new(
                "snapshot.bearers",
                format!("{} bearers, the switch has {}", s.bearers.len(), self.bearers.len()),
            ));
        }
        self.set_working(&s.working)?;
        if s.grease_c.len() == self.grease_c.len() {
            self.grease_c = s.grease_c.clone();
        }
        for (b, c) in s.conditions.iter().enumerate() {
            self.set_condition(b, *c)?;
        }
        self.bearers = s.bearers.clone();
        self.t_s = s.t_s;
        self.ledger = s.ledger;
        Ok(())
    }

    /// Change which bearers are powered (a bearer fails, or is repaired). The rail's
    /// supports and the controller's feedforward follow the new working set.
    pub fn set_working(&mut self, working: &[usize]) -> Result<(), ParamError> {
        let supports = self.switch.supports(working)?;
        self.feedforward = FeedforwardTable::new(&self.switch, working)?;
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
        self.failed = (0..n).filter(|i| !working.contains(i)).collect();
        Ok(())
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
            let relax = |t: f64, h: f64, c: f64| amb + (t - amb) * (-h / c * duration_s).exp();
            st.motor.temperature_c = relax(
                st.motor.temperature_c,
                p.motor.heat_dissipation_w_per_k,
                p.motor.heat_capacity_j_per_k,
            );
            st.gear.temperature_c = relax(
                st.gear.temperature_c,
                p.gearhead.heat_dissipation_w_per_k,
                p.gearhead.heat_capacity_j_per_k,
            );
            st.voltage_v = 0.0;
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
    pub fn is_powered(&self, bearer: usize) -> bool {
        self.powered[bearer]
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
        let mut it = self
            .supports
            .working
            .iter()
            .map(|&w| self.switch.bearers[w].cam.lock_state(self.bearers[w].cam_angle_rad));
        let first = it.next().unwrap_or(LockState::Moving);
        if it.all(|s| s == first) {
            first
        } else {
            LockState::Moving
        }
    }

    /// Start a throw to `to` now, over the configured throw time.
    pub fn command_throw(&mut self, to: LockState) {
        let target = match to {
            LockState::Reverse => REVERSE_RAD,
            _ => NORMAL_RAD,
        };
        let from = self.mean_working_angle();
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
    }

    fn mean_working_angle(&self) -> f64 {
        let w = &self.supports.working;
        w.iter().map(|&i| self.bearers[i].cam_angle_rad).sum::<f64>() / w.len() as f64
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
        }
        let angles: Vec<f64> = self
            .supports
            .working
            .iter()
            .map(|&w| self.bearers[w].cam_angle_rad)
            .collect();
        let ls = self.switch.load_state(&self.supports, &angles);
        e + self.switch.potential_energy_j(&self.supports, &ls)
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
        let h = self.dt_s;
        let n_work = self.supports.len();
        self.angles.clear();
        self.speeds.clear();
        for &w in &self.supports.working {
            self.angles.push(self.bearers[w].cam_angle_rad);
            self.speeds.push(self.bearers[w].cam_speed_rad_s);
        }
        self.switch
            .load_state_into(&self.supports, &self.angles, &mut self.load);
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

        // The throw controller's reference this step, if the drives are on.
        let control = &self.switch.params.control;
        let reference = match (voltages, self.trajectory) {
            (Voltages::Controller, Some(tr)) if self.drives_enabled() => {
                Some((tr.at(self.t_s), tr.takeup(self.t_s, control.takeup_time_s)))
            }
            _ => None,
        };

        let amb = self.switch.params.ambient_temperature_c;
        for (j, &i) in self.supports.working.iter().enumerate() {
            let p = &self.switch.bearers[i];
            let design = &self.design[i];
            let condition = &self.conditions[i];
            let b = &mut self.bearers[i];
            let voltage_v = match voltages {
                Voltages::Given(v) => v[i],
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
                    };
                    cascade(control, &self.switch.params.drive, &mut b.controller, &u, h)
                        .clamp(-self.supply_voltage_v, self.supply_voltage_v)
                }),
            };
            // Rail load at the start of the step plus half its change over the step:
            // the other cams' part from their last speeds, this cam's implicitly.
            // A rail-load factor scales the rail's part, implicitly like the rest;
            // beyond the rail's potential, its extra is work done on the cam.
            let f = condition.rail_load_factor;
            let rail_nm = self.load.cam_torque_nm[j] + 0.5 * h * self.cross_rate[j];
            let rail_damping = 0.5 * h * self.load.own_stiffness_nm_per_rad[j];
            let inputs = DrivetrainInputs {
                voltage_v,
                load_nm: f * rail_nm + tie_reaction_nm * inv_n_work,
                load_damping: f * rail_damping,
                motor_disturbance_nm: condition.ripple_nm(p.motor.torque_nm(b.motor.current_a), b.motor.angle_rad),
                cam_disturbance_nm: condition.obstruction_torque_nm(b.cam_angle_rad, b.cam_speed_rad_s),
                ..DrivetrainInputs::default()
            };
            let mut out = step_drivetrain(p, b, &inputs, h, amb, &mut self.ledger);
            let wc = b.cam_speed_rad_s;
            self.ledger.disturbance_work_j -= h * (f - 1.0) * (rail_nm + rail_damping * wc) * wc;
            out.static_cam_torque_nm = f * self.load.cam_torque_nm[j];
            out.cam_torque_nm += out.static_cam_torque_nm;
            out.p_v_n = self.load.loads.vertical_n[j];
            out.p_h_n = self.load.loads.lateral_n[j];
            self.outputs[i] = out;
        }

        for &i in &self.failed {
            let b = &mut self.bearers[i];
            if back_driven {
                let (k, c) = (BACK_DRIVE_TIE_NM_PER_RAD, BACK_DRIVE_TIE_DAMPING_NM_S_PER_RAD);
                let inputs = DrivetrainInputs {
                    voltage_v: None,
                    extra_nm: k * (ref_angle + h * ref_speed - b.cam_angle_rad) + c * ref_speed,
                    extra_damping: k * h + c,
                    ..DrivetrainInputs::default()
                };
                self.outputs[i] = step_drivetrain(&self.switch.bearers[i], b, &inputs, h, amb, &mut self.ledger);
            } else {
                // Free: the hopper rides with the rail; the drivetrain is idle.
                b.cam_angle_rad = ref_angle;
                b.cam_speed_rad_s = ref_speed;
                b.voltage_v = 0.0;
                self.outputs[i] = BearerOutputs::default();
            }
        }
        self.t_s += h;
    }

    /// Command a throw and step until every working bearer is locked at the target
    /// and the drives have gone idle, or `timeout_s` passes. `on_step` sees every step.
    pub fn run_throw(&mut self, to: LockState, timeout_s: f64, mut on_step: impl FnMut(&SwitchSim)) -> ThrowSummary {
        let start = self.t_s;
        let e0 = self.ledger.electrical_in_j;
        self.command_throw(to);
        let mut locked_at = None;
        let n = self.bearers.len();
        let (mut peak_torque, mut peak_current) = (vec![0.0f64; n], vec![0.0f64; n]);
        let max_steps = (timeout_s / self.dt_s).ceil() as usize;
        for _ in 0..max_steps {
            self.step();
            on_step(self);
            for &w in &self.supports.working {
                let (b, p) = (&self.bearers[w], &self.switch.bearers[w]);
                peak_current[w] = peak_current[w].max(b.motor.current_a.abs());
                if p.cam.lock_state(b.cam_angle_rad) == LockState::Moving {
                    peak_torque[w] = peak_torque[w].max(self.outputs[w].cam_torque_nm);
                }
            }
            if locked_at.is_none() && self.lock_state() == to {
                locked_at = Some(self.t_s - start);
            }
            if locked_at.is_some() && !self.drives_enabled() {
                break;
            }
        }
        ThrowSummary {
            to,
            commanded_at_s: start,
            duration_s: locked_at,
            electrical_energy_j: self.ledger.electrical_in_j - e0,
            peak_cam_torque_nm: peak_torque,
            peak_current_a: peak_current,
        }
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

fn sign3(x: f64) -> i8 {
    if x > 0.0 {
        1
    } else if x < 0.0 {
        -1
    } else {
        0
    }
}

/// One linearly implicit Euler step of one bearer's drivetrain (see module docs):
/// armature, rotor, shaft, gearhead, backlash, rack and cams, end stops.
pub fn step_drivetrain(
    p: &Bearer,
    s: &mut BearerState,
    u: &DrivetrainInputs,
    h: f64,
    ambient_c: f64,
    ledger: &mut EnergyLedger,
) -> BearerOutputs {
    let (m, g, l, cam) = (&p.motor, &p.gearhead, &p.linkage, &p.cam);
    let r = p.rack_m_per_gear_rad();
    let rh = l.cam_gear_radius_m;
    let jc = p.cam_side_inertia_kg_m2();
    let bc = p.cam_side_friction_nm_s_per_rad();
    let res = m.resistance_ohm(s.motor.temperature_c);
    let (ks, cs) = (g.shaft_stiffness_nm_per_rad, g.shaft_damping_nm_s_per_rad);
    let ksh = ks * h + cs;
    let ih = 1.0 / h;
    let phi0 = s.motor.angle_rad - s.gear.input_angle_rad;
    let d0 = relative_displacement(p, s);
    let demand_nm = r * s.contact_force_n;
    let mut band = LossBand::of(s.gear.input_speed_rad_s);
    let half_gap = 0.5 * l.backlash_m;
    let (i0, wm0, wg0, wc0, th0) = (
        s.motor.current_a,
        s.motor.speed_rad_s,
        s.gear.input_speed_rad_s,
        s.cam_speed_rad_s,
        s.cam_angle_rad,
    );

    let mut contact = sign3(l.penetration_m(d0));
    let mut stop = sign3(cam.stop_penetration_rad(th0));
    let mut sol = [0.0; 4];
    let (mut f0, mut kf) = (0.0, 0.0);
    for _pass in 0..4 {
        let (loss_a, loss_b) = g.loss_torque_nm(demand_nm, band);
        (f0, kf) = match contact {
            0 => (0.0, 0.0),
            sg => (
                l.contact_stiffness_n_per_m * (d0 - f64::from(sg) * half_gap),
                l.contact_stiffness_n_per_m * h + l.contact_damping_n_s_per_m,
            ),
        };
        let (ts0, ksd) = match stop {
            0 => (0.0, 0.0),
            sg => {
                let end = if sg > 0 { REVERSE_RAD } else { NORMAL_RAD };
                (
                    -cam.end_stop_stiffness_nm_per_rad * (th0 - end),
                    cam.end_stop_stiffness_nm_per_rad * h + cam.end_stop_damping_nm_s_per_rad,
                )
            }
        };
        // Tridiagonal system in (i, ω_m, ω_gi, ω_c).
        let (a11, a12, b1) = match u.voltage_v {
            Some(v) => (
                m.inductance_h * ih + res,
                m.back_emf_v_s_per_rad,
                m.inductance_h * i0 * ih + v,
            ),
            None => (1.0, 0.0, 0.0),
        };
        let (a21, a22, a23) = (
            -m.torque_constant_nm_per_a,
            m.rotor_inertia_kg_m2 * ih + m.viscous_friction_nm_s_per_rad + ksh,
            -ksh,
        );
        let b2 = m.rotor_inertia_kg_m2 * wm0 * ih - ks * phi0 + u.motor_disturbance_nm;
        let (a32, a33, a34) = (
            -ksh,
            g.input_inertia_kg_m2 * ih + g.viscous_damping_nm_s_per_rad + ksh + r * r * kf + loss_b,
            -r * rh * kf,
        );
        let b3 = g.input_inertia_kg_m2 * wg0 * ih + ks * phi0 - r * f0 - loss_a;
        let a43 = -rh * kf * r;
        let a44 = jc * ih + bc + rh * rh * kf + u.load_damping + ksd + u.extra_damping;
        let b4 = jc * wc0 * ih + rh * f0 - u.load_nm + ts0 + u.extra_nm + u.cam_disturbance_nm;
        // Eliminate from both ends and meet in the middle: the two outer pivots are
        // independent, so the divisions on the critical path are two, not four.
        let (q1, q4) = (1.0 / a11, 1.0 / a44);
        let (aa, bb, e) = (a22 - a21 * a12 * q1, a23, b2 - a21 * b1 * q1);
        let (cc, dd, f) = (a32, a33 - a34 * a43 * q4, b3 - a34 * b4 * q4);
        let qd = 1.0 / (aa * dd - bb * cc);
        let wm = (e * dd - bb * f) * qd;
        let wg = (aa * f - cc * e) * qd;
        let i = (b1 - a12 * wm) * q1;
        let wc = (b4 - a43 * wg) * q4;
        sol = [i, wm, wg, wc];

        // Active set: the contact modes at the end of the step.
        let ddot = r * wg - rh * wc;
        let mut new_contact = sign3(l.penetration_m(d0 + h * ddot));
        if new_contact != 0 && new_contact == contact && (f0 + kf * ddot) * f64::from(contact) < 0.0 {
            new_contact = 0; // a damper cannot pull the flanks together
        }
        let mut new_stop = sign3(cam.stop_penetration_rad(th0 + h * wc));
        if new_stop != 0 && new_stop == stop && (ts0 - ksd * wc) * f64::from(stop) > 0.0 {
            new_stop = 0;
        }
        let new_band = LossBand::of(wg);
        if new_contact == contact && new_stop == stop && new_band == band {
            break;
        }
        (contact, stop, band) = (new_contact, new_stop, new_band);
    }
    let [i, wm, wg, wc] = sol;
    let ddot = r * wg - rh * wc;
    let force = f0 + kf * ddot;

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
    let shaft_loss_w = cs * (wm - wg).powi(2);
    ledger.electrical_in_j += h * s.voltage_v * i;
    ledger.copper_j += h * copper_w;
    ledger.motor_friction_j += h * m.viscous_friction_nm_s_per_rad * wm * wm;
    ledger.shaft_damping_j += h * shaft_loss_w;
    ledger.gear_viscous_j += h * g.viscous_damping_nm_s_per_rad * wg * wg;
    ledger.gear_efficiency_j += h * efficiency_loss_w;
    if contact != 0 {
        ledger.contact_damping_j += h * l.contact_damping_n_s_per_m * ddot * ddot;
    }
    ledger.cam_friction_j += h * bc * wc * wc;
    ledger.disturbance_work_j += h * (u.motor_disturbance_nm * wm + u.cam_disturbance_nm * wc);
    if stop != 0 {
        ledger.end_stop_damping_j += h * cam.end_stop_damping_nm_s_per_rad * wc * wc;
    }

    s.motor.temperature_c += h * m.temperature_rate_k_s(i, s.motor.temperature_c, ambient_c);
    s.gear.temperature_c += h * g.temperature_rate_k_s(gear_loss_w + shaft_loss_w, s.gear.temperature_c, ambient_c);

    BearerOutputs {
        shaft_torque_nm: ks * (s.motor.angle_rad - s.gear.input_angle_rad) + cs * (wm - wg),
        contact_force_n: force,
        cam_torque_nm: cam.inertia_kg_m2 * (wc - wc0) * ih + cam.friction_nm_s_per_rad * wc,
        static_cam_torque_nm: 0.0,
        p_v_n: 0.0,
        p_h_n: 0.0,
    }
}
