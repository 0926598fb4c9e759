//! Puts every bearer's samples on one time grid, by `t_ns`, so a step of the
//! model takes the samples of all bearers for one instant.
//!
//! Slot `k` is the instant `origin + k·period`; a sample goes to the nearest slot
//! (jitter under half a period is absorbed). A slot is released when each bearer
//! has filled it or is known not to: its own stream has gone a reorder window past
//! the slot (a hole in it: a lost or dropped batch), or another bearer is a
//! silence window past it (this bearer has stopped: a sensor out, or its batches
//! still on their way, as when a restarted subscriber gets each publisher's cache
//! in turn). The bearers still missing then have an explicit gap there. A sample for a slot already
//! released is late: it is handed back to be stored, and counted, but never stepped.
//! A run of slots with no bearer at all is coasted through for at most
//! `max_coast` slots; past that the grid skips to the next data (the twin is told
//! how far), so an hour's silence costs nothing. A timestamp far off the grid
//! moves it only when ten in a row confirm the clock jumped. A jump in the
//! middle of a motion whose samples go on from the bearer's last sequence number
//! (a batch or two lost at most) and from its last cam angle is the clock stepping, not the
//! telemetry stopping, however small (from `STEP_SLOTS`): the grid steps with it
//! and nothing is missing. At rest the two cannot be told apart: a jump of
//! `clock_jump_s` or more is a silence (ahead) or a new grid (back), a smaller
//! one is taken as stamped.
//!
//! Assumption (not in the paper): the bearers of one switch share one clock (one
//! controller samples them), so equal `t_ns` means the same instant.

use std::collections::VecDeque;

use repoint_api::Sample;
use serde::{Deserialize, Serialize};

use crate::{BearerQuality, RecentQuality};

/// Sequencing settings, from the service's `sample_rate_hz` and `[sequencer]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SequencerParams {
    /// How far a bearer's own stream may run past a hole in it before the hole
    /// counts as missing, s: batches reordered within it are put back in order.
    pub reorder_window_s: f64,
    /// How far another bearer may run ahead of a bearer that has sent nothing newer
    /// before that one counts as missing, s: longer than a publisher's cache (1 s)
    /// takes to be replayed to a subscriber that (re)joins.
    pub silence_window_s: f64,
    /// Longest silence of every bearer the model coasts through step by step, s;
    /// beyond it the grid skips to the next data.
    pub max_coast_s: f64,
    /// Samples this far off the grid, ten in a row from one bearer, mean its clock
    /// jumped even at rest: back, the grid starts again; ahead, every bearer was
    /// silent, s. (Mid-motion a stream going on is followed from `STEP_SLOTS`.)
    pub clock_jump_s: f64,
}

impl Default for SequencerParams {
    fn default() -> Self {
        Self {
            // Ten batches of 10 at 1 kHz: beyond any scheduling delay on one host,
            // short beside a 2 s throw.
            reorder_window_s: 0.1,
            silence_window_s: 2.0,
            max_coast_s: 2.0,
            clock_jump_s: 5.0,
        }
    }
}

impl SequencerParams {
    pub fn validate(&self) -> Result<(), String> {
        let check = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("`{name}`: must be within {lo} to {hi} s, got {v}"))
            }
        };
        check("sequencer.reorder_window_s", self.reorder_window_s, 0.0, 10.0)?;
        check(
            "sequencer.silence_window_s",
            self.silence_window_s,
            self.reorder_window_s,
            60.0,
        )?;
        check("sequencer.max_coast_s", self.max_coast_s, 0.0, 60.0)?;
        check("sequencer.clock_jump_s", self.clock_jump_s, 0.1, 3600.0)
    }
}

/// What the sequencer hands the twin, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Released {
    /// One instant: each bearer's sample, or `None` (a gap), at slot time `t_ns`.
    Step { t_ns: i64, samples: Vec<Option<Sample>> },
    /// Every bearer was silent for `slots` slots beyond the coasting limit (or the
    /// clock jumped back): the grid moved on without stepping them.
    Skipped { slots: u64 },
    /// A sample of bearer `bearer` (0-based) that came after its instant was
    /// stepped: to be stored, not stepped.
    Late { bearer: usize, sample: Sample },
    /// The switch's clock stepped by `shift_ns` while its telemetry went on (no
    /// sequence number skipped): the grid's times from here on are `shift_ns`
    /// from where they would have been, and nothing was missed.
    ClockStepped { shift_ns: i64 },
}

#[derive(Debug, Clone, PartialEq)]
pub struct Sequencer {
    period_ns: f64,
    /// Its reciprocal: a sample's slot by a multiply, not a divide.
    per_period_ns: f64,
    /// The windows of `params` in slots, worked out once (not per sample).
    windows: Windows,
    /// Time of slot 0, ns; set by the first sample.
    origin_ns: Option<i64>,
    /// A time on the grid, kept over restarts so the grid's phase is the switch
    /// clock's, not that of the first sample after a restart.
    phase_ns: Option<i64>,
    /// The next slot to release; `held[0]` is that slot.
    next: i64,
    held: VecDeque<Vec<Option<Sample>>>,
    /// Per bearer, whether each of the last `HISTORY` released slots had its
    /// sample: a late copy of a stepped sample is a duplicate.
    stepped: Vec<Stepped>,
    /// All-silent slots released in a row.
    silent_run: u64,
    /// Per bearer, the newest slot it has filled.
    newest: Vec<i64>,
    /// Per bearer, where its samples fall on the grid, ns: tracked from each
    /// sample, so one jittered sample cannot round to a neighbour's slot however
    /// near half a period the bearer samples. `None` after its publisher restarts
    /// (a restarted controller samples at a phase of its own), after a restore
    /// and after a clock jump: learnt again from the next sample, on another
    /// bearer's phase where they agree. A bearer starts on the grid's own phase
    /// (the bearers of a switch are sampled together), and one whose clock
    /// drifts slips a slot once its phase is more than `PHASE_WRAP` of a period
    /// off (each bearer at its own moment: a drifting switch has a few instants
    /// with one bearer a slot from the other).
    phase_offset_ns: Vec<Option<i64>>,
    /// Slot vectors handed back after stepping, for reuse (no allocation per instant).
    spare: Vec<Vec<Option<Sample>>>,
    /// Per bearer, samples `clock_jump_s` off the grid or `STEP_SLOTS` off where
    /// their sequence numbers put them, in sequence order, until enough confirm a
    /// jump.
    off_grid: Vec<Vec<Sample>>,
    /// Samples at or before this time were stepped before a restart (a publisher's
    /// cache replays them to the new subscriber): repeats.
    seen_until_ns: Option<i64>,
    /// The last step of the switch's clock, while samples stamped before it may
    /// still come (another bearer's batch, reordered): those are re-timed onto
    /// the new clock.
    clock_step: Option<ClockStep>,
    /// Per bearer, the slot of its newest sample (by sequence number) on this
    /// grid, late or not: where its stream going on puts the next ones.
    anchor: Vec<Option<Anchor>>,
    quality: Vec<BearerQuality>,
    /// Each bearer's recent window, summed into its `quality`.
    recent: RecentWindow,
}

/// Buckets the recent window is counted in: it reaches back between 9 and 10
/// of them.
const RECENT_BUCKETS: usize = 10;

/// The bearers' instants over the last `RECENT_WINDOW_S`, counted in buckets
/// of released slots, not of times: a clock that steps or starts again does not
/// move it. Kept in a checkpoint, so a restart forgets nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecentWindow {
    bucket_slots: u64,
    /// The bucket the next released slot falls in, and how many more it takes.
    bucket: u64,
    left: u64,
    /// Per bearer, `RECENT_BUCKETS` of: its number + 1 (0: not used yet),
    /// stepped, missing.
    buckets: Vec<Vec<(u64, u64, u64)>>,
}

impl RecentWindow {
    fn new(bearers: usize, sample_rate_hz: f64) -> Self {
        let bucket_slots = ((crate::RECENT_WINDOW_S / RECENT_BUCKETS as f64) * sample_rate_hz)
            .round()
            .max(1.0) as u64;
        Self {
            bucket_slots,
            bucket: 0,
            left: bucket_slots,
            buckets: vec![vec![(0, 0, 0); RECENT_BUCKETS]; bearers],
        }
    }

