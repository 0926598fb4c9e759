//! One actuator-bearer's estimator: its condition parameters from the paper's
//! motor and drivetrain equations evaluated on measured signals, and the Kalman
//! gains that pull the twin's model state onto the measurements.
//!
//! The telemetry measures nearly the whole drivetrain state (current, motor angle
//! and speed, cam angle, temperatures) and the terminal voltage, so what is unknown
//! is the bearer's condition, and it enters the equations linearly:
//!
//! - armature, eq. (1): `V − L dI/dt = r · R_20 (1 + α(τ − 20)) I + κ K_v ω`,
//!   giving the winding resistance factor `r` (temperature-corrected by the
//!   measured winding temperature) and the motor-constant factor `κ` together:
//!   a datasheet's K_e is off by 5-10 %, and with it fixed the resistance
//!   estimate absorbs the back-emf error and creeps with speed. Current and speed
//!   vary independently over a throw (current limit at the start, the rail's load
//!   changing sign at constant speed), so both are identifiable;
//! - drivetrain, eq. (3) with (5)-(10) as one rigid body once the backlash is
//!   closed, at the motor: `κ K_t I − (J_m + J_g + e c² J_c) α − B_m ω
//!   = f (B_g + e c² B_c) ω + k e c T_s(θ)` (K_t = K_e in SI: one `κ` for both),
//!   giving the friction factor `f` and
//!   the rail-load factor `k` (`T_s` is the rail's static cam torque at the
//!   measured cam angles, `c` cam per motor radian, `e` the gearhead's `1/η` or `η`);
//! - backlash: the rack leads the cam gear by `d = R_p θ_m / n − R_h θ_c`; early
//!   in a throw the pinion drives the rack on one flank, after the rail's load
//!   changes sign (about 96°) it brakes on the other, so `d` early minus `d` late is
//!   the gap plus the mesh and shaft compliance under the two loads. Its change
//!   from the switch's baseline is the backlash growth. Per direction, once a throw.
//!
//! The current sensor's offset is learnt while the drive is idle (no current
//! flows) and taken off every reading first.
//!
//! Linear measurement equations make a linear Kalman filter on the parameters
//! exact, with no linearisation error and 1x1 and 2x2 algebra per sample. An
//! extended filter on the joint state would cost O(n³) on the stiff coupled switch
//! (per bearer: current, two speeds, three angles, contact modes) for states the
//! sensors already give. Derivatives come from differences over a short window of
//! the encoder angle and current, placed to match the model's implicit Euler step
//! (`ω_k = (θ_k − θ_{k−1})/h` is the speed over the step ending at sample `k`);
//! plain central differences put the speed half a step early, which biased the
//! resistance by 4% through the back-emf on accelerating throws.

use std::collections::VecDeque;
use std::f64::consts::PI;

pub use repoint_api::ThrowDirection;
use repoint_api::{DriveStatus, Sample};
use repoint_plant::sim::{BearerState, StateCorrection};
use repoint_plant::switch::Bearer;
use repoint_plant::units::REFERENCE_TEMPERATURE_C;
use serde::{Deserialize, Serialize};

use crate::kalman::{ParamFilter, Update};
use crate::params::EstimatorParams;

/// Bins of cam travel the mechanical innovations are gathered in per throw.
pub const CAM_BINS: usize = 36;
/// Where in a throw's travel (rad from its start) the pinion drives, and where it
/// brakes: either side of the rail load's sign change at about 96°.
const DRIVING_TRAVEL_RAD: (f64, f64) = (30.0 * PI / 180.0, 60.0 * PI / 180.0);
const BRAKING_TRAVEL_RAD: (f64, f64) = (130.0 * PI / 180.0, 160.0 * PI / 180.0);
/// Cam angles closer than this to an end stop are left out of the drivetrain
/// equation (the stop's force is not in it), rad.
const END_STOP_GUARD_RAD: f64 = 0.15;
/// Samples each flank window needs for a flank-gap measurement.
const MIN_LEAD_SAMPLES: u32 = 50;
/// One throw's flank-gap measurement scatter (1 σ), m: cam encoder quantisation
/// (19 µm at the rack) averaged over a window, and load variation.
const FLANK_GAP_NOISE_M: f64 = 2e-5;
/// Throws in a row whose flank gap is beyond the filter's gate before it is taken
/// as a step change of the backlash.
const FLANK_GAP_JUMP_THROWS: u32 = 2;
/// Share of a throw's drivetrain samples refused by the gate that marks a step
/// change of friction or rail load (an obstruction covers under a tenth of the
/// stroke), and the uncertainty the factors start again with.
const STEP_GATED_SHARE: f64 = 0.3;
const STEP_SIGMA: [f64; 2] = [0.05, 0.02];
/// A motor speed no motor reaches (six times this one's top speed): an angle step
/// between samples faster than it is a jump, not motion, rad/s.
const MOTOR_JUMP_RAD_S: f64 = 1000.0;
/// Consecutive identical readings during motion that mark a sensor stuck.
const STUCK_SAMPLES: u32 = 50;
/// Rack travel, m, the motor must make with the cam reading unchanged before the
/// cam sensor counts as stuck: more than any backlash take-up (0.5 mm as new, a
/// few mm worn).
const CAM_STUCK_RACK_TRAVEL_M: f64 = 0.005;

