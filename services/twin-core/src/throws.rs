//! Throws as the data shows them: started by a drive running or by the switch's
//! `throw_commanded`, ended by the cams locking at the far end, by the drives
//! stopping, by the cams turning back mid-stroke, by a command that moves nothing,
//! or by the telemetry of every bearer going silent.
//!
//! Each step gives the aligned samples (`None`: a gap). A gap is never evidence
//! that the drives stopped: only steps with samples count towards ending a throw.
//! A throw first seen already under way (its start unseen), or whose end is
//! first seen as every bearer's telemetry comes back from a silence, ends
//! `Incomplete`: the twin does not know when (or how) it began or ended.

use repoint_api::{BearerNumber, SiteId, SwitchId};
use std::f64::consts::{FRAC_PI_2, PI};

use repoint_api::{DriveStatus, Position, Sample};
use repoint_estimator::{ThrowDirection, ThrowOutcome};
use serde::{Deserialize, Serialize};

use crate::records::{ThrowBearer, ThrowRecord};

/// Steps with samples and every drive idle that end a throw short of the far end.
const END_IDLE_STEPS: u32 = 20;
/// A cam this close to the far end's angle is there, rad (the end stops' give
/// under the rail's load is about 0.01).
const AT_END_RAD: f64 = 0.05;
/// The cams turning back this far from the furthest they reached is a reversal,
/// rad: beyond the cam's own settling and any rack backlash seen at the cam.
const REVERSAL_RAD: f64 = 0.2;
/// A commanded throw with no motion for this long did not move, s: drives start
/// within milliseconds of a command.
const NO_MOTION_S: f64 = 1.0;
/// A throw whose cams start this close to an end stop was seen from its start, rad.
const AT_START_RAD: f64 = 0.15;
/// Motor speed of a bearer in motion, rad/s: it shows which way a throw first
/// seen mid-stroke is going (a 2 s throw runs the motor at up to some 150).
pub(crate) const MOVING_MOTOR_RAD_S: f64 = 10.0;
/// Cam travel that counts as motion, rad.
const MOTION_RAD: f64 = 0.02;
/// A throw first seen under way after a silence of every bearer, this far from
/// the cams' last reading, was under way unseen, rad: at full stroke speed
/// (about 1.7 rad/s) some 30 ms of it missed.
const UNSEEN_START_RAD: f64 = 0.05;
/// A silence of every bearer longer than this hides a throw's end (its lock, its
/// turn back, its drives stopping) if that is first seen as it ends, ns: a few
/// lost batches, in which a cam at full speed turns 0.17 rad.
const UNSEEN_GAP_NS: i64 = 100_000_000;
/// A `throw_commanded` belongs to the throw the telemetry shows starting within
/// this window around it, ns (events and telemetry travel separately).
pub const COMMAND_WINDOW_NS: i64 = 2_000_000_000;

/// A throw the switch reported commanding (`throw_commanded` event).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Commanded {
    pub t_ns: i64,
    pub to: Position,
    pub request_id: Option<String>,
}

/// A throw under way.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActiveThrow {
    pub started_ns: i64,
    pub direction: ThrowDirection,
    pub start_cam_rad: f64,
    pub command: Option<Commanded>,
    /// Whether a drive has run (a commanded throw may not have started yet).
    pub driven: bool,
    /// Whether it started at an end stop (not first seen mid-stroke).
    #[serde(default)]
    pub from_start: bool,
    /// Whether its start or its end happened unseen: first seen already under
    /// way with nothing seen before it (the twin's start or restart) or away from
    /// the cams' last reading after every bearer was silent, or its end first
    /// seen as the telemetry came back from a silence. Seen only in part, it ends
    /// `Incomplete` whatever its end shows, never as a whole throw of another
    /// length.
    #[serde(default)]
    pub seen_in_part: bool,
    /// When the cams last went further, ns: a turn back after a silence that
    /// came later is one the silence hid.
    #[serde(default)]
    pub furthest_at_ns: i64,
    /// Furthest travel along the throw's direction, rad: of any bearer, and per bearer.
    pub furthest_rad: f64,
    #[serde(default)]
    pub furthest_by_bearer_rad: Vec<f64>,
    /// The last instant stepped, ns.
    #[serde(default)]
    pub last_ns: i64,
    pub idle_steps: u32,
    /// Steps, and per bearer: steps without a sample, and whether it was ever out
    /// of the working set.
    pub steps: u64,
    pub missing: Vec<u64>,
    /// Per bearer, steps without a sample while the gaps were the service's own
    /// (just after it resumed): not the switch's missing telemetry, but not seen
    /// either, so the throw's record counts them.
    #[serde(default)]
    pub unseen_own: Vec<u64>,
    pub out_of_service: Vec<bool>,
    /// Per bearer, whether the model left it out at some step on its own
    /// inference (not contributing, unreported; not counted out of service).
    #[serde(default)]
    pub presumed_off: Vec<bool>,
    pub peak_current_a: Vec<f64>,
    pub energy_j: Vec<f64>,
    pub peak_model_cam_torque_nm: Vec<f64>,
}

