//! What a twin keeps of its telemetry. A switch is idle well over 99 % of the
//! day and what maintainers read is each throw's curves, so: every throw whole
//! at full rate, from a margin before it to a margin after it, with the model
//! beside each sample; and for all the time, throws included, a summary (mean,
//! min, max of every channel) per bearer per interval. A raw copy of every row
//! is handed on only when the service keeps a raw ring for diagnosis.

use repoint_api::BearerNumber;
use std::collections::VecDeque;

use crate::TwinOutput;
use crate::records::{Channel, Stat, Summary, TelemetryRow, ThrowRecord, ThrowRecording};

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordParams {
    /// Kept before a throw's first instant, s.
    pub margin_before_s: f64,
    /// Kept after a throw's end, s.
    pub margin_after_s: f64,
    /// The summaries' interval, s.
    pub summary_interval_s: f64,
    /// Longest recording, s: a throw stalled for minutes is kept for this long
    /// (its summaries go on).
    pub max_recording_s: f64,
    /// Hand on every row as well (the service's raw ring; set from its
    /// `raw_ring_minutes`, never from the `[record]` section).
    #[serde(skip)]
    pub raw_rows: bool,
}

impl Default for RecordParams {
    fn default() -> Self {
        Self {
            margin_before_s: 0.5,
            margin_after_s: 0.5,
            summary_interval_s: 1.0,
            max_recording_s: 30.0,
            raw_rows: false,
        }
    }
}

impl RecordParams {
    /// Check the settings; the error names the field.
    pub fn validate(&self) -> Result<(), repoint_plant::ParamError> {
        let bad = |f: &'static str, r: &str| Err(repoint_plant::ParamError::new(f, r));
        if !(0.0..=10.0).contains(&self.margin_before_s) {
            return bad("margin_before_s", "must be 0 to 10 s");
        }
        if !(0.0..=10.0).contains(&self.margin_after_s) {
            return bad("margin_after_s", "must be 0 to 10 s");
        }
        if !(0.01..=3600.0).contains(&self.summary_interval_s) {
            return bad("summary_interval_s", "must be 0.01 to 3600 s");
        }
        if !(1.0..=600.0).contains(&self.max_recording_s) {
            return bad("max_recording_s", "must be 1 to 600 s");
        }
        Ok(())
    }
}

/// A throw being recorded.
#[derive(Debug)]
struct Capture {
    from_ns: i64,
    /// Set when the throw ended: its record, and the end of the margin after it.
    ended: Option<(ThrowRecord, i64)>,
    rows: Vec<TelemetryRow>,
    truncated: bool,
}

/// Running sums of one bearer's interval, every channel in `Channel::ALL`'s order.
#[derive(Debug, Clone)]
struct Acc {
    t_ns: i64,
    samples: u32,
    /// Rows with the model's values (a late sample has none).
    modelled: u32,
    sum: [f64; 13],
    min: [f64; 13],
    max: [f64; 13],
}

impl Acc {
    fn new(t_ns: i64) -> Self {
        Self {
            t_ns,
            samples: 0,
            modelled: 0,
            sum: [0.0; 13],
            min: [f64::INFINITY; 13],
            max: [f64::NEG_INFINITY; 13],
        }
    }

    fn add(&mut self, r: &TelemetryRow) {
        const M: usize = Channel::MEASURED;
        self.samples += 1;
        let (sum, min, max) = (&mut self.sum, &mut self.min, &mut self.max);
        Self::fold(
            &mut sum[..M],
            &mut min[..M],
            &mut max[..M],
            &Channel::measured_values(&r.sample),
        );
        // The model is not validated as a sample is: a step that gave a NaN is
        // left out of the summary rather than spoil the interval's mean.
        if let Some(m) = &r.model
            && let model = Channel::model_values(m)
            && model.iter().all(|v| v.is_finite())
        {
            self.modelled += 1;
            Self::fold(&mut sum[M..], &mut min[M..], &mut max[M..], &model);
        }
    }

    /// Values into sums and extremes. Comparisons, not `f64::min`: the values
    /// are finite (a validated sample's, a finite model's), and `min`'s NaN
    /// handling costs a compare and a blend per channel on a path taken for
    /// every bearer-sample.
    fn fold(sum: &mut [f64], min: &mut [f64], max: &mut [f64], values: &[f64]) {
        for (i, &v) in values.iter().enumerate() {
            sum[i] += v;
            min[i] = if v < min[i] { v } else { min[i] };
            max[i] = if v > max[i] { v } else { max[i] };
        }
    }

