//! One switch's twin, with no I/O: the service, the Rerun replay and `repoint
//! evaluate` all run this.
//!
//! ```text
//! batches --> Sequencer: every bearer on one time grid; gaps explicit, late samples apart
//!   --> Synchroniser: model stepped on the measured voltages, estimator, state corrections
//!   --> ThrowDetector: throws as the data shows them (locked, short, reversed, no motion, unseen)
//!   --> HealthTracker: each ended throw judged against the baseline; live evidence
//! ```

// Every bearer a switch can have has a number in the contract.
const _: () = assert!(repoint_plant::switch::MAX_BEARERS == repoint_api::ids::MAX_BEARERS as usize);

pub mod calibration;
pub mod curves;
pub mod margins;
pub mod recorder;
pub mod records;
pub mod sequencer;
pub mod sync;
pub mod throws;
pub mod tracker;
pub mod view;

use repoint_api::SwitchRef;
use repoint_api::{BearerNumber, SiteId, SwitchId};
use std::sync::Arc;

use repoint_api::{DriveStatus, Event, EventMessage, Position, Sample, TelemetryBatch};
use repoint_estimator::health::HealthParams;
use repoint_estimator::{Estimates, EstimatorParams, EstimatorSnapshot, Health, Monitor};
use repoint_plant::sim::SimSnapshot;
use repoint_plant::{LeftFresh, LockState, Switch};
use serde::{Deserialize, Serialize};

pub use recorder::{RecordParams, Recorder};
pub use records::{Channel, ModelValues, Stat, Summary, TelemetryRow, ThrowBearer, ThrowRecord, ThrowRecording};
pub use sequencer::{Released, Sequencer, SequencerParams};
use sync::Synchroniser;
use throws::{Commanded, Ended, ModelAt, ThrowDetector, Transitions};
use tracker::HealthTracker;
use view::{BearerFrame, Frame, ViewConfig, ViewEvent, ViewSink};

/// Track gauge drawn in the viewer, m (standard gauge; the model itself lumps the
/// two switch rails into one beam and needs no gauge).
const VIEW_GAUGE_M: f64 = 1.435;

/// What a twin is configured with (from the service's configuration, always:
/// a checkpoint keeps what was learnt, never the settings).
#[derive(Debug, Clone, PartialEq)]
pub struct TwinConfig {
    pub sample_rate_hz: f64,
    pub estimator: EstimatorParams,
    pub health: HealthParams,
    pub sequencer: SequencerParams,
    pub record: RecordParams,
}

impl Default for TwinConfig {
    fn default() -> Self {
        Self {
            sample_rate_hz: 1000.0,
            estimator: EstimatorParams::default(),
            health: HealthParams::default(),
            sequencer: SequencerParams::default(),
            record: RecordParams::default(),
        }
    }
}

/// A twin's view: its sink and the decimation to the viewing rate.
struct View {
    sink: Arc<dyn ViewSink>,
    every_steps: u64,
    rail_x_m: Vec<f64>,
    reverse_lateral_m: Vec<f64>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default)]
pub struct BearerQuality {
    /// Samples taken (stepped or stored late).
    pub samples: u64,
    /// Instants the model stepped without this bearer's sample (lost, dropped,
    /// sensor out, or later than the reorder window).
    pub missing: u64,
    /// Samples that arrived twice.
    pub duplicates: u64,
    /// Samples that came after their instant was stepped: stored, not stepped.
    pub late: u64,
    /// Times the publisher started its sequence numbers again (a restart).
    pub restarts: u64,
    /// Times the bearer's clock jumped: a step mid-motion (10 periods or more)
    /// with the stream going on where its sequence numbers put it, which the grid
    /// followed (counted on the bearer that showed it); or any other jump back of
    /// `clock_jump_s` or more, the time grid starting again.
    pub clock_jumps: u64,
    pub last_seq: Option<u64>,
    pub last_t_ns: Option<i64>,
    /// The instants of about the last `RECENT_WINDOW_S` (since the twin started,
    /// if less): what health judges, so an outage is forgotten once it is that
    /// far behind, where the lifetime counts above keep it for good.
    pub recent: RecentQuality,
}

/// How far back `BearerQuality::recent` looks, s: long enough that a lossy link
/// shows in it for good, short enough that an outage over is forgotten within
/// minutes. An assumption of this model; no standard gives one.
pub const RECENT_WINDOW_S: f64 = 600.0;

