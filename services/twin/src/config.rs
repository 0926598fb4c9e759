//! Service configuration (TOML). Every key has a default, so `repoint serve` runs
//! with no file; `deploy/repoint.toml` documents each key.

use repoint_api::{SiteId, SwitchId, SwitchRef};
use std::path::PathBuf;

use repoint_bus::BusConfig;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServiceConfig {
    /// REST listen address.
    pub http_listen: String,
    /// SQLite database file (created if missing).
    pub database: PathBuf,
    /// Telemetry key space this instance ingests (split a fleet by site here).
    pub telemetry_key: String,
    /// Event key space.
    pub events_key: String,
    /// Bearer tokens and their roles. A bare string is an `admin` token.
    pub auth_tokens: Vec<TokenEntry>,
    /// Whether reads (every GET under /api/v1, and /metrics) need a `read` token too.
    pub read_needs_token: bool,
    /// Telemetry sample rate the twins step at, Hz.
    pub sample_rate_hz: f64,
    /// Batches each twin's queue holds before ingest drops (and counts) new ones.
    pub twin_queue_batches: usize,
    /// Rows the store writer commits per transaction at most, and the longest it
    /// waits to fill one, ms.
    pub store_batch_rows: usize,
    pub store_flush_ms: u64,
    /// Store queue depth (messages) before twins wait for the writer.
    pub store_queue: usize,
    /// Telemetry rows the writer keeps while the database cannot take them (disk
    /// full, locked), retrying; beyond it the oldest are counted lost. About 110
    /// bytes a row.
    pub store_backlog_rows: usize,
    /// Cap on the database's size, MiB (none: the disk's own size).
    pub database_max_mib: Option<u64>,
    /// What is kept of the telemetry: each throw whole (margins before and
    /// after), summaries of every interval.
    pub record: repoint_twin_core::RecordParams,
    /// Keep every raw row this long too, minutes (0: no raw ring), for diagnosis.
    /// Every row is then written, which costs what throws-only storage saves.
    pub raw_ring_minutes: f64,
    /// Keep throws (record and recording) this long, days.
    pub throw_retention_days: f64,
    /// Keep summaries this long, days.
    #[serde(alias = "downsampled_retention_days")]
    pub summary_retention_days: f64,
    /// How often retention runs, and twins checkpoint, s.
    pub maintenance_interval_s: f64,
    pub checkpoint_interval_s: f64,
    pub bus: BusConfig,
    /// The estimator's noise levels and rates (defaults suit the emulator's sensors).
    pub estimator: repoint_estimator::EstimatorParams,
    /// Health thresholds and baseline learning.
    pub health: repoint_estimator::health::HealthParams,
    /// Putting every bearer's samples on one time grid: reorder window, coasting.
    pub sequencer: repoint_twin_core::SequencerParams,
    /// Streaming twins' state to Rerun (off unless `save` or `connect` is set).
    pub rerun: repoint_twin_core::view::ViewConfig,
    /// Switches registered at start-up (in addition to those stored).
    pub switches: Vec<SwitchRegistration>,
    /// Sharing the railway with other instances over Zenoh (off unless
    /// `fleet.instance` is set).
    pub fleet: FleetConfig,
}

/// One instance of a fleet: which sites it may own, and how it ranks among the
/// instances that may own them too (`crate::fleet`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FleetConfig {
    /// This instance's name in the fleet; none: a lone instance that hosts
    /// every switch it is given.
    pub instance: Option<String>,
    /// Key expressions of the sites it may own (`*` any site, `north-$*` any
    /// site whose id begins `north-`). Its telemetry and events are subscribed
    /// per owned site, so `telemetry_key` and `events_key` are not used.
    pub sites: Vec<String>,
    /// Of two instances that may own a site, the higher takes it when it is
    /// free and keeps it if both claim it (equal: the smaller instance id).
    pub priority: u32,
    /// How long a fleet-wide REST query waits for the instances that answer
    /// it, ms; one that does not answer is named in the response.
    pub query_timeout_ms: u64,
    /// A free site is claimed at once by the best-ranked live instance that may
    /// own it, by the next after this long if it is still free, and so on, s.
    pub takeover_step_s: f64,
    /// On start, how long to listen for the fleet's owners and state before
    /// claiming a site, s.
    pub discovery_s: f64,
    /// Throw summaries a switch's replica carries (the latest).
    pub replica_throws: usize,
    /// Each judgement and throw sends its twin's replica at once; between
    /// them, one goes at the first checkpoint this long after the last, s.
    pub replica_interval_s: f64,
}

