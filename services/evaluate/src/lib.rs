//! `repoint evaluate PLAN.toml`: emulated switches run offline, faster than real
//! time, through fault cases and healthy runs, each feeding a twin exactly as the
//! service hosts it (`repoint-twin-core`), over a network that may lose, delay,
//! reorder and repeat batches, with twin restarts from checkpoints. The report
//! says for each case how many throws it took to name the fault, whether cause and
//! bearer were right, and every wrong cause named during the case; and how many
//! healthy throws raised anything.

use std::collections::VecDeque;
use std::time::Instant;

use anyhow::{Context, bail, ensure};
use repoint_api::TelemetryBatch;
use repoint_emulator::EmulatedSwitch;
use repoint_emulator::fleet::OFFLINE_EPOCH_NS;
use repoint_emulator::rng::Rng;
use repoint_emulator::scenario::{Fault, FaultKind};
use repoint_emulator::sensors::{Channel, SensorParams};
use repoint_emulator::switch::Output;
use repoint_estimator::{CauseKind, Health};
use repoint_plant::Switch;
use repoint_twin_core::{Twin, TwinConfig, TwinOutput};
use serde::{Deserialize, Serialize};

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
    #[serde(rename = "case", default)]
    pub cases: Vec<Case>,
}

fn default_preset() -> String {
    "case-study-mainline".into()
}

fn default_interval() -> f64 {
    2.5
}

/// What the network and the service do to a switch's telemetry on its way to the
/// twin. Every fraction is per batch, drawn from the case's seeded generator.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Network {
    /// Batches lost at random.
    pub batch_loss: f64,
    /// Every `burst_every_s` of switch time, `burst_s` of the telemetry of
    /// `burst_bearers` (all when empty) is lost.
    pub burst_every_s: f64,
    pub burst_s: f64,
    pub burst_bearers: Vec<u8>,
    /// Batches held back by `reorder_batches` batches (arriving out of order).
    pub reorder: f64,
    pub reorder_batches: usize,
    /// Batches delivered twice.
    pub duplicate: f64,
}

impl Network {
    fn impaired(&self) -> bool {
        self.batch_loss > 0.0 || self.burst_s > 0.0 || self.reorder > 0.0 || self.duplicate > 0.0
    }

    fn validate(&self, at: &str, bearers: usize) -> anyhow::Result<()> {
        for (k, v) in [
            ("batch_loss", self.batch_loss),
            ("reorder", self.reorder),
            ("duplicate", self.duplicate),
        ] {
            ensure!((0.0..=1.0).contains(&v), "`{at}.network.{k}`: must be 0 to 1, got {v}");
        }
        for (k, v) in [("burst_every_s", self.burst_every_s), ("burst_s", self.burst_s)] {
            ensure!(v.is_finite() && v >= 0.0, "`{at}.network.{k}`: must be >= 0 s, got {v}");
        }
        ensure!(
            self.burst_s == 0.0 || self.burst_every_s > self.burst_s,
            "`{at}.network.burst_every_s`: must exceed burst_s ({} s), got {}",
            self.burst_s,
            self.burst_every_s
        );
        ensure!(
            self.reorder_batches <= 1000,
            "`{at}.network.reorder_batches`: at most 1000, got {}",
            self.reorder_batches
        );
        for &b in &self.burst_bearers {
            ensure!(
                (1..=bearers).contains(&usize::from(b)),
                "`{at}.network.burst_bearers`: bearer {b} does not exist (the switch has {bearers})"
            );
        }
        Ok(())
    }
}

/// Twin restarts during a run: before each listed throw the twin is checkpointed
/// and replaced by a new one restored from the checkpoint, and is down `down_s`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Restarts {
    pub before_throws: Vec<u32>,
    /// Like SIGKILL: what the twin held (its reorder window) is lost, and the
    /// checkpoint is the last periodic one, `checkpoint_age_s` old.
    pub kill: bool,
    pub down_s: f64,
    pub checkpoint_age_s: f64,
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
    #[serde(default)]
    pub network: Network,
    #[serde(default)]
    pub restarts: Restarts,
}