/// A bearer's released instants over the recent window (`RECENT_WINDOW_S`),
/// counted in buckets of released slots (`sequencer::RecentWindow`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default)]
pub struct RecentQuality {
    /// Instants stepped with this bearer's sample.
    pub stepped: u64,
    /// Instants without it (stepped or skipped).
    pub missing: u64,
    /// The time the two cover, s.
    pub span_s: f64,
}

impl RecentQuality {
    /// The share of the window's instants without the sample, once the window
    /// covers at least `min_span_s` (a twin's first seconds are no support).
    pub fn missing_share(&self, min_span_s: f64) -> Option<f64> {
        (self.span_s >= min_span_s && self.span_s > 0.0)
            .then(|| self.missing as f64 / (self.stepped + self.missing) as f64)
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Residuals {
    /// RMS over about the last second of model minus measured.
    pub current_a: f64,
    pub motor_speed_rad_s: f64,
    pub cam_angle_rad: f64,
}

/// What the switch itself reports in its events.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct Reported {
    /// The last detection: time, position, locked.
    detection: Option<(i64, Position, bool)>,
    /// Bearers whose drive the switch reported tripped.
    tripped: Vec<bool>,
}

/// What a checkpoint holds: what the twin has learnt and where its model stands.
/// Settings are not in it; they come from the configuration on every start.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub sim: SimSnapshot,
    pub quality: Vec<BearerQuality>,
    /// The buckets `quality`'s recent counts are summed from (none before they were).
    #[serde(default)]
    pub recent: Option<sequencer::RecentWindow>,
    pub residual_ms: Vec<[f64; 3]>,
    pub throws: u64,
    last: Vec<Option<Sample>>,
    #[serde(default)]
    reported: Reported,
    #[serde(default)]
    estimator: Option<EstimatorSnapshot>,
    #[serde(default)]
    monitor: Option<Monitor>,
    #[serde(default)]
    estimates_since_ns: Option<i64>,
    #[serde(default)]
    steps: u64,
    #[serde(default)]
    steps_at_rest: u64,
    #[serde(default)]
    steps_outside_validity: u64,
    #[serde(default)]
    grid_phase_ns: Option<i64>,
    /// The last instant the model stepped, ns: what comes again is not new.
    #[serde(default)]
    stepped_until_ns: Option<i64>,
    /// The definition of the switch it was learnt against (`None`: an older
    /// checkpoint, taken as the current one's).
    #[serde(default)]
    definition: Option<repoint_plant::SwitchParams>,
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct BearerStatus {
    #[schema(value_type = u8)]
    pub bearer: BearerNumber,
    /// In the model's working set: its drive reports no trip and the health does
    /// not presume it off (unless that would leave none: the model keeps its set).
    pub working: bool,
    pub quality: BearerQuality,
    pub residuals: Residuals,
    pub measured_current_a: Option<f32>,
    pub model_current_a: f64,
    pub measured_cam_angle_rad: Option<f32>,
    pub model_cam_angle_rad: f64,
    pub model_cam_torque_nm: f64,
    pub motor_temperature_c: Option<f32>,
    pub supply_voltage_v: Option<f32>,
    #[schema(value_type = Option<String>)]
    pub drive_status: Option<DriveStatus>,
    /// The estimator's condition estimates with their standard deviations.
    #[schema(value_type = Object)]
    pub estimates: Estimates,
    /// How far those estimates moved from throw to throw about their trend over
    /// the recent judged throws (`Monitor::scatter`: none before four clean
    /// ones): what one throw's estimate is worth, which can be several times
    /// the filter's σ.
    #[schema(value_type = Option<Object>)]
    pub estimate_scatter: Option<repoint_plant::margins::FoundSigma>,
    /// Mean NIS of the model-state corrections: current, speed, cam angle.
    pub state_nis: [f64; 3],
}

/// A twin's state as REST shows it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct TwinStatus {
    #[schema(value_type = String)]
    pub site: SiteId,
    #[schema(value_type = String)]
    pub switch: SwitchId,
    /// Model position: `normal`, `reverse` or `moving`.
    #[schema(value_type = String)]
    pub position: LockState,
    pub in_throw: bool,
    pub throws: u64,
    pub steps: u64,
    /// Of `steps`, those at rest: the model held still, not stepped.
    pub steps_at_rest: u64,
    /// Of `steps`, those where the model's step left its validity (a state that
    /// stopped being finite, the groove floors not settling, the rail's coupling
    /// not agreeing): the estimator learnt nothing from them and their rows carry
    /// no model.
    pub steps_outside_validity: u64,
    pub last_sample_t_ns: Option<i64>,
    /// When the service last received telemetry for this twin, by its own clock,
    /// and the switch's clock against it (`None` offline and until telemetry comes).
    pub received: Option<Received>,
    /// Detection as the switch last reported it (events): position and locked.
    #[schema(value_type = Option<String>)]
    pub reported_position: Option<Position>,
    pub reported_locked: Option<bool>,
    /// Health from the estimates against the switch's baseline.
    #[schema(value_type = Object)]
    pub health: Health,
    /// When the last judged throw started, ns: the telemetry window the health
    /// and live margins rest on runs from there to `last_sample_t_ns`.
    pub estimates_since_ns: Option<i64>,
    pub bearers: Vec<BearerStatus>,
    /// What the baseline found the switch to be against its definition (empty
    /// until it is learnt).
    pub calibration: Vec<calibration::CalibrationValue>,
}

