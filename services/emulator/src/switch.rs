//! One emulated switch: the plant under its throw controller, sensors, faults, a
//! throw schedule, commands; it turns its steps into telemetry batches and events.

use repoint_api::{BearerNumber, SiteId, SwitchId};
use std::collections::VecDeque;

use repoint_api::{DriveStatus, Event, EventMessage, Position, Sample, TelemetryBatch};
use repoint_plant::condition::{Condition, Obstruction};
use repoint_plant::{LockState, Switch, SwitchSim};

use crate::EmulatorError;
use crate::rng::Rng;
use crate::scenario::{Fault, FaultKind};
use crate::sensors::{BearerSensors, SensorParams, SensorScales};
use crate::truth::{Ambient, BearerSensorErrors};

/// What one step produced.
#[derive(Debug, Default)]
pub struct Output {
    pub batches: Vec<TelemetryBatch>,
    pub events: Vec<EventMessage>,
}

impl Output {
    pub fn clear(&mut self) {
        self.batches.clear();
        self.events.clear();
    }
}

/// Below these the plant is at rest (its settling after a throw takes longer).
const REST_SPEED_RAD_S: f64 = 1e-4;
const REST_CURRENT_A: f64 = 1e-4;

pub struct EmulatedSwitch {
    pub site: SiteId,
    pub id: SwitchId,
    sim: SwitchSim,
    sensor_params: SensorParams,
    scales: SensorScales,
    sensors: Vec<BearerSensors>,
    rng: Rng,
    seq: Vec<u64>,
    buffers: Vec<Vec<Sample>>,
    batch_samples: usize,
    faults: Vec<Fault>,
    fault_started_s: Vec<Option<f64>>,
    throws: u32,
    throw_interval_s: f64,
    next_throw_s: f64,
    pending: VecDeque<(Position, Option<String>)>,
    last_position: Position,
    tripped: Vec<bool>,
    nominal_supply_v: f64,
    /// Throw-to-throw variation of the supply, uniform ±, V.
    supply_jitter_v: f64,
    start_t_ns: i64,
    step: u64,
    ambient: Option<Ambient>,
}

fn position(l: LockState) -> Position {
    match l {
        LockState::Normal => Position::Normal,
        LockState::Reverse => Position::Reverse,
        LockState::Moving => Position::Moving,
    }
}

