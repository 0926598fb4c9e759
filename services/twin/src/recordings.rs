//! Storage by what the data is: throws kept whole at full rate as column blocks
//! (one per throw, bearer and stream), summaries per interval (rows while
//! recent, one block per switch, bearer and hour after that), an optional raw
//! ring; and history read across all three.

use repoint_api::BearerNumber;
use std::collections::{BTreeMap, HashSet};
use std::fmt::Write as _;
use std::sync::OnceLock;

use repoint_api::{DriveStatus, Sample, ThrowDirection};
use repoint_twin_core::records::Width;
use repoint_twin_core::{Channel, ModelValues, Stat, Summary, TelemetryRow, ThrowRecord, ThrowRecording};
use sqlx::{QueryBuilder, Row, SqliteConnection};

use crate::blocks;
use crate::store::{Store, StoreError, WriteTx, throw_of};

const HOUR_NS: i64 = 3_600_000_000_000;

fn corrupt(what: &str) -> impl Fn(blocks::BlockError) -> StoreError + '_ {
    move |e| StoreError::Decode(format!("{what}: {e}"))
}

/// One bearer of a stored throw: its samples' times and sequence numbers and
/// every channel, at full rate.
#[derive(Debug, Clone, PartialEq)]
pub struct BearerSeries {
    pub bearer: BearerNumber,
    pub t_ns: Vec<i64>,
    pub seq: Vec<u64>,
    /// By channel (`Channel::index`), then sample; empty for a channel not read.
    pub values: Vec<Vec<Option<f64>>>,
}

impl BearerSeries {
    pub fn channel(&self, c: Channel) -> &[Option<f64>] {
        &self.values[c.index()]
    }

    /// The rows again, as the twin handed them on (every channel read).
    pub fn rows(&self, switch_key: i64) -> Vec<TelemetryRow> {
        let v = |c: Channel, i: usize| self.values[c.index()].get(i).copied().flatten();
        let f = |c: Channel, i: usize| v(c, i).unwrap_or(f64::NAN) as f32;
        (0..self.t_ns.len())
            .map(|i| {
                let model = ModelValues::from_parts(
                    v(Channel::ModelCurrent, i),
                    v(Channel::ModelMotorSpeed, i),
                    v(Channel::ModelCamAngle, i),
                    v(Channel::ModelCamTorque, i),
                );
                TelemetryRow {
                    switch_key,
                    bearer: self.bearer,
                    sample: Sample {
                        seq: self.seq[i],
                        t_ns: self.t_ns[i],
                        terminal_voltage_v: f(Channel::TerminalVoltage, i),
                        current_a: f(Channel::Current, i),
                        motor_speed_rad_s: f(Channel::MotorSpeed, i),
                        motor_angle_rad: v(Channel::MotorAngle, i).unwrap_or(f64::NAN),
                        cam_angle_rad: f(Channel::CamAngle, i),
                        motor_temperature_c: f(Channel::MotorTemperature, i),
                        gearhead_temperature_c: f(Channel::GearheadTemperature, i),
                        supply_voltage_v: f(Channel::SupplyVoltage, i),
                        drive_status: v(Channel::DriveStatus, i)
                            .and_then(|s| DriveStatus::from_u8(s as u8))
                            .unwrap_or(DriveStatus::Idle),
                    },
                    model,
                }
            })
            .collect()
    }
}

/// A stored throw with its recording.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredRecording {
    pub record: ThrowRecord,
    pub from_ns: i64,
    pub to_ns: i64,
    pub truncated: bool,
    pub bearers: Vec<BearerSeries>,
}

/// A channel's values as column-block bits (`None` kept as NaN).
fn bits(c: Channel, v: Option<f64>) -> u64 {
    match c.width() {
        Width::U8 => v.map_or(0, |v| v as u64 & 0xff),
        Width::F32 => u64::from(v.map_or(f32::NAN, |v| v as f32).to_bits()),
        Width::F64 => v.unwrap_or(f64::NAN).to_bits(),
    }
}

fn value(c: Channel, b: u64) -> Option<f64> {
    let v = match c.width() {
        Width::U8 => return Some(b as f64),
        Width::F32 => f64::from(f32::from_bits(b as u32)),
        Width::F64 => f64::from_bits(b),
    };
    (!v.is_nan()).then_some(v)
}

fn width_bytes(c: Channel) -> usize {
    match c.width() {
        Width::U8 => 1,
        Width::F32 => 4,
        Width::F64 => 8,
    }
}

/// The column blocks of one bearer's rows: (stream, samples, width, data).
fn encode_bearer(rows: &[&TelemetryRow]) -> Vec<(&'static str, usize, usize, Vec<u8>)> {
    let n = rows.len();
    let mut out = Vec::with_capacity(Channel::ALL.len() + 2);
    let t: Vec<u64> = rows.iter().map(|r| r.sample.t_ns as u64).collect();
    out.push(("t_ns", n, 8, blocks::encode(&t, 8)));
    let seq: Vec<u64> = rows.iter().map(|r| r.sample.seq).collect();
    out.push(("seq", n, 8, blocks::encode(&seq, 8)));
    for c in Channel::ALL {
        let v: Vec<u64> = rows
            .iter()
            .map(|r| bits(c, c.of(&r.sample, r.model.as_ref())))
            .collect();
        out.push((c.name(), n, width_bytes(c), blocks::encode(&v, width_bytes(c))));
    }
    out
}

