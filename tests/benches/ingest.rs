//! Sustained end-to-end ingest. An emulated fleet (every switch throwing every
//! 2.5 s, 3 bearers at 1 kHz, binary telemetry) publishes over Zenoh on loopback to
//! a real `repoint serve` process, which steps a twin per switch and persists every
//! sample to SQLite, while a client measures REST latency. Baseline, in the same
//! run: the same number of rows written by a bare batched insert loop (the store's
//! own `insert_rows`, no Zenoh, no twins).
//!
//! ```text
//! cargo build --release -p repoint && cargo bench -p repoint-e2e --bench ingest
//! cargo bench -p repoint-e2e --bench ingest -- --switches 100 --seconds 20
//! ```
//! Under `cargo test` it runs a small version and checks nothing was lost.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::time::{Duration, Instant};

use repoint_api::TelemetryBatch;
use repoint_bus::BusConfig;
use repoint_e2e::*;
use repoint_emulator::Scenario;
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS};
use repoint_twin::store::{Store, TelemetryRow};
use repoint_twin_core::ModelValues;

/// Clock ticks per second in /proc/PID/stat (USER_HZ, 100 on Linux).
const USER_HZ: f64 = 100.0;
const PROBE_PERIOD: Duration = Duration::from_millis(20);
const MAX_PROBES: usize = 100_000;

fn main() {
    let args = BenchArgs::from_env();
    let full = args.full;
    let switches = args.get("--switches", 50.0, 2.0) as usize;
    let seconds = args.get("--seconds", 20.0, 2.0);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    // The same load twice: Rerun off, then on (every twin streamed to an .rrd file).
    let off = rt.block_on(run(switches, seconds, false));
    let on = rt.block_on(run(switches, seconds, true));
    rt.shutdown_timeout(Duration::from_secs(2));
    off.print();
    on.print();
    let rate = |r: &Report| r.persisted as f64 / (r.publish_s + r.drain_s);
    println!(
        "Rerun on / off: {:.3} of the end-to-end ingest rate (recording {} bytes, {} frames and events dropped)",
        rate(&on) / rate(&off),
        on.view_bytes,
        on.view_dropped
    );
    // A full run past capacity shows its drops; the small runs must lose nothing.
    if !full {
        for r in [&off, &on] {
            assert_eq!(
                r.persisted, r.offered,
                "samples lost between the fleet and the database"
            );
            assert_eq!(r.dropped + r.rejected, 0, "batches dropped or rejected");
        }
        assert!(on.view_bytes > 0, "nothing reached the recording");
    }
}

struct Report {
    switches: usize,
    offered: u64,
    persisted: u64,
    dropped: u64,
    rejected: u64,
    publish_s: f64,
    drain_s: f64,
    service_cpu_s: f64,
    bench_cpu_s: f64,
    latencies_ms: Vec<f64>,
    http_errors: usize,
    bare_s: f64,
    rerun: bool,
    view_bytes: u64,
    view_dropped: u64,
}

impl Report {
    fn print(&self) {
        let wall = self.publish_s + self.drain_s;
        let rate = self.persisted as f64 / wall;
        let bare = self.persisted as f64 / self.bare_s;
        let pct = |q: f64| {
            let n = self.latencies_ms.len();
            if n == 0 {
                return f64::NAN;
            }
            self.latencies_ms[((q * n as f64).ceil() as usize).clamp(1, n) - 1]
        };
        println!(
            "ingest: {} switches x 3 bearers at 1 kHz, binary telemetry, Rerun {}",
            self.switches,
            if self.rerun {
                "on (50 Hz frames per twin to an .rrd file)"
            } else {
                "off"
            }
        );
        println!(
            "  offered   {} bearer-samples in {:.1} s = {:.0} /s",
            self.offered,
            self.publish_s,
            self.offered as f64 / self.publish_s
        );
        println!(
            "  persisted {} rows, last {:.2} s after publishing ended: {rate:.0} bearer-samples/s end to end",
            self.persisted, self.drain_s
        );
        println!(
            "  dropped {} batches (overload), rejected {}: {}",
            self.dropped,
            self.rejected,
            if self.persisted == self.offered {
                "kept up, nothing lost"
            } else {
                "DID NOT KEEP UP"
            }
        );
        println!(
            "  REST: {} requests, p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms, {} errors",
            self.latencies_ms.len(),
            pct(0.5),
            pct(0.99),
            pct(1.0),
            self.http_errors
        );
        println!(
            "  service CPU {:.2} core ({:.2}% of a core per twin); bench process (emulator, client) {:.2} core",
            self.service_cpu_s / wall,
            100.0 * self.service_cpu_s / wall / self.switches as f64,
            self.bench_cpu_s / wall
        );
        println!(
            "  baseline: bare batched insert of the same rows {:.2} s = {bare:.0} rows/s; end to end / bare = {:.2}",
            self.bare_s,
            rate / bare
        );
    }
}

