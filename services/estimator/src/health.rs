//! Health of a switch and its bearers: each throw's estimates against baselines
//! learnt from the switch's own first healthy throws, with named causes, the
//! evidence behind each, and a confidence.
//!
//! Thresholds are assumptions, not from the paper; each is set from what the
//! estimates scatter by on healthy throws (measured by `repoint evaluate`) and
//! from what a maintainer would act on. A cause is raised only after
//! `confirm_throws` throws in a row beyond its threshold, so one odd throw is not
//! an alarm; a cause seen live (a stuck sensor) is raised at once.

use std::collections::{BTreeMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::bearer::{Channel, ThrowDirection};

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Ok,
    Degraded,
    Fault,
}

pub type Severity = Status;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CauseKind {
    FrictionRise,
    RailLoadRise,
    BacklashGrowth,
    ResistanceRise,
    Obstruction,
    NotContributing,
    SupplySag,
    TelemetryMissing,
    CurrentSensorStuck,
    SpeedSensorStuck,
    PositionSensorStuck,
}

impl CauseKind {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::FrictionRise => "friction_rise",
            Self::RailLoadRise => "rail_load_rise",
            Self::BacklashGrowth => "backlash_growth",
            Self::ResistanceRise => "resistance_rise",
            Self::Obstruction => "obstruction",
            Self::NotContributing => "not_contributing",
            Self::SupplySag => "supply_sag",
            Self::TelemetryMissing => "telemetry_missing",
            Self::CurrentSensorStuck => "current_sensor_stuck",
            Self::SpeedSensorStuck => "speed_sensor_stuck",
            Self::PositionSensorStuck => "position_sensor_stuck",
        }
    }

    fn stuck(c: Channel) -> Self {
        match c {
            Channel::Current => Self::CurrentSensorStuck,
            Channel::MotorSpeed => Self::SpeedSensorStuck,
            Channel::CamAngle => Self::PositionSensorStuck,
        }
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
    /// Bearer from 1; none for the whole switch.
    pub bearer: Option<u8>,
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
    pub working: bool,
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
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThrowMetrics {
    pub direction: ThrowDirection,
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
}

/// Recent throws kept for trends.
const TREND_THROWS: usize = 8;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Monitor {
    pub params: HealthParams,
    seen: u32,
    learning: Vec<ThrowMetrics>,
    baseline: Option<Baseline>,
    recent: VecDeque<ThrowMetrics>,
    /// Throws in a row beyond a threshold, per (cause, bearer).
    beyond: BTreeMap<(CauseKind, u8), u32>,
    throw_causes: Vec<Cause>,
    live_causes: Vec<Cause>,
    judged: u64,
}

impl Monitor {
    pub fn new(params: HealthParams) -> Self {
        Self {
            params,
            seen: 0,
            learning: Vec::new(),
            baseline: None,
            recent: VecDeque::new(),
            beyond: BTreeMap::new(),
            throw_causes: Vec::new(),
            live_causes: Vec::new(),
            judged: 0,
        }
    }

    /// Maintenance was recorded: learn the baseline again from the next throws.
    pub fn maintenance(&mut self) {
        *self = Self::new(self.params.clone());
    }

    /// Health of a switch of `bearers` bearers.
    pub fn health(&self, bearers: usize) -> Health {
        let mut causes: Vec<Cause> = self.live_causes.iter().chain(&self.throw_causes).cloned().collect();
        causes.sort_by(|a, b| b.severity.cmp(&a.severity).then(a.bearer.cmp(&b.bearer)));
        Health {
            status: causes.iter().map(|c| c.severity).max().unwrap_or(Status::Ok),
            bearers: (1..=bearers)
                .map(|b| {
                    causes
                        .iter()
                        .filter(|c| c.bearer.is_some_and(|n| usize::from(n) == b))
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

    /// Live evidence: which channels of which bearers are stuck now.
    pub fn live(&mut self, stuck: &[[bool; 3]]) {
        self.live_causes.clear();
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
                        kind: CauseKind::stuck(c),
                        bearer: Some(b as u8 + 1),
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

    /// Judge a finished throw (or learn it into the baseline).
    pub fn on_throw(&mut self, m: ThrowMetrics) {
        self.seen += 1;
        if self.seen <= self.params.baseline_skip {
            return;
        }
        let Some(base) = &self.baseline else {
            self.learning.push(m);
            if self.learning.len() as u32 >= self.params.baseline_throws {
                self.baseline = Some(learn(&self.learning));
                self.learning.clear();
            }
            return;
        };
        let base = base.clone();
        self.judged += 1;
        self.recent.push_back(m.clone());
        if self.recent.len() > TREND_THROWS {
            self.recent.pop_front();
        }
        let p = self.params.clone();
        let mut found: Vec<(CauseKind, Option<u8>, Evidence, String, f64)> = Vec::new();
        for (b, t) in m.bearers.iter().enumerate() {
            let n = b as u8 + 1;
            let trend = |f: fn(&BearerThrow) -> f64| self.trend(b, f);
            if !t.working || t.idle_fraction > p.idle_fraction[0] {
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
                continue;
            }
            let ratio = t.friction_factor / base.friction[b];
            found.push((
                CauseKind::FrictionRise,
                Some(n),
                evidence(
                    "friction / baseline",
                    "x",
                    ratio,
                    1.0,
                    &p.friction_ratio,
                    trend(|t| t.friction_factor),
                ),
                format!("friction {ratio:.2}x baseline on bearer {n}"),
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
            if let (Some(lost), Some(lost0)) = (t.flank_gap_m, base.flank_gap_m[b][dir_index(m.direction)]) {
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

        let mut causes = Vec::new();
        let mut still: BTreeMap<(CauseKind, u8), u32> = BTreeMap::new();
        for (kind, bearer, mut ev, message, value) in found {
            let key = (kind, bearer.unwrap_or(0));
            if value <= ev.threshold {
                continue;
            }
            let run = self.beyond.get(&key).copied().unwrap_or(0) + 1;
            still.insert(key, run);
            // Failures seen directly need no confirmation.
            let immediate = matches!(kind, CauseKind::NotContributing | CauseKind::TelemetryMissing);
            if run < p.confirm_throws && !immediate {
                continue;
            }
            ev.throws_beyond = run;
            let fault = threshold_pair(kind, &p)[1];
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
    }

    /// Least-squares slope of a bearer's quantity over the recent throws.
    fn trend(&self, b: usize, f: fn(&BearerThrow) -> f64) -> Option<f64> {
        let ys: Vec<f64> = self.recent.iter().filter_map(|m| m.bearers.get(b)).map(f).collect();
        if ys.len() < 3 {
            return None;
        }
        let n = ys.len() as f64;
        let xm = (n - 1.0) / 2.0;
        let ym = ys.iter().sum::<f64>() / n;
        let (num, den) = ys.iter().enumerate().fold((0.0, 0.0), |(a, d), (i, y)| {
            let dx = i as f64 - xm;
            (a + dx * (y - ym), d + dx * dx)
        });
        Some(num / den)
    }
}

fn dir_index(d: ThrowDirection) -> usize {
    match d {
        ThrowDirection::NormalToReverse => 0,
        ThrowDirection::ReverseToNormal => 1,
    }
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
        CauseKind::CurrentSensorStuck | CauseKind::SpeedSensorStuck | CauseKind::PositionSensorStuck => [0.5, 0.5],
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
            .filter(|t| dir_index(t.direction) == d)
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
    }
}
