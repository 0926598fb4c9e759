//! `repoint evaluate PLAN.toml`: emulated switches run offline, faster than real
//! time, through fault cases and healthy runs, each feeding a twin exactly as the
//! service hosts it (`repoint-twin-core`), over a network that may lose, delay,
//! reorder and repeat batches, with twin restarts from checkpoints. The report
//! says for each case how many throws it took to name the fault, whether cause and
//! bearer were right, and every wrong cause named during the case; and how many
//! healthy throws raised anything.

use repoint_api::{SiteId, SwitchId};
use std::collections::VecDeque;
use std::time::Instant;

use anyhow::{Context, bail, ensure};
use repoint_api::{BearerNumber, DriveStatus, Event, TelemetryBatch};
use repoint_emulator::EmulatedSwitch;
use repoint_emulator::fleet::OFFLINE_EPOCH_NS;
use repoint_emulator::rng::Rng;
use repoint_emulator::scenario::{Fault, FaultKind};
use repoint_emulator::sensors::{Channel, SensorParams};
use repoint_emulator::switch::Output;
use repoint_emulator::truth::{Ambient, DrawnSwitch, Grease, SensorErrors, Spread, TruthSpec};
use repoint_estimator::{CauseKind, Health, Quantity};
use repoint_plant::Switch;
use repoint_twin_core::calibration::CalibrationValue;
use repoint_twin_core::{Twin, TwinConfig, TwinOutput};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// The switch the twins are told of: a preset's name or a switch file
    /// (relative to the plan). `preset` is the older name of the key.
    #[serde(default = "default_preset", alias = "preset")]
    pub twin: String,
    #[serde(default = "default_interval")]
    pub throw_interval_s: f64,
    #[serde(default)]
    pub seed: u64,
    /// How every emulated switch differs from what its twin is told.
    #[serde(default)]
    pub truth: Truth,
    pub healthy: Healthy,
    #[serde(rename = "case", default)]
    pub cases: Vec<Case>,
    /// Where relative switch files are found (the plan's directory).
    #[serde(skip)]
    pub dir: std::path::PathBuf,
}

fn default_preset() -> String {
    "case-study-mainline".into()
}

fn default_interval() -> f64 {
    2.5
}

/// The true switches: drawn around the twin's definition (or around `truth`
/// files), seen through imperfect sensors, in a changing climate, over a network.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Truth {
    pub spread: Spread,
    pub sensors: SensorErrors,
    pub grease: Option<Grease>,
    pub ambient: Option<Ambient>,
    /// The network every run has unless it gives its own.
    pub network: Network,
}

impl Truth {
    fn spec(&self) -> TruthSpec {
        TruthSpec {
            spread: self.spread.clone(),
            sensors: self.sensors.clone(),
            grease: self.grease.clone(),
            ambient: self.ambient,
        }
    }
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
    pub burst_bearers: Vec<BearerNumber>,
    /// Batches held back by `reorder_batches` batches (arriving out of order).
    pub reorder: f64,
    pub reorder_batches: usize,
    /// Batches delivered twice.
    pub duplicate: f64,
    /// Every `clock_step_every_s` of switch time the switch's clock steps by
    /// `clock_step_s` (an NTP correction, a controller's clock set), ahead and
    /// back in turn: its telemetry is stamped on it, and goes on.
    pub clock_step_every_s: f64,
    pub clock_step_s: f64,
    /// The switch's controller reports no drive trip: no event, and its samples
    /// say running (a drive gone off silently); only the currents can show it.
    pub trips_unreported: bool,
}

impl Network {
    fn impaired(&self) -> bool {
        self.batch_loss > 0.0
            || self.burst_s > 0.0
            || self.reorder > 0.0
            || self.duplicate > 0.0
            || self.clock_step_s != 0.0
    }

    /// How far the switch's clock is off true time at `t_ns` (true), ns.
    fn clock_offset_ns(&self, t_ns: i64) -> i64 {
        if self.clock_step_s == 0.0 || self.clock_step_every_s <= 0.0 {
            return 0;
        }
        // The first step a third of a period in (bursts start at half of theirs).
        let t_s = (t_ns - OFFLINE_EPOCH_NS) as f64 * 1e-9 + self.clock_step_every_s / 1.5;
        let steps = (t_s / self.clock_step_every_s).floor() as i64;
        if steps.rem_euclid(2) == 1 {
            (self.clock_step_s * 1e9) as i64
        } else {
            0
        }
    }