impl Default for FleetConfig {
    fn default() -> Self {
        Self {
            instance: None,
            sites: vec!["*".into()],
            priority: 0,
            query_timeout_ms: 2000,
            takeover_step_s: 2.0,
            discovery_s: 1.5,
            replica_throws: 16,
            replica_interval_s: 60.0,
        }
    }
}

/// A string, one of `values`, or null.
fn nullable_one_of(values: impl IntoIterator<Item = &'static str>) -> utoipa::openapi::schema::Object {
    use utoipa::openapi::schema::{ObjectBuilder, SchemaType, Type};
    let mut allowed: Vec<serde_json::Value> = values.into_iter().map(Into::into).collect();
    allowed.push(serde_json::Value::Null);
    ObjectBuilder::new()
        .schema_type(SchemaType::from_iter([Type::String, Type::Null]))
        .enum_values(Some(allowed))
        .build()
}

fn preset_schema() -> utoipa::openapi::schema::Object {
    nullable_one_of(repoint_plant::presets::PRESETS.iter().map(|p| p.name))
}

fn layout_schema() -> utoipa::openapi::schema::Object {
    nullable_one_of(["offset", "y"])
}

/// What a REST token may do; each role may do what the ones before it may.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Read status, health, margins, history, alarms, metrics.
    Read,
    /// Also acknowledge alarms and record maintenance.
    Operate,
    /// Also register and decommission switches.
    Admin,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Read => "read",
            Self::Operate => "operate",
            Self::Admin => "admin",
        }
    }
}

/// A REST bearer token: `"…"` (admin) or `{ token = "…", role = "read" }`.
#[derive(Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum TokenEntry {
    Admin(String),
    WithRole { token: String, role: Role },
}

impl TokenEntry {
    pub fn token(&self) -> &str {
        match self {
            Self::Admin(t) | Self::WithRole { token: t, .. } => t,
        }
    }

    pub fn role(&self) -> Role {
        match self {
            Self::Admin(_) => Role::Admin,
            Self::WithRole { role, .. } => *role,
        }
    }
}

/// Tokens are secrets: never in a log or a debug print.
impl std::fmt::Debug for TokenEntry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "TokenEntry({}, ***)", self.role().as_str())
    }
}

/// A switch to host: where it is and what it is (a preset, or full parameters).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SwitchRegistration {
    #[schema(value_type = String, pattern = "^[a-z0-9][a-z0-9_-]*$", min_length = 1, max_length = 64)]
    pub site: SiteId,
    #[schema(value_type = String, pattern = "^[a-z0-9][a-z0-9_-]*$", min_length = 1, max_length = 64)]
    pub switch: SwitchId,
    /// A preset name (`repoint presets`); ignored if `params` is given.
    #[serde(default)]
    #[schema(schema_with = preset_schema)]
    pub preset: Option<String>,
    /// Full switch parameters, as in a switch file.
    #[serde(default)]
    #[schema(value_type = Option<Object>)]
    pub params: Option<serde_json::Value>,
    /// Override the layout of the preset or parameters (`offset` or `y`).
    #[serde(default)]
    #[schema(schema_with = layout_schema)]
    pub layout: Option<String>,
    /// Replace a switch already hosted under this id (its twin starts again);
    /// without it, registering an existing switch is refused (409).
    #[serde(default)]
    pub replace: bool,
}

