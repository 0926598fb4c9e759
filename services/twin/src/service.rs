//! The running service: registry of twins, ingest, store writer, maintenance.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

use repoint_api::{Alarm, AlarmMessage, EventMessage, TelemetryBatch};
use repoint_plant::{Switch, SwitchParams};
use tokio::sync::{RwLock, broadcast, mpsc, oneshot, watch};
use tokio::task::JoinHandle;

use crate::config::{ServiceConfig, SwitchRegistration};
use crate::metrics::Metrics;
use crate::store::{Store, StoreError, StoredSwitch};
use crate::writer::{StoreMsg, WriterConfig};
use repoint_twin_core::view::ViewSink;
use repoint_twin_core::{Twin, TwinOutput, TwinStatus};

pub fn now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// Why a registration was refused.
#[derive(Debug, thiserror::Error)]
#[error("`{field}`: {reason}")]
pub struct RegistrationError {
    pub field: String,
    pub reason: String,
}

/// Build the switch a registration describes.
pub fn switch_of(reg: &SwitchRegistration) -> Result<(Switch, Option<String>), RegistrationError> {
    let bad = |field: &str, reason: String| RegistrationError {
        field: field.into(),
        reason,
    };
    repoint_api::keys::validate_id("site", &reg.site).map_err(|e| bad("site", e.detail))?;
    repoint_api::keys::validate_id("switch", &reg.switch).map_err(|e| bad("switch", e.detail))?;
    let mut params: SwitchParams = match (&reg.params, &reg.preset) {
        (Some(p), _) => serde_json::from_value(p.clone()).map_err(|e| bad("params", e.to_string()))?,
        (None, Some(name)) => {
            repoint_plant::presets::preset(name)
                .map_err(|e| bad("preset", e.reason))?
                .params
        }
        (None, None) => return Err(bad("preset", "give a preset name or full params".into())),
    };
    if let Some(l) = &reg.layout {
        params.layout = l.parse().map_err(|e: String| bad("layout", e))?;
    }
    let preset = if reg.params.is_none() { reg.preset.clone() } else { None };
    let sw = Switch::new(params).map_err(|e| bad(&format!("params.{}", e.field), e.reason))?;
    Ok((sw, preset))
}

pub enum TwinMsg {
    Batch(TelemetryBatch),
    Event(EventMessage),
    /// Step through what is held, write a checkpoint now, and say when it is
    /// stored (shutdown, retirement).
    Checkpoint(oneshot::Sender<()>),
    /// Maintenance was done: learn the baseline again.
    Maintenance,
}

pub struct SwitchHandle {
    pub registration: SwitchRegistration,
    pub switch: Switch,
    pub tx: mpsc::Sender<TwinMsg>,
    pub status: watch::Receiver<TwinStatus>,
    task: JoinHandle<()>,
    /// This switch's telemetry keys, declared on the bus (undeclared on drop).
    bus_keys: Vec<zenoh::key_expr::KeyExpr<'static>>,
}

pub type Registry = RwLock<HashMap<(String, String), SwitchHandle>>;

pub struct Service {
    pub config: ServiceConfig,
    pub store: Store,
    pub metrics: Arc<Metrics>,
    pub registry: Registry,
    /// Alarm changes, for the Zenoh publisher and anyone else listening.
    pub alarm_events: broadcast::Sender<AlarmMessage>,
    /// Where twins show their state (Rerun), if anywhere.
    pub view: Option<Arc<dyn ViewSink>>,
    store_tx: mpsc::Sender<StoreMsg>,
    /// The Zenoh session telemetry arrives on, once open.
    bus: std::sync::OnceLock<zenoh::Session>,
}