    fn validate(&self, at: &str, bearers: usize) -> anyhow::Result<()> {
        for (k, v) in [
            ("batch_loss", self.batch_loss),
            ("reorder", self.reorder),
            ("duplicate", self.duplicate),
        ] {
            ensure!((0.0..=1.0).contains(&v), "`{at}.network.{k}`: must be 0 to 1, got {v}");
        }
        for (k, v) in [
            ("burst_every_s", self.burst_every_s),
            ("burst_s", self.burst_s),
            ("clock_step_every_s", self.clock_step_every_s),
        ] {
            ensure!(v.is_finite() && v >= 0.0, "`{at}.network.{k}`: must be >= 0 s, got {v}");
        }
        ensure!(
            self.clock_step_s.is_finite() && self.clock_step_s.abs() <= 3600.0,
            "`{at}.network.clock_step_s`: must be within ±3600 s, got {}",
            self.clock_step_s
        );
        ensure!(
            self.clock_step_s == 0.0 || self.clock_step_every_s > self.clock_step_s.abs(),
            "`{at}.network.clock_step_every_s`: must exceed |clock_step_s| ({} s) when the clock steps, got {}",
            self.clock_step_s.abs(),
            self.clock_step_every_s
        );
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
                b.index() < bearers,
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

/// Healthy switches: each its own ambient temperature (the daily mean when the
/// truth has an ambient cycle, each switch starting at another hour of it) and
/// nominal supply (cycled from the lists), the supply varying from throw to throw.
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
    pub throw_interval_s: Option<f64>,
    #[serde(default)]
    pub network: Option<Network>,
    #[serde(default)]
    pub restarts: Restarts,
    /// The twin's definition and the truth's base, as for a case.
    #[serde(default)]
    pub twin: Option<String>,
    #[serde(default)]
    pub truth: Option<String>,
}

/// One case, run once per magnitude (and per bearer with `every_bearer`) on a
/// fresh switch: a fault (or none: the network and restarts alone), with any
/// further faults `also` present, under a network and restarts.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub kind: Option<FaultKind>,
    #[serde(default)]
    pub bearer: Option<BearerNumber>,
    /// Run the case on each bearer of the switch in turn.
    #[serde(default)]
    pub every_bearer: bool,
    #[serde(default = "default_magnitudes")]
    pub magnitudes: Vec<f64>,
    #[serde(default)]
    pub start_throw: u32,
    #[serde(default)]
    pub ramp_throws: u32,
    #[serde(default)]
    pub on_throws: Option<u32>,
    #[serde(default)]
    pub off_throws: Option<u32>,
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
    /// Further faults at the same time (each to be named too), as in a scenario
    /// file (their `switch` is the case's).
    #[serde(default)]
    pub also: Vec<Fault>,
    #[serde(default = "default_ambient")]
    pub ambient_c: f64,
    #[serde(default = "default_supply")]
    pub supply_v: f64,
    #[serde(default)]
    pub throw_interval_s: Option<f64>,
    #[serde(default)]
    pub network: Option<Network>,
    #[serde(default)]
    pub restarts: Restarts,
    /// The twin's definition (a preset or a switch file; the plan's otherwise).
    #[serde(default)]
    pub twin: Option<String>,
    /// The truth's base, which the plan's spread is drawn around (the twin's
    /// definition otherwise).
    #[serde(default)]
    pub truth: Option<String>,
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
    /// The switch definition the twin was told (preset or file).
    pub switch: String,
    /// The fault kind; none (null) for a case of network and restarts alone.
    pub kind: Option<FaultKind>,
    pub bearer: Option<BearerNumber>,
    pub magnitude: f64,
    /// Throws at the full magnitude (finished or under way) when the right cause
    /// was first named: 1 on the first such throw; 0 or less while still ramping.
    pub throws_to_name: Option<i64>,
    /// The cause it was named as, when first named.
    pub named: Option<String>,
    /// The named cause's evidence value (its estimate of the fault), last seen.
    pub estimated: Option<f64>,
    /// Named with the right cause on the right bearer, every further fault named
    /// too, and nothing else wrong.
    pub right: bool,
    /// Every wrong cause named during the case (after the baseline), once each.
    pub wrong_causes: Vec<String>,
    /// Throws the twin judged whole (counted by the twin): fewer than were run
    /// where telemetry was lost or could not be put on one clock.
    pub throws_judged: u64,
    /// Batches the service's checks refused (a clock stepping back inside one).
    pub batches_refused: u64,
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct HealthyReport {
    /// Throws the healthy switches' twins judged (counted by the twins).
    pub throws_judged: u64,
    /// Judged throws after which any cause stood.
    pub false_alarms: u64,
    /// The distinct causes they named.
    pub causes: Vec<String>,
    /// Range of ambient temperature the healthy switches saw, °C.
    pub ambient_range_c: Option<(f64, f64)>,
}

/// One calibrated value of a healthy switch's twin beside the truth.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationRow {
    pub switch: String,
    pub quantity: Quantity,
    pub bearer: BearerNumber,
    #[serde(rename = "true")]
    pub truth: f64,
    pub definition: f64,
    pub calibrated: f64,
    pub sigma: Option<f64>,
}

/// One failure scenario's torque margins at a run's end, the twin's (the REST's)
/// beside the true switch's at the same supply and winding temperatures.
#[derive(Debug, Clone, Serialize)]
pub struct MarginRow {
    /// The healthy switch, or the case with its bearer and magnitude.
    pub run: String,
    pub scenario: String,
    /// Whether the true switch throws in its target time in this scenario.
    pub truth_throws: bool,
    pub twin_throws: bool,
    /// The twin's margins do not decide it either way (`DECIDED_SIGMAS`).
    pub twin_uncertain: bool,
    pub bearers: Vec<BearerMarginRow>,
}

#[derive(Debug, Clone, Serialize)]
pub struct BearerMarginRow {
    pub bearer: BearerNumber,
    /// Minimum over the stroke of available less required motor torque, N·m.
    pub truth_nm: f64,
    pub twin_nm: f64,
    pub sigma_nm: Option<f64>,
}

