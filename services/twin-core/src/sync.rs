//! The synchroniser: the twin's plant model advanced by the measured terminal
//! voltages, one aligned instant at a time, with the estimator learning each
//! bearer's condition from the measurements and pulling the model's state onto them.
//!
//! A bearer with no sample at an instant goes on from the model's own prediction
//! on its last measured voltage, for at most `HOLD_INPUT_S`; after that its bridge
//! is taken as open (a drive left at a throw's voltage for seconds would run the
//! model's cam into its stop). The estimator skips it and widens its uncertainty.

use repoint_api::BearerNumber;
use repoint_api::{DriveStatus, Sample};
use repoint_estimator::{Channel, EstimatorParams, SwitchEstimator};
use repoint_plant::cam::{NORMAL_RAD, REVERSE_RAD};
use repoint_plant::condition::Condition;
use repoint_plant::sim::StateCorrection;
use repoint_plant::{ParamError, SimFailure, Switch, SwitchSim};

use crate::records::{ModelValues, TelemetryRow};

/// Time constant of the residual RMS, s.
const RESIDUAL_TAU_S: f64 = 1.0;
/// Longest a missing bearer's last voltage is held, s.
const HOLD_INPUT_S: f64 = 0.1;
/// The model is at rest below these (its own settling after a throw is slower).
const REST_SPEED_RAD_S: f64 = 1e-3;
const REST_CURRENT_A: f64 = 1e-3;
/// At rest, the model's temperatures are brought up to date this often, steps.
const SETTLE_EVERY_STEPS: u64 = 1000;
/// Measured standstill this long, drives open, and the model is held still
/// (`SwitchSim::hold`): long enough that a motor coasting after its bridge opened
/// has shown it moves.
const HOLD_AFTER_S: f64 = 0.1;
/// The most a held motor's encoder may have turned over `HOLD_AFTER_S`, rad: a
/// few counts of a 4096-count encoder dithering on an edge, a thousandth of a
/// throw's speed.
const HOLD_MAX_TURN_RAD: f64 = 0.01;
/// The most the model's cam may differ from the measured one to be held, rad:
/// 25 counts of a 16384-count cam encoder; the state correction brings a
/// stepping model well within it.
const HOLD_MAX_CAM_ERROR_RAD: f64 = 0.01;

pub struct Synchroniser {
    pub sim: SwitchSim,
    pub estimator: SwitchEstimator,
    dt_s: f64,
    store_key: i64,
    /// The last sample of each bearer, and the steps since it.
    pub last: Vec<Option<Sample>>,
    since_last: Vec<u64>,
    voltages: Vec<Option<f64>>,
    corrections: Vec<StateCorrection>,
    /// Exponentially weighted mean square of model minus measured: current, speed,
    /// cam angle.
    pub residual_ms: Vec<[f64; 3]>,
    /// Instants passed at rest that the model has not yet been advanced over.
    rest_steps: u64,
    /// The measured standstill so far: its instants, and each motor's angle when
    /// it began.
    still_steps: u64,
    still_from_rad: Vec<Option<f64>>,
    /// The working set changed: the load is shared anew, so the model must step.
    working_changed: bool,
    /// A working set the model refused, not tried again each step.
    refused_working: Option<Vec<usize>>,
    steps_outside_validity: u64,
    last_step_valid: bool,
}