impl Service {
    /// Open the store, start its writer, and host every stored and configured switch.
    pub async fn start(
        config: ServiceConfig,
        view: Option<Arc<dyn ViewSink>>,
    ) -> Result<(Arc<Self>, JoinHandle<()>), crate::ServeError> {
        let store = Store::open(&config.database, config.database_max_mib).await?;
        let metrics = Arc::new(Metrics::default());
        let (store_tx, store_rx) = mpsc::channel(config.store_queue);
        let (alarm_events, _) = broadcast::channel(ALARM_EVENTS);
        let writer = tokio::spawn(crate::writer::run(
            store.clone(),
            store_rx,
            metrics.clone(),
            alarm_events.clone(),
            WriterConfig {
                batch_rows: config.store_batch_rows,
                flush_every: Duration::from_millis(config.store_flush_ms),
                backlog_rows: config.store_backlog_rows,
            },
        ));
        let svc = Arc::new(Self {
            store,
            metrics,
            registry: RwLock::new(HashMap::new()),
            alarm_events,
            view,
            store_tx,
            config: config.clone(),
            bus: std::sync::OnceLock::new(),
        });
        for reg in &config.switches {
            let (sw, preset) = switch_of(reg)
                .map_err(|e| crate::ServeError::Config(format!("switches: {}/{}: {e}", reg.site, reg.switch)))?;
            svc.store.upsert_switch(&stored(reg, &sw, preset)?, now_ns()).await?;
        }
        for s in svc.store.active_switches().await? {
            let reg = SwitchRegistration {
                site: s.site.clone(),
                switch: s.switch.clone(),
                preset: s.preset.clone(),
                params: serde_json::from_str(&s.params_json).ok(),
                layout: None,
                replace: false,
            };
            match switch_of(&reg) {
                Ok((sw, _)) => svc.host(reg, sw).await?,
                Err(e) => tracing::warn!("stored switch {}/{} not hosted: {e}", s.site, s.switch),
            }
        }
        Ok((svc, writer))
    }

    /// Telemetry arrives on `session` from now on: declare every hosted
    /// switch's keys there (and every later one's as it is hosted).
    pub async fn attach_bus(&self, session: zenoh::Session) -> Result<(), repoint_bus::BusError> {
        // Under the registry's lock, so a switch hosted meanwhile is not missed.
        let mut reg = self.registry.write().await;
        self.bus
            .set(session)
            .map_err(|_| repoint_bus::BusError::Zenoh("a bus is already attached".into()))?;
        for h in reg.values_mut() {
            h.bus_keys = self.declare_keys(&h.registration, &h.switch).await;
        }
        Ok(())
    }