    /// Empty, as a new twin's.
    fn clear(&mut self) {
        (self.bucket, self.left) = (0, self.bucket_slots);
        self.buckets.iter_mut().flatten().for_each(|k| *k = (0, 0, 0));
    }

    /// One of this grid's (its bucket size, its bearers), whole.
    fn fits(&self, bucket_slots: u64, bearers: usize) -> bool {
        self.bucket_slots == bucket_slots
            && (1..=bucket_slots).contains(&self.left)
            && self.buckets.len() == bearers
            && self.buckets.iter().all(|b| b.len() == RECENT_BUCKETS)
    }
}

/// The most a cam angle may move from one sample to the next for a bearer's
/// stream to go on where it was, rad (a 2 s throw's cam turns some 2 mrad a
/// millisecond).
const CONTINUED_CAM_RAD: f32 = 0.05;

/// A step of the switch's clock by `shift_ns` at `at_ns` (old clock): a sample
/// of a bearer with an anchor is on the clock that puts it nearer the slot its
/// sequence number says (a bearer lagging the others, or a batch reordered,
/// still brings the old clock's); any other, stamped within
/// `old_from_ns..at_ns`, was sampled before the step, while the newest sample
/// placed is short of `until_ns` (new clock). Kept a silence and a reorder
/// window longer, and until every bearer with an anchor has one in or past the
/// step's `slot` (a bearer whose link stalled still brings the old clock's),
/// or the grid is that far past it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ClockStep {
    shift_ns: i64,
    at_ns: i64,
    slot: i64,
    old_from_ns: i64,
    until_ns: i64,
}

/// A bearer's newest sample on the grid and its slot.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Anchor {
    slot: i64,
    sample: Sample,
}

/// The most samples between a bearer's anchor and the first of a run off the
/// grid for its stream to go on from the anchor (a batch or two lost at the
/// step; at least a reorder window's).
const CONTINUED_SAMPLES: u64 = 21;

/// The fastest a cam turns in a throw, rad/s: how far it may have gone between
/// an anchor and a run a few samples on. Assumption (not in the paper): a
/// minimum-jerk quarter turn in 0.6 s peaks at 1.875·(π/2)/0.6 = 4.9 rad/s,
/// faster than any throw plan here (2 s: 1.5 rad/s).
const MAX_CAM_RATE_RAD_S: f64 = 5.0;

/// Whether a sample's motor turns (the throw detector's threshold).
fn turning(s: &Sample) -> bool {
    f64::from(s.motor_speed_rad_s.abs()) > crate::throws::MOVING_MOTOR_RAD_S
}

/// How long before a clock step samples are taken for the old clock's, and how
/// long after it they still are: this fraction of the step, and at least the
/// silence and reorder windows (as far as a bearer may lag the others); for a
/// clock gone back, at most `CLOCK_STEP_KEPT_BACK` of the step, so the window
/// closes (by the newest sample placed) well before the new clock's times reach
/// the old one's.
const CLOCK_STEP_KEPT: f64 = 0.25;
const CLOCK_STEP_KEPT_BACK: f64 = 0.4;

/// `SequencerParams`' windows in slots of the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Windows {
    reorder: i64,
    silence: i64,
    coast: i64,
    jump: i64,
    jump_ns: i64,
}

/// `x` rounded half away from zero, as `f64::round`, inline: without SSE4.1
/// (not in the baseline x86-64 target) `round` is a libm call, twice a sample.
fn round_ns(x: f64) -> i64 {
    (x + 0.5f64.copysign(x)) as i64
}

/// Samples in a row off the grid that confirm the bearer's clock jumped.
const JUMP_SAMPLES: usize = 10;

/// The smallest clock step followed, in slots: a sample going on from its
/// bearer's last sequence number this far from the slot that number puts it in.
/// A stream that goes on cannot be that far off by jitter (half a period) or a
/// drifting clock (a slot at a time); a smaller step is a short gap ahead or a
/// few late samples back.
const STEP_SLOTS: i64 = 10;

/// A bearer's phase beyond this fraction of a period slips a slot: past half, so
/// one that samples near half a period does not slip back and forth.
const PHASE_WRAP: f64 = 0.625;

/// How much of each sample's offset from its bearer's phase the phase follows:
/// enough to follow a restarted controller's first samples' jitter out within
/// tens of samples, little enough that one sample's jitter moves it a sixteenth.
const PHASE_GAIN: i64 = 16;

/// Slot vectors kept for reuse: more than a batch's worth per bearer.
const SPARE_SLOTS: usize = 64;

/// Released slots remembered for telling duplicates from late samples: 8 s at
/// 1 kHz, longer than a publisher cache takes to recover a batch twice.
const HISTORY: i64 = 8192;

/// One bit per slot, in a ring of `HISTORY`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Stepped(Vec<u64>);

impl Default for Stepped {
    fn default() -> Self {
        Self(vec![0; HISTORY as usize / 64])
    }
}

impl Stepped {
    fn index(slot: i64) -> (usize, u32) {
        let i = slot.rem_euclid(HISTORY) as usize;
        (i / 64, (i % 64) as u32)
    }

    fn get(&self, slot: i64) -> bool {
        let (w, bit) = Self::index(slot);
        self.0[w] >> bit & 1 == 1
    }

    fn set(&mut self, slot: i64, on: bool) {
        let (w, bit) = Self::index(slot);
        self.0[w] = self.0[w] & !(1 << bit) | u64::from(on) << bit;
    }

    fn clear(&mut self) {
        self.0.iter_mut().for_each(|w| *w = 0);
    }
}

impl BearerQuality {
    /// `s` taken: its sequence number the newest if it is (`newer`), its time the latest.
    fn seen(&mut self, s: &Sample, newer: bool) {
        if newer {
            self.last_seq = Some(s.seq);
        }
        self.last_t_ns = Some(self.last_t_ns.map_or(s.t_ns, |t| t.max(s.t_ns)));
    }
}

impl Sequencer {
    pub fn new(bearers: usize, sample_rate_hz: f64, params: SequencerParams) -> Self {
        let period_ns = 1e9 / sample_rate_hz;
        let slots = |s: f64| (s * 1e9 / period_ns).round() as i64;
        Self {
            windows: Windows {
                reorder: slots(params.reorder_window_s),
                silence: slots(params.silence_window_s),
                coast: (params.max_coast_s * 1e9 / period_ns) as i64,
                jump: slots(params.clock_jump_s),
                jump_ns: (params.clock_jump_s * 1e9) as i64,
            },
            period_ns,
            per_period_ns: 1.0 / period_ns,
            origin_ns: None,
            phase_ns: None,
            next: 0,
            held: VecDeque::new(),
            stepped: vec![Stepped::default(); bearers],
            silent_run: 0,
            newest: vec![i64::MIN; bearers],
            phase_offset_ns: vec![Some(0); bearers],
            spare: Vec::new(),
            off_grid: vec![Vec::new(); bearers],
            seen_until_ns: None,
            clock_step: None,
            anchor: vec![None; bearers],
            quality: vec![BearerQuality::default(); bearers],
            recent: RecentWindow::new(bearers, sample_rate_hz),
        }
    }

    /// Count `n` released slots into each bearer's recent window, with its sample
    /// where `samples` has it (`None`: a skip, no bearer's).
    fn count_recent(&mut self, mut n: u64, samples: Option<&[Option<Sample>]>) {
        let period_s = self.period_ns * 1e-9;
        let w = &mut self.recent;
        // Of a run longer than the window, only its end is in it.
        let window = w.bucket_slots * RECENT_BUCKETS as u64;
        if n > window {
            let at = n - window + w.bucket_slots - w.left;
            (w.bucket, w.left) = (w.bucket + at / w.bucket_slots, w.bucket_slots - at % w.bucket_slots);
            n = window;
        }
        while n > 0 {
            let take = n.min(w.left);
            for (b, (q, buckets)) in self.quality.iter_mut().zip(&mut w.buckets).enumerate() {
                let r = &mut q.recent;
                let k = &mut buckets[(w.bucket % RECENT_BUCKETS as u64) as usize];
                if k.0 != w.bucket + 1 {
                    // A bucket a window old: out of the window.
                    (r.stepped, r.missing) = (r.stepped - k.1, r.missing - k.2);
                    *k = (w.bucket + 1, 0, 0);
                }
                if samples.is_some_and(|s| s[b].is_some()) {
                    (k.1, r.stepped) = (k.1 + take, r.stepped + take);
                } else {
                    (k.2, r.missing) = (k.2 + take, r.missing + take);
                }
                r.span_s = (r.stepped + r.missing) as f64 * period_s;
            }
            n -= take;
            w.left -= take;
            if w.left == 0 {
                (w.bucket, w.left) = (w.bucket + 1, w.bucket_slots);
            }
        }
    }