/// Telemetry as the service received it, by the service's clock.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Received {
    /// When the last batch came, ns.
    pub at_ns: i64,
    /// The switch's clock less the service's, from the newest sample as it came
    /// (its latency included: a few milliseconds on a live link), ns.
    pub clock_offset_ns: i64,
}

/// Why a checkpoint could not be taken or used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint does not serialise: {0}")]
    Serialise(serde_json::Error),
    #[error("checkpoint does not parse: {0}")]
    Parse(serde_json::Error),
    #[error("checkpoint does not fit this switch: {0}")]
    Mismatch(#[from] repoint_plant::ParamError),
}

#[derive(Default)]
struct Scratch {
    tripped: Vec<bool>,
    presumed_off: Vec<bool>,
    working: Vec<usize>,
    cam_ok: Vec<bool>,
}

pub struct Twin {
    pub site: SiteId,
    pub switch: SwitchId,
    seq: Sequencer,
    sync: Synchroniser,
    detector: ThrowDetector,
    tracker: HealthTracker,
    reported: Reported,
    throws: u64,
    steps: u64,
    steps_at_rest: u64,
    estimates_since_ns: Option<i64>,
    /// When the service last received telemetry for it, and the switch's clock
    /// against the service's then (newest sample less receipt), ns.
    received: Option<Received>,
    /// Set when health was judged anew (a throw ended, live evidence changed).
    pub health_changed: bool,
    released: Vec<Released>,
    recorder: Recorder,
    /// Rows of the instant being stepped, on their way to the recorder.
    rows: Vec<TelemetryRow>,
    view: Option<View>,
    /// Per-bearer working buffers of a step, kept so a step allocates nothing.
    scratch: Scratch,
}

/// What a twin produced from one batch.
#[derive(Debug, Default)]
pub struct TwinOutput {
    /// Every row, only when the raw ring is kept (`RecordParams::raw_rows`).
    pub rows: Vec<TelemetryRow>,
    /// Throws as they end (judged at once).
    pub throws: Vec<ThrowRecord>,
    /// Throws kept whole, once the margin after each has passed.
    pub recordings: Vec<ThrowRecording>,
    /// Closed summary intervals.
    pub summaries: Vec<Summary>,
}

impl TwinOutput {
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty() && self.throws.is_empty() && self.recordings.is_empty() && self.summaries.is_empty()
    }
}

impl Twin {
    pub fn new(
        id: &SwitchRef,
        store_key: i64,
        switch: Switch,
        cfg: &TwinConfig,
    ) -> Result<Self, repoint_plant::ParamError> {
        let n = switch.bearers.len();
        if !(cfg.sample_rate_hz.is_finite() && cfg.sample_rate_hz > 0.0) {
            return Err(repoint_plant::ParamError::new("sample_rate_hz", "must be > 0"));
        }
        cfg.record.validate()?;
        let dt_s = 1.0 / cfg.sample_rate_hz;
        let switch_throw_s = switch.params.control.throw_time_s;
        let friction_priors = switch
            .bearers
            .iter()
            .map(|b| b.gearhead.friction_temperature_coeff_per_k)
            .collect();
        Ok(Self {
            site: id.site.clone(),
            switch: id.switch.clone(),
            seq: Sequencer::new(n, cfg.sample_rate_hz, cfg.sequencer),
            sync: Synchroniser::new(switch, &cfg.estimator, dt_s, store_key)?,
            detector: ThrowDetector::new(n, (switch_throw_s / dt_s).round() as u64),
            tracker: HealthTracker::new(cfg.health.clone(), friction_priors),
            reported: Reported {
                tripped: vec![false; n],
                ..Reported::default()
            },
            throws: 0,
            steps: 0,
            steps_at_rest: 0,
            estimates_since_ns: None,
            received: None,
            health_changed: false,
            released: Vec::new(),
            recorder: Recorder::new(n, store_key, cfg.record),
            rows: Vec::with_capacity(n),
            view: None,
            scratch: Scratch::default(),
        })
    }

