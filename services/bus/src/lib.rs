//! Zenoh for repoint-twin: one way to open a session (multicast scouting off,
//! loopback by default), one way to publish telemetry (advanced publisher with a
//! cache and sample-miss detection) and one way to receive it (advanced
//! subscriber with history, and recovery if asked), decoding with the api crate.
//! Why each setting: the README's Ingest section, measured.

use std::path::{Path, PathBuf};
use std::time::Duration;

use repoint_api::{ApiError, Encoding, TelemetryBatch, decode_telemetry};
use serde::{Deserialize, Serialize};
use zenoh::Session;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
pub use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh_ext::{
    AdvancedPublisher, AdvancedPublisherBuilderExt, AdvancedSubscriber, AdvancedSubscriberBuilderExt, CacheConfig,
    HistoryConfig, MissDetectionConfig, RecoveryConfig, RepliesConfig,
};

/// Batches each telemetry publisher keeps for late joiners and gap recovery
/// (1 s at the default 10 ms batches).
pub const CACHE_BATCHES: usize = 100;
/// How often a publisher announces its last sequence number, so a subscriber
/// notices a lost tail.
pub const HEARTBEAT: Duration = Duration::from_millis(500);
/// Received telemetry samples a subscriber queues for its consumer.
pub const SUBSCRIBER_QUEUE: usize = 1 << 16;

/// How to join the Zenoh network. Defaults: a peer listening on loopback only,
/// no multicast scouting (the network here forbids it; peers are found by
/// `connect` endpoints or a router).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BusConfig {
    /// `peer` or `client`.
    pub mode: String,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to (other peers or a router).
    pub connect: Vec<String>,
    /// Certificates for `tls/...` endpoints, mutual: this node shows its own and
    /// takes only peers whose certificate the CA signed.
    pub tls: Option<BusTls>,
    /// Zenoh access control for what this node receives and sends: a JSON5 file
    /// holding Zenoh's own `access_control` section (`deploy/zenoh-router.json5`
    /// has one). Subjects are named by their certificates' common names.
    pub access_control: Option<PathBuf>,
    /// Whether telemetry lost on the way is asked again of its publisher's
    /// cache (`from_cache`) or stays a counted gap (`off`, the default: past
    /// an instance's ceiling the queries turn a small shortfall into a collapse).
    pub recovery: Recovery,
    /// A link silent this long is taken as lost (its liveliness tokens go:
    /// in a fleet, its sites are free), ms; none: Zenoh's 10 s. Keep-alives
    /// go every quarter of it.
    pub lease_ms: Option<u64>,
}

