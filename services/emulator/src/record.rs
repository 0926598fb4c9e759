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

use repoint_api::keys;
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

/// What to record, and when to stop.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// Key expressions to subscribe to (telemetry and events, by default).
    pub keys: Vec<String>,
    /// Stop after this long.
    pub duration: Option<Duration>,
    /// Stop after this many messages.
    pub max_messages: Option<u64>,
    /// Fail if nothing at all arrives within this long: a recording of nothing
    /// is a mistake (a wrong `--connect` or key), not a result.
    pub heard_within: Option<Duration>,
    /// A spinner on stderr with the count so far.
    pub progress: bool,
}

impl RecordOptions {
    /// Every switch's telemetry and events, until stopped; an error if nothing
    /// is heard in 10 s.
    pub fn everything() -> Self {
        Self {
            keys: vec![keys::ALL_TELEMETRY.into(), keys::ALL_EVENTS.into()],
            duration: None,
            max_messages: None,
            heard_within: Some(Duration::from_secs(10)),
            progress: false,
        }
    }
}

/// Subscribe to the keys (with history and gap recovery) and write what arrives
/// to `path` until the duration passes, the message count is reached, or `stop`
/// resolves. Nothing heard within `heard_within` is an error, and leaves no file.
pub async fn record(
    bus: &BusConfig,
    path: &Path,
    opts: &RecordOptions,
    stop: impl std::future::Future<Output = ()>,
) -> Result<RecordStats, EmulatorError> {
    let session = repoint_bus::open(bus).await?;
    // One subscriber per key, merged into one queue in arrival order.
    let (tx, mut rx) = tokio::sync::mpsc::channel::<zenoh::sample::Sample>(4096);
    let mut forwarders = Vec::new();
    for k in &opts.keys {
        let sub = repoint_bus::telemetry_subscriber(&session, k, repoint_bus::Recovery::FromCache).await?;
        let tx = tx.clone();
        forwarders.push(tokio::spawn(async move {
            while let Ok(s) = sub.recv_async().await {
                if tx.send(s).await.is_err() {
                    break;
                }
            }
        }));
    }
    drop(tx);
    let mut rec = Recorder::create(path)?;
    let progress = opts.progress;
    let bar = if progress {
        indicatif::ProgressBar::new_spinner()
    } else {
        indicatif::ProgressBar::hidden()
    };
    let (duration, max_messages) = (opts.duration, opts.max_messages);
    let started = Instant::now();
    let mut keys = std::collections::HashSet::new();
    let mut stats = RecordStats::default();
    let deadline = duration.map(|d| Instant::now() + d);
    tokio::pin!(stop);
    let silence = opts.heard_within.map(|d| started + d);
    loop {
        let mut wait = deadline.map_or(Duration::from_secs(3600), |d| {
            d.saturating_duration_since(Instant::now())
        });
        if stats.messages == 0
            && let Some(s) = silence
        {
            wait = wait.min(s.saturating_duration_since(Instant::now()));
            if wait.is_zero() {
                break;
            }
        }
        if wait.is_zero() || max_messages.is_some_and(|m| stats.messages >= m) {
            break;
        }
        let sample = tokio::select! {
            _ = &mut stop => break,
            _ = tokio::time::sleep(wait) => continue,
            s = rx.recv() => match s { Some(s) => s, None => break },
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
    bar.finish_and_clear();
    for f in forwarders {
        f.abort();
    }
    let _ = session.close().await;
    if stats.messages == 0
        && let Some(d) = opts.heard_within
    {
        drop(rec);
        let _ = std::fs::remove_file(path);
        return Err(EmulatorError::Config {
            field: "keys".into(),
            reason: format!(
                "nothing heard on {} within {:.0} s: is a publisher running, and does --connect reach it?",
                opts.keys.join(", "),
                d.as_secs_f64()
            ),
        });
    }
    rec.finish()?;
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
                .map_err(|e| EmulatorError::Bus(repoint_bus::describe(e)))?;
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
            .map_err(|e| EmulatorError::Bus(repoint_bus::describe(e)))?;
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