/// Summary columns in the order of the `summaries` table: each channel's mean,
/// min, max.
fn stat_columns() -> &'static [String] {
    static COLS: OnceLock<Vec<String>> = OnceLock::new();
    COLS.get_or_init(|| {
        Channel::ALL
            .iter()
            .flat_map(|c| ["mean", "min", "max"].map(|s| format!("{}_{s}", c.name())))
            .collect()
    })
}

/// INSERT of summary rows that merges a row already stored for the same
/// interval (a restart summarises the rest of its interval again): sums weighted
/// by samples, extremes of both, NULL where neither had the channel.
fn summary_upsert_tail() -> &'static str {
    static SQL: OnceLock<String> = OnceLock::new();
    SQL.get_or_init(|| {
        let mut s = String::from(" ON CONFLICT (switch_id, bearer, t_ns) DO UPDATE SET samples = samples + excluded.samples");
        for c in Channel::ALL {
            let n = c.name();
            let _ = write!(
                s,
                ", {n}_mean = CASE WHEN excluded.{n}_mean IS NULL THEN {n}_mean WHEN {n}_mean IS NULL THEN excluded.{n}_mean \
                 ELSE ({n}_mean * samples + excluded.{n}_mean * excluded.samples) / (samples + excluded.samples) END, \
                 {n}_min = COALESCE(MIN({n}_min, excluded.{n}_min), {n}_min, excluded.{n}_min), \
                 {n}_max = COALESCE(MAX({n}_max, excluded.{n}_max), {n}_max, excluded.{n}_max)"
            );
        }
        s.push_str(
            ", max_abs_current_a = COALESCE(MAX(max_abs_current_a, excluded.max_abs_current_a), max_abs_current_a, \
             excluded.max_abs_current_a)",
        );
        s
    })
}

fn summary_insert_head() -> String {
    format!(
        "INSERT INTO summaries (switch_id, bearer, t_ns, interval_ns, samples, {}, max_abs_current_a) ",
        stat_columns().join(", ")
    )
}

/// Columns of a summary block: times, interval, samples (`i64`), the stat
/// columns and the largest current magnitude (`f32`: a summary's statistics to
/// seven digits, finer than any sensor; min and max of a measurement exactly,
/// it is `f32` on the wire); each a column block, length-prefixed.
const BLOCK_FIXED: usize = 3;

fn block_width(column: usize) -> usize {
    if column < BLOCK_FIXED { 8 } else { 4 }
}

fn stat_bits(v: Option<f64>) -> u64 {
    u64::from(v.map_or(f32::NAN, |v| v as f32).to_bits())
}

fn stat_value(b: u64) -> f64 {
    f64::from(f32::from_bits(b as u32))
}

fn pack(columns: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::with_capacity(columns.iter().map(|c| c.len() + 4).sum());
    for c in columns {
        out.extend_from_slice(&(c.len() as u32).to_le_bytes());
        out.extend_from_slice(c);
    }
    out
}

fn unpack(data: &[u8]) -> Result<Vec<&[u8]>, StoreError> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < data.len() {
        let len = data
            .get(at..at + 4)
            .and_then(|b| b.try_into().ok())
            .map(u32::from_le_bytes)
            .ok_or_else(|| StoreError::Decode("summary block: truncated length".into()))? as usize;
        at += 4;
        out.push(
            data.get(at..at + len)
                .ok_or_else(|| StoreError::Decode("summary block: truncated column".into()))?,
        );
        at += len;
    }
    Ok(out)
}

/// A stored summary of one channel: start, interval, samples, its stat.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SummaryPoint {
    pub t_ns: i64,
    pub interval_ns: i64,
    pub samples: i64,
    pub stat: Option<Stat>,
}

/// What one retention pass did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RetentionDone {
    pub raw_rows_removed: u64,
    pub summaries_compacted: u64,
    pub summary_blocks_removed: u64,
    pub throws_removed: u64,
    /// Rows of the earlier layout moved into recordings and summaries.
    pub legacy_rows_moved: u64,
}

/// Where retention draws its lines, ns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Retention {
    /// Raw ring rows older than this go (`None`: no ring, all go).
    pub raw_before_ns: i64,
    /// Summary rows older than this are compacted into hourly blocks.
    pub compact_before_ns: i64,
    pub summaries_before_ns: i64,
    pub throws_before_ns: i64,
    /// The margins a throw of the earlier layout is recorded with, ns.
    pub margin_before_ns: i64,
    pub margin_after_ns: i64,
}

impl Store {
    /// Store a throw and its recording in one transaction; its id.
    pub async fn insert_recording(&self, r: &ThrowRecording) -> Result<i64, StoreError> {
        let encoded = encode_rows(&r.rows);
        let mut tx = WriteTx::begin(&self.writes).await?;
        let id = insert_throw_row(&mut tx, &r.record, Some((r.from_ns, r.to_ns)), r.truncated).await?;
        insert_channels(&mut tx, id, &encoded).await?;
        tx.commit().await?;
        Ok(id)
    }

