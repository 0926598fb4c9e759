//! A database written by the layout before migration 0005 (telemetry whose model
//! columns were required, throws without an outcome) opens with its rows intact,
//! and then takes a late sample without model values.

use std::borrow::Cow;

use repoint_api::{DriveStatus, Sample};
use repoint_twin::store::{Store, TelemetryRow};
use sqlx::sqlite::SqliteConnectOptions;

#[tokio::test(flavor = "multi_thread")]
async fn a_database_of_the_previous_layout_migrates_without_losing_rows() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("old.sqlite");
    {
        let pool = sqlx::SqlitePool::connect_with(SqliteConnectOptions::new().filename(&path).create_if_missing(true))
            .await
            .expect("pool");
        let mut old = sqlx::migrate!("../../migrations");
        old.migrations = Cow::Owned(old.migrations.iter().filter(|m| m.version <= 4).cloned().collect());
        old.run(&pool).await.expect("the previous layout");
        for q in [
            "INSERT INTO switches VALUES ('site-1', 'sw-001', 'case-study-mainline', '{}', 1, NULL)",
            "INSERT INTO switch_ids (site, switch) VALUES ('site-1', 'sw-001')",
            "INSERT INTO telemetry VALUES (1, 2, 1000, 7, 1.0, 2.0, 3.0, 4.0, 0.5, 20.0, 21.0, 110.0, 1, 2.1, 3.1, 0.51, 99.0)",
            "INSERT INTO throws (site, switch, started_ns, ended_ns, direction, duration_s, locked, peak_current_a, \
             electrical_energy_j, bearers_json) VALUES ('site-1', 'sw-001', 0, 2000000000, 'normal_to_reverse', 2.0, 0, \
             20.0, 500.0, '[]')",
        ] {
            sqlx::query(q).execute(&pool).await.expect(q);
        }
        pool.close().await;
    }
    let store = Store::open(&path, None).await.expect("migrates");
    let row: (i64, f64, Option<f64>) =
        sqlx::query_as("SELECT seq, current_a, model_cam_torque_nm FROM telemetry WHERE bearer = 2")
            .fetch_one(&store.pool)
            .await
            .expect("the old row");
    assert_eq!(row, (7, 2.0, Some(99.0)));
    let throws = store.throws("site-1", "sw-001", 10).await.expect("throws");
    assert_eq!(throws.len(), 1);
    assert_eq!(throws[0].outcome, repoint_estimator::ThrowOutcome::NotLocked);
    // A late sample: stored, no model values.
    let sample = Sample {
        seq: 8,
        t_ns: 2000,
        terminal_voltage_v: 1.0,
        current_a: 2.5,
        motor_speed_rad_s: 3.0,
        motor_angle_rad: 4.0,
        cam_angle_rad: 0.5,
        motor_temperature_c: 20.0,
        gearhead_temperature_c: 21.0,
        supply_voltage_v: 110.0,
        drive_status: DriveStatus::Running,
    };
    store
        .insert_rows(&[TelemetryRow {
            switch_key: 1,
            bearer: 2,
            sample,
            model: None,
        }])
        .await
        .expect("a late row");
    let late: (f64, Option<f64>) = sqlx::query_as("SELECT current_a, model_current_a FROM telemetry WHERE t_ns = 2000")
        .fetch_one(&store.pool)
        .await
        .expect("the late row");
    assert_eq!(late, (2.5, None));
}
