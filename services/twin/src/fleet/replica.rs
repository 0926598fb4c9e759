//! What a takeover needs of each twin, published by its site's owner as it
//! changes and kept by every other instance that may host the site: the
//! registration, the latest checkpoint (baseline, estimates, sequencer), the
//! open alarms and the last throw summaries. zstd-compressed JSON on
//! `repoint-fleet/state/{site}/{switch}`; also answered there on request, so an
//! instance that starts later catches up.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::Ordering::Relaxed;

use repoint_api::fleet::{self as keys, FleetKey};
use repoint_api::{Alarm, AlarmMessage, AlarmState, Rank, SiteId, SwitchId, SwitchRef};
use repoint_twin_core::ThrowRecord;
use serde::{Deserialize, Serialize};
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio::task::JoinHandle;

use super::{Fleet, zerr};
use crate::config::SwitchRegistration;
use crate::service::Service;

/// Replica format version (bumped on an incompatible change; others are refused).
pub const REPLICA_VERSION: u16 = 1;

/// Largest replica accepted, decompressed (a checkpoint is ~45 kB).
const MAX_REPLICA_BYTES: usize = 16 << 20;

/// Replica updates the publisher queues before a twin's copy is dropped.
const OUTBOX: usize = 4096;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    /// The twin's last sample time when it was taken, ns.
    pub t_ns: i64,
    pub json: String,
}

/// One switch's state, as its owner last published it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Replica {
    pub version: u16,
    /// The instance that published it.
    pub from: Rank,
    /// When it was published (the publisher's clock), ns: the later wins.
    pub published_ns: i64,
    /// With full parameters, as hosted.
    pub registration: SwitchRegistration,
    /// Decommissioned: no instance hosts it again.
    pub decommissioned: bool,
    pub checkpoint: Option<Checkpoint>,
    /// Open alarms (raised or acknowledged, not cleared).
    pub alarms: Vec<Alarm>,
    /// The latest throw summaries, oldest first.
    pub throws: Vec<ThrowRecord>,
}

impl Replica {
    pub fn encode(&self) -> Result<Vec<u8>, String> {
        let json = serde_json::to_vec(self).map_err(|e| format!("replica: {e}"))?;
        zstd::bulk::compress(&json, 3).map_err(|e| format!("replica: {e}"))
    }

    pub fn decode(bytes: &[u8]) -> Result<Self, String> {
        let json = zstd::bulk::decompress(bytes, MAX_REPLICA_BYTES).map_err(|e| format!("replica: not zstd: {e}"))?;
        let r: Replica = serde_json::from_slice(&json).map_err(|e| format!("replica: {e}"))?;
        if r.version != REPLICA_VERSION {
            return Err(format!(
                "replica: version {} (this instance reads {REPLICA_VERSION})",
                r.version
            ));
        }
        Ok(r)
    }

    /// A switch's replica as this instance starts it: its registration only.
    fn of(fleet: &Fleet, registration: SwitchRegistration) -> Self {
        Self {
            version: REPLICA_VERSION,
            from: fleet.me.clone(),
            published_ns: 0,
            registration,
            decommissioned: false,
            checkpoint: None,
            alarms: vec![],
            throws: vec![],
        }
    }

    fn key(&self) -> SwitchRef {
        self.registration.id()
    }

    /// Which of two copies is the newer: the later telemetry its checkpoint
    /// has seen (the same clock for every instance: the switch's), then the
    /// later publication. After a partition, the side that heard the switch
    /// last wins, whoever published last.
    fn newness(&self) -> (i64, i64) {
        (self.checkpoint.as_ref().map_or(i64::MIN, |c| c.t_ns), self.published_ns)
    }
}

/// What hosted twins (and the service) tell the publisher.
pub enum ReplicaEvent {
    /// A twin was hosted: its state as it starts.
    Hosted {
        registration: Box<SwitchRegistration>,
        checkpoint: Option<(i64, String)>,
        alarms: Vec<Alarm>,
        throws: Vec<ThrowRecord>,
    },
    Checkpoint {
        site: SiteId,
        switch: SwitchId,
        t_ns: i64,
        json: String,
    },
    Throw(Box<ThrowRecord>),
    /// A twin stopped here (its last checkpoint already sent).
    Retired {
        site: SiteId,
        switch: SwitchId,
        decommissioned: bool,
    },
    /// A switch registered here for a site owned by nobody: announced, so the
    /// instance that claims the site hosts it.
    Registered(Box<SwitchRegistration>),
    /// Answered once everything before it is published.
    Flush(oneshot::Sender<()>),
}