async fn run(switches: usize, seconds: f64, rerun: bool) -> Report {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut cfg = config(dir.path(), switches);
    cfg.checkpoint_interval_s = 10.0;
    if rerun {
        cfg.rerun.save = Some(dir.path().join("ingest.rrd"));
    }
    let addr = addr_of(&cfg);
    let path = dir.path().join("repoint.toml");
    std::fs::write(&path, toml_of(&cfg)).expect("config written");
    let svc = ServeProcess::start(&path);
    assert!(
        ready(&addr, Duration::from_secs(30)).await,
        "service did not become ready"
    );

    let fleet = FleetConfig {
        switches,
        throw_interval_s: 2.5,
        ..FleetConfig::default()
    };
    let stop = Arc::new(AtomicBool::new(false));
    let prober = tokio::spawn(probe(addr.clone(), switches, stop.clone()));
    let (cpu0, self0) = (cpu_s(svc.pid()), cpu_s(std::process::id()));
    let t0 = Instant::now();
    let stats = repoint_emulator::run_online(
        &fleet,
        &Scenario::default(),
        &BusConfig::connect_to(zenoh_port(&cfg)),
        Some(Duration::from_secs_f64(seconds)),
        std::future::pending(),
    )
    .await
    .expect("fleet runs");
    let publish_s = t0.elapsed().as_secs_f64();

    // Wait for the last rows to be committed (bounded: no progress for 3 s ends it).
    let (mut rows, mut progressed) = (0, Instant::now());
    let mut done_at = Instant::now();
    while rows < stats.samples && progressed.elapsed() < Duration::from_secs(3) {
        let now = metric(&addr, "repoint_store_rows_total").await;
        if now > rows {
            rows = now;
            progressed = Instant::now();
            done_at = progressed;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let drain_s = done_at.saturating_duration_since(t0).as_secs_f64() - publish_s;
    let (cpu1, self1) = (cpu_s(svc.pid()), cpu_s(std::process::id()));
    stop.store(true, Relaxed);
    let (mut latencies_ms, http_errors) = prober.await.expect("prober");
    latencies_ms.sort_by(f64::total_cmp);
    let dropped = metric(&addr, "repoint_ingest_dropped_total").await;
    let view_dropped = metric(&addr, "repoint_view_dropped_total").await;
    let rejected = metric(&addr, "repoint_ingest_rejects_total").await;
    assert!(svc.terminate(), "graceful shutdown");

    let store = Store::open(&cfg.database, None).await.expect("database opens");
    let mut persisted = 0;
    for s in &cfg.switches {
        persisted += store.telemetry_rows(&s.site, &s.switch).await.expect("count") as u64;
    }
    store.close().await;

    let bare_s = bare_insert(dir.path(), &fleet, seconds, persisted as usize, cfg.store_batch_rows).await;
    Report {
        switches,
        offered: stats.samples,
        persisted,
        dropped,
        rejected,
        publish_s,
        drain_s: drain_s.max(0.0),
        service_cpu_s: cpu1 - cpu0,
        bench_cpu_s: self1 - self0,
        latencies_ms,
        http_errors,
        bare_s,
        rerun,
        view_bytes: if rerun {
            file_bytes(&dir.path().join("ingest.rrd"))
        } else {
            0
        },
        view_dropped,
    }
}

/// Size of a recording, bytes.
fn file_bytes(path: &std::path::Path) -> u64 {
    std::fs::metadata(path).map_or(0, |m| m.len())
}

/// GET the list, a switch, its health and its margins in turn, every 20 ms.
async fn probe(addr: String, switches: usize, stop: Arc<AtomicBool>) -> (Vec<f64>, usize) {
    let client = reqwest::Client::new();
    let (mut lat, mut errors) = (Vec::new(), 0);
    let mut tick = tokio::time::interval(PROBE_PERIOD);
    for i in 0..MAX_PROBES {
        tick.tick().await;
        if stop.load(Relaxed) {
            break;
        }
        let sw = format!("/api/v1/switches/site-1/sw-{:03}", i / 4 % switches + 1);
        let path = match i % 4 {
            0 => "/api/v1/switches".to_string(),
            1 => sw,
            2 => format!("{sw}/health"),
            _ => format!("{sw}/margins"),
        };
        let t = Instant::now();
        let ok = match client.get(format!("http://{addr}{path}")).send().await {
            Ok(r) => r.status().is_success() && r.bytes().await.is_ok(),
            Err(_) => false,
        };
        lat.push(t.elapsed().as_secs_f64() * 1e3);
        errors += usize::from(!ok);
    }
    (lat, errors)
}

/// User plus system CPU seconds of a process so far.
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the parenthesised name: state is the first, utime the 12th, stime the 13th.
    let rest = stat.rsplit_once(") ").map_or("", |(_, r)| r);
    let f: Vec<f64> = rest.split(' ').map(|x| x.parse().unwrap_or(0.0)).collect();
    f.get(11).zip(f.get(12)).map_or(0.0, |(u, s)| (u + s) / USER_HZ)
}

/// Seconds to write `rows` telemetry rows, as the fleet produced them, in batches of
/// `batch_rows` through the store, into a fresh database.
async fn bare_insert(dir: &std::path::Path, fleet: &FleetConfig, seconds: f64, rows: usize, batch_rows: usize) -> f64 {
    // One switch's telemetry, copied to every switch id (the insert cost is the same).
    let one = FleetConfig {
        switches: 1,
        ..fleet.clone()
    };
    let mut emulated = one.build(&Scenario::default(), OFFLINE_EPOCH_NS).expect("fleet");
    let mut batches: Vec<TelemetryBatch> = Vec::new();
    repoint_emulator::fleet::run_offline(&mut emulated, seconds, one.rate_hz, |b| batches.push(b.clone()), |_| {})
        .expect("offline run");
    let store = Store::open(&dir.join("bare.sqlite"), None)
        .await
        .expect("database opens");
    let mut keys = Vec::new();
    for i in 0..fleet.switches {
        keys.push(
            store
                .switch_key("site-1", &FleetConfig::switch_id(i))
                .await
                .expect("key"),
        );
    }
    let t = Instant::now();
    let (mut pending, mut written) = (Vec::with_capacity(batch_rows), 0);
    'outer: for b in &batches {
        for &switch_key in &keys {
            for s in &b.samples {
                if written + pending.len() == rows {
                    break 'outer;
                }
                pending.push(TelemetryRow {
                    switch_key,
                    bearer: b.bearer,
                    sample: *s,
                    model: Some(ModelValues {
                        current_a: f64::from(s.current_a),
                        motor_speed_rad_s: f64::from(s.motor_speed_rad_s),
                        cam_angle_rad: f64::from(s.cam_angle_rad),
                        cam_torque_nm: 0.0,
                    }),
                });
                if pending.len() == batch_rows {
                    store.insert_rows(&pending).await.expect("insert");
                    written += pending.len();
                    pending.clear();
                }
            }
        }
    }
    store.insert_rows(&pending).await.expect("insert");
    let elapsed = t.elapsed().as_secs_f64();
    store.close().await;
    elapsed
}
