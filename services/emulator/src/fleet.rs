//! A fleet of emulated switches, run offline (as fast as possible, no network) or
//! online (in real time, publishing over Zenoh).

use std::time::{Duration, Instant};

use repoint_api::{
    BearerNumber, CommandMessage, Encoding, EventMessage, SiteId, SwitchId, TelemetryBatch, encode_telemetry, keys,
};
use repoint_bus::CongestionControl;
use repoint_bus::{BusConfig, telemetry_publisher};
use serde::{Deserialize, Serialize};

use crate::EmulatorError;
use crate::scenario::Scenario;
use crate::sensors::SensorParams;
use crate::switch::{EmulatedSwitch, Output};

/// 2026-01-01T00:00:00Z, the clock origin of offline runs (so a seed fixes every byte).
pub const OFFLINE_EPOCH_NS: i64 = 1_767_225_600_000_000_000;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FleetConfig {
    pub switches: usize,
    pub sites: usize,
    /// Switch preset every emulated switch uses.
    pub preset: String,
    /// Sample rate, Hz (the plant steps once per sample).
    pub rate_hz: f64,
    /// Samples per published batch.
    pub batch_samples: usize,
    pub seed: u64,
    /// Time between scheduled throws of each switch, s.
    pub throw_interval_s: f64,
    pub encoding: EncodingName,
    pub sensors: SensorParams,
    /// Switch `i` throws first at 0.5 s + (0.37 i s mod this), so the fleet
    /// does not move in lockstep (default: the throw interval, at most 5 s).
    pub stagger_s: Option<f64>,
    /// Online, an INFO line of what has been published every this many seconds.
    pub progress_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EncodingName {
    Json,
    Binary,
}

impl From<EncodingName> for Encoding {
    fn from(e: EncodingName) -> Self {
        match e {
            EncodingName::Json => Encoding::Json,
            EncodingName::Binary => Encoding::Binary,
        }
    }
}

impl Default for FleetConfig {
    fn default() -> Self {
        Self {
            switches: 3,
            sites: 1,
            preset: "case-study-mainline".into(),
            rate_hz: 1000.0,
            batch_samples: 10,
            seed: 1,
            throw_interval_s: 10.0,
            encoding: EncodingName::Binary,
            sensors: SensorParams::default(),
            stagger_s: None,
            progress_s: None,
        }
    }
}

impl FleetConfig {
    pub fn validate(&self) -> Result<(), EmulatorError> {
        let bad = |field: &str, reason: String| {
            Err(EmulatorError::Config {
                field: field.into(),
                reason,
            })
        };
        if self.switches == 0 || self.switches > 10_000 {
            return bad("switches", format!("must be 1 to 10000, got {}", self.switches));
        }
        if self.sites == 0 || self.sites > self.switches {
            return bad(
                "sites",
                format!("must be 1 to the number of switches, got {}", self.sites),
            );
        }
        if !(100.0..=10_000.0).contains(&self.rate_hz) {
            return bad("rate_hz", format!("must be 100 to 10000 Hz, got {}", self.rate_hz));
        }
        if self.batch_samples == 0 || self.batch_samples > repoint_api::telemetry::MAX_SAMPLES {
            return bad(
                "batch_samples",
                format!("must be 1 to 1000, got {}", self.batch_samples),
            );
        }
        if let Some(s) = self.stagger_s
            && !(s > 0.0 && s <= 86_400.0)
        {
            return bad("stagger_s", format!("must be > 0 s and at most a day, got {s}"));
        }
        if self.throw_interval_s.is_nan() || self.throw_interval_s < 1.0 {
            return bad(
                "throw_interval_s",
                format!("must be >= 1 s, got {}", self.throw_interval_s),
            );
        }
        Ok(())
    }

    pub fn switch_id(i: usize) -> SwitchId {
        SwitchId::new(&format!("sw-{:03}", i + 1)).expect("`sw-` and digits is an id")
    }

    pub fn site_id(&self, i: usize) -> SiteId {
        SiteId::new(&format!("site-{}", i % self.sites + 1)).expect("`site-` and digits is an id")
    }

    /// Build the fleet; switch `i` gets seed `seed + i` and throws first at a
    /// staggered time so the fleet does not move in lockstep.
    pub fn build(&self, scenario: &Scenario, start_t_ns: i64) -> Result<Vec<EmulatedSwitch>, EmulatorError> {
        self.validate()?;
        let switch = repoint_plant::presets::preset(&self.preset)?;
        let ids: Vec<(SwitchId, usize)> = (0..self.switches)
            .map(|i| (Self::switch_id(i), switch.bearers.len()))
            .collect();
        scenario.validate(&ids)?;
        (0..self.switches)
            .map(|i| {
                let id = Self::switch_id(i);
                let faults = scenario
                    .faults
                    .iter()
                    .filter(|f| f.switch == id.as_str())
                    .cloned()
                    .collect();
                let stagger = self.stagger_s.unwrap_or(self.throw_interval_s.min(5.0));
                let first = 0.5 + (i as f64 * 0.37) % stagger;
                Ok(EmulatedSwitch::new(
                    self.site_id(i),
                    id,
                    switch.clone(),
                    self.rate_hz,
                    self.batch_samples,
                    self.sensors.clone(),
                    faults,
                    self.seed.wrapping_add(i as u64),
                    self.throw_interval_s,
                    first,
                    start_t_ns,
                )?)
            })
            .collect()
    }
}

/// Run `fleet` for `duration_s` of emulated time as fast as possible, handing every
/// batch and event to the sinks.
pub fn run_offline(
    fleet: &mut [EmulatedSwitch],
    duration_s: f64,
    rate_hz: f64,
    mut on_batch: impl FnMut(&TelemetryBatch),
    mut on_event: impl FnMut(&EventMessage),
) -> Result<(), EmulatorError> {
    let steps = (duration_s * rate_hz).round() as u64;
    let mut out = Output::default();
    for _ in 0..steps {
        for sw in fleet.iter_mut() {
            sw.step(&mut out)?;
            out.batches.iter().for_each(&mut on_batch);
            out.events.iter().for_each(&mut on_event);
            out.clear();
        }
    }
    Ok(())
}

/// What an online run did.
#[derive(Debug, Default, Clone, Copy, PartialEq, Serialize)]
pub struct RunStats {
    pub batches: u64,
    pub samples: u64,
    pub events: u64,
    pub commands: u64,
    pub rejected_commands: u64,
    /// Batch periods that started late by more than one period.
    pub overruns: u64,
    /// Batches not published: their encoding refused them (a non-finite value
    /// in JSON), named in a warning.
    pub unencodable: u64,
    /// Time publishing ran, s (after the session opened and every key was
    /// declared, before they are undeclared).
    pub running_s: f64,
}

/// Phases of the batch period the fleet's switches publish at.
const PUBLISH_SLICES: usize = 10;

/// Run the fleet in real time, publishing over Zenoh, until `duration` passes (if
/// given) or `stop` resolves; an INFO line every `cfg.progress_s`, if set.
pub async fn run_online(
    cfg: &FleetConfig,
    scenario: &Scenario,
    bus: &BusConfig,
    duration: Option<Duration>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<RunStats, EmulatorError> {
    let start_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(OFFLINE_EPOCH_NS, |d| d.as_nanos() as i64);
    let mut fleet = cfg.build(scenario, start_ns)?;
    let session = repoint_bus::open(bus).await?;
    let enc: Encoding = cfg.encoding.into();
    let mut publishers = Vec::new();
    let mut event_pubs = Vec::new();
    for sw in &fleet {
        let mut per_bearer = Vec::new();
        for b in BearerNumber::first(sw.sim().bearers().len()) {
            per_bearer.push(
                telemetry_publisher(
                    &session,
                    keys::telemetry(&sw.site, &sw.id, b),
                    enc,
                    CongestionControl::Drop,
                )
                .await?,
            );
        }
        publishers.push(per_bearer);
        event_pubs.push(
            session
                .declare_publisher(keys::events(&sw.site, &sw.id))
                .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                .await
                .map_err(|e| EmulatorError::Bus(repoint_bus::describe(e)))?,
        );
    }
    // Each switch hears its own command key, as a controller does (and as the
    // site router's access control allows: no wildcard over sites).
    let mut commands = Vec::with_capacity(fleet.len());
    for sw in &fleet {
        commands.push(
            session
                .declare_subscriber(keys::command(&sw.site, &sw.id))
                .with(zenoh::handlers::FifoChannel::new(64))
                .await
                .map_err(|e| EmulatorError::Bus(repoint_bus::describe(e)))?,
        );
    }
    let period = Duration::from_secs_f64(cfg.batch_samples as f64 / cfg.rate_hz);
    // Real controllers are not in step: each switch publishes at its own phase
    // of the batch period (one of `slices`), so a large fleet sends a steady
    // stream rather than one burst a period that overflows a link's queue.
    let slices = PUBLISH_SLICES.min(fleet.len()).max(1);
    let mut tick = tokio::time::interval(period / slices as u32);
    let mut slice = 0usize;
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Burst);
    let began = Instant::now();
    let mut said = began;
    let mut stats = RunStats::default();
    let mut out = Output::default();
    tokio::pin!(stop);
    loop {
        if let Some(every) = cfg.progress_s
            && said.elapsed().as_secs_f64() >= every
        {
            said = Instant::now();
            tracing::info!(
                "emulated {:.0} s: {} switches, {} throws, {} samples in {} batches, {} late periods",
                began.elapsed().as_secs_f64(),
                fleet.len(),
                fleet.iter().map(|s| u64::from(s.throws())).sum::<u64>(),
                stats.samples,
                stats.batches,
                stats.overruns
            );
        }
        tokio::select! {
            _ = &mut stop => break,
            t = tick.tick() => {
                if t.elapsed() > period {
                    stats.overruns += 1;
                }
            }
        }
        if duration.is_some_and(|d| began.elapsed() >= d) {
            break;
        }
        for sub in &commands {
            while let Ok(Some(sample)) = sub.try_recv() {
                handle_command(&mut fleet, &sample, &mut stats);
            }
        }
        slice = (slice + 1) % slices;
        for (i, sw) in fleet.iter_mut().enumerate().filter(|(i, _)| i % slices == slice) {
            for _ in 0..cfg.batch_samples {
                sw.step(&mut out)?;
            }
            for batch in &out.batches {
                stats.batches += 1;
                stats.samples += batch.samples.len() as u64;
                let payload = match encode_telemetry(batch, enc) {
                    Ok(p) => p,
                    Err(e) => {
                        // One switch's bad batch stops no other's publishing.
                        if stats.unencodable == 0 {
                            tracing::warn!(
                                "{}/{} bearer {}: batch not published: {e}",
                                batch.site,
                                batch.switch,
                                batch.bearer
                            );
                        }
                        stats.unencodable += 1;
                        continue;
                    }
                };
                publishers[i][batch.bearer.index()]
                    .put(payload)
                    .await
                    .map_err(|e| EmulatorError::Bus(repoint_bus::describe(e)))?;
            }
            for ev in &out.events {
                stats.events += 1;
                let payload = serde_json::to_vec(ev).map_err(|e| EmulatorError::Bus(format!("event: {e}")))?;
                event_pubs[i]
                    .put(payload)
                    .await
                    .map_err(|e| EmulatorError::Bus(repoint_bus::describe(e)))?;
            }
            out.clear();
        }
    }
    stats.running_s = began.elapsed().as_secs_f64();
    for p in publishers.into_iter().flatten() {
        let _ = p.undeclare().await;
    }
    let _ = session.close().await;
    Ok(stats)
}

fn handle_command(fleet: &mut [EmulatedSwitch], sample: &zenoh::sample::Sample, stats: &mut RunStats) {
    let key = repoint_api::Key::parse(sample.key_expr().as_str());
    let msg = CommandMessage::decode(&sample.payload().to_bytes());
    match (key, msg) {
        (Ok(repoint_api::Key::Command { site, switch }), Ok(cmd)) => {
            match fleet.iter_mut().find(|s| s.site == site && s.id == switch) {
                Some(sw) => {
                    sw.request_throw(cmd.throw_to, Some(cmd.request_id));
                    stats.commands += 1;
                }
                None => stats.rejected_commands += 1,
            }
        }
        _ => stats.rejected_commands += 1,
    }
}