    /// The recent window, for a checkpoint.
    pub fn recent_window(&self) -> &RecentWindow {
        &self.recent
    }

    pub fn bearers(&self) -> usize {
        self.quality.len()
    }

    pub fn quality(&self) -> &[BearerQuality] {
        &self.quality
    }

    fn slot_time(&self, slot: i64) -> i64 {
        self.origin_ns.unwrap_or(0) + round_ns(slot as f64 * self.period_ns)
    }

    /// Take bearer `b`'s (0-based) validated sample; what it releases goes to `out`.
    pub fn push(&mut self, b: usize, s: Sample, out: &mut Vec<Released>) {
        if b >= self.quality.len() {
            return;
        }
        let mut s = s;
        if let Some(c) = self.clock_step {
            let newest = self.newest.iter().copied().max().unwrap_or(i64::MIN);
            let newest_ns = if newest == i64::MIN {
                i64::MIN
            } else {
                self.slot_time(newest)
            };
            let passed = self.anchor.iter().all(|a| a.is_none_or(|a| a.slot >= c.slot));
            let past = self.next > c.slot + self.windows.silence + self.windows.reorder;
            if past || (passed && newest_ns >= c.until_ns.saturating_add(self.windows_ns())) {
                self.clock_step = None;
            } else {
                // A stream with an anchor says by its sequence number which clock
                // stamped it; any other sample, by its time, while the old clock's
                // times cannot yet be the new one's.
                let old = match self.expected_slot(b, s.seq) {
                    Some(e) => (self.slot_of(b, s.t_ns + c.shift_ns) - e).abs() < (self.slot_of(b, s.t_ns) - e).abs(),
                    None => newest_ns < c.until_ns && (c.old_from_ns..c.at_ns).contains(&s.t_ns),
                };
                if old {
                    s.t_ns += c.shift_ns;
                }
            }
        }
        let jump_ns = self.windows.jump_ns;
        if self.seen_until_ns.is_some_and(|t| s.t_ns <= t && t - s.t_ns < jump_ns) {
            self.quality[b].duplicates += 1;
            return;
        }
        if self.origin_ns.is_some() {
            let slot = self.slot_of(b, s.t_ns);
            let jump = self.windows.jump;
            let newest = self.newest.iter().copied().max().filter(|&n| n != i64::MIN);
            // How far the sample is from where its sequence number puts it (from
            // its bearer's anchor, whatever came between: a loss, a reorder, a
            // late batch): off by a step of the clock, not by a gap. Back by the
            // jump from the grid, or from the anchor (a clock stepping back while
            // another bearer lags the grid behind this one).
            let off = self.expected_slot(b, s.seq).map_or(0, |e| slot - e);
            let far_behind = slot < self.next - jump || off <= -jump;
            let far_ahead = newest.is_some_and(|n| slot > n + jump);
            let behind = far_behind || off <= -STEP_SLOTS;
            if behind || far_ahead || off >= STEP_SLOTS {
                return self.off_grid(b, s, behind, far_behind || far_ahead, out);
            }
        }
        if self.off_grid[b].last().is_some_and(|l| s.seq > l.seq) {
            // What looked like a jump was a few stray samples (the stream went on
            // on the grid after them): late, not stepped. An older sample on the
            // grid (a batch reordered before the step) says nothing of them.
            self.hand_back_late(b, out);
        }
        self.place(b, s, out);
    }

    /// The slot bearer `b`'s sample `seq` is in had the clock gone on: its
    /// anchor's, a slot a sample from it (either way), within a silence window's
    /// samples (beyond it a clock's drift may add up to a slot).
    fn expected_slot(&self, b: usize, seq: u64) -> Option<i64> {
        let a = self.anchor[b]?;
        let since = seq as i128 - a.sample.seq as i128;
        (since.abs() <= i128::from(self.windows.silence.max(JUMP_SAMPLES as i64))).then(|| a.slot + since as i64)
    }

    /// The slot of bearer `o`'s sample `first` (the first of a run off the grid)
    /// if its stream goes on from its anchor mid-motion: a few samples on (a
    /// batch or two lost, at least a reorder window's), both turning, the cam
    /// no further than it can turn meanwhile, and not a backlog of instants
    /// already stepped (a bearer whose link stalled sends those late).
    fn continues(&self, o: usize, first: &Sample) -> Option<i64> {
        let a = self.anchor[o]?;
        let since = first.seq.checked_sub(a.sample.seq)?;
        let slot = a.slot + since as i64;
        let reach_rad = f64::from(CONTINUED_CAM_RAD) + MAX_CAM_RATE_RAD_S * since as f64 * self.period_ns * 1e-9;
        let most = CONTINUED_SAMPLES.max(self.windows.reorder as u64);
        ((1..=most).contains(&since)
            && slot >= self.next
            && turning(&a.sample)
            && turning(first)
            && f64::from((first.cam_angle_rad - a.sample.cam_angle_rad).abs()) < reach_rad)
            .then_some(slot)
    }

    /// The silence and reorder windows, ns: as far as a bearer may lag the others.
    fn windows_ns(&self) -> i64 {
        (self.windows.silence + self.windows.reorder) * self.period_ns as i64
    }

    /// The slot of bearer `b`'s sample at `t_ns`, on the bearer's own phase.
    fn slot_of(&self, b: usize, t_ns: i64) -> i64 {
        let offset = self.phase_offset_ns[b].unwrap_or(0);
        round_ns((t_ns - offset - self.origin_ns.unwrap_or(t_ns)) as f64 * self.per_period_ns)
    }

    /// Bearer `b`'s phase on the grid, learnt from its sample at `t_ns` if not known.
    fn learn_phase(&mut self, b: usize, t_ns: i64) {
        if self.phase_offset_ns[b].is_some() {
            return;
        }
        let period = self.period_ns;
        let since = (t_ns - self.origin_ns.unwrap_or(t_ns)) as f64;
        let mut phase = since - (since / period).round() * period;
        // On another bearer's phase (one controller samples them all), choose the
        // same slot as it: near half a period, jitter must not put them a slot apart.
        let near = |o: f64| phase + ((o - phase) / period).round() * period;
        if let Some(o) = (self.phase_offset_ns.iter().flatten())
            .map(|&o| o as f64)
            .find(|&o| (near(o) - o).abs() < period / 4.0)
        {
            phase = near(o);
        }
        self.phase_offset_ns[b] = Some(self.wrapped(phase.round() as i64));
    }

    /// A phase more than `PHASE_WRAP` of a period off, a period back: a slot slipped.
    fn wrapped(&self, phase_ns: i64) -> i64 {
        let period = self.period_ns.round() as i64;
        if phase_ns.abs() > (PHASE_WRAP * self.period_ns) as i64 {
            phase_ns - phase_ns.signum() * period
        } else {
            phase_ns
        }
    }

    /// Follow bearer `b`'s phase with its sample at `t_ns`, placed in `slot`.
    fn track_phase(&mut self, b: usize, slot: i64, t_ns: i64) {
        let offset = self.phase_offset_ns[b].unwrap_or(0);
        let next = offset + (t_ns - offset - self.slot_time(slot)) / PHASE_GAIN;
        self.phase_offset_ns[b] = Some(self.wrapped(next));
    }