/// A throw that ended, with what it showed.
#[derive(Debug, Clone, PartialEq)]
pub struct Ended {
    pub throw: ActiveThrow,
    /// Steps of a nominal throw: a throw seen only in part (after a restart) is
    /// judged against a whole one, so a few missing samples are not most of it.
    pub nominal_steps: u64,
    pub outcome: ThrowOutcome,
    pub ended_ns: i64,
    pub end_cam_rad: f64,
}

impl Ended {
    /// The share of the throw bearer `b`'s telemetry was missing from, as the
    /// switch's (what health judges: not the service's own gaps).
    pub fn missing_fraction(&self, b: usize) -> f64 {
        self.share(self.throw.missing.get(b))
    }

    /// The share of the throw the twin has no sample of bearer `b` for, the
    /// service's own gaps included (what the record says its values rest on).
    pub fn unseen_fraction(&self, b: usize) -> f64 {
        self.missing_fraction(b) + self.share(self.throw.unseen_own.get(b))
    }

    /// A count of steps as a share of the throw (of a whole one, if seen less).
    fn share(&self, steps_of: Option<&u64>) -> f64 {
        let steps = self.throw.steps.max(self.nominal_steps).max(1);
        steps_of.map_or(0.0, |&m| m as f64 / steps as f64)
    }

    pub fn record(&self, site: &SiteId, switch: &SwitchId, detection: Option<(i64, Position, bool)>) -> ThrowRecord {
        let a = &self.throw;
        ThrowRecord {
            id: None,
            reference: false,
            recorded: false,
            site: site.clone(),
            switch: switch.clone(),
            started_ns: a.started_ns,
            ended_ns: self.ended_ns,
            direction: a.direction,
            outcome: self.outcome,
            duration_s: (self.ended_ns - a.started_ns) as f64 * 1e-9,
            locked: self.outcome == ThrowOutcome::Locked,
            detected_locked: detection
                .filter(|d| d.0 >= a.started_ns)
                .map(|(_, p, locked)| locked && p == a.direction.to()),
            commanded_ns: a.command.as_ref().map(|c| c.t_ns),
            request_id: a.command.as_ref().and_then(|c| c.request_id.clone()),
            peak_current_a: a.peak_current_a.iter().copied().fold(0.0, f64::max),
            electrical_energy_j: a.energy_j.iter().sum(),
            bearers: (0..a.missing.len())
                .map(|b| ThrowBearer {
                    bearer: BearerNumber::at(b),
                    peak_current_a: a.peak_current_a[b],
                    electrical_energy_j: a.energy_j[b],
                    peak_model_cam_torque_nm: a.peak_model_cam_torque_nm[b],
                    missing_fraction: self.unseen_fraction(b),
                })
                .collect(),
        }
    }
}