    /// Store a throw with no recording (kept for the API's callers that have none).
    pub async fn insert_throw(&self, t: &ThrowRecord) -> Result<i64, StoreError> {
        let mut tx = WriteTx::begin(&self.writes).await?;
        let id = insert_throw_row(&mut tx, t, None, false).await?;
        tx.commit().await?;
        Ok(id)
    }

    /// Store those of `throws` (a switch's, from the instance that owned it)
    /// that are not stored here, matched on start time, without recordings:
    /// their curves stay with that instance. How many were new.
    pub async fn adopt_throws(&self, site: &str, switch: &str, throws: &[ThrowRecord]) -> Result<usize, StoreError> {
        let mut tx = WriteTx::begin(&self.writes).await?;
        let mut added = 0;
        for t in throws.iter().filter(|t| t.site == site && t.switch == switch) {
            let there: Option<i64> =
                sqlx::query_scalar("SELECT id FROM throws WHERE site = ? AND switch = ? AND started_ns = ?")
                    .bind(site)
                    .bind(switch)
                    .bind(t.started_ns)
                    .fetch_optional(&mut *tx)
                    .await?;
            if there.is_none() {
                insert_throw_row(&mut tx, t, None, false).await?;
                added += 1;
            }
        }
        tx.commit().await?;
        Ok(added)
    }

    /// Store summaries in one transaction (merged into any of the same interval).
    pub async fn insert_summaries(&self, s: &[Summary]) -> Result<(), StoreError> {
        if s.is_empty() {
            return Ok(());
        }
        let mut tx = WriteTx::begin(&self.writes).await?;
        insert_summaries_on(&mut tx, s).await?;
        tx.commit().await?;
        Ok(())
    }

    /// A stored throw of this switch with its recording (`channels`: those to
    /// read; every one if empty). `None`: no such throw of this switch.
    pub async fn recording(
        &self,
        site: &str,
        switch: &str,
        id: i64,
        channels: &[Channel],
    ) -> Result<Option<StoredRecording>, StoreError> {
        let Some(row) = sqlx::query(&format!(
            "{} WHERE id = ? AND site = ? AND switch = ?",
            crate::store::THROW_COLUMNS
        ))
        .bind(id)
        .bind(site)
        .bind(switch)
        .fetch_optional(&self.pool)
        .await?
        else {
            return Ok(None);
        };
        let record = throw_of(&row)?;
        let from_ns: Option<i64> = row.get("recorded_from_ns");
        let to_ns: Option<i64> = row.get("recorded_to_ns");
        let truncated: bool = row.get("truncated");
        let wanted: Vec<Channel> = if channels.is_empty() {
            Channel::ALL.to_vec()
        } else {
            channels.to_vec()
        };
        let streams = sqlx::query("SELECT bearer, stream, samples, width, data FROM throw_channels WHERE throw_id = ?")
            .bind(id)
            .fetch_all(&self.pool)
            .await?;
        let mut bearers: BTreeMap<BearerNumber, BearerSeries> = BTreeMap::new();
        for s in &streams {
            let bearer = crate::store::stored_bearer(s.get(0), "throw_channels.bearer")?;
            let name: String = s.get(1);
            let n = usize::try_from(s.get::<i64, _>(2)).unwrap_or(0);
            let width = usize::try_from(s.get::<i64, _>(3)).unwrap_or(0);
            let data: Vec<u8> = s.get(4);
            let b = bearers.entry(bearer).or_insert_with(|| BearerSeries {
                bearer,
                t_ns: vec![],
                seq: vec![],
                values: vec![vec![]; Channel::ALL.len()],
            });
            let what = format!("throw {id} bearer {bearer} {name}");
            match name.as_str() {
                "t_ns" => {
                    b.t_ns = blocks::decode(&data, width, n)
                        .map_err(corrupt(&what))?
                        .into_iter()
                        .map(|v| v as i64)
                        .collect();
                }
                "seq" => b.seq = blocks::decode(&data, width, n).map_err(corrupt(&what))?,
                other => {
                    let Some(c) = Channel::from_name(other).filter(|c| wanted.contains(c)) else {
                        continue;
                    };
                    b.values[c.index()] = blocks::decode(&data, width, n)
                        .map_err(corrupt(&what))?
                        .into_iter()
                        .map(|v| value(c, v))
                        .collect();
                }
            }
        }
        Ok(Some(StoredRecording {
            record,
            from_ns: from_ns.unwrap_or(0),
            to_ns: to_ns.unwrap_or(0),
            truncated,
            bearers: bearers.into_values().collect(),
        }))
    }