/// The design constants the equations use, from the bearer's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Constants {
    r20_ohm: f64,
    alpha_per_k: f64,
    inductance_h: f64,
    kv: f64,
    kt: f64,
    motor_side_inertia: f64,
    cam_side_inertia: f64,
    bm: f64,
    bg: f64,
    bc: f64,
    cam_per_motor: f64,
    efficiency: f64,
    rack_m_per_motor_rad: f64,
    cam_gear_radius_m: f64,
}

impl Constants {
    pub fn of(b: &Bearer) -> Self {
        Self {
            r20_ohm: b.motor.resistance_ohm_20c,
            alpha_per_k: b.motor.resistance_alpha_per_k,
            inductance_h: b.motor.inductance_h,
            kv: b.motor.back_emf_v_s_per_rad,
            kt: b.motor.torque_constant_nm_per_a,
            motor_side_inertia: b.motor.rotor_inertia_kg_m2 + b.gearhead.input_inertia_kg_m2,
            cam_side_inertia: b.cam_side_inertia_kg_m2(),
            bm: b.motor.viscous_friction_nm_s_per_rad,
            bg: b.gearhead.viscous_damping_nm_s_per_rad,
            bc: b.cam_side_friction_nm_s_per_rad(),
            cam_per_motor: b.cam_per_motor(),
            efficiency: b.gearhead.efficiency,
            rack_m_per_motor_rad: b.rack_m_per_gear_rad(),
            cam_gear_radius_m: b.linkage.cam_gear_radius_m,
        }
    }

    /// The gearhead's factor `e` of eq. (6): `1/η` where the motor side drives
    /// the cam side, `η` where the cam side drives it.
    fn efficiency_factor(&self, motor_drives: bool) -> f64 {
        if motor_drives {
            1.0 / self.efficiency
        } else {
            self.efficiency
        }
    }

    /// Cam speed per motor speed.
    pub fn cam_per_motor(&self) -> f64 {
        self.cam_per_motor
    }

    /// The torque the rail (through the others' cams) takes to turn this
    /// bearer's cam with its drive off and its drivetrain meshed
    /// (`FailedBearer::BackDriven`), N·m, at motor speed `omega` and acceleration
    /// `accel`: its drivetrain equation (as `BearerEstimator::equations` has it)
    /// solved for the load with no motor torque, at friction factor `friction`,
    /// through the gearhead at its efficiency as the cam drives the motor side
    /// (or it the cam, slowing); the hopper's weight on its cam (`hopper_nm`, eq.
    /// 10 with no rail load) on top.
    pub fn back_driven_load_nm(&self, friction: f64, omega: f64, accel: f64, hopper_nm: f64) -> f64 {
        let cc = self.cam_per_motor;
        let motor_side_nm = self.motor_side_inertia * accel + (self.bm + friction * self.bg) * omega;
        // Taking power (speeding up, or against its friction), it is driven.
        let e = self.efficiency_factor(motor_side_nm * omega < 0.0);
        hopper_nm + motor_side_nm / (e * cc) + cc * (self.cam_side_inertia * accel + friction * self.bc * omega)
    }

    /// The least motor current a static cam torque `cam_nm` takes, A: through
    /// the gearhead at its efficiency either way (driving it needs more).
    pub fn least_current_a(&self, cam_nm: f64) -> f64 {
        cam_nm.abs() * self.cam_per_motor * self.efficiency / self.kt
    }
}

/// A measured channel that can stick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Channel {
    Current,
    MotorSpeed,
    CamAngle,
}

pub const CHANNELS: [Channel; 3] = [Channel::Current, Channel::MotorSpeed, Channel::CamAngle];

/// Per-channel scalar Kalman filter whose prediction is the twin's model step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
struct ChannelFilter {
    /// Variance of the model's value, in the channel's unit squared.
    p: f64,
    /// Mean NIS of its updates (exponentially weighted).
    nis_mean: f64,
    updates: u64,
}

impl ChannelFilter {
    /// Predict (`q`: model error per step) and, if measured, update; the correction.
    fn step(&mut self, q: f64, r: f64, innovation: Option<f64>) -> f64 {
        self.p += q;
        let Some(nu) = innovation else { return 0.0 };
        let s = self.p + r;
        let k = self.p / s;
        self.p *= 1.0 - k;
        self.updates += 1;
        let w = 1.0 / (self.updates as f64).min(2000.0);
        self.nis_mean += w * (nu * nu / s - self.nis_mean);
        k * nu
    }
}