impl Synchroniser {
    pub fn new(switch: Switch, params: &EstimatorParams, dt_s: f64, store_key: i64) -> Result<Self, ParamError> {
        let n = switch.bearers.len();
        Ok(Self {
            estimator: SwitchEstimator::new(&switch, params.clone(), dt_s)?,
            sim: SwitchSim::new(switch.clone(), &switch.all_bearers(), dt_s)?,
            dt_s,
            store_key,
            last: vec![None; n],
            since_last: vec![0; n],
            voltages: vec![None; n],
            corrections: Vec::with_capacity(n),
            residual_ms: vec![[0.0; 3]; n],
            rest_steps: 0,
            still_steps: 0,
            still_from_rad: vec![None; n],
            working_changed: false,
            refused_working: None,
            steps_outside_validity: 0,
            last_step_valid: true,
        })
    }

    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// Take the working set (0-based bearers) the drives report.
    pub fn set_working(&mut self, working: &[usize]) {
        if working.is_empty()
            || working == self.sim.supports().working
            || self.refused_working.as_deref() == Some(working)
        {
            return;
        }
        // Both take any non-empty subset of the switch's bearers (the model's rail
        // modes follow it, `SwitchSim::set_working`) from the same supports, so
        // neither refuses one the other takes; the estimator follows only a set the
        // model took, so the two stay on one.
        match self
            .sim
            .set_working(working)
            .and_then(|()| self.estimator.set_working(working))
        {
            Ok(()) => {
                self.working_changed = true;
                self.refused_working = None;
            }
            Err(_) => self.refused_working = Some(working.to_vec()),
        }
    }

    /// One aligned instant: predict with the measured voltages, then correct;
    /// the rows to store go to `rows`.
    pub fn step(&mut self, samples: &[Option<Sample>], rows: &mut Vec<TelemetryRow>) {
        self.settle();
        self.last_step_valid = true;
        let hold_steps = (HOLD_INPUT_S / self.dt_s) as u64;
        for (b, s) in samples.iter().enumerate() {
            let input = match s {
                Some(s) => {
                    self.last[b] = Some(*s);
                    self.since_last[b] = 0;
                    Some(*s)
                }
                None => {
                    self.since_last[b] += 1;
                    self.last[b].filter(|_| self.since_last[b] <= hold_steps)
                }
            };
            // A bridge that is off is an open circuit, not zero volts.
            self.voltages[b] = input
                .filter(|s| matches!(s.drive_status, DriveStatus::Running | DriveStatus::CurrentLimit))
                .map(|s| f64::from(s.terminal_voltage_v));
        }
        self.sim.step_with_voltages(&self.voltages);
        if let Some(failure) = self.sim.last_step_failure(0.0) {
            self.outside_validity(&failure, samples, rows);
            return;
        }
        for (b, s) in samples.iter().enumerate() {
            if let Some(s) = s {
                self.take(b, s, rows);
            }
        }
        // The model predicted; now the estimator learns from the measurements and
        // pulls the model's state onto them.
        self.estimator.step(samples);
        self.estimator
            .correct(samples, self.sim.bearers(), &mut self.corrections);
        for (b, c) in self.corrections.iter().enumerate() {
            self.sim.correct(b, c);
        }
    }

    /// Whether this instant may be stepped at rest: every drive reporting its
    /// bridge off and no motor turning as fast as the estimator's `moving` speed
    /// (measured, and by its encoder since the last sample), so the model would
    /// stand still and the estimator learn nothing; no motor turned more than
    /// `HOLD_MAX_TURN_RAD` since the standstill began; the model's cams where
    /// the measured ones are, its working set unchanged; and the model at rest.
    /// The model is held still (`SwitchSim::hold`) once the motors have measured
    /// still for `HOLD_AFTER_S` (instants with a sample): its regularised friction
    /// lets it creep under the rail's static load, and the measurements pulling
    /// it back would keep it moving.
    pub fn rest_now(&mut self, samples: &[Option<Sample>]) -> bool {
        let moving = self.estimator.params.min_motor_speed_rad_s;
        let still = samples.iter().enumerate().all(|(b, s)| {
            s.is_none_or(|s| {
                !matches!(s.drive_status, DriveStatus::Running | DriveStatus::CurrentLimit)
                    && f64::from(s.motor_speed_rad_s).abs() < moving
                    && self.last[b].is_none_or(|l| (s.motor_angle_rad - l.motor_angle_rad).abs() < moving * self.dt_s)
            })
        });
        // The model must stand where the cams are measured (a twin started with
        // no checkpoint begins at normal), with the load shared as it now is.
        let agrees = samples.iter().enumerate().all(|(b, s)| {
            s.is_none_or(|s| {
                self.estimator.bearer(b).stuck(Channel::CamAngle)
                    || (f64::from(s.cam_angle_rad) - self.sim.bearers()[b].cam_angle_rad).abs() < HOLD_MAX_CAM_ERROR_RAD
            })
        });
        if !still || !agrees || std::mem::take(&mut self.working_changed) {
            self.still_steps = 0;
            return false;
        }
        if self.still_steps == 0 {
            self.still_from_rad.fill(None);
        }
        // Still by each sample but turning all the same (creeping, or pushed
        // slowly while held): the standstill begins again, and the model steps.
        let mut turned = false;
        for (from, s) in self.still_from_rad.iter_mut().zip(samples) {
            if let Some(s) = s {
                let from = *from.get_or_insert(s.motor_angle_rad);
                turned |= (s.motor_angle_rad - from).abs() > HOLD_MAX_TURN_RAD;
            }
        }
        if turned {
            self.still_steps = 0;
            return false;
        }
        if self.sim.at_rest(REST_SPEED_RAD_S, REST_CURRENT_A) {
            self.still_steps = self.still_steps.max(1);
            return true;
        }
        // Only a measurement is evidence of standstill.
        if samples.iter().all(Option::is_none) {
            return false;
        }
        self.still_steps += 1;
        if self.still_steps as f64 * self.dt_s >= HOLD_AFTER_S {
            self.sim.hold();
            return true;
        }
        false
    }