/// One case, run once per magnitude on a fresh switch: a fault (or none: the
/// network and restarts alone), under a network and restarts.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub kind: Option<FaultKind>,
    #[serde(default)]
    pub bearer: Option<u8>,
    #[serde(default = "default_magnitudes")]
    pub magnitudes: Vec<f64>,
    #[serde(default)]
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
    #[serde(default)]
    pub throw_interval_s: Option<f64>,
    #[serde(default)]
    pub network: Network,
    #[serde(default)]
    pub restarts: Restarts,
}

fn default_magnitudes() -> Vec<f64> {
    vec![0.0]
}

fn default_ambient() -> f64 {
    20.0
}

fn default_supply() -> f64 {
    110.0
}

/// What one case at one magnitude gave.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    pub name: String,
    /// The fault kind, `none` for a case of network and restarts alone.
    pub kind: String,
    pub bearer: Option<u8>,
    pub magnitude: f64,
    /// Throws at the full magnitude (finished or under way) when the right cause
    /// was first named: 1 on the first such throw; 0 or less while still ramping.
    pub throws_to_name: Option<i64>,
    /// The cause it was named as, when first named.
    pub named: Option<String>,
    /// Named with the right cause on the right bearer, and nothing else wrong.
    pub right: bool,
    /// Every wrong cause named during the case (after the baseline), once each.
    pub wrong_causes: Vec<String>,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct HealthyReport {
    /// Throws the healthy switches' twins judged (counted by the twins).
    pub throws_judged: u64,
    /// Judged throws after which any cause stood.
    pub false_alarms: u64,
    /// The distinct causes they named.
    pub causes: Vec<String>,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct Report {
    pub cases: Vec<Outcome>,
    pub healthy: HealthyReport,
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

fn kind_name(kind: Option<FaultKind>) -> String {
    kind.and_then(|k| serde_json::to_value(k).ok())
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_else(|| "none".into())
}

/// Where an emulated switch runs: ambient, nominal supply and its throw-to-throw
/// variation.
#[derive(Debug, Clone, Copy)]
struct Site {
    ambient_c: f64,
    supply_v: f64,
    jitter_v: f64,
}

/// The network between the emulator and the twin.
struct Link<'a> {
    net: &'a Network,
    rng: Rng,
    held: VecDeque<(usize, TelemetryBatch)>,
    delivered: usize,
}

impl<'a> Link<'a> {
    fn new(net: &'a Network, seed: u64) -> Self {
        Self {
            net,
            rng: Rng::new(seed ^ 0x6e65_7477_6f72_6b00),
            held: VecDeque::new(),
            delivered: 0,
        }
    }

    fn in_burst(&self, b: &TelemetryBatch) -> bool {
        let n = self.net;
        if n.burst_s <= 0.0 || n.burst_every_s <= 0.0 {
            return false;
        }
        let t_s = b.samples.first().map_or(0, |s| s.t_ns - OFFLINE_EPOCH_NS) as f64 * 1e-9;
        let bearer_hit = n.burst_bearers.is_empty() || n.burst_bearers.contains(&b.bearer);
        // Bursts start half a period in, so a baseline at the start is clean more often.
        bearer_hit && (t_s + 0.5 * n.burst_every_s).rem_euclid(n.burst_every_s) < n.burst_s
    }

    /// What reaches the twin of `batch`, in order, into `out`.
    fn pass(&mut self, batch: &TelemetryBatch, out: &mut Vec<TelemetryBatch>) {
        if self.in_burst(batch) || self.rng.uniform() < self.net.batch_loss {
            return;
        }
        if self.net.reorder > 0.0 && self.rng.uniform() < self.net.reorder {
            self.held
                .push_back((self.delivered + self.net.reorder_batches.max(1), batch.clone()));
        } else {
            out.push(batch.clone());
            if self.rng.uniform() < self.net.duplicate {
                out.push(batch.clone());
            }
        }
        self.delivered += 1;
        while self.held.front().is_some_and(|(due, _)| *due <= self.delivered) {
            if let Some((_, b)) = self.held.pop_front() {
                out.push(b);
            }
        }
    }
}

/// One emulated switch through `throws` throws, feeding its twin over `net`, with
/// `restarts`; `check` sees the twin's health after every batch with the number of
/// throws judged or under way so far. Returns switch time run, s, and the throws
/// the twin judged.
#[allow(clippy::too_many_arguments)]
fn run_switch(
    plan: &Plan,
    site: Site,
    faults: Vec<Fault>,
    throws: u32,
    interval_s: f64,
    net: &Network,
    restarts: &Restarts,
    seed: u64,
    mut check: impl FnMut(u32, &Health),
) -> anyhow::Result<(f64, u64)> {
    let mut params = repoint_plant::presets::preset(&plan.preset)?.params;
    params.ambient_temperature_c = site.ambient_c;
    params.drive.supply_voltage_v = site.supply_v;
    let sw = Switch::new(params)?;
    let cfg = TwinConfig::default();
    let rate_hz = cfg.sample_rate_hz;
    let mut em = EmulatedSwitch::new(
        "site-1".into(),
        "sw-001".into(),
        sw.clone(),
        rate_hz,
        10,
        SensorParams::default(),
        faults,
        seed,
        interval_s,
        0.5,
        OFFLINE_EPOCH_NS,
    )?;
    em.set_supply_jitter_v(site.jitter_v);
    let new_twin = || Twin::new("site-1", "sw-001", 0, sw.clone(), &cfg);
    let mut twin = new_twin()?;
    let mut link = Link::new(net, seed);
    let (mut out, mut tout) = (Output::default(), TwinOutput::default());
    let mut arrived = Vec::new();
    let max_steps = ((f64::from(throws) + 1.0) * interval_s * rate_hz) as u64;
    let (mut judged, mut steps) = (0u32, 0u64);
    let mut pending_restarts: VecDeque<u32> = restarts.before_throws.iter().copied().collect();
    let mut down_until: Option<u64> = None;
    let mut periodic: Option<String> = None;
    let checkpoint_every = (restarts.checkpoint_age_s.max(0.0) * rate_hz) as u64;
    while judged < throws && steps < max_steps {
        if pending_restarts
            .front()
            .is_some_and(|&t| em.throws() + 1 >= t && !em.sim().is_throwing())
        {
            pending_restarts.pop_front();
            let json = if restarts.kill {
                match &periodic {
                    Some(j) => j.clone(),
                    None => twin.checkpoint_json()?,
                }
            } else {
                twin.flush(&mut tout);
                twin.checkpoint_json()?
            };
            twin = new_twin()?;
            twin.restore_json(&json).context("restoring the twin's checkpoint")?;
            down_until = Some(steps + (restarts.down_s.max(0.0) * rate_hz) as u64);
        }
        em.step(&mut out)?;
        steps += 1;
        if checkpoint_every > 0 && steps.is_multiple_of(checkpoint_every) {
            periodic = Some(twin.checkpoint_json()?);
        }
        if down_until.is_some_and(|d| steps < d) {
            out.clear();
            continue; // the service is down: what was sent is lost
        }
        for ev in &out.events {
            twin.event(ev);
        }
        for b in &out.batches {
            link.pass(b, &mut arrived);
        }
        for b in arrived.drain(..) {
            twin.ingest(&b, &mut tout)?;
            judged += tout.throws.len() as u32;
            tout.rows.clear();
            tout.throws.clear();
            check(judged + u32::from(twin.in_throw()), &twin.health());
        }
        out.clear();
    }
    Ok((steps as f64 / rate_hz, twin.health().throws_judged))
}

/// The case's fault at `magnitude`; for sensor faults the magnitude is how long,
/// s, unless `duration_s` fixes it.
fn fault(case: &Case, kind: FaultKind, magnitude: f64) -> Fault {
    let sensor = matches!(kind, FaultKind::SensorDropout | FaultKind::SensorStuck);
    Fault {
        switch: "sw-001".into(),
        bearer: case.bearer,
        kind,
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
    let want = case.kind.map(|k| (expected(k, case.channel), case.bearer));
    // Missing telemetry is a true finding wherever telemetry was lost.
    let loses_telemetry = case.network.impaired() || case.kind == Some(FaultKind::SensorDropout);
    // The throw of index `start + ramp − 1` (0-based) is the first at full
    // magnitude: the `start + ramp`-th throw seen.
    let full = i64::from(case.start_throw + case.ramp_throws.max(1));
    let learning = {
        let p = TwinConfig::default().health;
        p.baseline_skip + p.baseline_throws
    };
    let mut outcome = Outcome {
        name: case.name.clone().unwrap_or_else(|| kind_name(case.kind)),
        kind: kind_name(case.kind),
        bearer: case.bearer,
        magnitude,
        throws_to_name: None,
        named: None,
        right: false,
        wrong_causes: Vec::new(),
    };
    let mut wrong_keys: Vec<(CauseKind, Option<u8>)> = Vec::new();
    let site = Site {
        ambient_c: case.ambient_c,
        supply_v: case.supply_v,
        jitter_v: 0.0,
    };
    let faults = case.kind.map(|k| fault(case, k, magnitude)).into_iter().collect();
    let interval = case.throw_interval_s.unwrap_or(plan.throw_interval_s);
    let (sim_s, _) = run_switch(
        plan,
        site,
        faults,
        case.throws,
        interval,
        &case.network,
        &case.restarts,
        seed,
        |judged, h| {
            if judged <= learning {
                return;
            }
            for c in &h.causes {
                let key = (c.kind, c.bearer);
                if want == Some(key) {
                    if outcome.throws_to_name.is_none() {
                        outcome.throws_to_name = Some(i64::from(judged) - full + 1);
                        outcome.named = Some(c.message.clone());
                    }
                } else if !(wrong_keys.contains(&key) || loses_telemetry && c.kind == CauseKind::TelemetryMissing) {
                    wrong_keys.push(key);
                    outcome.wrong_causes.push(c.message.clone());
                }
            }
        },
    )?;
    outcome.right = outcome.wrong_causes.is_empty() && (want.is_none() || outcome.throws_to_name.is_some());
    Ok((outcome, sim_s))
}

/// What one run gave: a fault case's outcome, or a healthy switch's counts.
#[derive(Default)]
struct RunResult {
    outcome: Option<Outcome>,
    judged: u64,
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
        let ambient = h.ambient_c[i % h.ambient_c.len()];
        let supply = h.supply_v[i % h.supply_v.len()];
        let seed = plan.seed.wrapping_add(i as u64);
        jobs.push(Box::new(move || {
            let mut seen: Vec<String> = Vec::new();
            let (mut alarmed, mut last_judged) = (0u64, 0u32);
            let site = Site {
                ambient_c: ambient,
                supply_v: supply,
                jitter_v: h.supply_jitter_v,
            };
            let lossy = h.network.impaired();
            let (s, judged) = run_switch(
                plan,
                site,
                vec![],
                h.throws,
                plan.throw_interval_s,
                &h.network,
                &h.restarts,
                seed,
                |judged, health| {
                    // Telemetry lost on the way is a true finding, not a false alarm.
                    let false_causes = health
                        .causes
                        .iter()
                        .filter(|c| !(lossy && c.kind == CauseKind::TelemetryMissing));
                    if judged > last_judged {
                        last_judged = judged;
                        if false_causes.clone().next().is_some() {
                            alarmed += 1;
                        }
                    }
                    for c in false_causes {
                        let m = format!("{} (ambient {ambient} °C, supply {supply} V)", c.message);
                        if !seen.contains(&m) {
                            seen.push(m);
                        }
                    }
                },
            )?;
            Ok(RunResult {
                outcome: None,
                judged,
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
        report.cases.extend(r.outcome);
        report.healthy.throws_judged += r.judged;
        report.healthy.false_alarms += r.alarmed_throws;
        report.healthy.causes.extend(r.alarms);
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
            "| case | bearer | magnitude | throws to name it (at full magnitude) | named as | right | wrong causes named |\n|---|---|---|---|---|---|---|\n",
        );
        for o in &self.cases {
            let after = match (o.kind.as_str(), o.throws_to_name) {
                ("none", _) => "-".to_string(),
                (_, Some(n)) if n <= 0 => "during the ramp".to_string(),
                (_, Some(n)) => n.to_string(),
                (_, None) => "not named".into(),
            };
            t.push_str(&format!(
                "| {} | {} | {} | {after} | {} | {} | {} |\n",
                o.name,
                o.bearer.map_or("-".into(), |b| b.to_string()),
                o.magnitude,
                o.named.as_deref().unwrap_or("-"),
                if o.right { "yes" } else { "no" },
                if o.wrong_causes.is_empty() {
                    "none".to_string()
                } else {
                    o.wrong_causes.join("; ")
                },
            ));
        }
        let h = &self.healthy;
        t.push_str(&format!(
            "\nHealthy: {} throws judged (after baselines), {} with any cause standing{}.\n",
            h.throws_judged,
            h.false_alarms,
            if h.causes.is_empty() {
                String::new()
            } else {
                format!(": {}", h.causes.join("; "))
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

    /// The targets: every case right (fault kinds: within 5 throws at their largest
    /// magnitude), no wrong cause anywhere, and no healthy throw with a cause.
    pub fn meets_targets(&self) -> bool {
        let mut names: Vec<&str> = self.cases.iter().map(|o| o.name.as_str()).collect();
        names.dedup();
        let largest_ok = names.iter().all(|k| {
            self.cases
                .iter()
                .filter(|o| o.name == *k)
                .max_by(|a, b| a.magnitude.total_cmp(&b.magnitude))
                .is_some_and(|o| o.right && (o.kind == "none" || o.throws_to_name.is_some_and(|n| n <= 5)))
        });
        let none_wrong = self.cases.iter().all(|o| o.wrong_causes.is_empty());
        largest_ok && none_wrong && self.healthy.false_alarms == 0 && self.healthy.causes.is_empty()
    }
}

/// Read and check a plan: every value that could not be run is refused, naming it.
pub fn load(path: &std::path::Path) -> anyhow::Result<Plan> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse(&text).with_context(|| format!("{}", path.display()))
}

pub fn parse(text: &str) -> anyhow::Result<Plan> {
    let plan: Plan = toml::from_str(text)?;
    let bearers = repoint_plant::presets::preset(&plan.preset)
        .context("`preset`")?
        .bearers
        .len();
    ensure!(
        plan.throw_interval_s.is_finite() && (1.0..=600.0).contains(&plan.throw_interval_s),
        "`throw_interval_s`: must be 1 to 600 s, got {}",
        plan.throw_interval_s
    );
    let h = &plan.healthy;
    ensure!(
        !h.ambient_c.is_empty() && !h.supply_v.is_empty(),
        "`healthy.ambient_c` and `healthy.supply_v`: need at least one value each"
    );
    h.network.validate("healthy", bearers)?;
    for (i, c) in plan.cases.iter().enumerate() {
        let at = format!("case[{i}]");
        c.network.validate(&at, bearers)?;
        if let Some(b) = c.bearer {
            ensure!(
                (1..=bearers).contains(&usize::from(b)),
                "`{at}.bearer`: bearer {b} does not exist (the switch has {bearers})"
            );
        }
        match c.kind {
            Some(FaultKind::SupplySag) | None => {}
            Some(_) if c.bearer.is_none() => bail!("`{at}.bearer`: this fault kind needs a bearer"),
            Some(_) => {}
        }
        ensure!(!c.magnitudes.is_empty(), "`{at}.magnitudes`: give at least one");
        ensure!(
            c.magnitudes.iter().all(|m| m.is_finite()),
            "`{at}.magnitudes`: every magnitude must be a finite number"
        );
        ensure!(c.throws > 0, "`{at}.throws`: must be > 0");
        if let Some(i) = c.throw_interval_s {
            ensure!(
                i.is_finite() && (1.0..=600.0).contains(&i),
                "`{at}.throw_interval_s`: must be 1 to 600 s, got {i}"
            );
        }
    }
    Ok(plan)
}