impl MarginRow {
    /// The twin decided the scenario (not `uncertain`) and the truth says otherwise:
    /// the confident wrong answer a margin must never give.
    pub fn wrongly_decided(&self) -> bool {
        !self.twin_uncertain && self.twin_throws != self.truth_throws
    }
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct Report {
    pub cases: Vec<Outcome>,
    pub healthy: HealthyReport,
    pub calibration: Vec<CalibrationRow>,
    /// Torque margins against the truth at the end of every run they apply to.
    pub margins: Vec<MarginRow>,
    pub simulated_s: f64,
    pub wall_s: f64,
}

/// The cause a fault kind should be named as.
fn expected(kind: FaultKind, channel: Option<Channel>) -> CauseKind {
    match kind {
        FaultKind::FrictionRise => CauseKind::FrictionRise,
        FaultKind::RailLoadRise => CauseKind::RailLoadRise,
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
    kind.map_or_else(|| "none".into(), |k| k.as_str().into())
}

/// Where an emulated switch runs: ambient (the daily mean under a cycle), the
/// hour of the cycle it starts at, nominal supply and its throw-to-throw variation.
#[derive(Debug, Clone, Copy)]
struct Site {
    ambient_c: f64,
    start_h: f64,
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
        let stamped;
        let hide_trips =
            self.net.trips_unreported && batch.samples.iter().any(|s| s.drive_status == DriveStatus::Tripped);
        let batch = if self.net.clock_step_s == 0.0 && !hide_trips {
            batch
        } else {
            // Stamped on the switch's clock, sample by sample (a step may fall
            // inside a batch).
            let mut b = batch.clone();
            for s in &mut b.samples {
                s.t_ns += self.net.clock_offset_ns(s.t_ns);
                if hide_trips && s.drive_status == DriveStatus::Tripped {
                    s.drive_status = DriveStatus::Running;
                }
            }
            stamped = b;
            &stamped
        };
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

/// One run: the twin's definition, the true switch, where it stands, what goes
/// wrong, how long, over which network, with which restarts.
struct Run<'a> {
    twin: &'a Switch,
    truth: DrawnSwitch,
    ambient: Option<Ambient>,
    site: Site,
    faults: Vec<Fault>,
    throws: u32,
    interval_s: f64,
    net: &'a Network,
    restarts: &'a Restarts,
    seed: u64,
}

/// What a run gave besides what `check` saw: switch time, s; throws the twin
/// judged; its calibration at the end; the ambient range, °C.
struct Ran {
    simulated_s: f64,
    judged: u64,
    /// Batches the service's checks would refuse.
    refused: u64,
    calibration: Vec<CalibrationValue>,
    /// The margins against the truth's at the end (`margins_against_truth`), rows
    /// without their run's name.
    margins: Vec<MarginRow>,
    /// Bearers the twin's model had on the wrong side of working at the end, of
    /// those whose drives had stayed on or off for the last two throws.
    working_wrong: Vec<String>,
    ambient_range_c: (f64, f64),
}

/// One emulated switch through `throws` throws, feeding its twin over `net`, with
/// `restarts`; `check` sees the twin's health after every batch with the number of
/// throws judged or under way so far.
fn run_switch(r: Run<'_>, mut check: impl FnMut(u32, &Health)) -> anyhow::Result<Ran> {
    let Run {
        twin: definition,
        truth,
        ambient,
        site,
        faults,
        throws,
        interval_s,
        net,
        restarts,
        seed,
    } = r;
    let mut twin_def = definition.clone();
    twin_def.params.ambient_temperature_c = site.ambient_c;
    twin_def.params.drive.supply_voltage_v = site.supply_v;
    let mut sw = truth.switch;
    sw.params.ambient_temperature_c = site.ambient_c;
    sw.params.drive.supply_voltage_v = site.supply_v;
    let cycle = ambient.map(|a| Ambient {
        mean_c: site.ambient_c,
        start_h: a.start_h + site.start_h,
        ..a
    });
    if let Some(c) = &cycle {
        sw.params.ambient_temperature_c = c.at_c(0.0);
    }
    let cfg = TwinConfig::default();
    let rate_hz = cfg.sample_rate_hz;
    let mut em = EmulatedSwitch::new(
        SiteId::new("site-1").expect("valid"),
        SwitchId::new("sw-001").expect("valid"),
        sw,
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
    em.set_truth(&truth.sensors, cycle);
    let new_twin = || Twin::new(&"site-1/sw-001".parse().expect("valid"), 0, twin_def.clone(), &cfg);
    let mut twin = new_twin()?;
    let mut link = Link::new(net, seed);
    let (mut out, mut tout) = (Output::default(), TwinOutput::default());
    let mut arrived = Vec::new();
    let max_steps = ((f64::from(throws) + 1.0) * interval_s * rate_hz) as u64;
    let (mut judged, mut steps, mut refused) = (0u32, 0u64, 0u64);
    let mut pending_restarts: VecDeque<u32> = restarts.before_throws.iter().copied().collect();
    let mut down_until: Option<u64> = None;
    let mut periodic: Option<String> = None;
    let checkpoint_every = (restarts.checkpoint_age_s.max(0.0) * rate_hz) as u64;
    let t0 = em.sim().switch().params.ambient_temperature_c;
    let mut ambient_range_c = (t0, t0);
    // Each bearer's drive, truly working or not, and the first throw in that state.
    let n = em.sim().switch().bearers.len();
    let truly_working = |em: &EmulatedSwitch, b: usize| em.sim().supports().working.contains(&b);
    let mut drive_since: Vec<(bool, u32)> = (0..n).map(|b| (truly_working(&em, b), 0)).collect();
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
            let left_fresh = twin.restore_json(&json).context("restoring the twin's checkpoint")?;
            // The same build and switch wrote it: every part must come back.
            anyhow::ensure!(
                left_fresh.is_empty(),
                "the twin's own checkpoint did not restore whole: {}",
                left_fresh.iter().map(|p| p.to_string()).collect::<Vec<_>>().join("; ")
            );
            down_until = Some(steps + (restarts.down_s.max(0.0) * rate_hz) as u64);
        }
        em.step(&mut out)?;
        steps += 1;
        for (b, (on, since)) in drive_since.iter_mut().enumerate() {
            if truly_working(&em, b) != *on {
                // The first throw in the new state: this one, or between throws the next.
                let first = em.throws() + u32::from(!em.sim().is_throwing());
                (*on, *since) = (!*on, first);
            }
        }
        if steps.is_multiple_of(1000) {
            let a = em.sim().switch().params.ambient_temperature_c;
            ambient_range_c = (ambient_range_c.0.min(a), ambient_range_c.1.max(a));
        }
        if checkpoint_every > 0 && steps.is_multiple_of(checkpoint_every) {
            periodic = Some(twin.checkpoint_json()?);
        }
        if down_until.is_some_and(|d| steps < d) {
            out.clear();
            continue; // the service is down: what was sent is lost
        }
        for ev in &out.events {
            if net.trips_unreported && matches!(ev.event, Event::DriveFault { .. }) {
                continue;
            }
            // Stamped on the switch's clock, as its telemetry is.
            let mut ev = ev.clone();
            ev.t_ns += net.clock_offset_ns(ev.t_ns);
            twin.event(&ev);
        }
        for b in &out.batches {
            link.pass(b, &mut arrived);
        }
        for b in arrived.drain(..) {
            // As the service takes it: a batch its checks refuse (times going
            // back inside it, where the clock stepped back) never reaches a twin.
            if b.validate(None).is_err() {
                refused += 1;
                continue;
            }
            twin.ingest(&b, &mut tout)?;
            judged += tout.throws.len() as u32;
            tout.rows.clear();
            tout.throws.clear();
            check(judged + u32::from(twin.in_throw()), &twin.health());
        }
        out.clear();
    }
    Ok(Ran {
        simulated_s: steps as f64 / rate_hz,
        judged: twin.health().throws_judged,
        refused,
        calibration: twin.calibration(),
        margins: margins_against_truth(&twin, em.sim())?,
        working_wrong: working_against_truth(&twin, &drive_since, em.throws()),
        ambient_range_c,
    })
}

/// Where the twin's model works a bearer the truth does not, or the other way,
/// at the end of a run, for each bearer whose drive (`drive_since`: working, and
/// the first throw in that state) has stayed so for the last two throws: a twin
/// may take a throw to see an unreported trip, but not longer.
fn working_against_truth(twin: &Twin, drive_since: &[(bool, u32)], throws: u32) -> Vec<String> {
    let status = twin.status();
    (status.bearers.iter().zip(drive_since))
        // `since` is the first throw in the new state (a fault starts with its throw).
        .filter(|(_, (_, since))| throws > *since)
        .filter(|(b, (on, _))| b.working != *on)
        .map(|(b, (on, _))| {
            if *on {
                format!("bearer {} taken as off while its drive works", b.bearer)
            } else {
                format!("bearer {} taken as working while its drive is off", b.bearer)
            }
        })
        .collect()
}

/// The twin's margins (what REST serves) beside the true switch's as it is now:
/// its own physics (every spread, the gearhead's efficiency included, which the
/// twin does not estimate), its grease at its temperature and its faults, at the
/// supply and winding temperatures the twin's margins are taken at, so that only
/// what the twin estimates differs. None where they do not compare: before the
/// twin has estimates, or with a drive off or an obstruction (no term of the
/// margins: it is named as a cause instead).
fn margins_against_truth(twin: &Twin, truth: &repoint_plant::SwitchSim) -> anyhow::Result<Vec<MarginRow>> {
    use repoint_plant::margins::{AsFound, margins_as_found};
    let live = twin.margins().context("the twin's margins")?;
    let n = truth.switch().bearers.len();
    let comparable = live.estimated
        && truth.supports().working.len() == n
        && (0..n).all(|b| truth.condition(b).obstruction.is_none());
    if !comparable {
        return Ok(Vec::new());
    }
    let found: Vec<AsFound> = (0..n)
        .map(|b| AsFound {
            // The true bearer already has its condition and grease in it.
            condition: repoint_plant::condition::Condition::default(),
            load_factor: truth.condition(b).rail_load_factor,
            winding_temperature_c: live
                .found
                .get(b)
                .map_or(live.at.winding_temperature_c, |f| f.winding_temperature_c),
        })
        .collect();
    let true_margins = margins_as_found(truth.switch(), live.at, &found).context("the true switch's margins")?;
    Ok((live.scenarios.iter().zip(&true_margins))
        .map(|(t, s)| MarginRow {
            run: String::new(),
            scenario: t.scenario.name.clone(),
            truth_throws: s.throw_in_target_time,
            twin_throws: t.throw_in_target_time,
            twin_uncertain: t.uncertain,
            bearers: (t.bearers.iter().zip(&s.bearers))
                .map(|(tb, sb)| BearerMarginRow {
                    bearer: BearerNumber::at(tb.bearer - 1),
                    truth_nm: sb.min_margin_nm,
                    twin_nm: tb.min_margin_nm,
                    sigma_nm: tb.sigma_nm,
                })
                .collect(),
        })
        .collect())
}

/// For sensor faults the magnitude is how long, s, unless `duration_s` fixes it.
fn with_sensor_duration(mut f: Fault) -> Fault {
    if matches!(f.kind, FaultKind::SensorDropout | FaultKind::SensorStuck) {
        f.duration_s = f.duration_s.or(Some(f.magnitude));
    }
    f
}

impl Case {
    /// The case's own fault on `bearer` at `magnitude`.
    fn fault(&self, kind: FaultKind, bearer: Option<BearerNumber>, magnitude: f64) -> Fault {
        with_sensor_duration(Fault {
            switch: "sw-001".into(),
            bearer,
            kind,
            start_throw: self.start_throw,
            ramp_throws: self.ramp_throws,
            magnitude,
            at_deg: self.at_deg,
            width_deg: self.width_deg,
            duration_s: self.duration_s,
            channel: self.channel,
            on_throws: self.on_throws,
            off_throws: self.off_throws,
        })
    }

