//! Streams twins' state to Rerun, never in the way of ingest: twins hand frames to
//! a bounded queue (`RerunSink` implements `ViewSink`); one thread owns the
//! recording and logs them; a full queue drops and counts. Sinks: an `.rrd` file,
//! a viewer over gRPC, or both.
//!
//! Entity tree, one recording per service:
//!
//! ```text
//! {site}/{switch}/scene/rails/{switch_left,switch_right,stock_left,stock_right}   line strips, m
//! {site}/{switch}/scene/bearer/{n}/{hopper,cam}                                   boxes and points, coloured by health
//! {site}/{switch}/bearer/{n}/{current_a,motor_speed_rad_s,cam_angle_rad}/{measured,model}
//! {site}/{switch}/bearer/{n}/cam_torque_nm/model, temperature_c/{motor,gearhead}
//! {site}/{switch}/bearer/{n}/estimate/{friction,resistance,rail_load}/{value,low,high}   ±1 σ
//! {site}/{switch}/margin_nm/{scenario}                                            after each judged throw
//! {site}/{switch}/log                                                             throws, health, alarms
//! ```
//!
//! Everything is on the `telemetry` timeline (the samples' UTC time).

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use repoint_twin_core::view::{Frame, ViewConfig, ViewEvent, ViewSink};
use rerun::{RecordingStream, RecordingStreamBuilder};

pub mod curves;
pub mod replay;

/// The application every recording is logged under (the viewer keeps a layout per id).
pub const APPLICATION_ID: &str = "repoint-twin";

/// The timeline everything is logged on.
pub const TIMELINE: &str = "telemetry";

#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    #[error("rerun.save `{path}`: {detail}")]
    Save { path: String, detail: String },
    #[error("rerun.connect `{url}`: {detail}")]
    Connect { url: String, detail: String },
    #[error("rerun: {0}")]
    Rerun(String),
}

enum Msg {
    Frame(Box<Frame>),
    Event(ViewEvent),
    Flush(SyncSender<()>),
    Stop,
}

/// A twin: its site and switch.
type TwinKey = (Arc<str>, Arc<str>);

pub struct RerunSink {
    tx: SyncSender<Msg>,
    /// Per twin, the time of the last frame let through, ns; and the budget.
    last_frame: Mutex<std::collections::HashMap<TwinKey, i64>>,
    max_total_hz: f64,
    capacity: usize,
    dropped: AtomicU64,
    queued: Arc<AtomicU64>,
    logged: Arc<AtomicU64>,
    thread: Mutex<Option<JoinHandle<()>>>,
}

impl RerunSink {
    /// Open the recording on the configured sinks and start the logging thread.
    pub fn start(cfg: &ViewConfig) -> Result<Arc<Self>, ViewError> {
        let rec = open(cfg)?;
        let capacity = cfg.queue.max(1);
        let (tx, rx) = sync_channel(capacity);
        let logged = Arc::new(AtomicU64::new(0));
        let queued = Arc::new(AtomicU64::new(0));
        let thread = {
            let (logged, queued) = (logged.clone(), queued.clone());
            std::thread::Builder::new()
                .name("rerun-sink".into())
                .spawn(move || run(rec, rx, &logged, &queued))
                .map_err(|e| ViewError::Rerun(e.to_string()))?
        };
        Ok(Arc::new(Self {
            tx,
            last_frame: Mutex::new(std::collections::HashMap::new()),
            max_total_hz: cfg.max_total_hz.max(0.1),
            capacity,
            dropped: AtomicU64::new(0),
            queued,
            logged,
            thread: Mutex::new(Some(thread)),
        }))
    }

    fn offer(&self, m: Msg) {
        match self.tx.try_send(m) {
            Ok(()) => {
                self.queued.fetch_add(1, Relaxed);
            }
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Relaxed);
            }
        }
    }

    /// Frames and events logged so far.
    pub fn logged(&self) -> u64 {
        self.logged.load(Relaxed)
    }

    /// Frames and events waiting in the queue, and how many it holds.
    pub fn queued(&self) -> usize {
        self.queued.load(Relaxed) as usize
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Log everything queued and flush the sinks.
    pub fn flush(&self) {
        let (tx, rx) = sync_channel(1);
        if self.tx.send(Msg::Flush(tx)).is_ok() {
            let _ = rx.recv_timeout(std::time::Duration::from_secs(10));
        }
    }

    /// Log what is queued, stop the thread and close the recording (an `.rrd`
    /// file gets its footer). Frames offered afterwards are dropped and counted.
    pub fn close(&self) {
        if self.tx.send(Msg::Stop).is_ok()
            && let Some(t) = self.thread.lock().ok().and_then(|mut t| t.take())
        {
            let _ = t.join();
        }
    }
}