/// The publisher's queue.
pub struct Outbox {
    tx: mpsc::Sender<ReplicaEvent>,
}

impl Outbox {
    pub fn new() -> (Self, mpsc::Receiver<ReplicaEvent>) {
        let (tx, rx) = mpsc::channel(OUTBOX);
        (Self { tx }, rx)
    }

    pub fn sender(&self) -> mpsc::Sender<ReplicaEvent> {
        self.tx.clone()
    }

    /// Wait until every update queued so far is published (at most 5 s).
    pub async fn flush(&self) {
        let (done, rx) = oneshot::channel();
        if self.tx.send(ReplicaEvent::Flush(done)).await.is_ok() {
            let _ = tokio::time::timeout(std::time::Duration::from_secs(5), rx).await;
        }
    }
}

/// The owner's side: keeps each hosted twin's replica current and publishes it
/// on every change; answers requests for them.
pub async fn publish(fleet: Arc<Fleet>, mut events: mpsc::Receiver<ReplicaEvent>) {
    let mut alarms = fleet.service.alarm_events.subscribe();
    let mut state: HashMap<SwitchRef, Replica> = HashMap::new();
    loop {
        let changed = tokio::select! {
            ev = events.recv() => match ev {
                Some(ev) => apply_event(&fleet, &mut state, ev),
                None => return,
            },
            m = alarms.recv() => match m {
                Ok(m) => apply_alarm(&mut state, &m),
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    // Changes missed: every hosted switch's open alarms read again from
                    // the store, and carried by its next replica.
                    tracing::warn!("fleet: {n} alarm changes missed by the replica publisher; reread");
                    for (id, r) in state.iter_mut() {
                        match fleet.service.store.alarms(Some(id), None, true, 1000).await {
                            Ok(a) => r.alarms = a.into_iter().map(|(_, _, a)| a).collect(),
                            Err(e) => tracing::error!("fleet: {id}: open alarms not reread: {e}"),
                        }
                    }
                    None
                }
                Err(broadcast::error::RecvError::Closed) => return,
            },
        };
        let Some((key, gone)) = changed else { continue };
        let Some(r) = state.get_mut(&key) else { continue };
        r.published_ns = crate::service::now_ns();
        let bytes = match r.encode() {
            Ok(b) => b,
            Err(e) => {
                tracing::error!("fleet: {key}: {e}");
                continue;
            }
        };
        if gone {
            // A decommissioned switch's last word stays answerable, so an
            // instance that starts later does not host it again.
            let tombstone = state.remove(&key).is_some_and(|r| r.decommissioned);
            let mut published = fleet.standby.published.lock().unwrap_or_else(|p| p.into_inner());
            if tombstone {
                published.insert(key.clone(), bytes.clone());
            } else {
                published.remove(&key);
            }
        } else {
            fleet
                .standby
                .published
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .insert(key.clone(), bytes.clone());
        }
        let n = bytes.len() as u64;
        match fleet.session.put(keys::state(&key.site, &key.switch), bytes).await {
            Ok(()) => {
                fleet.service.metrics.replicas_published.fetch_add(1, Relaxed);
                fleet.service.metrics.replica_bytes_published.fetch_add(n, Relaxed);
            }
            Err(e) => tracing::warn!("fleet: {key}: replica not published: {e}"),
        }
    }
}

/// The switch whose replica changed, and whether it is no longer hosted here.
fn apply_event(fleet: &Fleet, state: &mut HashMap<SwitchRef, Replica>, ev: ReplicaEvent) -> Option<(SwitchRef, bool)> {
    match ev {
        ReplicaEvent::Hosted {
            registration,
            checkpoint,
            alarms,
            throws,
        } => {
            let mut r = Replica::of(fleet, *registration);
            r.checkpoint = checkpoint.map(|(t_ns, json)| Checkpoint { t_ns, json });
            r.alarms = alarms;
            r.throws = throws.into_iter().rev().collect(); // stored newest first
            let key = r.key();
            state.insert(key.clone(), r);
            Some((key, false))
        }
        ReplicaEvent::Registered(registration) => {
            let r = Replica::of(fleet, *registration);
            let key = r.key();
            state.insert(key.clone(), r);
            Some((key, true))
        }
        ReplicaEvent::Checkpoint {
            site,
            switch,
            t_ns,
            json,
        } => {
            let key = SwitchRef::new(site, switch);
            state.get_mut(&key)?.checkpoint = Some(Checkpoint { t_ns, json });
            Some((key, false))
        }
        ReplicaEvent::Throw(t) => {
            let key = SwitchRef::new(t.site.clone(), t.switch.clone());
            let r = state.get_mut(&key)?;
            r.throws.push(*t);
            let excess = r.throws.len().saturating_sub(fleet.cfg.replica_throws);
            r.throws.drain(..excess);
            Some((key, false))
        }
        ReplicaEvent::Retired {
            site,
            switch,
            decommissioned,
        } => {
            let key = SwitchRef::new(site, switch);
            state.get_mut(&key)?.decommissioned = decommissioned;
            Some((key, true))
        }
        ReplicaEvent::Flush(done) => {
            let _ = done.send(());
            None
        }
    }
}