/// What the detector reports from one step.
#[derive(Debug, Default, PartialEq)]
pub struct Transitions {
    pub ended: Option<Ended>,
    pub started: Option<ThrowDirection>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThrowDetector {
    bearers: usize,
    #[serde(default)]
    nominal_steps: u64,
    active: Option<ActiveThrow>,
    /// The last `throw_commanded` not yet matched to a throw.
    command: Option<Commanded>,
    /// When the last throw started and ended, ns: a command that belongs to it
    /// arriving late is not a new throw.
    #[serde(default)]
    last_throw_ns: Option<(i64, i64)>,
    /// Mean cam angle at the last step with samples, rad, and whether every bearer
    /// has been silent since.
    last_cam_rad: Option<f64>,
    silent: bool,
    /// After the twin resumed from a checkpoint: until when gaps are the
    /// service's own downtime, not missing telemetry (`None` and `resumed`: set
    /// at the first step).
    #[serde(default)]
    resumed: bool,
    #[serde(default)]
    own_gaps_until_ns: Option<i64>,
    /// When the silence of every bearer under way began, and the step at which
    /// the last one longer than `UNSEEN_GAP_NS` ended, ns.
    #[serde(default)]
    gap_since_ns: Option<i64>,
    #[serde(default)]
    gap_ended_ns: Option<i64>,
}

/// How long after the twin resumes gaps are its own, ns: a restarted subscriber
/// gets each publisher's cache (1-2 s deep) interleaved with live batches, so a
/// bearer whose cache did not reach back to the outage shows a gap there that the
/// switch never had.
const OWN_GAPS_NS: i64 = 5_000_000_000;

fn direction_to(to: Position, cam_rad: f64) -> ThrowDirection {
    ThrowDirection::towards(to).unwrap_or_else(|| direction_from(cam_rad))
}

/// The way a throw from `cam_rad` goes: towards the far end.
fn direction_from(cam_rad: f64) -> ThrowDirection {
    if cam_rad < FRAC_PI_2 {
        ThrowDirection::NormalToReverse
    } else {
        ThrowDirection::ReverseToNormal
    }
}

fn travel(dir: ThrowDirection, start_rad: f64, cam_rad: f64) -> f64 {
    match dir {
        ThrowDirection::NormalToReverse => cam_rad - start_rad,
        ThrowDirection::ReverseToNormal => start_rad - cam_rad,
    }
}

fn target(dir: ThrowDirection) -> f64 {
    match dir {
        ThrowDirection::NormalToReverse => PI,
        ThrowDirection::ReverseToNormal => 0.0,
    }
}

/// What the detector needs of the model at a step, per bearer.
pub struct ModelAt<'a> {
    pub working: &'a [usize],
    /// Per bearer, left out of `working` on the twin's inference, not a report.
    pub presumed_off: &'a [bool],
    /// Per bearer, whether its cam reading can be trusted (not stuck).
    pub cam_ok: &'a [bool],
    pub cam_torque_nm: &'a dyn Fn(usize) -> f64,
}

impl ThrowDetector {
    /// For a switch of `bearers` whose throw takes `nominal_steps` steps.
    pub fn new(bearers: usize, nominal_steps: u64) -> Self {
        Self {
            bearers,
            nominal_steps,
            active: None,
            command: None,
            last_throw_ns: None,
            last_cam_rad: None,
            silent: false,
            resumed: false,
            own_gaps_until_ns: None,
            gap_since_ns: None,
            gap_ended_ns: None,
        }
    }

    pub fn active(&self) -> Option<&ActiveThrow> {
        self.active.as_ref()
    }

    /// The switch reported a throw commanded.
    pub fn commanded(&mut self, c: Commanded) {
        // The throw may already be under way in the telemetry.
        if let Some(a) = &mut self.active
            && a.command.is_none()
            && (c.t_ns - a.started_ns).abs() < COMMAND_WINDOW_NS
        {
            a.command = Some(c);
            return;
        }
        if self
            .last_throw_ns
            .is_some_and(|(from, to)| (from - COMMAND_WINDOW_NS..=to).contains(&c.t_ns))
        {
            return; // the throw it commanded is over already
        }
        self.command = Some(c);
    }

    /// After a restart the twin was down, not the switch: a throw it was following
    /// cannot be judged (its middle is unseen), nor counted against the telemetry.
    pub fn abandon(&mut self) {
        self.active = None;
        self.last_cam_rad = None;
        self.silent = false;
        self.resumed = true;
        self.own_gaps_until_ns = None;
        (self.gap_since_ns, self.gap_ended_ns) = (None, None);
    }

    fn start(&mut self, t_ns: i64, cam_rad: f64, command: Option<Commanded>, driven: bool) -> ThrowDirection {
        self.start_moving(t_ns, cam_rad, 0.0, command, driven)
    }

