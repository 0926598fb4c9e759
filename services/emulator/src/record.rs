//! Record telemetry to MCAP and replay it.
//!
//! MCAP because engineers already open it: Foxglove Studio reads it, Rerun imports
//! it, and it is a documented, indexed, append-only container with per-message
//! log and publish times. One MCAP channel per Zenoh key and encoding; the
//! channel's metadata keeps the Zenoh encoding; a message's `log_time` is when it
//! was received and `publish_time` its first sample's `t_ns`.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::time::{Duration, Instant};

use repoint_bus::BusConfig;
use serde::Serialize;
use zenoh::bytes::Encoding as ZEncoding;

use crate::EmulatorError;

/// One recorded Zenoh sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    pub key: String,
    pub encoding: String,
    pub payload: Vec<u8>,
    /// When it was received, ns since the Unix epoch.
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> EmulatorError + '_ {
    move |e| EmulatorError::Io {
        path: path.display().to_string(),
        detail: e.to_string(),
    }
}

fn mcap_err(path: &Path) -> impl Fn(mcap::McapError) -> EmulatorError + '_ {
    move |e| EmulatorError::Io {
        path: path.display().to_string(),
        detail: e.to_string(),
    }
}

/// Writes recorded samples to an MCAP file.
pub struct Recorder {
    path: std::path::PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<(String, String), u16>,
    sequence: u32,
}

impl Recorder {
    pub fn create(path: &Path) -> Result<Self, EmulatorError> {
        let file = File::create(path).map_err(io(path))?;
        let writer = mcap::Writer::new(BufWriter::new(file)).map_err(mcap_err(path))?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            channels: HashMap::new(),
            sequence: 0,
        })
    }

    pub fn write(&mut self, r: &Recorded) -> Result<(), EmulatorError> {
        let id = match self.channels.get(&(r.key.clone(), r.encoding.clone())) {
            Some(&id) => id,
            None => {
                let message_encoding = if r.encoding.starts_with("application/json") {
                    "json"
                } else {
                    "repoint.telemetry.v1"
                };
                let mut meta = BTreeMap::new();
                meta.insert("zenoh_encoding".to_string(), r.encoding.clone());
                let id = self
                    .writer
                    .add_channel(0, &r.key, message_encoding, &meta)
                    .map_err(mcap_err(&self.path))?;
                self.channels.insert((r.key.clone(), r.encoding.clone()), id);
                id
            }
        };
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: self.sequence,
            log_time: r.log_time_ns,
            publish_time: r.publish_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, &r.payload)
            .map_err(mcap_err(&self.path))
    }

    pub fn finish(mut self) -> Result<u32, EmulatorError> {
        self.writer.finish().map_err(mcap_err(&self.path))?;
        Ok(self.sequence)
    }
}

/// Read every message of an MCAP file written by `Recorder`, in log-time order.
pub fn read(path: &Path) -> Result<Vec<Recorded>, EmulatorError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).map_err(mcap_err(path))? {
        let m = m.map_err(mcap_err(path))?;
        out.push(Recorded {
            key: m.channel.topic.clone(),
            encoding: m.channel.metadata.get("zenoh_encoding").cloned().unwrap_or_default(),
            payload: m.data.into_owned(),
            log_time_ns: m.log_time,
            publish_time_ns: m.publish_time,
        });
    }
    out.sort_by_key(|r| r.log_time_ns);
    Ok(out)
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// First sample time of a telemetry payload, if it decodes; else the receive time.
fn publish_time(key: &str, encoding: &str, payload: &[u8], fallback: u64) -> u64 {
    repoint_api::Encoding::parse(encoding)
        .ok()
        .and_then(|enc| repoint_api::decode_telemetry(payload, enc, Some(key)).ok())
        .and_then(|b| b.samples.first().map(|s| s.t_ns as u64))
        .unwrap_or(fallback)
}

#[derive(Debug, Default, Clone, Copy, PartialEq, Serialize)]
pub struct RecordStats {
    pub messages: u64,
    pub bytes: u64,
}

