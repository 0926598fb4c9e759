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
pub mod calibration;
pub mod health;
pub mod kalman;
pub mod params;

use std::collections::VecDeque;

use repoint_api::Sample;
use repoint_plant::rail::Supports;
use repoint_plant::sim::{BearerState, StateCorrection};
use repoint_plant::switch::{FailedBearer, LoadState};
use repoint_plant::{LeftFresh, ParamError, Switch};
use serde::{Deserialize, Serialize};

pub use bearer::{BearerEstimator, Channel, Estimates, ThrowDirection, ThrowStats};
pub use calibration::{Calibrated, FrictionLaw, Quantity};
pub use health::{Cause, CauseKind, Health, Monitor, Severity, Status, ThrowOutcome};
pub use params::EstimatorParams;

/// Current above which a bearer is carrying load, A; a bearer under
/// `IDLE_CURRENT_A` while another carries, where the model's rail load needs
/// more than `MODEL_LOADED_CURRENT_A` of it (counted only there), is not
/// contributing.
const LOADED_CURRENT_A: f64 = 5.0;
const IDLE_CURRENT_A: f64 = 0.5;
/// Four times the idle bar: a healthy bearer the model loads this much draws
/// well over the bar with its rail load 20 % off the model's and its current
/// sensor 0.1 A off (the case study's lightest bearer peaks at 4.9 A of static
/// load, so `LOADED_CURRENT_A` would never judge it).
const MODEL_LOADED_CURRENT_A: f64 = 2.0;

#[derive(Clone)]
pub struct SwitchEstimator {
    pub params: EstimatorParams,
    constants: Vec<bearer::Constants>,
    switch: Switch,
    supports: Supports,
    load: LoadState,
    cams: Vec<f64>,
    /// Each bearer's cam angles over the difference window, the samples in a row
    /// it has had, and the smoothing weights at the window's centre.
    cam_history: Vec<VecDeque<f64>>,
    measured_run: Vec<usize>,
    smoothing: Vec<f64>,
    /// Weights for the first and second derivative at the window's centre, per
    /// sample and per sample² (the same quadratic fit).
    derivatives: (Vec<f64>, Vec<f64>),
    bearers: Vec<BearerEstimator>,
    /// Bearers the twin's model leaves out without a report that their drive is
    /// off (named not contributing from their idle current). Their idle share is
    /// still counted, where the rail would load them with their drives running
    /// (`reported`, the rail with them in: as when they were named), so one that
    /// comes back is seen carrying again.
    presumed_off: Vec<bool>,
    /// With a bearer presumed off: the rail held by every bearer whose drive
    /// reports no trip, its load at the difference window's centre, and whether
    /// that is known (every cam of theirs measured there).
    reported: Option<(Supports, LoadState, bool)>,
    dt_s: f64,
}

/// What a checkpoint keeps of an estimator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimatorSnapshot {
    bearers: Vec<BearerEstimator>,
    #[serde(default)]
    cam_history: Vec<VecDeque<f64>>,
    #[serde(default)]
    measured_run: Vec<usize>,
}

/// Weights (`2m + 1` points) for the slope and the second derivative at the
/// centre of a least-squares parabola through them: `x / Σx²` and
/// `2 (x² − ⟨x²⟩) / Σ(x² − ⟨x²⟩)²`, exact for a parabola.
fn quadratic_fit_derivatives(m: usize) -> (Vec<f64>, Vec<f64>) {
    let xs: Vec<f64> = (0..=2 * m).map(|i| i as f64 - m as f64).collect();
    let s2: f64 = xs.iter().map(|x| x * x).sum();
    let mean2 = s2 / xs.len() as f64;
    let s4: f64 = xs.iter().map(|x| (x * x - mean2).powi(2)).sum();
    (
        xs.iter().map(|x| x / s2).collect(),
        xs.iter().map(|x| 2.0 * (x * x - mean2) / s4).collect(),
    )
}

