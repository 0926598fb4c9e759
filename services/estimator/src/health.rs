//! Health of a switch and its bearers: each throw's estimates against baselines
//! learnt from the switch's own first healthy throws, with named causes, the
//! evidence behind each, and a confidence.
//!
//! Thresholds are assumptions, not from the paper; each is set from what the
//! estimates scatter by on healthy throws (measured by `repoint evaluate`) and
//! from what a maintainer would act on. A cause is raised only after
//! `confirm_throws` throws in a row beyond its threshold, so one odd throw is not
//! an alarm; a cause seen live (a stuck sensor) is raised at once.

use repoint_api::BearerNumber;
use std::collections::VecDeque;

use repoint_plant::margins::FoundSigma;
use serde::{Deserialize, Serialize};

use crate::bearer::{Channel, IDLE_SUPPORT, ThrowDirection};
use crate::calibration::{Calibrated, FrictionLaw, Quantity};

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Ok,
    Degraded,
    Fault,
}

pub type Severity = Status;

pub use repoint_api::CauseKind;

/// Seen directly in one throw (or live), not a drift of an estimate: raised
/// without confirmation, and never carried over a throw that did not show it.
pub fn seen_directly(kind: CauseKind) -> bool {
    matches!(
        kind,
        CauseKind::NotContributing
            | CauseKind::TelemetryMissing
            | CauseKind::ThrowFailed
            | CauseKind::CurrentSensorStuck
            | CauseKind::SpeedSensorStuck
            | CauseKind::PositionSensorStuck
    )
}

/// The cause a sensor stuck on `c` is named as.
fn stuck_cause(c: Channel) -> CauseKind {
    match c {
        Channel::Current => CauseKind::CurrentSensorStuck,
        Channel::MotorSpeed => CauseKind::SpeedSensorStuck,
        Channel::CamAngle => CauseKind::PositionSensorStuck,
    }
}

/// What a cause rests on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evidence {
    /// The quantity judged, its baseline and the threshold it crossed, in `unit`.
    pub quantity: String,
    pub unit: String,
    pub value: f64,
    pub baseline: f64,
    pub threshold: f64,
    /// Change per throw over the recent throws (least squares), if there are enough.
    pub trend_per_throw: Option<f64>,
    /// Throws in a row beyond the threshold.
    pub throws_beyond: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cause {
    pub kind: CauseKind,
    /// None for the whole switch.
    pub bearer: Option<BearerNumber>,
    pub severity: Severity,
    pub message: String,
    pub evidence: Evidence,
    /// 0 to 1: how far beyond the threshold relative to the scatter, and for how
    /// many throws.
    pub confidence: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Health {
    /// The switch's status: the worst of its causes.
    pub status: Status,
    /// Each bearer's status (from 1): the worst of the causes naming it.
    pub bearers: Vec<Status>,
    pub causes: Vec<Cause>,
    /// Throws learnt into the baseline so far, and how many it needs.
    pub baseline_throws: u32,
    pub baseline_needed: u32,
    pub throws_judged: u64,
}

/// What one throw showed, per bearer (built from the estimator's estimates and
/// throw statistics).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BearerThrow {
    /// Its drive did not report a trip over the throw.
    pub working: bool,
    /// The twin's model left it out all the same (named not contributing from
    /// its idle current at an earlier throw), so the others' loads were its own.
    #[serde(default)]
    pub presumed_off: bool,
    pub friction_factor: f64,
    pub load_factor: f64,
    pub resistance_factor: f64,
    pub flank_gap_m: Option<f64>,
    /// Peak mean excess cam torque over the stroke, N·m, and where, rad.
    pub excess_peak: Option<(f64, f64)>,
    /// Share of the throw's steps this bearer carried nothing while others did.
    pub idle_fraction: f64,
    /// Share of the throw's steps with no sample from this bearer.
    pub missing_fraction: f64,
    /// Mean gearhead (grease) temperature over the throw, °C.
    #[serde(default = "reference_c")]
    pub gear_temperature_c: f64,
    /// Motor constants against the definition's, and σ of it and of the
    /// resistance factor.
    #[serde(default = "one")]
    pub motor_constant_factor: f64,
    #[serde(default)]
    pub motor_constant_factor_sigma: f64,
    #[serde(default)]
    pub resistance_factor_sigma: f64,
    #[serde(default)]
    pub load_factor_sigma: f64,
    #[serde(default)]
    pub current_offset_a: f64,
}

fn reference_c() -> f64 {
    repoint_plant::units::REFERENCE_TEMPERATURE_C
}

fn one() -> f64 {
    1.0
}

/// How a throw ended, as the telemetry shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThrowOutcome {
    /// At the far end, locked.
    #[default]
    Locked,
    /// The drives stopped short of the far end.
    NotLocked,
    /// The cams turned back mid-stroke (a new command, an obstruction).
    Reversed,
    /// Commanded, and nothing moved.
    DidNotMove,
    /// Seen only in part: the telemetry of every bearer stopped while it was
    /// under way, or it was first seen already under way (after a gap, a clock
    /// jump, or the twin's start or restart).
    Incomplete,
}