/// Readings that have not changed: how long, and the value.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
struct Unchanged {
    value: f32,
    run: u32,
    /// Motor angle when the value last changed, rad.
    motor_rad: f64,
}

/// What one throw showed about a bearer.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ThrowStats {
    /// Summed drivetrain residual per bin of cam travel, as cam torque, N·m
    /// (positive: more resistance than the model expects), and samples per bin.
    /// The residual is against this throw's own least-squares fit of the friction
    /// and rail-load factors: a load that rose since the last throw is then in the
    /// factor, not mistaken in the first bins for an obstruction (which covers a
    /// few bins and moves the whole-stroke fit little).
    pub excess_cam_torque_nm: Vec<f64>,
    pub bin_samples: Vec<u32>,
    /// Per bin, the drivetrain equation's measured side and its two regressors,
    /// each as cam torque, summed: the residual for any factors.
    #[serde(default)]
    bin_sums: Vec<[f64; 3]>,
    /// Drivetrain samples the filter's gate refused this throw.
    #[serde(default)]
    pub mechanical_gated: u32,
    /// Least squares of this throw's drivetrain samples alone: normal
    /// matrix and right-hand side over (friction, rail-load) factors.
    #[serde(default)]
    normal: [[f64; 2]; 2],
    #[serde(default)]
    rhs: [f64; 2],
    /// Rack-to-cam-gear lead driving minus braking this throw (backlash plus
    /// compliance), m.
    pub flank_gap_m: Option<f64>,
    /// Sums of that lead and sample counts, driving and braking.
    lead_sum_m: [f64; 2],
    lead_samples: [u32; 2],
    /// Steps another bearer carried, the model's rail load needed this one's
    /// current too, and this one carried nothing; and the steps of that test.
    pub idle_steps: u32,
    #[serde(default)]
    pub loaded_steps: u32,
    pub steps: u32,
    pub electrical_updates: u32,
    pub mechanical_updates: u32,
    pub supply_sum_v: f64,
    pub supply_samples: u32,
    /// Sum of the gearhead (grease) temperature readings, °C.
    #[serde(default)]
    pub gear_temperature_sum_c: f64,
}

/// The least share of a throw's steps an idle share is taken over: a bearer the
/// model loads for only a few steps cannot be named on them.
pub const IDLE_SUPPORT: f64 = 0.2;

impl ThrowStats {
    /// The share of the steps it should have carried in that it carried nothing,
    /// over at least `IDLE_SUPPORT` of the throw's `steps`. (A throw under way
    /// in a checkpoint of an older version counted idle steps alone: over all.)
    pub fn idle_fraction(&self, steps: f64) -> f64 {
        let over = if self.loaded_steps == 0 && self.idle_steps > 0 {
            steps
        } else {
            f64::from(self.loaded_steps).max(IDLE_SUPPORT * steps)
        };
        (f64::from(self.idle_steps) / over.max(1.0)).min(1.0)
    }

    fn new() -> Self {
        Self {
            excess_cam_torque_nm: vec![0.0; CAM_BINS],
            bin_samples: vec![0; CAM_BINS],
            bin_sums: vec![[0.0; 3]; CAM_BINS],
            ..Self::default()
        }
    }

    /// This throw's friction and rail-load factors from its samples alone, when
    /// they determine both.
    fn own_fit(&self) -> Option<(f64, f64)> {
        let [[a, b], [c, d]] = self.normal;
        let det = a * d - b * c;
        if self.mechanical_updates + self.mechanical_gated < 200 || det.is_nan() || det <= 1e-9 * a * d {
            return None;
        }
        Some((
            (d * self.rhs[0] - b * self.rhs[1]) / det,
            (a * self.rhs[1] - c * self.rhs[0]) / det,
        ))
    }

    /// The largest mean excess over bins with enough samples: (N·m, bin centre rad).
    pub fn peak_excess(&self, min_samples: u32) -> Option<(f64, f64)> {
        (0..self.excess_cam_torque_nm.len())
            .filter(|&i| self.bin_samples[i] >= min_samples)
            .map(|i| {
                let mean = self.excess_cam_torque_nm[i] / f64::from(self.bin_samples[i]);
                (mean, (i as f64 + 0.5) * PI / CAM_BINS as f64)
            })
            .max_by(|a, b| a.0.total_cmp(&b.0))
    }
}