    fn summary(&self, switch_key: i64, bearer: BearerNumber, interval_ns: i64) -> Summary {
        let mut stats = [None; 13];
        for (i, s) in stats.iter_mut().enumerate() {
            let n = if i < Channel::MEASURED {
                self.samples
            } else {
                self.modelled
            };
            if n > 0 {
                *s = Some(Stat {
                    mean: self.sum[i] / f64::from(n),
                    min: self.min[i],
                    max: self.max[i],
                });
            }
        }
        Summary {
            switch_key,
            bearer,
            t_ns: self.t_ns,
            interval_ns,
            samples: self.samples,
            stats,
        }
    }
}

/// Kept in the ring beyond the margin before, ns.
const RING_SLACK_NS: i64 = 50_000_000;
/// How long an interval stays open after it ends, for samples that come late.
const SUMMARY_GRACE_NS: i64 = 500_000_000;

pub struct Recorder {
    p: RecordParams,
    switch_key: i64,
    interval_ns: i64,
    /// `p`'s longest recording and margins, ns (worked out once, not per row).
    max_ns: i64,
    before_ns: i64,
    after_ns: i64,
    /// The last `margin_before_s` of rows, oldest first.
    before: VecDeque<TelemetryRow>,
    /// Each of those rows' time, apart: trimming the ring then reads only this
    /// (a twin's ring is ~180 kB, so hundreds of twins' rings are not in cache,
    /// and reading its oldest row to trim it was a cache miss per row).
    before_t_ns: VecDeque<i64>,
    /// The throw under way, and those ended whose margin after is still running.
    active: Option<Capture>,
    ending: Vec<Capture>,
    /// Open intervals per bearer, oldest first.
    open: Vec<VecDeque<Acc>>,
}

impl Recorder {
    pub fn new(bearers: usize, switch_key: i64, p: RecordParams) -> Self {
        Self {
            interval_ns: Self::ns(p.summary_interval_s),
            max_ns: Self::ns(p.max_recording_s),
            before_ns: Self::ns(p.margin_before_s),
            after_ns: Self::ns(p.margin_after_s),
            p,
            switch_key,
            before: VecDeque::new(),
            before_t_ns: VecDeque::new(),
            active: None,
            ending: Vec::new(),
            open: vec![VecDeque::new(); bearers],
        }
    }

    fn ns(s: f64) -> i64 {
        (s * 1e9).round() as i64
    }

    /// Take one row (stepped, or stored late with no model).
    pub fn row(&mut self, r: TelemetryRow, out: &mut TwinOutput) {
        self.summarise(&r);
        let t = r.sample.t_ns;
        let max_ns = self.max_ns;
        for c in self.active.iter_mut().chain(self.ending.iter_mut()) {
            let within = c.ended.as_ref().is_none_or(|e| t <= e.1);
            if within && t >= c.from_ns {
                if t - c.from_ns <= max_ns {
                    c.rows.push(r);
                } else {
                    c.truncated = true;
                }
            }
        }
        if self.p.margin_before_s > 0.0 {
            // Slack for the bearers' own clocks: a throw's window is on the
            // twin's time grid, each row on its bearer's jittered time.
            let keep_from = t - self.before_ns - RING_SLACK_NS;
            while self.before_t_ns.front().is_some_and(|&o| o < keep_from) {
                self.before_t_ns.pop_front();
                self.before.pop_front();
            }
            self.before_t_ns.push_back(t);
            self.before.push_back(r);
        }
        if self.p.raw_rows {
            out.rows.push(r);
        }
    }

    fn summarise(&mut self, r: &TelemetryRow) {
        let Some(open) = self.open.get_mut(r.bearer.index()) else {
            return;
        };
        let (t, interval) = (r.sample.t_ns, self.interval_ns);
        // The open interval's bounds, not a division a row (a 64-bit divide
        // costs tens of cycles, more than the sums).
        match open.iter_mut().find(|a| a.t_ns <= t && t - a.t_ns < interval) {
            Some(a) => a.add(r),
            None => {
                let start = t.div_euclid(interval) * interval;
                let mut a = Acc::new(start);
                a.add(r);
                let at = open.iter().position(|o| o.t_ns > start).unwrap_or(open.len());
                open.insert(at, a);
            }
        }
    }