    /// A further fault of the case, on the case's switch.
    fn also_fault(f: &Fault) -> Fault {
        with_sensor_duration(Fault {
            switch: "sw-001".into(),
            ..f.clone()
        })
    }
}

/// The switches a plan uses, resolved once: the plan's twin, and each one named.
struct Switches {
    plan: Switch,
    named: Vec<(String, Switch)>,
}

impl Switches {
    fn get(&self, name: Option<&String>) -> Option<&Switch> {
        let n = name?;
        self.named.iter().find(|(k, _)| k == n).map(|(_, s)| s)
    }

    /// (twin's definition, truth's base) for a run naming them: the truth is
    /// drawn around the twin's definition unless it names its own.
    fn pair(&self, twin: Option<&String>, truth: Option<&String>) -> (&Switch, &Switch) {
        let t = self.get(twin).unwrap_or(&self.plan);
        (t, self.get(truth).unwrap_or(t))
    }
}

/// A switch from a preset's name or a switch file (relative to `dir`).
pub fn resolve_switch(spec: &str, dir: &std::path::Path) -> anyhow::Result<Switch> {
    if let Some(text) = repoint_plant::presets::preset_text(spec) {
        return Ok(Switch::from_toml(text)?);
    }
    let path = dir.join(spec);
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "`{spec}` is neither a preset nor a readable switch file ({})",
            path.display()
        )
    })?;
    Switch::from_toml(&text).with_context(|| format!("switch file {}", path.display()))
}

fn run_case(
    plan: &Plan,
    switches: &Switches,
    case: &Case,
    bearer: Option<BearerNumber>,
    magnitude: f64,
    seed: u64,
) -> anyhow::Result<(Outcome, f64, Vec<MarginRow>)> {
    let (def, base) = switches.pair(case.twin.as_ref(), case.truth.as_ref());
    let spec = plan.truth.spec();
    let truth = spec.draw(base, &mut Rng::new(seed ^ 0x7472_7574_6800))?;
    let want = case.kind.map(|k| (expected(k, case.channel), bearer));
    let also: Vec<(CauseKind, Option<BearerNumber>)> = case
        .also
        .iter()
        .map(|f| (expected(f.kind, f.channel), f.bearer))
        .collect();
    let net = case.network.as_ref().unwrap_or(&plan.truth.network);
    // Missing telemetry is a true finding wherever telemetry was lost.
    let loses_telemetry = net.impaired()
        || case.kind == Some(FaultKind::SensorDropout)
        || case.also.iter().any(|f| f.kind == FaultKind::SensorDropout);
    // The throw of index `start + ramp − 1` (0-based) is the first at full
    // magnitude: the `start + ramp`-th throw seen.
    let full = i64::from(case.start_throw + case.ramp_throws.max(1));
    let learning = {
        let p = TwinConfig::default().health;
        p.baseline_skip + p.baseline_throws
    };
    let mut outcome = Outcome {
        name: case.name.clone().unwrap_or_else(|| kind_name(case.kind)),
        switch: case.twin.clone().unwrap_or_else(|| plan.twin.clone()),
        kind: case.kind,
        bearer,
        magnitude,
        throws_to_name: None,
        named: None,
        estimated: None,
        right: false,
        wrong_causes: Vec::new(),
        throws_judged: 0,
        batches_refused: 0,
    };
    let mut wrong_keys: Vec<(CauseKind, Option<BearerNumber>)> = Vec::new();
    let mut also_seen = vec![false; also.len()];
    let site = Site {
        ambient_c: case.ambient_c,
        start_h: 0.0,
        supply_v: case.supply_v,
        jitter_v: 0.0,
    };
    let mut faults: Vec<Fault> = case
        .kind
        .map(|k| case.fault(k, bearer, magnitude))
        .into_iter()
        .collect();
    faults.extend(case.also.iter().map(Case::also_fault));
    let ran = run_switch(
        Run {
            twin: def,
            truth,
            ambient: plan.truth.ambient,
            site,
            faults,
            throws: case.throws,
            interval_s: case.throw_interval_s.unwrap_or(plan.throw_interval_s),
            net,
            restarts: &case.restarts,
            seed,
        },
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
                    outcome.estimated = Some(c.evidence.value);
                } else if let Some(i) = also.iter().position(|k| *k == key) {
                    also_seen[i] = true;
                } else if !(wrong_keys.contains(&key) || loses_telemetry && c.kind == CauseKind::TelemetryMissing) {
                    wrong_keys.push(key);
                    outcome.wrong_causes.push(c.message.clone());
                }
            }
        },
    )?;
    outcome.right = outcome.wrong_causes.is_empty()
        && (want.is_none() || outcome.throws_to_name.is_some())
        && also_seen.iter().all(|&s| s);
    outcome.throws_judged = ran.judged;
    outcome.batches_refused = ran.refused;
    outcome
        .wrong_causes
        .extend(ran.working_wrong.iter().map(|w| format!("{w} (at the end)")));
    outcome.right &= ran.working_wrong.is_empty();
    let run = format!(
        "{} ({}, bearer {}, {})",
        outcome.name,
        outcome.switch,
        bearer.map_or("-".into(), |b| b.to_string()),
        magnitude
    );
    let margins = named(ran.margins, &run);
    Ok((outcome, ran.simulated_s, margins))
}