impl ThrowOutcome {
    pub const ALL: [Self; 5] = [
        Self::Locked,
        Self::NotLocked,
        Self::Reversed,
        Self::DidNotMove,
        Self::Incomplete,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Locked => "locked",
            Self::NotLocked => "not_locked",
            Self::Reversed => "reversed",
            Self::DidNotMove => "did_not_move",
            Self::Incomplete => "incomplete",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|o| o.as_str() == name)
    }

    /// Whether the throw carries its bearers' condition: it moved, and was seen.
    pub fn moved(self) -> bool {
        matches!(self, Self::Locked | Self::NotLocked | Self::Reversed)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThrowMetrics {
    pub direction: ThrowDirection,
    #[serde(default)]
    pub outcome: ThrowOutcome,
    /// Whether it was seen from its start at an end stop (not first seen
    /// mid-stroke, after a restart or a reversal).
    #[serde(default = "yes")]
    pub from_start: bool,
    pub supply_v: f64,
    pub bearers: Vec<BearerThrow>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HealthParams {
    /// Healthy throws the baseline is learnt from, after skipping the first
    /// `baseline_skip` (a switch's first throw starts from an unknown backlash side).
    pub baseline_throws: u32,
    pub baseline_skip: u32,
    pub confirm_throws: u32,
    /// Degraded and fault thresholds. Ratios to baseline: friction, rail load.
    pub friction_ratio: [f64; 2],
    pub load_ratio: [f64; 2],
    /// Fractional rise of the winding resistance (temperature-corrected).
    pub resistance_rise: [f64; 2],
    /// Rise of the lost motion, m.
    pub backlash_rise_m: [f64; 2],
    /// Excess cam torque over the baseline's noise floor, N·m.
    pub obstruction_nm: [f64; 2],
    /// Fractional fall of the supply voltage.
    pub supply_fall: [f64; 2],
    /// Share of a throw not contributing, and missing.
    pub idle_fraction: [f64; 2],
    pub missing_fraction: [f64; 2],
}

impl Default for HealthParams {
    fn default() -> Self {
        Self {
            baseline_throws: 6,
            baseline_skip: 1,
            confirm_throws: 2,
            friction_ratio: [1.3, 1.7],
            load_ratio: [1.25, 1.6],
            resistance_rise: [0.07, 0.2],
            backlash_rise_m: [0.5e-3, 1.2e-3],
            obstruction_nm: [40.0, 100.0],
            supply_fall: [0.1, 0.18],
            idle_fraction: [0.3, 0.5],
            missing_fraction: [0.1, 0.5],
        }
    }
}

impl HealthParams {
    /// Each threshold pair is (degraded, fault): both positive, and fault past
    /// degraded (reversed, the fault level would be reached before the warning).
    /// Ratios to baseline are above 1. The error names the key, e.g.
    /// `friction_ratio`, and says why.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let pairs = [
            ("friction_ratio", self.friction_ratio, 1.0),
            ("load_ratio", self.load_ratio, 1.0),
            ("resistance_rise", self.resistance_rise, 0.0),
            ("backlash_rise_m", self.backlash_rise_m, 0.0),
            ("obstruction_nm", self.obstruction_nm, 0.0),
            ("supply_fall", self.supply_fall, 0.0),
            ("idle_fraction", self.idle_fraction, 0.0),
            ("missing_fraction", self.missing_fraction, 0.0),
        ];
        for (key, [degraded, fault], above) in pairs {
            if !(degraded.is_finite() && fault.is_finite() && degraded > above) {
                return Err((
                    key.into(),
                    format!("[degraded, fault] must both be above {above}, got [{degraded}, {fault}]"),
                ));
            }
            if fault <= degraded {
                return Err((
                    key.into(),
                    format!(
                        "[degraded, fault] = [{degraded}, {fault}] is reversed: the fault level must be past the degraded one"
                    ),
                ));
            }
        }
        for (key, [_, fault]) in [
            ("supply_fall", self.supply_fall),
            ("idle_fraction", self.idle_fraction),
            ("missing_fraction", self.missing_fraction),
        ] {
            if fault > 1.0 {
                return Err((key.into(), format!("is a fraction: at most 1, got {fault}")));
            }
        }
        if self.baseline_throws == 0 || self.confirm_throws == 0 {
            return Err((
                "baseline_throws".into(),
                "baseline_throws and confirm_throws must be at least 1".into(),
            ));
        }
        Ok(())
    }
}

/// What healthy throws of this switch looked like.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
struct Baseline {
    friction: Vec<f64>,
    load: Vec<f64>,
    resistance: Vec<f64>,
    /// Per bearer, per direction.
    flank_gap_m: Vec<[Option<f64>; 2]>,
    /// Per bearer: the largest excess cam torque a healthy throw showed, N·m.
    excess_floor_nm: Vec<f64>,
    supply_v: f64,
    /// Per bearer: motor-constant factor, and σ of it, of the resistance and of
    /// the rail-load factor (the filter's, or the throws' scatter if larger).
    #[serde(default)]
    motor_constant: Vec<f64>,
    #[serde(default)]
    motor_constant_sigma: Vec<f64>,
    #[serde(default)]
    resistance_sigma: Vec<f64>,
    #[serde(default)]
    load_sigma: Vec<f64>,
    #[serde(default)]
    current_offset_a: Vec<f64>,
}

/// A cause beyond its threshold for `throws` throws in a row.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
struct Run {
    kind: CauseKind,
    bearer: u8,
    throws: u32,
}

const PI_RAD: f64 = std::f64::consts::PI;

fn yes() -> bool {
    true
}

/// Uncertainty of a learnt current offset, A: 0.05 A of sensor noise and its
/// 0.01 A resolution over a 10 s idle mean, with margin for drift.
const OFFSET_SIGMA_A: f64 = 0.002;

/// Recent throws kept for trends.
const TREND_THROWS: usize = 8;

/// Judged throws before `Monitor::scatter` says anything: two beyond the
/// straight line's two parameters.
const SCATTER_THROWS: usize = 4;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Monitor {
    pub params: HealthParams,
    seen: u32,
    learning: Vec<ThrowMetrics>,
    baseline: Option<Baseline>,
    recent: VecDeque<ThrowMetrics>,
    /// Throws in a row beyond a threshold, per cause and bearer (0: the switch).
    beyond: Vec<Run>,
    throw_causes: Vec<Cause>,
    live_causes: Vec<Cause>,
    judged: u64,
    /// The definition's temperature coefficient of friction per bearer, 1/K: the
    /// prior of each bearer's friction law.
    #[serde(default)]
    friction_prior_per_k: Vec<f64>,
    /// Each bearer's friction against temperature, from its healthy throws.
    #[serde(default)]
    laws: Vec<FrictionLaw>,
    /// Per bearer, whether its drive is taken to be off though none reported it:
    /// idle where the model loaded it at the last throw that could show it.
    #[serde(default)]
    presumed_off: Vec<bool>,
}

impl Monitor {
    /// A monitor for bearers whose definition gives these temperature
    /// coefficients of friction (1/K; one per bearer).
    pub fn new(params: HealthParams, friction_prior_per_k: Vec<f64>) -> Self {
        Self {
            laws: friction_prior_per_k.iter().map(|&k| FrictionLaw::new(k)).collect(),
            friction_prior_per_k,
            params,
            seen: 0,
            learning: Vec::new(),
            baseline: None,
            recent: VecDeque::new(),
            beyond: Vec::new(),
            throw_causes: Vec::new(),
            live_causes: Vec::new(),
            judged: 0,
            presumed_off: Vec::new(),
        }
    }

