//! Retention on a database at its size cap: the store refuses raw ring rows as
//! a full disk, retention still trims the ring and compacts summaries (past the
//! cap, briefly), frees their room, and rows are taken again.

use repoint_api::{DriveStatus, Sample};
use repoint_twin::recordings::Retention;
use repoint_twin::store::{Store, TelemetryRow, WriteFault};

fn rows(from: usize, n: usize) -> Vec<TelemetryRow> {
    (from..from + n)
        .map(|i| TelemetryRow {
            switch_key: 1,
            bearer: repoint_api::BearerNumber::from_index(i % 3).expect("valid"),
            sample: Sample {
                seq: i as u64,
                t_ns: 1_000_000_000 * 1_000_000 + (i / 3) as i64 * 1_000_000,
                terminal_voltage_v: 40.0,
                current_a: 2.5,
                motor_speed_rad_s: 100.0,
                motor_angle_rad: i as f64,
                cam_angle_rad: 1.0,
                motor_temperature_c: 30.0,
                gearhead_temperature_c: 25.0,
                supply_voltage_v: 110.0,
                drive_status: DriveStatus::Running,
            },
            model: None,
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn retention_frees_room_at_the_size_cap() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(&dir.path().join("capped.sqlite"), Some(2))
        .await
        .expect("opens");
    assert_eq!(store.switch_key("site-1", "sw-001").await.expect("key"), 1);
    let mut written = 0;
    let fault = loop {
        match store.insert_rows(&rows(written, 3000)).await {
            Ok(()) => written += 3000,
            Err(e) => break e.fault(),
        }
        assert!(written < 1_000_000, "a 2 MiB cap never filled");
    };
    assert_eq!(fault, WriteFault::DiskFull);
    assert!(written > 3000, "only {written} rows fit");
    // Summaries of the same rows, then everything but the last second of the
    // ring goes and the summaries older than it are compacted.
    let all = rows(0, written);
    let mut rec = repoint_twin_core::Recorder::new(3, 1, Default::default());
    let mut out = repoint_twin_core::TwinOutput::default();
    for r in &all {
        rec.row(*r, &mut out);
    }
    rec.flush(&mut out);
    let last_t = all[all.len() - 1].sample.t_ns;
    let compact_at = last_t + 7_200_000_000_000;
    let retention = Retention {
        raw_before_ns: last_t - 1_000_000_000,
        compact_before_ns: compact_at,
        summaries_before_ns: 0,
        throws_before_ns: 0,
        margin_before_ns: 0,
        margin_after_ns: 0,
    };
    let done = store
        .apply_retention(&retention)
        .await
        .expect("retention runs at the cap");
    assert!(done.raw_rows_removed > 0, "{done:?}");
    store.insert_rows(&rows(written, 3000)).await.expect("room again");
    // The summaries are taken at the cap too (their room came from the ring).
    store.insert_summaries(&out.summaries).await.expect("summaries stored");
    let done = store.apply_retention(&retention).await.expect("compaction runs");
    assert_eq!(done.summaries_compacted as usize, out.summaries.len(), "{done:?}");
    let blocks: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM summary_blocks")
        .fetch_one(&store.pool)
        .await
        .expect("counted");
    assert!(blocks > 0, "the summaries live on in blocks");
    let summarised = store.summarised_samples("site-1", "sw-001").await.expect("counted");
    assert_eq!(summarised as usize, written, "every row summarised once");
    store.close().await;
}
