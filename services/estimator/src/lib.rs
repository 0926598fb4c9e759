//! Keeps a twin's model in step with its switch: corrects the model's state from
//! the measurements and estimates each bearer's condition (friction, rail load,
//! backlash, winding resistance) online; judges health from those estimates
//! against baselines learnt per switch, with named causes.
//!
//! ```text
//! samples --> SwitchEstimator::step --> per bearer: armature + drivetrain Kalman updates,
//!    |                                   take-up, stuck channels, innovations by cam angle
//!    +------> SwitchEstimator::correct(model) --> StateCorrection per bearer (the twin applies it)
//! throw end --> ThrowStats per bearer --> health::Monitor --> Health (status, causes, evidence)
//! ```

pub mod bearer;
pub mod health;
pub mod kalman;
pub mod params;

use repoint_api::Sample;
use repoint_plant::rail::Supports;
use repoint_plant::sim::{BearerState, StateCorrection};
use repoint_plant::switch::LoadState;
use repoint_plant::{ParamError, Switch};
use serde::{Deserialize, Serialize};

pub use bearer::{BearerEstimator, Channel, Estimates, ThrowDirection, ThrowStats};
pub use health::{Cause, CauseKind, Health, Monitor, Severity, Status, ThrowOutcome};
pub use params::EstimatorParams;

/// Current above which a bearer is carrying load, A; a bearer under
/// `IDLE_CURRENT_A` while another carries is not contributing.
const LOADED_CURRENT_A: f64 = 5.0;
const IDLE_CURRENT_A: f64 = 0.5;

pub struct SwitchEstimator {
    pub params: EstimatorParams,
    constants: Vec<bearer::Constants>,
    switch: Switch,
    supports: Supports,
    load: LoadState,
    cams: Vec<f64>,
    last: Vec<Option<Sample>>,
    bearers: Vec<BearerEstimator>,
    dt_s: f64,
}

/// What a checkpoint keeps of an estimator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorSnapshot {
    bearers: Vec<BearerEstimator>,
    last: Vec<Option<Sample>>,
}

impl SwitchEstimator {
    /// For `switch` as designed, sampled every `dt_s`.
    pub fn new(switch: &Switch, params: EstimatorParams, dt_s: f64) -> Result<Self, ParamError> {
        let n = switch.bearers.len();
        Ok(Self {
            constants: switch.bearers.iter().map(bearer::Constants::of).collect(),
            supports: switch.supports(&switch.all_bearers())?,
            load: LoadState::default(),
            cams: vec![0.0; n],
            last: vec![None; n],
            bearers: (0..n).map(|_| BearerEstimator::new(&params)).collect(),
            switch: switch.clone(),
            params,
            dt_s,
        })
    }

    /// Which bearers carry the rail (0-based), as the twin's model has it.
    pub fn set_working(&mut self, working: &[usize]) -> Result<(), ParamError> {
        if working != self.supports.working {
            self.supports = self.switch.supports(working)?;
        }
        Ok(())
    }

    /// One step: this step's sample of each bearer (`None`: missing, a gap that
    /// derivatives may not span and that widens the estimates' uncertainty).
    pub fn step(&mut self, samples: &[Option<Sample>]) {
        for (b, s) in samples.iter().enumerate() {
            if s.is_some() {
                self.last[b] = *s;
            }
        }
        let k = self.supports.len();
        self.cams.resize(k, 0.0);
        for (j, &b) in self.supports.working.iter().enumerate() {
            self.cams[j] = self.last[b].map_or(0.0, |s| f64::from(s.cam_angle_rad));
        }
        self.switch.load_state_into(&self.supports, &self.cams, &mut self.load);
        // The rail couples the bearers: with one working bearer's cam unmeasured at
        // this instant (no sample, or its cam sensor stuck) the rail's static torque
        // on every cam is unknown, so no bearer's drivetrain equation is used (its
        // armature equation still is).
        let rail_known = self
            .supports
            .working
            .iter()
            .all(|&b| samples[b].is_some() && !self.bearers[b].stuck(Channel::CamAngle));
        let loaded = |b: usize| samples[b].is_some_and(|s| f64::from(s.current_a).abs() > LOADED_CURRENT_A);
        for (b, s) in samples.iter().enumerate() {
            let Some(s) = s else {
                self.bearers[b].missing(self.dt_s);
                continue;
            };
            if (0..samples.len()).any(|o| o != b && loaded(o)) && f64::from(s.current_a).abs() < IDLE_CURRENT_A {
                self.bearers[b].note_idle();
            }
            // A bearer out of the working set carries none of the rail.
            let static_nm = self
                .supports
                .working
                .iter()
                .position(|&w| w == b)
                .map_or(0.0, |j| self.load.cam_torque_nm[j]);
            let static_nm = rail_known.then_some(static_nm);
            self.bearers[b].observe(&self.constants[b], &self.params, s, static_nm, self.dt_s);
        }
    }

    /// Kalman corrections of the model's state (`model`: the twin's bearers after
    /// this step's prediction) from this step's samples.
    pub fn correct(&mut self, samples: &[Option<Sample>], model: &[BearerState], out: &mut Vec<StateCorrection>) {
        out.clear();
        for (b, e) in self.bearers.iter_mut().enumerate() {
            out.push(e.correct(&self.params, samples.get(b).and_then(Option::as_ref), &model[b]));
        }
    }

    pub fn throw_started(&mut self, dir: ThrowDirection) {
        for e in &mut self.bearers {
            e.throw_started(dir);
        }
    }

    /// The throw is over: what it showed, per bearer.
    pub fn throw_ended(&mut self) -> Vec<ThrowStats> {
        self.bearers
            .iter_mut()
            .map(|e| e.throw_ended().unwrap_or_default())
            .collect()
    }

    pub fn estimates(&self) -> Vec<Estimates> {
        self.bearers.iter().map(BearerEstimator::estimates).collect()
    }

    pub fn bearer(&self, b: usize) -> &BearerEstimator {
        &self.bearers[b]
    }

    /// Maintenance was recorded: let the estimates move to the new condition.
    pub fn maintained(&mut self) {
        self.bearers.iter_mut().for_each(BearerEstimator::maintained);
    }

    pub fn snapshot(&self) -> EstimatorSnapshot {
        EstimatorSnapshot {
            bearers: self.bearers.clone(),
            last: self.last.clone(),
        }
    }

    pub fn restore(&mut self, s: &EstimatorSnapshot) -> Result<(), ParamError> {
        if s.bearers.len() != self.bearers.len() || s.last.len() != self.last.len() {
            return Err(ParamError::new("estimator", "bearer count differs from the switch's"));
        }
        self.bearers = s.bearers.clone();
        self.last = s.last.clone();
        for b in &mut self.bearers {
            b.apply_params(&self.params);
        }
        Ok(())
    }
}
