//! Counters and gauges, rendered in the Prometheus text format at `/metrics`.

use std::fmt::Write;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering::Relaxed};

use std::sync::Mutex;

use repoint_api::Reason;

use strum::{EnumCount, IntoEnumIterator};

use crate::store::{StoreError, Table, WriteFault};

/// Upper bounds of the REST latency histogram, s.
const LATENCY_BUCKETS_S: [f64; 10] = [0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0];

#[derive(Default)]
pub struct Metrics {
    pub batches: AtomicU64,
    pub samples: AtomicU64,
    /// Telemetry refused, by reason.
    pub rejects: ByReason,
    /// Events accepted, and refused by reason.
    pub events: AtomicU64,
    pub event_rejects: ByReason,
    /// Valid telemetry for a switch this instance does not host.
    pub unregistered: AtomicU64,
    /// Batches dropped because a twin's queue was full (overload).
    pub dropped_overload: AtomicU64,
    /// Batches for a bearer number the switch does not have.
    pub dropped_unknown_bearer: AtomicU64,
    /// Checkpoints that could not be serialised (the previous one is kept).
    pub checkpoint_errors: AtomicU64,
    /// Stored checkpoints a twin could not resume from (set aside; it started fresh).
    pub checkpoints_refused: AtomicU64,
    /// Fleet: replica updates dropped before publishing (the replicator's
    /// queue full), published, and received and kept from other instances.
    pub replicas_dropped: AtomicU64,
    pub replicas_published: AtomicU64,
    pub replica_bytes_published: AtomicU64,
    pub replicas_kept: AtomicU64,
    /// Fleet: replicas refused (not zstd JSON, another version, or a key that
    /// is not the switch's own).
    pub replicas_refused: AtomicU64,
    /// Fleet: sites claimed and given up by this instance.
    pub sites_claimed: AtomicU64,
    pub sites_released: AtomicU64,
    /// Fleet: REST requests sent to another instance, and those it did not
    /// answer in time.
    pub fleet_requests: AtomicU64,
    pub fleet_unanswered: AtomicU64,
    /// Raw ring rows committed.
    pub rows_written: AtomicU64,
    /// Samples committed in summaries (every sample a twin took), and at full
    /// rate in throw recordings; throws committed.
    pub samples_summarised: AtomicU64,
    pub samples_recorded: AtomicU64,
    pub throws_written: AtomicU64,
    pub store_errors: AtomicU64,
    /// Whether the store can write, what waits, what was lost.
    pub store: StoreHealth,
    pub twins: AtomicI64,
    /// Newest sample time seen by ingest, ns.
    pub last_sample_t_ns: AtomicI64,
    pub http_requests: AtomicU64,
    latency: [AtomicU64; LATENCY_BUCKETS_S.len() + 1],
    latency_sum_us: AtomicU64,
}

/// A counter per refusal reason.
#[derive(Default)]
pub struct ByReason([AtomicU64; Reason::COUNT]);

impl ByReason {
    pub fn add(&self, reason: Reason) {
        self.0[reason as usize].fetch_add(1, Relaxed);
    }

    pub fn get(&self, reason: Reason) -> u64 {
        self.0[reason as usize].load(Relaxed)
    }

    /// Prometheus label sets and values, one per reason.
    fn lines(&self) -> Vec<(String, String)> {
        Reason::iter()
            .map(|r| (format!("{{reason=\"{}\"}}", r.as_str()), self.get(r).to_string()))
            .collect()
    }
}

/// Sums of the hosted twins' per-bearer data quality.
#[derive(Debug, Default, Clone, Copy)]
pub struct TwinTotals {
    pub stepped: u64,
    pub late: u64,
    pub duplicates: u64,
    pub missing: u64,
    pub restarts: u64,
    pub clock_jumps: u64,
    pub steps_outside_validity: u64,
}

impl TwinTotals {
    pub fn add(&mut self, q: &repoint_twin_core::BearerQuality) {
        self.stepped += q.samples.saturating_sub(q.late);
        self.late += q.late;
        self.duplicates += q.duplicates;
        self.missing += q.missing;
        self.restarts += q.restarts;
        self.clock_jumps += q.clock_jumps;
    }
}

/// The store writer's state, for `/readyz`, health and `/metrics`.
#[derive(Default)]
pub struct StoreHealth {
    /// Why writes fail now, since when (wall clock, ns), and the database's words.
    failing: Mutex<Option<StoreFailure>>,
    /// Telemetry rows waiting in the writer's backlog.
    pub backlog_rows: AtomicU64,
    pub retries: AtomicU64,
    /// Lost for good, by table and cause. Indexed by the variants, whose counts
    /// strum derives, so every variant has its counter.
    lost: [[AtomicU64; WriteFault::COUNT]; Table::COUNT],
}

