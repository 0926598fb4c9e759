//! The store writer: one task that commits what the twins produce, in order and
//! in batches. A write the database refuses for a passing reason (disk full,
//! locked, I/O) stays in a bounded backlog and is retried with backoff while new
//! writes keep arriving; what the backlog cannot hold is counted lost, by cause.
//! Twins never wait on the disk: the writer receives while a commit runs.

use repoint_api::{SiteId, SwitchId};
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use repoint_api::{Alarm, AlarmMessage};
use repoint_estimator::Health;
use tokio::sync::{broadcast, mpsc, oneshot};
use tokio::task::JoinHandle;
use tokio::time::Instant;

use crate::metrics::Metrics;
use crate::store::{Store, StoreError, Table, TelemetryRow, WriteFault};
use repoint_twin_core::{Summary, ThrowRecording};

pub enum StoreMsg {
    /// Raw ring rows.
    Rows(Vec<TelemetryRow>),
    Summaries(Vec<Summary>),
    /// A throw and its recording.
    Throw(Box<ThrowRecording>),
    /// A twin's state; only the newest of a switch is worth keeping.
    Checkpoint {
        site: SiteId,
        switch: SwitchId,
        t_ns: i64,
        json: String,
    },
    /// Health judged anew: snapshot it and bring the alarms in line.
    Health {
        site: SiteId,
        switch: SwitchId,
        t_ns: i64,
        health: Health,
    },
    /// Answered once everything sent before it is stored, or given up on.
    Flush(oneshot::Sender<()>),
}

impl StoreMsg {
    /// Rows it writes (raw or summary): what batches and the backlog count.
    fn rows(&self) -> usize {
        match self {
            Self::Rows(r) => r.len(),
            Self::Summaries(s) => s.len(),
            _ => 0,
        }
    }

    /// Take in `other` if both are rows of one kind and the sum fits `max`.
    fn absorb(&mut self, other: &mut StoreMsg, max: usize) -> bool {
        match (self, other) {
            (Self::Rows(a), Self::Rows(b)) if a.len() + b.len() <= max => a.append(b),
            (Self::Summaries(a), Self::Summaries(b)) if a.len() + b.len() <= max => a.append(b),
            _ => return false,
        }
        true
    }