/// Subscribe to `key_expr` (with history and gap recovery) and write what arrives
/// to `path` until `duration` passes, `max_messages` arrive, or `stop` resolves.
pub async fn record(
    bus: &BusConfig,
    key_expr: &str,
    path: &Path,
    duration: Option<Duration>,
    max_messages: Option<u64>,
    progress: bool,
    stop: impl std::future::Future<Output = ()>,
) -> Result<RecordStats, EmulatorError> {
    let session = repoint_bus::open(bus).await?;
    let sub = repoint_bus::telemetry_subscriber(&session, key_expr, repoint_bus::Recovery::FromCache).await?;
    let mut rec = Recorder::create(path)?;
    let bar = if progress {
        indicatif::ProgressBar::new_spinner()
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut keys = std::collections::HashSet::new();
    let mut stats = RecordStats::default();
    let deadline = duration.map(|d| Instant::now() + d);
    tokio::pin!(stop);
    loop {
        let wait = deadline.map_or(Duration::from_secs(3600), |d| {
            d.saturating_duration_since(Instant::now())
        });
        if wait.is_zero() || max_messages.is_some_and(|m| stats.messages >= m) {
            break;
        }
        let sample = tokio::select! {
            _ = &mut stop => break,
            _ = tokio::time::sleep(wait) => break,
            s = sub.recv_async() => match s { Ok(s) => s, Err(_) => break },
        };
        let key = sample.key_expr().as_str().to_string();
        let encoding = sample.encoding().to_string();
        let payload = sample.payload().to_bytes().into_owned();
        let log = now_ns();
        let publish = publish_time(&key, &encoding, &payload, log);
        stats.messages += 1;
        stats.bytes += payload.len() as u64;
        if progress && (keys.insert(key.clone()) || stats.messages % 100 == 0) {
            bar.set_message(format!(
                "{} messages ({} bytes) from {} keys",
                stats.messages,
                stats.bytes,
                keys.len()
            ));
            bar.tick();
        }
        rec.write(&Recorded {
            key,
            encoding,
            payload,
            log_time_ns: log,
            publish_time_ns: publish,
        })?;
    }
    bar.finish();
    rec.finish()?;
    let _ = session.close().await;
    Ok(stats)
}

#[derive(Debug, Default, Clone, Copy, PartialEq, Serialize)]
pub struct ReplayStats {
    pub messages: u64,
    pub seconds: f64,
}

/// Publish a recording again: with its original timing divided by `speed`, or as
/// fast as possible when `speed` is `None`; a progress bar on stderr if `progress`.
pub async fn replay(
    bus: &BusConfig,
    path: &Path,
    speed: Option<f64>,
    progress: bool,
    settle: Duration,
) -> Result<ReplayStats, EmulatorError> {
    if let Some(s) = speed.filter(|s| s.is_nan() || *s <= 0.0 || s.is_infinite()) {
        return Err(EmulatorError::Config {
            field: "speed".into(),
            reason: format!("must be > 0, got {s}"),
        });
    }
    let messages = read(path)?;
    let session = repoint_bus::open(bus).await?;
    let bar = if progress {
        indicatif::ProgressBar::new(messages.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} messages {elapsed_precise} (eta {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut pubs = HashMap::new();
    for m in &messages {
        if !pubs.contains_key(&m.key) {
            let p = session
                .declare_publisher(m.key.clone())
                .await
                .map_err(|e| EmulatorError::Bus(e.to_string()))?;
            pubs.insert(m.key.clone(), p);
        }
    }
    // Give subscribers a moment to see the new publishers before the first put.
    tokio::time::sleep(settle).await;
    let began = Instant::now();
    let first = messages.first().map_or(0, |m| m.log_time_ns);
    for m in &messages {
        if let Some(s) = speed {
            let due = Duration::from_nanos(((m.log_time_ns - first) as f64 / s) as u64);
            let now = began.elapsed();
            if due > now {
                tokio::time::sleep(due - now).await;
            }
        }
        let p = &pubs[&m.key];
        p.put(m.payload.clone())
            .encoding(ZEncoding::from(m.encoding.as_str()))
            .await
            .map_err(|e| EmulatorError::Bus(e.to_string()))?;
        bar.inc(1);
    }
    bar.finish();
    let seconds = began.elapsed().as_secs_f64();
    // Let the last puts drain before the session closes.
    tokio::time::sleep(settle).await;
    let _ = session.close().await;
    Ok(ReplayStats {
        messages: messages.len() as u64,
        seconds,
    })
}