/// PEM files for TLS links.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusTls {
    /// The certificate authority that signs every node of this network.
    pub root_ca: PathBuf,
    /// This node's certificate (its common name is its identity to access control).
    pub certificate: PathBuf,
    pub private_key: PathBuf,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            listen: vec!["tcp/127.0.0.1:7447".into()],
            connect: vec![],
            tls: None,
            access_control: None,
            recovery: Recovery::Off,
            lease_ms: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum BusError {
    #[error("zenoh configuration `{key}`: {detail}")]
    Config { key: &'static str, detail: String },
    #[error("cannot open the Zenoh session: {detail}{}", hint(listen, connect))]
    Open {
        listen: Vec<String>,
        connect: Vec<String>,
        detail: String,
    },
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// What to check when a session does not open, from what it was asked to do.
fn hint(listen: &[String], connect: &[String]) -> String {
    match (listen.is_empty(), connect.is_empty()) {
        (false, _) => format!(" (is another process listening on {}?)", listen.join(", ")),
        (true, false) => format!(" (is anything listening at {}?)", connect.join(", ")),
        (true, true) => String::new(),
    }
}

fn zerr(e: impl std::fmt::Display) -> BusError {
    BusError::Zenoh(describe(e))
}

/// A Zenoh error as a user should read it: without the source location Zenoh
/// appends (` at /home/.cargo/registry/src/.../file.rs:123.`), which names
/// nothing the user can act on.
pub fn describe(e: impl std::fmt::Display) -> String {
    let text = e.to_string();
    let mut out = String::with_capacity(text.len());
    let mut rest = text.as_str();
    while let Some(at) = rest.find(" at /") {
        out.push_str(&rest[..at]);
        let tail = &rest[at + 4..];
        // The location runs to `.rs:LINE`, then an optional `.`.
        let end = tail.find(".rs:").map(|i| {
            let digits = tail[i + 4..].bytes().take_while(u8::is_ascii_digit).count();
            let j = i + 4 + digits;
            if tail[j..].starts_with('.') { j + 1 } else { j }
        });
        match end {
            Some(j) => rest = &tail[j..],
            None => {
                out.push_str(&rest[at..at + 4]);
                rest = tail;
            }
        }
    }
    out.push_str(rest);
    out
}

impl BusConfig {
    /// Listen on a loopback port, connect nowhere.
    pub fn listen_on(port: u16) -> Self {
        Self {
            listen: vec![format!("tcp/127.0.0.1:{port}")],
            ..Self::default()
        }
    }

    /// Listen nowhere, connect to a loopback port.
    pub fn connect_to(port: u16) -> Self {
        Self {
            listen: vec![],
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            ..Self::default()
        }
    }

    pub fn to_zenoh(&self) -> Result<zenoh::Config, BusError> {
        let mut c = zenoh::Config::default();
        let mut set = |key: &'static str, value: String| {
            c.insert_json5(key, &value).map_err(|e| BusError::Config {
                key,
                detail: e.to_string(),
            })
        };
        if !matches!(self.mode.as_str(), "peer" | "client") {
            return Err(BusError::Config {
                key: "mode",
                detail: format!("`{}`: use `peer` or `client`", self.mode),
            });
        }
        set("mode", format!("\"{}\"", self.mode))?;
        set("scouting/multicast/enabled", "false".into())?;
        set("timestamping/enabled", "true".into())?;
        // A link may carry a whole site's telemetry (tens of MB/s): the largest
        // data queue Zenoh allows (16 batches of 64 KiB, 1 MiB a link, allocated
        // as used) rather than the default two.
        set("transport/link/tx/queue/size/data", "16".into())?;
        // A live publisher (CongestionControl::Drop) waits this long for room in
        // that queue before it drops, µs. Zenoh's 1 ms is shorter than a busy
        // machine's scheduling delay of its transmit thread; 50 ms is about as
        // long as the queue takes to drain at a site's rate, and a bound.
        set(
            "transport/link/tx/queue/congestion_control/drop/wait_before_drop",
            "50000".into(),
        )?;
        let endpoints = |key: &'static str, list: &[String]| {
            serde_json::to_string(list).map_err(|e| BusError::Config {
                key,
                detail: e.to_string(),
            })
        };
        if let Some(ms) = self.lease_ms {
            if !(500..=600_000).contains(&ms) {
                return Err(BusError::Config {
                    key: "lease_ms",
                    detail: format!("must be 500 to 600000, got {ms}"),
                });
            }
            set("transport/link/tx/lease", ms.to_string())?;
            set("transport/link/tx/keep_alive", "4".into())?;
        }
        set("listen/endpoints", endpoints("listen", &self.listen)?)?;
        set("connect/endpoints", endpoints("connect", &self.connect)?)?;
        if let Some(t) = &self.tls {
            let path = |key: &'static str, p: &Path| -> Result<String, BusError> {
                if !p.is_file() {
                    return Err(BusError::Config {
                        key,
                        detail: format!("`{}` is not a readable file", p.display()),
                    });
                }
                serde_json::to_string(&p.display().to_string()).map_err(|e| BusError::Config {
                    key,
                    detail: e.to_string(),
                })
            };
            let ca = path("tls.root_ca", &t.root_ca)?;
            let cert = path("tls.certificate", &t.certificate)?;
            let key = path("tls.private_key", &t.private_key)?;
            set("transport/link/tls/root_ca_certificate", ca)?;
            set("transport/link/tls/listen_certificate", cert.clone())?;
            set("transport/link/tls/listen_private_key", key.clone())?;
            set("transport/link/tls/connect_certificate", cert)?;
            set("transport/link/tls/connect_private_key", key)?;
            set("transport/link/tls/enable_mtls", "true".into())?;
        }
        if let Some(file) = &self.access_control {
            let text = std::fs::read_to_string(file).map_err(|e| BusError::Config {
                key: "access_control",
                detail: format!("{}: {e}", file.display()),
            })?;
            set("access_control", text)?;
        }
        Ok(c)
    }
}

pub async fn open(cfg: &BusConfig) -> Result<Session, BusError> {
    zenoh::open(cfg.to_zenoh()?).await.map_err(|e| BusError::Open {
        listen: cfg.listen.clone(),
        connect: cfg.connect.clone(),
        detail: describe(e),
    })
}

pub fn zenoh_encoding(enc: Encoding) -> zenoh::bytes::Encoding {
    zenoh::bytes::Encoding::from(enc.as_str())
}