#[derive(Debug, Clone)]
pub struct StoreFailure {
    pub fault: WriteFault,
    pub since_ns: i64,
    pub detail: String,
}

impl StoreHealth {
    fn state(&self) -> std::sync::MutexGuard<'_, Option<StoreFailure>> {
        self.failing.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Why the store cannot write now, if it cannot.
    pub fn failure(&self) -> Option<StoreFailure> {
        self.state().clone()
    }

    pub fn fault(&self) -> Option<WriteFault> {
        self.state().as_ref().map(|f| f.fault)
    }

    /// A write failed for a passing reason; true if the store was writing till now.
    pub fn failing(&self, fault: WriteFault, e: &StoreError) -> bool {
        let mut s = self.state();
        let first = s.is_none();
        let since_ns = s.as_ref().map_or_else(crate::service::now_ns, |f| f.since_ns);
        *s = Some(StoreFailure {
            fault,
            since_ns,
            detail: e.to_string(),
        });
        first
    }

    /// A write succeeded; true if the store was failing till now.
    pub fn recovered(&self) -> bool {
        self.state().take().is_some()
    }

    pub fn lose(&self, table: Table, fault: WriteFault, n: usize) {
        self.lost[table as usize][fault as usize].fetch_add(n as u64, Relaxed);
    }

    /// Telemetry rows lost for good, all causes.
    pub fn rows_lost(&self) -> u64 {
        self.lost[Table::Telemetry as usize]
            .iter()
            .map(|c| c.load(Relaxed))
            .sum()
    }

    pub fn lost(&self, table: Table, fault: WriteFault) -> u64 {
        self.lost[table as usize][fault as usize].load(Relaxed)
    }
}

impl Metrics {
    pub fn observe_http(&self, seconds: f64) {
        self.http_requests.fetch_add(1, Relaxed);
        let i = LATENCY_BUCKETS_S
            .iter()
            .position(|b| seconds <= *b)
            .unwrap_or(LATENCY_BUCKETS_S.len());
        self.latency[i].fetch_add(1, Relaxed);
        self.latency_sum_us.fetch_add((seconds * 1e6) as u64, Relaxed);
    }

    /// Ingest lag: now minus the newest sample's time, s.
    pub fn lag_s(&self, now_ns: i64) -> f64 {
        let last = self.last_sample_t_ns.load(Relaxed);
        if last == 0 { 0.0 } else { (now_ns - last) as f64 * 1e-9 }
    }