    /// Per bearer (from 0), whether its drive is taken to be off though none
    /// reported it (named not contributing from its idle current; kept while a
    /// throw cannot show it carrying, as where its telemetry was missing): the
    /// twin's model leaves it out, so the others carry its share as they do.
    pub fn presumed_off(&self, bearer: usize) -> bool {
        self.presumed_off.get(bearer).copied().unwrap_or(false)
    }

    /// Take the configuration's thresholds over a restored monitor's, keeping what
    /// was learnt.
    pub fn set_params(&mut self, params: HealthParams) {
        self.params = params;
    }

    /// The bearers its baseline was learnt over, if it has one.
    pub fn baseline_bearers(&self) -> Option<usize> {
        self.baseline.as_ref().map(|b| b.resistance.len())
    }

    pub fn friction_prior_per_k(&self) -> &[f64] {
        &self.friction_prior_per_k
    }

    /// Take the definition's friction priors over a restored monitor's (an older
    /// checkpoint has none): they seed laws not yet made and those after maintenance.
    pub fn set_friction_prior(&mut self, friction_prior_per_k: Vec<f64>) {
        self.friction_prior_per_k = friction_prior_per_k;
    }

    /// Maintenance was recorded: learn the baseline again from the next throws.
    pub fn maintenance(&mut self) {
        *self = Self::new(self.params.clone(), self.friction_prior_per_k.clone());
    }

    /// The bearer's friction law (made from the prior if a checkpoint of the older
    /// layout had none).
    fn law(&mut self, b: usize) -> &mut FrictionLaw {
        while self.laws.len() <= b {
            let k = self.friction_prior_per_k.get(self.laws.len()).copied().unwrap_or(0.0);
            self.laws.push(FrictionLaw::new(k));
        }
        &mut self.laws[b]
    }

    /// What the baseline found the switch to be against its definition (empty
    /// until the baseline is learnt): factors, except the temperature coefficient
    /// (1/K) and the current offset (A).
    pub fn calibration(&self) -> Vec<Calibrated> {
        let Some(base) = &self.baseline else { return Vec::new() };
        let n = base.resistance.len();
        let learnt = self.params.baseline_throws;
        let at = |v: &Vec<f64>, b: usize, default: f64| v.get(b).copied().unwrap_or(default);
        let mut out = Vec::new();
        // A baseline is of its switch's bearers (a twin's restore checks it),
        // so of no more than can be numbered.
        for (b, bearer) in BearerNumber::first(n).enumerate() {
            let mut push = |quantity, value, sigma, throws, range: &Option<[f64; 2]>| {
                out.push(Calibrated {
                    bearer,
                    quantity,
                    value,
                    sigma,
                    throws,
                    temperature_range_c: *range,
                })
            };
            push(
                Quantity::Resistance20c,
                base.resistance[b],
                at(&base.resistance_sigma, b, f64::NAN),
                learnt,
                &None,
            );
            let (kc, ks) = (
                at(&base.motor_constant, b, 1.0),
                at(&base.motor_constant_sigma, b, f64::NAN),
            );
            push(Quantity::BackEmfConstant, kc, ks, learnt, &None);
            push(Quantity::TorqueConstant, kc, ks, learnt, &None);
            if let Some(law) = self.laws.get(b) {
                // What they rest on: the gearhead temperatures the throws were at.
                let range = law.temperature_range_c.map(|(lo, hi)| [lo, hi]);
                let (f20, s) = law.at_reference();
                push(Quantity::FrictionFactor20c, f20, f20 * s, law.throws, &range);
                let (k, s) = law.coefficient_per_k();
                push(Quantity::FrictionTemperatureCoeff, k, s, law.throws, &range);
            }
            push(
                Quantity::RailLoadFactor,
                base.load[b],
                at(&base.load_sigma, b, f64::NAN),
                learnt,
                &None,
            );
            // The idle mean's standard error: sensor noise over its window.
            push(
                Quantity::CurrentOffset,
                at(&base.current_offset_a, b, 0.0),
                OFFSET_SIGMA_A,
                learnt,
                &None,
            );
        }
        out
    }

    /// Health of a switch of `bearers` bearers.
    pub fn health(&self, bearers: usize) -> Health {
        // A cause seen live (a drive reporting itself tripped) stands once, however
        // the last throw also showed it.
        let live = |c: &Cause| {
            self.live_causes
                .iter()
                .any(|l| l.kind == c.kind && l.bearer == c.bearer)
        };
        let mut causes: Vec<Cause> = self
            .live_causes
            .iter()
            .chain(self.throw_causes.iter().filter(|c| !live(c)))
            .cloned()
            .collect();
        causes.sort_by(|a, b| b.severity.cmp(&a.severity).then(a.bearer.cmp(&b.bearer)));
        Health {
            status: causes.iter().map(|c| c.severity).max().unwrap_or(Status::Ok),
            bearers: BearerNumber::first(bearers)
                .map(|b| {
                    causes
                        .iter()
                        .filter(|c| c.bearer == Some(b))
                        .map(|c| c.severity)
                        .max()
                        .unwrap_or(Status::Ok)
                })
                .collect(),
            causes,
            baseline_throws: self.learning.len() as u32
                + if self.baseline.is_some() {
                    self.params.baseline_throws
                } else {
                    0
                },
            baseline_needed: self.params.baseline_throws,
            throws_judged: self.judged,
        }
    }

    /// Live evidence: which channels of which bearers are stuck now, and whose
    /// drive reports itself tripped.
    pub fn live(&mut self, stuck: &[[bool; 3]], tripped: &[bool]) {
        self.live_causes.clear();
        for (b, _) in tripped.iter().enumerate().filter(|(_, t)| **t) {
            // A trip reported governs: its reset, too, puts the bearer back.
            if let Some(p) = self.presumed_off.get_mut(b) {
                *p = false;
            }
            self.live_causes.push(Cause {
                kind: CauseKind::NotContributing,
                bearer: Some(BearerNumber::at(b)),
                severity: Status::Fault,
                message: format!("bearer {} not contributing: drive tripped", b + 1),
                evidence: Evidence {
                    quantity: "drive status reported by the switch".into(),
                    unit: "".into(),
                    value: 1.0,
                    baseline: 0.0,
                    threshold: 0.5,
                    trend_per_throw: None,
                    throws_beyond: 0,
                },
                confidence: 0.99,
            });
        }
        for (b, ch) in stuck.iter().enumerate() {
            for (i, c) in [Channel::Current, Channel::MotorSpeed, Channel::CamAngle]
                .into_iter()
                .enumerate()
            {
                if ch[i] {
                    let name = match c {
                        Channel::Current => "current",
                        Channel::MotorSpeed => "speed",
                        Channel::CamAngle => "position",
                    };
                    self.live_causes.push(Cause {
                        kind: stuck_cause(c),
                        bearer: Some(BearerNumber::at(b)),
                        severity: Status::Fault,
                        message: format!("{name} sensor stuck on bearer {}", b + 1),
                        evidence: Evidence {
                            quantity: format!("{name} reading unchanged while the motor turns"),
                            unit: "samples".into(),
                            value: 50.0,
                            baseline: 0.0,
                            threshold: 50.0,
                            trend_per_throw: None,
                            throws_beyond: 0,
                        },
                        confidence: 0.99,
                    });
                }
            }
        }
    }