/// Savitzky-Golay weights (quadratic, `2m + 1` points) for the value at the
/// centre: exact for a parabola, so the cams' acceleration is not smoothed away.
fn savitzky_golay_quadratic(m: usize) -> Vec<f64> {
    let m = m as f64;
    let norm = (2.0 * m - 1.0) * (2.0 * m + 1.0) * (2.0 * m + 3.0);
    (0..=(2.0 * m) as usize)
        .map(|i| {
            let x = i as f64 - m;
            (3.0 * (3.0 * m * m + 3.0 * m - 1.0) - 15.0 * x * x) / norm
        })
        .collect()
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
            cam_history: vec![VecDeque::with_capacity(2 * params.half_window + 1); n],
            measured_run: vec![0; n],
            smoothing: savitzky_golay_quadratic(params.half_window),
            derivatives: quadratic_fit_derivatives(params.half_window),
            bearers: (0..n).map(|_| BearerEstimator::new(&params)).collect(),
            presumed_off: vec![false; n],
            reported: None,
            switch: switch.clone(),
            params,
            dt_s,
        })
    }

    /// Which bearers carry the rail (0-based), as the twin's model has it.
    pub fn set_working(&mut self, working: &[usize]) -> Result<(), ParamError> {
        if working != self.supports.working {
            self.supports = self.switch.supports(working)?;
            self.follow_presumed();
        }
        Ok(())
    }

    /// Which bearers the twin's model leaves out on its own inference (see
    /// `presumed_off`), per bearer.
    pub fn set_presumed_off(&mut self, off: &[bool]) {
        if off != self.presumed_off.as_slice() {
            self.presumed_off.clear();
            self.presumed_off.extend_from_slice(off);
            self.follow_presumed();
        }
    }

    fn follow_presumed(&mut self) {
        let off = |b: usize| self.presumed_off.get(b).copied().unwrap_or(false);
        if !(0..self.bearers.len()).any(off) {
            self.reported = None;
            return;
        }
        let mut set: Vec<usize> = (self.supports.working.iter().copied())
            .chain((0..self.bearers.len()).filter(|&b| off(b)))
            .collect();
        set.sort_unstable();
        set.dedup();
        // Any non-empty subset of the switch's bearers has supports.
        self.reported = self
            .switch
            .supports(&set)
            .ok()
            .map(|s| (s, LoadState::default(), false));
    }

    /// The rail's static torque on a presumed-off bearer's cam were its drive
    /// running, at the difference window's centre, N·m.
    fn reported_torque_nm(&self, b: usize) -> Option<f64> {
        let (sup, load, _) = self.reported.as_ref().filter(|(_, _, known)| *known)?;
        let j = sup.working.iter().position(|&w| w == b)?;
        Some(load.cam_torque_nm[j])
    }

    /// One step: this step's sample of each bearer (`None`: missing, a gap that
    /// derivatives may not span and that widens the estimates' uncertainty).
    pub fn step(&mut self, samples: &[Option<Sample>]) {
        let span = self.push_windows(samples);
        let rail_known = self.rail_torque_at_centre(span);
        // Each bearer's current as the sample came, before its estimator takes it
        // (the offset and stuck watch move with it): the loaded count and the idle
        // test below judge the same reading.
        let mut current_a = [None; repoint_plant::switch::MAX_BEARERS];
        for (b, (i, sample)) in current_a.iter_mut().zip(samples).enumerate() {
            *i = self.current_a(b, sample);
        }
        let loaded: u32 = current_a
            .iter()
            .map(|i| u32::from(i.is_some_and(|i| i > LOADED_CURRENT_A)))
            .sum();
        // The bearers out of the model first: what the back-driven ones take to
        // turn, known once their windows hold this sample, loads the working.
        for (b, sample) in samples.iter().enumerate() {
            if !self.supports.working.contains(&b) {
                self.observe(b, sample, rail_known, None);
            }
        }
        let tie_share_nm = self.back_driven_share_nm();
        for j in 0..self.supports.len() {
            let b = self.supports.working[j];
            self.observe(b, &samples[b], rail_known, tie_share_nm);
        }
        // Idle below IDLE_CURRENT_A (so not itself among the loaded) while another
        // carries and the model loads it: a healthy bearer near a balance point of
        // the rail (one whose neighbour failed, say) carries next to nothing.
        // Where the model's load is not known, nothing is said.
        if loaded > 0 {
            for (b, i) in current_a.into_iter().enumerate().take(samples.len()) {
                let Some(i) = i else { continue };
                let loads_it = self
                    .model_load_nm(b, rail_known, tie_share_nm)
                    .is_some_and(|nm| self.constants[b].least_current_a(nm) > MODEL_LOADED_CURRENT_A);
                if loads_it {
                    self.bearers[b].note_loaded(i < IDLE_CURRENT_A);
                }
            }
        }
    }

    /// The model's static load on bearer `b`'s cam at the window's centre, N·m:
    /// the rail's, with its share of dragging the back-driven bearers round,
    /// which helps where their hoppers, past the top, push (one at the toe, in
    /// one direction, left bearer 1 under 0.5 A for 30 % of the throw where the
    /// rail alone needed over 2 A of it). One presumed off is judged on the
    /// model with it in. `None` where not known.
    fn model_load_nm(&self, b: usize, rail_known: bool, tie_share_nm: Option<f64>) -> Option<f64> {
        if self.presumed_off.get(b).copied().unwrap_or(false) {
            let (sup, _, _) = self.reported.as_ref()?;
            let share = repoint_plant::switch::tie_share_nm(self.back_driven_sum_nm(&sup.working)?, sup.len());
            return Some(self.reported_torque_nm(b)? + share);
        }
        Some(self.rail_torque_here_nm(b, rail_known)? + tie_share_nm?)
    }

    /// The rail's static torque on working bearer `b`'s cam at the window's
    /// centre, N·m, where known (`rail_known`); `None` for one out of the model.
    fn rail_torque_here_nm(&self, b: usize, rail_known: bool) -> Option<f64> {
        let j = (self.supports.working.iter().position(|&w| w == b)).filter(|_| rail_known)?;
        Some(self.load.cam_torque_nm[j])
    }

    /// Bearer `b`'s current with its sensor's learnt offset off, A; a stuck
    /// sensor says nothing (so a bearer whose current sensor is stuck cannot show
    /// it carries nothing).
    fn current_a(&self, b: usize, sample: &Option<Sample>) -> Option<f64> {
        let e = &self.bearers[b];
        sample
            .as_ref()
            .filter(|_| !e.stuck(Channel::Current))
            .map(|s| e.current_a(s).abs())
    }

    /// What the back-driven failed bearers (out of the model's working set) take
    /// to turn at the window's centre, shared by the working cams as the model's
    /// tie shares it, N·m: 0 where none is back-driven, `None` where one's motion
    /// there is unmeasured.
    fn back_driven_share_nm(&self) -> Option<f64> {
        let sum_nm = self.back_driven_sum_nm(&self.supports.working)?;
        Some(repoint_plant::switch::tie_share_nm(sum_nm, self.supports.len()))
    }

    /// What the back-driven failed bearers take to turn, all told, with
    /// `working` carrying the rail, N·m (`back_driven_share_nm`).
    fn back_driven_sum_nm(&self, working: &[usize]) -> Option<f64> {
        let dragged = self.switch.failed_as(working, FailedBearer::BackDriven);
        let mut sum_nm = 0.0;
        for f in dragged {
            let k = &self.constants[f];
            // Its own encoders' motion; where they are silent (a dead drive's
            // telemetry gone with it), the working cams' mean, which the rail
            // holds it to.
            let (omega, accel, cam_rad) = match self.bearers[f].measured_centre_motion(&self.params, self.dt_s) {
                Some(m) => m,
                None => {
                    let (cam_rad, omega_c, accel_c) = self.working_cam_motion()?;
                    let cc = k.cam_per_motor();
                    (omega_c / cc, accel_c / cc, cam_rad)
                }
            };
            let hopper_nm = self.switch.bearers[f].cam.static_torque_nm(cam_rad, 0.0, 0.0);
            sum_nm += k.back_driven_load_nm(self.bearers[f].friction_factor(), omega, accel, hopper_nm);
        }
        Some(sum_nm)
    }

    /// Bearer `b`'s sample this step into its estimator, with the rail's static
    /// torque on its cam where that is known (`rail_known`, and for a working
    /// bearer the back-driven bearers' share, `tie_share_nm`).
    fn observe(&mut self, b: usize, sample: &Option<Sample>, rail_known: bool, tie_share_nm: Option<f64>) {
        let Some(s) = sample else {
            self.bearers[b].missing(self.dt_s);
            return;
        };
        let rail_here_nm = self.rail_torque_here_nm(b, rail_known);
        // A bearer out of the model's working set carries no rail load it knows:
        // its drive is off, so what its motor does (dragged round by the rail,
        // back-driven) is not its friction. Nor is a working bearer's load known
        // while a bearer it drags is unmeasured: it then learns nothing.
        let static_nm = rail_here_nm.filter(|_| tie_share_nm.is_some());
        let tie_nm = tie_share_nm.unwrap_or(0.0);
        self.bearers[b].observe(&self.constants[b], &self.params, s, static_nm, tie_nm, self.dt_s);
    }

    /// Each bearer's cam-angle window and run of measured samples, moved on by
    /// one step; the window's span.
    fn push_windows(&mut self, samples: &[Option<Sample>]) -> usize {
        let span = 2 * self.params.half_window + 1;
        for (b, s) in samples.iter().enumerate() {
            let h = &mut self.cam_history[b];
            if h.len() == span {
                h.pop_front();
            }
            h.push_back(s.map_or(0.0, |s| f64::from(s.cam_angle_rad)));
            self.measured_run[b] = if s.is_some() { self.measured_run[b] + 1 } else { 0 };
        }
        span
    }

    /// A step with every drive off and no motor moving faster than
    /// `min_motor_speed_rad_s`: what `step` does then, without the rail's load
    /// and the parameter equations, which need a powered or moving drive and so
    /// learn nothing at rest. The windows, the current sensor's offset and the
    /// stuck-channel watch go on as in `step`.
    pub fn step_at_rest(&mut self, samples: &[Option<Sample>]) {
        self.push_windows(samples);
        for (b, s) in samples.iter().enumerate() {
            match s {
                Some(s) => self.bearers[b].observe_at_rest(&self.constants[b], &self.params, s, self.dt_s),
                None => self.bearers[b].missing(self.dt_s),
            }
        }
    }

    /// The rail's static torque on each working cam at the centre of the
    /// difference window, from each cam's angle smoothed over the window
    /// (Savitzky-Golay, quadratic): short spans between bearers are stiff, and
    /// the cam encoder's quantisation (0.38 mrad) on raw angles put tens of N·m of
    /// noise on the coupling forces, which biased the rail-load factor of a
    /// five-bearer switch's outer bearers to 0.1-0.4. `None` when a working
    /// bearer's cam is unmeasured anywhere in the window, or stuck: the rail couples
    /// the bearers, so then no bearer's drivetrain equation is used. Into
    /// `self.load`; false when unknown.
    fn rail_torque_at_centre(&mut self, span: usize) -> bool {
        let mut cams = std::mem::take(&mut self.cams);
        let known = self.smoothed_cams(&self.supports, span, &mut cams);
        if known {
            self.switch.load_state_into(&self.supports, &cams, &mut self.load);
        }
        if let Some((sup, mut load, _)) = self.reported.take() {
            let seen = self.smoothed_cams(&sup, span, &mut cams);
            if seen {
                self.switch.load_state_into(&sup, &cams, &mut load);
            }
            self.reported = Some((sup, load, seen));
        }
        self.cams = cams;
        known
    }

    /// The working cams' mean angle, speed and acceleration at the window's
    /// centre (quadratic fits over the window, as `smoothing` is), rad, rad/s and
    /// rad/s²; `None` where one is unmeasured anywhere in it, or stuck.
    fn working_cam_motion(&self) -> Option<(f64, f64, f64)> {
        let working = &self.supports.working;
        if !self.cams_measured(working, 2 * self.params.half_window + 1) {
            return None;
        }
        let fit =
            |weights: &[f64]| working.iter().map(|&b| self.cam_fit(b, weights)).sum::<f64>() / working.len() as f64;
        let (slope, curvature) = &self.derivatives;
        Some((
            fit(&self.smoothing),
            fit(slope) / self.dt_s,
            fit(curvature) / (self.dt_s * self.dt_s),
        ))
    }

    /// Each of `sup`'s cams smoothed over the window, into `out`; false where one
    /// is unmeasured anywhere in it, or stuck.
    fn smoothed_cams(&self, sup: &Supports, span: usize, out: &mut Vec<f64>) -> bool {
        let known = self.cams_measured(&sup.working, span);
        out.clear();
        if known {
            out.extend(sup.working.iter().map(|&b| self.cam_fit(b, &self.smoothing)));
        }
        known
    }

    /// Whether every cam of `bearers` is measured throughout the last `span`
    /// samples, and not stuck.
    fn cams_measured(&self, bearers: &[usize], span: usize) -> bool {
        (bearers.iter()).all(|&b| self.measured_run[b] >= span && !self.bearers[b].stuck(Channel::CamAngle))
    }

    /// Bearer `b`'s cam angles over the window, weighted by `weights`.
    fn cam_fit(&self, b: usize, weights: &[f64]) -> f64 {
        (self.cam_history[b].iter().zip(weights)).map(|(a, c)| c * a).sum()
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

    /// Undo what the last throw taught every bearer's friction and rail-load
    /// filter: the model loaded the bearers otherwise than they carried.
    pub fn forget_throw_mechanics(&mut self) {
        self.bearers
            .iter_mut()
            .for_each(BearerEstimator::forget_throw_mechanics);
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

    /// The switch as defined, which the estimates are relative to.
    pub fn definition(&self) -> &Switch {
        &self.switch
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
            cam_history: self.cam_history.clone(),
            measured_run: self.measured_run.clone(),
        }
    }

    /// Continue from a snapshot; returns what it could not give (the cam-speed
    /// window, from a snapshot older than it: it fills again in a few samples).
    pub fn restore(&mut self, s: &EstimatorSnapshot) -> Result<Vec<LeftFresh>, ParamError> {
        if s.bearers.len() != self.bearers.len() {
            return Err(ParamError::new("estimator", "bearer count differs from the switch's"));
        }
        self.bearers = s.bearers.clone();
        let mut left = Vec::new();
        if s.cam_history.len() == self.cam_history.len() && s.measured_run.len() == self.measured_run.len() {
            self.cam_history = s.cam_history.clone();
            self.measured_run = s.measured_run.clone();
        } else {
            self.cam_history.iter_mut().for_each(VecDeque::clear);
            self.measured_run.fill(0);
            left.push(LeftFresh::new(
                "estimator.cam_history",
                format!(
                    "windows for {} bearers, the switch has {}: they fill again from the next samples",
                    s.cam_history.len(),
                    self.cam_history.len()
                ),
            ));
        }
        for b in &mut self.bearers {
            b.apply_params(&self.params);
        }
        Ok(left)
    }
}