    /// A switch's telemetry keys, declared on the bus if one is attached. Only
    /// a saving is lost if that fails (as while the session closes): said, and
    /// the switch hosted all the same.
    async fn declare_keys(&self, reg: &SwitchRegistration, sw: &Switch) -> Vec<zenoh::key_expr::KeyExpr<'static>> {
        let Some(session) = self.bus.get() else {
            return Vec::new();
        };
        let keys = (1..=repoint_api::keys::MAX_BEARERS)
            .take(sw.bearers.len())
            .map(|b| repoint_api::keys::telemetry(&reg.site, &reg.switch, b));
        repoint_bus::expect_keys(session, keys).await.unwrap_or_else(|e| {
            tracing::warn!(
                "{}/{}: telemetry keys not declared ({e}); routed uncached",
                reg.site,
                reg.switch
            );
            Vec::new()
        })
    }

    /// Register (or re-register) a switch and start its twin.
    pub async fn register(&self, reg: SwitchRegistration) -> Result<(), crate::ServeError> {
        let (sw, preset) = switch_of(&reg).map_err(crate::ServeError::Registration)?;
        self.store.upsert_switch(&stored(&reg, &sw, preset)?, now_ns()).await?;
        self.retire(&reg.site, &reg.switch).await;
        let params = serde_json::to_value(&sw.params).map_err(|e| StoreError::Encode(format!("switch params: {e}")))?;
        let reg = SwitchRegistration {
            params: Some(params),
            ..reg
        };
        self.host(reg, sw).await
    }

    /// Decommission: the twin stops (after a last checkpoint); its history stays.
    pub async fn decommission(&self, site: &str, switch: &str) -> Result<bool, StoreError> {
        let found = self.store.decommission(site, switch, now_ns()).await?;
        self.retire(site, switch).await;
        Ok(found)
    }

    async fn retire(&self, site: &str, switch: &str) {
        let handle = self
            .registry
            .write()
            .await
            .remove(&(site.to_string(), switch.to_string()));
        if let Some(h) = handle {
            let (tx, rx) = oneshot::channel();
            if h.tx.send(TwinMsg::Checkpoint(tx)).await.is_ok() {
                let _ = tokio::time::timeout(Duration::from_secs(5), rx).await;
            }
            h.task.abort();
            self.metrics.twins.fetch_sub(1, Relaxed);
        }
    }

    async fn host(&self, reg: SwitchRegistration, sw: Switch) -> Result<(), crate::ServeError> {
        let key = self.store.switch_key(&reg.site, &reg.switch).await?;
        let mut twin = Twin::new(&reg.site, &reg.switch, key, sw.clone(), &self.config.twin())
            .map_err(|e| crate::ServeError::Config(e.to_string()))?;
        if let Some(json) = self.store.load_checkpoint(&reg.site, &reg.switch).await? {
            match twin.restore_json(&json) {
                Ok(()) => tracing::info!("{}/{}: resumed from checkpoint", reg.site, reg.switch),
                Err(e) => tracing::warn!("{}/{}: {e}; starting fresh", reg.site, reg.switch),
            }
        }
        if let Some(v) = &self.view {
            twin.set_view(v.clone(), &self.config.rerun);
        }
        let (tx, rx) = mpsc::channel(self.config.twin_queue_batches);
        let (status_tx, status_rx) = watch::channel(twin.status());
        let task = tokio::spawn(twin_actor(
            twin,
            rx,
            status_tx,
            self.store_tx.clone(),
            self.metrics.clone(),
            self.config.checkpoint_interval_s,
        ));
        let mut registry = self.registry.write().await;
        let bus_keys = self.declare_keys(&reg, &sw).await;
        registry.insert(
            (reg.site.clone(), reg.switch.clone()),
            SwitchHandle {
                registration: reg,
                switch: sw,
                tx,
                status: status_rx,
                task,
                bus_keys,
            },
        );
        self.metrics.twins.fetch_add(1, Relaxed);
        Ok(())
    }

    /// Route one received telemetry sample (already decoded) to its twin.
    pub async fn route(&self, batch: TelemetryBatch) {
        let reg = self.registry.read().await;
        let Some(h) = reg.get(&(batch.site.clone(), batch.switch.clone())) else {
            self.metrics.unregistered.fetch_add(1, Relaxed);
            return;
        };
        // A bearer the switch does not have is dropped here, counted, never
        // counted as accepted.
        if usize::from(batch.bearer) > h.switch.bearers.len() {
            self.metrics.dropped_unknown_bearer.fetch_add(1, Relaxed);
            return;
        }
        let n = batch.samples.len() as u64;
        let last_t = batch.samples.last().map_or(0, |s| s.t_ns);
        match h.tx.try_send(TwinMsg::Batch(batch)) {
            Ok(()) => {
                self.metrics.batches.fetch_add(1, Relaxed);
                self.metrics.samples.fetch_add(n, Relaxed);
                self.metrics.last_sample_t_ns.fetch_max(last_t, Relaxed);
            }
            Err(_) => {
                self.metrics.dropped_overload.fetch_add(1, Relaxed);
            }
        }
    }

    /// Route one received event (already decoded) to its twin. Events are few and
    /// matter (a trip, a command), so this waits for queue space rather than drop.
    pub async fn route_event(&self, event: EventMessage) {
        let tx = {
            let reg = self.registry.read().await;
            match reg.get(&(event.site.clone(), event.switch.clone())) {
                Some(h) => h.tx.clone(),
                None => {
                    self.metrics.unregistered.fetch_add(1, Relaxed);
                    return;
                }
            }
        };
        if tx.send(TwinMsg::Event(event)).await.is_ok() {
            self.metrics.events.fetch_add(1, Relaxed);
        }
    }

    /// Acknowledge alarm `id` of a switch; `None` if it has no such alarm.
    pub async fn acknowledge(&self, site: &str, switch: &str, id: i64) -> Result<Option<Alarm>, StoreError> {
        let now = now_ns();
        let alarm = self.store.acknowledge_alarm(site, switch, id, now).await?;
        if let Some(a) = &alarm {
            let _ = self.alarm_events.send(alarm_message(site, switch, now, a.clone()));
        }
        Ok(alarm)
    }

    /// Record maintenance of a switch: its twin learns a new baseline. False if
    /// the switch is not hosted here.
    pub async fn record_maintenance(&self, site: &str, switch: &str, note: &str) -> Result<bool, StoreError> {
        let tx = match self.registry.read().await.get(&(site.to_string(), switch.to_string())) {
            Some(h) => h.tx.clone(),
            None => return Ok(false),
        };
        self.store.record_maintenance(site, switch, now_ns(), note).await?;
        Ok(tx.send(TwinMsg::Maintenance).await.is_ok())
    }

    /// Checkpoint every twin and flush the store: for shutdown. The twins
    /// checkpoint at once, all together, under one deadline (a failing store
    /// keeps each waiting for its flush).
    pub async fn flush(&self) {
        let handles: Vec<mpsc::Sender<TwinMsg>> = self.registry.read().await.values().map(|h| h.tx.clone()).collect();
        let all = async {
            // Every twin is asked first, so they checkpoint together.
            let mut waiting = Vec::new();
            for tx in handles {
                let (done, rx) = oneshot::channel();
                if tx.send(TwinMsg::Checkpoint(done)).await.is_ok() {
                    waiting.push(rx);
                }
            }
            for rx in waiting {
                let _ = rx.await;
            }
            let (done, rx) = oneshot::channel();
            if self.store_tx.send(StoreMsg::Flush(done)).await.is_ok() {
                let _ = rx.await;
            }
        };
        if tokio::time::timeout(SHUTDOWN_DEADLINE, all).await.is_err() {
            tracing::error!("shutdown: twins or store not flushed within {SHUTDOWN_DEADLINE:?}");
        }
    }

    /// Retention, forever, every `maintenance_interval_s`.
    pub async fn maintenance(self: Arc<Self>) {
        let every = Duration::from_secs_f64(self.config.maintenance_interval_s);
        loop {
            tokio::time::sleep(every).await;
            match self.store.apply_retention(&self.config.retention(now_ns())).await {
                Ok(done) if done.legacy_rows_moved > 0 => {
                    tracing::info!("retention: {} rows of the earlier layout moved", done.legacy_rows_moved)
                }
                Ok(_) => {}
                Err(e) => tracing::warn!("retention: {e}"),
            }
        }
    }
}