    /// A throw is being followed: any standstill counted before it is over.
    pub fn moving(&mut self) {
        self.still_steps = 0;
    }

    /// One aligned instant at rest (`rest_now`): the model stands still, so it
    /// is not stepped (it is advanced over the rest in one closed-form step
    /// later); the estimator takes the samples at rest; rows as in `step`.
    pub fn step_at_rest(&mut self, samples: &[Option<Sample>], rows: &mut Vec<TelemetryRow>) {
        self.last_step_valid = true;
        for (b, s) in samples.iter().enumerate() {
            let Some(s) = s else {
                self.since_last[b] += 1;
                continue;
            };
            self.last[b] = Some(*s);
            self.since_last[b] = 0;
            self.take(b, s, rows);
        }
        self.estimator.step_at_rest(samples);
        self.rest_steps += 1;
        if self.rest_steps >= SETTLE_EVERY_STEPS {
            self.settle();
        }
    }

    /// The model's step left its validity (`SwitchSim::last_step_failure`): its
    /// prediction is no evidence, so the estimator learns nothing from the
    /// instant (as from one without samples), the rows carry no model and the
    /// step's outputs are not read (`last_step_valid`). A state that stopped being
    /// finite starts again at rest at the end the cams are measured nearer
    /// (`SwitchSim::restart_at_rest`), for the next corrections to pull on.
    fn outside_validity(&mut self, failure: &SimFailure, samples: &[Option<Sample>], rows: &mut Vec<TelemetryRow>) {
        self.steps_outside_validity += 1;
        self.last_step_valid = false;
        for (b, s) in samples.iter().enumerate() {
            if let Some(s) = s {
                rows.push(self.late_row(b, *s));
            }
        }
        self.estimator.step(&vec![None; samples.len()]);
        if let SimFailure::NotFinite { .. } = failure {
            // The working bearers' cams as last measured, a stuck sensor's left out.
            let (mut sum, mut n) = (0.0, 0usize);
            for &b in &self.sim.supports().working {
                if let Some(s) = self.last[b].filter(|_| !self.estimator.bearer(b).stuck(Channel::CamAngle)) {
                    sum += f64::from(s.cam_angle_rad);
                    n += 1;
                }
            }
            let end = if n > 0 && sum / n as f64 > 0.5 * REVERSE_RAD {
                REVERSE_RAD
            } else {
                NORMAL_RAD
            };
            self.sim.restart_at_rest(end);
        }
    }

    /// Whether the model's last step was within its validity, so its outputs
    /// (the cams' torques) mean something.
    pub fn last_step_valid(&self) -> bool {
        self.last_step_valid
    }

