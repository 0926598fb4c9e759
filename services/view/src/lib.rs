//! Streams twins' state to Rerun, never in the way of ingest: twins hand frames to
//! a bounded queue (`RerunSink` implements `ViewSink`); one thread owns the
//! recording and logs them; a full queue drops and counts. Sinks: an `.rrd` file,
//! a viewer over gRPC, or both.
//!
//! Entity tree, one recording per service (series with several lines are one
//! entity of several instances, named and coloured once as static data):
//!
//! ```text
//! {site}/{switch}                                        placement in the fleet view (static)
//! {site}/{switch}/scene/rails/{switch,stock}             line strips, m (displacements exaggerated)
//! {site}/{switch}/scene/{hoppers,cams,name}              boxes and points, coloured by health
//! {site}/{switch}/bearer/{n}/{current_a,motor_speed_rad_s,cam_angle_rad}   [measured, model]
//! {site}/{switch}/bearer/{n}/cam_torque_nm               [model]
//! {site}/{switch}/bearer/{n}/temperature_c               [motor, gearhead]
//! {site}/{switch}/bearer/{n}/estimate/{friction,resistance,rail_load}      [estimate, -1 σ, +1 σ]
//! {site}/{switch}/margin_nm                              [one per failure scenario], after each judged throw
//! {site}/{switch}/n_minus_1_margin_nm                    the least of the N-1 scenarios
//! {site}/{switch}/toe_gap_mm                             [one per failure scenario, and the set-route limit]
//! {site}/{switch}/log                                    throws, health, alarms
//! ```
//!
//! The layout (`blueprint`) is sent at start and again when a switch is first
//! heard. Everything is on the `telemetry` timeline (the samples' UTC time).

use repoint_api::{SiteId, SwitchId};
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use re_sdk::{RecordingStream, RecordingStreamBuilder};
use repoint_twin_core::view::{BearerFrame, Frame, ViewConfig, ViewEvent, ViewSink};

pub mod blueprint;
pub mod curves;
mod link;
pub mod replay;

/// The application every recording is logged under (the viewer keeps a layout per id).
pub const APPLICATION_ID: &str = "repoint-twin";

/// The timeline everything is logged on.
pub const TIMELINE: &str = "telemetry";

/// The longest a flush or a shutdown waits for a viewer to take what was sent
/// (a file is written at once; a viewer that is slow or gone loses the rest).
pub const FLUSH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);