impl SwitchRegistration {
    /// The switch this registers.
    pub fn id(&self) -> SwitchRef {
        SwitchRef::new(self.site.clone(), self.switch.clone())
    }
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self {
            http_listen: "127.0.0.1:8080".into(),
            database: "repoint.sqlite".into(),
            telemetry_key: repoint_api::keys::ALL_TELEMETRY.into(),
            events_key: "repoint/*/*/events".into(),
            auth_tokens: vec![],
            read_needs_token: false,
            sample_rate_hz: 1000.0,
            twin_queue_batches: 512,
            store_batch_rows: 5000,
            store_flush_ms: 200,
            store_queue: 256,
            store_backlog_rows: 1_000_000,
            database_max_mib: None,
            record: Default::default(),
            raw_ring_minutes: 0.0,
            throw_retention_days: 3650.0,
            summary_retention_days: 3650.0,
            maintenance_interval_s: 60.0,
            checkpoint_interval_s: 10.0,
            bus: BusConfig::default(),
            estimator: Default::default(),
            health: Default::default(),
            sequencer: Default::default(),
            rerun: Default::default(),
            switches: vec![],
            fleet: Default::default(),
        }
    }
}

/// Summaries stay rows this long, s (recent history reads them by SQL; older
/// ones are compacted into hourly blocks, a tenth of the bytes).
pub const SUMMARY_ROWS_S: f64 = 600.0;

#[derive(Debug, thiserror::Error)]
#[error("configuration `{field}`: {reason}")]
pub struct ConfigError {
    pub field: String,
    pub reason: String,
}

impl ServiceConfig {
    /// What each twin is configured with.
    pub fn twin(&self) -> repoint_twin_core::TwinConfig {
        repoint_twin_core::TwinConfig {
            sample_rate_hz: self.sample_rate_hz,
            estimator: self.estimator.clone(),
            health: self.health.clone(),
            sequencer: self.sequencer,
            record: repoint_twin_core::RecordParams {
                raw_rows: self.raw_ring_minutes > 0.0,
                ..self.record
            },
        }
    }