/// A telemetry publisher for one key: cached for late joiners, with sample-miss
/// detection and heartbeats for subscribers that recover gaps
/// (`Recovery::FromCache`: the recorder, and the service if configured). Live
/// publishers use `CongestionControl::Drop` (a slow subscriber must not stall a
/// switch); a bulk transfer may `Block`.
pub async fn telemetry_publisher(
    session: &Session,
    key: String,
    enc: Encoding,
    congestion: CongestionControl,
) -> Result<AdvancedPublisher<'static>, BusError> {
    // Declared, the key's route is cached here (see `expect_keys`).
    let key = session.declare_keyexpr(key).await.map_err(zerr)?;
    // The cache answers on Zenoh's receive thread; a reply waiting for room
    // behind the data stalls the link, so it obeys the data's congestion control.
    let replies = RepliesConfig::default().congestion_control(congestion);
    session
        .declare_publisher(key)
        .encoding(zenoh_encoding(enc))
        .congestion_control(congestion)
        .cache(
            CacheConfig::default()
                .max_samples(CACHE_BATCHES)
                .replies_config(replies),
        )
        .sample_miss_detection(MissDetectionConfig::default().heartbeat(HEARTBEAT))
        .publisher_detection()
        .await
        .map_err(zerr)
}

/// Declare keys this node expects to receive on, so that Zenoh caches their
/// routes here: it caches a route only for a key declared in the node routing
/// it, and matches any other message against every subscription (a publisher's
/// declaration counts in its own node only). Dropping a key undeclares it.
pub async fn expect_keys(
    session: &Session,
    keys: impl IntoIterator<Item = String>,
) -> Result<Vec<zenoh::key_expr::KeyExpr<'static>>, BusError> {
    let mut declared = Vec::new();
    for key in keys {
        declared.push(session.declare_keyexpr(key).await.map_err(zerr)?);
    }
    Ok(declared)
}

/// Whether a telemetry subscriber asks publishers' caches for what it missed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Recovery {
    /// On each heartbeat that shows a gap, query the publisher's cache for it.
    FromCache,
    /// A gap stays a gap (counted by whoever consumes the stream).
    #[default]
    Off,
}

/// A subscriber on a telemetry key expression that asks for the publishers'
/// cached history when it joins and, with `Recovery::FromCache`, recovers
/// missed samples from their caches.
pub async fn telemetry_subscriber(
    session: &Session,
    key_expr: &str,
    recovery: Recovery,
) -> Result<AdvancedSubscriber<FifoChannelHandler<Sample>>, BusError> {
    let sub = session
        .declare_subscriber(key_expr.to_string())
        // Zenoh's receive thread, and with it the link, waits while this is
        // full: room for 0.2 s of 1,000 switches in 10-sample batches.
        .with(FifoChannel::new(SUBSCRIBER_QUEUE))
        .history(HistoryConfig::default().detect_late_publishers());
    match recovery {
        Recovery::FromCache => {
            sub.recovery(RecoveryConfig::default().heartbeat())
                .subscriber_detection()
                .await
        }
        Recovery::Off => sub.subscriber_detection().await,
    }
    .map_err(zerr)
}

/// Decode and validate the telemetry batch in a Zenoh sample.
pub fn decode(sample: &Sample) -> Result<TelemetryBatch, ApiError> {
    let enc = Encoding::parse(&sample.encoding().to_string())?;
    let bytes = sample.payload().to_bytes();
    decode_telemetry(&bytes, enc, Some(sample.key_expr().as_str()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_errors_lose_their_source_locations() {
        let raw = "Can not create a new TCP listener bound to tcp/127.0.0.1:7447: Address in use at /root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/zenoh-link-tcp-1.10.2/src/unicast.rs:359. at /root/.cargo/registry/src/x/zenoh-1.10.2/src/net/runtime/orchestrator.rs:1160.";
        assert_eq!(
            describe(raw),
            "Can not create a new TCP listener bound to tcp/127.0.0.1:7447: Address in use"
        );
        assert_eq!(describe("plain, looked at /tmp"), "plain, looked at /tmp");
    }

    #[test]
    fn a_failed_open_says_what_to_check() {
        let e = BusError::Open {
            listen: vec![],
            connect: vec!["tcp/127.0.0.1:7447".into()],
            detail: "timeout".into(),
        };
        assert!(
            e.to_string().contains("is anything listening at tcp/127.0.0.1:7447"),
            "{e}"
        );
        assert!(!e.to_string().contains("[]"), "{e}");
    }

    #[test]
    fn recovery_is_off_unless_asked_and_a_bad_value_is_named() {
        let parse = |json: &str| serde_json::from_str::<BusConfig>(json);
        assert_eq!(parse("{}").expect("defaults").recovery, Recovery::Off);
        let asked = parse(r#"{"recovery": "from_cache"}"#).expect("from_cache");
        assert_eq!(asked.recovery, Recovery::FromCache);
        let err = parse(r#"{"recovery": "sometimes"}"#).expect_err("refused").to_string();
        assert!(err.contains("sometimes") && err.contains("from_cache"), "{err}");
    }
}