/// `rows` with their run's name.
fn named(mut rows: Vec<MarginRow>, run: &str) -> Vec<MarginRow> {
    for r in &mut rows {
        r.run = run.to_string();
    }
    rows
}

/// What one run gave: a fault case's outcome, or a healthy switch's counts.
#[derive(Default)]
struct RunResult {
    outcome: Option<Outcome>,
    judged: u64,
    alarmed_throws: u64,
    alarms: Vec<String>,
    calibration: Vec<CalibrationRow>,
    margins: Vec<MarginRow>,
    ambient_range_c: Option<(f64, f64)>,
    simulated_s: f64,
}

/// The true value of each calibrated quantity of a drawn switch.
fn truth_of(def: &Switch, truth: &DrawnSwitch, q: Quantity, b: usize) -> f64 {
    let (t, d) = (&truth.switch.bearers[b], &def.bearers[b]);
    // The friction the drivetrain equation scales: gearhead and cam side at the
    // motor (through the gearhead when driving).
    let friction = |x: &repoint_plant::switch::Bearer| {
        let c = x.cam_per_motor();
        x.gearhead.viscous_damping_nm_s_per_rad + c * c * x.cam_side_friction_nm_s_per_rad() / x.gearhead.efficiency
    };
    match q {
        Quantity::Resistance20c => t.motor.resistance_ohm_20c,
        Quantity::BackEmfConstant => t.motor.back_emf_v_s_per_rad,
        Quantity::TorqueConstant => t.motor.torque_constant_nm_per_a,
        Quantity::FrictionFactor20c => friction(t) / friction(d),
        Quantity::FrictionTemperatureCoeff => t.gearhead.friction_temperature_coeff_per_k,
        Quantity::RailLoadFactor => rail_load_factor(def, &truth.switch, b),
        Quantity::CurrentOffset => truth.sensors[b].current_offset_a,
    }
}

/// The rail-load factor the drivetrain equation should find on bearer `b`: the
/// true switch's quasi-static motor torque against the definition's over both
/// strokes, by least squares (the rail's stiffness, the hopper's weight and the
/// gearhead's efficiency all in it, as the equation sees them).
fn rail_load_factor(def: &Switch, truth: &Switch, b: usize) -> f64 {
    use repoint_plant::quasi_static::{Direction, profile, stroke_angles};
    let angles = stroke_angles(91);
    let (mut num, mut den) = (0.0, 0.0);
    for dir in [Direction::NormalToReverse, Direction::ReverseToNormal] {
        let (Ok(d), Ok(t)) = (
            profile(def, &def.all_bearers(), &angles, dir),
            profile(truth, &truth.all_bearers(), &angles, dir),
        ) else {
            return f64::NAN;
        };
        for (md, mt) in d.bearers[b].motor_torque_nm.iter().zip(&t.bearers[b].motor_torque_nm) {
            num += md * mt;
            den += md * md;
        }
    }
    num / den
}

