//! SQLite storage (sqlx, WAL): switches, telemetry with the model beside it,
//! one-second means, throws, checkpoints, alarms. Writes come in batches from one
//! writer task, off the ingest path.

use repoint_api::{BearerNumber, SiteId, SwitchId, SwitchRef};
use std::path::Path;
use std::sync::LazyLock;
use std::time::Duration;

use repoint_api::{Alarm, AlarmSeverity, AlarmState, CauseKind, ThrowDirection};
use sqlx::pool::PoolConnection;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{QueryBuilder, Row, Sqlite, SqliteConnection, SqlitePool};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database {path}: {detail}")]
    Open { path: String, detail: String },
    #[error("database: {0}")]
    Sql(#[from] sqlx::Error),
    #[error("database migration: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("encoding for the database: {0}")]
    Encode(String),
    #[error("stored data unreadable: {0}")]
    Decode(String),
}

/// Why a write did not happen, as counted and reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, strum::EnumCount, strum::EnumIter)]
pub enum WriteFault {
    /// The disk, or the database's size cap, has no room (SQLITE_FULL).
    DiskFull,
    /// Another connection holds the database (SQLITE_BUSY, SQLITE_LOCKED).
    Locked,
    /// The file could not be read or written (SQLITE_IOERR, CANTOPEN, READONLY).
    Io,
    /// The store was healthy but slower than ingest for longer than the backlog holds.
    Overload,
    /// The database refused this write for good (constraint, encoding).
    Rejected,
}

impl WriteFault {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::DiskFull => "disk_full",
            Self::Locked => "locked",
            Self::Io => "io_error",
            Self::Overload => "overload",
            Self::Rejected => "rejected",
        }
    }

    /// Whether the same write may succeed later unchanged.
    pub fn passes(self) -> bool {
        matches!(self, Self::DiskFull | Self::Locked | Self::Io)
    }
}

/// What a write stores, as the lost counters tell it apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, strum::EnumCount, strum::EnumIter)]
pub enum Table {
    /// Raw ring rows.
    Telemetry,
    /// Summary rows.
    Summaries,
    Throws,
    Checkpoints,
    Health,
}

impl Table {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Telemetry => "telemetry",
            Self::Summaries => "summaries",
            Self::Throws => "throws",
            Self::Checkpoints => "checkpoints",
            Self::Health => "health",
        }
    }
}

impl StoreError {
    /// The fault behind this error, from SQLite's primary result code.
    pub fn fault(&self) -> WriteFault {
        match self {
            Self::Sql(sqlx::Error::Database(e)) => {
                let code = e.code().and_then(|c| c.parse::<i32>().ok()).unwrap_or(0) & 0xff;
                match code {
                    13 => WriteFault::DiskFull,
                    5 | 6 => WriteFault::Locked,
                    8 | 10 | 14 => WriteFault::Io,
                    _ => WriteFault::Rejected,
                }
            }
            Self::Sql(sqlx::Error::PoolTimedOut) => WriteFault::Locked,
            Self::Sql(sqlx::Error::Io(_) | sqlx::Error::WorkerCrashed | sqlx::Error::PoolClosed) => WriteFault::Io,
            _ => WriteFault::Rejected,
        }
    }
}

/// A write transaction on a connection of its own. A transaction that does not
/// commit is rolled back and its connection closed, never returned to the pool
/// half-way: after a failed COMMIT (disk full) sqlx's own transaction leaves the
/// connection at a non-zero depth and every later `begin` on it fails.
pub(crate) struct WriteTx {
    conn: PoolConnection<Sqlite>,
    open: bool,
}

impl WriteTx {
    pub(crate) async fn begin(pool: &SqlitePool) -> Result<Self, StoreError> {
        // Guarded before BEGIN: a caller cancelled mid-BEGIN closes the connection.
        let mut tx = Self {
            conn: pool.acquire().await?,
            open: true,
        };
        sqlx::query("BEGIN IMMEDIATE").execute(&mut *tx.conn).await?;
        Ok(tx)
    }