    /// The switch's clock stepped by `shift_ns` (its telemetry going on): what is
    /// kept is moved onto the new clock, so the recording of the throw under way
    /// is whole, on one. Throws already ended (their records handed on, on the
    /// old clock) are sealed now, their margin after cut short at the step.
    pub fn clock_stepped(&mut self, shift_ns: i64, out: &mut TwinOutput) {
        for c in self.ending.drain(..) {
            out.recordings.extend(Self::seal(c));
        }
        if let Some(c) = &mut self.active {
            c.from_ns += shift_ns;
            c.rows.iter_mut().for_each(|r| r.sample.t_ns += shift_ns);
        }
        self.before.iter_mut().for_each(|r| r.sample.t_ns += shift_ns);
        self.before_t_ns.iter_mut().for_each(|t| *t += shift_ns);
    }

    /// A throw started at `t_ns`: its recording begins with the margin before.
    pub fn throw_started(&mut self, t_ns: i64) {
        let from_ns = t_ns - self.before_ns;
        self.active = Some(Capture {
            from_ns,
            ended: None,
            rows: self
                .before
                .iter()
                .filter(|r| r.sample.t_ns >= from_ns)
                .cloned()
                .collect(),
            truncated: false,
        });
    }

    /// The throw under way ended; it is handed on when the margin after has passed.
    pub fn throw_ended(&mut self, record: ThrowRecord, reference: bool) {
        let until = record.ended_ns + self.after_ns;
        let mut c = self.active.take().unwrap_or(Capture {
            // A throw seen only as it ended (telemetry came back with the cams moved).
            from_ns: record.started_ns - self.before_ns,
            ended: None,
            rows: Vec::new(),
            truncated: false,
        });
        let record = ThrowRecord {
            reference,
            recorded: true,
            ..record
        };
        c.ended = Some((record, until));
        self.ending.push(c);
    }

    /// The instant `t_ns` was stepped: hand on what is complete.
    pub fn tick(&mut self, t_ns: i64, out: &mut TwinOutput) {
        if !self.ending.is_empty() {
            let mut i = 0;
            while i < self.ending.len() {
                if self.ending[i].ended.as_ref().is_some_and(|e| t_ns > e.1) {
                    let c = self.ending.swap_remove(i);
                    out.recordings.extend(Self::seal(c));
                } else {
                    i += 1;
                }
            }
        }
        let due = t_ns - self.interval_ns - SUMMARY_GRACE_NS;
        for (b, open) in self.open.iter_mut().enumerate() {
            while open.front().is_some_and(|a| a.t_ns <= due) {
                if let Some(a) = open.pop_front() {
                    out.summaries
                        .push(a.summary(self.switch_key, BearerNumber::at(b), self.interval_ns));
                }
            }
        }
    }

    /// Hand on everything (shutdown): ended throws with what they have of their
    /// margin after, and every open interval. A throw still under way is not
    /// kept whole (the restarted twin takes it up afresh); its samples are in
    /// the summaries.
    pub fn flush(&mut self, out: &mut TwinOutput) {
        for c in self.ending.drain(..) {
            out.recordings.extend(Self::seal(c));
        }
        for (b, open) in self.open.iter_mut().enumerate() {
            for a in open.drain(..) {
                out.summaries
                    .push(a.summary(self.switch_key, BearerNumber::at(b), self.interval_ns));
            }
        }
    }

    /// Forget a throw under way (the twin restored from a checkpoint).
    pub fn abandon(&mut self) {
        self.active = None;
    }

