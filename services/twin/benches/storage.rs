//! Bytes per switch-day, the throw-as-unit layout against the previous one
//! (every 1 kHz row of every bearer), measured side by side in one run.
//!
//! One emulated three-bearer switch runs offline through a twin for
//! `--seconds` of switch time, throwing every 864 s (100 throws a day). The new
//! layout's database holds what the service stores: each throw's recording and
//! the summaries, compacted into hourly blocks. The previous layout's holds the
//! raw rows of the first two minutes (a throw and idle time), in the table the
//! previous layout kept every row in (the raw ring's table is that table). Each
//! is vacuumed and measured on disk; a day is each class's bytes scaled to 100
//! throws and 86,400 s.
//!
//! ```text
//! cargo bench -p repoint-twin --bench storage
//! cargo bench -p repoint-twin --bench storage -- --seconds 7200
//! ```
//! Under `cargo test` it runs a short version and checks the budget holds.

use std::time::Instant;

use repoint_emulator::Scenario;
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS, run_offline};
use repoint_twin::recordings::Retention;
use repoint_twin::store::Store;
use repoint_twin_core::{Twin, TwinConfig, TwinOutput};

/// Throws a day the issue sizes storage for, and its budget per switch-day.
const THROWS_A_DAY: f64 = 100.0;
const BUDGET_MB: f64 = 50.0;
const DAY_S: f64 = 86_400.0;

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Bytes the database takes once vacuumed (its pages, the WAL's included).
async fn size_of(store: Store) -> u64 {
    sqlx::query("VACUUM").execute(&store.writes).await.expect("vacuum");
    let pages: i64 = sqlx::query_scalar("PRAGMA page_count")
        .fetch_one(&store.writes)
        .await
        .expect("pages");
    let size: i64 = sqlx::query_scalar("PRAGMA page_size")
        .fetch_one(&store.writes)
        .await
        .expect("page size");
    store.close().await;
    (pages * size) as u64
}

async fn payload(store: &Store, sql: &str) -> f64 {
    sqlx::query_scalar::<_, i64>(sql)
        .fetch_one(&store.pool)
        .await
        .expect("measured") as f64
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let seconds = arg("--seconds", if full { 1800.0 } else { 120.0 });
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(run(seconds, full));
}

async fn run(seconds: f64, full: bool) {
    let fleet = FleetConfig {
        switches: 1,
        throw_interval_s: DAY_S / THROWS_A_DAY,
        ..FleetConfig::default()
    };
    let sw = repoint_plant::presets::preset(&fleet.preset).expect("preset").clone();
    let mut em = fleet.build(&Scenario::default(), OFFLINE_EPOCH_NS).expect("fleet");
    let mut cfg = TwinConfig::default();
    cfg.record.raw_rows = true;
    let mut twin = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw, &cfg).expect("twin");
    let mut out = TwinOutput::default();
    let (mut raw, mut samples) = (Vec::new(), 0u64);
    let raw_s = seconds.min(120.0);
    let t = Instant::now();
    run_offline(
        &mut em,
        seconds,
        fleet.rate_hz,
        |b| {
            twin.ingest(b, &mut out).expect("its bearers");
            samples += b.samples.len() as u64;
            // Raw rows only of the first minutes (the previous layout's sample).
            for r in out.rows.drain(..) {
                if (r.sample.t_ns - OFFLINE_EPOCH_NS) as f64 * 1e-9 < raw_s {
                    raw.push(r);
                }
            }
        },
        |_| {},
    )
    .expect("runs");
    twin.flush(&mut out);
    let twin_s = t.elapsed().as_secs_f64();
    let dir = tempfile::tempdir().expect("tempdir");

    // The throw-as-unit layout.
    let new_path = dir.path().join("new.sqlite");
    let store = Store::open(&new_path, None).await.expect("opens");
    store.switch_key("site-1", "sw-001").await.expect("key");
    for r in &out.recordings {
        store.insert_recording(r).await.expect("stored");
    }
    store.insert_summaries(&out.summaries).await.expect("stored");
    let end_ns = OFFLINE_EPOCH_NS + (seconds * 1e9) as i64 + 7_200_000_000_000;
    store
        .apply_retention(&Retention {
            raw_before_ns: 0,
            compact_before_ns: end_ns,
            summaries_before_ns: 0,
            throws_before_ns: 0,
            margin_before_ns: 0,
            margin_after_ns: 0,
        })
        .await
        .expect("compacted");
    let throw_payload = payload(&store, "SELECT SUM(LENGTH(data)) FROM throw_channels").await;
    let summary_payload = payload(&store, "SELECT SUM(LENGTH(data)) FROM summary_blocks").await;
    let recorded_samples = out.recordings.iter().map(|r| r.rows.len()).sum::<usize>();
    let throws = out.recordings.len() as f64;
    let new_bytes = size_of(store).await as f64;
    let empty_path = dir.path().join("empty.sqlite");
    let empty = Store::open(&empty_path, None).await.expect("opens");
    let empty_bytes = size_of(empty).await as f64;
    // SQLite's own overhead (pages, keys) shared by the classes as their payload.
    let overhead = (new_bytes - empty_bytes) / (throw_payload + summary_payload);
    let per_throw = throw_payload * overhead / throws;
    let per_second = summary_payload * overhead / seconds;
    let new_day = per_throw * THROWS_A_DAY + per_second * DAY_S;

    // The previous layout: every row.
    let old_path = dir.path().join("old.sqlite");
    let old = Store::open(&old_path, None).await.expect("opens");
    old.switch_key("site-1", "sw-001").await.expect("key");
    for chunk in raw.chunks(5000) {
        old.insert_rows(chunk).await.expect("stored");
    }
    let old_bytes = size_of(old).await as f64 - empty_bytes;
    let per_row = old_bytes / raw.len() as f64;
    let old_day = per_row * 3.0 * 1000.0 * DAY_S;

    let mb = |b: f64| b / 1e6;
    println!(
        "storage: one three-bearer switch, {seconds:.0} s of switch time at 1 kHz ({samples} bearer-samples, \
         twin {twin_s:.1} s), {} throws recorded ({recorded_samples} bearer-samples at full rate, margins 0.5 s)",
        out.recordings.len()
    );
    println!(
        "  throw-as-unit: {:.0} kB per throw ({:.1} bytes per bearer-sample), {:.1} bytes per second of summaries \
         (3 bearers, 13 channels x mean/min/max); SQLite overhead x{overhead:.2}",
        per_throw / 1e3,
        per_throw * throws / recorded_samples as f64,
        per_second
    );
    println!(
        "  previous layout: {:.1} bytes per row ({} rows of the first {raw_s:.0} s)",
        per_row,
        raw.len()
    );
    println!(
        "  per switch-day at {THROWS_A_DAY:.0} throws: throw-as-unit {:.1} MB (throws {:.1} + summaries {:.1}), \
         previous layout {:.0} MB: {:.0}x smaller; budget {BUDGET_MB:.0} MB",
        mb(new_day),
        mb(per_throw * THROWS_A_DAY),
        mb(per_second * DAY_S),
        mb(old_day),
        old_day / new_day
    );
    if !full {
        assert!(throws >= 1.0, "no throw recorded");
    }
    assert!(mb(new_day) <= BUDGET_MB, "{:.1} MB per switch-day", mb(new_day));
}