    /// A sample `clock_jump_s` or more off the grid (`far`), or `STEP_SLOTS` off
    /// where its stream going on puts it: held until `JUMP_SAMPLES` in a row from
    /// its bearer confirm the clock really moved (one stray timestamp must not move
    /// the grid). Mid-motion the grid then steps with the clock; otherwise a clock
    /// far back starts a new grid, one far ahead is a silence, and one a little off
    /// is taken as stamped (a short gap, or late samples).
    fn off_grid(&mut self, b: usize, s: Sample, behind: bool, far: bool, out: &mut Vec<Released>) {
        let run = &mut self.off_grid[b];
        if run.iter().any(|x| x.seq == s.seq) {
            self.quality[b].duplicates += 1;
            return;
        }
        if run.last().is_some_and(|l| s.seq > l.seq && s.t_ns <= l.t_ns) {
            // Newer but stamped no later: not one clock's run. What was held is
            // handed back as late, not stepped.
            self.hand_back_late(b, out);
        }
        let run = &mut self.off_grid[b];
        // In sequence order: a batch reordered within the run goes where it belongs.
        let at = run.partition_point(|x| x.seq < s.seq);
        run.insert(at, s);
        let held = run.len();
        if held < JUMP_SAMPLES {
            return;
        }
        // Any bearer whose stream goes on from its anchor while turning (a failed
        // bearer's still motor, or a batch still on its way, says nothing either
        // way): the first of its run where its sequence number puts it.
        let continued = (b..self.off_grid.len()).chain(0..b).find_map(|o| {
            self.off_grid[o]
                .first()
                .and_then(|first| self.continues(o, first).map(|slot| (o, slot, *first)))
        });
        // A bearer that cannot show it (a failed bearer's, often first of its
        // switch's batches) waits, up to a reorder window, while another turns.
        let turning_elsewhere =
            (self.anchor.iter().enumerate()).any(|(o, a)| o != b && a.is_some_and(|a| turning(&a.sample)));
        if continued.is_none() && turning_elsewhere && held < self.windows.reorder.max(JUMP_SAMPLES as i64) as usize {
            return;
        }
        // This bearer's run first (it sets the new grid), then any other's.
        let mut runs: Vec<(usize, Vec<Sample>)> = vec![(b, std::mem::take(&mut self.off_grid[b]))];
        for (o, r) in self.off_grid.iter_mut().enumerate() {
            if o != b && !r.is_empty() {
                runs.push((o, std::mem::take(r)));
            }
        }
        if let Some((o, slot, first)) = continued {
            // The stream went on from its anchor: the clock stepped. The grid
            // steps with it, the first sample of the run in its slot.
            let offset = self.phase_offset_ns[o].unwrap_or(0);
            let at_ns = self.slot_time(slot) + offset;
            let shift_ns = first.t_ns - at_ns;
            // Long enough for a bearer as far behind as the windows let it be;
            // back, short of where the new clock's times reach the old one's.
            let period_ns = self.period_ns as i64;
            let mut kept_ns = ((CLOCK_STEP_KEPT * shift_ns.abs() as f64) as i64).max(self.windows_ns());
            if shift_ns < 0 {
                kept_ns = kept_ns.min((CLOCK_STEP_KEPT_BACK * shift_ns.abs() as f64) as i64);
            }
            self.clock_step = Some(ClockStep {
                shift_ns,
                // Half a period of jitter on the old clock's last samples.
                at_ns: at_ns + period_ns / 2,
                slot,
                old_from_ns: at_ns - kept_ns,
                until_ns: first.t_ns + kept_ns,
            });
            self.quality[o].clock_jumps += 1;
            self.origin_ns = self.origin_ns.map(|t| t + shift_ns);
            self.phase_ns = self.phase_ns.map(|t| t + shift_ns);
            self.seen_until_ns = self.seen_until_ns.map(|t| t + shift_ns);
            for q in &mut self.quality {
                q.last_t_ns = q.last_t_ns.map(|t| t + shift_ns);
            }
            // What is held is handed on on the new clock, as what follows.
            for s in self.held.iter_mut().flatten().flatten() {
                s.t_ns += shift_ns;
            }
            out.push(Released::ClockStepped { shift_ns });
        } else if !far {
            // A little off its stream at rest (a step, or a publisher that paused):
            // as stamped, as a stream that did not go on would be.
        } else if behind {
            self.quality[b].clock_jumps += 1;
            self.flush(out);
            // A new grid on the new clock: nothing of the old one carries over.
            self.restart();
            self.phase_ns = None;
            self.seen_until_ns = None;
            for q in &mut self.quality {
                q.last_seq = None;
                q.last_t_ns = None;
            }
            // Whatever was under way is over, unseen.
            out.push(Released::Skipped { slots: 0 });
        } else {
            // A clock gone ahead lands at a phase of its own.
            self.phase_offset_ns.iter_mut().for_each(|p| *p = None);
        }
        for (o, run) in runs {
            for x in run {
                self.place(o, x, out);
            }
        }
    }

    /// Put a sample on the grid.
    fn place(&mut self, b: usize, s: Sample, out: &mut Vec<Released>) {
        let fresh = self.origin_ns.is_none();
        if fresh {
            // On the phase of the grid before a restart, if there was one.
            let o = match self.phase_ns {
                Some(phase) => {
                    let k = ((s.t_ns - phase) as f64 / self.period_ns).round();
                    phase + (k * self.period_ns).round() as i64
                }
                None => s.t_ns,
            };
            self.origin_ns = Some(o);
            self.phase_ns = Some(o);
        }
        let q = &mut self.quality[b];
        // A publisher that restarted counts from the beginning again, later in time,
        // and at a sampling phase of its own.
        if q.last_seq.is_some_and(|last| s.seq < last) && q.last_t_ns.is_some_and(|t| s.t_ns > t) {
            q.restarts += 1;
            q.last_seq = None;
            self.phase_offset_ns[b] = None;
            self.anchor[b] = None;
        }
        self.learn_phase(b, s.t_ns);
        let mut slot = self.slot_of(b, s.t_ns);
        if fresh && slot != 0 {
            // A first sample half a period off the grid's phase may round to the
            // slot before the origin: the grid starts at its slot instead.
            let o = self.slot_time(slot);
            (self.origin_ns, self.phase_ns, slot) = (Some(o), Some(o), 0);
        }
        if self.anchor[b].is_none_or(|a| s.seq > a.sample.seq) {
            self.anchor[b] = Some(Anchor { slot, sample: s });
        }
        let q = &mut self.quality[b];
        let newer_seq = q.last_seq.is_none_or(|last| s.seq > last);
        if slot < self.next {
            let age = self.next - 1 - slot;
            // A sequence number newer than any seen is no copy, whatever its slot
            // (a fast clock's second sample in one).
            if !newer_seq && age < HISTORY && self.stepped[b].get(slot) {
                q.duplicates += 1;
            } else {
                q.late += 1;
                q.samples += 1;
                if age < HISTORY {
                    self.stepped[b].set(slot, true); // a second copy is a duplicate
                }
                // A later copy of it must not look newer.
                q.seen(&s, newer_seq);
                out.push(Released::Late { bearer: b, sample: s });
            }
            return;
        }
        // Far beyond everything held (a long silence of every bearer): release what
        // is held, then the silence, so the sample lands a window ahead.
        let window = self.windows.silence;
        let silence = slot - window - (self.next + self.held.len() as i64);
        if silence > self.coast_slots() {
            self.release(true, out);
            self.silence(silence as u64, out);
        }
        let i = (slot - self.next) as usize;
        let n = self.quality.len();
        while self.held.len() <= i {
            let mut slot = self.spare.pop().unwrap_or_default();
            slot.clear();
            slot.resize(n, None);
            self.held.push_back(slot);
        }
        let q = &mut self.quality[b];
        match self.held[i][b] {
            Some(h) if h.seq == s.seq => {
                q.duplicates += 1;
                return;
            }
            Some(_) => {
                // Another sample of this bearer's in the slot (its clock runs fast
                // of the grid, or a restart's first samples): stored, not stepped.
                q.late += 1;
                q.samples += 1;
                return out.push(Released::Late { bearer: b, sample: s });
            }
            None => {}
        }
        self.track_phase(b, slot, s.t_ns);
        let q = &mut self.quality[b];
        q.seen(&s, newer_seq);
        q.samples += 1;
        self.held[i][b] = Some(s);
        self.newest[b] = self.newest[b].max(slot);
        self.release(false, out);
    }