    fn seal(c: Capture) -> Option<ThrowRecording> {
        let (record, until) = c.ended?;
        let mut rows = c.rows;
        rows.sort_by_key(|r| (r.bearer, r.sample.t_ns));
        rows.dedup_by_key(|r| (r.bearer, r.sample.t_ns));
        Some(ThrowRecording {
            record,
            from_ns: c.from_ns,
            to_ns: until,
            rows,
            truncated: c.truncated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::ModelValues;
    use repoint_api::{DriveStatus, Sample, SiteId, SwitchId};
    use repoint_estimator::ThrowOutcome;

    fn row(bearer: u8, t_ns: i64, current_a: f32) -> TelemetryRow {
        TelemetryRow {
            switch_key: 7,
            bearer: BearerNumber::new(bearer).expect("valid"),
            sample: Sample {
                seq: t_ns as u64,
                t_ns,
                terminal_voltage_v: 0.0,
                current_a,
                motor_speed_rad_s: 0.0,
                motor_angle_rad: 0.0,
                cam_angle_rad: 0.0,
                motor_temperature_c: 20.0,
                gearhead_temperature_c: 20.0,
                supply_voltage_v: 48.0,
                drive_status: DriveStatus::Idle,
            },
            model: (t_ns % 3 != 0).then_some(ModelValues {
                current_a: f64::from(current_a) * 2.0,
                motor_speed_rad_s: 0.0,
                cam_angle_rad: 0.0,
                cam_torque_nm: 1.0,
            }),
        }
    }

    fn record(started_ns: i64, ended_ns: i64) -> ThrowRecord {
        ThrowRecord {
            id: None,
            reference: false,
            recorded: false,
            site: SiteId::new("s").expect("valid"),
            switch: SwitchId::new("w").expect("valid"),
            started_ns,
            ended_ns,
            direction: repoint_api::ThrowDirection::NormalToReverse,
            outcome: ThrowOutcome::Locked,
            duration_s: 0.0,
            locked: true,
            detected_locked: None,
            commanded_ns: None,
            request_id: None,
            peak_current_a: 0.0,
            electrical_energy_j: 0.0,
            bearers: vec![],
        }
    }

    const MS: i64 = 1_000_000;

    #[test]
    fn summaries_are_the_mean_min_and_max_of_each_interval_computed_directly() {
        let mut r = Recorder::new(2, 7, RecordParams::default());
        let mut out = TwinOutput::default();
        let mut rows: Vec<TelemetryRow> = (0..3000)
            .flat_map(|i| [row(1, i * MS, (i % 17) as f32 * 0.1), row(2, i * MS, -(i as f32))])
            .collect();
        // A model step gone NaN (the model is not validated as a sample is) is
        // left out, not allowed to spoil the interval.
        for x in rows.iter_mut().step_by(11) {
            if let Some(m) = &mut x.model {
                *m = ModelValues {
                    current_a: f64::NAN,
                    motor_speed_rad_s: f64::NAN,
                    cam_angle_rad: f64::NAN,
                    cam_torque_nm: f64::NAN,
                };
            }
        }
        for x in &rows {
            r.row(*x, &mut out);
            r.tick(x.sample.t_ns, &mut out);
        }
        r.flush(&mut out);
        assert_eq!(out.summaries.len(), 6);
        for s in &out.summaries {
            let mine: Vec<&TelemetryRow> = rows
                .iter()
                .filter(|x| x.bearer == s.bearer && x.sample.t_ns / 1_000_000_000 == s.t_ns / 1_000_000_000)
                .collect();
            assert_eq!(s.samples as usize, mine.len());
            for c in Channel::ALL {
                let v: Vec<f64> = mine.iter().filter_map(|x| c.of(&x.sample, x.model.as_ref())).collect();
                assert!(!v.is_empty(), "{c:?}");
                let st = s.stats[c.index()].expect("present");
                assert!((st.mean - v.iter().sum::<f64>() / v.len() as f64).abs() < 1e-9);
                assert_eq!(st.min, v.iter().copied().fold(f64::INFINITY, f64::min));
                assert_eq!(st.max, v.iter().copied().fold(f64::NEG_INFINITY, f64::max));
            }
        }
        assert!(out.rows.is_empty(), "no raw rows unless the ring is on");
    }

    #[test]
    fn a_throw_is_kept_from_the_margin_before_to_the_margin_after_in_order() {
        let mut r = Recorder::new(1, 7, RecordParams::default());
        let mut out = TwinOutput::default();
        for i in 0..5000 {
            let t = i * MS;
            r.row(row(1, t, 1.0), &mut out);
            if i == 2000 {
                r.throw_started(t);
            }
            if i == 4000 {
                r.throw_ended(record(2000 * MS, t), true);
            }
            r.tick(t, &mut out);
        }
        assert_eq!(out.recordings.len(), 1);
        let rec = &out.recordings[0];
        assert_eq!((rec.from_ns, rec.to_ns), (1500 * MS, 4500 * MS));
        let ts: Vec<i64> = rec.rows.iter().map(|x| x.sample.t_ns).collect();
        assert_eq!(ts, (1500..=4500).map(|i| i * MS).collect::<Vec<_>>());
        assert!(rec.record.reference && rec.record.recorded && !rec.truncated);
    }
}
