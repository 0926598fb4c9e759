//! Storage by what the data is, on a twin fed an emulated switch's telemetry:
//! each throw stored and read back identical (measured bit for bit, the model
//! to the f32 it is kept as), summaries
//! against a direct computation over the raw samples (as rows and after
//! compaction into blocks), and history across the classes (full rate inside
//! the throws' recordings, summaries between them) against the raw samples.

use repoint_api::BearerNumber;
use std::collections::BTreeMap;

use repoint_emulator::Scenario;
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS, run_offline};
use repoint_twin::recordings::Retention;
use repoint_twin::store::Store;
use repoint_twin_core::{Channel, TelemetryRow, Twin, TwinConfig, TwinOutput};

const SECOND: i64 = 1_000_000_000;

fn twin_output(seconds: f64) -> TwinOutput {
    let fleet = FleetConfig {
        switches: 1,
        throw_interval_s: 4.0,
        ..FleetConfig::default()
    };
    let mut em = fleet.build(&Scenario::default(), OFFLINE_EPOCH_NS).expect("fleet");
    let mut batches = Vec::new();
    run_offline(&mut em, seconds, fleet.rate_hz, |b| batches.push(b.clone()), |_| {}).expect("runs");
    let sw = repoint_plant::presets::preset(&fleet.preset).expect("preset").clone();
    let mut cfg = TwinConfig::default();
    cfg.record.raw_rows = true;
    let mut twin = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw, &cfg).expect("twin");
    let mut out = TwinOutput::default();
    for b in &batches {
        twin.ingest(b, &mut out).expect("its bearers");
    }
    twin.flush(&mut out);
    out
}