    /// Release every slot that is complete or out of the reorder window; with
    /// `all`, everything held (shutdown, a checkpoint's end).
    fn release(&mut self, all: bool, out: &mut Vec<Released>) {
        let Windows { reorder, silence, .. } = self.windows;
        loop {
            let Some(front) = self.held.front() else { return };
            let k = self.next;
            let newest_all = k + self.held.len() as i64 - 1;
            let known = front
                .iter()
                .zip(&self.newest)
                .all(|(s, &newest)| s.is_some() || newest >= k + reorder || newest_all >= k + silence);
            if !(known || all) {
                return;
            }
            let samples = self.held.pop_front().unwrap_or_default();
            let slot = self.next;
            self.next += 1;
            let silent = samples.iter().all(Option::is_none);
            self.count_recent(1, Some(&samples));
            for (b, s) in samples.iter().enumerate() {
                self.stepped[b].set(slot, s.is_some());
                if s.is_none() {
                    self.quality[b].missing += 1;
                }
            }
            if silent {
                self.silent_run += 1;
                if self.silent_run > self.coast_slots() as u64 {
                    // Skip to the next slot with any data.
                    let skip = self
                        .held
                        .iter()
                        .position(|s| s.iter().any(Option::is_some))
                        .unwrap_or(self.held.len());
                    self.held.drain(..skip);
                    self.skip(skip as u64, 1, out);
                    continue;
                }
            } else {
                self.silent_run = 0;
            }
            out.push(Released::Step {
                t_ns: self.slot_time(slot),
                samples,
            });
        }
    }

    fn coast_slots(&self) -> i64 {
        self.windows.coast
    }

    /// `slots` slots past the last released, with nothing held, in which no bearer
    /// sent anything: coasted through up to the limit, skipped beyond it.
    fn silence(&mut self, slots: u64, out: &mut Vec<Released>) {
        let n = self.quality.len();
        let coast = (self.coast_slots() as u64).saturating_sub(self.silent_run).min(slots);
        for _ in 0..coast {
            let slot = self.next;
            self.next += 1;
            self.silent_run += 1;
            for (q, st) in self.quality.iter_mut().zip(&mut self.stepped) {
                q.missing += 1;
                st.set(slot, false);
            }
            self.count_recent(1, None);
            out.push(Released::Step {
                t_ns: self.slot_time(slot),
                samples: vec![None; n],
            });
        }
        if slots > coast {
            self.skip(slots - coast, 0, out);
        }
    }

    /// Move the grid on by `slots` unstepped slots (plus `released` already counted
    /// as missing when they were released) and say so.
    fn skip(&mut self, slots: u64, released: u64, out: &mut Vec<Released>) {
        self.next += slots as i64;
        for q in &mut self.quality {
            q.missing += slots;
        }
        self.count_recent(slots, None);
        let from = self.next - slots as i64;
        for st in &mut self.stepped {
            if slots >= HISTORY as u64 {
                st.clear();
            } else {
                (from..self.next).for_each(|k| st.set(k, false));
            }
        }
        out.push(Released::Skipped {
            slots: slots + released,
        });
    }

    /// Hand back a stepped instant's vector for reuse.
    pub fn recycle(&mut self, samples: Vec<Option<Sample>>) {
        if self.spare.len() < SPARE_SLOTS {
            self.spare.push(samples);
        }
    }

    /// Release everything held, gaps and all: nothing held is lost at shutdown
    /// (samples held off the grid are handed back as late, not stepped).
    pub fn flush(&mut self, out: &mut Vec<Released>) {
        for b in 0..self.off_grid.len() {
            self.hand_back_late(b, out);
        }
        self.release(true, out);
    }

    /// Bearer `b`'s samples held off the grid, handed back as late (stored, not
    /// stepped) and counted.
    fn hand_back_late(&mut self, b: usize, out: &mut Vec<Released>) {
        for x in std::mem::take(&mut self.off_grid[b]) {
            self.quality[b].late += 1;
            self.quality[b].samples += 1;
            out.push(Released::Late { bearer: b, sample: x });
        }
    }

    /// Start a new grid at the next sample (after a restart: the twin was down,
    /// not the telemetry, so the time it missed is no gap of the switch's; or
    /// after the clock jumped back).
    fn restart(&mut self) {
        self.origin_ns = None;
        self.next = 0;
        self.held.clear();
        self.stepped.iter_mut().for_each(Stepped::clear);
        self.silent_run = 0;
        self.newest.iter_mut().for_each(|n| *n = i64::MIN);
        // The bearers' phases are learnt again (and shared) from their next
        // samples: a restored or new grid does not know them.
        self.phase_offset_ns.iter_mut().for_each(|p| *p = None);
        self.off_grid.iter_mut().for_each(Vec::clear);
        self.anchor.iter_mut().for_each(|a| *a = None);
        self.clock_step = None;
    }

    /// A time on the grid, for a checkpoint.
    pub fn phase_ns(&self) -> Option<i64> {
        self.phase_ns
    }

    /// The time of the last instant stepped, ns.
    pub fn stepped_until_ns(&self) -> Option<i64> {
        (self.next > 0)
            .then(|| self.slot_time(self.next - 1))
            .or(self.seen_until_ns)
    }

    /// Restore a checkpoint: quality counters, the grid's phase and what was
    /// stepped already (the grid starts again at the next newer sample); whether
    /// its recent window was one of this grid's, restored.
    pub fn restore(
        &mut self,
        quality: &[BearerQuality],
        recent: Option<&RecentWindow>,
        phase_ns: Option<i64>,
        stepped_until_ns: Option<i64>,
    ) -> bool {
        let mut restored = false;
        if quality.len() == self.quality.len() {
            self.quality = quality.to_vec();
            // A window of this grid, whole, or none (an older checkpoint, another
            // sample rate): then it starts again. Its sums are the buckets'.
            let period_s = self.period_ns * 1e-9;
            match recent {
                Some(w) if w.fits(self.recent.bucket_slots, quality.len()) => {
                    self.recent = w.clone();
                    restored = true;
                }
                _ => self.recent.clear(),
            }
            for (q, buckets) in self.quality.iter_mut().zip(&self.recent.buckets) {
                let (stepped, missing) = (buckets.iter()).fold((0, 0), |(s, m), k| (s + k.1, m + k.2));
                q.recent = RecentQuality {
                    stepped,
                    missing,
                    span_s: (stepped + missing) as f64 * period_s,
                };
            }
        }
        self.restart();
        self.phase_ns = phase_ns;
        self.seen_until_ns = stepped_until_ns;
        restored
    }
}

#[cfg(test)]
mod tests {
    use repoint_api::DriveStatus;

    use super::*;

    const T0: i64 = 1_000_000_000_000;
    const MS: i64 = 1_000_000;

    fn sample(seq: u64, t_ns: i64) -> Sample {
        Sample::at_rest(seq, t_ns, 110.0)
    }

    fn seq2() -> Sequencer {
        Sequencer::new(2, 1000.0, SequencerParams::default())
    }