    /// Retention's lines at `now_ns`: the raw ring, summaries compacted after
    /// `SUMMARY_ROWS_S`, each class's age.
    pub fn retention(&self, now_ns: i64) -> crate::recordings::Retention {
        let ago = |s: f64| now_ns.saturating_sub((s * 1e9) as i64);
        crate::recordings::Retention {
            raw_before_ns: ago(self.raw_ring_minutes * 60.0),
            compact_before_ns: ago(SUMMARY_ROWS_S),
            summaries_before_ns: ago(self.summary_retention_days * 86_400.0),
            throws_before_ns: ago(self.throw_retention_days * 86_400.0),
            margin_before_ns: (self.record.margin_before_s * 1e9) as i64,
            margin_after_ns: (self.record.margin_after_s * 1e9) as i64,
        }
    }

    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let c: ServiceConfig = toml::from_str(text).map_err(|e| {
            // The error's span is the offending value: name the line it is on.
            let field = e.span().map_or_else(
                || "file".to_string(),
                |sp| {
                    let line = text[..sp.start.min(text.len())].matches('\n').count() + 1;
                    let src = text.lines().nth(line - 1).unwrap_or("").trim();
                    format!("line {line} `{src}`")
                },
            );
            ConfigError {
                field,
                reason: e.message().to_string(),
            }
        })?;
        c.validate()?;
        Ok(c)
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field: &str, reason: String| {
            Err(ConfigError {
                field: field.into(),
                reason,
            })
        };
        if self.http_listen.parse::<std::net::SocketAddr>().is_err() {
            return bad(
                "http_listen",
                format!("`{}` is not an address like 127.0.0.1:8080", self.http_listen),
            );
        }
        if !(100.0..=10_000.0).contains(&self.sample_rate_hz) {
            return bad(
                "sample_rate_hz",
                format!("must be 100 to 10000, got {}", self.sample_rate_hz),
            );
        }
        for (field, v) in [
            ("twin_queue_batches", self.twin_queue_batches),
            ("store_queue", self.store_queue),
            ("store_batch_rows", self.store_batch_rows),
        ] {
            if v == 0 {
                return bad(field, "must be > 0".into());
            }
        }
        if self.store_batch_rows > 100_000 {
            return bad("store_batch_rows", "at most 100000".into());
        }
        if self.store_backlog_rows < self.store_batch_rows {
            return bad("store_backlog_rows", "must hold at least store_batch_rows".into());
        }
        if self.database_max_mib == Some(0) {
            return bad("database_max_mib", "must be > 0 (leave it out for no cap)".into());
        }
        if !(0.0..=10_080.0).contains(&self.raw_ring_minutes) {
            return bad(
                "raw_ring_minutes",
                format!("must be 0 (off) to 10080 (a week), got {}", self.raw_ring_minutes),
            );
        }
        if let Err(e) = self.record.validate() {
            return bad(&format!("record.{}", e.field), e.reason);
        }
        for (field, v) in [
            ("throw_retention_days", self.throw_retention_days),
            ("summary_retention_days", self.summary_retention_days),
            ("maintenance_interval_s", self.maintenance_interval_s),
            ("checkpoint_interval_s", self.checkpoint_interval_s),
        ] {
            if v.is_nan() || v <= 0.0 {
                return bad(field, format!("must be > 0, got {v}"));
            }
        }
        if !(0.1..=1000.0).contains(&self.rerun.rate_hz) {
            return bad(
                "rerun.rate_hz",
                format!("must be 0.1 to 1000, got {}", self.rerun.rate_hz),
            );
        }
        if self.rerun.queue == 0 {
            return bad("rerun.queue", "must be > 0".into());
        }
        if !(2..=1000).contains(&self.rerun.rail_points) {
            return bad(
                "rerun.rail_points",
                format!("must be 2 to 1000, got {}", self.rerun.rail_points),
            );
        }
        if !(1.0..=50.0).contains(&self.rerun.exaggeration) {
            return bad(
                "rerun.exaggeration",
                format!("must be 1 (true size) to 50, got {}", self.rerun.exaggeration),
            );
        }
        if let Err((key, reason)) = self.health.validate() {
            return bad(&format!("health.{key}"), reason);
        }
        if let Err(reason) = self.sequencer.validate() {
            let (field, reason) = reason.split_once(": ").unwrap_or(("sequencer", &reason));
            return bad(field.trim_matches('`'), reason.to_string());
        }
        if let Some(id) = &self.fleet.instance {
            if let Err(e) = repoint_api::InstanceId::new(id) {
                return bad("fleet.instance", e.to_string());
            }
            if self.fleet.sites.is_empty() {
                return bad("fleet.sites", "name at least one site (`*` for any)".into());
            }
        }
        for (i, p) in self.fleet.sites.iter().enumerate() {
            match zenoh::key_expr::OwnedKeyExpr::try_from(p.as_str()) {
                Ok(k) if !k.contains('/') => {}
                Ok(_) => return bad(&format!("fleet.sites[{i}]"), format!("`{p}` is one site, without `/`")),
                Err(e) => {
                    return bad(
                        &format!("fleet.sites[{i}]"),
                        format!("`{p}` is not a key expression: {e}"),
                    );
                }
            }
        }
        if self.fleet.query_timeout_ms == 0 || self.fleet.query_timeout_ms > 60_000 {
            return bad("fleet.query_timeout_ms", "must be 1 to 60000".into());
        }
        for (field, v) in [
            ("fleet.takeover_step_s", self.fleet.takeover_step_s),
            ("fleet.discovery_s", self.fleet.discovery_s),
        ] {
            if !(0.0..=60.0).contains(&v) {
                return bad(field, format!("must be 0 to 60, got {v}"));
            }
        }
        if !(0.0..=3600.0).contains(&self.fleet.replica_interval_s) {
            return bad(
                "fleet.replica_interval_s",
                format!("must be 0 to 3600, got {}", self.fleet.replica_interval_s),
            );
        }
        for (i, t) in self.auth_tokens.iter().enumerate() {
            if t.token().len() < 16 {
                return bad(
                    &format!("auth_tokens[{i}]"),
                    "tokens must be at least 16 characters".into(),
                );
            }
        }
        Ok(())
    }
}