impl EmulatedSwitch {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        site: SiteId,
        id: SwitchId,
        switch: Switch,
        rate_hz: f64,
        batch_samples: usize,
        sensor_params: SensorParams,
        faults: Vec<Fault>,
        seed: u64,
        throw_interval_s: f64,
        first_throw_s: f64,
        start_t_ns: i64,
    ) -> Result<Self, repoint_plant::ParamError> {
        let n = switch.bearers.len();
        let nominal_supply_v = switch.params.drive.supply_voltage_v;
        let mut sim = SwitchSim::new(switch.clone(), &switch.all_bearers(), 1.0 / rate_hz)?;
        for b in 0..n {
            sim.set_condition(
                b,
                Condition {
                    torque_ripple_fraction: sensor_params.torque_ripple_fraction,
                    ..Condition::default()
                },
            )?;
        }
        let fault_count = faults.len();
        let scales = SensorScales::new(&sensor_params, sim.dt_s());
        Ok(Self {
            site,
            id,
            sim,
            sensors: vec![BearerSensors::new(); n],
            scales,
            sensor_params,
            rng: Rng::new(seed),
            seq: vec![0; n],
            buffers: vec![Vec::with_capacity(batch_samples); n],
            batch_samples,
            faults,
            fault_started_s: vec![None; fault_count],
            throws: 0,
            throw_interval_s,
            next_throw_s: first_throw_s,
            pending: VecDeque::new(),
            last_position: Position::Normal,
            tripped: vec![false; n],
            nominal_supply_v,
            supply_jitter_v: 0.0,
            start_t_ns,
            step: 0,
            ambient: None,
        })
    }

    /// Make the switch a real one: its sensors' own errors (one per bearer) and
    /// the day's ambient cycle.
    pub fn set_truth(&mut self, sensors: &[BearerSensorErrors], ambient: Option<Ambient>) {
        let period_s = self.sim.dt_s();
        for (s, e) in self.sensors.iter_mut().zip(sensors) {
            s.set_errors(*e, period_s);
        }
        self.ambient = ambient;
        if let Some(a) = ambient {
            self.sim.set_ambient_temperature_c(a.at_c(self.sim.time_s()));
        }
    }

    /// Let the supply vary from throw to throw by up to `volts` either way (a
    /// feeder's load changing), drawn from the switch's seeded generator.
    pub fn set_supply_jitter_v(&mut self, volts: f64) {
        self.supply_jitter_v = volts.max(0.0);
    }

    pub fn sim(&self) -> &SwitchSim {
        &self.sim
    }

    pub fn throws(&self) -> u32 {
        self.throws
    }

    /// Queue a throw request (from a command message).
    pub fn request_throw(&mut self, to: Position, request_id: Option<String>) {
        self.pending.push_back((to, request_id));
    }

    fn t_ns(&self) -> i64 {
        let period_ns = self.sim.dt_s() * 1e9;
        self.start_t_ns + (self.step as f64 * period_ns) as i64
    }

    fn event(&self, event: Event) -> EventMessage {
        EventMessage {
            version: repoint_api::VERSION,
            site: self.site.clone(),
            switch: self.id.clone(),
            t_ns: self.t_ns(),
            event,
        }
    }

    /// Apply the scenario's faults as they stand at the start of throw `self.throws`.
    fn apply_faults(&mut self, out: &mut Output) -> Result<(), repoint_plant::ParamError> {
        let n = self.sim.bearers().len();
        let now = self.sim.time_s();
        let ripple = self.sensor_params.torque_ripple_fraction;
        let mut conditions = vec![
            Condition {
                torque_ripple_fraction: ripple,
                ..Condition::default()
            };
            n
        ];
        let mut failed = vec![false; n];
        let mut sag = 0.0;
        for (k, f) in self.faults.iter().enumerate() {
            let p = f.progress(self.throws);
            if p <= 0.0 {
                continue;
            }
            // An intermittent fault's duration runs from the start of each spell.
            let new_spell = f.on_throws.is_some() && self.throws > 0 && !f.present(self.throws - 1);
            if new_spell || self.throws == f.start_throw {
                self.fault_started_s[k] = Some(now);
            }
            self.fault_started_s[k].get_or_insert(now);
            let b = f.bearer.map_or(0, BearerNumber::index);
            let c = &mut conditions[b];
            match f.kind {
                FaultKind::FrictionRise => c.friction_factor *= 1.0 + p * (f.magnitude - 1.0),
                FaultKind::RailLoadRise => c.rail_load_factor *= 1.0 + p * (f.magnitude - 1.0),
                FaultKind::ResistanceRise => c.resistance_factor *= 1.0 + p * (f.magnitude - 1.0),
                FaultKind::BacklashGrowth => c.extra_backlash_m += p * f.magnitude,
                FaultKind::Obstruction => {
                    c.obstruction = Some(Obstruction {
                        at_rad: f.at_deg.unwrap_or(90.0).to_radians(),
                        width_rad: f.width_deg.unwrap_or(10.0).to_radians(),
                        torque_nm: p * f.magnitude,
                    });
                }
                // A failure with a duration is repaired at the first throw after it.
                FaultKind::BearerFailure => failed[b] |= self.fault_active_at(k, self.throws),
                FaultKind::SupplySag => sag += p * f.magnitude,
                FaultKind::SensorDropout | FaultKind::SensorStuck => {}
            }
        }
        for (b, c) in conditions.into_iter().enumerate() {
            if *self.sim.condition(b) != c {
                self.sim.set_condition(b, c)?;
            }
        }
        if failed != self.tripped {
            let working: Vec<usize> = (0..n).filter(|&b| !failed[b]).collect();
            if !working.is_empty() {
                self.sim.set_working(&working)?;
                let now = self.sim.rail_mode_count();
                let asked = self.sim.switch().params.rail.dynamics.as_ref().map(|d| d.modes);
                if let Some(asked) = asked.filter(|&a| now != Some(a)) {
                    tracing::info!(
                        "{}/{}: {asked} rail modes do not hold bearers {:?}; their throws take {}",
                        self.site,
                        self.id,
                        working.iter().map(|b| b + 1).collect::<Vec<_>>(),
                        now.map_or("the quasi-static rail".to_string(), |c| format!("{c} modes"))
                    );
                }
                for b in (0..n).filter(|&b| self.tripped[b] && !failed[b]) {
                    self.sensors[b].motor_reseated();
                }
            }
            let changed: Vec<(usize, bool)> = failed
                .iter()
                .zip(&self.tripped)
                .enumerate()
                .filter(|(_, (a, b))| a != b)
                .map(|(i, (&a, _))| (i, a))
                .collect();
            for (b, tripped) in changed {
                out.events.push(self.event(Event::DriveFault {
                    bearer: BearerNumber::at(b),
                    tripped,
                }));
            }
            self.tripped = failed;
        }
        let jitter = if self.supply_jitter_v > 0.0 {
            self.supply_jitter_v * (2.0 * self.rng.uniform() - 1.0)
        } else {
            0.0
        };
        self.sim
            .set_supply_voltage((self.nominal_supply_v - sag + jitter).max(0.0));
        Ok(())
    }

    /// Whether fault `k` (a sensor fault or a bearer failure) is active now,
    /// during the throw last commanded.
    fn fault_active(&self, k: usize) -> bool {
        self.fault_active_at(k, self.throws.saturating_sub(1))
    }

    /// Whether fault `k` is active now, in throw `throw` (0-based).
    fn fault_active_at(&self, k: usize, throw: u32) -> bool {
        let f = &self.faults[k];
        f.present(throw)
            && self.fault_started_s[k].is_some_and(|t0| f.duration_s.is_none_or(|d| self.sim.time_s() < t0 + d))
    }

    fn start_throw_if_due(&mut self, out: &mut Output) -> Result<(), repoint_plant::ParamError> {
        if self.sim.is_throwing() {
            return Ok(());
        }
        let now = self.sim.time_s();
        let (to, request_id) = match self.pending.pop_front() {
            Some(req) => req,
            None if now >= self.next_throw_s => {
                self.next_throw_s = now + self.throw_interval_s;
                let to = if self.sim.lock_state() == LockState::Reverse {
                    Position::Normal
                } else {
                    Position::Reverse
                };
                (to, None)
            }
            None => return Ok(()),
        };
        let target = if to == Position::Reverse {
            LockState::Reverse
        } else {
            LockState::Normal
        };
        if self.sim.lock_state() == target {
            let locked = true;
            out.events.push(self.event(Event::Detection { position: to, locked }));
            return Ok(());
        }
        self.apply_faults(out)?;
        // With every drive tripped the command is given and nothing moves.
        if !self.tripped.iter().all(|&t| t) {
            self.sim.command_throw(target);
        }
        self.throws += 1;
        out.events.push(self.event(Event::ThrowCommanded { to, request_id }));
        Ok(())
    }

    /// Advance one sample period; completed batches and events go to `out`.
    pub fn step(&mut self, out: &mut Output) -> Result<(), EmulatorError> {
        self.start_throw_if_due(out)?;
        // A switch is idle well over 99 % of the day: at rest, with the drives
        // off, only its temperatures change, and those in closed form.
        if !self.sim.is_throwing() && self.sim.at_rest(REST_SPEED_RAD_S, REST_CURRENT_A) {
            self.sim.rest(self.sim.dt_s());
        } else {
            self.sim.step();
            if let Some(failure) = self.sim.last_step_failure(0.0) {
                return Err(EmulatorError::Plant {
                    site: self.site.clone(),
                    switch: self.id.clone(),
                    failure,
                });
            }
        }
        self.step += 1;
        // The air changes over hours: once a second is plenty.
        if let Some(a) = self.ambient
            && self.step.is_multiple_of(1000)
        {
            self.sim.set_ambient_temperature_c(a.at_c(self.sim.time_s()));
        }
        let t_ns = self.t_ns();
        let pos = position(self.sim.lock_state());
        if pos != self.last_position {
            self.last_position = pos;
            out.events.push(self.event(Event::Detection {
                position: pos,
                locked: pos != Position::Moving,
            }));
        }
        let supply = self.sim.supply_voltage_v();
        let limit = self.sim.switch().params.drive.current_limit_a;
        for b in 0..self.sensors.len() {
            self.seq[b] += 1;
            let mut dropout = false;
            let mut stuck = None;
            for (k, f) in self.faults.iter().enumerate() {
                if f.bearer.map(BearerNumber::index) == Some(b) && self.fault_active(k) {
                    match f.kind {
                        FaultKind::SensorDropout => dropout = true,
                        FaultKind::SensorStuck => stuck = f.channel,
                        _ => {}
                    }
                }
            }
            let state = &self.sim.bearers()[b];
            let status = if self.tripped[b] {
                DriveStatus::Tripped
            } else if !self.sim.is_throwing() {
                DriveStatus::Idle
            } else if state.motor.current_a.abs() >= 0.98 * limit {
                DriveStatus::CurrentLimit
            } else {
                DriveStatus::Running
            };
            let sensors = &mut self.sensors[b];
            match (stuck, sensors.stuck) {
                (None, Some(_)) => sensors.stuck = None,
                (Some(ch), None) => sensors.stuck = Some((ch, sensors.last_value(ch))),
                _ => {}
            }
            let sample = sensors.measure(&self.scales, &mut self.rng, state, self.seq[b], t_ns, supply, status);
            if dropout {
                continue; // the drive counts on; the gap shows in `seq`
            }
            self.buffers[b].push(sample);
            if self.buffers[b].len() >= self.batch_samples {
                let samples = std::mem::replace(&mut self.buffers[b], Vec::with_capacity(self.batch_samples));
                out.batches.push(TelemetryBatch {
                    version: repoint_api::VERSION,
                    site: self.site.clone(),
                    switch: self.id.clone(),
                    bearer: BearerNumber::at(b),
                    samples,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use repoint_api::{Position, SiteId, SwitchId};
    use repoint_plant::rail_modes::RailDynamicsParams;
    use repoint_plant::{SimFailure, Switch, presets};

    use super::{EmulatedSwitch, Output};
    use crate::EmulatorError;
    use crate::sensors::SensorParams;

    #[test]
    fn a_plant_step_outside_the_models_validity_stops_the_switch() {
        // Eight lightly damped rail modes stepped at 1 ms whole (the bound would
        // cut the step in 18): the cams and the modes stop agreeing mid-stroke, and the
        // switch says so instead of publishing what no switch would send.
        let mut p = presets::case_study().params;
        p.rail.dynamics = Some(RailDynamicsParams {
            modes: 8,
            damping_ratio: 0.01,
        });
        let sw = Switch::new(p).expect("valid");
        let mut em = EmulatedSwitch::new(
            SiteId::new("site").expect("valid"),
            SwitchId::new("sw").expect("valid"),
            sw,
            1000.0,
            10,
            SensorParams::default(),
            Vec::new(),
            1,
            1e9,
            1e9,
            0,
        )
        .expect("switch");
        em.sim.force_substeps(1);
        em.request_throw(Position::Reverse, None);
        let mut out = Output::default();
        let err = (0..3000).find_map(|_| em.step(&mut out).err());
        match err {
            Some(EmulatorError::Plant { switch, failure, .. }) => {
                assert_eq!(switch, "sw");
                assert!(
                    matches!(failure, SimFailure::RailCouplingUnsettled { .. }),
                    "{failure:?}"
                );
            }
            other => panic!("{other:?}"),
        }
    }
}
