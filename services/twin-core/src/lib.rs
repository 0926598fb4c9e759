//! One switch's twin: its plant model advanced by the measured terminal voltages,
//! sample by sample, with residuals against the measured current, speed and cam
//! angle, throw detection and per-bearer data quality.

use std::collections::VecDeque;
use std::sync::Arc;

use repoint_api::{DriveStatus, Event, EventMessage, Position, Sample, TelemetryBatch};
use repoint_estimator::health::{BearerThrow, HealthParams, ThrowMetrics};
use repoint_estimator::{
    Channel, Estimates, EstimatorParams, EstimatorSnapshot, Health, Monitor, SwitchEstimator, ThrowDirection,
};
use repoint_plant::condition::Condition;
use repoint_plant::sim::{SimSnapshot, StateCorrection};
use repoint_plant::{LockState, Switch, SwitchSim};
use serde::{Deserialize, Serialize};

use crate::store::{TelemetryRow, ThrowRecord};
use crate::view::{BearerFrame, Frame, ViewConfig, ViewEvent, ViewSink};

/// Track gauge drawn in the viewer, m (standard gauge; the model itself lumps the
/// two switch rails into one beam and needs no gauge).
const VIEW_GAUGE_M: f64 = 1.435;

/// A twin's view: its sink and the decimation to the viewing rate.
struct View {
    sink: Arc<dyn ViewSink>,
    every_steps: u64,
    rail_x_m: Vec<f64>,
    reverse_lateral_m: Vec<f64>,
}

/// A bearer whose samples stop is held (zero-order) once the others are this many
/// samples ahead, so one silent bearer cannot stall the twin.
const MAX_LAG_SAMPLES: usize = 200;
/// Time constant of the residual RMS, s.
const RESIDUAL_TAU_S: f64 = 1.0;
/// Steps of all-idle drives that end a throw.
const THROW_END_IDLE_STEPS: u32 = 20;
/// A `throw_commanded` event belongs to the throw the telemetry shows starting
/// within this window around it, ns (events and telemetry travel separately).
const COMMAND_WINDOW_NS: i64 = 2_000_000_000;

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct BearerQuality {
    pub samples: u64,
    /// Missing sequence numbers (gaps), in samples.
    pub missing: u64,
    pub duplicates: u64,
    /// Times the publisher started its sequence numbers again (a restart).
    pub restarts: u64,
    /// Steps advanced with this bearer's last sample held, because it was silent.
    pub held_steps: u64,
    pub last_seq: Option<u64>,
    pub last_t_ns: Option<i64>,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Residuals {
    /// RMS over about the last second of model minus measured.
    pub current_a: f64,
    pub motor_speed_rad_s: f64,
    pub cam_angle_rad: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct ActiveThrow {
    started_ns: i64,
    start_cam_rad: f64,
    peak_current_a: Vec<f64>,
    energy_j: Vec<f64>,
    peak_model_cam_torque_nm: Vec<f64>,
    idle_steps: u32,
    #[serde(default)]
    command: Option<Commanded>,
    /// Steps, and per bearer steps held (no sample) or out of service (tripped).
    #[serde(default)]
    steps: u32,
    #[serde(default)]
    held: Vec<u32>,
    #[serde(default)]
    out_of_service: Vec<bool>,
}

/// A throw the switch reported commanding (`throw_commanded` event).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Commanded {
    t_ns: i64,
    to: Position,
    request_id: Option<String>,
}

/// What the switch itself reports in its events.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct Reported {
    /// The last `throw_commanded` not yet matched to a throw.
    command: Option<Commanded>,
    /// The last detection: time, position, locked.
    detection: Option<(i64, Position, bool)>,
    /// Bearers whose drive the switch reported tripped.
    tripped: Vec<bool>,
}

/// What a checkpoint holds: enough to resume the twin exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub sim: SimSnapshot,
    pub quality: Vec<BearerQuality>,
    pub residual_ms: Vec<[f64; 3]>,
    pub throws: u64,
    active: Option<ActiveThrow>,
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
}

