//! A database written by the previous layout (every raw row in `telemetry`,
//! one-second means in `telemetry_1s`, throws without recordings) moves to the
//! throw-as-unit layout without losing what it holds: the raw rows within a
//! throw's window become its recording (measurements exactly, the model to
//! f32); all raw rows become summaries
//! equal to a direct computation over them; the old means stay summaries; and
//! history across the old and new classes reads on.

use std::borrow::Cow;

use repoint_api::{BearerNumber, DriveStatus, Sample};
use repoint_twin::recordings::Retention;
use repoint_twin::store::{Store, TelemetryRow};
use repoint_twin_core::{Channel, ModelValues};
use sqlx::sqlite::SqliteConnectOptions;

const T0: i64 = 1_767_225_600_000_000_000;
const MS: i64 = 1_000_000;

/// Three bearers, 4 s at 1 kHz, a throw from 1.0 s to 3.0 s; late rows (no model)
/// every 97th.
fn raw_rows() -> Vec<TelemetryRow> {
    (0..4000i64)
        .flat_map(|i| {
            (1..=3u8).map(move |b| {
                let moving = (1000..3000).contains(&i);
                let x = i as f32 * 1e-3;
                TelemetryRow {
                    switch_key: 1,
                    bearer: BearerNumber::new(b).expect("valid"),
                    sample: Sample {
                        seq: i as u64,
                        t_ns: T0 + i * MS,
                        terminal_voltage_v: if moving { 40.0 + x } else { 0.0 },
                        current_a: if moving {
                            10.0 * (x - 1.0).sin() + f32::from(b)
                        } else {
                            0.01 * (i % 3) as f32
                        },
                        motor_speed_rad_s: if moving { 150.0 } else { 0.0 },
                        motor_angle_rad: i as f64 * 0.15,
                        cam_angle_rad: (x - 1.0).clamp(0.0, 2.0) * 1.5,
                        motor_temperature_c: 20.0 + x,
                        gearhead_temperature_c: 18.0,
                        supply_voltage_v: 110.0 - 0.1 * (i % 7) as f32,
                        drive_status: if moving {
                            DriveStatus::Running
                        } else {
                            DriveStatus::Idle
                        },
                    },
                    model: (i % 97 != 0).then(|| ModelValues {
                        current_a: f64::from(x).cos() * 9.0,
                        motor_speed_rad_s: 149.5,
                        cam_angle_rad: f64::from(x) * 0.7,
                        cam_torque_nm: 123.456 + f64::from(b),
                    }),
                }
            })
        })
        .collect()
}