fn apply_alarm(state: &mut HashMap<SwitchRef, Replica>, m: &AlarmMessage) -> Option<(SwitchRef, bool)> {
    let key = SwitchRef::new(m.site.clone(), m.switch.clone());
    let r = state.get_mut(&key)?;
    r.alarms.retain(|a| a.id != m.alarm.id);
    if m.alarm.state != AlarmState::Cleared {
        r.alarms.push(m.alarm.clone());
    }
    Some((key, false))
}

/// The standby's side: the latest replica of each switch of the sites this
/// instance may host and does not, and the last published bytes of those it does.
#[derive(Default)]
pub struct Standby {
    kept: Mutex<HashMap<SwitchRef, Replica>>,
    pub(super) published: Mutex<HashMap<SwitchRef, Vec<u8>>>,
}

impl Standby {
    /// Keep `r` if it is newer than the copy held. Whether it was kept.
    pub(super) fn keep(&self, r: Replica) -> bool {
        let mut kept = self.kept.lock().unwrap_or_else(|p| p.into_inner());
        let key = r.key();
        if kept.get(&key).is_some_and(|k| k.newness() > r.newness()) {
            return false;
        }
        kept.insert(key, r);
        true
    }

    pub fn has_site(&self, site: &SiteId) -> bool {
        self.kept
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .keys()
            .any(|k| k.site == *site)
    }

    /// Every replica of `site`, handed over to a claim.
    pub fn take_site(&self, site: &SiteId) -> Vec<Replica> {
        let mut kept = self.kept.lock().unwrap_or_else(|p| p.into_inner());
        let keys: Vec<_> = kept.keys().filter(|k| k.site == *site).cloned().collect();
        keys.into_iter().filter_map(|k| kept.remove(&k)).collect()
    }
}

impl Fleet {
    fn take_in(&self, bytes: &[u8], key: &str) {
        let r = match Replica::decode(bytes) {
            Ok(r) => r,
            Err(e) => {
                self.service.metrics.replicas_refused.fetch_add(1, Relaxed);
                tracing::warn!("fleet: refused on {key}: {e}");
                return;
            }
        };
        let site = r.registration.site.clone();
        // Its own, a site it may not host, or one it hosts: not kept.
        if r.from.instance == self.me.instance || !self.may_host(&site) || self.service.serves(&site) {
            return;
        }
        if Ok(FleetKey::State {
            site: site.clone(),
            switch: r.registration.switch.clone(),
        }) != FleetKey::parse(key)
        {
            self.service.metrics.replicas_refused.fetch_add(1, Relaxed);
            tracing::warn!(
                "fleet: refused on {key}: the replica is of {site}/{}",
                r.registration.switch
            );
            return;
        }
        if self.standby.keep(r) {
            self.service.metrics.replicas_kept.fetch_add(1, Relaxed);
            self.hear_of(&site);
        }
    }

    /// Replicas of the sites this instance may host, as their owners publish
    /// them: subscribed per site pattern, so Zenoh routes here only those.
    pub(super) async fn keep_replicas(self: Arc<Self>) -> Result<JoinHandle<()>, crate::ServeError> {
        let (tx, mut rx) = mpsc::channel::<zenoh::sample::Sample>(OUTBOX);
        let mut subs = Vec::new();
        for p in &self.patterns {
            let tx = tx.clone();
            let sub = self
                .session
                .declare_subscriber(keys::state_of(p.as_str()))
                .callback(move |s| {
                    // Full: the next update of that switch carries its state again.
                    let _ = tx.try_send(s);
                })
                .await
                .map_err(zerr)?;
            subs.push(sub);
        }
        Ok(tokio::spawn(async move {
            let _subs = subs;
            while let Some(s) = rx.recv().await {
                self.take_in(&s.payload().to_bytes(), s.key_expr().as_str());
            }
        }))
    }