/// A bearer's current estimates with their standard deviations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimates {
    pub resistance_factor: f64,
    pub resistance_factor_sigma: f64,
    pub friction_factor: f64,
    pub friction_factor_sigma: f64,
    pub load_factor: f64,
    pub load_factor_sigma: f64,
    /// Motor constants (K_t and K_e) against the definition's.
    pub motor_constant_factor: f64,
    pub motor_constant_factor_sigma: f64,
    /// The current sensor's offset, learnt at rest, A.
    pub current_offset_a: f64,
    /// Flank gap per direction (normal to reverse, reverse to normal), m.
    pub flank_gap_m: [Option<f64>; 2],
    pub flank_gap_sigma_m: [f64; 2],
    /// Mean NIS of the armature and drivetrain updates, and the share refused as
    /// outliers: the filter's consistency check (about 1 and small when its noise
    /// model fits).
    pub electrical_nis: f64,
    pub mechanical_nis: f64,
    pub mechanical_gated_fraction: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BearerEstimator {
    window: VecDeque<(Sample, Option<f64>)>,
    /// Winding resistance factor and motor-constant factor. A checkpoint of the
    /// older one-parameter layout has none: the armature is learnt again.
    #[serde(default = "new_armature")]
    armature: ParamFilter<2>,
    #[serde(default)]
    offset: CurrentOffset,
    mechanical: ParamFilter<2>,
    flank_gap: [ParamFilter<1>; 2],
    flank_gap_seen: [bool; 2],
    /// Throws in a row whose flank gap the filter refused, per direction.
    #[serde(default)]
    flank_gap_outliers: [u32; 2],
    direction: Option<ThrowDirection>,
    channels: [ChannelFilter; 3],
    unchanged: [Unchanged; 3],
    stuck: [bool; 3],
    throw: Option<ThrowStats>,
    /// The friction and rail-load filter as the throw under way (or the last)
    /// found it, to undo what that throw taught where its loads were not the
    /// model's.
    #[serde(default)]
    mechanical_at_start: Option<ParamFilter<2>>,
}

/// The current sensor's offset: the mean reading while the drive is idle.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
struct CurrentOffset {
    mean_a: f64,
    samples: u64,
}

/// Idle samples the offset's mean runs over (10 s at 1 kHz): long enough that
/// the sensor noise averages out, short beside its thermal drift.
const OFFSET_WINDOW: f64 = 10_000.0;

impl CurrentOffset {
    fn observe(&mut self, s: &Sample) {
        if s.drive_status == DriveStatus::Idle {
            self.samples += 1;
            let w = 1.0 / (self.samples as f64).min(OFFSET_WINDOW);
            self.mean_a += w * (f64::from(s.current_a) - self.mean_a);
        }
    }

    fn current_a(&self, s: &Sample) -> f64 {
        f64::from(s.current_a) - self.mean_a
    }
}

fn new_armature() -> ParamFilter<2> {
    let p = EstimatorParams::default();
    ParamFilter::new([1.0, 1.0], [0.3, 0.1], [p.resistance_q_per_s, p.motor_constant_q_per_s])
}

impl BearerEstimator {
    pub fn new(p: &EstimatorParams) -> Self {
        Self {
            window: VecDeque::with_capacity(2 * p.half_window + 2),
            armature: ParamFilter::new([1.0, 1.0], [0.3, 0.1], [p.resistance_q_per_s, p.motor_constant_q_per_s]),
            offset: CurrentOffset::default(),
            mechanical: ParamFilter::new([1.0, 1.0], [1.0, 0.5], [p.friction_q_per_s, p.load_q_per_s]),
            flank_gap: std::array::from_fn(|_| ParamFilter::new([0.0], [1e-2], [p.flank_gap_var_per_throw_m2])),
            flank_gap_outliers: [0; 2],
            flank_gap_seen: [false; 2],
            direction: None,
            channels: [ChannelFilter::default(); 3],
            unchanged: [Unchanged::default(); 3],
            stuck: [false; 3],
            throw: None,
            mechanical_at_start: None,
        }
    }

    /// The state correction for the model from this step's sample (`None`: missing,
    /// so the model's uncertainty grows and nothing is corrected).
    pub fn correct(&mut self, p: &EstimatorParams, s: Option<&Sample>, model: &BearerState) -> StateCorrection {
        let nu = |c: Channel, measured: f64, model: f64| (!self.stuck[c as usize]).then_some(measured - model);
        let (ni, nw, nc) = match s {
            Some(s) => (
                nu(Channel::Current, self.offset.current_a(s), model.motor.current_a),
                nu(
                    Channel::MotorSpeed,
                    f64::from(s.motor_speed_rad_s),
                    model.motor.speed_rad_s,
                ),
                nu(Channel::CamAngle, f64::from(s.cam_angle_rad), model.cam_angle_rad),
            ),
            None => (None, None, None),
        };
        let [ci, cw, cc] = &mut self.channels;
        StateCorrection {
            current_a: ci.step(sq(p.current_model_noise_a), sq(p.current_sensor_noise_a), ni),
            motor_speed_rad_s: cw.step(sq(p.speed_model_noise_rad_s), sq(p.speed_sensor_noise_rad_s), nw),
            cam_angle_rad: cc.step(sq(p.cam_model_noise_rad), sq(p.cam_sensor_noise_rad), nc),
        }
    }