async fn stored(out: &TwinOutput, raw: bool) -> (tempfile::TempDir, Store) {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(&dir.path().join("t.sqlite"), None).await.expect("opens");
    assert_eq!(store.switch_key("site-1", "sw-001").await.expect("key"), 1);
    for r in &out.recordings {
        store.insert_recording(r).await.expect("throw stored");
    }
    store.insert_summaries(&out.summaries).await.expect("summaries stored");
    if raw {
        store.insert_rows(&out.rows).await.expect("raw stored");
    }
    (dir, store)
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn throws_summaries_and_history_read_back_as_the_twin_made_them() {
    let out = twin_output(13.0);
    assert!(out.recordings.len() >= 3, "{} throws recorded", out.recordings.len());
    let (_dir, store) = stored(&out, false).await;

    // Each throw, read back: every row identical, model values included.
    let throws = store.throws("site-1", "sw-001", 100).await.expect("throws");
    assert_eq!(throws.len(), out.recordings.len());
    for t in &throws {
        let id = t.id.expect("id");
        let back = store
            .recording("site-1", "sw-001", id, &[])
            .await
            .expect("read")
            .expect("there");
        let made = out
            .recordings
            .iter()
            .find(|r| r.record.started_ns == t.started_ns)
            .expect("made");
        let rows: Vec<TelemetryRow> = back.bearers.iter().flat_map(|b| b.rows(1)).collect();
        assert_eq!(rows.len(), made.rows.len());
        // Measurements bit for bit; the model's values as kept, to f32.
        let as_kept: Vec<TelemetryRow> = made
            .rows
            .iter()
            .map(|r| TelemetryRow {
                model: r.model.map(|m| repoint_twin_core::ModelValues {
                    current_a: f64::from(m.current_a as f32),
                    motor_speed_rad_s: f64::from(m.motor_speed_rad_s as f32),
                    cam_angle_rad: f64::from(m.cam_angle_rad as f32),
                    cam_torque_nm: f64::from(m.cam_torque_nm as f32),
                }),
                ..*r
            })
            .collect();
        assert!(rows == as_kept, "throw {id} read back differs");
        assert!(
            made.rows.iter().all(|r| r.model.is_some()),
            "stepped rows carry the model"
        );
        assert_eq!((back.from_ns, back.to_ns), (made.from_ns, made.to_ns));
        // The margins: half a second either side of the throw.
        assert_eq!(made.from_ns, t.started_ns - SECOND / 2);
        assert_eq!(made.to_ns, t.ended_ns + SECOND / 2);
    }

    // Summaries against the raw rows, as rows and after compaction.
    let t0 = out.rows[0].sample.t_ns.div_euclid(SECOND) * SECOND;
    let t1 = out.rows.last().expect("rows").sample.t_ns + 1;
    // Rows keep every statistic as computed; blocks keep them as f32 (seven
    // digits; a measurement's min and max exactly, it came as f32).
    let check = |points: &[repoint_twin::recordings::SummaryPoint], bearer: BearerNumber, c: Channel, tol: f64| {
        assert!(points.len() >= 12, "{} summaries", points.len());
        for p in points {
            let v: Vec<f64> = out
                .rows
                .iter()
                .filter(|r| r.bearer == bearer && (p.t_ns..p.t_ns + SECOND).contains(&r.sample.t_ns))
                .filter_map(|r| c.of(&r.sample, r.model.as_ref()))
                .collect();
            let s = p.stat.expect("summarised");
            assert!(
                (s.mean - mean(&v)).abs() <= tol * s.mean.abs().max(1.0),
                "{c:?} at {}",
                p.t_ns
            );
            let (lo, hi) = (
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            );
            assert!(
                (s.min - lo).abs() <= tol * lo.abs() && (s.max - hi).abs() <= tol * hi.abs(),
                "{c:?}"
            );
        }
    };
    for c in [Channel::Current, Channel::MotorTemperature, Channel::ModelCamTorque] {
        for bearer in BearerNumber::first(3) {
            check(
                &store.summary_points(1, bearer, c, t0, t1).await.expect("rows"),
                bearer,
                c,
                1e-12,
            );
        }
    }
    let retention = Retention {
        raw_before_ns: 0,
        compact_before_ns: t1 + 2 * 3_600 * SECOND,
        summaries_before_ns: 0,
        throws_before_ns: 0,
        margin_before_ns: 0,
        margin_after_ns: 0,
    };
    let done = store.apply_retention(&retention).await.expect("compacts");
    assert_eq!(done.summaries_compacted as usize, out.summaries.len());
    for c in [Channel::Current, Channel::ModelCamTorque] {
        check(
            &store.summary_points(1, b(2), c, t0, t1).await.expect("blocks"),
            b(2),
            c,
            1e-7,
        );
    }
    // A measurement's extremes come back exactly.
    let exact = store
        .summary_points(1, b(2), Channel::SupplyVoltage, t0, t1)
        .await
        .expect("blocks");
    check(&exact, b(2), Channel::SupplyVoltage, 1e-7);
    assert!(
        exact
            .iter()
            .all(|p| p.stat.is_some_and(|s| f64::from(s.min as f32) == s.min))
    );
    assert_eq!(
        store.summarised_samples("site-1", "sw-001").await.expect("counted") as usize,
        out.rows.len()
    );

    // History across the classes. Coarse buckets: the raw rows' means exactly.
    let h = store
        .history("site-1", "sw-001", b(1), Channel::Current, t0, t0 + 12 * SECOND, 4)
        .await
        .expect("history");
    assert_eq!(h.len(), 4);
    for (b, v, n) in &h {
        let raw: Vec<f64> = out
            .rows
            .iter()
            .filter(|r| r.bearer == 1 && (*b..b + 3 * SECOND).contains(&r.sample.t_ns))
            .map(|r| f64::from(r.sample.current_a))
            .collect();
        assert_eq!(*n as usize, raw.len());
        assert!(
            (v - mean(&raw)).abs() < 1e-6 * v.abs().max(1.0),
            "f32 statistics in blocks"
        );
    }
    // Fine buckets (0.1 s): full rate within the recordings, each summary at
    // its interval's start elsewhere.
    let windows: Vec<(i64, i64)> = out.recordings.iter().map(|r| (r.from_ns, r.to_ns)).collect();
    let recorded = |t: i64| windows.iter().any(|w| (w.0..=w.1).contains(&t));
    let bucket = SECOND / 10;
    let mut want: BTreeMap<i64, (f64, i64)> = BTreeMap::new();
    let bearer1: Vec<&TelemetryRow> = out.rows.iter().filter(|r| r.bearer == 1).collect();
    for r in bearer1.iter().filter(|r| recorded(r.sample.t_ns)) {
        let e = want.entry((r.sample.t_ns - t0) / bucket).or_default();
        e.0 += f64::from(r.sample.current_a);
        e.1 += 1;
    }
    let seconds: Vec<i64> = (0..12).map(|k| t0 + k * SECOND).collect();
    for s in seconds {
        let inside: Vec<f64> = bearer1
            .iter()
            .filter(|r| (s..s + SECOND).contains(&r.sample.t_ns))
            .map(|r| f64::from(r.sample.current_a))
            .collect();
        let any_recorded = bearer1
            .iter()
            .any(|r| (s..s + SECOND).contains(&r.sample.t_ns) && recorded(r.sample.t_ns));
        if !any_recorded && !inside.is_empty() {
            let e = want.entry((s - t0) / bucket).or_default();
            e.0 += inside.iter().sum::<f64>();
            e.1 += inside.len() as i64;
        }
    }
    let fine = store
        .history("site-1", "sw-001", b(1), Channel::Current, t0, t0 + 12 * SECOND, 120)
        .await
        .expect("fine history");
    let got: BTreeMap<i64, (f64, i64)> = fine.iter().map(|(b, v, n)| ((b - t0) / bucket, (*v, *n))).collect();
    assert_eq!(got.keys().collect::<Vec<_>>(), want.keys().collect::<Vec<_>>());
    for (k, (sum, n)) in &want {
        let (v, m) = got[k];
        assert_eq!(m, *n, "bucket {k}");
        assert!(
            (v - sum / *n as f64).abs() < 1e-9,
            "bucket {k}: {v} vs {}",
            sum / *n as f64
        );
    }
    store.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_raw_ring_adds_full_rate_history_between_throws() {
    let out = twin_output(6.0);
    let (_dir, store) = stored(&out, true).await;
    let t0 = out.rows[0].sample.t_ns;
    // A tenth of a second between throws: every sample, from the ring.
    let quiet = out.recordings[0].to_ns + SECOND / 4;
    let h = store
        .history(
            "site-1",
            "sw-001",
            b(2),
            Channel::SupplyVoltage,
            quiet,
            quiet + SECOND / 10,
            100,
        )
        .await
        .expect("history");
    let raw = out
        .rows
        .iter()
        .filter(|r| r.bearer == 2 && (quiet..quiet + SECOND / 10).contains(&r.sample.t_ns))
        .count();
    assert!(raw >= 95, "{raw} samples in 0.1 s after {t0}");
    assert_eq!(
        h.iter().map(|p| p.2).sum::<i64>() as usize,
        raw,
        "every sample of the ring"
    );
    store.close().await;
}

fn b(n: u8) -> BearerNumber {
    BearerNumber::new(n).expect("a bearer number")
}