    /// Steps the model took outside its validity (`outside_validity`).
    pub fn steps_outside_validity(&self) -> u64 {
        self.steps_outside_validity
    }

    /// The count as a checkpoint had it.
    pub fn set_steps_outside_validity(&mut self, n: u64) {
        self.steps_outside_validity = n;
    }

    /// A measured sample against the model's state now: its residuals, its row.
    fn take(&mut self, b: usize, s: &Sample, rows: &mut Vec<TelemetryRow>) {
        let alpha = self.dt_s / RESIDUAL_TAU_S;
        let state = &self.sim.bearers()[b];
        let errs = [
            state.motor.current_a - f64::from(s.current_a),
            state.motor.speed_rad_s - f64::from(s.motor_speed_rad_s),
            state.cam_angle_rad - f64::from(s.cam_angle_rad),
        ];
        for (ms, e) in self.residual_ms[b].iter_mut().zip(errs) {
            *ms += alpha * (e * e - *ms);
        }
        rows.push(TelemetryRow {
            switch_key: self.store_key,
            bearer: BearerNumber::at(b),
            sample: *s,
            model: Some(ModelValues {
                current_a: state.motor.current_a,
                motor_speed_rad_s: state.motor.speed_rad_s,
                cam_angle_rad: state.cam_angle_rad,
                cam_torque_nm: self.sim.outputs()[b].cam_torque_nm,
            }),
        });
    }

    /// Advance the model over the instants passed at rest.
    pub fn settle(&mut self) {
        if self.rest_steps > 0 {
            self.sim.rest(self.rest_steps as f64 * self.dt_s);
            self.rest_steps = 0;
        }
    }

    /// A throw was judged: give the model the condition estimated.
    pub fn feed_back_condition(&mut self) {
        for (b, e) in self.estimator.estimates().iter().enumerate() {
            // The estimate is the friction as found, its grease's temperature in it;
            // the model's bearers take theirs at the temperature they were set at.
            let grease = self.sim.switch().bearers[b]
                .gearhead
                .friction_temperature_factor(self.sim.grease_temperature_c(b));
            let c = Condition {
                friction_factor: (e.friction_factor / grease).clamp(0.1, 100.0),
                resistance_factor: e.resistance_factor.clamp(0.5, 10.0),
                motor_constant_factor: e.motor_constant_factor.clamp(0.5, 2.0),
                ..*self.sim.condition(b)
            };
            // Within the clamps the condition is valid.
            let _ = self.sim.set_condition(b, c);
        }
    }

