//! `repoint evaluate PLAN.toml`: emulated switches run offline, faster than real
//! time, through fault cases and healthy runs, each feeding a twin exactly as the
//! service hosts it (estimator, health monitor); the table says for each fault
//! kind and magnitude how many throws it took to name it, whether the cause and
//! bearer were right, and how many healthy throws raised anything.

use std::time::Instant;

use anyhow::Context;
use repoint_emulator::EmulatedSwitch;
use repoint_emulator::fleet::OFFLINE_EPOCH_NS;
use repoint_emulator::scenario::{Fault, FaultKind};
use repoint_emulator::sensors::{Channel, SensorParams};
use repoint_emulator::switch::Output;
use repoint_estimator::health::HealthParams;
use repoint_estimator::{CauseKind, EstimatorParams, Health};
use repoint_plant::Switch;
use repoint_twin::twin::{Twin, TwinOutput};
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    #[serde(default = "default_preset")]
    pub preset: String,
    #[serde(default = "default_interval")]
    pub throw_interval_s: f64,
    #[serde(default)]
    pub seed: u64,
    pub healthy: Healthy,
    #[serde(rename = "case")]
    pub cases: Vec<Case>,
}

fn default_preset() -> String {
    "case-study-mainline".into()
}

fn default_interval() -> f64 {
    2.5
}

/// Healthy switches: each its own ambient temperature and nominal supply (cycled
/// from the lists), the supply varying from throw to throw.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Healthy {
    pub switches: usize,
    pub throws: u32,
    pub ambient_c: Vec<f64>,
    pub supply_v: Vec<f64>,
    #[serde(default)]
    pub supply_jitter_v: f64,
}

/// One fault kind, run once per magnitude on a fresh switch.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    pub kind: FaultKind,
    #[serde(default)]
    pub bearer: Option<u8>,
    pub magnitudes: Vec<f64>,
    pub start_throw: u32,
    #[serde(default)]
    pub ramp_throws: u32,
    /// Throws run in all.
    pub throws: u32,
    #[serde(default)]
    pub at_deg: Option<f64>,
    #[serde(default)]
    pub width_deg: Option<f64>,
    #[serde(default)]
    pub duration_s: Option<f64>,
    #[serde(default)]
    pub channel: Option<Channel>,
    #[serde(default = "default_ambient")]
    pub ambient_c: f64,
    #[serde(default = "default_supply")]
    pub supply_v: f64,
}

fn default_ambient() -> f64 {
    20.0
}

fn default_supply() -> f64 {
    110.0
}

/// What one fault case at one magnitude gave.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub kind: FaultKind,
    pub magnitude: f64,
    pub bearer: Option<u8>,
    /// Throws at the full magnitude (finished or under way) when the right cause
    /// was first named: 1 on the first such throw; 0 or less while still ramping.
    pub detected_after: Option<i64>,
    /// The cause it was named as, when first named.
    pub named: Option<String>,
    /// A different cause named before the right one, if any.
    pub wrong: Option<String>,
}

#[derive(Debug, Clone, Default)]
pub struct Report {
    pub outcomes: Vec<Outcome>,
    pub healthy_throws: u64,
    /// Healthy throws after which any cause stood, and the distinct messages.
    pub false_alarm_throws: u64,
    pub false_alarms: Vec<String>,
    pub simulated_s: f64,
    pub wall_s: f64,
}

/// The cause a fault kind should be named as.
fn expected(kind: FaultKind, channel: Option<Channel>) -> CauseKind {
    match kind {
        FaultKind::FrictionRise => CauseKind::FrictionRise,
        FaultKind::BacklashGrowth => CauseKind::BacklashGrowth,
        FaultKind::BearerFailure => CauseKind::NotContributing,
        FaultKind::Obstruction => CauseKind::Obstruction,
        FaultKind::ResistanceRise => CauseKind::ResistanceRise,
        FaultKind::SupplySag => CauseKind::SupplySag,
        FaultKind::SensorDropout => CauseKind::TelemetryMissing,
        FaultKind::SensorStuck => match channel.unwrap_or(Channel::CamAngle) {
            Channel::Current => CauseKind::CurrentSensorStuck,
            Channel::MotorSpeed => CauseKind::SpeedSensorStuck,
            Channel::CamAngle => CauseKind::PositionSensorStuck,
        },
    }
}

/// Run one emulated switch through `throws` throws, feeding its twin; `check` sees
/// the twin's health after every batch with the number of throws judged or under
/// way so far.
/// Where an emulated switch runs: ambient, nominal supply and its throw-to-throw
/// variation.
#[derive(Debug, Clone, Copy)]
struct Site {
    ambient_c: f64,
    supply_v: f64,
    jitter_v: f64,
}