    /// No sample this step: derivatives cannot span the gap, and while a throw is
    /// under way the parameters may wander unobserved, so their uncertainty grows.
    pub fn missing(&mut self, dt_s: f64) {
        self.window.clear();
        if self.throw.is_some() {
            self.armature.predict(dt_s);
            self.mechanical.predict(dt_s);
        }
    }

    /// Take one measured sample with the rail's static cam torque at the centre
    /// of the difference window (`half_window` samples back), N·m, from the cam
    /// angles smoothed about it (`None`: unknown there, as where a working
    /// bearer's cam is unmeasured within the window, or for a bearer out of the
    /// model), and a load on the cam known beside it there (`tie_nm`: the
    /// back-driven failed bearers' share), which the rail-load factor does not
    /// scale. `dt_s` is the nominal sample period.
    pub fn observe(
        &mut self,
        k: &Constants,
        p: &EstimatorParams,
        s: &Sample,
        static_torque_nm: Option<f64>,
        tie_nm: f64,
        dt_s: f64,
    ) {
        self.watch_for_stuck(k, s, dt_s);
        if !self.stuck[Channel::Current as usize] {
            self.offset.observe(s);
        }
        if let Some(t) = &mut self.throw {
            t.steps += 1;
            t.supply_sum_v += f64::from(s.supply_voltage_v);
            t.supply_samples += 1;
            t.gear_temperature_sum_c += f64::from(s.gearhead_temperature_c);
        }
        self.watch_flanks(k, s);
        if self.window.len() == 2 * p.half_window + 2 {
            self.window.pop_front();
        }
        self.window.push_back((*s, static_torque_nm));
        if self.window.len() == 2 * p.half_window + 2 {
            self.equations(k, p, tie_nm, dt_s);
        }
    }

    /// Take a sample at rest (see `SwitchEstimator::step_at_rest`): as `observe`
    /// with no rail torque known and no equations, which would learn nothing.
    pub fn observe_at_rest(&mut self, k: &Constants, p: &EstimatorParams, s: &Sample, dt_s: f64) {
        self.watch_for_stuck(k, s, dt_s);
        if !self.stuck[Channel::Current as usize] {
            self.offset.observe(s);
        }
        if self.window.len() == 2 * p.half_window + 2 {
            self.window.pop_front();
        }
        self.window.push_back((*s, None));
    }

    /// Count a step on which another carried the load and the model's rail
    /// load needed this bearer's current too, and whether it carried nothing.
    pub fn note_loaded(&mut self, idle: bool) {
        if let Some(t) = &mut self.throw {
            t.loaded_steps += 1;
            t.idle_steps += u32::from(idle);
        }
    }

    /// The motor's speed and acceleration at the window's centre, rad/s and
    /// rad/s², with the centre sample; `None` until the window is full.
    fn centre_motion(&self, p: &EstimatorParams, dt_s: f64) -> Option<(f64, f64, Sample)> {
        // Window index i is sample c − w − 1 + i, for the centre c = w + 1.
        let w = p.half_window;
        if self.window.len() != 2 * w + 2 {
            return None;
        }
        let at = |i: usize| &self.window[i].0;
        let wf = w as f64;
        // Speed over the steps c−w..c+w; acceleration centred half a step before
        // c, as the model's difference equations have them.
        let omega = (at(2 * w + 1).motor_angle_rad - at(0).motor_angle_rad) / ((2.0 * wf + 1.0) * dt_s);
        let accel = (at(2 * w).motor_angle_rad - 2.0 * at(w).motor_angle_rad + at(0).motor_angle_rad) / sq(wf * dt_s);
        Some((omega, accel, self.window[w + 1].0))
    }

    /// The motor's speed and acceleration at the window's centre, rad/s and
    /// rad/s², with the cam's angle there, rad: `None` until the window is full
    /// of measured samples, or with the cam sensor stuck.
    pub fn measured_centre_motion(&self, p: &EstimatorParams, dt_s: f64) -> Option<(f64, f64, f64)> {
        let (omega, accel, c) = self.centre_motion(p, dt_s).filter(|_| !self.stuck(Channel::CamAngle))?;
        Some((omega, accel, f64::from(c.cam_angle_rad)))
    }

    /// The friction factor as last learnt (1: as defined).
    pub fn friction_factor(&self) -> f64 {
        self.mechanical.value(0)
    }