    /// A row for a sample that came too late to be stepped: stored, with no model.
    pub fn late_row(&self, bearer: usize, sample: Sample) -> TelemetryRow {
        TelemetryRow {
            switch_key: self.store_key,
            bearer: BearerNumber::at(bearer),
            sample,
            model: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use repoint_api::{DriveStatus, Sample};
    use repoint_estimator::EstimatorParams;
    use repoint_plant::rail_modes::RailDynamicsParams;
    use repoint_plant::sim::StateCorrection;
    use repoint_plant::{LockState, Switch, SwitchSim, presets};

    use super::Synchroniser;

    /// A throw of `truth` at its own step, as a drive reports it.
    fn telemetry(truth: &mut SwitchSim, steps: usize) -> Vec<Vec<Option<Sample>>> {
        truth.command_throw(LockState::Reverse);
        (0..steps as u64)
            .map(|k| {
                truth.step();
                (truth.bearers().iter())
                    .map(|b| {
                        Some(Sample {
                            seq: k,
                            t_ns: (k as i64 + 1) * 1_000_000,
                            terminal_voltage_v: b.voltage_v as f32,
                            current_a: b.motor.current_a as f32,
                            motor_speed_rad_s: b.motor.speed_rad_s as f32,
                            motor_angle_rad: b.motor.angle_rad,
                            cam_angle_rad: b.cam_angle_rad as f32,
                            motor_temperature_c: b.motor.temperature_c as f32,
                            gearhead_temperature_c: b.gear.temperature_c as f32,
                            supply_voltage_v: 48.0,
                            drive_status: DriveStatus::Running,
                        })
                    })
                    .collect()
            })
            .collect()
    }

    fn estimates_finite(s: &Synchroniser) -> bool {
        s.estimator
            .estimates()
            .iter()
            .all(|e| e.friction_factor.is_finite() && e.resistance_factor.is_finite() && e.load_factor.is_finite())
    }

    #[test]
    fn a_step_outside_the_models_validity_is_counted_and_not_learnt_from() {
        // The rail's eight lightly damped modes stepped at 1 ms whole (the bound
        // would cut the step in 18): the cams and the modes stop agreeing
        // in the stroke. Those instants are counted, their rows carry no model and
        // the estimator's estimates stay finite.
        let mut p = presets::case_study().params;
        p.rail.dynamics = Some(RailDynamicsParams {
            modes: 8,
            damping_ratio: 0.01,
        });
        let sw = Switch::new(p).expect("valid");
        let mut truth = SwitchSim::new(presets::case_study(), &[0, 1, 2], 1e-3).expect("sim");
        let mut sync = Synchroniser::new(sw, &EstimatorParams::default(), 1e-3, 1).expect("sync");
        sync.sim.force_substeps(1);
        let (mut rows, mut without_model) = (Vec::new(), 0);
        for samples in telemetry(&mut truth, 2000) {
            let before = sync.steps_outside_validity();
            // What the estimator would be after an instant with no samples.
            let mut skipped = sync.estimator.clone();
            skipped.step(&vec![None; samples.len()]);
            sync.step(&samples, &mut rows);
            let outside = sync.steps_outside_validity() > before;
            assert_eq!(!outside, sync.last_step_valid());
            if outside {
                assert_eq!(sync.estimator.estimates(), skipped.estimates());
            }
            for r in rows.drain(..) {
                assert_eq!(r.model.is_none(), outside);
                without_model += usize::from(r.model.is_none());
            }
        }
        let n = sync.steps_outside_validity();
        assert!(
            n > 0 && without_model == 3 * n as usize,
            "{n} steps, {without_model} rows"
        );
        assert!(estimates_finite(&sync));
    }

    #[test]
    fn a_model_that_stopped_being_finite_starts_again_at_rest() {
        let mut truth = SwitchSim::new(presets::case_study(), &[0, 1, 2], 1e-3).expect("sim");
        let samples = telemetry(&mut truth, 3000);
        let mut sync = Synchroniser::new(presets::case_study(), &EstimatorParams::default(), 1e-3, 1).expect("sync");
        // A condition learnt before: the restart keeps it, applied once.
        let worn = repoint_plant::condition::Condition {
            friction_factor: 1.5,
            ..Default::default()
        };
        sync.sim.set_condition(0, worn).expect("valid");
        let bearers_before = sync.sim.switch().bearers.clone();
        let mut rows = Vec::new();
        for (k, s) in samples.iter().enumerate() {
            if k == 1700 {
                // Late in the stroke, nearer reverse.
                let nan = StateCorrection {
                    current_a: f64::NAN,
                    ..StateCorrection::default()
                };
                sync.sim.correct(1, &nan);
            }
            sync.step(s, &mut rows);
            if k == 1700 {
                assert_eq!(sync.steps_outside_validity(), 1);
                assert!(
                    sync.sim.bearers().iter().all(|b| b.motor.current_a == 0.0
                        && (b.cam_angle_rad - repoint_plant::cam::REVERSE_RAD).abs() < 0.01)
                );
            }
        }
        assert_eq!(sync.steps_outside_validity(), 1);
        assert!(sync.sim.last_step_failure(0.0).is_none());
        assert_eq!(*sync.sim.condition(0), worn);
        assert_eq!(sync.sim.switch().bearers, bearers_before);
        assert!(sync.residual_ms.iter().flatten().all(|r| r.is_finite()));
        assert!(estimates_finite(&sync));
    }
}