/// A row as a recording keeps it: measurements as they are, the model to f32.
fn kept(r: &TelemetryRow) -> TelemetryRow {
    TelemetryRow {
        model: r.model.map(|m| ModelValues {
            current_a: f64::from(m.current_a as f32),
            motor_speed_rad_s: f64::from(m.motor_speed_rad_s as f32),
            cam_angle_rad: f64::from(m.cam_angle_rad as f32),
            cam_torque_nm: f64::from(m.cam_torque_nm as f32),
        }),
        ..*r
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_database_of_the_previous_layout_moves_to_recordings_and_summaries_losing_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("old.sqlite");
    let rows = raw_rows();
    {
        let pool = sqlx::SqlitePool::connect_with(SqliteConnectOptions::new().filename(&path).create_if_missing(true))
            .await
            .expect("pool");
        let mut old = sqlx::migrate!("../../migrations");
        old.migrations = Cow::Owned(old.migrations.iter().filter(|m| m.version <= 6).cloned().collect());
        old.run(&pool).await.expect("the previous layout");
        for q in [
            "INSERT INTO switches VALUES ('site-1', 'sw-001', 'case-study-mainline', '{}', 1, NULL)",
            "INSERT INTO switch_ids (site, switch) VALUES ('site-1', 'sw-001')",
            // A mean of the old layout, an hour before the raw rows.
            "INSERT INTO telemetry_1s VALUES (1, 1, 1767222000000000000, 1000, 0.0, 0.25, 0.5, 0.0, 0.0, 15.0, 14.0, 111.0, NULL, 80.0)",
        ] {
            sqlx::query(q).execute(&pool).await.expect(q);
        }
        sqlx::query(
            "INSERT INTO throws (site, switch, started_ns, ended_ns, direction, duration_s, locked, peak_current_a, \
             electrical_energy_j, bearers_json, outcome) VALUES ('site-1', 'sw-001', ?, ?, 'normal_to_reverse', 2.0, 1, \
             20.0, 500.0, '[]', 'locked')",
        )
        .bind(T0 + 1000 * MS)
        .bind(T0 + 3000 * MS)
        .execute(&pool)
        .await
        .expect("a throw");
        for r in &rows {
            let s = &r.sample;
            sqlx::query("INSERT INTO telemetry VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)")
                .bind(1)
                .bind(i64::from(r.bearer.get()))
                .bind(s.t_ns)
                .bind(s.seq as i64)
                .bind(f64::from(s.terminal_voltage_v))
                .bind(f64::from(s.current_a))
                .bind(f64::from(s.motor_speed_rad_s))
                .bind(s.motor_angle_rad)
                .bind(f64::from(s.cam_angle_rad))
                .bind(f64::from(s.motor_temperature_c))
                .bind(f64::from(s.gearhead_temperature_c))
                .bind(f64::from(s.supply_voltage_v))
                .bind(s.drive_status as i64)
                .bind(r.model.map(|m| m.current_a))
                .bind(r.model.map(|m| m.motor_speed_rad_s))
                .bind(r.model.map(|m| m.cam_angle_rad))
                .bind(r.model.map(|m| m.cam_torque_nm))
                .execute(&pool)
                .await
                .expect("a raw row");
        }
        pool.close().await;
    }
    let store = Store::open(&path, None).await.expect("migrates");
    let margin = 500 * MS;
    let done = store
        .apply_retention(&Retention {
            raw_before_ns: i64::MAX,
            compact_before_ns: 0,
            summaries_before_ns: 0,
            throws_before_ns: 0,
            margin_before_ns: margin,
            margin_after_ns: margin,
        })
        .await
        .expect("retention moves the old rows");
    assert_eq!(done.legacy_rows_moved as usize, rows.len());
    let legacy: Option<i64> = sqlx::query_scalar("SELECT 1 FROM sqlite_master WHERE name = 'legacy_telemetry'")
        .fetch_optional(&store.pool)
        .await
        .expect("asked");
    assert!(legacy.is_none(), "the old table is gone once moved");

    // The throw's recording: the raw rows of its window with the margins, exactly.
    let throws = store.throws("site-1", "sw-001", 10).await.expect("throws");
    assert_eq!(throws.len(), 1);
    assert!(throws[0].recorded);
    let id = throws[0].id.expect("stored throws have ids");
    let rec = store
        .recording("site-1", "sw-001", id, &[])
        .await
        .expect("read")
        .expect("recorded");
    assert_eq!((rec.from_ns, rec.to_ns), (T0 + 500 * MS, T0 + 3500 * MS));
    for b in &rec.bearers {
        let want: Vec<TelemetryRow> = rows
            .iter()
            .filter(|r| r.bearer == b.bearer && (rec.from_ns..=rec.to_ns).contains(&r.sample.t_ns))
            .map(kept)
            .collect();
        assert_eq!(b.rows(1), want, "bearer {}", b.bearer);
    }

    // Summaries of every second, against a direct computation over the rows.
    for bearer in 1..=3u8 {
        let points = store
            .summary_points(
                1,
                BearerNumber::new(bearer).expect("valid"),
                Channel::Current,
                T0,
                T0 + 4000 * MS,
            )
            .await
            .expect("summaries");
        assert_eq!(points.len(), 4);
        for p in &points {
            let v: Vec<f64> = rows
                .iter()
                .filter(|r| r.bearer == bearer && (p.t_ns..p.t_ns + p.interval_ns).contains(&r.sample.t_ns))
                .map(|r| f64::from(r.sample.current_a))
                .collect();
            let s = p.stat.expect("current summarised");
            assert_eq!(p.samples as usize, v.len());
            assert!((s.mean - v.iter().sum::<f64>() / v.len() as f64).abs() < 1e-9);
            assert_eq!(s.min, v.iter().copied().fold(f64::INFINITY, f64::min));
            assert_eq!(s.max, v.iter().copied().fold(f64::NEG_INFINITY, f64::max));
        }
    }
    // The old mean is a summary still, and history reads across both.
    let hour = 3_600_000_000_000;
    let h = store
        .history(
            "site-1",
            "sw-001",
            BearerNumber::new(1).expect("valid"),
            Channel::Current,
            T0 - hour,
            T0 + 4000 * MS,
            2,
        )
        .await
        .expect("history");
    assert_eq!(h.len(), 2, "{h:?}");
    assert_eq!((h[0].1, h[0].2), (0.25, 1000), "the old mean, its samples");
    assert_eq!(h[1].2, 4000, "the moved rows");
    let torque = store
        .history(
            "site-1",
            "sw-001",
            BearerNumber::new(1).expect("valid"),
            Channel::ModelCamTorque,
            T0 - hour,
            T0 - hour + 1_000_000_000,
            1,
        )
        .await
        .expect("history");
    assert_eq!(torque, vec![(T0 - hour, 80.0, 1000)]);
}

/// An alarm row another version wrote, with a cause this one does not name, is
/// left as it is: not shown, not cleared, not an error for the rows beside it;
/// a severity it does not name shows as a fault.
#[tokio::test(flavor = "multi_thread")]
async fn alarm_rows_this_version_does_not_name_are_left_as_stored() {
    use repoint_api::{Alarm, AlarmSeverity, AlarmState, CauseKind};
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("twin.db");
    let store = Store::open(&path, None).await.expect("open");
    let alarm = |cause, bearer| Alarm {
        id: 0,
        cause,
        bearer: Some(bearer),
        severity: AlarmSeverity::Degraded,
        message: format!("{cause} on bearer {bearer}"),
        state: AlarmState::Raised,
        raised_ns: T0,
        acknowledged_ns: None,
        cleared_ns: None,
    };
    let open = [
        alarm(CauseKind::FrictionRise, BearerNumber::new(2).expect("valid")),
        alarm(CauseKind::NotContributing, BearerNumber::new(1).expect("valid")),
    ];
    store.adopt_alarms("s", "w", &open, T0).await.expect("adopt");
    let listed = store
        .alarms(Some(&"s/w".parse().expect("valid")), None, false, 10)
        .await
        .expect("alarms");
    assert_eq!(listed.len(), 2, "{listed:?}");
    let other_id = (listed.iter().find(|(_, _, a)| a.cause == CauseKind::NotContributing))
        .map(|(_, _, a)| a.id)
        .expect("listed");

    // What a newer version could have written.
    let pool = sqlx::SqlitePool::connect_with(SqliteConnectOptions::new().filename(&path))
        .await
        .expect("raw connection");
    for q in [
        "UPDATE alarms SET cause = 'gearbox_wear' WHERE cause = 'not_contributing'",
        "UPDATE alarms SET severity = 'critical' WHERE cause = 'friction_rise'",
    ] {
        sqlx::query(q).execute(&pool).await.expect(q);
    }
    let listed = store
        .alarms(Some(&"s/w".parse().expect("valid")), None, false, 10)
        .await
        .expect("alarms");
    let causes: Vec<_> = listed.iter().map(|(_, _, a)| (a.cause, a.severity)).collect();
    assert_eq!(causes, [(CauseKind::FrictionRise, AlarmSeverity::Fault)]);
    // The newest row is the other version's: a limit of one still finds ours.
    let first = store
        .alarms(Some(&"s/w".parse().expect("valid")), None, false, 1)
        .await
        .expect("alarms");
    assert_eq!(first.first().map(|(_, _, a)| a.cause), Some(CauseKind::FrictionRise));
    // It cannot be acknowledged from here, and is not written to by trying.
    let acked = store
        .acknowledge_alarm("s", "w", other_id, T0 + MS)
        .await
        .expect("acknowledge");
    assert_eq!(acked, None);
    let untouched: Option<i64> = sqlx::query_scalar("SELECT acknowledged_ns FROM alarms WHERE id = ?")
        .bind(other_id)
        .fetch_one(&pool)
        .await
        .expect("raw read");
    assert_eq!(untouched, None);

    // Judged healthy: the alarm it names is cleared, the other left open as stored.
    let changes = store.record_health("s", "w", "{}", &[], T0 + MS).await.expect("health");
    assert_eq!(changes.len(), 1, "{changes:?}");
    assert_eq!(
        (changes[0].cause, changes[0].state),
        (CauseKind::FrictionRise, AlarmState::Cleared)
    );
    let still_open: Vec<String> = sqlx::query_scalar("SELECT cause FROM alarms WHERE cleared_ns IS NULL")
        .fetch_all(&pool)
        .await
        .expect("raw read");
    assert_eq!(still_open, ["gearbox_wear"]);
    store.close().await;
}

/// Ids are checked as they are read back: a row with ids or a bearer number no
/// version of the service could write (edited by hand, say) is said and left as
/// stored, and costs no other switch its twin, no other alarm its reading.
#[tokio::test(flavor = "multi_thread")]
async fn stored_ids_are_checked_as_they_are_read() {
    use repoint_api::{Alarm, AlarmSeverity, AlarmState, CauseKind, SiteId, SwitchId};
    use repoint_twin::store::StoredSwitch;
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("twin.db");
    let store = Store::open(&path, None).await.expect("open");
    for switch in ["sw-001", "sw-002"] {
        let s = StoredSwitch {
            site: SiteId::new("site-1").expect("valid"),
            switch: SwitchId::new(switch).expect("valid"),
            preset: Some("case-study-mainline".into()),
            params_json: "{}".into(),
        };
        store.upsert_switch(&s, T0).await.expect("stored");
    }
    let alarm = Alarm {
        id: 0,
        cause: CauseKind::FrictionRise,
        bearer: Some(BearerNumber::new(2).expect("valid")),
        severity: AlarmSeverity::Degraded,
        message: "friction".into(),
        state: AlarmState::Raised,
        raised_ns: T0,
        acknowledged_ns: None,
        cleared_ns: None,
    };
    let other = Alarm {
        cause: CauseKind::ResistanceRise,
        bearer: None,
        ..alarm.clone()
    };
    store
        .adopt_alarms("site-1", "sw-001", &[alarm, other], T0)
        .await
        .expect("adopt");
    let pool = sqlx::SqlitePool::connect_with(SqliteConnectOptions::new().filename(&path))
        .await
        .expect("raw connection");
    for q in [
        "UPDATE switches SET switch = 'SW 2' WHERE switch = 'sw-002'",
        "UPDATE alarms SET bearer = 0 WHERE bearer IS NOT NULL",
    ] {
        sqlx::query(q).execute(&pool).await.expect(q);
    }
    let active = store.active_switches().await.expect("the readable ones");
    let names: Vec<&str> = active.iter().map(|s| s.switch.as_str()).collect();
    assert_eq!(names, ["sw-001"]);
    let listed = store
        .alarms(Some(&"site-1/sw-001".parse().expect("valid")), None, false, 10)
        .await
        .expect("the readable ones");
    let causes: Vec<CauseKind> = listed.iter().map(|(_, _, a)| a.cause).collect();
    assert_eq!(causes, [CauseKind::ResistanceRise]);
    // The edited rows are still there as they were.
    for q in [
        "SELECT COUNT(*) FROM switches WHERE switch = 'SW 2'",
        "SELECT COUNT(*) FROM alarms WHERE bearer = 0",
    ] {
        let (n,): (i64,) = sqlx::query_as(q).fetch_one(&pool).await.expect(q);
        assert_eq!(n, 1, "{q}");
    }
}