    fn equations(&mut self, k: &Constants, p: &EstimatorParams, tie_nm: f64, dt_s: f64) {
        let Some((omega, accel, c)) = self.centre_motion(p, dt_s) else {
            return;
        };
        let w = p.half_window;
        let at = |i: usize| &self.window[i].0;
        // The rail's torque at the centre instant came with the newest sample.
        let centre_static_nm = self.window[2 * w + 1].1;
        let rail_known = centre_static_nm.is_some();
        let static_nm = centre_static_nm.unwrap_or(0.0);
        let wf = w as f64;
        // The current's slope centred as the acceleration is.
        let current = self.offset.current_a(&c);
        let di_dt = f64::from(at(2 * w).current_a - at(1).current_a) / ((2.0 * wf - 1.0) * dt_s);
        let span_s = (2.0 * wf + 1.0) * dt_s;
        let (a, b) = (*at(0), *at(2 * w + 1));
        let powered = self
            .window
            .iter()
            .all(|(s, _)| matches!(s.drive_status, DriveStatus::Running | DriveStatus::CurrentLimit));
        let current_ok = !self.stuck[Channel::Current as usize];

        if powered && current_ok && current.abs() >= p.min_current_a {
            let z = f64::from(c.terminal_voltage_v) - k.inductance_h * di_dt;
            let r_t = k.r20_ohm * (1.0 + k.alpha_per_k * (f64::from(c.motor_temperature_c) - REFERENCE_TEMPERATURE_C));
            self.armature.predict(dt_s);
            if let Update::Accepted { .. } =
                self.armature
                    .update([r_t * current, k.kv * omega], z, sq(p.electrical_noise_v), p.gate_nis)
                && let Some(t) = &mut self.throw
            {
                t.electrical_updates += 1;
            }
        }

        let cam = f64::from(c.cam_angle_rad);
        let cam_travel = f64::from(b.cam_angle_rad - a.cam_angle_rad);
        let rigid =
            (cam_travel - k.cam_per_motor * omega * span_s).abs() < 0.2 * (k.cam_per_motor * omega * span_s).abs();
        let moving = omega.abs() >= p.min_motor_speed_rad_s;
        let off_stops = (END_STOP_GUARD_RAD..PI - END_STOP_GUARD_RAD).contains(&cam);
        if rail_known && current_ok && !self.stuck[Channel::CamAngle as usize] && moving && off_stops && rigid {
            let cc = k.cam_per_motor;
            let driving = (static_nm + tie_nm + k.bc * cc * omega) * omega >= 0.0;
            let e = k.efficiency_factor(driving);
            // The known load off the measurement, as the model adds it.
            let y = self.armature.value(1) * k.kt * current
                - (k.motor_side_inertia + e * cc * cc * k.cam_side_inertia) * accel
                - k.bm * omega
                - e * cc * tie_nm;
            let h = [(k.bg + e * cc * cc * k.bc) * omega, e * cc * static_nm];
            self.mechanical.predict(dt_s);
            let update = self.mechanical.update(h, y, sq(p.mechanical_noise_nm), p.gate_nis);
            if let Some(t) = &mut self.throw {
                if matches!(update, Update::Accepted { .. }) {
                    t.mechanical_updates += 1;
                } else {
                    t.mechanical_gated += 1;
                }
                for i in 0..2 {
                    t.rhs[i] += h[i] * y;
                    for j in 0..2 {
                        t.normal[i][j] += h[i] * h[j];
                    }
                }
                // Resistance beyond the model's shows as a positive residual when
                // driving forwards; kept as cam torque opposing the motion.
                let bin = ((cam / PI * CAM_BINS as f64) as usize).min(CAM_BINS - 1);
                let w = omega.signum() / (e * cc);
                if t.bin_sums.len() != CAM_BINS {
                    t.bin_sums.resize(CAM_BINS, [0.0; 3]); // a throw from an older checkpoint
                }
                let sums = &mut t.bin_sums[bin];
                sums[0] += y * w;
                sums[1] += h[0] * w;
                sums[2] += h[1] * w;
                t.bin_samples[bin] += 1;
            }
        }
    }

    fn watch_for_stuck(&mut self, k: &Constants, s: &Sample, dt_s: f64) {
        // Motion seen by the motor encoder (an independent channel) is the evidence
        // that a frozen reading is a fault, not a switch at rest.
        let step = self
            .window
            .back()
            .map_or(0.0, |(last, _)| (s.motor_angle_rad - last.motor_angle_rad).abs());
        let moving = step > 1e-3;
        // A jump no motor can make in one sample (a drive re-seated after a repair,
        // its encoder re-zeroed) is not motion: the evidence starts again.
        if step > MOTOR_JUMP_RAD_S * dt_s {
            for u in &mut self.unchanged {
                u.run = 0;
                u.motor_rad = s.motor_angle_rad;
            }
        }
        for (i, v) in [s.current_a, s.motor_speed_rad_s, s.cam_angle_rad]
            .into_iter()
            .enumerate()
        {
            let u = &mut self.unchanged[i];
            if v == u.value {
                if moving {
                    u.run += 1;
                }
            } else {
                *u = Unchanged {
                    value: v,
                    run: 0,
                    motor_rad: s.motor_angle_rad,
                };
                self.stuck[i] = false;
            }
            // The cam legitimately stands still while the backlash is taken up.
            let beyond_takeup = i != Channel::CamAngle as usize
                || (s.motor_angle_rad - u.motor_rad).abs() * k.rack_m_per_motor_rad > CAM_STUCK_RACK_TRAVEL_M;
            if u.run >= STUCK_SAMPLES && beyond_takeup {
                self.stuck[i] = true;
            }
        }
    }