#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct BearerStatus {
    pub bearer: u8,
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
    /// Mean NIS of the model-state corrections: current, speed, cam angle.
    pub state_nis: [f64; 3],
}

/// A twin's state as REST shows it.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct TwinStatus {
    pub site: String,
    pub switch: String,
    /// Model position: `normal`, `reverse` or `moving`.
    #[schema(value_type = String)]
    pub position: LockState,
    pub in_throw: bool,
    pub throws: u64,
    pub steps: u64,
    pub last_sample_t_ns: Option<i64>,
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
}

pub struct Twin {
    pub site: Arc<str>,
    pub switch: Arc<str>,
    /// The switch's key in the store, which its telemetry rows carry.
    store_key: i64,
    sim: SwitchSim,
    dt_s: f64,
    pending: Vec<VecDeque<Sample>>,
    last: Vec<Option<Sample>>,
    quality: Vec<BearerQuality>,
    residual_ms: Vec<[f64; 3]>,
    active: Option<ActiveThrow>,
    reported: Reported,
    throws: u64,
    steps: u64,
    voltages: Vec<Option<f64>>,
    estimator: SwitchEstimator,
    monitor: Monitor,
    corrections: Vec<StateCorrection>,
    stuck: Vec<[bool; 3]>,
    estimates_since_ns: Option<i64>,
    /// Set when health was judged anew (a throw ended, a sensor stuck or freed).
    pub health_changed: bool,
    health: Health,
    view: Option<View>,
}

/// What a twin produced from one batch.
#[derive(Debug, Default)]
pub struct TwinOutput {
    pub rows: Vec<TelemetryRow>,
    pub throws: Vec<ThrowRecord>,
}

impl Twin {
    pub fn new(
        site: &str,
        switch_id: &str,
        store_key: i64,
        switch: Switch,
        sample_rate_hz: f64,
        sync: (&EstimatorParams, &HealthParams),
    ) -> Result<Self, repoint_plant::ParamError> {
        let n = switch.bearers.len();
        let dt_s = 1.0 / sample_rate_hz;
        let sim = SwitchSim::new(switch.clone(), &switch.all_bearers(), dt_s)?;
        let estimator = SwitchEstimator::new(&switch, sync.0.clone(), dt_s)?;
        let monitor = Monitor::new(sync.1.clone());
        let health = monitor.health(n);
        Ok(Self {
            site: site.into(),
            switch: switch_id.into(),
            store_key,
            sim,
            dt_s,
            pending: vec![VecDeque::new(); n],
            last: vec![None; n],
            quality: vec![BearerQuality::default(); n],
            residual_ms: vec![[0.0; 3]; n],
            active: None,
            reported: Reported {
                tripped: vec![false; n],
                ..Reported::default()
            },
            throws: 0,
            steps: 0,
            voltages: vec![None; n],
            estimator,
            monitor,
            corrections: Vec::with_capacity(n),
            stuck: vec![[false; 3]; n],
            estimates_since_ns: None,
            health_changed: false,
            health,
            view: None,
        })
    }