    /// Show this twin on `sink`: frames at `cfg.rate_hz`, and its events.
    pub fn set_view(&mut self, sink: Arc<dyn ViewSink>, cfg: &ViewConfig) {
        let rail = &self.sync.sim.switch().rail;
        let length = self.sync.sim.switch().params.rail.movable_length_m;
        let n = cfg.rail_points.max(2);
        let rail_x_m: Vec<f64> = (0..n).map(|i| length * i as f64 / (n - 1) as f64).collect();
        self.view = Some(View {
            sink,
            every_steps: ((1.0 / self.sync.dt_s()) / cfg.rate_hz.max(0.1)).round().max(1.0) as u64,
            reverse_lateral_m: rail_x_m.iter().map(|&x| rail.reverse_offset_m(x)).collect(),
            rail_x_m,
        });
    }

    fn log(&self, t_ns: i64, level: &'static str, text: String) {
        if let Some(v) = &self.view {
            v.sink.event(ViewEvent::Log {
                site: self.site.clone(),
                switch: self.switch.clone(),
                t_ns,
                level,
                text,
            });
        }
    }

    fn send_frame(&self, t_ns: i64) {
        let Some(v) = &self.view else { return };
        if !v.sink.wants_frame(&self.site, &self.switch, t_ns) {
            return;
        }
        let sim = &self.sync.sim;
        let sup = sim.supports();
        let outputs = sim.outputs();
        let sw = sim.switch();
        let (rail_vertical_m, rail_lateral_m) = sim.rail_shape_m(&v.rail_x_m);
        let estimates = self.sync.estimator.estimates();
        let health = self.tracker.health();
        let bearers = (0..self.bearers())
            .map(|b| {
                let st = &sim.bearers()[b];
                let (vertical, lateral) = sw.bearers[b].cam.hopper_position_m(st.cam_angle_rad.sin_cos());
                BearerFrame {
                    bearer: BearerNumber::at(b),
                    x_m: sw.bearers[b].position_m,
                    working: sup.working.contains(&b),
                    status: health.bearers.get(b).copied().unwrap_or(repoint_estimator::Status::Ok),
                    measured: self.sync.last[b],
                    model_current_a: st.motor.current_a,
                    model_motor_speed_rad_s: st.motor.speed_rad_s,
                    model_cam_angle_rad: st.cam_angle_rad,
                    model_cam_torque_nm: outputs[b].cam_torque_nm,
                    hopper_lateral_m: lateral,
                    hopper_vertical_m: vertical,
                    estimates: estimates[b],
                }
            })
            .collect();
        v.sink.frame(Frame {
            site: self.site.clone(),
            switch: self.switch.clone(),
            t_ns,
            status: health.status,
            bearers,
            rail_x_m: v.rail_x_m.clone(),
            rail_vertical_m,
            rail_lateral_m,
            reverse_lateral_m: v.reverse_lateral_m.clone(),
            gauge_m: VIEW_GAUGE_M,
        });
    }

    pub fn bearers(&self) -> usize {
        self.seq.bearers()
    }

    /// The service received `batch` at `now_ns` by its own clock: staleness is
    /// judged by that, so a switch whose clock is off is not taken for silent.
    /// A batch carrying the newest sample also dates the switch's clock.
    pub fn received(&mut self, batch: &TelemetryBatch, now_ns: i64) {
        let newest = batch.samples.iter().map(|s| s.t_ns).max();
        let offset = match (newest, self.last_t_ns()) {
            (Some(t), last) if last.is_none_or(|l| t >= l) => Some(t - now_ns),
            _ => self.received.map(|r| r.clock_offset_ns),
        };
        if let Some(clock_offset_ns) = offset {
            self.received = Some(Received {
                at_ns: now_ns,
                clock_offset_ns,
            });
        }
    }