fn run_switch(
    plan: &Plan,
    site: Site,
    faults: Vec<Fault>,
    throws: u32,
    seed: u64,
    mut check: impl FnMut(u32, &Health),
) -> anyhow::Result<f64> {
    let mut params = repoint_plant::presets::preset(&plan.preset)?.params;
    params.ambient_temperature_c = site.ambient_c;
    params.drive.supply_voltage_v = site.supply_v;
    let sw = Switch::new(params)?;
    let rate_hz = 1000.0;
    let mut em = EmulatedSwitch::new(
        "site-1".into(),
        "sw-001".into(),
        sw.clone(),
        rate_hz,
        10,
        SensorParams::default(),
        faults,
        seed,
        plan.throw_interval_s,
        0.5,
        OFFLINE_EPOCH_NS,
    )?;
    em.set_supply_jitter_v(site.jitter_v);
    let sync = (&EstimatorParams::default(), &HealthParams::default());
    let mut twin = Twin::new("site-1", "sw-001", 0, sw, rate_hz, sync)?;
    let (mut out, mut tout) = (Output::default(), TwinOutput::default());
    let max_steps = ((f64::from(throws) + 1.0) * plan.throw_interval_s * rate_hz) as u64;
    let mut judged = 0;
    let mut steps = 0;
    while judged < throws && steps < max_steps {
        em.step(&mut out)?;
        steps += 1;
        for ev in &out.events {
            twin.event(ev);
        }
        for b in &out.batches {
            twin.ingest(b, &mut tout);
            judged += tout.throws.len() as u32;
            tout.rows.clear();
            tout.throws.clear();
            check(judged + u32::from(twin.in_throw()), &twin.health());
        }
        out.clear();
    }
    Ok(steps as f64 / rate_hz)
}

/// The case's fault at `magnitude`; for sensor faults the magnitude is how long,
/// s, unless `duration_s` fixes it.
fn fault(case: &Case, magnitude: f64) -> Fault {
    let sensor = matches!(case.kind, FaultKind::SensorDropout | FaultKind::SensorStuck);
    Fault {
        switch: "sw-001".into(),
        bearer: case.bearer,
        kind: case.kind,
        start_throw: case.start_throw,
        ramp_throws: case.ramp_throws,
        magnitude,
        at_deg: case.at_deg,
        width_deg: case.width_deg,
        duration_s: case.duration_s.or(sensor.then_some(magnitude)),
        channel: case.channel,
    }
}

fn run_case(plan: &Plan, case: &Case, magnitude: f64, seed: u64) -> anyhow::Result<(Outcome, f64)> {
    let want = expected(case.kind, case.channel);
    // The throw of index `start + ramp − 1` (0-based) is the first at full
    // magnitude: the `start + ramp`-th throw seen.
    let full = i64::from(case.start_throw + case.ramp_throws.max(1));
    let mut outcome = Outcome {
        kind: case.kind,
        magnitude,
        bearer: case.bearer,
        detected_after: None,
        named: None,
        wrong: None,
    };
    let site = Site {
        ambient_c: case.ambient_c,
        supply_v: case.supply_v,
        jitter_v: 0.0,
    };
    let sim_s = run_switch(
        plan,
        site,
        vec![fault(case, magnitude)],
        case.throws,
        seed,
        |judged, h| {
            if outcome.detected_after.is_some() {
                return;
            }
            for c in &h.causes {
                if c.kind == want && c.bearer == case.bearer {
                    outcome.detected_after = Some(i64::from(judged) - full + 1);
                    outcome.named = Some(c.message.clone());
                    return;
                }
            }
            if outcome.wrong.is_none() {
                outcome.wrong = h.causes.first().map(|c| c.message.clone());
            }
        },
    )?;
    Ok((outcome, sim_s))
}

/// What one run gave: a fault case's outcome, or a healthy switch's counts.
#[derive(Default)]
struct RunResult {
    outcome: Option<Outcome>,
    healthy_throws: u64,
    alarmed_throws: u64,
    alarms: Vec<String>,
    simulated_s: f64,
}

pub fn evaluate(plan: &Plan) -> anyhow::Result<Report> {
    let began = Instant::now();
    let mut jobs: Vec<Job<'_, anyhow::Result<RunResult>>> = Vec::new();
    for (i, case) in plan.cases.iter().enumerate() {
        for (k, &m) in case.magnitudes.iter().enumerate() {
            let seed = plan.seed.wrapping_add(1000 + 10 * i as u64 + k as u64);
            jobs.push(Box::new(move || {
                let (o, s) = run_case(plan, case, m, seed)?;
                Ok(RunResult {
                    outcome: Some(o),
                    simulated_s: s,
                    ..RunResult::default()
                })
            }));
        }
    }
    let h = &plan.healthy;
    for i in 0..h.switches {
        let ambient = h.ambient_c[i % h.ambient_c.len().max(1)];
        let supply = h.supply_v[i % h.supply_v.len().max(1)];
        let seed = plan.seed.wrapping_add(i as u64);
        jobs.push(Box::new(move || {
            let mut seen: Vec<String> = Vec::new();
            let (mut alarmed, mut last_judged) = (0u64, 0u32);
            let baseline = HealthParams::default();
            let learning = baseline.baseline_skip + baseline.baseline_throws;
            let site = Site {
                ambient_c: ambient,
                supply_v: supply,
                jitter_v: h.supply_jitter_v,
            };
            let s = run_switch(plan, site, vec![], h.throws, seed, |judged, health| {
                if judged > last_judged {
                    last_judged = judged;
                    if !health.causes.is_empty() {
                        alarmed += 1;
                    }
                }
                for c in &health.causes {
                    let m = format!("{} (ambient {ambient} °C, supply {supply} V)", c.message);
                    if !seen.contains(&m) {
                        seen.push(m);
                    }
                }
            })?;
            Ok(RunResult {
                outcome: None,
                healthy_throws: u64::from(h.throws.saturating_sub(learning)),
                alarmed_throws: alarmed,
                alarms: seen,
                simulated_s: s,
            })
        }));
    }
    let results = run_parallel(jobs);
    let mut report = Report::default();
    for r in results {
        let r = r?;
        report.outcomes.extend(r.outcome);
        report.healthy_throws += r.healthy_throws;
        report.false_alarm_throws += r.alarmed_throws;
        report.false_alarms.extend(r.alarms);
        report.simulated_s += r.simulated_s;
    }
    report.wall_s = began.elapsed().as_secs_f64();
    Ok(report)
}