    pub(crate) async fn commit(mut self) -> Result<(), StoreError> {
        match sqlx::query("COMMIT").execute(&mut *self.conn).await {
            Ok(_) => {
                self.open = false;
                Ok(())
            }
            Err(e) => {
                let _ = sqlx::query("ROLLBACK").execute(&mut *self.conn).await;
                Err(e.into())
            }
        }
    }
}

impl std::ops::Deref for WriteTx {
    type Target = SqliteConnection;
    fn deref(&self) -> &SqliteConnection {
        &self.conn
    }
}

impl std::ops::DerefMut for WriteTx {
    fn deref_mut(&mut self) -> &mut SqliteConnection {
        &mut self.conn
    }
}

impl Drop for WriteTx {
    fn drop(&mut self) {
        if self.open {
            // Closing a SQLite connection rolls its transaction back.
            self.conn.close_on_drop();
        }
    }
}

pub use repoint_twin_core::records::{TelemetryRow, ThrowBearer, ThrowRecord};

#[derive(Debug, Clone, PartialEq)]
pub struct StoredSwitch {
    pub site: SiteId,
    pub switch: SwitchId,
    pub preset: Option<String>,
    pub params_json: String,
}

/// Two pools on one file: SQLite takes one writer at a time, so writes have a
/// pool of their own with the large page cache the insert path needs; reads
/// (REST) have a small cache each. Together they bound the store's memory.
#[derive(Clone)]
pub struct Store {
    /// Reads.
    pub pool: SqlitePool,
    /// Writes: the store writer, registrations, acknowledgements.
    pub writes: SqlitePool,
    /// The size cap, pages (from `database_max_mib`).
    pub(crate) max_pages: Option<u64>,
}

const COLUMNS: usize = 17;
/// Rows per INSERT statement: SQLite allows 32766 bound parameters.
const ROWS_PER_STATEMENT: usize = 32_000 / COLUMNS;