    /// What it stores, for the lost counters; a flush stores nothing.
    fn table(&self) -> Option<Table> {
        match self {
            Self::Rows(_) => Some(Table::Telemetry),
            Self::Summaries(_) => Some(Table::Summaries),
            Self::Throw(_) => Some(Table::Throws),
            Self::Checkpoint { .. } => Some(Table::Checkpoints),
            Self::Health { .. } => Some(Table::Health),
            Self::Flush(_) => None,
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct WriterConfig {
    /// Rows per transaction at most.
    pub batch_rows: usize,
    /// Longest a part-filled batch waits.
    pub flush_every: Duration,
    /// Rows the backlog holds while the store cannot keep up or cannot write.
    pub backlog_rows: usize,
}

/// Records other than telemetry rows (throws, health) the backlog holds at most.
const BACKLOG_RECORDS: usize = 10_000;
/// Retry backoff: first wait, and the longest.
const BACKOFF_FIRST: Duration = Duration::from_millis(100);
const BACKOFF_MAX: Duration = Duration::from_secs(5);
/// At shutdown, how long the backlog is still retried before it is given up.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(10);

/// What is waiting to be written, oldest first.
struct Backlog {
    items: VecDeque<StoreMsg>,
    rows: usize,
    records: usize,
    cfg: WriterConfig,
}

impl Backlog {
    fn new(cfg: WriterConfig) -> Self {
        Self {
            items: VecDeque::new(),
            rows: 0,
            records: 0,
            cfg,
        }
    }

    fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Take in a message; `lost(msg_table, count)` hears of whatever had to go.
    fn push(&mut self, msg: StoreMsg, mut lost: impl FnMut(&StoreMsg, usize)) {
        match msg {
            mut m @ (StoreMsg::Rows(_) | StoreMsg::Summaries(_)) => {
                self.rows += m.rows();
                let absorbed = self
                    .items
                    .back_mut()
                    .is_some_and(|tail| tail.absorb(&mut m, self.cfg.batch_rows));
                if !absorbed {
                    self.items.push_back(m);
                }
                self.trim(&mut lost);
            }
            StoreMsg::Checkpoint {
                ref site, ref switch, ..
            } => {
                // An older checkpoint of the switch still waiting is superseded; the
                // new one goes last, so it is never ahead of the rows before it.
                self.items.retain(
                    |m| !matches!(m, StoreMsg::Checkpoint { site: s, switch: w, .. } if s == site && w == switch),
                );
                self.items.push_back(msg);
            }
            StoreMsg::Throw(_) | StoreMsg::Health { .. } => {
                self.records += 1;
                self.items.push_back(msg);
                self.trim(&mut lost);
            }
            StoreMsg::Flush(_) => self.items.push_back(msg),
        }
    }

    /// The next write to attempt: the oldest, unless it is the batch still filling
    /// and not yet due.
    fn pop(&mut self, due: bool) -> Option<StoreMsg> {
        let front = self.items.front()?;
        if self.items.len() == 1 && front.rows() > 0 && front.rows() < self.cfg.batch_rows && !due {
            return None;
        }
        let m = self.items.pop_front()?;
        self.forget(&m);
        Some(m)
    }

    /// Put back a write that failed, to be tried first again (what arrived
    /// meanwhile may push the oldest out).
    fn unpop(&mut self, m: StoreMsg, mut lost: impl FnMut(&StoreMsg, usize)) {
        self.rows += m.rows();
        if matches!(m, StoreMsg::Throw(_) | StoreMsg::Health { .. }) {
            self.records += 1;
        }
        self.items.push_front(m);
        self.trim(&mut lost);
    }

    /// Over a bound, the oldest go: rows beyond `backlog_rows`, throws and health
    /// snapshots beyond `BACKLOG_RECORDS`.
    fn trim(&mut self, lost: &mut impl FnMut(&StoreMsg, usize)) {
        while self.rows > self.cfg.backlog_rows {
            let Some(i) = self.items.iter().position(|m| m.rows() > 0) else {
                break;
            };
            let excess = self.rows - self.cfg.backlog_rows;
            let (gone, empty) = match &mut self.items[i] {
                StoreMsg::Rows(oldest) => {
                    let n = oldest.len().min(excess);
                    (StoreMsg::Rows(oldest.drain(..n).collect()), oldest.is_empty())
                }
                StoreMsg::Summaries(oldest) => {
                    let n = oldest.len().min(excess);
                    (StoreMsg::Summaries(oldest.drain(..n).collect()), oldest.is_empty())
                }
                _ => break,
            };
            let n = gone.rows();
            self.rows -= n;
            lost(&gone, n);
            if empty {
                self.items.remove(i);
            }
        }
        while self.records > BACKLOG_RECORDS {
            let Some(i) = self
                .items
                .iter()
                .position(|m| matches!(m, StoreMsg::Throw(_) | StoreMsg::Health { .. }))
            else {
                break;
            };
            if let Some(m) = self.items.remove(i) {
                self.records -= 1;
                lost(&m, 1);
            }
        }
    }

    fn forget(&mut self, m: &StoreMsg) {
        self.rows -= m.rows();
        if matches!(m, StoreMsg::Throw(_) | StoreMsg::Health { .. }) {
            self.records -= 1;
        }
    }
}

type Attempt = JoinHandle<(StoreMsg, Result<Vec<Alarm>, StoreError>)>;

/// Write one message; alarm changes come back from a health write.
async fn write(store: Store, msg: StoreMsg) -> (StoreMsg, Result<Vec<Alarm>, StoreError>) {
    let r = match &msg {
        StoreMsg::Rows(rows) => store.insert_rows(rows).await.map(|()| vec![]),
        StoreMsg::Summaries(s) => store.insert_summaries(s).await.map(|()| vec![]),
        StoreMsg::Throw(t) => store.insert_recording(t).await.map(|_| vec![]),
        StoreMsg::Checkpoint {
            site,
            switch,
            t_ns,
            json,
        } => store.save_checkpoint(site, switch, *t_ns, json).await.map(|()| vec![]),
        StoreMsg::Health {
            site,
            switch,
            t_ns,
            health,
        } => match serde_json::to_string(health) {
            Ok(json) => store.record_health(site, switch, &json, &health.causes, *t_ns).await,
            Err(e) => Err(StoreError::Encode(format!("health: {e}"))),
        },
        StoreMsg::Flush(_) => Ok(vec![]),
    };
    (msg, r)
}

/// Runs until every sender is gone and the backlog is written (or, after
/// `SHUTDOWN_GRACE` of failing, given up and counted).
pub async fn run(
    store: Store,
    mut rx: mpsc::Receiver<StoreMsg>,
    metrics: Arc<Metrics>,
    alarm_events: broadcast::Sender<AlarmMessage>,
    cfg: WriterConfig,
) {
    let health = &metrics.store;
    let mut backlog = Backlog::new(cfg);
    // The write in flight, with what it carries (counted lost if its task dies).
    let mut attempt: Option<(Attempt, Table, usize)> = None;
    let mut backoff = BACKOFF_FIRST;
    let mut retry_at = Instant::now();
    let mut last_commit = Instant::now();
    let mut closed_at: Option<Instant> = None;
    let lost = |m: &StoreMsg, n: usize| {
        if let Some(table) = m.table() {
            health.lose(table, health.fault().unwrap_or(WriteFault::Overload), n);
        }
    };
    loop {
        let now = Instant::now();
        if attempt.is_none() && now >= retry_at {
            let due = closed_at.is_some() || now >= last_commit + cfg.flush_every;
            while let Some(m) = backlog.pop(due) {
                let Some(table) = m.table() else {
                    if let StoreMsg::Flush(done) = m {
                        let _ = done.send(()); // everything before it is written
                    }
                    continue;
                };
                let n = m.rows().max(1);
                attempt = Some((tokio::spawn(write(store.clone(), m)), table, n));
                break;
            }
        }
        health.backlog_rows.store(backlog.rows as u64, Relaxed);
        if let Some(t) = closed_at
            && attempt.is_none()
        {
            if backlog.is_empty() {
                return;
            }
            if t.elapsed() >= SHUTDOWN_GRACE {
                let mut gone = 0;
                while let Some(m) = backlog.pop(true) {
                    match m {
                        StoreMsg::Flush(done) => {
                            let _ = done.send(());
                        }
                        m => {
                            gone += m.rows();
                            lost(&m, m.rows().max(1));
                        }
                    }
                }
                tracing::error!(
                    "store: shut down with the database refusing writes; {gone} rows (telemetry and summaries) counted lost"
                );
                return;
            }
        }
        // Nothing to wait for but messages, unless a retry or a part-filled
        // batch is due later (both in the future here: else it was popped above).
        let wake = match (&attempt, backlog.is_empty()) {
            (None, false) if now < retry_at => Some(retry_at),
            (None, false) => Some(last_commit + cfg.flush_every),
            _ => None,
        };
        tokio::select! {
            msg = rx.recv(), if closed_at.is_none() => match msg {
                Some(m) => backlog.push(m, lost),
                None => closed_at = Some(Instant::now()),
            },
            done = async { (&mut attempt.as_mut().expect("guarded").0).await }, if attempt.is_some() => {
                let Some((_, table, n)) = attempt.take() else { continue };
                let (msg, result) = match done {
                    Ok(r) => r,
                    Err(e) => {
                        tracing::error!("store: a write task failed ({e}); its {n} {} rows counted lost", table.as_str());
                        health.lose(table, WriteFault::Rejected, n);
                        continue;
                    }
                };
                match result {
                    Ok(changes) => {
                        let rows = msg.rows() > 0;
                        match &msg {
                            StoreMsg::Rows(r) => metrics.rows_written.fetch_add(r.len() as u64, Relaxed),
                            StoreMsg::Summaries(s) => metrics
                                .samples_summarised
                                .fetch_add(s.iter().map(|s| u64::from(s.samples)).sum(), Relaxed),
                            StoreMsg::Throw(t) => {
                                metrics.throws_written.fetch_add(1, Relaxed);
                                metrics.samples_recorded.fetch_add(t.rows.len() as u64, Relaxed)
                            }
                            _ => 0,
                        };
                        if rows {
                            last_commit = Instant::now();
                        }
                        if let StoreMsg::Health { site, switch, t_ns, .. } = &msg {
                            for a in changes {
                                let _ = alarm_events.send(crate::service::alarm_message(site, switch, *t_ns, a));
                            }
                        }
                        // A small record may fit where rows do not (a full disk's
                        // last free page): only rows written, or nothing but
                        // records waiting, mean the store writes again.
                        if (rows || backlog.rows == 0) && health.recovered() {
                            tracing::info!("store: writing again");
                            backoff = BACKOFF_FIRST;
                        }
                    }
                    Err(e) => {
                        metrics.store_errors.fetch_add(1, Relaxed);
                        let fault = e.fault();
                        if fault.passes() {
                            if health.failing(fault, &e) {
                                tracing::error!("store: cannot write ({e}); keeping up to {} rows and retrying", cfg.backlog_rows);
                            }
                            health.retries.fetch_add(1, Relaxed);
                            backlog.unpop(msg, lost);
                            retry_at = Instant::now() + backoff;
                            backoff = (backoff * 2).min(BACKOFF_MAX);
                        } else {
                            tracing::error!("store: {} refused for good: {e}", table.as_str());
                            health.lose(table, fault, n);
                        }
                    }
                }
            },
            _ = async { tokio::time::sleep_until(wake.expect("guarded")).await }, if wake.is_some() => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use repoint_api::{BearerNumber, Sample};

    fn rows(n: usize, t0: i64) -> Vec<TelemetryRow> {
        (0..n)
            .map(|i| TelemetryRow {
                switch_key: 1,
                bearer: BearerNumber::FIRST,
                sample: Sample::at_rest(i as u64, t0 + i as i64, 48.0),
                model: None,
            })
            .collect()
    }

    fn cfg(batch_rows: usize, backlog_rows: usize) -> WriterConfig {
        WriterConfig {
            batch_rows,
            flush_every: Duration::from_millis(10),
            backlog_rows,
        }
    }

    #[test]
    fn rows_fill_batches_and_the_oldest_go_first_when_full() {
        let mut b = Backlog::new(cfg(100, 250));
        let mut gone = Vec::new();
        for k in 0..4 {
            b.push(StoreMsg::Rows(rows(80, k * 80)), |m, n| {
                if let StoreMsg::Rows(r) = m {
                    gone.extend(r.iter().map(|r| r.sample.t_ns));
                }
                assert_eq!(m.rows(), n);
            });
        }
        assert_eq!(b.rows, 250);
        assert_eq!(gone, (0..70).collect::<Vec<_>>(), "the oldest 70 of 320 went");
        // The partly filled last batch waits until due; the others do not.
        let mut taken = 0;
        while let Some(m) = b.pop(false) {
            taken += m.rows();
        }
        assert_eq!(taken, 170);
        assert_eq!(b.pop(true).map(|m| m.rows()), Some(80));
        assert!(b.is_empty());
    }

    #[test]
    fn a_newer_checkpoint_replaces_the_waiting_one_and_goes_after_the_rows() {
        let mut b = Backlog::new(cfg(100, 1000));
        let cp = |t_ns| StoreMsg::Checkpoint {
            site: SiteId::new("s").expect("valid"),
            switch: SwitchId::new("w").expect("valid"),
            t_ns,
            json: "{}".into(),
        };
        b.push(cp(1), |_, _| panic!("nothing lost"));
        b.push(StoreMsg::Rows(rows(10, 0)), |_, _| panic!("nothing lost"));
        b.push(cp(2), |_, _| panic!("nothing lost"));
        let order: Vec<String> = std::iter::from_fn(|| b.pop(true))
            .map(|m| match m {
                StoreMsg::Checkpoint { t_ns, .. } => format!("cp{t_ns}"),
                m => format!("rows{}", m.rows()),
            })
            .collect();
        assert_eq!(order, ["rows10", "cp2"]);
    }

    #[test]
    fn what_the_backlog_gives_up_is_told_by_its_table() {
        let summaries = BearerNumber::first(3)
            .map(|bearer| Summary {
                switch_key: 1,
                bearer,
                t_ns: 0,
                interval_ns: 1_000_000_000,
                samples: 1000,
                stats: [None; 13],
            })
            .collect();
        let mut b = Backlog::new(cfg(100, 10));
        let mut gone = Vec::new();
        b.push(StoreMsg::Summaries(summaries), |m, n| gone.push((m.table(), n)));
        b.push(StoreMsg::Rows(rows(10, 0)), |m, n| gone.push((m.table(), n)));
        assert_eq!(
            gone,
            [(Some(Table::Summaries), 3)],
            "the oldest rows were the summaries"
        );
        assert_eq!(StoreMsg::Flush(oneshot::channel().0).table(), None);
    }

    #[test]
    fn a_failed_write_is_tried_first_again_and_counted_once() {
        let mut b = Backlog::new(cfg(100, 1000));
        b.push(StoreMsg::Rows(rows(100, 0)), |_, _| {});
        b.push(StoreMsg::Rows(rows(50, 100)), |_, _| {});
        let first = b.pop(false).expect("a full batch is ready");
        assert_eq!(b.rows, 50);
        b.unpop(first, |_, _| panic!("nothing lost"));
        assert_eq!(b.rows, 150);
        let again = b.pop(false).expect("ready");
        let StoreMsg::Rows(r) = again else { panic!("rows") };
        assert_eq!(r[0].sample.t_ns, 0, "the same batch again, first");
    }
}