    /// Show this twin on `sink`: frames at `cfg.rate_hz`, and its events.
    pub fn set_view(&mut self, sink: Arc<dyn ViewSink>, cfg: &ViewConfig) {
        let rail = &self.sim.switch().rail;
        let length = self.sim.switch().params.rail.movable_length_m;
        let n = cfg.rail_points.max(2);
        let rail_x_m: Vec<f64> = (0..n).map(|i| length * i as f64 / (n - 1) as f64).collect();
        self.view = Some(View {
            sink,
            every_steps: ((1.0 / self.dt_s) / cfg.rate_hz.max(0.1)).round().max(1.0) as u64,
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
        let sup = self.sim.supports();
        let outputs = self.sim.outputs();
        let loads = repoint_plant::rail::RailLoads {
            vertical_n: sup.working.iter().map(|&b| outputs[b].p_v_n).collect(),
            lateral_n: sup.working.iter().map(|&b| outputs[b].p_h_n).collect(),
        };
        let sw = self.sim.switch();
        let (rail_vertical_m, rail_lateral_m) = v.rail_x_m.iter().map(|&x| sw.rail.shape_at(sup, &loads, x)).unzip();
        let estimates = self.estimator.estimates();
        let bearers = (0..self.bearers())
            .map(|b| {
                let st = &self.sim.bearers()[b];
                let (vertical, lateral) = sw.bearers[b].cam.hopper_position_m(st.cam_angle_rad.sin_cos());
                BearerFrame {
                    bearer: b as u8 + 1,
                    x_m: sw.bearers[b].position_m,
                    working: sup.working.contains(&b),
                    status: self
                        .health
                        .bearers
                        .get(b)
                        .copied()
                        .unwrap_or(repoint_estimator::Status::Ok),
                    measured: self.last[b],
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
            status: self.health.status,
            bearers,
            rail_x_m: v.rail_x_m.clone(),
            rail_vertical_m,
            rail_lateral_m,
            reverse_lateral_m: v.reverse_lateral_m.clone(),
            gauge_m: VIEW_GAUGE_M,
        });
    }

    pub fn bearers(&self) -> usize {
        self.pending.len()
    }

    /// Take a validated batch; advance the model as far as every bearer has data.
    pub fn ingest(&mut self, batch: &TelemetryBatch, out: &mut TwinOutput) {
        let b = usize::from(batch.bearer) - 1;
        if b >= self.pending.len() {
            return;
        }
        for s in &batch.samples {
            let q = &mut self.quality[b];
            // A publisher that restarted counts from the beginning again: its samples
            // are newer than the last one seen (by more than a second), not repeats.
            let restarted = q.last_t_ns.is_some_and(|t| s.t_ns > t + 1_000_000_000);
            if restarted {
                q.restarts += 1;
                q.last_seq = None;
            }
            if q.last_seq.is_some_and(|last| s.seq <= last) {
                q.duplicates += 1;
                continue;
            }
            if let Some(last) = q.last_seq
                && s.seq > last + 1
            {
                q.missing += s.seq - last - 1;
                self.estimator.gap(b);
            }
            q.last_seq = Some(s.seq);
            q.last_t_ns = Some(s.t_ns);
            q.samples += 1;
            self.pending[b].push_back(*s);
        }
        self.advance(out);
    }

    /// Take a validated event of this switch.
    pub fn event(&mut self, m: &EventMessage) {
        match &m.event {
            Event::ThrowCommanded { to, request_id } => {
                self.reported.command = Some(Commanded {
                    t_ns: m.t_ns,
                    to: *to,
                    request_id: request_id.clone(),
                });
                // The throw may already be under way in the telemetry.
                if let Some(a) = &mut self.active
                    && a.command.is_none()
                    && (m.t_ns - a.started_ns).abs() < COMMAND_WINDOW_NS
                {
                    a.command = self.reported.command.take();
                }
            }
            Event::Detection { position, locked } => self.reported.detection = Some((m.t_ns, *position, *locked)),
            Event::DriveFault { bearer, tripped } => {
                if let Some(t) = self.reported.tripped.get_mut(usize::from(*bearer).wrapping_sub(1)) {
                    *t = *tripped;
                }
            }
        }
    }

    fn advance(&mut self, out: &mut TwinOutput) {
        loop {
            let ready = self.pending.iter().all(|p| !p.is_empty());
            let lagging = self.pending.iter().any(|p| p.len() > MAX_LAG_SAMPLES);
            if !ready && !lagging {
                return;
            }
            let samples: Vec<Option<Sample>> = self.pending.iter_mut().map(VecDeque::pop_front).collect();
            self.step(&samples, out);
        }
    }

    fn step(&mut self, samples: &[Option<Sample>], out: &mut TwinOutput) {
        // Bearers whose drive reports a trip (in telemetry or an event) are out of
        // the working set.
        let working: Vec<usize> = (0..samples.len())
            .filter(|&b| {
                !self.reported.tripped.get(b).copied().unwrap_or(false)
                    && samples[b]
                        .or(self.last[b])
                        .is_none_or(|s| s.drive_status != DriveStatus::Tripped)
            })
            .collect();
        if !working.is_empty() && working != self.sim.supports().working {
            let _ = self.sim.set_working(&working);
            let _ = self.estimator.set_working(&working);
        }
        for (b, s) in samples.iter().enumerate() {
            let s = match s {
                Some(s) => {
                    self.last[b] = Some(*s);
                    Some(*s)
                }
                None => {
                    self.quality[b].held_steps += 1;
                    self.last[b]
                }
            };
            // A bridge that is off is an open circuit, not zero volts.
            self.voltages[b] = s
                .filter(|s| matches!(s.drive_status, DriveStatus::Running | DriveStatus::CurrentLimit))
                .map(|s| f64::from(s.terminal_voltage_v));
        }
        self.sim.step_with_voltages(&self.voltages);
        self.steps += 1;
        let alpha = self.dt_s / RESIDUAL_TAU_S;
        for (b, s) in samples.iter().enumerate() {
            let Some(s) = s else { continue };
            let state = &self.sim.bearers()[b];
            let torque = self.sim.outputs()[b].cam_torque_nm;
            let errs = [
                state.motor.current_a - f64::from(s.current_a),
                state.motor.speed_rad_s - f64::from(s.motor_speed_rad_s),
                state.cam_angle_rad - f64::from(s.cam_angle_rad),
            ];
            for (ms, e) in self.residual_ms[b].iter_mut().zip(errs) {
                *ms += alpha * (e * e - *ms);
            }
            out.rows.push(TelemetryRow {
                switch_key: self.store_key,
                bearer: b as u8 + 1,
                sample: *s,
                model_current_a: state.motor.current_a,
                model_motor_speed_rad_s: state.motor.speed_rad_s,
                model_cam_angle_rad: state.cam_angle_rad,
                model_cam_torque_nm: torque,
            });
        }
        // The model predicted; now the estimator learns from the measurements and
        // pulls the model's state onto them.
        self.estimator.step(samples);
        self.estimator
            .correct(samples, self.sim.bearers(), &mut self.corrections);
        for (b, c) in self.corrections.iter().enumerate() {
            self.sim.correct(b, c);
        }
        self.watch_stuck();
        self.detect_throw(samples, out);
        if self
            .view
            .as_ref()
            .is_some_and(|v| self.steps.is_multiple_of(v.every_steps))
            && let Some(t_ns) = samples.iter().flatten().map(|s| s.t_ns).max()
        {
            self.send_frame(t_ns);
        }
    }

    fn watch_stuck(&mut self) {
        let mut changed = false;
        for (b, flags) in self.stuck.iter_mut().enumerate() {
            let now =
                [Channel::Current, Channel::MotorSpeed, Channel::CamAngle].map(|c| self.estimator.bearer(b).stuck(c));
            if now != *flags {
                *flags = now;
                changed = true;
            }
        }
        if changed {
            self.monitor.live(&self.stuck);
            self.health_updated(self.last_t_ns().unwrap_or(0));
        }
    }

    /// Maintenance was recorded: baselines are learnt again, estimates move freely.
    pub fn maintenance(&mut self) {
        self.monitor.maintenance();
        self.estimator.maintained();
        self.monitor.live(&self.stuck);
        self.health_updated(self.last_t_ns().unwrap_or(0));
    }

    pub fn health(&self) -> Health {
        self.health.clone()
    }

    /// Health was judged anew: cache it, flag it for the store, tell the viewer
    /// if its causes changed.
    fn health_updated(&mut self, t_ns: i64) {
        let health = self.monitor.health(self.bearers());
        if health.causes != self.health.causes && self.view.is_some() {
            let text = if health.causes.is_empty() {
                "health ok".to_string()
            } else {
                health
                    .causes
                    .iter()
                    .map(|c| c.message.as_str())
                    .collect::<Vec<_>>()
                    .join("; ")
            };
            let level = match health.status {
                repoint_estimator::Status::Ok => "INFO",
                repoint_estimator::Status::Degraded => "WARN",
                repoint_estimator::Status::Fault => "ERROR",
            };
            self.log(
                t_ns,
                level,
                format!("health {:?}: {text}", health.status).to_lowercase(),
            );
        }
        self.health = health;
        self.health_changed = true;
    }

    pub fn in_throw(&self) -> bool {
        self.active.is_some()
    }

    /// A throw ended: judge it, and give the model the condition estimated.
    fn judge_throw(&mut self, a: &ActiveThrow, direction: ThrowDirection) {
        let stats = self.estimator.throw_ended();
        let estimates = self.estimator.estimates();
        let steps = f64::from(a.steps.max(1));
        let supply = stats
            .iter()
            .find(|s| s.supply_samples > 0)
            .map_or(0.0, |s| s.supply_sum_v / f64::from(s.supply_samples));
        let bearers = stats
            .iter()
            .zip(&estimates)
            .enumerate()
            .map(|(b, (st, e))| BearerThrow {
                working: !a.out_of_service.get(b).copied().unwrap_or(false),
                friction_factor: e.friction_factor,
                load_factor: e.load_factor,
                resistance_factor: e.resistance_factor,
                flank_gap_m: st.flank_gap_m,
                excess_peak: st.peak_excess(20),
                idle_fraction: f64::from(st.idle_steps) / steps,
                missing_fraction: f64::from(a.held.get(b).copied().unwrap_or(0)) / steps,
            })
            .collect();
        self.monitor.on_throw(ThrowMetrics {
            direction,
            supply_v: supply,
            bearers,
        });
        let t_ns = self.last_t_ns().unwrap_or(a.started_ns);
        self.health_updated(t_ns);
        self.estimates_since_ns = Some(a.started_ns);
        for (b, e) in estimates.iter().enumerate() {
            let c = Condition {
                friction_factor: e.friction_factor.clamp(0.1, 100.0),
                resistance_factor: e.resistance_factor.clamp(0.5, 10.0),
                ..*self.sim.condition(b)
            };
            let _ = self.sim.set_condition(b, c);
        }
        if let Some(v) = &self.view {
            let sw = self.sim.switch();
            let (at, found) = crate::margins::as_found(sw, &self.status());
            if let Ok(m) = repoint_plant::margins::margins_as_found(sw, at, &found) {
                v.sink.event(ViewEvent::Margins {
                    site: self.site.clone(),
                    switch: self.switch.clone(),
                    t_ns,
                    scenarios: m
                        .iter()
                        .map(|s| {
                            let min = s.bearers.iter().map(|b| b.min_margin_nm).fold(f64::INFINITY, f64::min);
                            (s.scenario.name.clone(), min)
                        })
                        .collect(),
                });
            }
        }
    }

    fn detect_throw(&mut self, samples: &[Option<Sample>], out: &mut TwinOutput) {
        let driving = samples
            .iter()
            .flatten()
            .any(|s| matches!(s.drive_status, DriveStatus::Running | DriveStatus::CurrentLimit));
        let Some(t_ns) = samples.iter().flatten().map(|s| s.t_ns).max() else {
            return;
        };
        let cams: Vec<f64> = samples.iter().flatten().map(|s| f64::from(s.cam_angle_rad)).collect();
        let mean_cam = cams.iter().sum::<f64>() / cams.len().max(1) as f64;
        let n = samples.len();
        if self.active.is_none() && driving {
            let command = self
                .reported
                .command
                .take_if(|c| (t_ns - c.t_ns).abs() < COMMAND_WINDOW_NS);
            let reverse = command
                .as_ref()
                .map_or(mean_cam < std::f64::consts::FRAC_PI_2, |c: &Commanded| {
                    c.to == Position::Reverse
                });
            self.estimator.throw_started(if reverse {
                ThrowDirection::NormalToReverse
            } else {
                ThrowDirection::ReverseToNormal
            });
            self.active = Some(ActiveThrow {
                steps: 0,
                held: vec![0; n],
                out_of_service: vec![false; n],
                command,
                started_ns: t_ns,
                start_cam_rad: mean_cam,
                peak_current_a: vec![0.0; n],
                energy_j: vec![0.0; n],
                peak_model_cam_torque_nm: vec![0.0; n],
                idle_steps: 0,
            });
        }
        let Some(a) = &mut self.active else { return };
        a.steps += 1;
        a.held.resize(n, 0);
        a.out_of_service.resize(n, false);
        for (b, s) in samples.iter().enumerate() {
            if s.is_none() {
                a.held[b] += 1;
            }
            if !self.sim.supports().working.contains(&b) {
                a.out_of_service[b] = true;
            }
            if let Some(s) = s {
                a.peak_current_a[b] = a.peak_current_a[b].max(f64::from(s.current_a).abs());
                a.energy_j[b] += f64::from(s.terminal_voltage_v) * f64::from(s.current_a) * self.dt_s;
                a.peak_model_cam_torque_nm[b] =
                    a.peak_model_cam_torque_nm[b].max(self.sim.outputs()[b].cam_torque_nm.abs());
            }
        }
        a.idle_steps = if driving { 0 } else { a.idle_steps + 1 };
        if a.idle_steps < THROW_END_IDLE_STEPS {
            return;
        }
        // The commanded target when the switch reported one, else where it started.
        let forward = a
            .command
            .as_ref()
            .map_or(a.start_cam_rad < std::f64::consts::FRAC_PI_2, |c| {
                c.to == Position::Reverse
            });
        let target = if forward { std::f64::consts::PI } else { 0.0 };
        let bearers: Vec<serde_json::Value> = (0..n)
            .map(|b| {
                serde_json::json!({
                    "bearer": b + 1,
                    "peak_current_a": a.peak_current_a[b],
                    "electrical_energy_j": a.energy_j[b],
                    "peak_model_cam_torque_nm": a.peak_model_cam_torque_nm[b],
                })
            })
            .collect();
        let ended_ns = t_ns - i64::from(THROW_END_IDLE_STEPS) * (self.dt_s * 1e9) as i64;
        out.throws.push(ThrowRecord {
            site: self.site.to_string(),
            switch: self.switch.to_string(),
            started_ns: a.started_ns,
            ended_ns,
            direction: if forward {
                "normal_to_reverse"
            } else {
                "reverse_to_normal"
            }
            .into(),
            duration_s: (ended_ns - a.started_ns) as f64 * 1e-9,
            locked: (mean_cam - target).abs() < 0.05,
            detected_locked: self
                .reported
                .detection
                .filter(|d| d.0 >= a.started_ns)
                .map(|(_, p, locked)| locked && p == if forward { Position::Reverse } else { Position::Normal }),
            commanded_ns: a.command.as_ref().map(|c| c.t_ns),
            request_id: a.command.as_ref().and_then(|c| c.request_id.clone()),
            peak_current_a: a.peak_current_a.iter().copied().fold(0.0, f64::max),
            electrical_energy_j: a.energy_j.iter().sum(),
            bearers: serde_json::Value::Array(bearers),
        });
        self.throws += 1;
        if let Some(t) = out.throws.last() {
            self.log(
                t.ended_ns,
                "INFO",
                format!(
                    "throw {} in {:.2} s, {}, peak current {:.1} A, {:.0} J",
                    t.direction,
                    t.duration_s,
                    if t.locked { "locked" } else { "NOT locked" },
                    t.peak_current_a,
                    t.electrical_energy_j
                ),
            );
        }
        if let Some(a) = self.active.take() {
            let direction = if forward {
                ThrowDirection::NormalToReverse
            } else {
                ThrowDirection::ReverseToNormal
            };
            self.judge_throw(&a, direction);
        }
    }

    pub fn status(&self) -> TwinStatus {
        let working = &self.sim.supports().working;
        TwinStatus {
            site: self.site.to_string(),
            switch: self.switch.to_string(),
            position: self.sim.lock_state(),
            in_throw: self.active.is_some(),
            throws: self.throws,
            steps: self.steps,
            last_sample_t_ns: self.quality.iter().filter_map(|q| q.last_t_ns).max(),
            reported_position: self.reported.detection.map(|d| d.1),
            reported_locked: self.reported.detection.map(|d| d.2),
            health: self.health.clone(),
            estimates_since_ns: self.estimates_since_ns,
            bearers: (0..self.bearers())
                .map(|b| {
                    let st = &self.sim.bearers()[b];
                    let last = self.last[b];
                    let [ci, cw, cc] = self.residual_ms[b];
                    BearerStatus {
                        bearer: b as u8 + 1,
                        working: working.contains(&b),
                        quality: self.quality[b].clone(),
                        residuals: Residuals {
                            current_a: ci.sqrt(),
                            motor_speed_rad_s: cw.sqrt(),
                            cam_angle_rad: cc.sqrt(),
                        },
                        measured_current_a: last.map(|s| s.current_a),
                        model_current_a: st.motor.current_a,
                        measured_cam_angle_rad: last.map(|s| s.cam_angle_rad),
                        model_cam_angle_rad: st.cam_angle_rad,
                        model_cam_torque_nm: self.sim.outputs()[b].cam_torque_nm,
                        motor_temperature_c: last.map(|s| s.motor_temperature_c),
                        supply_voltage_v: last.map(|s| s.supply_voltage_v),
                        drive_status: last.map(|s| s.drive_status),
                        estimates: self.estimator.estimates()[b],
                        state_nis: self.estimator.bearer(b).state_nis(),
                    }
                })
                .collect(),
        }
    }

    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            sim: self.sim.snapshot(),
            quality: self.quality.clone(),
            residual_ms: self.residual_ms.clone(),
            throws: self.throws,
            active: self.active.clone(),
            last: self.last.clone(),
            reported: self.reported.clone(),
            estimator: Some(self.estimator.snapshot()),
            monitor: Some(self.monitor.clone()),
            estimates_since_ns: self.estimates_since_ns,
            steps: self.steps,
        }
    }

    pub fn restore(&mut self, c: &Checkpoint) -> Result<(), repoint_plant::ParamError> {
        if c.quality.len() != self.bearers() {
            return Err(repoint_plant::ParamError::new(
                "checkpoint",
                "bearer count differs from the switch's",
            ));
        }
        self.sim.restore(&c.sim)?;
        self.estimator.set_working(&c.sim.working)?;
        self.quality = c.quality.clone();
        self.residual_ms = c.residual_ms.clone();
        self.throws = c.throws;
        self.active = c.active.clone();
        self.last = c.last.clone();
        self.reported = c.reported.clone();
        self.reported.tripped.resize(self.bearers(), false);
        if let Some(e) = &c.estimator {
            self.estimator.restore(e)?;
        }
        if let Some(m) = &c.monitor {
            self.monitor = m.clone();
        }
        self.estimates_since_ns = c.estimates_since_ns;
        self.steps = c.steps;
        self.health = self.monitor.health(self.bearers());
        Ok(())
    }

    /// Time of the newest sample the twin has, ns.
    pub fn last_t_ns(&self) -> Option<i64> {
        self.quality.iter().filter_map(|q| q.last_t_ns).max()
    }
}