    fn watch_flanks(&mut self, k: &Constants, s: &Sample) {
        let (Some(dir), Some(t)) = (self.direction, &mut self.throw) else {
            return;
        };
        if self.stuck[Channel::CamAngle as usize] {
            return;
        }
        let cam = f64::from(s.cam_angle_rad);
        let travel = match dir {
            ThrowDirection::NormalToReverse => cam,
            ThrowDirection::ReverseToNormal => PI - cam,
        };
        let lead = s.motor_angle_rad * k.rack_m_per_motor_rad - cam * k.cam_gear_radius_m;
        for (i, (from, to)) in [DRIVING_TRAVEL_RAD, BRAKING_TRAVEL_RAD].into_iter().enumerate() {
            if (from..to).contains(&travel) {
                t.lead_sum_m[i] += lead;
                t.lead_samples[i] += 1;
            }
        }
    }

    pub fn throw_started(&mut self, dir: ThrowDirection) {
        self.throw = Some(ThrowStats::new());
        self.mechanical_at_start = Some(self.mechanical.clone());
        self.direction = Some(dir);
        self.flank_gap[dir.index()].predict(1.0);
    }

    /// Undo what the last throw taught the friction and rail-load filter (the
    /// model loaded the bearers otherwise than they carried).
    pub fn forget_throw_mechanics(&mut self) {
        if let Some(m) = self.mechanical_at_start.take() {
            self.mechanical = m;
        }
    }

    /// The throw is over: its flank gap (if both windows were seen) updates the
    /// direction's estimate.
    pub fn throw_ended(&mut self) -> Option<ThrowStats> {
        let Some(dir) = self.direction.take() else {
            // A throw it never saw start: nothing of it to undo.
            self.mechanical_at_start = None;
            return None;
        };
        let mut t = self.throw.take()?;
        // The residual against this throw's own fit (all its samples, gated ones
        // too): a load or friction that changed since the last throw is in the fit;
        // an obstruction, over a few bins of the stroke, moves it little. A fit
        // outside what a drivetrain can be is not used.
        let own = t
            .own_fit()
            .filter(|&(f, k)| (0.1..=100.0).contains(&f) && (0.1..=20.0).contains(&k));
        let (f, k) = own.unwrap_or((self.mechanical.value(0), self.mechanical.value(1)));
        // Most of a throw refused by the gate is a step change (a load that rose,
        // lubrication lost at once), not outliers: start from the throw's own fit.
        let seen = t.mechanical_updates + t.mechanical_gated;
        if own.is_some() && f64::from(t.mechanical_gated) > STEP_GATED_SHARE * f64::from(seen) {
            self.mechanical.reset([f, k], STEP_SIGMA);
        }
        for (excess, sums) in t.excess_cam_torque_nm.iter_mut().zip(&t.bin_sums) {
            *excess = sums[0] - f * sums[1] - k * sums[2];
        }
        if t.lead_samples.iter().all(|&n| n >= MIN_LEAD_SAMPLES) {
            let mean = |i: usize| t.lead_sum_m[i] / f64::from(t.lead_samples[i]);
            let sign = match dir {
                ThrowDirection::NormalToReverse => 1.0,
                ThrowDirection::ReverseToNormal => -1.0,
            };
            let gap = sign * (mean(0) - mean(1));
            t.flank_gap_m = Some(gap);
            let d = dir.index();
            let accepted = self.flank_gap_seen[d]
                && matches!(
                    self.flank_gap[d].update([1.0], gap, sq(FLANK_GAP_NOISE_M), 25.0),
                    Update::Accepted { .. }
                );
            self.flank_gap_outliers[d] = if accepted { 0 } else { self.flank_gap_outliers[d] + 1 };
            // A step change (a tooth broken, a fixing loose) is refused by the gate
            // once; seen again on the next throw it is real: start from it.
            if self.flank_gap_seen[d] && self.flank_gap_outliers[d] >= FLANK_GAP_JUMP_THROWS {
                self.flank_gap[d].reset([gap], [FLANK_GAP_NOISE_M]);
                self.flank_gap_outliers[d] = 0;
            } else if !self.flank_gap_seen[d] {
                self.flank_gap[d].reset([gap], [FLANK_GAP_NOISE_M]);
                self.flank_gap_seen[d] = true;
                self.flank_gap_outliers[d] = 0;
            }
        }
        Some(t)
    }