impl ViewSink for RerunSink {
    /// Share the frame budget among the twins streaming: each may send one frame
    /// per `twins / max_total_hz` seconds of its telemetry.
    fn wants_frame(&self, site: &Arc<str>, switch: &Arc<str>, t_ns: i64) -> bool {
        let Ok(mut last) = self.last_frame.lock() else {
            return true;
        };
        let twins = last.len().max(1) as f64;
        let interval_ns = (twins / self.max_total_hz * 1e9) as i64;
        match last.get_mut(&(site.clone(), switch.clone())) {
            Some(t) if t_ns - *t < interval_ns && t_ns >= *t => false,
            Some(t) => {
                *t = t_ns;
                true
            }
            None => {
                last.insert((site.clone(), switch.clone()), t_ns);
                true
            }
        }
    }

    fn frame(&self, frame: Frame) {
        self.offer(Msg::Frame(Box::new(frame)));
    }

    fn event(&self, event: ViewEvent) {
        self.offer(Msg::Event(event));
    }

    fn dropped(&self) -> u64 {
        self.dropped.load(Relaxed)
    }
}

/// A recording on the configured sinks (file, viewer, or both).
pub fn open(cfg: &ViewConfig) -> Result<RecordingStream, ViewError> {
    let mut sinks: Vec<Box<dyn rerun::sink::LogSink>> = Vec::new();
    if let Some(path) = &cfg.save {
        let file = rerun::sink::FileSink::new(path).map_err(|e| ViewError::Save {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        sinks.push(Box::new(file));
    }
    if let Some(url) = &cfg.connect {
        let uri = url
            .parse()
            .map_err(|e: rerun::external::re_uri::Error| ViewError::Connect {
                url: url.clone(),
                detail: e.to_string(),
            })?;
        let rerun::external::re_uri::RedapUri::Proxy(proxy) = uri else {
            return Err(ViewError::Connect {
                url: url.clone(),
                detail: "not a viewer proxy address like rerun+http://127.0.0.1:9876/proxy".into(),
            });
        };
        warn_if_no_viewer(url, &proxy);
        sinks.push(Box::new(rerun::sink::GrpcSink::new(proxy)));
    }
    // Many entities with a row each per frame: batch them for half a second, so
    // each chunk holds many rows (the default, a few ms, made one-row chunks and
    // cost ingest its cores).
    let batching = rerun::log::ChunkBatcherConfig {
        flush_tick: std::time::Duration::from_millis(500),
        flush_num_bytes: 32 << 20,
        flush_num_rows: u64::MAX,
        ..rerun::log::ChunkBatcherConfig::DEFAULT
    };
    RecordingStreamBuilder::new(APPLICATION_ID)
        .batcher_config(batching)
        .set_sinks(sinks)
        .map_err(|e| ViewError::Rerun(e.to_string()))
}

/// A viewer that is not listening is a warning: the gRPC sink keeps retrying, and
/// frames queue and then drop (counted) until one listens.
fn warn_if_no_viewer(url: &str, proxy: &rerun::external::re_uri::ProxyUri) {
    let origin = &proxy.origin;
    let addr = format!("{}:{}", origin.host, origin.port);
    let reachable = std::net::ToSocketAddrs::to_socket_addrs(&addr)
        .ok()
        .and_then(|mut a| a.next())
        .is_some_and(|a| std::net::TcpStream::connect_timeout(&a, std::time::Duration::from_millis(300)).is_ok());
    if !reachable {
        tracing::warn!("no Rerun viewer listening at {url}; frames for it are dropped (and counted) until one is");
    }
}

fn run(rec: RecordingStream, rx: Receiver<Msg>, logged: &AtomicU64, queued: &AtomicU64) {
    while let Ok(m) = rx.recv() {
        match m {
            Msg::Frame(f) => {
                queued.fetch_sub(1, Relaxed);
                log_frame(&rec, &f);
            }
            Msg::Event(e) => {
                queued.fetch_sub(1, Relaxed);
                log_event(&rec, &e);
            }
            Msg::Flush(done) => {
                let _ = rec.flush_blocking();
                let _ = done.send(());
                continue;
            }
            Msg::Stop => break,
        }
        logged.fetch_add(1, Relaxed);
    }
    let _ = rec.flush_blocking();
    drop(rec); // closes the sinks: the file's footer is written
}

const OK: [u8; 3] = [40, 170, 60];
const DEGRADED: [u8; 3] = [235, 160, 0];
const FAULT: [u8; 3] = [220, 40, 40];
const IDLE: [u8; 3] = [120, 120, 120];
const RAIL: [u8; 3] = [170, 170, 180];

fn colour(status: repoint_estimator::Status, working: bool) -> [u8; 3] {
    match (working, status) {
        (false, _) => IDLE,
        (_, repoint_estimator::Status::Ok) => OK,
        (_, repoint_estimator::Status::Degraded) => DEGRADED,
        (_, repoint_estimator::Status::Fault) => FAULT,
    }
}

fn scalar(rec: &RecordingStream, path: String, v: f64) {
    if v.is_finite() {
        let _ = rec.log(path, &rerun::Scalars::single(v));
    }
}

/// The scene is x along the track from the heel, y across it (towards the reverse
/// side), z up; rails at half the gauge either side of the centre line.
fn log_frame(rec: &RecordingStream, f: &Frame) {
    rec.set_timestamp_nanos_since_epoch(TIMELINE, f.t_ns);
    let root = format!("{}/{}", f.site, f.switch);
    let g = f.gauge_m / 2.0;
    let point = |x: f64, y: f64, z: f64| [x as f32, y as f32, z as f32];
    let n = f.rail_x_m.len();
    // In normal the left switch rail lies against its stock rail and the right one
    // stands open by the full throw; the rails move together by the lateral shape.
    let left: Vec<[f32; 3]> = (0..n)
        .map(|i| point(f.rail_x_m[i], -g + f.rail_lateral_m[i], f.rail_vertical_m[i]))
        .collect();
    let right: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            point(
                f.rail_x_m[i],
                g - f.reverse_lateral_m[i] + f.rail_lateral_m[i],
                f.rail_vertical_m[i],
            )
        })
        .collect();
    let _ = rec.log(
        format!("{root}/scene/rails/switch"),
        &rerun::LineStrips3D::new([left, right])
            .with_colors([colour(f.status, true), colour(f.status, true)])
            .with_radii([0.02f32, 0.02]),
    );
    let length = f.rail_x_m.last().copied().unwrap_or(0.0);
    let _ = rec.log(
        format!("{root}/scene/rails/stock"),
        &rerun::LineStrips3D::new([
            [point(-2.0, -g - 0.07, 0.0), point(length + 2.0, -g - 0.07, 0.0)],
            [point(-2.0, g + 0.07, 0.0), point(length + 2.0, g + 0.07, 0.0)],
        ])
        .with_colors([RAIL, RAIL])
        .with_radii([0.02f32, 0.02]),
    );
    for b in &f.bearers {
        let p = format!("{root}/scene/bearer/{}", b.bearer);
        let c = colour(b.status, b.working);
        // The hopper under the left switch rail, lifted and carried across by the cam.
        let centre = point(b.x_m, -g + b.hopper_lateral_m, -0.2 + b.hopper_vertical_m);
        let _ = rec.log(
            format!("{p}/hopper"),
            &rerun::Boxes3D::from_centers_and_half_sizes([centre], [[0.12f32, 0.25, 0.04]])
                .with_colors([c])
                .with_labels([format!("bearer {}", b.bearer)]),
        );
        let _ = rec.log(
            format!("{p}/cam"),
            &rerun::Points3D::new([point(b.x_m, -g, -0.2)])
                .with_colors([c])
                .with_radii([0.03f32]),
        );
        let s = format!("{root}/bearer/{}", b.bearer);
        if let Some(m) = &b.measured {
            scalar(rec, format!("{s}/current_a/measured"), f64::from(m.current_a));
            scalar(
                rec,
                format!("{s}/motor_speed_rad_s/measured"),
                f64::from(m.motor_speed_rad_s),
            );
            scalar(rec, format!("{s}/cam_angle_rad/measured"), f64::from(m.cam_angle_rad));
            scalar(
                rec,
                format!("{s}/temperature_c/motor"),
                f64::from(m.motor_temperature_c),
            );
            scalar(
                rec,
                format!("{s}/temperature_c/gearhead"),
                f64::from(m.gearhead_temperature_c),
            );
        }
        scalar(rec, format!("{s}/current_a/model"), b.model_current_a);
        scalar(rec, format!("{s}/motor_speed_rad_s/model"), b.model_motor_speed_rad_s);
        scalar(rec, format!("{s}/cam_angle_rad/model"), b.model_cam_angle_rad);
        scalar(rec, format!("{s}/cam_torque_nm/model"), b.model_cam_torque_nm);
        let e = &b.estimates;
        for (name, v, sigma) in [
            ("friction", e.friction_factor, e.friction_factor_sigma),
            ("resistance", e.resistance_factor, e.resistance_factor_sigma),
            ("rail_load", e.load_factor, e.load_factor_sigma),
        ] {
            scalar(rec, format!("{s}/estimate/{name}/value"), v);
            scalar(rec, format!("{s}/estimate/{name}/low"), v - sigma);
            scalar(rec, format!("{s}/estimate/{name}/high"), v + sigma);
        }
    }
}

fn log_event(rec: &RecordingStream, e: &ViewEvent) {
    match e {
        ViewEvent::Log {
            site,
            switch,
            t_ns,
            level,
            text,
        } => {
            rec.set_timestamp_nanos_since_epoch(TIMELINE, *t_ns);
            let _ = rec.log(
                format!("{site}/{switch}/log"),
                &rerun::TextLog::new(text.as_str()).with_level(*level),
            );
        }
        ViewEvent::Margins {
            site,
            switch,
            t_ns,
            scenarios,
        } => {
            rec.set_timestamp_nanos_since_epoch(TIMELINE, *t_ns);
            for (name, v) in scenarios {
                scalar(rec, format!("{site}/{switch}/margin_nm/{}", name.replace(' ', "_")), *v);
            }
        }
    }
}