    /// Start a throw; the motor speed tells its direction when it is first seen
    /// mid-stroke (after a restart), where the cam's half does not (the cam turns
    /// the way the motor does).
    fn start_moving(
        &mut self,
        t_ns: i64,
        cam_rad: f64,
        motor_speed_rad_s: f64,
        command: Option<Commanded>,
        driven: bool,
    ) -> ThrowDirection {
        let direction = match &command {
            Some(c) => direction_to(c.to, cam_rad),
            None if motor_speed_rad_s.abs() > MOVING_MOTOR_RAD_S => {
                if motor_speed_rad_s > 0.0 {
                    ThrowDirection::NormalToReverse
                } else {
                    ThrowDirection::ReverseToNormal
                }
            }
            None => direction_from(cam_rad),
        };
        let n = self.bearers;
        self.active = Some(ActiveThrow {
            started_ns: t_ns,
            direction,
            start_cam_rad: cam_rad,
            command,
            driven,
            from_start: cam_rad.abs() < AT_START_RAD || (cam_rad - PI).abs() < AT_START_RAD,
            seen_in_part: false,
            furthest_at_ns: t_ns,
            furthest_rad: 0.0,
            furthest_by_bearer_rad: vec![f64::NEG_INFINITY; n],
            last_ns: t_ns,
            idle_steps: 0,
            steps: 0,
            missing: vec![0; n],
            unseen_own: vec![0; n],
            out_of_service: vec![false; n],
            presumed_off: vec![false; n],
            peak_current_a: vec![0.0; n],
            energy_j: vec![0.0; n],
            peak_model_cam_torque_nm: vec![0.0; n],
        });
        direction
    }

    fn end(&mut self, outcome: ThrowOutcome, ended_ns: i64, end_cam_rad: f64) -> Option<Ended> {
        if let Some(a) = &self.active {
            self.last_throw_ns = Some((a.started_ns, ended_ns));
        }
        let nominal_steps = self.nominal_steps;
        self.active.take().map(|throw| Ended {
            outcome: if throw.seen_in_part && outcome.moved() {
                ThrowOutcome::Incomplete
            } else {
                outcome
            },
            throw,
            nominal_steps,
            ended_ns,
            end_cam_rad,
        })
    }

    /// The switch's clock stepped by `shift_ns` with its telemetry going on: the
    /// times kept move with it, so a throw under way goes on, timed on one clock.
    pub fn clock_stepped(&mut self, shift_ns: i64) {
        if let Some(a) = &mut self.active {
            a.started_ns += shift_ns;
            a.last_ns += shift_ns;
            if let Some(c) = &mut a.command {
                c.t_ns += shift_ns;
            }
        }
        if let Some(c) = &mut self.command {
            c.t_ns += shift_ns;
        }
        if let Some(a) = &mut self.active {
            a.furthest_at_ns += shift_ns;
        }
        self.gap_since_ns = self.gap_since_ns.map(|t| t + shift_ns);
        self.gap_ended_ns = self.gap_ended_ns.map(|t| t + shift_ns);
        self.last_throw_ns = self.last_throw_ns.map(|(from, to)| (from + shift_ns, to + shift_ns));
        self.own_gaps_until_ns = self.own_gaps_until_ns.map(|t| t + shift_ns);
    }

    /// Every bearer was silent for `slots` steps past the coasting limit: a throw
    /// under way is over, unseen.
    pub fn skipped(&mut self, slots: u64) -> Transitions {
        self.silent = true;
        // What follows is judged from the next samples on, not by this silence.
        (self.gap_since_ns, self.gap_ended_ns) = (None, None);
        let Some(a) = &mut self.active else {
            return Transitions::default();
        };
        a.steps += slots;
        a.missing.iter_mut().for_each(|m| *m += slots);
        let cam = a.start_cam_rad
            + a.furthest_rad
                * if a.direction == ThrowDirection::NormalToReverse {
                    1.0
                } else {
                    -1.0
                };
        // It ended, unseen, after the last instant seen.
        let last = a.last_ns;
        Transitions {
            ended: self.end(ThrowOutcome::Incomplete, last, cam),
            started: None,
        }
    }