    /// The replicas the fleet holds now of the sites this instance may host,
    /// asked of their owners.
    pub(super) async fn fetch_replicas(&self) {
        let timeout = std::time::Duration::from_millis(self.cfg.query_timeout_ms);
        for p in &self.patterns {
            let Ok(replies) = self
                .session
                .get(keys::state_of(p.as_str()))
                .consolidation(zenoh::query::ConsolidationMode::None)
                .timeout(timeout)
                .await
            else {
                continue;
            };
            while let Ok(r) = replies.recv_async().await {
                if let Ok(s) = r.result() {
                    self.take_in(&s.payload().to_bytes(), s.key_expr().as_str());
                }
            }
        }
    }

    pub(super) async fn answer_state(self: Arc<Self>) -> Result<JoinHandle<()>, crate::ServeError> {
        let q = self.session.declare_queryable(keys::ALL_STATE).await.map_err(zerr)?;
        Ok(tokio::spawn(async move {
            while let Ok(query) = q.recv_async().await {
                let wanted = query.key_expr().clone();
                let matching: Vec<(SwitchRef, Vec<u8>)> = self
                    .standby
                    .published
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .iter()
                    .filter(|(k, _)| {
                        zenoh::key_expr::KeyExpr::try_from(keys::state(&k.site, &k.switch))
                            .is_ok_and(|k| k.intersects(&wanted))
                    })
                    .map(|(k, b)| (k.clone(), b.clone()))
                    .collect();
                for (k, bytes) in matching {
                    if let Err(e) = query.reply(keys::state(&k.site, &k.switch), bytes).await {
                        tracing::debug!("fleet: state reply: {e}");
                    }
                }
            }
        }))
    }
}

/// Bring a replica into this instance's store before its site is hosted here.
/// The newer of the replica's checkpoint and the store's own wins, and the
/// open alarms and throws come with it. Whether the replica's state was taken.
pub async fn adopt(service: &Service, r: &Replica) -> Result<bool, crate::ServeError> {
    let (site, switch) = (&r.registration.site, &r.registration.switch);
    let now = crate::service::now_ns();
    if r.decommissioned {
        service.store.decommission(site, switch, now).await?;
        return Ok(false);
    }
    service.store_registration(&r.registration).await?;
    let Some(c) = &r.checkpoint else { return Ok(false) };
    let own = service.store.load_checkpoint(site, switch).await?;
    if own.is_some_and(|(t, _)| t > c.t_ns) {
        return Ok(false);
    }
    service.store.save_checkpoint(site, switch, c.t_ns, &c.json).await?;
    service.store.adopt_alarms(site, switch, &r.alarms, now).await?;
    service.store.adopt_throws(site, switch, &r.throws).await?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn replica(site: &str, published_ns: i64) -> Replica {
        let site = SiteId::new(site).expect("valid");
        Replica {
            version: REPLICA_VERSION,
            from: Rank {
                priority: 1,
                instance: repoint_api::InstanceId::new("a").expect("valid"),
            },
            published_ns,
            registration: SwitchRegistration {
                site,
                switch: SwitchId::new("sw-001").expect("valid"),
                preset: Some("case-study-mainline".into()),
                params: None,
                layout: None,
                replace: false,
            },
            decommissioned: false,
            checkpoint: Some(Checkpoint {
                t_ns: 5,
                json: "{}".into(),
            }),
            alarms: vec![],
            throws: vec![],
        }
    }

    #[test]
    fn replicas_round_trip_and_a_bad_one_is_refused() {
        let r = replica("site-1", 7);
        assert_eq!(Replica::decode(&r.encode().expect("valid")).expect("valid"), r);
        assert!(Replica::decode(b"not zstd").expect_err("refused").contains("not zstd"));
        let mut old = r.clone();
        old.version = 99;
        assert!(
            Replica::decode(&old.encode().expect("valid"))
                .expect_err("refused")
                .contains("version 99")
        );
    }

    #[test]
    fn a_standby_keeps_the_latest_copy() {
        let s = Standby::default();
        assert!(s.keep(replica("site-1", 10)));
        assert!(!s.keep(replica("site-1", 9)));
        assert!(s.keep(replica("site-1", 11)));
        // Published later, but of older telemetry (a partition's other side): not kept.
        let mut stale = replica("site-1", 99);
        stale.checkpoint = Some(Checkpoint {
            t_ns: 4,
            json: "{}".into(),
        });
        assert!(!s.keep(stale));
        let site = |s: &str| SiteId::new(s).expect("valid");
        assert!(s.has_site(&site("site-1")) && !s.has_site(&site("site-2")));
        let taken = s.take_site(&site("site-1"));
        assert_eq!(taken.len(), 1);
        assert_eq!(taken[0].published_ns, 11);
        assert!(!s.has_site(&site("site-1")));
    }
}