    /// Judge a finished throw (or learn it into the baseline); false where the
    /// model did not load the bearers as they carried (`share_misplaced` below:
    /// a bearer idle that it loaded, one presumed off seen carrying), so its
    /// estimates of their condition are not to be kept.
    pub fn on_throw(&mut self, m: ThrowMetrics) -> bool {
        let p = self.params.clone();
        let idle = |t: &BearerThrow| t.working && t.idle_fraction > p.idle_fraction[0];
        // Only a throw that moved, with every bearer working and seen, is a
        // healthy example; a throw short of that is judged on what it does show.
        let clean = m.outcome.moved()
            && m.from_start
            && m.bearers.iter().all(|t| {
                t.working && t.missing_fraction <= p.missing_fraction[0] && t.idle_fraction <= p.idle_fraction[0]
            });
        let Some(base) = &self.baseline else {
            if !clean {
                // Nothing is presumed off before a baseline: one idle was loaded.
                return !m.bearers.iter().any(idle);
            }
            self.seen += 1;
            if self.seen <= p.baseline_skip {
                return true;
            }
            for (b, t) in m.bearers.iter().enumerate() {
                self.law(b).observe(t.friction_factor, t.gear_temperature_c);
            }
            self.learning.push(m);
            if self.learning.len() as u32 >= self.params.baseline_throws {
                self.baseline = Some(learn(&self.learning));
                self.learning.clear();
            }
            return true;
        };
        let base = base.clone();
        self.judged += 1;
        let mut found: Vec<(CauseKind, Option<BearerNumber>, Evidence, String, f64)> = Vec::new();
        // What this throw cannot say anything about keeps its standing cause and run:
        // (bearer, 0: the switch) whose condition causes carry over.
        let mut unjudged: Vec<u8> = Vec::new();
        // Healthy throws teach each bearer's friction law further.
        let mut learn_law: Vec<(usize, f64, f64)> = Vec::new();
        // A bearer that carried nothing though its drive ran and the model counted
        // it in, or one the model left out that carried: the others' loads were
        // not the model's, so their estimates this throw say nothing about their
        // condition. Nor does their idle share: the rail may balance near a
        // healthy one without the failed one, where the model loaded it. So of
        // those idle in the model only the idlest is named (a dead drive carries
        // nothing all throw); another also dead is named at the next throw,
        // judged without the first.
        // A presumed-off bearer whose throw did not show it whole (its telemetry
        // missing in part) stays presumed off; one not idle where seen may have
        // carried, so the others' loads are not known to be the model's. One
        // seen over too little of the throw to show anything (a dead drive's
        // telemetry gone with it) leaves the others judged on the model without it.
        let unseen = |t: &BearerThrow| t.missing_fraction > p.missing_fraction[0];
        let blind = |t: &BearerThrow| t.missing_fraction > 1.0 - IDLE_SUPPORT;
        let newly_idle = (m.bearers.iter().enumerate())
            .filter(|(_, t)| idle(t) && !t.presumed_off)
            .max_by(|a, b| a.1.idle_fraction.total_cmp(&b.1.idle_fraction))
            .map(|(b, _)| b);
        let carried_again = |t: &BearerThrow| t.working && t.presumed_off && !idle(t) && !blind(t);
        let share_misplaced = newly_idle.is_some() || m.bearers.iter().any(carried_again);
        self.presumed_off = (m.bearers.iter().enumerate())
            .map(|(b, t)| {
                t.working && ((idle(t) && (t.presumed_off || newly_idle == Some(b))) || (t.presumed_off && unseen(t)))
            })
            .collect();
        // Its estimates are kept for the trend and scatter only where the model
        // loaded the bearers as they carried.
        if m.outcome.moved() && !share_misplaced {
            self.recent.push_back(m.clone());
            if self.recent.len() > TREND_THROWS {
                self.recent.pop_front();
            }
        }
        for (b, t) in m.bearers.iter().enumerate() {
            let n = BearerNumber::at(b);
            let trend = |f: fn(&BearerThrow) -> f64| self.trend(b, f);
            if idle(t) && !t.presumed_off && newly_idle != Some(b) {
                unjudged.push(n.get());
                continue;
            }
            if !t.working || idle(t) {
                let v = if t.working { t.idle_fraction } else { 1.0 };
                found.push((
                    CauseKind::NotContributing,
                    Some(n),
                    evidence(
                        "share of the throw carrying nothing",
                        "",
                        v,
                        0.0,
                        &p.idle_fraction,
                        None,
                    ),
                    format!(
                        "bearer {n} not contributing{}",
                        if t.working { "" } else { ": drive tripped" }
                    ),
                    v,
                ));
                unjudged.push(n.get());
                continue; // its estimates say nothing about its condition this throw
            }
            if t.missing_fraction > p.missing_fraction[0] {
                found.push((
                    CauseKind::TelemetryMissing,
                    Some(n),
                    evidence(
                        "share of the throw without samples",
                        "",
                        t.missing_fraction,
                        0.0,
                        &p.missing_fraction,
                        None,
                    ),
                    format!(
                        "telemetry from bearer {n} missing for {:.0}% of the throw",
                        100.0 * t.missing_fraction
                    ),
                    t.missing_fraction,
                ));
                unjudged.push(n.get());
                continue;
            }
            if !m.outcome.moved() || share_misplaced {
                unjudged.push(n.get());
                continue;
            }
            // Friction against what the bearer's law expects at this temperature;
            // the threshold widened by that expectation's own uncertainty (2 σ).
            let (expected, sigma) = self
                .laws
                .get(b)
                .map_or((base.friction[b], 0.0), |l| l.expected(t.gear_temperature_c));
            let ratio = t.friction_factor / expected;
            let widen = (2.0 * sigma).exp();
            let thresholds = p.friction_ratio.map(|r| r * widen);
            // Only a clean throw near what the law expects teaches it (a fault's
            // rise is not learnt away; a slow one inside this band partly is).
            if clean && ratio.ln().abs() < 0.5 * p.friction_ratio[0].ln() {
                learn_law.push((b, t.friction_factor, t.gear_temperature_c));
            }
            found.push((
                CauseKind::FrictionRise,
                Some(n),
                evidence(
                    "friction / expected at this temperature",
                    "x",
                    ratio,
                    1.0,
                    &thresholds,
                    trend(|t| t.friction_factor),
                ),
                format!(
                    "friction {ratio:.2}x baseline on bearer {n} (at {:.0} °C)",
                    t.gear_temperature_c
                ),
                ratio,
            ));
            let ratio = t.load_factor / base.load[b];
            found.push((
                CauseKind::RailLoadRise,
                Some(n),
                evidence(
                    "rail load / baseline",
                    "x",
                    ratio,
                    1.0,
                    &p.load_ratio,
                    trend(|t| t.load_factor),
                ),
                format!("rail load {ratio:.2}x baseline on bearer {n} (stiffened rail or slide chairs)"),
                ratio,
            ));
            let rise = t.resistance_factor / base.resistance[b] - 1.0;
            found.push((
                CauseKind::ResistanceRise,
                Some(n),
                evidence(
                    "winding resistance rise at 20 °C",
                    "",
                    rise,
                    0.0,
                    &p.resistance_rise,
                    trend(|t| t.resistance_factor),
                ),
                format!("winding resistance +{:.0}% on bearer {n}", 100.0 * rise),
                rise,
            ));
            if let (Some(lost), Some(lost0)) = (t.flank_gap_m, base.flank_gap_m[b][m.direction.index()]) {
                let rise = lost - lost0;
                found.push((
                    CauseKind::BacklashGrowth,
                    Some(n),
                    evidence(
                        "flank gap (backlash and compliance) rise",
                        "m",
                        rise,
                        0.0,
                        &p.backlash_rise_m,
                        None,
                    ),
                    format!("backlash +{:.1} mm on bearer {n}", rise * 1e3),
                    rise,
                ));
            }
            if let Some((peak, at)) = t.excess_peak {
                let excess = peak - base.excess_floor_nm[b];
                found.push((
                    CauseKind::Obstruction,
                    Some(n),
                    evidence(
                        "excess cam torque over the healthy floor",
                        "N·m",
                        excess,
                        0.0,
                        &p.obstruction_nm,
                        None,
                    ),
                    format!(
                        "obstruction near {:.0} degrees of cam travel on bearer {n} ({:.0} N·m)",
                        at.to_degrees(),
                        peak
                    ),
                    excess,
                ));
            }
        }
        let fall = 1.0 - m.supply_v / base.supply_v;
        let seen_bearers = m.bearers.iter().filter(|t| t.missing_fraction < 1.0).count();
        if m.outcome == ThrowOutcome::DidNotMove && found.is_empty() {
            found.push((
                CauseKind::ThrowFailed,
                None,
                evidence("cam travel of a commanded throw", "rad", 0.0, PI_RAD, &[0.5, 0.5], None),
                format!(
                    "throw commanded {} did not move",
                    match m.direction {
                        ThrowDirection::NormalToReverse => "to reverse",
                        ThrowDirection::ReverseToNormal => "to normal",
                    }
                ),
                1.0,
            ));
        }
        if !(m.supply_v > 0.0 && seen_bearers > 0) {
            unjudged.push(0);
        } else {
            found.push((
                CauseKind::SupplySag,
                None,
                evidence("supply voltage fall from baseline", "", fall, 0.0, &p.supply_fall, None),
                format!(
                    "supply {:.0} V, {:.0}% below baseline {:.0} V",
                    m.supply_v,
                    100.0 * fall,
                    base.supply_v
                ),
                fall,
            ));
        }

        // Causes of what this throw could not judge stand as they were, and a
        // bearer presumed off that it did not show stays named so.
        let unseen_off = |bearer: u8| {
            bearer > 0
                && self.presumed_off(usize::from(bearer) - 1)
                && m.bearers.get(usize::from(bearer) - 1).is_some_and(unseen)
        };
        // (Unless this throw names it afresh, idle where it was seen.)
        let carried = |kind: CauseKind, bearer: u8| {
            (!seen_directly(kind) && unjudged.contains(&bearer))
                || (kind == CauseKind::NotContributing
                    && unseen_off(bearer)
                    && !m.bearers.get(usize::from(bearer) - 1).is_some_and(idle))
        };
        let mut causes: Vec<Cause> = self
            .throw_causes
            .iter()
            .filter(|c| carried(c.kind, c.bearer.map_or(0, u8::from)))
            .cloned()
            .collect();
        let mut still: Vec<Run> = self
            .beyond
            .iter()
            .filter(|r| carried(r.kind, r.bearer))
            .copied()
            .collect();
        for (kind, bearer, mut ev, message, value) in found {
            let key = bearer.map_or(0, u8::from);
            if value <= ev.threshold {
                continue;
            }
            let run = self
                .beyond
                .iter()
                .find(|r| r.kind == kind && r.bearer == key)
                .map_or(0, |r| r.throws)
                + 1;
            still.push(Run {
                kind,
                bearer: key,
                throws: run,
            });
            // Failures seen directly need no confirmation.
            if run < p.confirm_throws && !seen_directly(kind) {
                continue;
            }
            ev.throws_beyond = run;
            // A threshold widened by the twin's own uncertainty widens its fault level alike.
            let [degraded, fault] = threshold_pair(kind, &p);
            let fault = fault * if degraded != 0.0 { ev.threshold / degraded } else { 1.0 };
            let severity = if value > fault { Status::Fault } else { Status::Degraded };
            let margin = (value - ev.threshold) / (fault - ev.threshold).abs().max(1e-12);
            let confidence = (1.0 - (-2.0 * margin.max(0.0) - 0.3 * f64::from(run)).exp()).clamp(0.0, 0.99);
            causes.push(Cause {
                kind,
                bearer,
                severity,
                message,
                evidence: ev,
                confidence,
            });
        }
        self.beyond = still;
        self.throw_causes = causes;
        for (b, f, t) in learn_law {
            self.law(b).observe(f, t);
        }
        !share_misplaced
    }