    /// The ids of this switch's reference throws in `direction` (learnt into
    /// the baseline in force at `at_ns`: after the last maintenance before it).
    pub async fn reference_throws(
        &self,
        site: &str,
        switch: &str,
        direction: ThrowDirection,
        at_ns: i64,
    ) -> Result<Vec<i64>, StoreError> {
        Ok(sqlx::query_scalar(
            "SELECT id FROM throws WHERE site = ?1 AND switch = ?2 AND direction = ?3 AND reference = 1 \
             AND recorded_from_ns IS NOT NULL AND started_ns >= COALESCE((SELECT MAX(t_ns) FROM maintenance \
             WHERE site = ?1 AND switch = ?2 AND t_ns <= ?4), 0) ORDER BY started_ns",
        )
        .bind(site)
        .bind(switch)
        .bind(direction.as_str())
        .bind(at_ns)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Summaries of one bearer's `channel` with starts in `[from_ns, to_ns)`,
    /// from recent rows and hourly blocks, in time order.
    pub async fn summary_points(
        &self,
        key: i64,
        bearer: BearerNumber,
        channel: Channel,
        from_ns: i64,
        to_ns: i64,
    ) -> Result<Vec<SummaryPoint>, StoreError> {
        let n = channel.name();
        let mut out: Vec<SummaryPoint> = Vec::new();
        let blocks = sqlx::query(
            "SELECT rows, data FROM summary_blocks WHERE switch_id = ? AND bearer = ? AND hour_ns < ? AND end_ns > ? \
             ORDER BY hour_ns",
        )
        .bind(key)
        .bind(i64::from(bearer.get()))
        .bind(to_ns)
        .bind(from_ns)
        .fetch_all(&self.pool)
        .await?;
        let at = BLOCK_FIXED + 3 * channel.index();
        for b in &blocks {
            let rows = usize::try_from(b.get::<i64, _>(0)).unwrap_or(0);
            let data: Vec<u8> = b.get(1);
            let cols = unpack(&data)?;
            let col = |i: usize| -> Result<Vec<u64>, StoreError> {
                let c = cols
                    .get(i)
                    .ok_or_else(|| StoreError::Decode("summary block: column missing".into()))?;
                blocks::decode(c, block_width(i), rows).map_err(corrupt("summary block"))
            };
            let (t, iv, samples) = (col(0)?, col(1)?, col(2)?);
            let (mean, min, max) = (col(at)?, col(at + 1)?, col(at + 2)?);
            for i in 0..rows {
                let t_ns = t[i] as i64;
                if !(from_ns..to_ns).contains(&t_ns) {
                    continue;
                }
                let mean = stat_value(mean[i]);
                out.push(SummaryPoint {
                    t_ns,
                    interval_ns: iv[i] as i64,
                    samples: samples[i] as i64,
                    stat: (!mean.is_nan()).then_some(Stat {
                        mean,
                        min: stat_value(min[i]),
                        max: stat_value(max[i]),
                    }),
                });
            }
        }
        let recent = sqlx::query(&format!(
            "SELECT t_ns, interval_ns, samples, {n}_mean, {n}_min, {n}_max FROM summaries \
             WHERE switch_id = ? AND bearer = ? AND t_ns >= ? AND t_ns < ? ORDER BY t_ns"
        ))
        .bind(key)
        .bind(i64::from(bearer.get()))
        .bind(from_ns)
        .bind(to_ns)
        .fetch_all(&self.pool)
        .await?;
        for r in &recent {
            let mean: Option<f64> = r.get(3);
            let min: Option<f64> = r.get(4);
            let max: Option<f64> = r.get(5);
            out.push(SummaryPoint {
                t_ns: r.get(0),
                interval_ns: r.get(1),
                samples: r.get(2),
                stat: mean.map(|mean| Stat {
                    mean,
                    min: min.unwrap_or(f64::NAN),
                    max: max.unwrap_or(f64::NAN),
                }),
            });
        }
        out.sort_by_key(|p| p.t_ns);
        Ok(out)
    }

    /// Full-rate samples of one bearer's `channel` in `range` (ns): from the
    /// throws recorded there and the raw ring, once per instant.
    pub async fn full_rate(
        &self,
        site: &str,
        switch: &str,
        key: i64,
        bearer: BearerNumber,
        channel: Channel,
        range: std::ops::Range<i64>,
    ) -> Result<BTreeMap<i64, f64>, StoreError> {
        let std::ops::Range {
            start: from_ns,
            end: to_ns,
        } = range;
        let mut out = BTreeMap::new();
        let ids: Vec<i64> = sqlx::query_scalar(
            "SELECT id FROM throws WHERE site = ? AND switch = ? AND recorded_from_ns < ? AND recorded_to_ns >= ?",
        )
        .bind(site)
        .bind(switch)
        .bind(to_ns)
        .bind(from_ns)
        .fetch_all(&self.pool)
        .await?;
        for id in ids {
            let Some(rec) = self.recording(site, switch, id, &[channel]).await? else {
                continue;
            };
            for b in rec.bearers.iter().filter(|b| b.bearer == bearer) {
                for (t, v) in b.t_ns.iter().zip(b.channel(channel)) {
                    if let (true, Some(v)) = ((from_ns..to_ns).contains(t), v) {
                        out.insert(*t, *v);
                    }
                }
            }
        }
        let raw = sqlx::query(&format!(
            "SELECT t_ns, {} FROM telemetry WHERE switch_id = ? AND bearer = ? AND t_ns >= ? AND t_ns < ?",
            channel.name()
        ))
        .bind(key)
        .bind(i64::from(bearer.get()))
        .bind(from_ns)
        .bind(to_ns)
        .fetch_all(&self.pool)
        .await?;
        for r in &raw {
            if let Some(v) = r.get::<Option<f64>, _>(1) {
                out.insert(r.get(0), v);
            }
        }
        Ok(out)
    }

    /// `points` averages of `channel` between `from_ns` and `to_ns`:
    /// `(bucket start, mean, samples)`. Buckets as long as the summaries' or
    /// longer come from the summaries (they cover all the time); finer buckets
    /// from full-rate samples where a throw or the raw ring has them, and the
    /// summaries elsewhere (each at its interval's start).
    #[allow(clippy::too_many_arguments)] // the query's own fields, in order
    pub async fn history(
        &self,
        site: &str,
        switch: &str,
        bearer: BearerNumber,
        channel: Channel,
        from_ns: i64,
        to_ns: i64,
        points: i64,
    ) -> Result<Vec<(i64, f64, i64)>, StoreError> {
        let Some(key) = self.key_of(site, switch).await? else {
            return Ok(vec![]);
        };
        // Callers validate the range; saturate rather than overflow all the same.
        let bucket = (to_ns.saturating_sub(from_ns) / points.max(1)).max(1);
        let summaries = self.summary_points(key, bearer, channel, from_ns, to_ns).await?;
        let mut sums: BTreeMap<i64, (f64, i64)> = BTreeMap::new();
        let mut add = |t: i64, v: f64, n: i64| {
            let e = sums.entry((t - from_ns) / bucket).or_insert((0.0, 0));
            e.0 += v * n as f64;
            e.1 += n;
        };
        let finest = summaries.iter().map(|p| p.interval_ns).min().unwrap_or(i64::MAX);
        if bucket < finest {
            let full = self
                .full_rate(site, switch, key, bearer, channel, from_ns..to_ns)
                .await?;
            let covered: HashSet<(i64, i64)> = summaries
                .iter()
                .filter(|p| {
                    full.range(p.t_ns..p.t_ns.saturating_add(p.interval_ns))
                        .next()
                        .is_some()
                })
                .map(|p| (p.t_ns, p.interval_ns))
                .collect();
            for (t, v) in full {
                add(t, v, 1);
            }
            for p in summaries.iter().filter(|p| !covered.contains(&(p.t_ns, p.interval_ns))) {
                if let Some(s) = p.stat {
                    add(p.t_ns, s.mean, p.samples);
                }
            }
        } else {
            for p in &summaries {
                if let Some(s) = p.stat {
                    add(p.t_ns, s.mean, p.samples);
                }
            }
        }
        Ok(sums
            .into_iter()
            .filter(|(_, (_, n))| *n > 0)
            .map(|(b, (s, n))| (from_ns + b * bucket, s / n as f64, n))
            .collect())
    }

    /// The earliest time anything of this bearer is stored, ns (summaries cover
    /// every sample the twin took), or `None` if nothing is.
    pub async fn first_stored_ns(
        &self,
        site: &str,
        switch: &str,
        bearer: BearerNumber,
    ) -> Result<Option<i64>, StoreError> {
        let Some(key) = self.key_of(site, switch).await? else {
            return Ok(None);
        };
        Ok(sqlx::query_scalar(
            "SELECT MIN(t) FROM (SELECT MIN(t_ns) AS t FROM summaries WHERE switch_id = ?1 AND bearer = ?2 \
             UNION ALL SELECT MIN(first_ns) FROM summary_blocks WHERE switch_id = ?1 AND bearer = ?2)",
        )
        .bind(key)
        .bind(i64::from(bearer.get()))
        .fetch_one(&self.pool)
        .await?)
    }

    /// Samples this switch's summaries account for (every sample the twin took).
    pub async fn summarised_samples(&self, site: &str, switch: &str) -> Result<i64, StoreError> {
        let Some(key) = self.key_of(site, switch).await? else {
            return Ok(0);
        };
        let recent: i64 = sqlx::query_scalar("SELECT COALESCE(SUM(samples), 0) FROM summaries WHERE switch_id = ?")
            .bind(key)
            .fetch_one(&self.pool)
            .await?;
        let blocks = sqlx::query("SELECT rows, data FROM summary_blocks WHERE switch_id = ?")
            .bind(key)
            .fetch_all(&self.pool)
            .await?;
        let mut total = recent;
        for b in &blocks {
            let rows = usize::try_from(b.get::<i64, _>(0)).unwrap_or(0);
            let data: Vec<u8> = b.get(1);
            let cols = unpack(&data)?;
            let samples =
                blocks::decode(cols.get(2).copied().unwrap_or_default(), 8, rows).map_err(corrupt("summary block"))?;
            total += samples.iter().map(|&s| s as i64).sum::<i64>();
        }
        Ok(total)
    }

    /// The switch's key, if anything of it is stored here.
    pub async fn key_of(&self, site: &str, switch: &str) -> Result<Option<i64>, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT id FROM switch_ids WHERE site = ? AND switch = ?")
                .bind(site)
                .bind(switch)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    /// Retention, by class: the raw ring, recent summaries into hourly blocks,
    /// old summaries and throws away, and the earlier layout's raw rows moved
    /// into recordings and summaries. Short transactions, each one switch and
    /// bearer (or one throw), so the writer is never held long.
    pub async fn apply_retention(&self, r: &Retention) -> Result<RetentionDone, StoreError> {
        let mut done = RetentionDone {
            legacy_rows_moved: self.move_legacy(r).await?,
            ..RetentionDone::default()
        };
        let ids: Vec<i64> = sqlx::query_scalar("SELECT id FROM switch_ids")
            .fetch_all(&self.pool)
            .await?;
        let bearers = 1..=i64::from(repoint_api::keys::MAX_BEARERS);
        for (id, bearer) in ids.iter().flat_map(|&id| bearers.clone().map(move |b| (id, b))) {
            done.raw_rows_removed += self.trim_ring(id, bearer, r.raw_before_ns).await?;
            done.summaries_compacted += self.compact(id, bearer, r.compact_before_ns).await?;
            done.summary_blocks_removed +=
                sqlx::query("DELETE FROM summary_blocks WHERE switch_id = ? AND bearer = ? AND end_ns <= ?")
                    .bind(id)
                    .bind(bearer)
                    .bind(r.summaries_before_ns)
                    .execute(&self.writes)
                    .await?
                    .rows_affected();
            sqlx::query("DELETE FROM summaries WHERE switch_id = ? AND bearer = ? AND t_ns < ?")
                .bind(id)
                .bind(bearer)
                .bind(r.summaries_before_ns)
                .execute(&self.writes)
                .await?;
        }
        // Throws: their recordings go with them (ON DELETE CASCADE).
        done.throws_removed = sqlx::query("DELETE FROM throws WHERE ended_ns < ?")
            .bind(r.throws_before_ns)
            .execute(&self.writes)
            .await?
            .rows_affected();
        Ok(done)
    }

    /// Whether `table` holds a row of this bearer before `before_ns` (a cheap
    /// read on the index, so a pass with nothing due writes nothing).
    async fn any_before(&self, table: &'static str, id: i64, bearer: i64, before_ns: i64) -> Result<bool, StoreError> {
        let due: Option<i64> = sqlx::query_scalar(&format!(
            "SELECT 1 FROM {table} WHERE switch_id = ? AND bearer = ? AND t_ns < ? LIMIT 1"
        ))
        .bind(id)
        .bind(bearer)
        .bind(before_ns)
        .fetch_optional(&self.pool)
        .await?;
        Ok(due.is_some())
    }

    async fn trim_ring(&self, id: i64, bearer: i64, before_ns: i64) -> Result<u64, StoreError> {
        if !self.any_before("telemetry", id, bearer, before_ns).await? {
            return Ok(0);
        }
        Ok(
            sqlx::query("DELETE FROM telemetry WHERE switch_id = ? AND bearer = ? AND t_ns < ?")
                .bind(id)
                .bind(bearer)
                .bind(before_ns)
                .execute(&self.writes)
                .await?
                .rows_affected(),
        )
    }

    /// Recent summary rows older than `before_ns` into their hours' blocks (a
    /// block already there takes them in too). The rows removed.
    async fn compact(&self, id: i64, bearer: i64, before_ns: i64) -> Result<u64, StoreError> {
        if !self.any_before("summaries", id, bearer, before_ns).await? {
            return Ok(0);
        }
        // A whole hour at a time, so a block is written once its hour is over.
        let before_ns = before_ns.div_euclid(HOUR_NS) * HOUR_NS;
        let cols = stat_columns().join(", ");
        let mut tx = WriteTx::begin(&self.writes).await?;
        if self.max_pages.is_some() {
            // Compaction frees room: it may pass the cap on the way.
            sqlx::query("PRAGMA max_page_count = 4294967294")
                .execute(&mut *tx)
                .await?;
        }
        let rows = sqlx::query(&format!(
            "SELECT t_ns, interval_ns, samples, {cols}, max_abs_current_a FROM summaries \
             WHERE switch_id = ? AND bearer = ? AND t_ns < ? ORDER BY t_ns"
        ))
        .bind(id)
        .bind(bearer)
        .bind(before_ns)
        .fetch_all(&mut *tx)
        .await?;
        let ncols = BLOCK_FIXED + stat_columns().len() + 1;
        let mut hours: BTreeMap<i64, Vec<Vec<u64>>> = BTreeMap::new();
        for r in &rows {
            let t: i64 = r.get(0);
            let cols = hours
                .entry(t.div_euclid(HOUR_NS) * HOUR_NS)
                .or_insert_with(|| vec![vec![]; ncols]);
            cols[0].push(t as u64);
            cols[1].push(r.get::<i64, _>(1) as u64);
            cols[2].push(r.get::<i64, _>(2) as u64);
            for (k, col) in cols.iter_mut().enumerate().skip(BLOCK_FIXED) {
                col.push(stat_bits(r.get::<Option<f64>, _>(k)));
            }
        }
        for (hour, mut cols) in hours {
            let old: Option<(i64, Vec<u8>)> = sqlx::query_as(
                "SELECT rows, data FROM summary_blocks WHERE switch_id = ? AND bearer = ? AND hour_ns = ?",
            )
            .bind(id)
            .bind(bearer)
            .bind(hour)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some((n, data)) = old {
                let n = usize::try_from(n).unwrap_or(0);
                for (k, c) in unpack(&data)?.into_iter().enumerate().take(ncols) {
                    let mut v = blocks::decode(c, block_width(k), n).map_err(corrupt("summary block"))?;
                    v.append(&mut cols[k]);
                    cols[k] = v;
                }
                // Kept in time order (a late interval among them).
                let mut order: Vec<usize> = (0..cols[0].len()).collect();
                order.sort_by_key(|&i| cols[0][i] as i64);
                for c in &mut cols {
                    *c = order.iter().map(|&i| c[i]).collect();
                }
            }
            let n = cols[0].len();
            let first = cols[0].first().map_or(hour, |&t| t as i64);
            let end = (0..n)
                .map(|i| cols[0][i] as i64 + cols[1][i] as i64)
                .max()
                .unwrap_or(hour);
            let data = pack(
                &cols
                    .iter()
                    .enumerate()
                    .map(|(k, c)| blocks::encode(c, block_width(k)))
                    .collect::<Vec<_>>(),
            );
            sqlx::query(
                "INSERT OR REPLACE INTO summary_blocks (switch_id, bearer, hour_ns, rows, first_ns, end_ns, data) \
                 VALUES (?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(id)
            .bind(bearer)
            .bind(hour)
            .bind(n as i64)
            .bind(first)
            .bind(end)
            .bind(data)
            .execute(&mut *tx)
            .await?;
        }
        let removed = sqlx::query("DELETE FROM summaries WHERE switch_id = ? AND bearer = ? AND t_ns < ?")
            .bind(id)
            .bind(bearer)
            .bind(before_ns)
            .execute(&mut *tx)
            .await?
            .rows_affected();
        if let Some(pages) = self.max_pages {
            sqlx::query(&format!("PRAGMA max_page_count = {pages}"))
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(removed)
    }

    /// The earlier layout's raw rows, one switch at a time: those within a stored
    /// throw's window become its recording, all of them summaries of one second,
    /// then they go; the table goes when empty. Rows moved.
    async fn move_legacy(&self, r: &Retention) -> Result<u64, StoreError> {
        let exists: Option<i64> =
            sqlx::query_scalar("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'legacy_telemetry'")
                .fetch_optional(&self.pool)
                .await?;
        if exists.is_none() {
            return Ok(0);
        }
        let switches: Vec<(i64, String, String)> = sqlx::query_as(
            "SELECT i.id, i.site, i.switch FROM switch_ids i WHERE EXISTS \
             (SELECT 1 FROM legacy_telemetry t WHERE t.switch_id = i.id)",
        )
        .fetch_all(&self.pool)
        .await?;
        let mut moved = 0;
        for (key, site, switch) in switches {
            let mut tx = WriteTx::begin(&self.writes).await?;
            let throws: Vec<(i64, i64, i64)> = sqlx::query_as(
                "SELECT id, started_ns, ended_ns FROM throws WHERE site = ? AND switch = ? AND recorded_from_ns IS NULL",
            )
            .bind(&site)
            .bind(&switch)
            .fetch_all(&mut *tx)
            .await?;
            for (id, started, ended) in throws {
                let (from, to) = (started - r.margin_before_ns, ended + r.margin_after_ns);
                let rows = legacy_rows(&mut tx, key, from, to).await?;
                if rows.is_empty() {
                    continue;
                }
                insert_channels(&mut tx, id, &encode_rows(&rows)).await?;
                sqlx::query("UPDATE throws SET recorded_from_ns = ?, recorded_to_ns = ? WHERE id = ?")
                    .bind(from)
                    .bind(to)
                    .bind(id)
                    .execute(&mut *tx)
                    .await?;
            }
            let rows = legacy_rows(&mut tx, key, i64::MIN, i64::MAX).await?;
            let summaries = summarise_seconds(&rows);
            insert_summaries_on(&mut tx, &summaries).await?;
            moved += sqlx::query("DELETE FROM legacy_telemetry WHERE switch_id = ?")
                .bind(key)
                .execute(&mut *tx)
                .await?
                .rows_affected();
            tx.commit().await?;
        }
        sqlx::query("DROP TABLE IF EXISTS legacy_telemetry")
            .execute(&self.writes)
            .await?;
        Ok(moved)
    }
}

/// One-second summaries of rows (the earlier layout's), computed as the twin's
/// recorder computes them.
fn summarise_seconds(rows: &[TelemetryRow]) -> Vec<Summary> {
    let Some(first) = rows.first() else { return vec![] };
    let p = repoint_twin_core::RecordParams {
        summary_interval_s: 1.0,
        ..Default::default()
    };
    let bearers = rows.iter().map(|r| r.bearer.index() + 1).max().unwrap_or(1);
    let mut rec = repoint_twin_core::Recorder::new(bearers, first.switch_key, p);
    let mut out = repoint_twin_core::TwinOutput::default();
    for r in rows {
        rec.row(*r, &mut out);
    }
    rec.flush(&mut out);
    out.summaries
}

/// A channel's column block: its name, width, rows and bytes.
type ColumnBlock = (&'static str, usize, usize, Vec<u8>);

fn encode_rows(rows: &[TelemetryRow]) -> Vec<(BearerNumber, Vec<ColumnBlock>)> {
    let mut by_bearer: BTreeMap<BearerNumber, Vec<&TelemetryRow>> = BTreeMap::new();
    for r in rows {
        by_bearer.entry(r.bearer).or_default().push(r);
    }
    by_bearer
        .into_iter()
        .map(|(b, rows)| (b, encode_bearer(&rows)))
        .collect()
}

async fn insert_throw_row(
    tx: &mut SqliteConnection,
    t: &ThrowRecord,
    window: Option<(i64, i64)>,
    truncated: bool,
) -> Result<i64, StoreError> {
    let bearers = serde_json::to_string(&t.bearers).map_err(|e| StoreError::Encode(e.to_string()))?;
    let r = sqlx::query(
        "INSERT INTO throws (site, switch, started_ns, ended_ns, direction, duration_s, locked, peak_current_a, \
         electrical_energy_j, bearers_json, detected_locked, commanded_ns, request_id, outcome, recorded_from_ns, \
         recorded_to_ns, reference, truncated) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(t.site.as_str())
    .bind(t.switch.as_str())
    .bind(t.started_ns)
    .bind(t.ended_ns)
    .bind(t.direction.as_str())
    .bind(t.duration_s)
    .bind(t.locked)
    .bind(t.peak_current_a)
    .bind(t.electrical_energy_j)
    .bind(bearers)
    .bind(t.detected_locked)
    .bind(t.commanded_ns)
    .bind(&t.request_id)
    .bind(t.outcome.as_str())
    .bind(window.map(|w| w.0))
    .bind(window.map(|w| w.1))
    .bind(t.reference)
    .bind(truncated)
    .execute(&mut *tx)
    .await?;
    Ok(r.last_insert_rowid())
}

type Encoded = [(BearerNumber, Vec<(&'static str, usize, usize, Vec<u8>)>)];

async fn insert_channels(tx: &mut SqliteConnection, id: i64, encoded: &Encoded) -> Result<(), StoreError> {
    for (bearer, streams) in encoded {
        let mut q = QueryBuilder::new("INSERT INTO throw_channels (throw_id, bearer, stream, samples, width, data) ");
        q.push_values(streams, |mut b, (stream, n, width, data)| {
            b.push_bind(id)
                .push_bind(i64::from(bearer.get()))
                .push_bind(*stream)
                .push_bind(*n as i64)
                .push_bind(*width as i64)
                .push_bind(data.as_slice());
        });
        q.build().execute(&mut *tx).await?;
    }
    Ok(())
}

async fn insert_summaries_on(tx: &mut SqliteConnection, s: &[Summary]) -> Result<(), StoreError> {
    // SQLite allows 32766 bound parameters.
    let per_row = 6 + stat_columns().len();
    for chunk in s.chunks(32_000 / per_row) {
        let mut q = QueryBuilder::new(summary_insert_head());
        q.push_values(chunk, |mut b, s| {
            b.push_bind(s.switch_key)
                .push_bind(i64::from(s.bearer.get()))
                .push_bind(s.t_ns)
                .push_bind(s.interval_ns)
                .push_bind(i64::from(s.samples));
            for st in &s.stats {
                b.push_bind(st.map(|x| x.mean))
                    .push_bind(st.map(|x| x.min))
                    .push_bind(st.map(|x| x.max));
            }
            b.push_bind(s.stats[Channel::Current.index()].map(|x| x.min.abs().max(x.max.abs())));
        });
        q.push(summary_upsert_tail());
        q.build().execute(&mut *tx).await?;
    }
    Ok(())
}

/// Raw rows of the earlier layout in `[from_ns, to_ns]`, by bearer and time.
async fn legacy_rows(
    tx: &mut SqliteConnection,
    key: i64,
    from_ns: i64,
    to_ns: i64,
) -> Result<Vec<TelemetryRow>, StoreError> {
    let rows = sqlx::query(
        "SELECT bearer, t_ns, seq, terminal_voltage_v, current_a, motor_speed_rad_s, motor_angle_rad, cam_angle_rad, \
         motor_temperature_c, gearhead_temperature_c, supply_voltage_v, drive_status, model_current_a, \
         model_motor_speed_rad_s, model_cam_angle_rad, model_cam_torque_nm FROM legacy_telemetry \
         WHERE switch_id = ? AND t_ns >= ? AND t_ns <= ? AND bearer BETWEEN 1 AND ? ORDER BY bearer, t_ns",
    )
    .bind(key)
    .bind(from_ns)
    .bind(to_ns)
    // A row of no bearer was no sample of one (the earlier layout took a bearer
    // number it could not read as 0): left out, as that layout's readers did.
    .bind(i64::from(repoint_api::ids::MAX_BEARERS))
    .fetch_all(&mut *tx)
    .await?;
    rows.iter().map(|r| crate::store::row_of(key, r, 0)).collect()
}