type Job<'a, T> = Box<dyn FnOnce() -> T + Send + 'a>;

/// Run the jobs on every core, results in job order.
fn run_parallel<T: Send>(jobs: Vec<Job<'_, T>>) -> Vec<T> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let n = jobs.len();
    let queue = std::sync::Mutex::new(jobs.into_iter().enumerate().collect::<Vec<_>>());
    let results = std::sync::Mutex::new((0..n).map(|_| None).collect::<Vec<Option<T>>>());
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                loop {
                    let Some((i, job)) = queue.lock().map_or(None, |mut q| q.pop()) else {
                        return;
                    };
                    let r = job();
                    if let Ok(mut all) = results.lock() {
                        all[i] = Some(r);
                    }
                }
            });
        }
    });
    results
        .into_inner()
        .map(|v| v.into_iter().flatten().collect())
        .unwrap_or_default()
}

impl Report {
    /// The Markdown table for the README.
    pub fn table(&self) -> String {
        let mut t = String::from(
            "| fault | bearer | magnitude | throws to name it (at full magnitude) | named as | right cause and bearer |\n|---|---|---|---|---|---|\n",
        );
        for o in &self.outcomes {
            let after = match o.detected_after {
                Some(n) if n <= 0 => "during the ramp".to_string(),
                Some(n) => n.to_string(),
                None => "not named".into(),
            };
            let right = match (&o.detected_after, &o.wrong) {
                (Some(_), None) => "yes".to_string(),
                (Some(_), Some(w)) => format!("yes, after \"{w}\""),
                (None, Some(w)) => format!("no: \"{w}\""),
                (None, None) => "no".into(),
            };
            t.push_str(&format!(
                "| {} | {} | {} | {after} | {} | {right} |\n",
                serde_json::to_value(o.kind)
                    .ok()
                    .and_then(|v| v.as_str().map(String::from))
                    .unwrap_or_default(),
                o.bearer.map_or("-".into(), |b| b.to_string()),
                o.magnitude,
                o.named.as_deref().unwrap_or("-"),
            ));
        }
        t.push_str(&format!(
            "\nHealthy: {} throws judged (after baselines), {} with any cause standing{}.\n",
            self.healthy_throws,
            self.false_alarm_throws,
            if self.false_alarms.is_empty() {
                String::new()
            } else {
                format!(": {}", self.false_alarms.join("; "))
            }
        ));
        t.push_str(&format!(
            "{:.0} s of switch time in {:.1} s ({:.0}x real time).\n",
            self.simulated_s,
            self.wall_s,
            self.simulated_s / self.wall_s.max(1e-9)
        ));
        t
    }

    /// The targets: every fault kind named rightly within 5 throws at its largest
    /// magnitude, and no healthy throw with a cause.
    pub fn meets_targets(&self) -> bool {
        let mut kinds: Vec<FaultKind> = self.outcomes.iter().map(|o| o.kind).collect();
        kinds.dedup();
        let largest_ok = kinds.iter().all(|k| {
            self.outcomes
                .iter()
                .filter(|o| o.kind == *k)
                .max_by(|a, b| a.magnitude.total_cmp(&b.magnitude))
                .is_some_and(|o| o.detected_after.is_some_and(|n| n <= 5) && o.wrong.is_none())
        });
        largest_ok && self.false_alarm_throws == 0 && self.false_alarms.is_empty()
    }
}

pub fn load(path: &std::path::Path) -> anyhow::Result<Plan> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let plan: Plan = toml::from_str(&text).with_context(|| format!("{}", path.display()))?;
    anyhow::ensure!(
        !plan.healthy.ambient_c.is_empty() && !plan.healthy.supply_v.is_empty(),
        "healthy.ambient_c and healthy.supply_v need at least one value each"
    );
    Ok(plan)
}