    /// How far bearer `b`'s estimates moved from throw to throw over the recent
    /// judged throws, about their trend (wear is not scatter): the sample σ of
    /// the residuals of a straight-line fit over those seen from their start
    /// with the bearer working, carrying and seen (below the degraded idle and
    /// missing thresholds), at their places among the recent throws; none with
    /// fewer than `SCATTER_THROWS` of them. What
    /// one throw's estimate is worth, beside the filter's σ (which the
    /// throw-to-throw moves can exceed several times: errors correlated within a
    /// throw average down in the filter, not across throws).
    pub fn scatter(&self, b: usize) -> Option<FoundSigma> {
        let p = &self.params;
        let clean: Vec<(f64, &BearerThrow)> = (self.recent.iter().enumerate())
            .filter(|(_, m)| m.from_start)
            .filter_map(|(i, m)| m.bearers.get(b).map(|t| (i as f64, t)))
            .filter(|(_, t)| {
                t.working && t.idle_fraction < p.idle_fraction[0] && t.missing_fraction < p.missing_fraction[0]
            })
            .collect();
        if clean.len() < SCATTER_THROWS {
            return None;
        }
        let sigma = |f: fn(&BearerThrow) -> f64| {
            let points: Vec<(f64, f64)> = clean.iter().map(|&(x, t)| (x, f(t))).collect();
            let (xm, ym, slope) = line(&points);
            let ss: f64 = (points.iter()).map(|(x, y)| (y - ym - slope * (x - xm)).powi(2)).sum();
            (ss / (points.len() as f64 - 2.0)).sqrt()
        };
        Some(FoundSigma {
            friction_factor: sigma(|t| t.friction_factor),
            resistance_factor: sigma(|t| t.resistance_factor),
            motor_constant_factor: sigma(|t| t.motor_constant_factor),
            load_factor: sigma(|t| t.load_factor),
        })
    }