    /// (slot time, which bearers present) of the steps released.
    fn steps(out: &[Released]) -> Vec<(i64, Vec<bool>)> {
        out.iter()
            .filter_map(|r| match r {
                Released::Step { t_ns, samples } => Some((*t_ns, samples.iter().map(Option::is_some).collect())),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn samples_of_one_instant_are_stepped_together_whatever_their_order_and_jitter() {
        let mut s = seq2();
        let mut out = Vec::new();
        // Bearer 1 runs 10 samples ahead (a batch); bearer 2 jitters ±0.3 ms.
        for k in 0..10 {
            s.push(0, sample(k + 1, T0 + k as i64 * MS), &mut out);
        }
        assert!(out.is_empty(), "nothing is released until bearer 2 has the instant");
        for k in 0..10 {
            let jitter = if k % 2 == 0 { 300_000 } else { -300_000 };
            s.push(1, sample(k + 1, T0 + k as i64 * MS + jitter), &mut out);
        }
        let st = steps(&out);
        assert_eq!(st.len(), 10);
        for (k, (t, present)) in st.iter().enumerate() {
            assert_eq!(*t, T0 + k as i64 * MS);
            assert_eq!(present, &vec![true, true]);
        }
    }

    #[test]
    fn a_missing_sample_is_a_gap_once_the_window_has_passed() {
        let mut s = seq2();
        let mut out = Vec::new();
        for k in 0..300 {
            s.push(0, sample(k + 1, T0 + k as i64 * MS), &mut out);
            if k != 50 {
                s.push(1, sample(k + 1, T0 + k as i64 * MS), &mut out);
            }
        }
        let st = steps(&out);
        assert_eq!(st.len(), 300, "complete instants after the gap are not held up");
        assert_eq!(st[50].1, vec![true, false]);
        assert_eq!(s.quality()[1].missing, 1);
        // A bearer silent for good: the other goes on, a silence window behind.
        let mut s = seq2();
        let mut out = Vec::new();
        for k in 0..3000 {
            s.push(0, sample(k + 1, T0 + k as i64 * MS), &mut out);
        }
        assert_eq!(steps(&out).len(), 3000 - 2000);
        assert!(steps(&out).iter().all(|(_, p)| p == &vec![true, false]));
    }

    #[test]
    fn the_recent_window_forgets_an_outage_the_lifetime_counts_keep() {
        // 10 Hz: the 600 s window is 6,000 slots, in buckets of 600.
        let mut s = Sequencer::new(2, 10.0, SequencerParams::default());
        let mut out = Vec::new();
        let period = 100 * MS;
        let mut seq = 0;
        let mut run = |s: &mut Sequencer, from_s: i64, secs: i64, lossy: bool, out: &mut Vec<Released>| {
            for k in from_s * 10..(from_s + secs) * 10 {
                seq += 1;
                s.push(0, sample(seq, T0 + k * period), out);
                if !(lossy && k % 10 == 3) {
                    s.push(1, sample(seq, T0 + k * period), out);
                }
            }
        };
        // 300 s with bearer 2 losing one sample in ten.
        run(&mut s, 0, 300, true, &mut out);
        let r = &s.quality()[1].recent;
        let share = r.missing_share(10.0).expect("300 s is support");
        assert!((share - 0.1).abs() < 0.005, "{r:?}");
        assert!(
            s.quality()[0].recent.missing_share(10.0) == Some(0.0),
            "{:?}",
            s.quality()[0]
        );
        assert!(
            (r.span_s - 298.0).abs() < 3.0,
            "the window covers what was released: {r:?}"
        );
        // Then an hour of silence on both, and 5 minutes clean: most of the window
        // is the outage.
        run(&mut s, 3900, 300, false, &mut out);
        let r = s.quality()[1].recent;
        assert!((540.0..=600.0).contains(&r.span_s), "at most the window: {r:?}");
        let share = r.missing_share(10.0).expect("support");
        assert!((0.4..0.6).contains(&share), "half outage, half clean: {r:?}");
        // After 10 minutes clean it is forgotten; the lifetime counts keep it.
        run(&mut s, 4200, 600, false, &mut out);
        let q = &s.quality()[1];
        assert_eq!(q.recent.missing_share(10.0), Some(0.0), "{q:?}");
        assert!(q.missing > 36_000, "the hour and the losses stay counted: {q:?}");
        // Every slot released, stepped or skipped (the hour in one run longer
        // than the window), moved the window's clock by one.
        let released: u64 = (out.iter())
            .map(|r| match r {
                Released::Step { .. } => 1,
                Released::Skipped { slots } => *slots,
                _ => 0,
            })
            .sum();
        let w = s.recent_window();
        assert!(released > 47_000, "the hour and 20 minutes: {released}");
        assert_eq!(w.bucket * w.bucket_slots + (w.bucket_slots - w.left), released, "{w:?}");
        // Restored: a whole window of this grid is taken, with its sums; a
        // broken one or one of another rate starts again.
        let whole = w.clone();
        let mut r = Sequencer::new(2, 10.0, SequencerParams::default());
        assert!(r.restore(s.quality(), Some(&whole), None, None));
        assert_eq!(r.quality()[1].recent, s.quality()[1].recent);
        let mut broken = whole.clone();
        broken.left = 0;
        let other = Sequencer::new(2, 20.0, SequencerParams::default())
            .recent_window()
            .clone();
        for w in [Some(&broken), Some(&other), None] {
            let mut r = Sequencer::new(2, 10.0, SequencerParams::default());
            assert!(!r.restore(s.quality(), w, None, None));
            assert_eq!(r.quality()[1].recent, RecentQuality::default());
            assert_eq!(
                r.quality()[1].missing,
                s.quality()[1].missing,
                "the lifetime counts are kept"
            );
        }
        // A fresh window has no support for its first seconds.
        let mut s = Sequencer::new(2, 10.0, SequencerParams::default());
        run(&mut s, 0, 5, true, &mut out);
        assert_eq!(s.quality()[1].recent.missing_share(10.0), None);
    }

    #[test]
    fn late_samples_are_handed_back_and_repeats_counted() {
        let mut s = seq2();
        let mut out = Vec::new();
        for k in 0..400 {
            s.push(0, sample(k + 1, T0 + k as i64 * MS), &mut out);
            if k >= 10 {
                s.push(1, sample(k + 1, T0 + k as i64 * MS), &mut out);
            }
        }
        // Bearer 2's first ten samples arrive 390 ms late: stepped already.
        out.clear();
        for k in 0..10 {
            s.push(1, sample(k + 1, T0 + k as i64 * MS), &mut out);
        }
        assert_eq!(
            out.iter()
                .filter(|r| matches!(r, Released::Late { bearer: 1, .. }))
                .count(),
            10
        );
        assert_eq!(s.quality()[1].late, 10);
        // A repeat of a stepped sample is a duplicate, not late.
        out.clear();
        s.push(0, sample(399, T0 + 398 * MS), &mut out);
        s.push(0, sample(390, T0 + 389 * MS), &mut out);
        assert!(out.is_empty());
        assert_eq!(s.quality()[0].duplicates, 2);
    }

    /// Sample `seq` of a bearer turning `cam_rad` a sample, its clock stepping by
    /// `step.1` ns from the sample `step.0` (0-based) on.
    fn turning(seq: u64, cam_rad: f32, step: (i64, i64)) -> Sample {
        let k = seq as i64 - 1;
        Sample {
            motor_speed_rad_s: 100.0,
            cam_angle_rad: cam_rad * k as f32,
            drive_status: DriveStatus::Running,
            ..sample(seq, T0 + k * MS + if k >= step.0 { step.1 } else { 0 })
        }
    }

    #[test]
    fn a_clock_stepping_mid_motion_steps_the_grid_and_misses_nothing() {
        // Two bearers in batches of 10, turning; at sample 300 the switch's clock
        // steps by 30 s ahead or 20 s back. Bearer 2's last batch before the step
        // comes after bearer 1's first two after it.
        for shift in [30_000 * MS, -20_000 * MS] {
            let mut s = seq2();
            let mut out = Vec::new();
            let moving = |seq: u64| turning(seq, 0.002, (300, shift));
            let batch = |s: &mut Sequencer, b: usize, from: u64, out: &mut Vec<Released>| {
                for seq in from..from + 10 {
                    s.push(b, moving(seq), out);
                }
            };
            for from in (1..291).step_by(10) {
                batch(&mut s, 0, from, &mut out);
                batch(&mut s, 1, from, &mut out);
            }
            batch(&mut s, 0, 291, &mut out);
            batch(&mut s, 0, 301, &mut out);
            batch(&mut s, 0, 311, &mut out);
            batch(&mut s, 1, 291, &mut out);
            for from in (301..600).step_by(10) {
                if from > 311 {
                    batch(&mut s, 0, from, &mut out);
                }
                batch(&mut s, 1, from, &mut out);
            }
            s.flush(&mut out);
            let st = steps(&out);
            assert_eq!(st.len(), 600, "shift {shift}");
            assert!(st.iter().all(|(_, p)| p == &vec![true, true]), "shift {shift}: a gap");
            // One interval holds the step (instants held when it came are timed
            // on the new clock), the others are a period.
            let mut intervals: Vec<i64> = st.windows(2).map(|w| w[1].0 - w[0].0).collect();
            intervals.sort_unstable();
            intervals.dedup();
            let mut expected = vec![MS, shift + MS];
            expected.sort_unstable();
            assert_eq!(intervals, expected, "shift {shift}");
            assert!(out.contains(&Released::ClockStepped { shift_ns: shift }));
            assert!(!out.iter().any(|r| matches!(r, Released::Skipped { .. })));
            for q in s.quality() {
                assert_eq!((q.missing, q.late, q.duplicates), (0, 0, 0), "shift {shift}: {q:?}");
            }
            assert_eq!(s.quality()[0].clock_jumps, 1);
        }
    }

    #[test]
    fn a_clock_step_is_followed_whichever_bearer_shows_it_and_however_far_another_lags() {
        // Steps of the clock_jump_s (5 s) and far under it, down to the smallest
        // followed (`STEP_SLOTS`), either way; bearer 2 runs 1.5 s behind bearer 1
        // throughout (within the silence window), so its last samples before the
        // step come long after bearer 1's first after it, and after the new
        // clock's times have passed the old one's.
        for shift in [
            5_000 * MS,
            -5_000 * MS,
            700 * MS,
            -700 * MS,
            STEP_SLOTS * MS,
            -STEP_SLOTS * MS,
        ] {
            let mut s = seq2();
            let mut out = Vec::new();
            let moving = |seq: u64| turning(seq, 0.0005, (2000, shift));
            let lag = 150;
            for i in 0..400 + lag {
                for (b, batch) in [(0, i), (1, i - lag)] {
                    if (0..400).contains(&batch) {
                        for seq in (10 * batch as u64 + 1)..=(10 * batch as u64 + 10) {
                            s.push(b, moving(seq), &mut out);
                        }
                    }
                }
            }
            s.flush(&mut out);
            let st = steps(&out);
            assert_eq!(st.len(), 4000, "shift {shift}: {:?}", s.quality());
            assert!(st.iter().all(|(_, p)| p == &vec![true, true]), "shift {shift}: a gap");
            assert!(
                out.contains(&Released::ClockStepped { shift_ns: shift }),
                "shift {shift}"
            );
            assert!(!out.iter().any(|r| matches!(r, Released::Skipped { .. })));
            for q in s.quality() {
                assert_eq!((q.missing, q.late), (0, 0), "shift {shift}: {q:?}");
            }
            let jumps: u64 = s.quality().iter().map(|q| q.clock_jumps).sum();
            assert_eq!(jumps, 1, "shift {shift}: one step, followed once");
        }
    }

    #[test]
    fn a_clock_step_is_followed_across_a_reorder_a_loss_and_a_repeat_at_it() {
        // Two bearers turning, in batches of 10; the clock steps at sample 301.
        // Bearer 1's batches around the step come as a network delivers them:
        // the first after the step before the last before it; the last before
        // it lost; the first after it twice (again after the next); one two
        // batches before the step after the first after it.
        type Order = fn(u64) -> Vec<u64>;
        let cases: [(&str, Order); 4] = [
            ("reordered", |from| match from {
                291 => vec![301, 291],
                301 => vec![],
                f => vec![f],
            }),
            ("lost", |from| if from == 291 { vec![] } else { vec![from] }),
            ("repeated", |from| match from {
                311 => vec![311, 301],
                f => vec![f],
            }),
            ("reordered by two", |from| match from {
                281 => vec![],
                301 => vec![301, 281],
                f => vec![f],
            }),
        ];
        for shift in [700 * MS, -700 * MS, 15 * MS, -15 * MS] {
            for (name, order) in cases {
                let mut s = seq2();
                let mut out = Vec::new();
                let moving = |seq: u64| turning(seq, 0.002, (300, shift));
                for from in (1..900).step_by(10) {
                    for b in 0..2 {
                        let batches = if b == 0 { order(from) } else { vec![from] };
                        for f in batches {
                            for seq in f..f + 10 {
                                s.push(b, moving(seq), &mut out);
                            }
                        }
                    }
                }
                s.flush(&mut out);
                let case = format!("shift {shift}, {name}");
                let stepped: Vec<_> = (out.iter())
                    .filter(|r| matches!(r, Released::ClockStepped { .. }))
                    .collect();
                assert_eq!(stepped, vec![&Released::ClockStepped { shift_ns: shift }], "{case}");
                let st = steps(&out);
                assert_eq!(st.len(), 900, "{case}");
                let lost = if name == "lost" { 10 } else { 0 };
                let q = &s.quality();
                assert_eq!((q[0].missing, q[0].late), (lost, 0), "{case}: {:?}", q[0]);
                assert_eq!(
                    (q[1].missing, q[1].late, q[1].duplicates),
                    (0, 0, 0),
                    "{case}: {:?}",
                    q[1]
                );
                let repeats = if name == "repeated" { 10 } else { 0 };
                assert_eq!(q[0].duplicates, repeats, "{case}");
            }
        }
    }

    #[test]
    fn a_clock_step_is_followed_when_a_still_failed_bearers_batch_comes_first() {
        // Bearer 1 has failed (its motor still, its cam riding with the rail)
        // and its batches come first; bearer 2 turns. Only bearer 2 can show the
        // step: bearer 1's run waits for it instead of settling it alone.
        for shift in [700 * MS, -700 * MS, 20_000 * MS, -20_000 * MS] {
            let mut s = seq2();
            let mut out = Vec::new();
            let still = |seq: u64| Sample {
                cam_angle_rad: 0.002 * (seq as f32 - 1.0),
                ..sample(seq, T0 + (seq as i64 - 1) * MS + if seq > 300 { shift } else { 0 })
            };
            let moving = |seq: u64| turning(seq, 0.002, (300, shift));
            for from in (1..900).step_by(10) {
                for seq in from..from + 10 {
                    s.push(0, still(seq), &mut out);
                }
                for seq in from..from + 10 {
                    s.push(1, moving(seq), &mut out);
                }
            }
            s.flush(&mut out);
            let stepped: Vec<_> = (out.iter())
                .filter(|r| matches!(r, Released::ClockStepped { .. } | Released::Skipped { .. }))
                .collect();
            assert_eq!(
                stepped,
                vec![&Released::ClockStepped { shift_ns: shift }],
                "shift {shift}"
            );
            assert_eq!(steps(&out).len(), 900, "shift {shift}");
            for q in s.quality() {
                assert_eq!((q.missing, q.late), (0, 0), "shift {shift}: {q:?}");
            }
        }
    }

    /// Two bearers' samples `make(seq)` in batches of 10 to 6,000, bearer 2's
    /// batches from `held` held back and delivered with the first after them.
    fn stalled(make: impl Fn(u64) -> Sample, held: std::ops::Range<u64>) -> (Sequencer, Vec<Released>) {
        let mut s = seq2();
        let mut out = Vec::new();
        let mut backlog = Vec::new();
        for from in (1..6000).step_by(10) {
            for seq in from..from + 10 {
                s.push(0, make(seq), &mut out);
            }
            if held.contains(&from) {
                backlog.push(from);
                continue;
            }
            for f in std::mem::take(&mut backlog).into_iter().chain([from]) {
                for seq in f..f + 10 {
                    s.push(1, make(seq), &mut out);
                }
            }
        }
        s.flush(&mut out);
        (s, out)
    }

    #[test]
    fn a_stalled_bearers_backlog_after_a_clock_step_is_late_not_another_step() {
        // The clock steps 0.7 s back mid-throw; bearer 2's link has stalled since
        // before it and delivers its backlog (old clock, then new) 2.6 s later,
        // after the step is no longer kept: late, never a step of its own.
        let (s, out) = stalled(|seq| turning(seq, 0.0005, (1200, -700 * MS)), 1001..3600);
        let stepped: Vec<_> = (out.iter())
            .filter(|r| matches!(r, Released::ClockStepped { .. } | Released::Skipped { .. }))
            .collect();
        assert_eq!(stepped, vec![&Released::ClockStepped { shift_ns: -700 * MS }]);
        assert_eq!(s.quality()[0].late + s.quality()[0].missing, 0, "{:?}", s.quality()[0]);
    }

    #[test]
    fn a_bearer_whose_batches_stall_mid_motion_shows_no_clock_step() {
        // Bearer 2's link stalls 2.5 s mid-throw (past the silence window), then
        // delivers its backlog: late for the instants already stepped, and on
        // the grid after; the clock did not step.
        let (s, out) = stalled(|seq| turning(seq, 0.002, (0, 0)), 1001..3500);
        assert!(!out.iter().any(|r| matches!(r, Released::ClockStepped { .. })));
        let q = &s.quality()[1];
        assert_eq!(q.clock_jumps, 0, "{q:?}");
        assert_eq!(
            q.late + q.missing,
            q.late * 2,
            "every instant it missed came late: {q:?}"
        );
        assert!(q.late > 400, "{q:?}");
        assert_eq!(s.quality()[0].late + s.quality()[0].missing, 0);
    }

    #[test]
    fn a_small_step_at_rest_or_under_the_smallest_is_taken_as_stamped() {
        // At rest a step cannot be told from a pause: ahead it is a gap, back a
        // run of late samples, and the grid stays. Mid-motion a step under
        // `STEP_SLOTS` is the same.
        let at_rest =
            |seq: u64, shift: i64| sample(seq, T0 + (seq as i64 - 1) * MS + if seq > 300 { shift } else { 0 });
        type Make<'a> = &'a dyn Fn(u64, i64) -> Sample;
        let cases: [(i64, Make); 4] = [
            (700 * MS, &at_rest),
            (-700 * MS, &at_rest),
            ((STEP_SLOTS - 2) * MS, &|seq, shift| turning(seq, 0.002, (300, shift))),
            (-(STEP_SLOTS - 2) * MS, &|seq, shift| turning(seq, 0.002, (300, shift))),
        ];
        for (shift, make) in cases {
            let mut s = seq2();
            let mut out = Vec::new();
            for from in (1..1500).step_by(10) {
                for b in 0..2 {
                    for seq in from..from + 10 {
                        s.push(b, make(seq, shift), &mut out);
                    }
                }
            }
            s.flush(&mut out);
            assert!(
                !out.iter().any(|r| matches!(r, Released::ClockStepped { .. })),
                "shift {shift}"
            );
            let q = &s.quality()[0];
            let slots = (shift / MS).unsigned_abs();
            if shift > 0 {
                assert_eq!(
                    (q.missing, q.late, q.clock_jumps),
                    (slots, 0, 0),
                    "shift {shift}: {q:?}"
                );
            } else {
                assert_eq!(
                    (q.missing, q.late, q.clock_jumps),
                    (0, slots, 0),
                    "shift {shift}: {q:?}"
                );
            }
        }
    }

    #[test]
    fn a_long_silence_is_skipped_and_a_clock_jumping_back_starts_a_new_grid() {
        let mut s = seq2();
        let mut out = Vec::new();
        let push_both = |s: &mut Sequencer, seq: u64, t: i64, out: &mut Vec<Released>| {
            s.push(0, sample(seq, t), out);
            s.push(1, sample(seq, t), out);
        };
        for k in 0..10 {
            push_both(&mut s, k + 1, T0 + k as i64 * MS, &mut out);
        }
        // An hour of silence, then data again.
        for k in 0..200 {
            push_both(&mut s, 11 + k, T0 + 3600 * 1000 * MS + k as i64 * MS, &mut out);
        }
        let skipped: u64 = out
            .iter()
            .map(|r| if let Released::Skipped { slots } = r { *slots } else { 0 })
            .sum();
        assert!(skipped > 3_590_000, "{skipped}");
        assert!(steps(&out).len() <= 2_000 + 210, "the silence is not stepped through");
        // The clock goes back 10 s: a new grid, nothing taken as late.
        out.clear();
        for k in 0..20 {
            push_both(&mut s, 300 + k, T0 + 3590 * 1000 * MS + k as i64 * MS, &mut out);
        }
        assert_eq!(s.quality()[0].clock_jumps, 1);
        assert_eq!(s.quality()[0].late, 0);
        s.flush(&mut out);
        assert_eq!(steps(&out).iter().filter(|(_, p)| p == &vec![true, true]).count(), 20);

        // One stray timestamp a year ahead moves nothing: it is late once the
        // bearer's next sample is on the grid again.
        let mut s = seq2();
        let mut out = Vec::new();
        for k in 0..300 {
            let t = if k == 150 {
                T0 + 365 * 86_400 * 1000 * MS
            } else {
                T0 + k as i64 * MS
            };
            push_both(&mut s, k + 1, t, &mut out);
        }
        assert!(!out.iter().any(|r| matches!(r, Released::Skipped { .. })));
        assert_eq!(s.quality()[0].clock_jumps, 0);
        assert_eq!(s.quality()[0].late, 1);
    }

    /// Samples `n` of both bearers from `seq0` at `t0` a period apart, with
    /// ±20 µs jitter from a fixed sequence, a batch of 10 of each bearer in turn.
    fn run(s: &mut Sequencer, seq0: u64, t0: i64, n: u64, out: &mut Vec<Released>) {
        run_at(s, seq0, t0, MS as f64, n, out)
    }

    /// `run` with samples `period_ns` apart.
    fn run_at(s: &mut Sequencer, seq0: u64, t0: i64, period_ns: f64, n: u64, out: &mut Vec<Released>) {
        let mut x = 0x2545_f491_u64;
        let mut jitter = || {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            (x >> 33) as i64 % 40_001 - 20_000
        };
        for batch in (0..n).step_by(10) {
            for b in 0..2 {
                for k in batch..(batch + 10).min(n) {
                    let t = t0 + (k as f64 * period_ns) as i64 + jitter();
                    s.push(b, sample(seq0 + k, t), out);
                }
            }
        }
    }

    #[test]
    fn a_publisher_restarted_half_a_period_off_the_grid_loses_and_repeats_nothing() {
        for restart_phase_ns in [0, 250_000, 490_000, 500_000, 510_000, 990_000] {
            let mut s = seq2();
            let mut out = Vec::new();
            run(&mut s, 1, T0, 1000, &mut out);
            // 300 ms later the controller starts again: from sequence 1, at a phase of its own.
            let t1 = T0 + 1300 * MS + restart_phase_ns;
            run(&mut s, 1, t1, 1000, &mut out);
            s.flush(&mut out);
            for q in s.quality() {
                assert_eq!(q.restarts, 1, "phase {restart_phase_ns}");
                assert_eq!(q.duplicates, 0, "phase {restart_phase_ns}");
                assert_eq!(q.late, 0, "phase {restart_phase_ns}");
                assert_eq!(q.samples, 2000, "phase {restart_phase_ns}");
            }
            // After the silence: every instant with both bearers, none with one.
            let after: Vec<_> = steps(&out).into_iter().filter(|(t, _)| *t > T0 + 1100 * MS).collect();
            let both = after.iter().filter(|(_, p)| p == &vec![true, true]).count();
            assert_eq!(both, 1000, "phase {restart_phase_ns}");
            assert!(after.iter().all(|(_, p)| p[0] == p[1]), "phase {restart_phase_ns}");
        }
    }

    #[test]
    fn a_clock_off_the_nominal_rate_slips_a_slot_once_a_period_of_drift() {
        // 100 ppm over 25 s: 2.5 ms of drift, two or three slips of a slot.
        for (ppm, slow) in [(100.0, true), (-100.0, false)] {
            let mut s = seq2();
            let mut out = Vec::new();
            run_at(&mut s, 1, T0, 1e6 * (1.0 + ppm * 1e-6), 25_000, &mut out);
            s.flush(&mut out);
            for q in s.quality() {
                assert_eq!((q.samples, q.duplicates), (25_000, 0), "{ppm} ppm");
                // A slow clock leaves a slot empty, a fast one puts two samples in one.
                let slips = if slow { q.missing } else { q.late };
                assert!((2..=3).contains(&slips), "{ppm} ppm: {q:?}");
                assert_eq!(if slow { q.late } else { q.missing }, 0, "{ppm} ppm: {q:?}");
            }
            // Each bearer slips at its own jittered moment: a few instants with
            // one bearer a slot from the other (a known limit).
            let one = steps(&out).iter().filter(|(_, p)| p[0] != p[1]).count();
            assert!(one <= 10, "{ppm} ppm: {one}");
        }
    }

    #[test]
    fn a_grid_restored_half_a_period_off_its_bearers_keeps_them_on_one_instant() {
        let mut s = seq2();
        let mut out = Vec::new();
        run(&mut s, 1, T0, 100, &mut out);
        // The publisher restarted half a period off, then the twin restarted.
        run(&mut s, 1, T0 + 200 * MS + MS / 2, 100, &mut out);
        let (phase, until) = (s.phase_ns(), s.stepped_until_ns());
        let mut r = seq2();
        r.restore(s.quality(), Some(s.recent_window()), phase, until);
        let mut out = Vec::new();
        run(&mut r, 101, T0 + 300 * MS + MS / 2, 1000, &mut out);
        r.flush(&mut out);
        assert_eq!(steps(&out).iter().filter(|(_, p)| p[0] != p[1]).count(), 0);
        // Counters carry over the restore: nothing more late or repeated after it.
        let counts = |q: &[BearerQuality]| q.iter().map(|q| (q.duplicates, q.late)).collect::<Vec<_>>();
        assert_eq!(counts(r.quality()), counts(s.quality()));
    }
}