    /// One aligned step at `t_ns` (`dt_s` long) with the model's values after it.
    pub fn step(&mut self, t_ns: i64, dt_s: f64, samples: &[Option<Sample>], model: &ModelAt<'_>) -> Transitions {
        let mut tr = Transitions::default();
        let driving = samples
            .iter()
            .flatten()
            .any(|s| matches!(s.drive_status, DriveStatus::Running | DriveStatus::CurrentLimit));
        // The motion as the trusted cams show it: present, and not stuck.
        let cams = || {
            samples
                .iter()
                .enumerate()
                .filter(|(b, _)| model.cam_ok.get(*b).copied().unwrap_or(true))
                .filter_map(|(b, s)| s.map(|s| (b, f64::from(s.cam_angle_rad))))
        };
        let cam = mean(cams().map(|c| c.1));

        // The telemetry came back after every bearer was silent, with the cams
        // moved: a throw happened unseen.
        if let (Some(now), Some(before), true, None) = (cam, self.last_cam_rad, self.silent, &self.active)
            && (now - before).abs() > FRAC_PI_2
        {
            let command = self.command.take();
            self.start(t_ns, before, command, true);
            tr.ended = self.end(ThrowOutcome::Incomplete, t_ns, now);
            if let Some(e) = &mut tr.ended {
                let whole = e.nominal_steps.max(1);
                e.throw.steps = whole;
                e.throw.missing.iter_mut().for_each(|m| *m = whole);
            }
        }

        if self.active.is_none() {
            // A command long past with nothing started by it (its telemetry lost)
            // is over: it starts nothing now.
            self.command.take_if(|c| t_ns - c.t_ns >= COMMAND_WINDOW_NS);
            let due = self.command.as_ref().is_some_and(|c| c.t_ns <= t_ns);
            if driving || due {
                let command = self.command.take_if(|c| (t_ns - c.t_ns).abs() < COMMAND_WINDOW_NS);
                let from = cam.or(self.last_cam_rad).unwrap_or(0.0);
                let speed = mean(samples.iter().flatten().map(|s| f64::from(s.motor_speed_rad_s)));
                tr.started = Some(self.start_moving(t_ns, from, speed.unwrap_or(0.0), command, driving));
                // Nothing seen before it (the twin's start or restart), or the
                // cams moved during a silence of every bearer just before: its
                // start was unseen, however near an end the cams are now.
                let silent = self.silent;
                let unseen = cam.is_some_and(|c| {
                    self.last_cam_rad
                        .is_none_or(|l| silent && (l - c).abs() > UNSEEN_START_RAD)
                });
                if let Some(a) = &mut self.active {
                    a.seen_in_part = unseen;
                }
            }
        }
        if let Some(c) = cam {
            self.last_cam_rad = Some(c);
            self.silent = false;
            if let Some(since) = self.gap_since_ns.take()
                && t_ns - since > UNSEEN_GAP_NS
            {
                self.gap_ended_ns = Some(t_ns);
            }
        } else {
            self.silent = true;
            self.gap_since_ns.get_or_insert(t_ns);
        }
        if std::mem::take(&mut self.resumed) {
            self.own_gaps_until_ns = Some(t_ns.saturating_add(OWN_GAPS_NS));
        }
        let own_gap = self.own_gaps_until_ns.is_some_and(|u| t_ns <= u);
        let Some(a) = &mut self.active else { return tr };
        a.steps += 1;
        for (b, s) in samples.iter().enumerate() {
            if model.presumed_off.get(b).copied().unwrap_or(false) {
                a.presumed_off.resize(samples.len(), false);
                a.presumed_off[b] = true;
            } else if !model.working.contains(&b) {
                a.out_of_service[b] = true;
            }
            let Some(s) = s else {
                if own_gap {
                    a.unseen_own.resize(samples.len(), 0);
                    a.unseen_own[b] += 1;
                } else {
                    a.missing[b] += 1;
                }
                continue;
            };
            a.peak_current_a[b] = a.peak_current_a[b].max(f64::from(s.current_a).abs());
            a.energy_j[b] += f64::from(s.terminal_voltage_v) * f64::from(s.current_a) * dt_s;
            a.peak_model_cam_torque_nm[b] = a.peak_model_cam_torque_nm[b].max((model.cam_torque_nm)(b).abs());
        }
        a.last_ns = t_ns;
        let Some(cam) = cam else { return tr }; // a gap says nothing of the motion
        let travelled = travel(a.direction, a.start_cam_rad, cam);
        a.driven |= driving;
        if travelled > a.furthest_rad {
            a.furthest_at_ns = t_ns;
        }
        a.furthest_rad = a.furthest_rad.max(travelled);
        a.furthest_by_bearer_rad.resize(samples.len(), f64::NEG_INFINITY);
        // Turned back: every trusted cam seen now is well behind its own furthest
        // (per bearer, so a change in which bearers are seen is not a reversal).
        let mut turned_back = true;
        for (b, c) in cams() {
            let t = travel(a.direction, a.start_cam_rad, c);
            let furthest = &mut a.furthest_by_bearer_rad[b];
            *furthest = furthest.max(t);
            turned_back &= *furthest - t > REVERSAL_RAD;
        }
        a.idle_steps = if driving { 0 } else { a.idle_steps + 1 };
        let at_end = cams().all(|(_, c)| (c - target(a.direction)).abs() < AT_END_RAD);

        let outcome = if !a.driven && a.furthest_rad < MOTION_RAD {
            // Commanded, not moving yet: give the drives time to start.
            let waited_s = (t_ns - a.started_ns) as f64 * 1e-9;
            (waited_s > NO_MOTION_S).then_some(ThrowOutcome::DidNotMove)
        } else if at_end && !driving {
            Some(ThrowOutcome::Locked)
        } else if turned_back {
            Some(ThrowOutcome::Reversed)
        } else if a.idle_steps >= END_IDLE_STEPS {
            Some(if at_end {
                ThrowOutcome::Locked
            } else {
                ThrowOutcome::NotLocked
            })
        } else {
            None
        };
        let Some(outcome) = outcome else { return tr };
        // An end the silence of every bearer hid: the cams at the far end with the
        // drives idle as the telemetry came back, turned back since the silence
        // within this throw with no new furthest after it, or the drives stopped
        // within the idle steps that show it.
        let idle_ns = (f64::from(END_IDLE_STEPS + 1) * dt_s * 1e9) as i64;
        let end_unseen = self.gap_ended_ns.is_some_and(|g| match outcome {
            ThrowOutcome::Locked => g == t_ns,
            ThrowOutcome::Reversed => g >= a.furthest_at_ns && g > a.started_ns,
            ThrowOutcome::NotLocked => (0..=idle_ns).contains(&(t_ns - g)),
            ThrowOutcome::DidNotMove | ThrowOutcome::Incomplete => false,
        });
        if end_unseen && let Some(a) = &mut self.active {
            a.seen_in_part = true;
        }
        let ended_ns = if outcome == ThrowOutcome::NotLocked {
            t_ns - (f64::from(END_IDLE_STEPS) * dt_s * 1e9) as i64
        } else {
            t_ns
        };
        tr.ended = self.end(outcome, ended_ns, cam);
        if outcome == ThrowOutcome::Reversed && driving {
            // Turned back under power: a new throw the other way, from here.
            let command = self.command.take_if(|c| (t_ns - c.t_ns).abs() < COMMAND_WINDOW_NS);
            let dir = self.start(t_ns, cam, command, true);
            if let Some(a) = &mut self.active {
                a.seen_in_part = end_unseen;
                // Towards where it is now heading, whatever the cam's half.
                a.direction = (tr.ended.as_ref()).map_or(dir, |e| e.throw.direction.opposite());
                tr.started = Some(a.direction);
            }
        }
        tr
    }
}