/// How long the recording gathers rows before sending a chunk: each chunk then
/// holds some 50 frames of an entity, so the file is mostly data, at the cost of
/// a viewer seeing frames up to this late.
pub const BATCH_TICK: std::time::Duration = std::time::Duration::from_secs(2);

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
type TwinKey = (SiteId, SwitchId);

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
                .spawn({
                    let cfg = cfg.clone();
                    move || run(rec, rx, &logged, &queued, cfg)
                })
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

    /// Log everything queued and flush the sinks (waiting at most [`FLUSH_TIMEOUT`] on a viewer).
    pub fn flush(&self) {
        let (tx, rx) = sync_channel(1);
        if self.tx.send(Msg::Flush(tx)).is_ok() {
            let _ = rx.recv_timeout(FLUSH_TIMEOUT + std::time::Duration::from_secs(1));
        }
    }

    /// Log what is queued, stop the thread and close the recording (an `.rrd`
    /// file gets its footer). Frames offered afterwards are dropped and counted.
    /// Bounded: a viewer that is slow or gone gets [`FLUSH_TIMEOUT`] to take what
    /// was sent, and the rest of shutdown never waits on it.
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
    fn wants_frame(&self, site: &SiteId, switch: &SwitchId, t_ns: i64) -> bool {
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
    let mut sinks: Vec<Box<dyn re_sdk::sink::LogSink>> = Vec::new();
    if let Some(path) = &cfg.save {
        let file = re_sdk::sink::FileSink::new(path).map_err(|e| ViewError::Save {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        sinks.push(Box::new(file));
    }
    if let Some(url) = &cfg.connect {
        let uri = url
            .parse()
            .map_err(|e: re_sdk::external::re_uri::Error| ViewError::Connect {
                url: url.clone(),
                detail: e.to_string(),
            })?;
        let re_sdk::external::re_uri::RedapUri::Proxy(proxy) = uri else {
            return Err(ViewError::Connect {
                url: url.clone(),
                detail: "not a viewer proxy address like rerun+http://127.0.0.1:9876/proxy".into(),
            });
        };
        warn_if_no_viewer(url, &proxy);
        sinks.push(Box::new(link::ViewerLink::new(proxy)));
    }
    // Many entities with a row each per frame: batch them, so each chunk holds
    // many rows (the default, a few ms, made one-row chunks and cost ingest its
    // cores; 500 ms made chunks of 12 rows, half of the file schema).
    let batching = re_sdk::log::ChunkBatcherConfig {
        flush_tick: BATCH_TICK,
        flush_num_bytes: 32 << 20,
        flush_num_rows: u64::MAX,
        ..re_sdk::log::ChunkBatcherConfig::DEFAULT
    };
    RecordingStreamBuilder::new(APPLICATION_ID)
        .batcher_config(batching)
        .set_sinks(sinks)
        .map_err(|e| ViewError::Rerun(e.to_string()))
}

/// A viewer that is not listening is a warning: the gRPC sink keeps retrying, and
/// frames queue and then drop (counted) until one listens.
fn warn_if_no_viewer(url: &str, proxy: &re_sdk::external::re_uri::ProxyUri) {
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

fn run(rec: RecordingStream, rx: Receiver<Msg>, logged: &AtomicU64, queued: &AtomicU64, cfg: ViewConfig) {
    let mut scene = Scene::new(rec, cfg.exaggeration, cfg.focus);
    while let Ok(m) = rx.recv() {
        match m {
            Msg::Frame(f) => {
                queued.fetch_sub(1, Relaxed);
                scene.frame(&f);
            }
            Msg::Event(e) => {
                queued.fetch_sub(1, Relaxed);
                scene.event(&e);
            }
            Msg::Flush(done) => {
                let _ = scene.rec.flush_with_timeout(FLUSH_TIMEOUT);
                let _ = done.send(());
                continue;
            }
            Msg::Stop => break,
        }
        logged.fetch_add(1, Relaxed);
    }
    if let Err(e) = scene.rec.flush_with_timeout(FLUSH_TIMEOUT) {
        tracing::warn!("rerun: not everything reached the viewer within {FLUSH_TIMEOUT:?}: {e}");
    }
    drop(scene); // closes the sinks: the file's footer is written, a viewer link let go
}

const OK: [u8; 3] = [40, 170, 60];
const DEGRADED: [u8; 3] = [235, 160, 0];
const FAULT: [u8; 3] = [220, 40, 40];
const IDLE: [u8; 3] = [120, 120, 120];
const RAIL: [u8; 3] = [170, 170, 180];

/// Fixed colours of the series (a maintainer learns them once).
mod colours {
    pub const MEASURED: [u8; 4] = [31, 119, 180, 255];
    pub const MODEL: [u8; 4] = [255, 127, 14, 255];
    pub const MOTOR: [u8; 4] = [214, 39, 40, 255];
    pub const GEARHEAD: [u8; 4] = [148, 103, 189, 255];
    pub const ESTIMATE: [u8; 4] = [44, 160, 44, 255];
    pub const SIGMA: [u8; 4] = [150, 220, 150, 140];
    /// A limit drawn beside the series it bounds.
    pub const LIMIT: [u8; 4] = [90, 90, 90, 200];
    /// Margins and switches, in order.
    pub const PALETTE: [[u8; 4]; 8] = [
        [200, 200, 200, 255],
        [31, 119, 180, 255],
        [255, 127, 14, 255],
        [44, 160, 44, 255],
        [214, 39, 40, 255],
        [148, 103, 189, 255],
        [140, 86, 75, 255],
        [227, 119, 194, 255],
    ];
}

fn colour(status: repoint_estimator::Status, working: bool) -> [u8; 3] {
    match (working, status) {
        (false, _) => IDLE,
        (_, repoint_estimator::Status::Ok) => OK,
        (_, repoint_estimator::Status::Degraded) => DEGRADED,
        (_, repoint_estimator::Status::Fault) => FAULT,
    }
}

/// An estimate whose σ is this large (as a factor) has no support: not drawn.
const UNSUPPORTED_SIGMA: f64 = 1.0;

/// Across the track between switches in the fleet view, m.
pub(crate) const FLEET_SPACING_M: f32 = 4.0;

/// What the logging thread knows of the recording: the switches laid out so
/// far and the series already named and coloured (static data, logged once).
struct Scene {
    rec: RecordingStream,
    exaggeration: f64,
    focus: Option<String>,
    switches: Vec<blueprint::SwitchLayout>,
    styled: std::collections::HashSet<String>,
}

impl Scene {
    fn new(rec: RecordingStream, exaggeration: f64, focus: Option<String>) -> Self {
        // The fleet view before any switch is heard, so a viewer never guesses.
        if let Err(e) = blueprint::send(&rec, &[], None) {
            tracing::warn!("rerun: blueprint not sent: {e}");
        }
        Self {
            rec,
            exaggeration,
            focus,
            switches: Vec::new(),
            styled: Default::default(),
        }
    }

    /// Name and colour a series once (static: it holds for the whole recording).
    fn style(&mut self, path: &str, names: &[&str], colours: &[[u8; 4]], widths: &[f32]) {
        if self.styled.contains(path) {
            return;
        }
        self.styled.insert(path.to_string());
        let colours: Vec<re_sdk_types::components::Color> = colours
            .iter()
            .map(|c| re_sdk_types::components::Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3]))
            .collect();
        let _ = self.rec.log_static(
            path,
            &re_sdk_types::archetypes::SeriesLines::new()
                .with_names(names.iter().copied())
                .with_colors(colours)
                .with_widths(widths.iter().copied()),
        );
    }

    fn scalars(&self, path: &str, values: &[f64]) {
        // NaN leaves a gap (a sample not measured), never a made-up value.
        let v: Vec<f64> = values
            .iter()
            .map(|v| if v.is_finite() { *v } else { f64::NAN })
            .collect();
        let _ = self.rec.log(path, &re_sdk_types::archetypes::Scalars::new(v));
    }

    /// A switch heard for the first time: its place in the fleet view, what
    /// does not move, and a layout that includes it.
    fn add_switch(&mut self, f: &Frame) {
        let xs = f.bearers.iter().map(|b| b.x_m);
        let span = (
            xs.clone().fold(f64::INFINITY, f64::min),
            xs.fold(f64::NEG_INFINITY, f64::max),
        );
        let layout = blueprint::SwitchLayout {
            site: f.site.to_string(),
            switch: f.switch.to_string(),
            bearers: f.bearers.iter().map(|b| b.bearer.get()).collect(),
            bearer_span_m: if span.0.is_finite() { span } else { (0.0, 0.0) },
            gauge_m: f.gauge_m,
            exaggeration: self.exaggeration,
        };
        let root = layout.root();
        let index = self.switches.len();
        let _ = self.rec.log_static(
            root.as_str(),
            &re_sdk_types::archetypes::Transform3D::from_translation([0.0, index as f32 * FLEET_SPACING_M, 0.0]),
        );
        let _ = self.rec.log_static(
            format!("{root}/scene"),
            &re_sdk_types::archetypes::ViewCoordinates::RIGHT_HAND_Z_UP(),
        );
        let g = (f.gauge_m / 2.0) as f32;
        let length = f.rail_x_m.last().copied().unwrap_or(0.0) as f32;
        let _ = self.rec.log_static(
            format!("{root}/scene/rails/stock"),
            &re_sdk_types::archetypes::LineStrips3D::new([
                [[-2.0, -g - 0.07, 0.0], [length + 2.0, -g - 0.07, 0.0]],
                [[-2.0, g + 0.07, 0.0], [length + 2.0, g + 0.07, 0.0]],
            ])
            .with_colors([RAIL, RAIL])
            .with_radii([0.02f32, 0.02]),
        );
        let _ = self.rec.log_static(
            format!("{root}/scene/name"),
            &re_sdk_types::archetypes::Points3D::new([[-2.5f32, 0.0, 0.3]])
                .with_radii([0.05f32])
                .with_labels([root.clone()])
                .with_show_labels(true),
        );
        self.switches.push(layout);
        if let Err(e) = blueprint::send(&self.rec, &self.switches, self.focus.as_deref()) {
            tracing::warn!("rerun: blueprint not sent: {e}");
        }
    }

    /// The scene is x along the track from the heel, y across it (towards the
    /// reverse side), z up; rails at half the gauge either side of the centre
    /// line. Displacements are drawn `exaggeration` times their size.
    fn frame(&mut self, f: &Frame) {
        let root = format!("{}/{}", f.site, f.switch);
        if !self.switches.iter().any(|s| s.site == *f.site && s.switch == *f.switch) {
            self.add_switch(f);
        }
        self.rec.set_timestamp_nanos_since_epoch(TIMELINE, f.t_ns);
        let k = self.exaggeration;
        let g = f.gauge_m / 2.0;
        let point = |x: f64, y: f64, z: f64| [x as f32, y as f32, z as f32];
        let n = f.rail_x_m.len();
        // In normal the left switch rail lies against its stock rail and the right one
        // stands open by the full throw; the rails move together by the lateral shape.
        let left: Vec<[f32; 3]> = (0..n)
            .map(|i| point(f.rail_x_m[i], -g + k * f.rail_lateral_m[i], k * f.rail_vertical_m[i]))
            .collect();
        let right: Vec<[f32; 3]> = (0..n)
            .map(|i| {
                point(
                    f.rail_x_m[i],
                    g - k * (f.reverse_lateral_m[i] - f.rail_lateral_m[i]),
                    k * f.rail_vertical_m[i],
                )
            })
            .collect();
        let _ = self.rec.log(
            format!("{root}/scene/rails/switch"),
            &re_sdk_types::archetypes::LineStrips3D::new([left, right])
                .with_colors([colour(f.status, true), colour(f.status, true)])
                .with_radii([0.02f32, 0.02]),
        );
        let (mut centres, mut cams, mut colours) = (Vec::new(), Vec::new(), Vec::new());
        for b in &f.bearers {
            // The hopper under the left switch rail, lifted and carried across by the cam.
            centres.push(point(
                b.x_m,
                -g + k * b.hopper_lateral_m,
                -0.2 + k * b.hopper_vertical_m,
            ));
            cams.push(point(b.x_m, -g, -0.2));
            colours.push(colour(b.status, b.working));
        }
        let _ = self.rec.log(
            format!("{root}/scene/hoppers"),
            &re_sdk_types::archetypes::Boxes3D::from_centers_and_half_sizes(centres, [[0.12f32, 0.25, 0.04]])
                .with_colors(colours.clone())
                .with_labels(f.bearers.iter().map(|b| format!("bearer {}", b.bearer))),
        );
        let _ = self.rec.log(
            format!("{root}/scene/cams"),
            &re_sdk_types::archetypes::Points3D::new(cams)
                .with_colors(colours)
                .with_radii([0.03f32]),
        );
        for b in &f.bearers {
            self.bearer(&root, b);
        }
    }

    fn bearer(&mut self, root: &str, b: &BearerFrame) {
        use colours::*;
        let s = format!("{root}/bearer/{}", b.bearer);
        let m = b.measured.as_ref();
        let measured = |v: fn(&repoint_api::Sample) -> f32| m.map_or(f64::NAN, |m| f64::from(v(m)));
        // The model under, wide; the measurement over it, thin (it is the noisier).
        let pair = [MODEL, MEASURED];
        let series: [(&str, [f64; 2]); 3] = [
            ("current_a", [b.model_current_a, measured(|m| m.current_a)]),
            (
                "motor_speed_rad_s",
                [b.model_motor_speed_rad_s, measured(|m| m.motor_speed_rad_s)],
            ),
            ("cam_angle_rad", [b.model_cam_angle_rad, measured(|m| m.cam_angle_rad)]),
        ];
        for (leaf, values) in series {
            let path = format!("{s}/{leaf}");
            self.style(&path, &["model", "measured"], &pair, &[3.0, 1.0]);
            self.scalars(&path, &values);
        }
        let path = format!("{s}/cam_torque_nm");
        self.style(&path, &["model"], &[MODEL], &[1.5]);
        self.scalars(&path, &[b.model_cam_torque_nm]);
        if m.is_some() {
            let path = format!("{s}/temperature_c");
            self.style(&path, &["motor", "gearhead"], &[MOTOR, GEARHEAD], &[1.5, 1.5]);
            self.scalars(
                &path,
                &[
                    measured(|m| m.motor_temperature_c),
                    measured(|m| m.gearhead_temperature_c),
                ],
            );
        }
        let e = &b.estimates;
        for (name, v, sigma) in [
            ("friction", e.friction_factor, e.friction_factor_sigma),
            ("resistance", e.resistance_factor, e.resistance_factor_sigma),
            ("rail_load", e.load_factor, e.load_factor_sigma),
        ] {
            // An estimate with no support is not drawn as if it were one.
            if !(v.is_finite() && sigma.is_finite() && sigma < UNSUPPORTED_SIGMA) {
                continue;
            }
            let path = format!("{s}/estimate/{name}");
            self.style(
                &path,
                &["estimate", "-1 σ", "+1 σ"],
                &[ESTIMATE, SIGMA, SIGMA],
                &[2.0, 1.0, 1.0],
            );
            self.scalars(&path, &[v, v - sigma, v + sigma]);
        }
    }

    fn event(&mut self, e: &ViewEvent) {
        match e {
            ViewEvent::Log {
                site,
                switch,
                t_ns,
                level,
                text,
            } => {
                self.rec.set_timestamp_nanos_since_epoch(TIMELINE, *t_ns);
                // Named in the text too: the fleet's log shows every switch's lines.
                let _ = self.rec.log(
                    format!("{site}/{switch}/log"),
                    &re_sdk_types::archetypes::TextLog::new(format!("{switch}: {text}")).with_level(*level),
                );
            }
            ViewEvent::Margins {
                site,
                switch,
                t_ns,
                scenarios,
            } => {
                let root = format!("{site}/{switch}");
                self.rec.set_timestamp_nanos_since_epoch(TIMELINE, *t_ns);
                let path = format!("{root}/margin_nm");
                let names: Vec<&str> = scenarios.iter().map(|s| s.name.as_str()).collect();
                let palette: Vec<[u8; 4]> = (0..names.len())
                    .map(|i| colours::PALETTE[i % colours::PALETTE.len()])
                    .collect();
                self.style(&path, &names, &palette, &vec![1.5; names.len()]);
                self.scalars(&path, &scenarios.iter().map(|s| s.min_margin_nm).collect::<Vec<_>>());
                // Whether each scenario still sets the route: the toe against its limit.
                let path = format!("{root}/toe_gap_mm");
                let limit = "set-route limit";
                let (mut names, mut palette) = (names, palette);
                names.push(limit);
                palette.push(colours::LIMIT);
                let mut widths = vec![1.5; names.len()];
                widths[names.len() - 1] = 1.0;
                self.style(&path, &names, &palette, &widths);
                let mut gaps: Vec<f64> = scenarios.iter().map(|s| 1e3 * s.toe_gap_m).collect();
                gaps.push(1e3 * repoint_plant::switch::TOE_GAP_TOLERANCE_M);
                self.scalars(&path, &gaps);
                let all = scenarios.iter().map(|s| s.bearers_working).max().unwrap_or(0);
                let n_minus_1 = scenarios
                    .iter()
                    .filter(|s| s.bearers_working + 1 == all)
                    .map(|s| s.min_margin_nm)
                    .fold(f64::INFINITY, f64::min);
                if n_minus_1.is_finite() {
                    let path = format!("{root}/n_minus_1_margin_nm");
                    let index = self
                        .switches
                        .iter()
                        .position(|s| s.site == **site && s.switch == **switch)
                        .unwrap_or(0);
                    let c = colours::PALETTE[index % colours::PALETTE.len()];
                    self.style(&path, &[root.as_str()], &[c], &[2.0]);
                    self.scalars(&path, &[n_minus_1]);
                }
            }
        }
    }
}