    /// Least-squares slope of a bearer's quantity over the recent throws.
    fn trend(&self, b: usize, f: fn(&BearerThrow) -> f64) -> Option<f64> {
        let points: Vec<(f64, f64)> = (self.recent.iter().filter_map(|m| m.bearers.get(b)).map(f).enumerate())
            .map(|(i, y)| (i as f64, y))
            .collect();
        (points.len() >= 3).then(|| line(&points).2)
    }
}

/// The least-squares straight line through `points` (at least two distinct
/// x): the means of x and y, and the slope.
fn line(points: &[(f64, f64)]) -> (f64, f64, f64) {
    let n = points.len() as f64;
    let xm = points.iter().map(|p| p.0).sum::<f64>() / n;
    let ym = points.iter().map(|p| p.1).sum::<f64>() / n;
    let (sxy, sxx) = (points.iter()).fold((0.0, 0.0), |(a, d), (x, y)| {
        let dx = x - xm;
        (a + dx * (y - ym), d + dx * dx)
    });
    (xm, ym, sxy / sxx)
}

fn threshold_pair(kind: CauseKind, p: &HealthParams) -> [f64; 2] {
    match kind {
        CauseKind::FrictionRise => p.friction_ratio,
        CauseKind::RailLoadRise => p.load_ratio,
        CauseKind::BacklashGrowth => p.backlash_rise_m,
        CauseKind::ResistanceRise => p.resistance_rise,
        CauseKind::Obstruction => p.obstruction_nm,
        CauseKind::NotContributing => p.idle_fraction,
        CauseKind::SupplySag => p.supply_fall,
        CauseKind::TelemetryMissing => p.missing_fraction,
        CauseKind::CurrentSensorStuck
        | CauseKind::SpeedSensorStuck
        | CauseKind::PositionSensorStuck
        | CauseKind::ThrowFailed => [0.5, 0.5],
    }
}

fn evidence(
    quantity: &str,
    unit: &str,
    value: f64,
    baseline: f64,
    thresholds: &[f64; 2],
    trend: Option<f64>,
) -> Evidence {
    Evidence {
        quantity: quantity.into(),
        unit: unit.into(),
        value,
        baseline,
        threshold: thresholds[0],
        trend_per_throw: trend,
        throws_beyond: 0,
    }
}