    /// A sample's current with the sensor's learnt offset taken off, A.
    pub fn current_a(&self, s: &Sample) -> f64 {
        self.offset.current_a(s)
    }

    pub fn in_throw(&self) -> bool {
        self.throw.is_some()
    }

    pub fn stuck(&self, c: Channel) -> bool {
        self.stuck[c as usize]
    }

    pub fn estimates(&self) -> Estimates {
        let m = self.mechanical.nis();
        Estimates {
            resistance_factor: self.armature.value(0),
            resistance_factor_sigma: self.armature.sigma(0),
            motor_constant_factor: self.armature.value(1),
            motor_constant_factor_sigma: self.armature.sigma(1),
            current_offset_a: self.offset.mean_a,
            friction_factor: self.mechanical.value(0),
            friction_factor_sigma: self.mechanical.sigma(0),
            load_factor: self.mechanical.value(1),
            load_factor_sigma: self.mechanical.sigma(1),
            flank_gap_m: std::array::from_fn(|d| self.flank_gap_seen[d].then(|| self.flank_gap[d].value(0))),
            flank_gap_sigma_m: std::array::from_fn(|d| self.flank_gap[d].sigma(0)),
            electrical_nis: self.armature.nis().mean,
            mechanical_nis: m.mean,
            mechanical_gated_fraction: m.gated as f64 / (m.gated + m.accepted).max(1) as f64,
        }
    }

    /// Channel filters' mean NIS (current, speed, cam angle).
    pub fn state_nis(&self) -> [f64; 3] {
        self.channels.map(|c| c.nis_mean)
    }

    /// Take the rates of `p` (the configuration's), keeping what was learnt.
    pub fn apply_params(&mut self, p: &EstimatorParams) {
        self.armature.set_q([p.resistance_q_per_s, p.motor_constant_q_per_s]);
        self.mechanical.set_q([p.friction_q_per_s, p.load_q_per_s]);
        for f in &mut self.flank_gap {
            f.set_q([p.flank_gap_var_per_throw_m2]);
        }
    }

    /// After maintenance the condition may have changed a lot: widen the
    /// uncertainty so the estimates move quickly to the new values.
    pub fn maintained(&mut self) {
        self.armature.widen([0.05, 0.01]);
        self.mechanical.widen([0.25, 0.05]);
        self.flank_gap_seen = [false; 2];
    }
}

fn sq(x: f64) -> f64 {
    x * x
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A throw normal to reverse whose flank gap measures `gap_m`.
    fn throw_with_gap(e: &mut BearerEstimator, gap_m: f64) -> Option<f64> {
        e.throw_started(ThrowDirection::NormalToReverse);
        if let Some(t) = &mut e.throw {
            t.lead_sum_m = [gap_m * 100.0, 0.0];
            t.lead_samples = [100, 100];
        }
        e.throw_ended().and_then(|t| t.flank_gap_m)
    }

    #[test]
    fn the_flank_gap_wanders_by_its_setting_and_takes_a_step_change_after_two_throws() {
        let p = EstimatorParams {
            flank_gap_var_per_throw_m2: 4e-10,
            ..EstimatorParams::default()
        };
        let mut e = BearerEstimator::new(&p);
        assert_eq!(throw_with_gap(&mut e, 1e-3), Some(1e-3));
        let var = |e: &BearerEstimator| e.flank_gap[0].sigma(0).powi(2);
        let v0 = var(&e);
        // A throw that does not see both flanks: only the random walk.
        e.throw_started(ThrowDirection::NormalToReverse);
        let _ = e.throw_ended();
        assert!((var(&e) - v0 - 4e-10).abs() < 1e-15, "{} -> {}", v0, var(&e));
        // A tooth broken: 1 mm more. Refused once as an outlier, then taken.
        throw_with_gap(&mut e, 2e-3);
        assert!(e.estimates().flank_gap_m[0].is_some_and(|g| g < 1.2e-3));
        throw_with_gap(&mut e, 2e-3);
        let g = e.estimates().flank_gap_m[0].expect("estimated");
        assert!((g - 2e-3).abs() < 1e-5, "{g}");
        // The setting applies to a restored estimator too.
        let mut restored = e.clone();
        restored.apply_params(&EstimatorParams::default());
        let before = var(&restored);
        restored.throw_started(ThrowDirection::NormalToReverse);
        let _ = restored.throw_ended();
        assert!((var(&restored) - before - EstimatorParams::default().flank_gap_var_per_throw_m2).abs() < 1e-15);
    }
}