    /// Take a validated batch; step the model over every instant it completes.
    /// A bearer the switch does not have is refused with its number.
    pub fn ingest(&mut self, batch: &TelemetryBatch, out: &mut TwinOutput) -> Result<(), UnknownBearer> {
        let b = batch.bearer.index();
        if b >= self.bearers() {
            return Err(UnknownBearer {
                bearer: batch.bearer,
                bearers: self.bearers(),
            });
        }
        let mut released = std::mem::take(&mut self.released);
        for s in &batch.samples {
            self.seq.push(b, *s, &mut released);
        }
        self.process(&mut released, out);
        self.released = released;
        Ok(())
    }

    /// Step through everything the sequencer still holds, gaps and all (shutdown).
    pub fn flush(&mut self, out: &mut TwinOutput) {
        let mut released = std::mem::take(&mut self.released);
        self.seq.flush(&mut released);
        self.process(&mut released, out);
        self.released = released;
        self.recorder.flush(out);
    }

    /// Take a validated event of this switch.
    pub fn event(&mut self, m: &EventMessage) {
        match &m.event {
            Event::ThrowCommanded { to, request_id } => self.detector.commanded(Commanded {
                t_ns: m.t_ns,
                to: *to,
                request_id: request_id.clone(),
            }),
            Event::Detection { position, locked } => self.reported.detection = Some((m.t_ns, *position, *locked)),
            Event::DriveFault { bearer, tripped } => {
                if let Some(t) = self.reported.tripped.get_mut(bearer.index()) {
                    *t = *tripped;
                }
            }
        }
    }

    fn process(&mut self, released: &mut Vec<Released>, out: &mut TwinOutput) {
        for r in released.drain(..) {
            match r {
                Released::Step { t_ns, samples } => {
                    self.step(t_ns, &samples, out);
                    self.seq.recycle(samples);
                }
                Released::Skipped { slots } => {
                    // Derivatives may not span the silence.
                    let none = vec![None; self.bearers()];
                    self.sync.estimator.step(&none);
                    let tr = self.detector.skipped(slots);
                    self.transitions(tr, out);
                }
                Released::Late { bearer, sample } => self.recorder.row(self.sync.late_row(bearer, sample), out),
                // The model goes on as it was: only the clock moved.
                Released::ClockStepped { shift_ns } => {
                    self.detector.clock_stepped(shift_ns);
                    self.recorder.clock_stepped(shift_ns, out);
                }
            }
        }
    }

    /// Bearers whose drive reports a trip (in its telemetry or an event), into `out`.
    fn tripped(&self, samples: &[Option<Sample>], out: &mut Vec<bool>) {
        out.clear();
        out.extend((0..samples.len()).map(|b| {
            self.reported.tripped.get(b).copied().unwrap_or(false)
                || samples[b]
                    .or(self.sync.last[b])
                    .is_some_and(|s| s.drive_status == DriveStatus::Tripped)
        }));
    }

    /// Bearers the model leaves out though no report says their drive is off:
    /// those the health presumes off (named not contributing from their idle
    /// current), so the others are expected to carry their share, as they do;
    /// every throw judges them again, and one seen carrying is taken back in.
    fn presumed_off(&self, tripped: &[bool], out: &mut Vec<bool>) {
        out.clear();
        out.extend((0..tripped.len()).map(|b| !tripped[b] && self.tracker.monitor.presumed_off(b)));
    }