#[cfg(test)]
mod tests {
    use super::{quadratic_fit_derivatives, savitzky_golay_quadratic};

    #[test]
    fn the_smoothing_keeps_a_parabola_and_quarters_white_noise() {
        let w = savitzky_golay_quadratic(10);
        assert_eq!(w.len(), 21);
        let at = |f: &dyn Fn(f64) -> f64| w.iter().enumerate().map(|(i, c)| c * f(i as f64 - 10.0)).sum::<f64>();
        assert!((at(&|_| 1.0) - 1.0).abs() < 1e-12);
        assert!((at(&|x| 3.0 + 0.5 * x - 0.2 * x * x) - 3.0).abs() < 1e-12);
        // Independent noise of σ 1 comes out with σ √Σc² ≈ 0.33.
        let gain = w.iter().map(|c| c * c).sum::<f64>().sqrt();
        assert!((0.3..0.36).contains(&gain), "{gain}");
    }

    #[test]
    fn the_fit_s_derivatives_are_a_parabola_s_own() {
        // y = 3 + 0.5 x − 0.2 x²: slope 0.5 and second derivative −0.4 at x = 0,
        // whatever the constant; a straight line has no curvature.
        for m in [1, 4, 10] {
            let (d1, d2) = quadratic_fit_derivatives(m);
            let at = |w: &[f64], f: &dyn Fn(f64) -> f64| {
                (w.iter().enumerate())
                    .map(|(i, c)| c * f(i as f64 - m as f64))
                    .sum::<f64>()
            };
            let parabola = |x: f64| 3.0 + 0.5 * x - 0.2 * x * x;
            assert!((at(&d1, &parabola) - 0.5).abs() < 1e-12, "{m}");
            assert!((at(&d2, &parabola) + 0.4).abs() < 1e-12, "{m}");
            assert!(at(&d2, &|x| 7.0 - 2.0 * x).abs() < 1e-12, "{m}");
        }
    }
}