/// How long shutdown waits for every twin's checkpoint and the store's flush.
const SHUTDOWN_DEADLINE: Duration = Duration::from_secs(15);

/// Alarm changes held for slow listeners before the oldest are dropped.
const ALARM_EVENTS: usize = 1024;

pub(crate) fn alarm_message(site: &str, switch: &str, t_ns: i64, alarm: Alarm) -> AlarmMessage {
    AlarmMessage {
        version: repoint_api::VERSION,
        site: site.into(),
        switch: switch.into(),
        t_ns,
        alarm,
    }
}

fn stored(reg: &SwitchRegistration, sw: &Switch, preset: Option<String>) -> Result<StoredSwitch, StoreError> {
    Ok(StoredSwitch {
        site: reg.site.clone(),
        switch: reg.switch.clone(),
        preset,
        params_json: serde_json::to_string(&sw.params)
            .map_err(|e| StoreError::Encode(format!("switch params: {e}")))?,
    })
}

async fn twin_actor(
    mut twin: Twin,
    mut rx: mpsc::Receiver<TwinMsg>,
    status: watch::Sender<TwinStatus>,
    store: mpsc::Sender<StoreMsg>,
    metrics: Arc<Metrics>,
    checkpoint_s: f64,
) {
    let mut out = TwinOutput::default();
    let mut last_status = Instant::now();
    let mut checkpoints = tokio::time::interval(Duration::from_secs_f64(checkpoint_s));
    checkpoints.tick().await;
    // A checkpoint that does not serialise is never stored: the last good one stands.
    let save = |twin: &Twin| match twin.checkpoint_json() {
        Ok(json) => Some(StoreMsg::Checkpoint {
            site: twin.site.to_string(),
            switch: twin.switch.to_string(),
            t_ns: twin.last_t_ns().unwrap_or(0),
            json,
        }),
        Err(e) => {
            metrics.checkpoint_errors.fetch_add(1, Relaxed);
            tracing::error!("{}/{}: {e}; the previous checkpoint stands", twin.site, twin.switch);
            None
        }
    };
    let send_out = async |out: &mut TwinOutput| -> bool {
        if !out.rows.is_empty() && store.send(StoreMsg::Rows(std::mem::take(&mut out.rows))).await.is_err() {
            return false;
        }
        if !out.summaries.is_empty()
            && store
                .send(StoreMsg::Summaries(std::mem::take(&mut out.summaries)))
                .await
                .is_err()
        {
            return false;
        }
        // Throws are stored with their recordings, once the margin after each is over.
        out.throws.clear();
        for t in out.recordings.drain(..) {
            if store.send(StoreMsg::Throw(Box::new(t))).await.is_err() {
                return false;
            }
        }
        true
    };
    loop {
        if std::mem::take(&mut twin.health_changed) {
            let _ = store
                .send(StoreMsg::Health {
                    site: twin.site.to_string(),
                    switch: twin.switch.to_string(),
                    t_ns: twin.last_t_ns().unwrap_or_else(now_ns),
                    health: twin.health(),
                })
                .await;
            status.send_replace(twin.status());
        }
        tokio::select! {
            msg = rx.recv() => match msg {
                Some(TwinMsg::Batch(b)) => {
                    if let Err(e) = twin.ingest(&b, &mut out) {
                        metrics.dropped_unknown_bearer.fetch_add(1, Relaxed);
                        tracing::debug!("{}/{}: {e}", twin.site, twin.switch);
                    }
                    if !send_out(&mut out).await {
                        return;
                    }
                    if last_status.elapsed() > Duration::from_millis(50) {
                        status.send_replace(twin.status());
                        last_status = Instant::now();
                    }
                }
                Some(TwinMsg::Event(e)) => twin.event(&e),
                Some(TwinMsg::Maintenance) => twin.maintenance(),
                Some(TwinMsg::Checkpoint(done)) => {
                    // Nothing held is lost: step through it, gaps and all.
                    twin.flush(&mut out);
                    send_out(&mut out).await;
                    status.send_replace(twin.status());
                    if let Some(m) = save(&twin) {
                        let _ = store.send(m).await;
                    }
                    let (tx, rx) = oneshot::channel();
                    let _ = store.send(StoreMsg::Flush(tx)).await;
                    // A failing store keeps it; shutdown and retirement do not wait forever.
                    let _ = tokio::time::timeout(Duration::from_secs(10), rx).await;
                    let _ = done.send(());
                }
                None => return,
            },
            _ = checkpoints.tick() => {
                status.send_replace(twin.status());
                if let Some(m) = save(&twin) {
                    let _ = store.send(m).await;
                }
            }
        }
    }
}