    fn step(&mut self, t_ns: i64, samples: &[Option<Sample>], out: &mut TwinOutput) {
        let mut scratch = std::mem::take(&mut self.scratch);
        let Scratch {
            tripped,
            presumed_off,
            working,
            cam_ok,
        } = &mut scratch;
        self.tripped(samples, tripped);
        self.presumed_off(tripped, presumed_off);
        working.clear();
        working.extend((0..samples.len()).filter(|&b| !tripped[b] && !presumed_off[b]));
        self.sync.set_working(working);
        self.sync.estimator.set_presumed_off(presumed_off);
        // Idle well over 99 % of the day: at rest only what rest needs is done.
        let at_rest = match self.detector.active() {
            Some(_) => {
                self.sync.moving();
                false
            }
            None => self.sync.rest_now(samples),
        };
        if at_rest {
            self.steps_at_rest += 1;
            self.sync.step_at_rest(samples, &mut self.rows);
        } else {
            self.sync.step(samples, &mut self.rows);
        }
        for r in self.rows.drain(..) {
            self.recorder.row(r, out);
        }
        self.steps += 1;
        if self.tracker.watch(&self.sync.estimator, tripped) {
            self.health_updated(t_ns);
        }
        let outputs = self.sync.sim.outputs();
        // A step outside the model's validity has no torque to peak on (NaN: the
        // detector's maxima pass over it).
        let valid = self.sync.last_step_valid();
        let torque = |b: usize| if valid { outputs[b].cam_torque_nm } else { f64::NAN };
        // A failed bearer's cam still shows the rail's motion; a stuck one does not.
        cam_ok.clear();
        cam_ok.extend((0..samples.len()).map(|b| {
            !self
                .sync
                .estimator
                .bearer(b)
                .stuck(repoint_estimator::Channel::CamAngle)
        }));
        let model = ModelAt {
            working,
            presumed_off,
            cam_ok,
            cam_torque_nm: &torque,
        };
        let tr = self.detector.step(t_ns, self.sync.dt_s(), samples, &model);
        self.scratch = scratch;
        self.transitions(tr, out);
        self.recorder.tick(t_ns, out);
        if self
            .view
            .as_ref()
            .is_some_and(|v| self.steps.is_multiple_of(v.every_steps))
        {
            self.send_frame(t_ns);
        }
    }

    fn transitions(&mut self, tr: Transitions, out: &mut TwinOutput) {
        if let Some(e) = tr.ended {
            self.finish(e, out);
        }
        if let Some(dir) = tr.started {
            self.sync.estimator.throw_started(dir);
            if let Some(a) = self.detector.active() {
                self.recorder.throw_started(a.started_ns);
            }
        }
    }

    /// Maintenance was recorded: baselines are learnt again, estimates move freely.
    pub fn maintenance(&mut self) {
        self.tracker.maintenance();
        self.sync.estimator.maintained();
        self.health_updated(self.last_t_ns().unwrap_or(0));
    }

    pub fn health(&self) -> Health {
        self.tracker.health().clone()
    }

    /// Health was judged anew: flag it for the store, tell the viewer if its
    /// causes changed.
    fn health_updated(&mut self, t_ns: i64) {
        let health = self.tracker.health();
        if self.view.is_some() {
            let causes: Vec<&str> = health.causes.iter().map(|c| c.message.as_str()).collect();
            let status = format!("{:?}", health.status).to_lowercase();
            let text = if causes.is_empty() {
                format!("health {status}")
            } else {
                format!("health {status}: {}", causes.join("; "))
            };
            let level = match health.status {
                repoint_estimator::Status::Ok => "INFO",
                repoint_estimator::Status::Degraded => "WARN",
                repoint_estimator::Status::Fault => "ERROR",
            };
            self.log(t_ns, level, text);
        }
        self.health_changed = true;
    }

    pub fn in_throw(&self) -> bool {
        self.detector.active().is_some()
    }

    /// A throw ended: store it, judge it, and give the model the condition estimated.
    fn finish(&mut self, e: Ended, out: &mut TwinOutput) {
        let record = e.record(&self.site, &self.switch, self.reported.detection);
        self.log(
            record.ended_ns,
            "INFO",
            format!(
                "throw {} in {:.2} s, {}, peak current {:.1} A, {:.0} J",
                record.direction.words(),
                record.duration_s,
                record.outcome.as_str().replace('_', " "),
                record.peak_current_a,
                record.electrical_energy_j
            ),
        );
        self.throws += 1;
        let learnt_before = self.tracker.health().baseline_throws;
        let kept = self.tracker.judge(&e, &mut self.sync.estimator);
        // Learnt into the baseline: one of the switch's reference throws.
        let reference = self.tracker.health().baseline_throws > learnt_before;
        self.recorder.throw_ended(record.clone(), reference);
        out.throws.push(record);
        self.health_updated(e.ended_ns);
        self.estimates_since_ns = Some(e.throw.started_ns);
        if e.outcome.moved() && kept {
            self.sync.feed_back_condition();
        }
        if let Some(v) = &self.view
            && let Ok(margins::Live { scenarios: m, .. }) = self.margins()
        {
            v.sink.event(ViewEvent::Margins {
                site: self.site.clone(),
                switch: self.switch.clone(),
                t_ns: e.ended_ns,
                scenarios: m
                    .iter()
                    .map(|s| {
                        let min = s.bearers.iter().map(|b| b.min_margin_nm).fold(f64::INFINITY, f64::min);
                        view::ScenarioMargin {
                            name: s.scenario.name.clone(),
                            bearers_working: s.scenario.working.len(),
                            min_margin_nm: min,
                            toe_gap_m: s.toe_gap_m,
                        }
                    })
                    .collect(),
            });
        }
    }