pub fn evaluate(plan: &Plan) -> anyhow::Result<Report> {
    let began = Instant::now();
    let switches = plan_switches(plan)?;
    let switches = &switches;
    let mut jobs: Vec<Job<'_, anyhow::Result<RunResult>>> = Vec::new();
    for (i, case) in plan.cases.iter().enumerate() {
        let (def, _) = switches.pair(case.twin.as_ref(), case.truth.as_ref());
        let bearers: Vec<Option<BearerNumber>> = if case.every_bearer {
            BearerNumber::first(def.bearers.len()).map(Some).collect()
        } else {
            vec![case.bearer]
        };
        for (j, &bearer) in bearers.iter().enumerate() {
            for (k, &m) in case.magnitudes.iter().enumerate() {
                let seed = plan
                    .seed
                    .wrapping_add(1000 + 1000 * i as u64 + 10 * j as u64 + k as u64);
                jobs.push(Box::new(move || {
                    let (o, s, margins) = run_case(plan, switches, case, bearer, m, seed)?;
                    Ok(RunResult {
                        outcome: Some(o),
                        simulated_s: s,
                        margins,
                        ..RunResult::default()
                    })
                }));
            }
        }
    }
    let h = &plan.healthy;
    let spec = plan.truth.spec();
    let (def, base) = switches.pair(h.twin.as_ref(), h.truth.as_ref());
    for i in 0..h.switches {
        let ambient = h.ambient_c[i % h.ambient_c.len()];
        let supply = h.supply_v[i % h.supply_v.len()];
        let seed = plan.seed.wrapping_add(i as u64);
        let start_h = plan
            .truth
            .ambient
            .map_or(0.0, |a| a.period_h * i as f64 / h.switches as f64);
        let spec = spec.clone();
        jobs.push(Box::new(move || {
            let truth = spec.draw(base, &mut Rng::new(seed ^ 0x7472_7574_6800))?;
            let rows: Vec<(Quantity, usize, f64)> = Quantity::ALL
                .iter()
                .flat_map(|&q| (0..def.bearers.len()).map(move |b| (q, b)))
                .map(|(q, b)| (q, b, truth_of(def, &truth, q, b)))
                .collect();
            let mut seen: Vec<String> = Vec::new();
            let (mut alarmed, mut last_judged) = (0u64, 0u32);
            let site = Site {
                ambient_c: ambient,
                start_h,
                supply_v: supply,
                jitter_v: h.supply_jitter_v,
            };
            let net = h.network.as_ref().unwrap_or(&plan.truth.network);
            let lossy = net.impaired();
            let name = format!("healthy-{}", i + 1);
            let ran = run_switch(
                Run {
                    twin: def,
                    truth,
                    ambient: plan.truth.ambient,
                    site,
                    faults: vec![],
                    throws: h.throws,
                    interval_s: h.throw_interval_s.unwrap_or(plan.throw_interval_s),
                    net,
                    restarts: &h.restarts,
                    seed,
                },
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
                        let m = format!("{} ({name}, ambient {ambient} °C, supply {supply} V)", c.message);
                        if !seen.contains(&m) {
                            seen.push(m);
                        }
                    }
                },
            )?;
            for w in &ran.working_wrong {
                seen.push(format!("{w} ({name}, at the end)"));
            }
            let calibration = ran
                .calibration
                .iter()
                .filter_map(|c| {
                    let b = c.bearer.index();
                    // No truth to compare with (a profile that failed): no row.
                    let truth = rows.iter().find(|r| r.0 == c.quantity && r.1 == b)?.2;
                    if !truth.is_finite() {
                        return None;
                    }
                    Some(CalibrationRow {
                        switch: name.clone(),
                        quantity: c.quantity,
                        bearer: c.bearer,
                        truth,
                        definition: c.definition,
                        calibrated: c.calibrated,
                        sigma: c.sigma,
                    })
                })
                .collect();
            Ok(RunResult {
                outcome: None,
                judged: ran.judged,
                alarmed_throws: alarmed,
                alarms: seen,
                calibration,
                margins: named(ran.margins, &name),
                ambient_range_c: Some(ran.ambient_range_c),
                simulated_s: ran.simulated_s,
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
        report.calibration.extend(r.calibration);
        report.margins.extend(r.margins);
        if let Some((lo, hi)) = r.ambient_range_c {
            let (l, h) = report.healthy.ambient_range_c.unwrap_or((lo, hi));
            report.healthy.ambient_range_c = Some((l.min(lo), h.max(hi)));
        }
        report.simulated_s += r.simulated_s;
    }
    report.wall_s = began.elapsed().as_secs_f64();
    Ok(report)
}

/// Every switch the plan names, resolved (errors name the key).
fn plan_switches(plan: &Plan) -> anyhow::Result<Switches> {
    let twin = resolve_switch(&plan.twin, &plan.dir).context("`twin`")?;
    let mut named: Vec<(String, Switch)> = Vec::new();
    let mut add = |name: &Option<String>, at: String| -> anyhow::Result<()> {
        if let Some(n) = name
            && !named.iter().any(|(k, _)| k == n)
        {
            named.push((n.clone(), resolve_switch(n, &plan.dir).context(at)?));
        }
        Ok(())
    };
    add(&plan.healthy.twin, "`healthy.twin`".into())?;
    add(&plan.healthy.truth, "`healthy.truth`".into())?;
    for (i, c) in plan.cases.iter().enumerate() {
        add(&c.twin, format!("`case[{i}].twin`"))?;
        add(&c.truth, format!("`case[{i}].truth`"))?;
    }
    Ok(Switches { plan: twin, named })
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
    /// The Markdown tables for the README: cases, detection thresholds, estimate
    /// bias, calibration, healthy switches.
    pub fn table(&self) -> String {
        let mut t = String::from(
            "| case | switch | bearer | magnitude | throws to name it (at full magnitude) | estimated | right | wrong causes named |\n|---|---|---|---|---|---|---|---|\n",
        );
        for o in &self.cases {
            let after = match (o.kind, o.throws_to_name) {
                (None, _) => "-".to_string(),
                (_, Some(n)) if n <= 0 => "during the ramp".to_string(),
                (_, Some(n)) => n.to_string(),
                (_, None) => "not named".into(),
            };
            t.push_str(&format!(
                "| {} | {} | {} | {} | {after} | {} | {} | {} |\n",
                o.name,
                o.switch,
                o.bearer.map_or("-".into(), |b| b.to_string()),
                o.magnitude,
                o.estimated.map_or("-".into(), significant),
                if o.right { "yes" } else { "no" },
                if o.wrong_causes.is_empty() {
                    "none".to_string()
                } else {
                    o.wrong_causes.join("; ")
                },
            ));
        }
        t.push_str(&self.thresholds());
        t.push_str(&self.calibration_table());
        t.push_str(&self.margins_table());
        let h = &self.healthy;
        t.push_str(&format!(
            "\nHealthy: {} throws judged (after baselines), {} with any cause standing{}{}.\n",
            h.throws_judged,
            h.false_alarms,
            h.ambient_range_c
                .map_or(String::new(), |(lo, hi)| format!(", ambient {lo:.1} to {hi:.1} °C")),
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

    /// Per fault kind and switch: the smallest magnitude named rightly within 5
    /// throws on every bearer it was tried on, the largest that was not, and the
    /// estimate's bias against the injected magnitude where the cause measures it.
    pub fn thresholds(&self) -> String {
        let mut t = String::from(
            "\n| fault kind | switch | magnitudes tried | smallest named within 5 throws on every bearer | largest missed | estimated / injected (mean, at that magnitude) |\n|---|---|---|---|---|---|\n",
        );
        let mut keys: Vec<(&str, FaultKind, &str)> = self
            .cases
            .iter()
            .filter_map(|o| o.kind.map(|k| (k.as_str(), k, o.switch.as_str())))
            .collect();
        keys.sort_by_key(|&(name, _, switch)| (name, switch));
        keys.dedup();
        for (name, kind, switch) in keys {
            let of: Vec<&Outcome> = self
                .cases
                .iter()
                .filter(|o| o.kind == Some(kind) && o.switch == switch)
                .collect();
            let mut mags: Vec<f64> = of.iter().map(|o| o.magnitude).collect();
            mags.sort_by(f64::total_cmp);
            mags.dedup();
            let ok = |o: &&Outcome| o.right && o.throws_to_name.is_some_and(|n| n <= 5);
            let named_at = |m: f64| of.iter().filter(|o| o.magnitude == m).all(ok);
            let smallest = mags.iter().copied().find(|&m| named_at(m));
            let missed = mags.iter().copied().rfind(|&m| !named_at(m));
            let bias = smallest.and_then(|m| {
                let ratios: Vec<f64> = of
                    .iter()
                    .filter(|o| o.magnitude == m)
                    .filter_map(|o| Some(o.estimated? / injected(kind, m)?))
                    .collect();
                (!ratios.is_empty()).then(|| ratios.iter().sum::<f64>() / ratios.len() as f64)
            });
            t.push_str(&format!(
                "| {name} | {switch} | {} | {} | {} | {} |\n",
                mags.iter().map(|m| m.to_string()).collect::<Vec<_>>().join(", "),
                smallest.map_or("none".into(), |m| m.to_string()),
                missed.map_or("-".into(), |m| m.to_string()),
                bias.map_or("-".into(), |b| format!("{b:.2}")),
            ));
        }
        t
    }

    /// Per quantity over every healthy bearer: calibrated against true, relative
    /// error (mean and worst), and the share within 2 σ.
    pub fn calibration_table(&self) -> String {
        let mut t = String::from(
            "\n| calibrated quantity | bearers | definition off the truth (worst) | calibrated off the truth: mean | worst | within 2 σ |\n|---|---|---|---|---|---|\n",
        );
        for q in Quantity::ALL {
            let rows: Vec<&CalibrationRow> = self.calibration.iter().filter(|r| r.quantity == q).collect();
            if rows.is_empty() {
                continue;
            }
            let absolute = matches!(q, Quantity::FrictionTemperatureCoeff | Quantity::CurrentOffset);
            let err = |v: f64, r: &CalibrationRow| if absolute { v - r.truth } else { v / r.truth - 1.0 };
            let fmt = |e: f64| {
                if absolute {
                    format!("{e:+.4} {}", q.unit())
                } else {
                    format!("{:+.1}%", 100.0 * e)
                }
            };
            let worst = |f: &dyn Fn(&CalibrationRow) -> f64| {
                rows.iter()
                    .map(|r| f(r))
                    .fold(0.0_f64, |a, e| if e.abs() > a.abs() { e } else { a })
            };
            let mean = rows.iter().map(|r| err(r.calibrated, r)).sum::<f64>() / rows.len() as f64;
            let within = rows
                .iter()
                .filter(|r| r.sigma.is_some_and(|s| (r.calibrated - r.truth).abs() <= 2.0 * s))
                .count();
            t.push_str(&format!(
                "| {} | {} | {} | {} | {} | {within} of {} |\n",
                q.as_str(),
                rows.len(),
                fmt(worst(&|r| err(r.definition, r))),
                fmt(mean),
                fmt(worst(&|r| err(r.calibrated, r))),
                rows.len(),
            ));
        }
        t
    }

    /// The twin's torque margins against the truth's, per kind of run and of
    /// scenario: how far off (mean and worst, N·m), the share within 2 σ, and the
    /// scenarios whose verdict the twin decided wrongly.
    pub fn margins_table(&self) -> String {
        let mut t = String::from(
            "\n| margins at the runs' end | scenario | scenarios | bearers | twin off the truth: mean | worst | within 2 σ | uncertain | verdicts decided wrongly |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        let runs = |r: &MarginRow| {
            if r.run.starts_with("healthy-") {
                "healthy switches"
            } else {
                "fault cases"
            }
        };
        let kind = |r: &MarginRow| {
            if r.scenario == "all" {
                "all bearers"
            } else if r.scenario.starts_with("without") {
                "one failed (N-1)"
            } else {
                "one bearer alone"
            }
        };
        for of in ["healthy switches", "fault cases"] {
            for k in ["all bearers", "one failed (N-1)", "one bearer alone"] {
                let rows: Vec<&MarginRow> = (self.margins.iter())
                    .filter(|r| runs(r) == of && kind(r) == k)
                    .collect();
                if rows.is_empty() {
                    continue;
                }
                let bearers: Vec<&BearerMarginRow> = rows.iter().flat_map(|r| &r.bearers).collect();
                let err = |b: &BearerMarginRow| b.twin_nm - b.truth_nm;
                let mean = bearers.iter().map(|b| err(b)).sum::<f64>() / bearers.len() as f64;
                let worst =
                    (bearers.iter().map(|b| err(b))).fold(0.0_f64, |a, e| if e.abs() > a.abs() { e } else { a });
                let within = (bearers.iter())
                    .filter(|b| b.sigma_nm.is_some_and(|s| err(b).abs() <= 2.0 * s))
                    .count();
                let wrong = rows.iter().filter(|r| r.wrongly_decided()).count();
                let uncertain = rows.iter().filter(|r| r.twin_uncertain).count();
                t.push_str(&format!(
                    "| {of} | {k} | {} | {} | {mean:+.2} N·m | {worst:+.2} N·m | {within} of {} | {uncertain} | {wrong} |\n",
                    rows.len(),
                    bearers.len(),
                    bearers.len(),
                ));
            }
        }
        t
    }

    /// The targets: every case right (fault kinds: within 5 throws at their largest
    /// magnitude), no wrong cause anywhere, no healthy throw with a cause, and no
    /// margin verdict decided wrongly.
    pub fn meets_targets(&self) -> bool {
        let mut names: Vec<(&str, &str, Option<BearerNumber>)> = self
            .cases
            .iter()
            .map(|o| (o.name.as_str(), o.switch.as_str(), o.bearer))
            .collect();
        names.sort();
        names.dedup();
        let largest_ok = names.iter().all(|&(k, sw, b)| {
            self.cases
                .iter()
                .filter(|o| o.name == k && o.switch == sw && o.bearer == b)
                .max_by(|a, b| a.magnitude.total_cmp(&b.magnitude))
                .is_some_and(|o| o.right && (o.kind.is_none() || o.throws_to_name.is_some_and(|n| n <= 5)))
        });
        let none_wrong = self.cases.iter().all(|o| o.wrong_causes.is_empty());
        let margins_right = !self.margins.iter().any(MarginRow::wrongly_decided);
        largest_ok && none_wrong && margins_right && self.healthy.false_alarms == 0 && self.healthy.causes.is_empty()
    }
}

/// Three significant figures (a backlash in metres, a torque in N·m alike).
fn significant(v: f64) -> String {
    let digits = if v == 0.0 || !v.is_finite() {
        0
    } else {
        (2 - v.abs().log10().floor() as i32).max(0) as usize
    };
    format!("{v:.digits$}")
}

/// What the named cause's evidence value should read for a fault kind injected
/// at `m` (none: the cause does not measure the magnitude).
fn injected(kind: FaultKind, m: f64) -> Option<f64> {
    match kind {
        FaultKind::FrictionRise | FaultKind::RailLoadRise => Some(m),
        FaultKind::BacklashGrowth | FaultKind::Obstruction => Some(m),
        FaultKind::ResistanceRise => Some(m - 1.0),
        FaultKind::BearerFailure | FaultKind::SupplySag | FaultKind::SensorDropout | FaultKind::SensorStuck => None,
    }
}

/// Read and check a plan: every value that could not be run is refused, naming it.
pub fn load(path: &std::path::Path) -> anyhow::Result<Plan> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let dir = path.parent().unwrap_or(std::path::Path::new("."));
    parse_in(&text, dir).with_context(|| format!("{}", path.display()))
}

/// A plan whose switch files are relative to the working directory.
pub fn parse(text: &str) -> anyhow::Result<Plan> {
    parse_in(text, std::path::Path::new("."))
}

/// The plant's ambient range, °C: a site's daily mean with the truth's swing
/// must stay in it.
const AMBIENT_RANGE_C: (f64, f64) = (-50.0, 80.0);

fn ambient_ok(at: &str, mean_c: f64, swing_c: f64) -> anyhow::Result<()> {
    let (lo, hi) = AMBIENT_RANGE_C;
    ensure!(
        mean_c.is_finite() && mean_c - swing_c >= lo && mean_c + swing_c <= hi,
        "`{at}`: {mean_c} °C with the daily swing of ±{swing_c} °C leaves {lo} to {hi} °C"
    );
    Ok(())
}

fn interval_ok(at: &str, i: f64) -> anyhow::Result<()> {
    ensure!(
        i.is_finite() && (1.0..=600.0).contains(&i),
        "`{at}`: must be 1 to 600 s, got {i}"
    );
    Ok(())
}

/// The fault scenario's own checks, under the plan's names for the fields.
fn check_fault(at: &str, f: &Fault, bearers: usize) -> anyhow::Result<()> {
    let sc = repoint_emulator::Scenario {
        faults: vec![f.clone()],
    };
    sc.validate(&[(SwitchId::new("sw-001").expect("valid"), bearers)])
        .map_err(|e| anyhow::anyhow!("`{at}.{}`: {}", e.field.trim_start_matches("fault[0]."), e.reason))
}

pub fn parse_in(text: &str, dir: &std::path::Path) -> anyhow::Result<Plan> {
    let mut plan: Plan =
        repoint_emulator::scenario::from_toml_at(text).map_err(|e| anyhow::anyhow!("`{}`: {}", e.field, e.reason))?;
    plan.dir = dir.to_path_buf();
    let switches = plan_switches(&plan)?;
    interval_ok("throw_interval_s", plan.throw_interval_s)?;
    plan.truth
        .spec()
        .validate("truth")
        .map_err(|e| anyhow::anyhow!("`{}`: {}", e.field, e.reason))?;
    let h = &plan.healthy;
    ensure!(
        !h.ambient_c.is_empty() && !h.supply_v.is_empty(),
        "`healthy.ambient_c` and `healthy.supply_v`: need at least one value each"
    );
    let swing = plan.truth.ambient.map_or(0.0, |a| a.swing_c);
    for &v in &h.ambient_c {
        ambient_ok("healthy.ambient_c", v, swing)?;
    }
    for &v in &h.supply_v {
        ensure!(
            v.is_finite() && (1.0..=600.0).contains(&v),
            "`healthy.supply_v`: must be 1 to 600 V, got {v}"
        );
    }
    ensure!(
        h.switches <= 10_000,
        "`healthy.switches`: at most 10000, got {}",
        h.switches
    );
    ensure!(
        h.throws <= 100_000,
        "`healthy.throws`: at most 100000, got {}",
        h.throws
    );
    if let Some(i) = h.throw_interval_s {
        interval_ok("healthy.throw_interval_s", i)?;
    }
    let (hdef, _) = switches.pair(h.twin.as_ref(), h.truth.as_ref());
    plan.truth.network.validate("truth", hdef.bearers.len())?;
    if let Some(n) = &h.network {
        n.validate("healthy", hdef.bearers.len())?;
    }
    for (i, c) in plan.cases.iter().enumerate() {
        let at = format!("case[{i}]");
        let (def, base) = switches.pair(c.twin.as_ref(), c.truth.as_ref());
        let bearers = def.bearers.len();
        ensure!(
            base.bearers.len() == bearers,
            "`{at}.truth`: has {} bearers, the twin's definition {bearers}",
            base.bearers.len()
        );
        if let Some(n) = &c.network {
            n.validate(&at, bearers)?;
        }
        if let Some(b) = c.bearer {
            ensure!(
                b.index() < bearers,
                "`{at}.bearer`: bearer {b} does not exist (the switch has {bearers})"
            );
        }
        ensure!(
            !(c.every_bearer && c.bearer.is_some()),
            "`{at}.every_bearer`: give either a bearer or every_bearer, not both"
        );
        ensure!(!c.magnitudes.is_empty(), "`{at}.magnitudes`: give at least one");
        ensure!(
            c.throws > 0 && c.throws <= 100_000,
            "`{at}.throws`: must be 1 to 100000, got {}",
            c.throws
        );
        if let Some(i) = c.throw_interval_s {
            interval_ok(&format!("{at}.throw_interval_s"), i)?;
        }
        ambient_ok(&format!("{at}.ambient_c"), c.ambient_c, swing)?;
        ensure!(
            c.start_throw <= 100_000 && c.ramp_throws <= 100_000,
            "`{at}.start_throw`, `{at}.ramp_throws`: at most 100000"
        );
        ensure!(
            c.supply_v.is_finite() && (1.0..=600.0).contains(&c.supply_v),
            "`{at}.supply_v`: must be 1 to 600 V, got {}",
            c.supply_v
        );
        match c.kind {
            Some(FaultKind::SupplySag) | None => {}
            Some(_) if c.bearer.is_none() && !c.every_bearer => {
                bail!("`{at}.bearer`: this fault kind needs a bearer (or every_bearer = true)")
            }
            Some(_) => {}
        }
        if let Some(kind) = c.kind {
            let b = c.bearer.or(c.every_bearer.then_some(BearerNumber::FIRST));
            for &m in &c.magnitudes {
                check_fault(&format!("{at} (magnitude {m})"), &c.fault(kind, b, m), bearers)?;
            }
        }
        for (j, f) in c.also.iter().enumerate() {
            check_fault(&format!("{at}.also[{j}]"), &Case::also_fault(f), bearers)?;
        }
    }
    Ok(plan)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A twin that has every bearer working (it has heard of no trip) against a
    /// truth whose bearer 2 has been off for the last two throws (from throw 4 of
    /// 5): named; off for the last throw only, or working: not.
    #[test]
    fn a_bearer_on_the_wrong_side_of_working_is_named_after_two_throws() {
        let sw = repoint_plant::presets::case_study();
        let twin = Twin::new(&"site-1/sw-001".parse().expect("valid"), 0, sw, &TwinConfig::default()).expect("twin");
        let off_since = |since: u32| vec![(true, 0), (false, since), (true, 0)];
        assert_eq!(
            working_against_truth(&twin, &off_since(4), 5),
            vec!["bearer 2 taken as working while its drive is off".to_string()]
        );
        assert!(
            working_against_truth(&twin, &off_since(5), 5).is_empty(),
            "a throw to see it"
        );
        assert!(working_against_truth(&twin, &[(true, 0); 3], 5).is_empty());
    }

    /// A margin verdict decided the wrong way fails the targets; an uncertain one
    /// and a right one do not.
    #[test]
    fn a_margin_decided_wrongly_fails_the_targets() {
        let row = |truth_throws: bool, twin_throws: bool, twin_uncertain: bool| MarginRow {
            run: "healthy-1".into(),
            scenario: "without bearer 1".into(),
            truth_throws,
            twin_throws,
            twin_uncertain,
            bearers: vec![],
        };
        let report = |rows: Vec<MarginRow>| Report {
            margins: rows,
            ..Report::default()
        };
        assert!(report(vec![row(true, true, false), row(false, true, true)]).meets_targets());
        let wrong = report(vec![row(true, true, false), row(false, true, false)]);
        assert!(!wrong.meets_targets());
        assert!(wrong.margins_table().contains("| 1 |"), "{}", wrong.margins_table());
    }
}
