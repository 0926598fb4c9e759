//! Retention on a database at its size cap: the store refuses rows as a full
//! disk, retention still turns old rows into means (past the cap, briefly) and
//! frees their room, and rows are taken again.

use repoint_api::{DriveStatus, Sample};
use repoint_twin::store::{Store, TelemetryRow, WriteFault};

fn rows(from: usize, n: usize) -> Vec<TelemetryRow> {
    (from..from + n)
        .map(|i| TelemetryRow {
            switch_key: 1,
            bearer: (i % 3) as u8 + 1,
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
    // Everything older than the last second of rows becomes means.
    let last_t = rows(written - 1, 1)[0].sample.t_ns;
    let removed = store
        .apply_retention(last_t - 1_000_000_000, 0)
        .await
        .expect("retention runs at the cap");
    assert!(removed > 0);
    store.insert_rows(&rows(written, 3000)).await.expect("room again");
    let means: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM telemetry_1s")
        .fetch_one(&store.pool)
        .await
        .expect("counted");
    assert!(means > 0, "the old rows live on as means");
    store.close().await;
}