    /// The live torque margins (`margins::live`): the definition with the
    /// bearers as the twin finds them. Not the model's switch, whose bearers
    /// already carry the estimates: they would be applied twice.
    pub fn margins(&self) -> Result<margins::Live, repoint_plant::ParamError> {
        margins::live(self.sync.estimator.definition(), &self.status())
    }

    pub fn status(&self) -> TwinStatus {
        let sim = &self.sync.sim;
        let working = &sim.supports().working;
        let quality = self.seq.quality();
        let estimates = self.sync.estimator.estimates();
        TwinStatus {
            site: self.site.clone(),
            switch: self.switch.clone(),
            position: sim.lock_state(),
            in_throw: self.in_throw(),
            throws: self.throws,
            steps: self.steps,
            steps_at_rest: self.steps_at_rest,
            steps_outside_validity: self.sync.steps_outside_validity(),
            last_sample_t_ns: self.last_t_ns(),
            received: self.received,
            reported_position: self.reported.detection.map(|d| d.1),
            reported_locked: self.reported.detection.map(|d| d.2),
            health: self.health(),
            estimates_since_ns: self.estimates_since_ns,
            bearers: (0..self.bearers())
                .map(|b| {
                    let st = &sim.bearers()[b];
                    let last = self.sync.last[b];
                    let [ci, cw, cc] = self.sync.residual_ms[b];
                    BearerStatus {
                        bearer: BearerNumber::at(b),
                        working: working.contains(&b),
                        quality: quality[b].clone(),
                        residuals: Residuals {
                            current_a: ci.sqrt(),
                            motor_speed_rad_s: cw.sqrt(),
                            cam_angle_rad: cc.sqrt(),
                        },
                        measured_current_a: last.map(|s| s.current_a),
                        model_current_a: st.motor.current_a,
                        measured_cam_angle_rad: last.map(|s| s.cam_angle_rad),
                        model_cam_angle_rad: st.cam_angle_rad,
                        model_cam_torque_nm: sim.outputs()[b].cam_torque_nm,
                        motor_temperature_c: last.map(|s| s.motor_temperature_c),
                        supply_voltage_v: last.map(|s| s.supply_voltage_v),
                        drive_status: last.map(|s| s.drive_status),
                        estimates: estimates[b],
                        estimate_scatter: self.tracker.monitor.scatter(b),
                        state_nis: self.sync.estimator.bearer(b).state_nis(),
                    }
                })
                .collect(),
            calibration: self.calibration(),
        }
    }