    /// The metrics in Prometheus text; `view_dropped`: frames the viewer sink
    /// dropped; `twins`: what the hosted twins' sequencers counted.
    pub fn render(&self, now_ns: i64, view_dropped: Option<u64>, twins: &TwinTotals) -> String {
        let mut s = String::new();
        let mut c = |name: &str, help: &str, kind: &str, lines: Vec<(String, String)>| {
            let _ = writeln!(s, "# HELP {name} {help}\n# TYPE {name} {kind}");
            for (labels, v) in lines {
                let _ = writeln!(s, "{name}{labels} {v}");
            }
        };
        let one = |v: u64| vec![(String::new(), v.to_string())];
        c(
            "repoint_ingest_batches_total",
            "Telemetry batches accepted.",
            "counter",
            one(self.batches.load(Relaxed)),
        );
        c(
            "repoint_ingest_samples_total",
            "Bearer-samples accepted.",
            "counter",
            one(self.samples.load(Relaxed)),
        );
        c(
            "repoint_ingest_rejects_total",
            "Telemetry refused, by reason.",
            "counter",
            self.rejects.lines(),
        );
        c(
            "repoint_ingest_events_total",
            "Switch events accepted.",
            "counter",
            one(self.events.load(Relaxed)),
        );
        c(
            "repoint_ingest_event_rejects_total",
            "Switch events refused, by reason.",
            "counter",
            self.event_rejects.lines(),
        );
        c(
            "repoint_ingest_dropped_total",
            "Valid telemetry not processed, by cause.",
            "counter",
            vec![
                (
                    "{cause=\"overload\"}".into(),
                    self.dropped_overload.load(Relaxed).to_string(),
                ),
                (
                    "{cause=\"unregistered\"}".into(),
                    self.unregistered.load(Relaxed).to_string(),
                ),
                (
                    "{cause=\"unknown_bearer\"}".into(),
                    self.dropped_unknown_bearer.load(Relaxed).to_string(),
                ),
            ],
        );
        c(
            "repoint_twin_samples_total",
            "Bearer-samples the hosted twins took in, by what became of them: stepped, \
             stored late (after their instant was stepped), or dropped as a duplicate.",
            "counter",
            vec![
                ("{outcome=\"stepped\"}".into(), twins.stepped.to_string()),
                ("{outcome=\"late\"}".into(), twins.late.to_string()),
                ("{outcome=\"duplicate\"}".into(), twins.duplicates.to_string()),
            ],
        );
        c(
            "repoint_twin_samples_missing_total",
            "Instants the hosted twins stepped without a bearer's sample (lost on the way).",
            "counter",
            one(twins.missing),
        );
        c(
            "repoint_twin_model_steps_invalid_total",
            "Steps the hosted twins' models took outside their validity (a state that stopped \
             being finite, groove floors or the rail's coupling not settling): not learnt from.",
            "counter",
            one(twins.steps_outside_validity),
        );
        c(
            "repoint_twin_publisher_restarts_total",
            "Publisher restarts the hosted twins saw (sequence numbers begun again, later in time).",
            "counter",
            one(twins.restarts),
        );
        c(
            "repoint_twin_clock_jumps_total",
            "Times a bearer's clock went back and its twin's time grid started again.",
            "counter",
            one(twins.clock_jumps),
        );
        c(
            "repoint_checkpoint_errors_total",
            "Twin checkpoints not taken (could not be serialised); the previous one stands.",
            "counter",
            one(self.checkpoint_errors.load(Relaxed)),
        );
        c(
            "repoint_checkpoints_refused_total",
            "Stored checkpoints a twin could not resume from: kept in checkpoints_refused, the twin started fresh.",
            "counter",
            one(self.checkpoints_refused.load(Relaxed)),
        );
        for (name, help, v) in [
            (
                "repoint_fleet_replicas_dropped_total",
                "Replica updates dropped before publishing (the replicator behind); the next carries the state again.",
                &self.replicas_dropped,
            ),
            (
                "repoint_fleet_replicas_published_total",
                "Replica updates published for the fleet's standbys.",
                &self.replicas_published,
            ),
            (
                "repoint_fleet_replica_bytes_published_total",
                "Bytes of the replica updates published (zstd-compressed).",
                &self.replica_bytes_published,
            ),
            (
                "repoint_fleet_replicas_kept_total",
                "Replica updates received from other instances and kept.",
                &self.replicas_kept,
            ),
            (
                "repoint_fleet_replicas_refused_total",
                "Replicas refused: not zstd JSON, another version, or on a key not the switch's own.",
                &self.replicas_refused,
            ),
            (
                "repoint_fleet_sites_claimed_total",
                "Sites this instance took ownership of.",
                &self.sites_claimed,
            ),
            (
                "repoint_fleet_sites_released_total",
                "Sites this instance gave up.",
                &self.sites_released,
            ),
            (
                "repoint_fleet_requests_total",
                "REST requests answered by another instance of the fleet.",
                &self.fleet_requests,
            ),
            (
                "repoint_fleet_unanswered_total",
                "Instances that did not answer a REST request in time.",
                &self.fleet_unanswered,
            ),
        ] {
            c(name, help, "counter", one(v.load(Relaxed)));
        }
        c(
            "repoint_ingest_lag_seconds",
            "Now minus the newest sample's time.",
            "gauge",
            vec![(String::new(), format!("{:.3}", self.lag_s(now_ns)))],
        );
        c(
            "repoint_store_rows_total",
            "Raw ring rows committed (none unless raw_ring_minutes is set).",
            "counter",
            one(self.rows_written.load(Relaxed)),
        );
        c(
            "repoint_store_samples_total",
            "Samples committed: in summaries (every sample taken) and at full rate in throw recordings.",
            "counter",
            vec![
                (
                    "{class=\"summarised\"}".into(),
                    self.samples_summarised.load(Relaxed).to_string(),
                ),
                (
                    "{class=\"recorded\"}".into(),
                    self.samples_recorded.load(Relaxed).to_string(),
                ),
            ],
        );
        c(
            "repoint_store_throws_total",
            "Throws committed with their recordings.",
            "counter",
            one(self.throws_written.load(Relaxed)),
        );
        c(
            "repoint_store_errors_total",
            "Failed store transactions.",
            "counter",
            one(self.store_errors.load(Relaxed)),
        );
        c(
            "repoint_store_rows_lost_total",
            "Telemetry rows given up on, by cause (the store could not take them in time).",
            "counter",
            WriteFault::iter()
                .map(|f| {
                    (
                        format!("{{cause=\"{}\"}}", f.as_str()),
                        self.store.lost(Table::Telemetry, f).to_string(),
                    )
                })
                .collect(),
        );
        c(
            "repoint_store_records_lost_total",
            "Summary rows, throws, checkpoints and health snapshots given up on, by table and cause.",
            "counter",
            (Table::iter().filter(|t| *t != Table::Telemetry))
                .flat_map(|t| {
                    WriteFault::iter().map(move |f| {
                        (
                            format!("{{table=\"{}\",cause=\"{}\"}}", t.as_str(), f.as_str()),
                            self.store.lost(t, f).to_string(),
                        )
                    })
                })
                .collect(),
        );
        c(
            "repoint_store_backlog_rows",
            "Telemetry rows waiting to be written.",
            "gauge",
            one(self.store.backlog_rows.load(Relaxed)),
        );
        c(
            "repoint_store_writable",
            "1 while the store writes, 0 while its writes fail.",
            "gauge",
            one(u64::from(self.store.fault().is_none())),
        );
        c(
            "repoint_store_retries_total",
            "Writes tried again after a passing failure.",
            "counter",
            one(self.store.retries.load(Relaxed)),
        );
        if let Some(d) = view_dropped {
            c(
                "repoint_view_dropped_total",
                "Frames and events the Rerun sink dropped (viewer slow or absent).",
                "counter",
                one(d),
            );
        }
        c(
            "repoint_twins",
            "Twins hosted.",
            "gauge",
            vec![(String::new(), self.twins.load(Relaxed).to_string())],
        );
        let mut cumulative = 0;
        let mut lines = Vec::new();
        for (i, b) in LATENCY_BUCKETS_S.iter().enumerate() {
            cumulative += self.latency[i].load(Relaxed);
            lines.push((format!("_bucket{{le=\"{b}\"}}"), cumulative.to_string()));
        }
        cumulative += self.latency[LATENCY_BUCKETS_S.len()].load(Relaxed);
        lines.push(("_bucket{le=\"+Inf\"}".into(), cumulative.to_string()));
        lines.push((
            "_sum".into(),
            format!("{:.6}", self.latency_sum_us.load(Relaxed) as f64 * 1e-6),
        ));
        lines.push(("_count".into(), cumulative.to_string()));
        c(
            "repoint_http_request_duration_seconds",
            "REST latency.",
            "histogram",
            lines,
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every counter is its own: a variant counted lands in its own cell and is
    /// rendered (the counters were once looked up in hand-kept lists, and a
    /// missing entry fell to index 0).
    #[test]
    fn every_table_fault_and_reason_has_its_own_counter() {
        let m = Metrics::default();
        for (n, (t, f)) in Table::iter()
            .flat_map(|t| WriteFault::iter().map(move |f| (t, f)))
            .enumerate()
        {
            m.store.lose(t, f, n + 1);
        }
        for (n, (t, f)) in Table::iter()
            .flat_map(|t| WriteFault::iter().map(move |f| (t, f)))
            .enumerate()
        {
            assert_eq!(m.store.lost(t, f), n as u64 + 1, "{} {}", t.as_str(), f.as_str());
        }
        for (n, r) in Reason::iter().enumerate() {
            for _ in 0..=n {
                m.rejects.add(r);
            }
        }
        let text = m.render(0, None, &TwinTotals::default());
        for (n, r) in Reason::iter().enumerate() {
            assert_eq!(m.rejects.get(r), n as u64 + 1, "{}", r.as_str());
            let label = format!("{{reason=\"{}\"}} {}", r.as_str(), n + 1);
            assert!(text.lines().any(|l| l.ends_with(&label)), "no `{label}` in\n{text}");
        }
    }

    /// Summary rows the backlog gave up were once counted as telemetry rows (a
    /// table missing from the counters' list fell to index 0): the disk-full
    /// test's ledger then came out an instant's summaries (3 rows) over.
    #[test]
    fn lost_summaries_are_not_lost_telemetry_rows() {
        let m = Metrics::default();
        m.store.lose(Table::Summaries, WriteFault::DiskFull, 3);
        m.store.lose(Table::Telemetry, WriteFault::DiskFull, 5);
        m.store.lose(Table::Throws, WriteFault::Io, 1);
        assert_eq!(m.store.rows_lost(), 5);
        let text = m.render(0, None, &TwinTotals::default());
        for line in [
            "repoint_store_rows_lost_total{cause=\"disk_full\"} 5",
            "repoint_store_records_lost_total{table=\"summaries\",cause=\"disk_full\"} 3",
            "repoint_store_records_lost_total{table=\"throws\",cause=\"io_error\"} 1",
            "repoint_store_records_lost_total{table=\"health\",cause=\"disk_full\"} 0",
        ] {
            assert!(text.lines().any(|l| l == line), "no `{line}` in\n{text}");
        }
        assert!(
            !text.contains("table=\"telemetry\""),
            "telemetry rows are counted apart"
        );
    }
}