fn learn(throws: &[ThrowMetrics]) -> Baseline {
    let n = throws.first().map_or(0, |t| t.bearers.len());
    let mean = |f: &dyn Fn(&BearerThrow) -> Option<f64>, b: usize| {
        let v: Vec<f64> = throws.iter().filter_map(|t| t.bearers.get(b)).filter_map(f).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let lost = |b: usize, d: usize| {
        let v: Vec<f64> = throws
            .iter()
            .filter(|t| t.direction.index() == d)
            .filter_map(|t| t.bearers.get(b)?.flank_gap_m)
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    Baseline {
        friction: (0..n)
            .map(|b| mean(&|t| Some(t.friction_factor), b).unwrap_or(1.0))
            .collect(),
        load: (0..n)
            .map(|b| mean(&|t| Some(t.load_factor), b).unwrap_or(1.0))
            .collect(),
        resistance: (0..n)
            .map(|b| mean(&|t| Some(t.resistance_factor), b).unwrap_or(1.0))
            .collect(),
        flank_gap_m: (0..n).map(|b| [lost(b, 0), lost(b, 1)]).collect(),
        excess_floor_nm: (0..n)
            .map(|b| {
                throws
                    .iter()
                    .filter_map(|t| t.bearers.get(b)?.excess_peak.map(|e| e.0))
                    .fold(0.0, f64::max)
            })
            .collect(),
        supply_v: throws.iter().map(|t| t.supply_v).sum::<f64>() / throws.len().max(1) as f64,
        motor_constant: (0..n)
            .map(|b| mean(&|t| Some(t.motor_constant_factor), b).unwrap_or(1.0))
            .collect(),
        motor_constant_sigma: (0..n)
            .map(|b| spread(throws, b, |t| (t.motor_constant_factor, t.motor_constant_factor_sigma)))
            .collect(),
        resistance_sigma: (0..n)
            .map(|b| spread(throws, b, |t| (t.resistance_factor, t.resistance_factor_sigma)))
            .collect(),
        load_sigma: (0..n)
            .map(|b| spread(throws, b, |t| (t.load_factor, t.load_factor_sigma)))
            .collect(),
        current_offset_a: (0..n)
            .map(|b| mean(&|t| Some(t.current_offset_a), b).unwrap_or(0.0))
            .collect(),
    }
}

/// The uncertainty of a baseline mean: the last throw's filter σ, or the throws'
/// standard error if that is larger (the estimate still moving).
fn spread(throws: &[ThrowMetrics], b: usize, f: impl Fn(&BearerThrow) -> (f64, f64)) -> f64 {
    let v: Vec<(f64, f64)> = throws.iter().filter_map(|t| t.bearers.get(b)).map(&f).collect();
    let n = v.len() as f64;
    if v.is_empty() {
        return f64::NAN;
    }
    let mean = v.iter().map(|x| x.0).sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x.0 - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    v.last().map_or(0.0, |x| x.1).max(sd / n.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn healthy(b: usize) -> BearerThrow {
        BearerThrow {
            working: true,
            presumed_off: false,
            friction_factor: 1.0 + 0.01 * b as f64,
            load_factor: 1.0,
            resistance_factor: 1.0,
            flank_gap_m: Some(1e-3),
            excess_peak: Some((5.0, 1.0)),
            idle_fraction: 0.0,
            missing_fraction: 0.0,
            gear_temperature_c: 20.0,
            motor_constant_factor: 1.0,
            motor_constant_factor_sigma: 0.001,
            resistance_factor_sigma: 0.001,
            load_factor_sigma: 0.001,
            current_offset_a: 0.0,
        }
    }

    fn throw(bearers: Vec<BearerThrow>, outcome: ThrowOutcome) -> ThrowMetrics {
        ThrowMetrics {
            direction: ThrowDirection::NormalToReverse,
            outcome,
            from_start: true,
            supply_v: 110.0,
            bearers,
        }
    }

    fn learnt(bearers: usize) -> Monitor {
        let mut m = Monitor::new(HealthParams::default(), vec![0.0; 3]);
        for _ in 0..7 {
            m.on_throw(throw((0..bearers).map(healthy).collect(), ThrowOutcome::Locked));
        }
        assert!(m.baseline.is_some());
        m
    }

    /// The scatter is the residuals' σ about the trend: none for a steady
    /// trend, the alternation's for one that alternates, none before four.
    #[test]
    fn the_scatter_is_about_the_trend() {
        let mut m = learnt(2);
        for i in 0..8 {
            let mut b = [healthy(0), healthy(1)];
            b[0].friction_factor = 1.0 + 0.01 * f64::from(i);
            b[1].friction_factor = 1.0 + if i % 2 == 0 { 0.05 } else { -0.05 };
            m.on_throw(throw(b.to_vec(), ThrowOutcome::Locked));
            if i < 3 {
                assert_eq!(m.scatter(0), None, "{i}");
            }
        }
        let (s0, s1) = (m.scatter(0).expect("8 throws"), m.scatter(1).expect("8 throws"));
        assert!(s0.friction_factor < 1e-12, "a steady rise is wear, not scatter: {s0:?}");
        assert!((s1.friction_factor / 0.05 - 1.0).abs() < 0.2, "{s1:?}");
        assert_eq!((s1.load_factor, s1.resistance_factor), (0.0, 0.0));
        // A throw the bearer sat out is left out of its fit, not the fit
        // dropped; a steady rise stays wear across the gap.
        let mut b = [healthy(0), healthy(1)];
        b[0].friction_factor = 1.08;
        b[1].working = false;
        m.on_throw(throw(b.to_vec(), ThrowOutcome::Locked));
        let s1 = m.scatter(1).expect("7 clean throws of 8");
        assert!((s1.friction_factor / 0.05 - 1.0).abs() < 0.25, "{s1:?}");
        assert!(m.scatter(0).expect("8").friction_factor < 1e-12);
    }

    /// A bearer idle where the model loaded it: the others carried its share, so
    /// their wear is not judged on that throw (what stood before stands); once the
    /// model leaves it out, it is. One the model left out that carried again
    /// makes the others' throw unjudged alike.
    #[test]
    fn the_others_are_not_judged_on_a_throw_whose_idle_bearer_the_model_loaded() {
        let worn = BearerThrow {
            friction_factor: 2.0,
            ..healthy(0)
        };
        let idle = |presumed_off| BearerThrow {
            idle_fraction: 0.9,
            presumed_off,
            ..healthy(1)
        };
        let named = |m: &Monitor| {
            (m.health(2).causes.iter())
                .map(|c| (c.kind, c.bearer.map(u8::from)))
                .collect::<Vec<_>>()
        };
        let mut m = learnt(2);
        for _ in 0..3 {
            m.on_throw(throw(vec![worn.clone(), idle(false)], ThrowOutcome::Locked));
        }
        assert_eq!(named(&m), [(CauseKind::NotContributing, Some(2))]);
        // Two idle where the model loaded them: only the idler is named.
        let mut m2 = learnt(2);
        let less_idle = BearerThrow {
            idle_fraction: 0.4,
            ..healthy(0)
        };
        m2.on_throw(throw(vec![less_idle, idle(false)], ThrowOutcome::Locked));
        assert_eq!(named(&m2), [(CauseKind::NotContributing, Some(2))]);
        for _ in 0..2 {
            m.on_throw(throw(vec![worn.clone(), idle(true)], ThrowOutcome::Locked));
        }
        let now = named(&m);
        assert!(now.contains(&(CauseKind::FrictionRise, Some(1))), "{now:?}");
        assert!(now.contains(&(CauseKind::NotContributing, Some(2))), "{now:?}");
        assert!(m.presumed_off(1) && !m.presumed_off(0));
        // Presumed off and unseen (its telemetry all but missing): still presumed,
        // named, and the others judged on the model without it.
        let unseen = BearerThrow {
            presumed_off: true,
            missing_fraction: 0.9,
            ..healthy(1)
        };
        assert!(m.on_throw(throw(vec![worn.clone(), unseen.clone()], ThrowOutcome::Locked)));
        assert!(m.presumed_off(1), "{:?}", named(&m));
        assert!(
            named(&m).contains(&(CauseKind::NotContributing, Some(2))),
            "{:?}",
            named(&m)
        );
        // Unseen in part and idle where seen: named once, afresh.
        let idle_unseen = BearerThrow {
            idle_fraction: 0.45,
            ..unseen
        };
        m.on_throw(throw(vec![worn.clone(), idle_unseen], ThrowOutcome::Locked));
        let twice = named(&m)
            .iter()
            .filter(|c| **c == (CauseKind::NotContributing, Some(2)))
            .count();
        assert_eq!(twice, 1, "{:?}", named(&m));
        assert!(m.presumed_off(1));
        // Back and carrying while the model left it out: bearer 1's cause stands,
        // the throw's estimates are not kept, bearer 2 is presumed off no more.
        let back = BearerThrow {
            presumed_off: true,
            ..healthy(1)
        };
        assert!(!m.on_throw(throw(vec![healthy(0), back], ThrowOutcome::Locked)));
        assert_eq!(named(&m), [(CauseKind::FrictionRise, Some(1))]);
        assert!(!m.presumed_off(1));
        // A drive reported tripped is named so, not presumed off: its reset,
        // reported, puts it back at once.
        let tripped = BearerThrow {
            working: false,
            ..healthy(1)
        };
        assert!(m.on_throw(throw(vec![healthy(0), tripped], ThrowOutcome::Locked)));
        assert!(
            named(&m).contains(&(CauseKind::NotContributing, Some(2))),
            "{:?}",
            named(&m)
        );
        assert!(!m.presumed_off(1));
        // Presumed off again, then a trip reported between throws: the report
        // governs at once, and its reset leaves nothing presumed.
        m.on_throw(throw(vec![healthy(0), idle(true)], ThrowOutcome::Locked));
        assert!(m.presumed_off(1));
        m.live(&[[false; 3]; 2], &[false, true]);
        m.live(&[[false; 3]; 2], &[false, false]);
        assert!(!m.presumed_off(1));
    }

    #[test]
    fn a_monitor_with_every_cause_active_round_trips_through_json() {
        let mut m = learnt(4);
        // Bearer 1 worn every way, 2 silent, 3 tripped, 4 idle (and out of the
        // model already, so the others' estimates stand); the supply sagging.
        let worn = BearerThrow {
            friction_factor: 2.0,
            load_factor: 2.0,
            resistance_factor: 1.3,
            flank_gap_m: Some(3e-3),
            excess_peak: Some((200.0, 2.0)),
            ..healthy(0)
        };
        let silent = BearerThrow {
            missing_fraction: 0.8,
            ..healthy(1)
        };
        let tripped = BearerThrow {
            working: false,
            ..healthy(2)
        };
        let idle = BearerThrow {
            idle_fraction: 0.9,
            presumed_off: true,
            ..healthy(3)
        };
        for _ in 0..2 {
            let mut t = throw(
                vec![worn.clone(), silent.clone(), tripped.clone(), idle.clone()],
                ThrowOutcome::Locked,
            );
            t.supply_v = 80.0;
            m.on_throw(t);
        }
        m.live(
            &[[true, true, true], [false; 3], [false; 3], [false; 3]],
            &[false, false, true, false],
        );
        let causes = m.health(4).causes;
        let kinds: Vec<CauseKind> = causes.iter().map(|c| c.kind).collect();
        for (i, c) in causes.iter().enumerate() {
            assert!(
                !causes[..i].iter().any(|o| o.kind == c.kind && o.bearer == c.bearer),
                "{c:?} stands twice"
            );
        }
        for k in [
            CauseKind::FrictionRise,
            CauseKind::RailLoadRise,
            CauseKind::ResistanceRise,
            CauseKind::BacklashGrowth,
            CauseKind::Obstruction,
            CauseKind::SupplySag,
            CauseKind::TelemetryMissing,
            CauseKind::NotContributing,
            CauseKind::CurrentSensorStuck,
            CauseKind::SpeedSensorStuck,
            CauseKind::PositionSensorStuck,
        ] {
            assert!(kinds.contains(&k), "{k:?} not active: {kinds:?}");
        }
        let json = serde_json::to_string(&m).expect("serialises with every cause active");
        let back: Monitor = serde_json::from_str(&json).expect("parses");
        assert_eq!(back, m);
        // A commanded throw that moves nothing, with nothing to explain it.
        let mut m = learnt(1);
        m.on_throw(throw(vec![healthy(0)], ThrowOutcome::DidNotMove));
        assert_eq!(m.health(1).causes[0].kind, CauseKind::ThrowFailed);
        let json = serde_json::to_string(&m).expect("serialises");
        assert_eq!(serde_json::from_str::<Monitor>(&json).expect("parses"), m);
    }

    #[test]
    fn a_throw_that_cannot_judge_a_bearer_keeps_its_standing_cause() {
        let mut m = learnt(2);
        let worn = BearerThrow {
            friction_factor: 2.0,
            ..healthy(0)
        };
        for _ in 0..2 {
            m.on_throw(throw(vec![worn.clone(), healthy(1)], ThrowOutcome::Locked));
        }
        assert!(m.health(2).causes.iter().any(|c| c.kind == CauseKind::FrictionRise));
        // Bearer 1's telemetry lost for most of a throw: missing, friction stands.
        let silent = BearerThrow {
            missing_fraction: 0.9,
            friction_factor: 1.0,
            ..healthy(0)
        };
        m.on_throw(throw(vec![silent, healthy(1)], ThrowOutcome::Locked));
        let kinds: Vec<CauseKind> = m.health(2).causes.iter().map(|c| c.kind).collect();
        assert!(kinds.contains(&CauseKind::FrictionRise) && kinds.contains(&CauseKind::TelemetryMissing));
        // The next complete throw is judged normally.
        m.on_throw(throw(vec![healthy(0), healthy(1)], ThrowOutcome::Locked));
        assert!(m.health(2).causes.is_empty(), "{:?}", m.health(2).causes);
        // A throw short of clean is never learnt into a baseline: incomplete, or
        // first seen mid-stroke.
        let mut m = Monitor::new(HealthParams::default(), vec![0.0; 3]);
        for _ in 0..7 {
            m.on_throw(throw(vec![healthy(0)], ThrowOutcome::Incomplete));
            m.on_throw(ThrowMetrics {
                from_start: false,
                ..throw(vec![healthy(0)], ThrowOutcome::Locked)
            });
        }
        assert!(m.baseline.is_none());
    }
}
