//! The running service: registry of twins, ingest, store writer, maintenance.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::{Duration, Instant};

use repoint_api::{Alarm, AlarmMessage, BearerNumber, EventMessage, SiteId, SwitchId, SwitchRef, TelemetryBatch};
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

pub type Registry = RwLock<HashMap<SwitchRef, SwitchHandle>>;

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
    /// The sites whose switches are hosted here: every site for a lone
    /// instance, the owned ones in a fleet (`crate::fleet`).
    sites: std::sync::RwLock<Hosting>,
    /// Where each hosted twin's state goes for the fleet's standbys, if in one.
    replicas: std::sync::OnceLock<mpsc::Sender<crate::fleet::ReplicaEvent>>,
}

/// Which sites an instance hosts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Hosting {
    Every,
    Only(std::collections::BTreeSet<SiteId>),
}

/// An ingest subscription: telemetry and events, each decoded, validated and
/// routed on a task of its own; stopped when dropped.
pub struct Ingest {
    tasks: [JoinHandle<()>; 2],
}

impl Ingest {
    pub fn stop(&self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

impl Drop for Ingest {
    fn drop(&mut self) {
        self.stop();
    }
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
            sites: std::sync::RwLock::new(if config.fleet.instance.is_some() {
                Hosting::Only(Default::default())
            } else {
                Hosting::Every
            }),
            replicas: std::sync::OnceLock::new(),
        });
        let before = svc.store.active_switches().await?;
        for reg in &config.switches {
            let (sw, preset) = switch_of(reg)
                .map_err(|e| crate::ServeError::Config(format!("switches: {}/{}: {e}", reg.site, reg.switch)))?;
            let row = stored(reg, &sw, preset)?;
            // The configuration is what is declared: it wins, but not silently
            // (a checkpoint learnt against another switch is then set aside; one
            // whose definition differs only in its tolerances is kept).
            if before
                .iter()
                .any(|s| s.site == row.site && s.switch == row.switch && replaced(s, &sw))
            {
                tracing::warn!(
                    "switches: {}/{}: the configuration's definition replaces the stored one (registered over REST or by an earlier configuration); the twin starts from the configuration's",
                    reg.site,
                    reg.switch
                );
            }
            svc.store.upsert_switch(&row, now_ns()).await?;
        }
        // In a fleet, a site's switches are hosted once it is owned.
        if svc.config.fleet.instance.is_none() {
            svc.host_stored(|_| true).await?;
        }
        Ok((svc, writer))
    }

    /// Host every stored active switch `which` picks that is not hosted yet.
    async fn host_stored(&self, which: impl Fn(&StoredSwitch) -> bool) -> Result<(), crate::ServeError> {
        for s in self.store.active_switches().await? {
            if !which(&s) || self.is_hosted(&SwitchRef::new(s.site.clone(), s.switch.clone())).await {
                continue;
            }
            let reg = SwitchRegistration {
                site: s.site.clone(),
                switch: s.switch.clone(),
                preset: s.preset.clone(),
                params: serde_json::from_str(&s.params_json).ok(),
                layout: None,
                replace: false,
            };
            match switch_of(&reg) {
                Ok((sw, _)) => self.host(reg, sw).await?,
                Err(e) => tracing::warn!("stored switch {}/{} not hosted: {e}", s.site, s.switch),
            }
        }
        Ok(())
    }

    pub async fn is_hosted(&self, id: &SwitchRef) -> bool {
        self.registry.read().await.contains_key(id)
    }

    /// Whether `site`'s switches are hosted here.
    pub fn serves(&self, site: &str) -> bool {
        match &*self.sites.read().unwrap_or_else(|p| p.into_inner()) {
            Hosting::Every => true,
            Hosting::Only(s) => s.contains(site),
        }
    }

    /// The sites hosted here; `None`: every site (a lone instance).
    pub fn served_sites(&self) -> Option<Vec<SiteId>> {
        match &*self.sites.read().unwrap_or_else(|p| p.into_inner()) {
            Hosting::Every => None,
            Hosting::Only(s) => Some(s.iter().cloned().collect()),
        }
    }

    /// Host `site` from now on: every stored switch of it.
    pub async fn host_site(&self, site: &SiteId) -> Result<(), crate::ServeError> {
        if let Hosting::Only(s) = &mut *self.sites.write().unwrap_or_else(|p| p.into_inner()) {
            s.insert(site.clone());
        }
        self.host_stored(|s| s.site == *site).await
    }

    /// Stop hosting `site`: each of its twins checkpoints (its replica goes out
    /// with it) and stops; their history stays.
    pub async fn retire_site(&self, site: &SiteId) {
        if let Hosting::Only(s) = &mut *self.sites.write().unwrap_or_else(|p| p.into_inner()) {
            s.remove(site);
        }
        let handles: Vec<(SwitchRef, SwitchHandle)> = {
            let mut reg = self.registry.write().await;
            let keys: Vec<_> = reg.keys().filter(|k| k.site == *site).cloned().collect();
            keys.into_iter()
                .filter_map(|k| reg.remove(&k).map(|h| (k, h)))
                .collect()
        };
        let txs: Vec<mpsc::Sender<TwinMsg>> = handles.iter().map(|(_, h)| h.tx.clone()).collect();
        if tokio::time::timeout(SHUTDOWN_DEADLINE, checkpoint_all(txs))
            .await
            .is_err()
        {
            tracing::error!("site {site}: twins not checkpointed within {SHUTDOWN_DEADLINE:?}");
        }
        for (SwitchRef { site, switch }, h) in handles {
            h.task.abort();
            self.metrics.twins.fetch_sub(1, Relaxed);
            self.replicate(crate::fleet::ReplicaEvent::Retired {
                site,
                switch,
                decommissioned: false,
            })
            .await;
        }
    }

    /// Twins send their state to `tx` from now on (a fleet's replicator).
    pub fn replicate_to(&self, tx: mpsc::Sender<crate::fleet::ReplicaEvent>) {
        let _ = self.replicas.set(tx);
    }

    /// A twin's coming and going: never dropped (every later update of its
    /// replica depends on it), so this waits for room.
    async fn replicate(&self, ev: crate::fleet::ReplicaEvent) {
        if let Some(tx) = self.replicas.get()
            && tx.send(ev).await.is_err()
        {
            self.metrics.replicas_dropped.fetch_add(1, Relaxed);
        }
    }

    /// Subscribe to `telemetry_key` and `events_key` and route what arrives.
    pub async fn ingest(
        self: &Arc<Self>,
        session: &zenoh::Session,
        telemetry_key: &str,
        events_key: &str,
    ) -> Result<Ingest, repoint_bus::BusError> {
        let sub = repoint_bus::telemetry_subscriber(session, telemetry_key, self.config.bus.recovery).await?;
        let svc = self.clone();
        let telemetry = tokio::spawn(async move {
            let mut said = SampledByKey::default();
            while let Ok(sample) = sub.recv_async().await {
                match repoint_bus::decode(&sample).and_then(|b| b.check_received(now_ns()).map(|()| b)) {
                    Ok(batch) => svc.route(batch).await,
                    Err(e) => {
                        svc.metrics.rejects.add(e.reason);
                        let key = sample.key_expr().as_str();
                        said.say(key, |more| tracing::warn!("refused telemetry on {key}: {e}{more}"));
                    }
                }
            }
        });
        let events = session
            .declare_subscriber(events_key.to_string())
            .with(zenoh::handlers::FifoChannel::new(1024))
            .await
            .map_err(|e| repoint_bus::BusError::Zenoh(repoint_bus::describe(e)))?;
        let svc = self.clone();
        let events = tokio::spawn(async move {
            let mut said = SampledByKey::default();
            while let Ok(sample) = events.recv_async().await {
                let key = sample.key_expr().as_str();
                match EventMessage::decode(&sample.payload().to_bytes(), Some(key))
                    .and_then(|e| e.check_received(now_ns()).map(|()| e))
                {
                    Ok(ev) => svc.route_event(ev).await,
                    Err(e) => {
                        svc.metrics.event_rejects.add(e.reason);
                        said.say(key, |more| tracing::warn!("refused event on {key}: {e}{more}"));
                    }
                }
            }
        });
        Ok(Ingest {
            tasks: [telemetry, events],
        })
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
        let keys =
            BearerNumber::first(sw.bearers.len()).map(|b| repoint_api::keys::telemetry(&reg.site, &reg.switch, b));
        repoint_bus::expect_keys(session, keys).await.unwrap_or_else(|e| {
            tracing::warn!(
                "{}/{}: telemetry keys not declared ({e}); routed uncached",
                reg.site,
                reg.switch
            );
            Vec::new()
        })
    }

    /// Register (or re-register) a switch and start its twin. In a fleet, a
    /// switch of a site not owned here is stored and announced, and hosted by
    /// whichever instance claims the site.
    pub async fn register(&self, reg: SwitchRegistration) -> Result<(), crate::ServeError> {
        let (sw, preset) = switch_of(&reg).map_err(crate::ServeError::Registration)?;
        self.store.upsert_switch(&stored(&reg, &sw, preset)?, now_ns()).await?;
        let params = serde_json::to_value(&sw.params).map_err(|e| StoreError::Encode(format!("switch params: {e}")))?;
        let reg = SwitchRegistration {
            params: Some(params),
            ..reg
        };
        if !self.serves(&reg.site) {
            self.replicate(crate::fleet::ReplicaEvent::Registered(Box::new(reg)))
                .await;
            return Ok(());
        }
        self.retire(&reg.id(), false).await;
        self.host(reg, sw).await
    }

    /// Store a registration (a replica's) without hosting it.
    pub async fn store_registration(&self, reg: &SwitchRegistration) -> Result<(), crate::ServeError> {
        let (sw, preset) = switch_of(reg).map_err(crate::ServeError::Registration)?;
        self.store.upsert_switch(&stored(reg, &sw, preset)?, now_ns()).await?;
        Ok(())
    }

    /// Decommission: the twin stops (after a last checkpoint); its history stays.
    pub async fn decommission(&self, id: &SwitchRef) -> Result<bool, StoreError> {
        let found = self.store.decommission(&id.site, &id.switch, now_ns()).await?;
        self.retire(id, true).await;
        Ok(found)
    }

    /// Stop a twin after a last checkpoint; `decommissioned`: for good, which
    /// its replica says, so no standby hosts it again.
    async fn retire(&self, id: &SwitchRef, decommissioned: bool) {
        let handle = self.registry.write().await.remove(id);
        if let Some(h) = handle {
            let (tx, rx) = oneshot::channel();
            if h.tx.send(TwinMsg::Checkpoint(tx)).await.is_ok() {
                let _ = tokio::time::timeout(Duration::from_secs(5), rx).await;
            }
            h.task.abort();
            self.metrics.twins.fetch_sub(1, Relaxed);
        }
        self.replicate(crate::fleet::ReplicaEvent::Retired {
            site: id.site.clone(),
            switch: id.switch.clone(),
            decommissioned,
        })
        .await;
    }

    async fn host(&self, reg: SwitchRegistration, sw: Switch) -> Result<(), crate::ServeError> {
        let key = self.store.switch_key(&reg.site, &reg.switch).await?;
        let mut twin = Twin::new(&reg.id(), key, sw.clone(), &self.config.twin())
            .map_err(|e| crate::ServeError::Config(e.to_string()))?;
        let mut checkpoint = self.store.load_checkpoint(&reg.site, &reg.switch).await?;
        if let Some((_, json)) = &checkpoint {
            match twin.restore_json(json) {
                Ok(left_fresh) => {
                    tracing::info!("{}/{}: resumed from checkpoint", reg.site, reg.switch);
                    for part in left_fresh {
                        tracing::warn!("{}/{}: {part}", reg.site, reg.switch);
                    }
                }
                Err(e) => {
                    // A refused checkpoint leaves the twin fresh. It is kept, not
                    // overwritten by the twin's first checkpoint: what it learnt
                    // may still be recovered.
                    self.store
                        .set_checkpoint_aside(&reg.site, &reg.switch, &e.to_string(), now_ns())
                        .await?;
                    self.metrics.checkpoints_refused.fetch_add(1, Relaxed);
                    tracing::warn!(
                        "{}/{}: {e}; starting fresh (the checkpoint is kept in checkpoints_refused)",
                        reg.site,
                        reg.switch
                    );
                    checkpoint = None;
                }
            }
        }
        if self.replicas.get().is_some() {
            let alarms = self.store.alarms(Some(&reg.id()), None, true, 1000).await?;
            let throws = self
                .store
                .throws(&reg.site, &reg.switch, self.config.fleet.replica_throws as i64)
                .await?;
            self.replicate(crate::fleet::ReplicaEvent::Hosted {
                registration: Box::new(reg.clone()),
                checkpoint: checkpoint.map(|(_, json)| (twin.last_t_ns().unwrap_or(0), json)),
                alarms: alarms.into_iter().map(|(_, _, a)| a).collect(),
                throws,
            })
            .await;
        }
        if let Some(v) = &self.view {
            twin.set_view(v.clone(), &self.config.rerun);
        }
        let h = twin.health();
        tracing::info!(
            "{}/{}: hosted, {} bearers ({}), baseline {} of {} throws",
            reg.site,
            reg.switch,
            sw.bearers.len(),
            reg.preset.as_deref().unwrap_or("own parameters"),
            h.baseline_throws,
            h.baseline_needed
        );
        let (tx, rx) = mpsc::channel(self.config.twin_queue_batches);
        let (status_tx, status_rx) = watch::channel(twin.status());
        let task = tokio::spawn(twin_actor(
            twin,
            rx,
            status_tx,
            Outlets {
                store: self.store_tx.clone(),
                replicas: self.replicas.get().cloned(),
                replica_every: Duration::from_secs_f64(self.config.fleet.replica_interval_s),
                metrics: self.metrics.clone(),
            },
            self.config.checkpoint_interval_s,
        ));
        let mut registry = self.registry.write().await;
        let bus_keys = self.declare_keys(&reg, &sw).await;
        registry.insert(
            reg.id(),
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
        let Some(h) = reg.get(&SwitchRef::new(batch.site.clone(), batch.switch.clone())) else {
            self.metrics.unregistered.fetch_add(1, Relaxed);
            return;
        };
        // A bearer the switch does not have is dropped here, counted, never
        // counted as accepted.
        if batch.bearer.index() >= h.switch.bearers.len() {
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
            match reg.get(&SwitchRef::new(event.site.clone(), event.switch.clone())) {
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
    pub async fn acknowledge(&self, sw: &SwitchRef, id: i64) -> Result<Option<Alarm>, StoreError> {
        let now = now_ns();
        let alarm = self.store.acknowledge_alarm(&sw.site, &sw.switch, id, now).await?;
        if let Some(a) = &alarm {
            let _ = self
                .alarm_events
                .send(alarm_message(&sw.site, &sw.switch, now, a.clone()));
        }
        Ok(alarm)
    }

    /// Record maintenance of a switch: its twin learns a new baseline. False if
    /// the switch is not hosted here.
    pub async fn record_maintenance(&self, sw: &SwitchRef, note: &str) -> Result<bool, StoreError> {
        let tx = match self.registry.read().await.get(sw) {
            Some(h) => h.tx.clone(),
            None => return Ok(false),
        };
        self.store
            .record_maintenance(&sw.site, &sw.switch, now_ns(), note)
            .await?;
        Ok(tx.send(TwinMsg::Maintenance).await.is_ok())
    }

    /// Checkpoint every twin and flush the store: for shutdown. The twins
    /// checkpoint at once, all together, under one deadline (a failing store
    /// keeps each waiting for its flush).
    pub async fn flush(&self) {
        let handles: Vec<mpsc::Sender<TwinMsg>> = self.registry.read().await.values().map(|h| h.tx.clone()).collect();
        let all = async {
            checkpoint_all(handles).await;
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

/// Ask every twin to checkpoint first, so they do it together, then wait for all.
async fn checkpoint_all(twins: Vec<mpsc::Sender<TwinMsg>>) {
    let mut waiting = Vec::new();
    for tx in twins {
        let (done, rx) = oneshot::channel();
        if tx.send(TwinMsg::Checkpoint(done)).await.is_ok() {
            waiting.push(rx);
        }
    }
    for rx in waiting {
        let _ = rx.await;
    }
}

/// How long shutdown waits for every twin's checkpoint and the store's flush.
const SHUTDOWN_DEADLINE: Duration = Duration::from_secs(15);

/// Alarm changes held for slow listeners before the oldest are dropped.
const ALARM_EVENTS: usize = 1024;

pub(crate) fn alarm_message(site: &SiteId, switch: &SwitchId, t_ns: i64, alarm: Alarm) -> AlarmMessage {
    AlarmMessage {
        version: repoint_api::VERSION,
        site: site.clone(),
        switch: switch.clone(),
        t_ns,
        alarm,
    }
}

/// Whether `sw` is another definition than the one `s` stored. Compared as
/// parameters, not text: a field added since (the tolerances) reads back as its
/// default; one that no longer reads is another.
fn replaced(s: &StoredSwitch, sw: &Switch) -> bool {
    serde_json::from_str::<repoint_plant::switch::SwitchParams>(&s.params_json)
        .ok()
        .as_ref()
        != Some(&sw.params)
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

/// Where a twin's output goes: the store writer, and the fleet's replicator.
struct Outlets {
    store: mpsc::Sender<StoreMsg>,
    replicas: Option<mpsc::Sender<crate::fleet::ReplicaEvent>>,
    /// Between judgements, a replica at most this often (each judgement and
    /// throw sends one at once).
    replica_every: Duration,
    metrics: Arc<Metrics>,
}

impl Outlets {
    /// The replicator never holds a twin up: a full queue drops (and counts)
    /// this copy of its state; the next carries it again.
    fn replicate(&self, ev: crate::fleet::ReplicaEvent) {
        if let Some(tx) = &self.replicas
            && tx.try_send(ev).is_err()
        {
            self.metrics.replicas_dropped.fetch_add(1, Relaxed);
        }
    }
}

async fn twin_actor(
    mut twin: Twin,
    mut rx: mpsc::Receiver<TwinMsg>,
    status: watch::Sender<TwinStatus>,
    outlets: Outlets,
    checkpoint_s: f64,
) {
    let Outlets { store, metrics, .. } = &outlets;
    let mut out = TwinOutput::default();
    let mut last_status = Instant::now();
    let mut checkpoints = tokio::time::interval(Duration::from_secs_f64(checkpoint_s));
    checkpoints.tick().await;
    // A checkpoint that does not serialise is never stored: the last good one stands.
    let checkpoint = |twin: &Twin| match twin.checkpoint_json() {
        Ok(json) => Some((twin.last_t_ns().unwrap_or(0), json)),
        Err(e) => {
            metrics.checkpoint_errors.fetch_add(1, Relaxed);
            tracing::error!("{}/{}: {e}; the previous checkpoint stands", twin.site, twin.switch);
            None
        }
    };
    // To the store if `stored`, and to the replicator (if any) if `replicate`
    // or its last copy is `replica_every` old.
    let last_replica = std::sync::Mutex::new(Instant::now());
    let save = async |twin: &Twin, stored: bool, replicate: bool| {
        let replicate = outlets.replicas.is_some()
            && (replicate || last_replica.lock().is_ok_and(|t| t.elapsed() >= outlets.replica_every));
        if !stored && !replicate {
            return;
        }
        let Some((t_ns, json)) = checkpoint(twin) else { return };
        if replicate {
            if let Ok(mut t) = last_replica.lock() {
                *t = Instant::now();
            }
            outlets.replicate(crate::fleet::ReplicaEvent::Checkpoint {
                site: twin.site.clone(),
                switch: twin.switch.clone(),
                t_ns,
                json: json.clone(),
            });
        }
        if stored {
            let _ = store
                .send(StoreMsg::Checkpoint {
                    site: twin.site.clone(),
                    switch: twin.switch.clone(),
                    t_ns,
                    json,
                })
                .await;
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
        for t in out.throws.drain(..) {
            log_throw(&t);
        }
        for t in out.recordings.drain(..) {
            if outlets.replicas.is_some() {
                outlets.replicate(crate::fleet::ReplicaEvent::Throw(Box::new(t.record.clone())));
            }
            if store.send(StoreMsg::Throw(Box::new(t))).await.is_err() {
                return false;
            }
        }
        true
    };
    let mut said = HealthSaid::default();
    loop {
        if std::mem::take(&mut twin.health_changed) {
            said.say(&twin.site, &twin.switch, &twin.health());
            let _ = store
                .send(StoreMsg::Health {
                    site: twin.site.clone(),
                    switch: twin.switch.clone(),
                    t_ns: twin.last_t_ns().unwrap_or_else(now_ns),
                    health: twin.health(),
                })
                .await;
            status.send_replace(twin.status());
            // A standby's copy follows each judgement (a throw's end), not just the clock.
            save(&twin, false, true).await;
        }
        tokio::select! {
            msg = rx.recv() => match msg {
                Some(TwinMsg::Batch(b)) => {
                    twin.received(&b, now_ns());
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
                    save(&twin, true, true).await;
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
                save(&twin, true, false).await;
            }
        }
    }
}

/// A message said at most once per `SAMPLED_EVERY`, naming how many went unsaid
/// since: a controller sending bad telemetry is seen in the log (which key, what
/// field, why) without a flood of it filling the disk; every one is counted in
/// the metrics.
#[derive(Default)]
struct Sampled {
    last: Option<Instant>,
    unsaid: u64,
}

const SAMPLED_EVERY: Duration = Duration::from_secs(10);

/// Keys sampled each on their own; beyond, while all were said within
/// `SAMPLED_EVERY` (a flood on random keys), the rest share one.
const SAMPLED_KEYS: usize = 1024;

/// `Sampled` per key expression: a flood on one key hides no other's line.
#[derive(Default)]
struct SampledByKey {
    keys: HashMap<String, Sampled>,
    others: Sampled,
    /// When the keys were last pruned: at most once a period, so a flood on
    /// random keys does not scan them all at every refusal.
    pruned: Option<Instant>,
}

impl SampledByKey {
    fn say(&mut self, key: &str, say: impl FnOnce(&str)) {
        if !self.keys.contains_key(key)
            && self.keys.len() >= SAMPLED_KEYS
            && self.pruned.is_none_or(|t| t.elapsed() >= SAMPLED_EVERY)
        {
            let now = Instant::now();
            // A key said within the period stays (with what it has not said).
            self.keys
                .retain(|_, s| s.last.is_some_and(|t| now.duration_since(t) < SAMPLED_EVERY));
            self.pruned = Some(now);
        }
        if self.keys.len() < SAMPLED_KEYS || self.keys.contains_key(key) {
            self.keys.entry(key.to_string()).or_default().say("on this key", say);
        } else {
            self.others.say("on keys not sampled on their own", say);
        }
    }
}

impl Sampled {
    fn say(&mut self, scope: &str, say: impl FnOnce(&str)) {
        if self.last.is_some_and(|t| t.elapsed() < SAMPLED_EVERY) {
            self.unsaid += 1;
            return;
        }
        let more = match std::mem::take(&mut self.unsaid) {
            0 => String::new(),
            n => format!(" ({n} more refused {scope} since the last said, counted in the metrics)"),
        };
        say(&more);
        self.last = Some(Instant::now());
    }
}

/// One line per throw, as the twin judged it: of one seen only in part, no
/// time, peak or energy (its part's are in its record), which would read as
/// the throw's.
fn log_throw(t: &repoint_twin_core::records::ThrowRecord) {
    if t.outcome == repoint_estimator::ThrowOutcome::Incomplete {
        return tracing::info!(
            "{}/{}: throw {} seen only in part (telemetry lost while it was under way)",
            t.site,
            t.switch,
            t.direction.words()
        );
    }
    tracing::info!(
        "{}/{}: throw {} in {:.2} s, {}, peak {:.1} A, {:.0} J",
        t.site,
        t.switch,
        t.direction.words(),
        t.duration_s,
        t.outcome.as_str().replace('_', " "),
        t.peak_current_a,
        t.electrical_energy_j
    );
}

/// What the log last said of a twin's health: a line only when it changes.
#[derive(Default)]
struct HealthSaid(Option<(repoint_estimator::Status, Option<u32>, Vec<String>)>);

impl HealthSaid {
    fn say(&mut self, site: &str, switch: &str, h: &repoint_estimator::Health) {
        let learnt = h.baseline_throws >= h.baseline_needed;
        let causes: Vec<String> = h.causes.iter().map(|c| c.message.clone()).collect();
        // While learning, each throw learnt is news; afterwards only a change.
        let now = (h.status, (!learnt).then_some(h.baseline_throws), causes);
        if self.0.as_ref() == Some(&now) {
            return;
        }
        let (status, _, causes) = &now;
        let what = if !learnt && causes.is_empty() {
            format!(
                "learning (baseline {} of {} throws)",
                h.baseline_throws, h.baseline_needed
            )
        } else if causes.is_empty() {
            format!("ok (baseline of {} throws learnt)", h.baseline_throws)
        } else {
            format!("{}: {}", format!("{status:?}").to_lowercase(), causes.join("; "))
        };
        match status {
            repoint_estimator::Status::Ok => tracing::info!("{site}/{switch}: health {what}"),
            _ => tracing::warn!("{site}/{switch}: health {what}"),
        }
        self.0 = Some(now);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stored definition from before the tolerances (no such key) is the same
    /// definition, not one the configuration replaces; another motor constant is.
    #[test]
    fn a_definition_stored_before_a_field_was_added_is_not_replaced() {
        let sw = repoint_plant::presets::case_study();
        let row = |params: &repoint_plant::switch::SwitchParams| {
            let mut v = serde_json::to_value(params).expect("JSON");
            v.as_object_mut().expect("an object").remove("tolerance");
            StoredSwitch {
                site: "site-1".parse().expect("valid"),
                switch: "sw-001".parse().expect("valid"),
                preset: None,
                params_json: v.to_string(),
            }
        };
        assert!(!replaced(&row(&sw.params), &sw));
        let mut other = sw.params.clone();
        other.actuator.motor.torque_constant_nm_per_a *= 0.92;
        assert!(replaced(&row(&other), &sw));
        let garbled = StoredSwitch {
            params_json: "{}".into(),
            ..row(&sw.params)
        };
        assert!(replaced(&garbled, &sw));
    }

    /// A refusal on one key is said however many another's flood brings, and
    /// each line counts its own key's unsaid; past `SAMPLED_KEYS` keys said
    /// within the period, the rest share one line.
    #[test]
    fn refusals_are_sampled_per_key() {
        let mut s = SampledByKey::default();
        let mut lines = Vec::new();
        for k in 0..100 {
            s.say("a", |more| lines.push(format!("a{k}{more}")));
        }
        s.say("b", |more| lines.push(format!("b{more}")));
        assert_eq!(lines, ["a0", "b"], "one line per key within the period");
        // The next line on `a` counts a's 99, not b's.
        s.keys.get_mut("a").expect("a").last = None;
        s.say("a", |more| lines.push(more.to_string()));
        assert!(lines[2].contains("99 more refused on this key"), "{lines:?}");
        let mut flood = SampledByKey::default();
        let mut said = 0;
        for k in 0..SAMPLED_KEYS + 10 {
            flood.say(&format!("k{k}"), |_| said += 1);
        }
        assert_eq!(said, SAMPLED_KEYS + 1, "the keys beyond share one line");
        assert_eq!(flood.keys.len(), SAMPLED_KEYS);
    }
}