    /// What the baseline found the switch to be against its definition.
    pub fn calibration(&self) -> Vec<calibration::CalibrationValue> {
        calibration::values(self.sync.estimator.definition(), &self.tracker.monitor.calibration())
    }

    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            sim: self.sync.sim.snapshot(),
            quality: self.seq.quality().to_vec(),
            recent: Some(self.seq.recent_window().clone()),
            residual_ms: self.sync.residual_ms.clone(),
            throws: self.throws,
            last: self.sync.last.clone(),
            reported: self.reported.clone(),
            estimator: Some(self.sync.estimator.snapshot()),
            monitor: Some(self.tracker.monitor.clone()),
            estimates_since_ns: self.estimates_since_ns,
            steps: self.steps,
            steps_at_rest: self.steps_at_rest,
            steps_outside_validity: self.sync.steps_outside_validity(),
            grid_phase_ns: self.seq.phase_ns(),
            stepped_until_ns: self.seq.stepped_until_ns(),
            definition: Some(self.sync.sim.switch().params.clone()),
        }
    }

    /// The checkpoint as stored: JSON, floats exactly.
    pub fn checkpoint_json(&self) -> Result<String, CheckpointError> {
        serde_json::to_string(&self.checkpoint()).map_err(CheckpointError::Serialise)
    }

    /// Resume from a stored checkpoint (see `restore`).
    pub fn restore_json(&mut self, json: &str) -> Result<Vec<LeftFresh>, CheckpointError> {
        let c: Checkpoint = serde_json::from_str(json).map_err(CheckpointError::Parse)?;
        Ok(self.restore(&c)?)
    }

    /// Resume from a checkpoint. The twin was down, not the switch: the time grid
    /// starts again at the next sample newer than what was stepped, and a throw it
    /// was following is taken up afresh where the telemetry resumes, so a restart
    /// is never taken for missing telemetry.
    ///
    /// Meant for a fresh twin: returns the parts of its state the checkpoint
    /// could not give (see `SwitchSim::restore`), which stay as the fresh twin
    /// has them. A checkpoint refused (another bearer count or working set)
    /// changes nothing.
    pub fn restore(&mut self, c: &Checkpoint) -> Result<Vec<LeftFresh>, repoint_plant::ParamError> {
        let n = self.bearers();
        if c.quality.len() != n || c.residual_ms.len() != n || c.last.len() != n {
            return Err(repoint_plant::ParamError::new(
                "checkpoint",
                "bearer count differs from the switch's",
            ));
        }
        if c.definition
            .as_ref()
            .is_some_and(|d| !d.same_switch(&self.sync.sim.switch().params))
        {
            return Err(repoint_plant::ParamError::new(
                "checkpoint",
                "learnt against another definition of the switch (registered since with other parameters): its estimates and baseline are relative to that one's motor, gearhead and rail, and would be judged against the wrong ones",
            ));
        }
        // What may refuse it first, the estimator into a copy: a refused
        // checkpoint changes nothing.
        let mut estimator = self.sync.estimator.clone();
        estimator.set_working(&c.sim.working)?;
        let mut left_fresh = match &c.estimator {
            Some(e) => estimator.restore(e)?,
            None => vec![LeftFresh::new(
                "checkpoint.estimator",
                "none in the checkpoint (an older version): the estimates start again",
            )],
        };
        left_fresh.extend(self.sync.sim.restore(&c.sim)?);
        self.sync.estimator = estimator;
        if !self
            .seq
            .restore(&c.quality, c.recent.as_ref(), c.grid_phase_ns, c.stepped_until_ns)
        {
            left_fresh.push(LeftFresh::new(
                "checkpoint.recent",
                "none whole of this sample rate in the checkpoint (an older version, or another rate): the data-quality window starts again",
            ));
        }
        self.sync.residual_ms = c.residual_ms.clone();
        self.sync.last = c.last.clone();
        self.throws = c.throws;
        self.reported = c.reported.clone();
        self.reported.tripped.resize(n, false);
        let baseline_bearers = c.monitor.as_ref().and_then(|m| m.baseline_bearers());
        match (&c.monitor, baseline_bearers) {
            (Some(_), Some(b)) if b != n => left_fresh.push(LeftFresh::new(
                "checkpoint.monitor",
                format!("a baseline of {b} bearers, where the switch has {n}: the baseline is learnt again"),
            )),
            (Some(m), _) => self.tracker.restore(m.clone()),
            (None, _) => left_fresh.push(LeftFresh::new(
                "checkpoint.monitor",
                "none in the checkpoint (an older version): the baseline is learnt again",
            )),
        }
        // Live evidence as it stood: drives reported tripped, channels stuck.
        let mut tripped = Vec::new();
        self.tripped(&vec![None; n], &mut tripped);
        self.tracker.watch(&self.sync.estimator, &tripped);
        self.detector.abandon();
        self.recorder.abandon();
        self.estimates_since_ns = c.estimates_since_ns;
        self.steps = c.steps;
        self.steps_at_rest = c.steps_at_rest;
        self.sync.set_steps_outside_validity(c.steps_outside_validity);
        Ok(left_fresh)
    }

    /// Time of the newest sample the twin has, ns.
    pub fn last_t_ns(&self) -> Option<i64> {
        self.seq.quality().iter().filter_map(|q| q.last_t_ns).max()
    }
}

/// Telemetry for a bearer the switch does not have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("`bearer`: {bearer} is not a bearer of this switch (it has {bearers})")]
pub struct UnknownBearer {
    pub bearer: BearerNumber,
    pub bearers: usize,
}