/// The mean of `xs`, `None` when there are none.
fn mean(xs: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = xs.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| sum / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    fn at(cam_rad: f64, speed: f32, status: DriveStatus) -> Option<Sample> {
        Some(Sample {
            seq: 0,
            t_ns: 0,
            terminal_voltage_v: 10.0,
            current_a: 5.0,
            motor_speed_rad_s: speed,
            motor_angle_rad: 0.0,
            cam_angle_rad: cam_rad as f32,
            motor_temperature_c: 20.0,
            gearhead_temperature_c: 20.0,
            supply_voltage_v: 110.0,
            drive_status: status,
        })
    }

    /// The switch seen at rest at `cam_rad` for 10 ms, as a twin sees it before a
    /// throw.
    fn at_rest(cam_rad: f64) -> impl Iterator<Item = Option<Sample>> {
        (0..10).map(move |_| at(cam_rad, 0.0, DriveStatus::Idle))
    }

    /// Steps `samples` (one bearer) from `t0`, 1 ms apart; what ended and started.
    fn run(d: &mut ThrowDetector, t0: i64, samples: &[Option<Sample>]) -> (Vec<Ended>, Vec<ThrowDirection>) {
        let torque = |_: usize| 0.0;
        let model = ModelAt {
            working: &[0],
            presumed_off: &[false],
            cam_ok: &[true],
            cam_torque_nm: &torque,
        };
        let (mut ended, mut started) = (Vec::new(), Vec::new());
        for (k, s) in samples.iter().enumerate() {
            let tr = d.step(t0 + k as i64 * MS, 1e-3, std::slice::from_ref(s), &model);
            ended.extend(tr.ended);
            started.extend(tr.started);
        }
        (ended, started)
    }

    #[test]
    fn a_reversal_mid_stroke_ends_one_throw_and_starts_the_other_way() {
        let mut d = ThrowDetector::new(1, 0);
        let out: Vec<_> = at_rest(0.0)
            .chain((0..1000).map(|k| at(1.5 * k as f64 / 1000.0, 100.0, DriveStatus::Running)))
            .collect();
        let back: Vec<_> = (0..1000)
            .map(|k| at(1.5 - 1.5 * k as f64 / 1000.0, -100.0, DriveStatus::Running))
            .chain((0..30).map(|_| at(0.0, 0.0, DriveStatus::Idle)))
            .collect();
        let (e1, s1) = run(&mut d, 0, &out);
        let (e2, s2) = run(&mut d, 1000 * MS, &back);
        assert!(e1.is_empty());
        assert_eq!(s1, vec![ThrowDirection::NormalToReverse]);
        assert_eq!(e2.len(), 2, "{e2:?}");
        assert_eq!(e2[0].outcome, ThrowOutcome::Reversed);
        assert_eq!(s2, vec![ThrowDirection::ReverseToNormal]);
        assert_eq!(e2[1].outcome, ThrowOutcome::Locked);
    }

    #[test]
    fn a_throw_first_seen_under_way_is_incomplete_and_one_from_rest_mid_stroke_is_not() {
        let stroke = |from: f64, k: usize, n: usize| from + (PI - from) * k as f64 / n as f64;
        let tail = |from: f64| -> Vec<_> {
            (0..600)
                .map(|k| at(stroke(from, k, 600), 100.0, DriveStatus::Running))
                .chain((0..30).map(|_| at(PI, 0.0, DriveStatus::Idle)))
                .collect()
        };
        // The twin's first samples, mid-stroke (its start, or a restart).
        let mut d = ThrowDetector::new(1, 2000);
        let (ended, started) = run(&mut d, 0, &tail(1.5));
        assert_eq!(started.len(), 1);
        assert_eq!(ended.len(), 1, "{ended:?}");
        assert_eq!(ended[0].outcome, ThrowOutcome::Incomplete);
        assert!(
            !ended[0]
                .record(
                    &SiteId::new("s").expect("valid"),
                    &SwitchId::new("w").expect("valid"),
                    None
                )
                .locked
        );
        // Near the end it started from, but with nothing seen before it.
        let mut d = ThrowDetector::new(1, 2000);
        let (ended, _) = run(&mut d, 0, &tail(0.07));
        assert_eq!(ended.len(), 1, "{ended:?}");
        assert_eq!(ended[0].outcome, ThrowOutcome::Incomplete);

        // After every bearer was silent while the cams moved (not far enough to
        // have made a whole throw unseen).
        let back = |from: f64, k: usize| from * (1.0 - k as f64 / 600.0);
        let mut d = ThrowDetector::new(1, 2000);
        let whole: Vec<_> = at_rest(0.0)
            .chain((0..600).map(|k| at(PI - back(PI, k), 100.0, DriveStatus::Running)))
            .chain((0..30).map(|_| at(PI, 0.0, DriveStatus::Idle)))
            .chain((0..200).map(|_| None))
            .chain((0..400).map(|k| at(2.2 - 2.2 * k as f64 / 400.0, -100.0, DriveStatus::Running)))
            .chain((0..30).map(|_| at(0.0, 0.0, DriveStatus::Idle)))
            .collect();
        let (ended, _) = run(&mut d, 0, &whole);
        let outcomes: Vec<_> = ended.iter().map(|e| e.outcome).collect();
        assert_eq!(outcomes, [ThrowOutcome::Locked, ThrowOutcome::Incomplete]);

        // Seen at rest mid-stroke, then driven on: seen from its start.
        let mut d = ThrowDetector::new(1, 2000);
        let retry: Vec<_> = (0..50)
            .map(|_| at(1.5, 0.0, DriveStatus::Idle))
            .chain(tail(1.5))
            .collect();
        let (ended, _) = run(&mut d, 0, &retry);
        assert_eq!(ended.len(), 1, "{ended:?}");
        assert_eq!(ended[0].outcome, ThrowOutcome::Locked);
    }

    #[test]
    fn a_silence_long_past_hides_no_failure_after_the_clock_steps_back() {
        // A throw with a silence in it, then the clock steps 20 s back, then a
        // throw that stops short: it did not lock, and says so.
        let mut d = ThrowDetector::new(1, 2000);
        let first: Vec<_> = at_rest(0.0)
            .chain((0..1000).map(|k| at(PI * k as f64 / 2000.0, 100.0, DriveStatus::Running)))
            .chain((0..300).map(|_| None))
            .chain((1300..2000).map(|k| at(PI * k as f64 / 2000.0, 100.0, DriveStatus::Running)))
            .chain(at_rest(PI))
            .collect();
        let (ended, _) = run(&mut d, 0, &first);
        assert_eq!(
            ended.iter().map(|e| e.outcome).collect::<Vec<_>>(),
            [ThrowOutcome::Locked]
        );
        d.clock_stepped(-20_000 * MS);
        let short: Vec<_> = at_rest(PI)
            .chain((0..500).map(|k| at(PI - 1.5 * k as f64 / 500.0, -100.0, DriveStatus::Running)))
            .chain((0..40).map(|_| at(PI - 1.5, 0.0, DriveStatus::Idle)))
            .collect();
        let (ended, _) = run(&mut d, 2_100 * MS - 20_000 * MS, &short);
        assert_eq!(
            ended.iter().map(|e| e.outcome).collect::<Vec<_>>(),
            [ThrowOutcome::NotLocked]
        );
    }

    #[test]
    fn a_gap_never_ends_a_throw_and_a_command_that_moves_nothing_fails() {
        let mut d = ThrowDetector::new(1, 0);
        let samples: Vec<_> = at_rest(0.0)
            .chain((0..800).map(|k| at(0.001 * k as f64, 50.0, DriveStatus::Running)))
            .chain((0..500).map(|_| None))
            .chain((0..1400).map(|k| at(0.8 + 0.0017 * k as f64, 50.0, DriveStatus::Running)))
            .chain((0..5).map(|_| at(PI, 0.0, DriveStatus::Idle)))
            .collect();
        let (ended, _) = run(&mut d, 0, &samples);
        assert_eq!(ended.len(), 1, "{ended:?}");
        assert_eq!(ended[0].outcome, ThrowOutcome::Locked);
        assert!((ended[0].missing_fraction(0) - 500.0 / 2715.0).abs() < 0.01);

        let mut d = ThrowDetector::new(1, 0);
        d.commanded(Commanded {
            t_ns: 10 * MS,
            to: Position::Reverse,
            request_id: None,
        });
        let idle: Vec<_> = (0..1200).map(|_| at(0.0, 0.0, DriveStatus::Tripped)).collect();
        let (ended, started) = run(&mut d, 0, &idle);
        assert_eq!(started, vec![ThrowDirection::NormalToReverse]);
        assert_eq!(ended.len(), 1);
        assert_eq!(ended[0].outcome, ThrowOutcome::DidNotMove);

        // A command whose telemetry never came (3 s lost) starts nothing later,
        // and a command arriving after its throw has ended is no new throw.
        let mut d = ThrowDetector::new(1, 0);
        d.commanded(Commanded {
            t_ns: 0,
            to: Position::Reverse,
            request_id: None,
        });
        let idle: Vec<_> = (0..3000).map(|_| at(0.0, 0.0, DriveStatus::Idle)).collect();
        let (ended, started) = run(&mut d, 3000 * MS, &idle);
        assert!(ended.is_empty() && started.is_empty(), "{ended:?}");
        let throw: Vec<_> = (0..1000)
            .map(|k| at(PI * k as f64 / 1000.0, 50.0, DriveStatus::Running))
            .chain((0..5).map(|_| at(PI, 0.0, DriveStatus::Idle)))
            .collect();
        let (ended, _) = run(&mut d, 10_000 * MS, &throw);
        assert_eq!(ended.len(), 1);
        d.commanded(Commanded {
            t_ns: 10_000 * MS,
            to: Position::Reverse,
            request_id: None,
        });
        let (ended, started) = run(&mut d, 11_005 * MS, &idle);
        assert!(ended.is_empty() && started.is_empty(), "{ended:?}");
    }
}