impl Store {
    /// Open (and migrate) the database; `max_mib` caps its size.
    pub async fn open(path: &Path, max_mib: Option<u64>) -> Result<Self, StoreError> {
        let base = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(5));
        // Inserts land in one hot leaf page per bearer; a 64 MiB page cache holds
        // them, and a 64 MiB WAL between checkpoints writes each page less often.
        // Together about +50% insert rate (measured, see the ingest benchmark).
        let mut write_opts = base
            .clone()
            .pragma("cache_size", "-65536")
            .pragma("wal_autocheckpoint", "16384");
        // Pages of 4096 bytes, SQLite's default (page_size is not changed here).
        let max_pages = max_mib.map(|mib| mib.saturating_mul(256));
        if let Some(pages) = max_pages {
            write_opts = write_opts.pragma("max_page_count", pages.to_string());
        }
        let failed = |e: sqlx::Error| StoreError::Open {
            path: path.display().to_string(),
            detail: e.to_string(),
        };
        let writes = SqlitePoolOptions::new()
            .max_connections(2)
            .connect_with(write_opts)
            .await
            .map_err(failed)?;
        sqlx::migrate!("../../migrations").run(&writes).await?;
        let others: i64 = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM alarms WHERE NOT {}", *KNOWN_ALARM))
            .fetch_one(&writes)
            .await?;
        if others > 0 {
            tracing::warn!(
                alarms = others,
                "alarms: {others} alarms name causes (or bearers) this version does not; left as stored, not shown"
            );
        }
        // 8 MiB each: a history query scans one switch's rows in key order.
        let pool = SqlitePoolOptions::new()
            .max_connections(3)
            .connect_with(base.read_only(true).pragma("cache_size", "-8192"))
            .await
            .map_err(failed)?;
        Ok(Self {
            pool,
            writes,
            max_pages,
        })
    }

    /// Open an existing database to read only (no migration, nothing created):
    /// a tool beside a running service, or on a copy. Writes through it fail.
    pub async fn open_read_only(path: &Path) -> Result<Self, StoreError> {
        let opts = SqliteConnectOptions::new()
            .filename(path)
            .read_only(true)
            .busy_timeout(Duration::from_secs(5));
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(opts)
            .await
            .map_err(|e| StoreError::Open {
                path: path.display().to_string(),
                detail: e.to_string(),
            })?;
        Ok(Self {
            writes: pool.clone(),
            pool,
            max_pages: None,
        })
    }

    /// Whether the database at `path` is one this service made (its migrations
    /// and its switch table are there): what a tool checks before it removes one.
    pub async fn is_ours(path: &Path) -> Result<bool, StoreError> {
        let store = Self::open_read_only(path).await?;
        let tables: Vec<String> = sqlx::query_scalar(
            "SELECT name FROM sqlite_master WHERE type = 'table' AND name IN ('_sqlx_migrations', 'switches')",
        )
        .fetch_all(&store.pool)
        .await
        .map_err(|e| StoreError::Open {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        store.close().await;
        Ok(tables.len() == 2)
    }

    /// Close both pools, once the writer has drained (a write after it fails,
    /// `PoolClosed`): the read-only one first, so that the last connection to
    /// close can write and folds the WAL into the database file (a read-only
    /// one leaves it for the next opening).
    pub async fn close(&self) {
        self.pool.close().await;
        self.writes.close().await;
    }

    pub async fn upsert_switch(&self, s: &StoredSwitch, now_ns: i64) -> Result<(), StoreError> {
        sqlx::query(
            "INSERT INTO switches (site, switch, preset, params_json, registered_ns) VALUES (?, ?, ?, ?, ?)
             ON CONFLICT (site, switch) DO UPDATE SET preset = excluded.preset, params_json = excluded.params_json,
             decommissioned_ns = NULL",
        )
        .bind(s.site.as_str())
        .bind(s.switch.as_str())
        .bind(&s.preset)
        .bind(&s.params_json)
        .bind(now_ns)
        .execute(&self.writes)
        .await?;
        self.switch_key(&s.site, &s.switch).await?;
        Ok(())
    }

    /// The integer telemetry is stored under for a switch, made on first use and
    /// kept for good (history outlives a decommissioning).
    pub async fn switch_key(&self, site: &str, switch: &str) -> Result<i64, StoreError> {
        sqlx::query("INSERT OR IGNORE INTO switch_ids (site, switch) VALUES (?, ?)")
            .bind(site)
            .bind(switch)
            .execute(&self.writes)
            .await?;
        self.key_of(site, switch)
            .await?
            .ok_or(StoreError::Sql(sqlx::Error::RowNotFound))
    }

    /// Whether the switch was ever registered here (hosted now or decommissioned,
    /// its history kept).
    pub async fn is_known(&self, site: &str, switch: &str) -> Result<bool, StoreError> {
        let r = sqlx::query("SELECT 1 FROM switches WHERE site = ? AND switch = ? LIMIT 1")
            .bind(site)
            .bind(switch)
            .fetch_optional(&self.pool)
            .await?;
        Ok(r.is_some())
    }

    pub async fn decommission(&self, site: &str, switch: &str, now_ns: i64) -> Result<bool, StoreError> {
        let r = sqlx::query(
            "UPDATE switches SET decommissioned_ns = ? WHERE site = ? AND switch = ? AND decommissioned_ns IS NULL",
        )
        .bind(now_ns)
        .bind(site)
        .bind(switch)
        .execute(&self.writes)
        .await?;
        Ok(r.rows_affected() > 0)
    }

    pub async fn active_switches(&self) -> Result<Vec<StoredSwitch>, StoreError> {
        let rows = sqlx::query("SELECT site, switch, preset, params_json FROM switches WHERE decommissioned_ns IS NULL ORDER BY site, switch")
            .fetch_all(&self.pool)
            .await?;
        // A row no version of this service wrote (ids that are no ids) is said
        // and left as stored; it costs no other switch its twin.
        Ok(rows
            .iter()
            .filter_map(|r| {
                let ids = stored_id(r, "switches.site").and_then(|site| Ok((site, stored_id(r, "switches.switch")?)));
                match ids {
                    Ok((site, switch)) => Some(StoredSwitch {
                        site,
                        switch,
                        preset: r.get("preset"),
                        params_json: r.get("params_json"),
                    }),
                    Err(e) => {
                        tracing::warn!("a stored switch not hosted: {e}");
                        None
                    }
                }
            })
            .collect())
    }

    /// Insert rows in one immediate transaction (a row already stored for the same
    /// switch, bearer and time is kept).
    pub async fn insert_rows(&self, rows: &[TelemetryRow]) -> Result<(), StoreError> {
        if rows.is_empty() {
            return Ok(());
        }
        let mut tx = WriteTx::begin(&self.writes).await?;
        for chunk in rows.chunks(ROWS_PER_STATEMENT) {
            let mut q = QueryBuilder::new(
                "INSERT OR IGNORE INTO telemetry (switch_id, bearer, t_ns, seq, terminal_voltage_v, current_a, \
                 motor_speed_rad_s, motor_angle_rad, cam_angle_rad, motor_temperature_c, gearhead_temperature_c, \
                 supply_voltage_v, drive_status, model_current_a, model_motor_speed_rad_s, model_cam_angle_rad, \
                 model_cam_torque_nm) ",
            );
            q.push_values(chunk, |mut b, r| {
                let s = &r.sample;
                b.push_bind(r.switch_key)
                    .push_bind(i64::from(r.bearer.get()))
                    .push_bind(s.t_ns)
                    .push_bind(s.seq as i64)
                    .push_bind(f64::from(s.terminal_voltage_v))
                    .push_bind(f64::from(s.current_a))
                    .push_bind(f64::from(s.motor_speed_rad_s))
                    .push_bind(s.motor_angle_rad)
                    .push_bind(f64::from(s.cam_angle_rad))
                    .push_bind(f64::from(s.motor_temperature_c))
                    .push_bind(f64::from(s.gearhead_temperature_c))
                    .push_bind(f64::from(s.supply_voltage_v))
                    .push_bind(s.drive_status as i64)
                    .push_bind(r.model.map(|m| m.current_a))
                    .push_bind(r.model.map(|m| m.motor_speed_rad_s))
                    .push_bind(r.model.map(|m| m.cam_angle_rad))
                    .push_bind(r.model.map(|m| m.cam_torque_nm));
            });
            q.build().execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(())
    }

    pub async fn throws(&self, site: &str, switch: &str, limit: i64) -> Result<Vec<ThrowRecord>, StoreError> {
        let rows = sqlx::query(&format!(
            "{THROW_COLUMNS} WHERE site = ? AND switch = ? ORDER BY started_ns DESC LIMIT ?"
        ))
        .bind(site)
        .bind(switch)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(throw_of).collect()
    }

    pub async fn save_checkpoint(&self, site: &str, switch: &str, t_ns: i64, json: &str) -> Result<(), StoreError> {
        sqlx::query("INSERT INTO checkpoints (site, switch, t_ns, json) VALUES (?, ?, ?, ?) ON CONFLICT (site, switch) DO UPDATE SET t_ns = excluded.t_ns, json = excluded.json")
            .bind(site)
            .bind(switch)
            .bind(t_ns)
            .bind(json)
            .execute(&self.writes)
            .await?;
        Ok(())
    }

    /// Move a switch's checkpoint, which its twin could not resume from, to
    /// `checkpoints_refused` with why (one transaction), so that the fresh
    /// twin's checkpoints never overwrite it. False if it had none.
    pub async fn set_checkpoint_aside(
        &self,
        site: &str,
        switch: &str,
        reason: &str,
        now_ns: i64,
    ) -> Result<bool, StoreError> {
        let mut tx = WriteTx::begin(&self.writes).await?;
        let moved = sqlx::query(
            "INSERT OR REPLACE INTO checkpoints_refused (site, switch, refused_ns, t_ns, reason, json) \
             SELECT site, switch, ?, t_ns, ?, json FROM checkpoints WHERE site = ? AND switch = ?",
        )
        .bind(now_ns)
        .bind(reason)
        .bind(site)
        .bind(switch)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        sqlx::query("DELETE FROM checkpoints WHERE site = ? AND switch = ?")
            .bind(site)
            .bind(switch)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(moved > 0)
    }

    /// A switch's checkpoint, and when it was taken (its twin's last sample), if it has one.
    pub async fn load_checkpoint(&self, site: &str, switch: &str) -> Result<Option<(i64, String)>, StoreError> {
        let row = sqlx::query("SELECT t_ns, json FROM checkpoints WHERE site = ? AND switch = ?")
            .bind(site)
            .bind(switch)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(|r| (r.get(0), r.get(1))))
    }

    /// Take over a switch's open alarms from the instance that owned it, in one
    /// transaction. An alarm is the same one if its cause, bearer and raised
    /// time are: kept (its acknowledgement carried over); any other open here is
    /// cleared at `now_ns` (it was, there); each of `open` missing here is
    /// inserted as it was. Nothing is announced: the owner announced each change.
    pub async fn adopt_alarms(&self, site: &str, switch: &str, open: &[Alarm], now_ns: i64) -> Result<(), StoreError> {
        let mut tx = WriteTx::begin(&self.writes).await?;
        let here = open_alarms(&mut tx, site, switch).await?;
        let same = |a: &Alarm, b: &Alarm| a.cause == b.cause && a.bearer == b.bearer && a.raised_ns == b.raised_ns;
        for a in &here {
            match open.iter().find(|b| same(a, b)) {
                Some(b) => {
                    sqlx::query(
                        "UPDATE alarms SET severity = ?, message = ?, acknowledged_ns = COALESCE(acknowledged_ns, ?) \
                         WHERE id = ?",
                    )
                    .bind(b.severity.as_str())
                    .bind(&b.message)
                    .bind(b.acknowledged_ns)
                    .bind(a.id)
                    .execute(&mut *tx)
                    .await?;
                }
                None => clear_alarm(&mut tx, a.id, now_ns).await?,
            }
        }
        for b in open
            .iter()
            .filter(|b| b.cleared_ns.is_none() && !here.iter().any(|a| same(a, b)))
        {
            sqlx::query(
                "INSERT INTO alarms (site, switch, bearer, severity, cause, raised_ns, acknowledged_ns, message) \
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(site)
            .bind(switch)
            .bind(b.bearer.map(|b| i64::from(b.get())))
            .bind(b.severity.as_str())
            .bind(b.cause.as_str())
            .bind(b.raised_ns)
            .bind(b.acknowledged_ns)
            .bind(&b.message)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Bring the open alarms of a switch in line with its causes now: raise new
    /// ones, update changed severities, clear those gone. Returns the changes.
    /// With it, in the same transaction, the health snapshot `health_json`.
    pub async fn record_health(
        &self,
        site: &str,
        switch: &str,
        health_json: &str,
        causes: &[repoint_estimator::Cause],
        now_ns: i64,
    ) -> Result<Vec<Alarm>, StoreError> {
        let mut tx = WriteTx::begin(&self.writes).await?;
        sqlx::query("INSERT OR REPLACE INTO health_snapshots (site, switch, t_ns, json) VALUES (?, ?, ?, ?)")
            .bind(site)
            .bind(switch)
            .bind(now_ns)
            .bind(health_json)
            .execute(&mut *tx)
            .await?;
        let open = open_alarms(&mut tx, site, switch).await?;
        let mut changes = Vec::new();
        for a in &open {
            let still = causes.iter().find(|c| c.kind == a.cause && c.bearer == a.bearer);
            match still {
                None => {
                    clear_alarm(&mut tx, a.id, now_ns).await?;
                    changes.push(Alarm {
                        state: AlarmState::Cleared,
                        cleared_ns: Some(now_ns),
                        ..a.clone()
                    });
                }
                Some(c) => {
                    let severity = severity_of(c.severity);
                    sqlx::query("UPDATE alarms SET severity = ?, message = ?, evidence_json = ? WHERE id = ?")
                        .bind(severity.as_str())
                        .bind(&c.message)
                        .bind(evidence_json(c)?)
                        .bind(a.id)
                        .execute(&mut *tx)
                        .await?;
                    if severity != a.severity {
                        changes.push(Alarm {
                            state: AlarmState::Updated,
                            severity,
                            message: c.message.clone(),
                            ..a.clone()
                        });
                    }
                }
            }
        }
        for c in causes {
            if open.iter().any(|a| c.kind == a.cause && c.bearer == a.bearer) {
                continue;
            }
            let severity = severity_of(c.severity);
            let r = sqlx::query(
                "INSERT INTO alarms (site, switch, bearer, severity, cause, raised_ns, message, evidence_json) \
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(site)
            .bind(switch)
            .bind(c.bearer.map(|b| i64::from(b.get())))
            .bind(severity.as_str())
            .bind(c.kind.as_str())
            .bind(now_ns)
            .bind(&c.message)
            .bind(evidence_json(c)?)
            .execute(&mut *tx)
            .await?;
            changes.push(Alarm {
                id: r.last_insert_rowid(),
                cause: c.kind,
                bearer: c.bearer,
                severity,
                message: c.message.clone(),
                state: AlarmState::Raised,
                raised_ns: now_ns,
                acknowledged_ns: None,
                cleared_ns: None,
            });
        }
        tx.commit().await?;
        Ok(changes)
    }

    /// Acknowledge an alarm; `None` if there is no such alarm of this switch.
    pub async fn acknowledge_alarm(
        &self,
        site: &str,
        switch: &str,
        id: i64,
        now_ns: i64,
    ) -> Result<Option<Alarm>, StoreError> {
        sqlx::query(&format!(
            "UPDATE alarms SET acknowledged_ns = COALESCE(acknowledged_ns, ?) WHERE id = ? AND site = ? AND switch = ? \
             AND {}",
            *KNOWN_ALARM
        ))
        .bind(now_ns)
        .bind(id)
        .bind(site)
        .bind(switch)
        .execute(&self.writes)
        .await?;
        let row = sqlx::query(&format!(
            "{ALARM_COLUMNS} WHERE id = ? AND site = ? AND switch = ? AND {}",
            *KNOWN_ALARM
        ))
        .bind(id)
        .bind(site)
        .bind(switch)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.as_ref().map(alarm_of).transpose()?.map(|a| Alarm {
            state: AlarmState::Acknowledged,
            ..a
        }))
    }

    /// Alarms, newest first: of one switch or all (but those of `except_sites`),
    /// open only or all.
    pub async fn alarms(
        &self,
        switch: Option<&SwitchRef>,
        except_sites: Option<&[SiteId]>,
        open_only: bool,
        limit: i64,
    ) -> Result<Vec<(SiteId, SwitchId, Alarm)>, StoreError> {
        let sql = format!(
            "{ALARM_COLUMNS} WHERE (?1 IS NULL OR (site = ?1 AND switch = ?2)) AND (?3 = 0 OR cleared_ns IS NULL) \
             AND (?5 IS NULL OR site NOT IN (SELECT value FROM json_each(?5))) \
             AND {} ORDER BY raised_ns DESC, id DESC LIMIT ?4",
            *KNOWN_ALARM
        );
        let sites = except_sites
            .map(serde_json::to_string)
            .transpose()
            .map_err(|e| StoreError::Encode(format!("sites: {e}")))?;
        let rows = sqlx::query(&sql)
            .bind(switch.map(|s| s.site.as_str()))
            .bind(switch.map(|s| s.switch.as_str()))
            .bind(open_only)
            .bind(limit)
            .bind(sites)
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| {
                Ok((
                    stored_id(r, "alarms.site")?,
                    stored_id(r, "alarms.switch")?,
                    alarm_of(r)?,
                ))
            })
            .collect()
    }

    pub async fn record_maintenance(&self, site: &str, switch: &str, t_ns: i64, note: &str) -> Result<(), StoreError> {
        sqlx::query("INSERT INTO maintenance (site, switch, t_ns, note) VALUES (?, ?, ?, ?)")
            .bind(site)
            .bind(switch)
            .bind(t_ns)
            .bind(note)
            .execute(&self.writes)
            .await?;
        Ok(())
    }
}

pub(crate) const THROW_COLUMNS: &str = "SELECT id, site, switch, started_ns, ended_ns, direction, duration_s, locked, \
    peak_current_a, electrical_energy_j, bearers_json, detected_locked, commanded_ns, request_id, outcome, reference, \
    recorded_from_ns, recorded_to_ns, truncated FROM throws";

pub(crate) fn throw_of(r: &sqlx::sqlite::SqliteRow) -> Result<ThrowRecord, StoreError> {
    let bearers = serde_json::from_str(&r.get::<String, _>("bearers_json"))
        .map_err(|e| StoreError::Decode(format!("throws.bearers_json: {e}")))?;
    let outcome: Option<String> = r.get("outcome");
    let locked: bool = r.get("locked");
    Ok(ThrowRecord {
        id: Some(r.get("id")),
        site: stored_id(r, "throws.site")?,
        switch: stored_id(r, "throws.switch")?,
        started_ns: r.get("started_ns"),
        ended_ns: r.get("ended_ns"),
        direction: {
            let d: String = r.get("direction");
            ThrowDirection::from_name(&d)
                .ok_or_else(|| StoreError::Decode(format!("throws.direction: `{d}` is no throw direction")))?
        },
        duration_s: r.get("duration_s"),
        locked,
        peak_current_a: r.get("peak_current_a"),
        electrical_energy_j: r.get("electrical_energy_j"),
        bearers,
        outcome: outcome_of(outcome.as_deref(), locked),
        detected_locked: r.get("detected_locked"),
        commanded_ns: r.get("commanded_ns"),
        request_id: r.get("request_id"),
        reference: r.get("reference"),
        recorded: r.get::<Option<i64>, _>("recorded_from_ns").is_some(),
    })
}

/// A raw row (the ring's, or the earlier layout's) from `bearer, t_ns, seq`
/// and the channels in the table's order, starting at column `at`.
pub(crate) fn row_of(switch_key: i64, r: &sqlx::sqlite::SqliteRow, at: usize) -> Result<TelemetryRow, StoreError> {
    let f = |i: usize| r.get::<f64, _>(at + i) as f32;
    let m = |i: usize| r.get::<Option<f64>, _>(at + i);
    let model = repoint_twin_core::ModelValues::from_parts(m(12), m(13), m(14), m(15));
    Ok(TelemetryRow {
        switch_key,
        bearer: stored_bearer(r.get(at), "telemetry.bearer")?,
        sample: repoint_api::Sample {
            t_ns: r.get(at + 1),
            seq: r.get::<i64, _>(at + 2) as u64,
            terminal_voltage_v: f(3),
            current_a: f(4),
            motor_speed_rad_s: f(5),
            motor_angle_rad: r.get(at + 6),
            cam_angle_rad: f(7),
            motor_temperature_c: f(8),
            gearhead_temperature_c: f(9),
            supply_voltage_v: f(10),
            drive_status: repoint_api::DriveStatus::from_u8(r.get::<i64, _>(at + 11) as u8)
                .unwrap_or(repoint_api::DriveStatus::Idle),
        },
        model,
    })
}

/// A stored site or switch id, checked as it is read: a row no version of this
/// service could have written is an error naming its column, not a switch.
pub(crate) fn stored_id<T: TryFrom<String, Error = repoint_api::ApiError>>(
    r: &sqlx::sqlite::SqliteRow,
    column: &str,
) -> Result<T, StoreError> {
    let name = column.rsplit('.').next().unwrap_or(column);
    T::try_from(r.get::<String, _>(name)).map_err(|e| StoreError::Decode(format!("{column}: {}", e.detail)))
}

/// A stored bearer number, checked as it is read.
pub(crate) fn stored_bearer(n: i64, column: &str) -> Result<BearerNumber, StoreError> {
    u8::try_from(n)
        .map_err(|_| format!("{n} is no bearer number"))
        .and_then(|n| BearerNumber::new(n).map_err(|e| e.detail))
        .map_err(|detail| StoreError::Decode(format!("{column}: {detail}")))
}

async fn clear_alarm(tx: &mut WriteTx, id: i64, now_ns: i64) -> Result<(), StoreError> {
    sqlx::query("UPDATE alarms SET cleared_ns = ? WHERE id = ?")
        .bind(now_ns)
        .bind(id)
        .execute(&mut **tx)
        .await?;
    Ok(())
}

/// A switch's open alarms, read in the transaction that changes them.
async fn open_alarms(tx: &mut WriteTx, site: &str, switch: &str) -> Result<Vec<Alarm>, StoreError> {
    sqlx::query(&format!(
        "{ALARM_COLUMNS} WHERE site = ? AND switch = ? AND cleared_ns IS NULL AND {}",
        *KNOWN_ALARM
    ))
    .bind(site)
    .bind(switch)
    .fetch_all(&mut **tx)
    .await?
    .iter()
    .map(alarm_of)
    .collect()
}

const ALARM_COLUMNS: &str = "SELECT id, site, switch, bearer, severity, cause, message, raised_ns, acknowledged_ns, \
                             cleared_ns FROM alarms";

/// Alarms of the causes this version names, on a bearer it can number (or the
/// whole switch): every read and acknowledgement of alarms passes over rows
/// another version (or a hand) wrote, left as stored (`Store::open` says how
/// many there are), so one such row costs no other alarm its reading.
static KNOWN_ALARM: LazyLock<String> = LazyLock::new(|| {
    let names: Vec<String> = CauseKind::ALL.iter().map(|c| format!("'{}'", c.as_str())).collect();
    format!(
        "cause IN ({}) AND (bearer IS NULL OR bearer BETWEEN 1 AND {})",
        names.join(", "),
        repoint_api::ids::MAX_BEARERS
    )
});

/// An alarm row (of a cause and bearer this version names, by `KNOWN_ALARM`).
fn alarm_of(r: &sqlx::sqlite::SqliteRow) -> Result<Alarm, StoreError> {
    let cleared: Option<i64> = r.get("cleared_ns");
    let acknowledged: Option<i64> = r.get("acknowledged_ns");
    let id: i64 = r.get("id");
    let name: &str = r.get("cause");
    let cause = CauseKind::from_name(name)
        .ok_or_else(|| StoreError::Decode(format!("alarms.cause of alarm {id}: {name:?} is not a cause")))?;
    Ok(Alarm {
        id,
        cause,
        bearer: (r.get::<Option<i64>, _>("bearer"))
            .map(|b| stored_bearer(b, "alarms.bearer"))
            .transpose()?,
        // Only these two are ever written (migration 0001); anything else is shown
        // as a fault, the side that gets looked at.
        severity: AlarmSeverity::from_name(r.get::<&str, _>("severity")).unwrap_or(AlarmSeverity::Fault),
        message: r.get("message"),
        state: match (acknowledged, cleared) {
            (_, Some(_)) => AlarmState::Cleared,
            (Some(_), None) => AlarmState::Acknowledged,
            (None, None) => AlarmState::Raised,
        },
        raised_ns: r.get("raised_ns"),
        acknowledged_ns: acknowledged,
        cleared_ns: cleared,
    })
}

fn severity_of(s: repoint_estimator::Severity) -> AlarmSeverity {
    match s {
        repoint_estimator::Severity::Fault => AlarmSeverity::Fault,
        _ => AlarmSeverity::Degraded,
    }
}

fn evidence_json(c: &repoint_estimator::Cause) -> Result<String, StoreError> {
    serde_json::to_string(&c.evidence).map_err(|e| StoreError::Encode(format!("alarm evidence: {e}")))
}

/// A stored outcome; rows from before outcomes were kept say only `locked`.
fn outcome_of(name: Option<&str>, locked: bool) -> repoint_estimator::ThrowOutcome {
    use repoint_estimator::ThrowOutcome;
    name.and_then(ThrowOutcome::from_name).unwrap_or(if locked {
        ThrowOutcome::Locked
    } else {
        ThrowOutcome::NotLocked
    })
}
