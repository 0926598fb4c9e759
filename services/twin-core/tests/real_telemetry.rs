//! The twin on telemetry as a network delivers it: lost, bursty, late, reordered
//! and repeated batches, bearers that drop out, publishers that restart, throws
//! back to back, a one-bearer switch that trips, and twin restarts in every health
//! state. In each, no cause is named that is not true; a true one is named; and
//! a throw's recording holds each sample that arrived, once, and nothing else.
//!
//! Emulated switches (the plant under its controller, sensors with noise,
//! quantisation, jitter and ripple) feed the twin offline, as the service does.

use repoint_api::{BearerNumber, DriveStatus};
use repoint_api::{SiteId, SwitchId};
use std::collections::VecDeque;

use repoint_api::TelemetryBatch;
use repoint_emulator::EmulatedSwitch;
use repoint_emulator::fleet::OFFLINE_EPOCH_NS;
use repoint_emulator::rng::Rng;
use repoint_emulator::scenario::{Fault, FaultKind};
use repoint_emulator::sensors::SensorParams;
use repoint_emulator::switch::Output;
use repoint_estimator::{CauseKind, ThrowOutcome};
use repoint_twin_core::{ThrowRecord, ThrowRecording, Twin, TwinConfig, TwinOutput};

const S: i64 = 1_000_000_000;

/// One emulated switch and its twin, with what the twin said along the way.
struct Bench {
    em: EmulatedSwitch,
    twin: Twin,
    switch: repoint_plant::Switch,
    cfg: TwinConfig,
    /// Every cause named at any time: kind, bearer, message, throw count.
    named: Vec<(CauseKind, Option<u8>, String, u64)>,
    throws: Vec<ThrowRecord>,
    recordings: Vec<ThrowRecording>,
    /// Start of each of the emulator's throws, switch time ns.
    throw_starts: Vec<i64>,
    t_ns: i64,
    delayed: VecDeque<(i64, TelemetryBatch)>,
    rows_late: u64,
    rows: u64,
    /// Every `n`th batch is delivered again `delay` ns after the first copy.
    repeat: Option<(u64, i64)>,
    repeated: u64,
    batches: u64,
    /// The last second of batches each bearer's publisher keeps (its cache).
    cache: Vec<VecDeque<TelemetryBatch>>,
    delivered: u64,
    /// From this switch time on, the switch's clock reads this much off (ns):
    /// its samples and events are stamped so.
    clock_step: Option<(i64, i64)>,
    /// Drive faults unreported: no event, and the samples' drive status says
    /// running (a drive that goes off and says nothing).
    drop_drive_faults: bool,
}

fn fault(kind: FaultKind, bearer: Option<u8>, start_throw: u32, magnitude: f64, duration_s: Option<f64>) -> Fault {
    Fault {
        switch: "sw-001".into(),
        bearer: bearer.map(|n| BearerNumber::new(n).expect("a bearer number")),
        kind,
        start_throw,
        ramp_throws: 0,
        magnitude,
        at_deg: None,
        width_deg: None,
        duration_s,
        channel: None,
        on_throws: None,
        off_throws: None,
    }
}

impl Bench {
    fn new(preset: &'static str, faults: Vec<Fault>, interval_s: f64, seed: u64) -> Self {
        Self::of(
            repoint_plant::presets::preset(preset).expect("preset"),
            faults,
            interval_s,
            seed,
        )
    }

    /// The switch `sw`, emulated and twinned as defined.
    fn of(sw: repoint_plant::Switch, faults: Vec<Fault>, interval_s: f64, seed: u64) -> Self {
        let mut cfg = TwinConfig::default();
        // Every row handed on, to count what the twin took sample by sample.
        cfg.record.raw_rows = true;
        let em = EmulatedSwitch::new(
            SiteId::new("site-1").expect("valid"),
            SwitchId::new("sw-001").expect("valid"),
            sw.clone(),
            cfg.sample_rate_hz,
            10,
            SensorParams::default(),
            faults,
            seed,
            interval_s,
            0.5,
            OFFLINE_EPOCH_NS,
        )
        .expect("emulator");
        let twin = Twin::new(&"site-1/sw-001".parse().expect("valid"), 0, sw.clone(), &cfg).expect("twin");
        Self {
            em,
            twin,
            switch: sw,
            cfg,
            named: Vec::new(),
            throws: Vec::new(),
            recordings: Vec::new(),
            throw_starts: Vec::new(),
            t_ns: OFFLINE_EPOCH_NS,
            delayed: VecDeque::new(),
            rows_late: 0,
            rows: 0,
            repeat: None,
            repeated: 0,
            batches: 0,
            cache: Vec::new(),
            delivered: 0,
            clock_step: None,
            drop_drive_faults: false,
        }
    }

    /// Switch time since the start of the emulator's current throw, s.
    fn throw_elapsed_s(&self) -> f64 {
        self.throw_starts
            .last()
            .map_or(-1.0, |&t| (self.t_ns - t) as f64 * 1e-9)
    }

    fn deliver(&mut self, b: &TelemetryBatch) {
        self.delivered += b.samples.len() as u64;
        let mut out = TwinOutput::default();
        self.twin.ingest(b, &mut out).expect("a bearer of the switch");
        self.take(out);
    }

    fn take(&mut self, out: TwinOutput) {
        self.rows += out.rows.len() as u64;
        self.rows_late += out.rows.iter().filter(|r| r.model.is_none()).count() as u64;
        self.throws.extend(out.throws);
        self.recordings.extend(out.recordings);
        let h = self.twin.health();
        for c in &h.causes {
            if !self
                .named
                .iter()
                .any(|n| n.0 == c.kind && n.1 == c.bearer.map(u8::from))
            {
                self.named
                    .push((c.kind, c.bearer.map(u8::from), c.message.clone(), h.throws_judged));
            }
        }
    }

    /// Run until the emulator has made `throws` throws and the last is over; every
    /// batch passes `net`, which says when (switch time, ns) it arrives, or never.
    fn run(&mut self, throws: u32, net: impl FnMut(&Bench, &mut TelemetryBatch) -> Option<i64>) {
        self.run_until(
            |b| b.em.throws() >= throws && !b.em.sim().is_throwing() && b.throw_elapsed_s() > 2.4,
            throws,
            net,
        );
    }

    /// Run until `stop` (at most `throws` + 2 throws' time).
    fn run_until(
        &mut self,
        stop: impl Fn(&Bench) -> bool,
        throws: u32,
        mut net: impl FnMut(&Bench, &mut TelemetryBatch) -> Option<i64>,
    ) {
        let mut out = Output::default();
        let limit = self.t_ns + i64::from(throws + 2) * 4 * S;
        loop {
            let before = self.em.throws();
            self.em.step(&mut out).expect("steps");
            self.t_ns += S / 1000;
            if self.em.throws() > before {
                self.throw_starts.push(self.t_ns);
            }
            for e in &out.events {
                if self.drop_drive_faults && matches!(e.event, repoint_api::Event::DriveFault { .. }) {
                    continue;
                }
                let mut e = e.clone();
                if let Some((from, shift)) = self.clock_step
                    && e.t_ns >= from
                {
                    e.t_ns += shift;
                }
                self.twin.event(&e);
            }
            for mut b in std::mem::take(&mut out.batches) {
                if self.drop_drive_faults {
                    for s in b.samples.iter_mut().filter(|s| s.drive_status == DriveStatus::Tripped) {
                        s.drive_status = DriveStatus::Running;
                    }
                }
                if let Some((from, shift)) = self.clock_step {
                    b.samples
                        .iter_mut()
                        .filter(|s| s.t_ns >= from)
                        .for_each(|s| s.t_ns += shift);
                }
                self.batches += 1;
                let i = b.bearer.index();
                if self.cache.len() <= i {
                    self.cache.resize(i + 1, VecDeque::new());
                }
                self.cache[i].push_back(b.clone());
                if self.cache[i].len() > 100 {
                    self.cache[i].pop_front();
                }
                if let Some(at) = net(self, &mut b) {
                    if let Some((n, delay)) = self.repeat
                        && self.batches.is_multiple_of(n)
                    {
                        self.repeated += 1;
                        self.arrive(at + delay, b.clone());
                    }
                    self.arrive(at, b);
                }
            }
            while self.delayed.front().is_some_and(|(t, _)| *t <= self.t_ns) {
                if let Some((_, b)) = self.delayed.pop_front() {
                    self.deliver(&b);
                }
            }
            out.clear();
            if stop(self) || self.t_ns > limit {
                break;
            }
        }
    }

    /// Deliver what is still on its way, and step through what the twin holds.
    fn finish(&mut self) {
        while let Some((_, b)) = self.delayed.pop_front() {
            self.deliver(&b);
        }
        let mut out = TwinOutput::default();
        self.twin.flush(&mut out);
        self.take(out);
    }

    fn arrive(&mut self, at: i64, b: TelemetryBatch) {
        let i = self.delayed.partition_point(|(t, _)| *t <= at);
        self.delayed.insert(i, (at, b));
    }

    /// Restart the twin from its checkpoint; `kill`: what it held is lost.
    fn restart(&mut self, kill: bool) {
        let mut out = TwinOutput::default();
        if !kill {
            self.twin.flush(&mut out);
        }
        self.take(out);
        let json = self
            .twin
            .checkpoint_json()
            .expect("every piece of twin state serialises");
        let mut twin = Twin::new(
            &"site-1/sw-001".parse().expect("valid"),
            0,
            self.switch.clone(),
            &self.cfg,
        )
        .expect("twin");
        assert_eq!(twin.restore_json(&json).expect("restores"), vec![]);
        self.twin = twin;
    }

    /// A restarted subscriber gets each publisher's cache, one bearer after another,
    /// the last bearer first.
    fn replay_caches(&mut self) {
        let cached: Vec<TelemetryBatch> = self.cache.iter().rev().flatten().cloned().collect();
        for b in &cached {
            self.deliver(b);
        }
    }

    /// Causes named other than those allowed.
    fn wrong(&self, allowed: &[(CauseKind, Option<u8>)]) -> Vec<String> {
        self.named
            .iter()
            .filter(|n| !allowed.contains(&(n.0, n.1)))
            .map(|n| format!("{} (after {} judged)", n.2, n.3))
            .collect()
    }

    fn named(&self, kind: CauseKind, bearer: Option<u8>) -> bool {
        self.named.iter().any(|n| n.0 == kind && n.1 == bearer)
    }

    fn standing(&self) -> Vec<String> {
        self.twin.health().causes.iter().map(|c| c.message.clone()).collect()
    }
}

fn on_time(b: &Bench, _: &mut TelemetryBatch) -> Option<i64> {
    Some(b.t_ns)
}

/// Throws of the emulator before faults and drop-outs start: skip 1, learn 6.
const BASELINE: u32 = 7;

fn missing(b: u8) -> (CauseKind, Option<u8>) {
    (CauseKind::TelemetryMissing, Some(b))
}

#[test]
fn healthy_telemetry_on_time_names_nothing_and_every_throw_is_judged() {
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 1);
    b.run(16, on_time);
    assert!(b.wrong(&[]).is_empty(), "{:?}", b.wrong(&[]));
    assert_eq!(b.throws.len(), 16);
    assert!(
        b.throws.iter().all(|t| t.outcome == ThrowOutcome::Locked),
        "{:?}",
        b.throws
    );
    assert_eq!(b.twin.health().throws_judged, 16 - u64::from(BASELINE));
    assert_eq!(b.rows_late, 0);
}

/// A healthy switch's margin moves from throw to throw within what its σ
/// says: each reading within 3σ of the last once the estimates' scatter is
/// known (here about 0.02 N·m against σ 0.027: the filter's σ is the wider,
/// and the scatter widens it only where the estimates move more).
#[test]
fn margins_move_from_throw_to_throw_within_their_sigma() {
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 3);
    let mut sw = repoint_plant::presets::case_study();
    // The estimates' part of σ alone: the definition's tolerances are the same
    // every throw and would hide how far the margin moves.
    sw.params.tolerance = repoint_plant::switch::DefinitionTolerance {
        gearhead_efficiency_abs: 0.0,
        hopper_mass: 0.0,
        rail_stiffness: 0.0,
    };
    let mut readings = Vec::new();
    for n in BASELINE + 1..=BASELINE + 10 {
        b.run(n, on_time);
        let status = b.twin.status();
        let live = repoint_twin_core::margins::live(&sw, &status).expect("margins");
        let all = &live.scenarios[0];
        let worst = (all.bearers.iter())
            .min_by(|x, y| x.min_margin_nm.total_cmp(&y.min_margin_nm))
            .expect("bearers");
        let scattered = status.bearers.iter().all(|x| x.estimate_scatter.is_some());
        readings.push((worst.min_margin_nm, worst.sigma_nm.expect("estimated"), scattered));
    }
    let judged: Vec<_> = readings.iter().filter(|r| r.2).collect();
    assert!(judged.len() >= 5, "{readings:?}");
    for w in judged.windows(2) {
        let ((m0, s0, _), (m1, s1, _)) = (w[0], w[1]);
        assert!(
            (m1 - m0).abs() <= 3.0 * s0.hypot(*s1),
            "{m0} ± {s0} then {m1} ± {s1}: {readings:?}"
        );
    }
}

#[test]
fn one_lost_batch_on_one_bearer_leaves_the_bearers_aligned() {
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 2);
    let mut lost = false;
    b.run(16, |b, batch| {
        let mid_throw = b.em.throws() == 9 && b.throw_elapsed_s() > 0.6;
        if batch.bearer == 2 && mid_throw && !lost {
            lost = true;
            return None;
        }
        Some(b.t_ns)
    });
    assert!(lost);
    assert!(b.wrong(&[]).is_empty(), "{:?}", b.wrong(&[]));
    let q = &b.twin.status().bearers[1].quality;
    assert_eq!(q.missing, 10, "{q:?}");
    assert_eq!(b.twin.status().bearers[0].quality.missing, 0);
}

#[test]
fn random_and_bursty_batch_loss_names_at_most_missing_telemetry() {
    for (loss, burst, seed) in [(0.01, false, 3), (0.05, false, 4), (0.01, true, 5)] {
        let mut rng = Rng::new(seed);
        let mut b = Bench::new("case-study-mainline", vec![], 2.5, seed);
        b.run(18, |b, _| {
            // Bursts: 0.3 s of every bearer lost every 7 s.
            let t_s = (b.t_ns - OFFLINE_EPOCH_NS) as f64 * 1e-9;
            let in_burst = burst && t_s.rem_euclid(7.0) < 0.3;
            (!in_burst && rng.uniform() >= loss).then_some(b.t_ns)
        });
        let allowed = [missing(1), missing(2), missing(3)];
        assert!(
            b.wrong(&allowed).is_empty(),
            "loss {loss}, burst {burst}: {:?}",
            b.wrong(&allowed)
        );
        assert!(b.twin.health().throws_judged >= 6, "loss {loss}: {:?}", b.twin.health());
    }
}

#[test]
fn a_dropout_of_any_length_on_any_bearers_names_only_missing_telemetry() {
    let sets: [&[u8]; 3] = [&[2], &[1, 3], &[1, 2, 3]];
    for (i, bearers) in sets.into_iter().enumerate() {
        for (k, d) in [0.01, 0.25, 1.0, 2.0].into_iter().enumerate() {
            let mut b = Bench::new("case-study-mainline", vec![], 2.5, 10 + 10 * i as u64 + k as u64);
            b.run(BASELINE + 5, |b, batch| {
                let into = b.throw_elapsed_s();
                let out = b.em.throws() == BASELINE + 2 && (0.4..0.4 + d).contains(&into);
                (!(out && bearers.contains(&batch.bearer.get()))).then_some(b.t_ns)
            });
            let allowed: Vec<_> = bearers.iter().map(|&n| missing(n)).collect();
            let ctx = format!("{d} s on bearers {bearers:?}");
            assert!(b.wrong(&allowed).is_empty(), "{ctx}: {:?}", b.wrong(&allowed));
            // Long enough to matter (over a tenth of a throw): named on each of them.
            if d >= 0.25 {
                for &n in bearers {
                    assert!(b.named(CauseKind::TelemetryMissing, Some(n)), "{ctx}: {:?}", b.named);
                }
            }
            // The throws after it are judged normally: nothing stands at the end.
            assert!(b.standing().is_empty(), "{ctx}: {:?}", b.standing());
        }
    }
}

#[test]
fn reordering_within_the_window_loses_nothing_and_beyond_it_is_stored_late() {
    let mut rng = Rng::new(21);
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 21);
    // A fifth of the batches 30 ms late: within the 100 ms window.
    b.run(12, |b, _| {
        Some(b.t_ns + if rng.uniform() < 0.2 { 30_000_000 } else { 0 })
    });
    assert!(b.wrong(&[]).is_empty(), "{:?}", b.wrong(&[]));
    for q in b.twin.status().bearers.iter().map(|s| s.quality.clone()) {
        assert_eq!((q.missing, q.late), (0, 0), "{q:?}");
    }

    let mut rng = Rng::new(22);
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 22);
    // One in a hundred batches 300 ms late: beyond the window, stored, not stepped.
    b.run(12, |b, _| {
        Some(b.t_ns + if rng.uniform() < 0.01 { 300_000_000 } else { 0 })
    });
    let allowed = [missing(1), missing(2), missing(3)];
    assert!(b.wrong(&allowed).is_empty(), "{:?}", b.wrong(&allowed));
    let late: u64 = b.twin.status().bearers.iter().map(|s| s.quality.late).sum();
    assert!(late > 0);
    assert_eq!(late, b.rows_late, "every late sample stored, without model values");
}

#[test]
fn duplicates_and_a_publisher_restart_are_counted_and_name_nothing() {
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 31);
    let restart_at = OFFLINE_EPOCH_NS + 20 * S;
    // One batch in fifty recovered twice from a publisher cache, half a second on.
    b.repeat = Some((50, S / 2));
    b.run(14, on_time);
    b.finish();
    // Replay the copies (a publisher cache recovered twice) and a restarted
    // publisher's renumbered batches into a fresh run of the same switch.
    let mut b2 = Bench::new("case-study-mainline", vec![], 2.5, 31);
    let mut seq_base = [0u64; 3];
    b2.run(14, |b, batch| {
        if batch.samples[0].t_ns >= restart_at {
            let base = &mut seq_base[batch.bearer.index()];
            if *base == 0 {
                *base = batch.samples[0].seq - 1;
            }
            for s in &mut batch.samples {
                s.seq -= *base;
            }
        }
        Some(b.t_ns).filter(|_| batch.samples[0].seq > 0)
    });
    let dup: u64 = b.twin.status().bearers.iter().map(|s| s.quality.duplicates).sum();
    assert_eq!(dup, 10 * b.repeated, "every repeated sample counted");
    assert!(b.repeated > 50);
    let restarts: u64 = b2.twin.status().bearers.iter().map(|s| s.quality.restarts).sum();
    assert_eq!(restarts, 3, "one publisher restart seen on each bearer");
    assert!(b.wrong(&[]).is_empty(), "{:?}", b.wrong(&[]));
    assert!(b2.wrong(&[]).is_empty(), "{:?}", b2.wrong(&[]));
}

#[test]
fn a_clock_stepping_mid_throw_loses_nothing_and_names_nothing() {
    // The switch's clock steps 30 s ahead, or 20 s back, in the middle of a
    // throw (a controller's clock set), or by less than a silence window (an
    // NTP step, from 128 ms): its telemetry goes on. The throw under way is
    // judged whole, on one clock, and nothing is missing.
    for shift in [S * 7 / 10, -S * 7 / 10, 3 * S, -3 * S, 30 * S, -20 * S] {
        let mut b = Bench::new("case-study-mainline", vec![], 2.5, 71);
        b.run_until(
            |b| b.em.throws() == BASELINE + 2 && b.throw_elapsed_s() > 1.0,
            20,
            on_time,
        );
        b.clock_step = Some((b.t_ns, shift));
        b.run(BASELINE + 5, on_time);
        b.finish();
        let q = &b.twin.status().bearers;
        assert!(q.iter().all(|s| s.quality.missing == 0), "shift {shift}: {q:?}");
        assert!(q.iter().any(|s| s.quality.clock_jumps == 1), "shift {shift}");
        assert!(
            b.throws
                .iter()
                .all(|t| t.outcome == ThrowOutcome::Locked && (1.8..2.5).contains(&t.duration_s)),
            "shift {shift}: {:?}",
            b.throws.iter().map(|t| (t.outcome, t.duration_s)).collect::<Vec<_>>()
        );
        assert!(b.throws.len() as u32 >= BASELINE + 4, "shift {shift}");
        assert!(b.wrong(&[]).is_empty(), "shift {shift}: {:?}", b.wrong(&[]));
        // Each throw's recording whole, on one clock: every bearer's samples a
        // millisecond apart from the margin before to the margin after.
        assert!(!b.recordings.is_empty());
        for r in &b.recordings {
            assert!(!r.truncated, "shift {shift}");
            for bearer in 1..=3 {
                let t: Vec<i64> = r
                    .rows
                    .iter()
                    .filter(|x| x.bearer == bearer)
                    .map(|x| x.sample.t_ns)
                    .collect();
                assert!(t.len() >= 2_200, "shift {shift}: bearer {bearer}: {} rows", t.len());
                let widest = t.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0);
                assert!(widest < 5_000_000, "shift {shift}: bearer {bearer}: a {widest} ns step");
            }
        }
    }
}

#[test]
fn a_throw_seen_only_in_part_is_incomplete_never_a_short_whole_one() {
    // A store-and-forward logger's burst after a 20 s outage, with the queue
    // dropping a run of batches in it; and the twin's first samples mid-throw.
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 72);
    b.run_until(
        |b| b.em.throws() == BASELINE + 2 && b.throw_elapsed_s() > 0.8,
        20,
        on_time,
    );
    let (held_from, release_at) = (b.t_ns, b.t_ns + 20 * S);
    let mut dropped = 0;
    b.run(BASELINE + 9, |b, _| {
        if b.t_ns < release_at {
            // Held back by the logger, then a queue's worth dropped.
            if b.t_ns < held_from + 3 * S && dropped < 600 {
                dropped += 1;
                return None;
            }
            return Some(release_at);
        }
        Some(b.t_ns)
    });
    b.finish();
    for t in &b.throws {
        assert!(
            t.outcome == ThrowOutcome::Incomplete || (1.8..2.5).contains(&t.duration_s),
            "{:?} in {} s",
            t.outcome,
            t.duration_s
        );
    }
    assert!(b.throws.iter().any(|t| t.outcome == ThrowOutcome::Incomplete));
    let allowed = [missing(1), missing(2), missing(3)];
    assert!(b.wrong(&allowed).is_empty(), "{:?}", b.wrong(&allowed));

    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 73);
    b.run_until(|b| b.em.throws() == 1 && b.throw_elapsed_s() > 1.2, 20, |_, _| None);
    b.run(4, on_time);
    b.finish();
    assert_eq!(b.throws[0].outcome, ThrowOutcome::Incomplete, "{:?}", b.throws[0]);
    assert!(b.throws[1..].iter().all(|t| t.outcome == ThrowOutcome::Locked));
}

#[test]
fn back_to_back_throws_are_each_judged() {
    for interval in [2.0, 2.3] {
        let mut b = Bench::new(
            "case-study-mainline",
            vec![fault(FaultKind::FrictionRise, Some(2), 10, 2.0, None)],
            interval,
            40,
        );
        b.run(15, on_time);
        assert!(b.throws.len() >= 14, "{interval} s: {} throws", b.throws.len());
        assert!(
            b.wrong(&[(CauseKind::FrictionRise, Some(2))]).is_empty(),
            "{interval} s: {:?}",
            b.named
        );
        assert!(b.named(CauseKind::FrictionRise, Some(2)), "{interval} s: {:?}", b.named);
    }
}

#[test]
fn a_bearer_whose_drive_goes_off_unreported_is_named_from_its_idle_current() {
    // No drive-fault event: the twin's model still counts the bearer as
    // working, so only its current (idle where the model's rail load needs
    // current) can say it has stopped carrying. The others then carry its
    // share: the throw that shows it judges nothing of theirs, and from then
    // on the model leaves the bearer out, so nothing is named on them, and a
    // fault of theirs is (bearer 3's friction doubling two throws later).
    for bearer in [1, 2] {
        let mut b = Bench::new(
            "case-study-mainline",
            vec![
                fault(FaultKind::BearerFailure, Some(bearer), BASELINE + 1, 1.0, None),
                fault(FaultKind::FrictionRise, Some(3), BASELINE + 3, 2.0, None),
            ],
            2.5,
            52,
        );
        b.drop_drive_faults = true;
        b.run(BASELINE + 7, on_time);
        let right = [
            (CauseKind::NotContributing, Some(bearer)),
            (CauseKind::FrictionRise, Some(3)),
        ];
        for (kind, n) in right {
            assert!(
                b.named(kind, n),
                "bearer {bearer}: {kind:?} on {n:?} not named: {:?}",
                b.named
            );
        }
        assert!(b.wrong(&right).is_empty(), "bearer {bearer}: {:?}", b.named);
        let status = b.twin.status();
        assert!(
            !status.bearers[usize::from(bearer) - 1].working,
            "bearer {bearer} in the model"
        );
        let standing = status.health.causes.iter().map(|c| (c.kind, c.bearer.map(u8::from)));
        assert_eq!(standing.collect::<Vec<_>>(), right, "bearer {bearer}");
    }
}

#[test]
fn a_restart_while_a_bearer_is_presumed_off_keeps_it_out_and_named() {
    // The presumption lives in the health monitor, which the checkpoint holds:
    // a restarted twin neither takes the bearer back in (and names its share on
    // the others) nor has to learn again that it is off.
    for kill in [false, true] {
        let mut b = Bench::new(
            "case-study-mainline",
            vec![fault(FaultKind::BearerFailure, Some(2), BASELINE + 1, 1.0, None)],
            2.5,
            54,
        );
        b.drop_drive_faults = true;
        b.run(BASELINE + 3, on_time);
        let out_and_named = |b: &Bench| {
            let s = b.twin.status();
            let named = (s.health.causes.iter())
                .any(|c| c.kind == CauseKind::NotContributing && c.bearer.map(u8::from) == Some(2));
            !s.bearers[1].working && named
        };
        assert!(
            out_and_named(&b),
            "kill {kill}: not presumed off before the restart: {:?}",
            b.named
        );
        b.restart(kill);
        b.replay_caches();
        assert!(
            out_and_named(&b),
            "kill {kill}: back in the model or unnamed after the restart"
        );
        b.run(BASELINE + 6, on_time);
        assert!(
            out_and_named(&b),
            "kill {kill}: back in the model or unnamed three throws on"
        );
        let right = [(CauseKind::NotContributing, Some(2))];
        assert!(b.wrong(&right).is_empty(), "kill {kill}: {:?}", b.named);
        let standing: Vec<_> = (b.twin.status().health.causes.iter())
            .map(|c| (c.kind, c.bearer.map(u8::from)))
            .collect();
        assert_eq!(standing, right, "kill {kill}");
    }
}

/// The case-study mainline switch with its failed drives staying meshed.
fn back_driven_mainline() -> repoint_plant::Switch {
    let mut p = repoint_plant::presets::preset("case-study-mainline")
        .expect("preset")
        .params;
    p.failed_bearer = repoint_plant::switch::FailedBearer::BackDriven;
    repoint_plant::Switch::new(p).expect("valid")
}

#[test]
fn a_tripped_bearer_dragged_by_the_rail_learns_nothing_wrong_while_it_is_out() {
    // Back-driven: the tripped bearer's cam, gearhead and motor turn with the
    // rail while its drive is off. Out of the model it carries no rail load the
    // twin knows, so what its motor does then is not its friction; repaired, it
    // is judged on its baseline as before, and nothing is named on it or the
    // others but the trip.
    let sw = back_driven_mainline();
    for bearer in [1, 2, 3] {
        let mut b = Bench::of(
            sw.clone(),
            vec![fault(
                FaultKind::BearerFailure,
                Some(bearer),
                BASELINE + 1,
                1.0,
                Some(6.0),
            )],
            2.5,
            55,
        );
        // Each working bearer's friction and rail-load factor before the trip and
        // after its two throws out: the others drag it round, and that is rail
        // load the model's tie shares among them, not their friction.
        let factors = |b: &Bench| {
            let s = b.twin.status();
            (s.bearers.iter())
                .map(|x| (x.estimates.friction_factor, x.estimates.load_factor))
                .collect::<Vec<_>>()
        };
        b.run(BASELINE, on_time);
        let before = factors(&b);
        b.run(BASELINE + 2, on_time);
        let out = factors(&b);
        for w in 0..3 {
            let ((f0, l0), (f1, l1)) = (before[w], out[w]);
            // The tripped bearer itself learns nothing once out of the model (a
            // little in the throw it trips in, before the trip is reported).
            let within = if w + 1 == usize::from(bearer) { 0.02 } else { 0.1 };
            assert!(
                (f1 / f0 - 1.0).abs() < within && (l1 / l0 - 1.0).abs() < within,
                "bearer {bearer} out: bearer {}'s friction {f0:.3} -> {f1:.3}, rail load {l0:.3} -> {l1:.3}",
                w + 1
            );
        }
        b.run(BASELINE + 8, on_time);
        let right = [(CauseKind::NotContributing, Some(bearer))];
        assert!(b.named(right[0].0, right[0].1), "bearer {bearer}: {:?}", b.named);
        assert!(b.wrong(&right).is_empty(), "bearer {bearer}: {:?}", b.named);
        assert!(b.standing().is_empty(), "bearer {bearer}: {:?}", b.standing());
    }
}

#[test]
fn a_bearer_helped_by_a_dragged_hopper_is_not_taken_for_one_off() {
    // Bearer 3 (at the toe) tripped and dragged for a dozen throws: past the top
    // of its stroke its hopper pushes the others round, so in one direction
    // bearer 1 draws next to nothing where the rail alone loads it. Judged on the
    // rail alone it read idle for 27 to 30 % of those throws, against the 30 %
    // that names a drive off, and was named not contributing on some draws of
    // the evaluation. With the bar at a third of that, nothing still.
    for seed in [61, 62] {
        let mut b = Bench::of(
            back_driven_mainline(),
            vec![fault(FaultKind::BearerFailure, Some(3), BASELINE + 1, 1.0, None)],
            2.5,
            seed,
        );
        b.cfg.health.idle_fraction = [0.1, 0.5];
        b.twin = Twin::new(&"site-1/sw-001".parse().expect("valid"), 0, b.switch.clone(), &b.cfg).expect("twin");
        b.run(BASELINE + 14, on_time);
        let right = [(CauseKind::NotContributing, Some(3))];
        assert!(b.named(right[0].0, right[0].1), "seed {seed}: {:?}", b.named);
        assert!(b.wrong(&right).is_empty(), "seed {seed}: {:?}", b.named);
    }
}

#[test]
fn a_tripped_bearer_dragged_with_its_telemetry_gone_leaves_the_others_judged() {
    // Its drive dead and its telemetry with it: what it takes to turn comes from
    // the working cams' motion, which the rail holds it to, so the others go on
    // learning, and a friction rise on one of them is named.
    let sw = back_driven_mainline();
    let mut b = Bench::of(
        sw,
        vec![
            fault(FaultKind::BearerFailure, Some(1), BASELINE + 1, 1.0, None),
            fault(FaultKind::FrictionRise, Some(3), BASELINE + 3, 2.0, None),
        ],
        2.5,
        56,
    );
    b.run(BASELINE + 7, |b, batch| {
        let silent = batch.bearer.index() == 0 && b.em.throws() > BASELINE + 1;
        (!silent).then_some(b.t_ns)
    });
    let right = [
        (CauseKind::NotContributing, Some(1)),
        missing(1),
        (CauseKind::FrictionRise, Some(3)),
    ];
    assert!(b.named(CauseKind::FrictionRise, Some(3)), "{:?}", b.named);
    assert!(b.wrong(&right).is_empty(), "{:?}", b.named);
}

#[test]
fn a_bearer_whose_drive_comes_back_unreported_is_taken_back_into_the_model() {
    // Off for two throws, unreported, then running again (repaired at the first
    // throw after its 4 s): named while off, out of the model meanwhile, back in
    // once it carries, and nothing named on the others throughout.
    let mut b = Bench::new(
        "case-study-mainline",
        vec![fault(FaultKind::BearerFailure, Some(2), BASELINE + 1, 1.0, Some(4.0))],
        2.5,
        53,
    );
    b.drop_drive_faults = true;
    // Through the second throw it is off (the first shows it, judged about 0.5 s
    // into this one; `throws()` counts the one under way), it stays out, named.
    let in_second = |b: &Bench| b.em.throws() == BASELINE + 3 && (0.8..1.8).contains(&b.throw_elapsed_s());
    let (seen, out_through) = (std::cell::Cell::new(0u32), std::cell::Cell::new(true));
    b.run_until(
        |b| {
            if in_second(b) {
                let s = b.twin.status();
                let named = (s.health.causes.iter())
                    .any(|c| c.kind == CauseKind::NotContributing && c.bearer.map(u8::from) == Some(2));
                out_through.set(out_through.get() && !s.bearers[1].working && named);
                seen.set(seen.get() + 1);
            }
            b.em.throws() >= BASELINE + 8 && !b.em.sim().is_throwing() && b.throw_elapsed_s() > 2.4
        },
        BASELINE + 8,
        on_time,
    );
    assert!(b.named(CauseKind::NotContributing, Some(2)), "{:?}", b.named);
    assert!(
        seen.get() > 0 && out_through.get(),
        "bearer 2 in the model or not named through its second throw off"
    );
    assert!(b.twin.status().bearers[1].working, "bearer 2 not taken back in");
    assert!(b.standing().is_empty(), "{:?}", b.standing());
    assert!(
        b.wrong(&[(CauseKind::NotContributing, Some(2))]).is_empty(),
        "{:?}",
        b.named
    );
}

#[test]
fn a_one_bearer_switch_that_trips_or_goes_silent_is_named() {
    let mut b = Bench::new(
        "lab-demonstrator",
        vec![fault(FaultKind::BearerFailure, Some(1), BASELINE + 1, 1.0, None)],
        2.5,
        50,
    );
    b.run(BASELINE + 4, on_time);
    assert!(b.named(CauseKind::NotContributing, Some(1)), "{:?}", b.named);
    assert!(
        b.wrong(&[(CauseKind::NotContributing, Some(1))]).is_empty(),
        "{:?}",
        b.named
    );
    assert!(
        b.throws.iter().any(|t| t.outcome == ThrowOutcome::DidNotMove),
        "{:?}",
        b.throws.iter().map(|t| t.outcome).collect::<Vec<_>>()
    );

    let mut b = Bench::new("lab-demonstrator", vec![], 2.5, 51);
    b.run(BASELINE + 4, |b, _| {
        let out = b.em.throws() == BASELINE + 2 && (0.3..1.3).contains(&b.throw_elapsed_s());
        (!out).then_some(b.t_ns)
    });
    assert!(b.named(CauseKind::TelemetryMissing, Some(1)), "{:?}", b.named);
    assert!(b.wrong(&[missing(1)]).is_empty(), "{:?}", b.named);
}

#[test]
fn a_restart_in_every_health_state_keeps_what_was_learnt_and_raises_nothing() {
    // Learning, healthy and judged, a fault standing; stopped cleanly and killed.
    for kill in [false, true] {
        for restart_before in [3, 10] {
            let mut b = Bench::new("case-study-mainline", vec![], 2.5, 60);
            b.run(restart_before, on_time);
            let before = b.twin.status();
            b.restart(kill);
            b.replay_caches();
            assert_eq!(
                b.twin.status().throws,
                before.throws,
                "{:#?}",
                &b.throws[b.throws.len().saturating_sub(3)..]
            );
            assert_eq!(b.twin.health().baseline_throws, before.health.baseline_throws);
            b.run(restart_before + 6, on_time);
            assert!(
                b.wrong(&[]).is_empty(),
                "restart before {restart_before}, kill {kill}: {:?}",
                b.named
            );
        }
        // Mid-throw: the restored twin takes the throw up where the caches resume it.
        let mut b = Bench::new("case-study-mainline", vec![], 2.5, 62);
        b.run_until(
            |b| b.em.throws() == BASELINE + 2 && b.throw_elapsed_s() > 1.0,
            20,
            on_time,
        );
        let before = b.twin.status().throws;
        b.restart(kill);
        b.replay_caches();
        b.run(BASELINE + 5, on_time);
        assert!(b.twin.status().throws >= before + 3, "kill {kill}");
        assert!(b.wrong(&[]).is_empty(), "mid-throw restart, kill {kill}: {:?}", b.named);

        let mut b = Bench::new(
            "case-study-mainline",
            vec![fault(FaultKind::FrictionRise, Some(3), BASELINE + 1, 2.0, None)],
            2.5,
            61,
        );
        b.run(BASELINE + 5, on_time);
        assert!(!b.standing().is_empty(), "the fault is named before the restart");
        let judged = b.twin.health().throws_judged;
        b.restart(kill);
        b.replay_caches();
        assert_eq!(
            b.twin.health().throws_judged,
            judged,
            "the baseline and its count survive"
        );
        assert!(
            b.standing().iter().any(|m| m.contains("bearer 3")),
            "still named right after the restart: {:?}",
            b.standing()
        );
        b.run(BASELINE + 8, on_time);
        assert!(
            b.standing().iter().any(|m| m.contains("friction")),
            "{:?}",
            b.standing()
        );
        assert!(
            b.wrong(&[(CauseKind::FrictionRise, Some(3))]).is_empty(),
            "{:?}",
            b.named
        );
    }
}

#[test]
fn the_configuration_s_settings_win_over_a_restored_checkpoint() {
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 70);
    b.run(4, on_time);
    let json = b.twin.checkpoint_json().expect("serialises");
    let mut cfg = TwinConfig::default();
    cfg.health.baseline_throws = 3;
    cfg.health.friction_ratio = [1.2, 1.5];
    let sw = repoint_plant::presets::case_study();
    let mut twin = Twin::new(&"site-1/sw-001".parse().expect("valid"), 0, sw, &cfg).expect("twin");
    assert_eq!(twin.restore_json(&json).expect("restores"), vec![]);
    assert_eq!(twin.health().baseline_needed, 3);
    let restored: serde_json::Value = serde_json::from_str(&twin.checkpoint_json().expect("serialises")).expect("json");
    assert_eq!(
        restored["monitor"]["params"]["friction_ratio"],
        serde_json::json!([1.2, 1.5])
    );
}

#[test]
fn nothing_held_is_lost_at_shutdown() {
    // Bearer 2 falls silent for the last second: the twin holds the others' samples
    // for the silence window. A shutdown steps through them, and every sample
    // delivered becomes a row.
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 80);
    let end = OFFLINE_EPOCH_NS + 9 * S;
    b.run_until(
        |b| b.t_ns >= end,
        5,
        |b, batch| (batch.bearer != 2 || b.t_ns < end - S).then_some(b.t_ns),
    );
    let before = b.rows;
    b.finish();
    assert!(b.rows > before + 1500, "{} rows held", b.rows - before);
    assert_eq!(b.rows, b.delivered, "every delivered sample stored");
}

#[test]
fn overload_drops_at_the_twin_s_queue_name_at_most_missing_telemetry() {
    // A full queue drops whatever comes, any bearer: 40 batches in a row, twice,
    // one of them mid-throw.
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 90);
    let mut dropped = [0; 2];
    b.run(BASELINE + 6, |b, _| {
        let t = b.throw_elapsed_s();
        let window = match b.em.throws() {
            n if n == BASELINE + 1 && t > 0.8 => Some(0),
            n if n == BASELINE + 3 && t > 2.3 => Some(1),
            _ => None,
        };
        if let Some(w) = window
            && dropped[w] < 40
        {
            dropped[w] += 1;
            return None;
        }
        Some(b.t_ns)
    });
    assert_eq!(dropped, [40, 40]);
    let allowed = [missing(1), missing(2), missing(3)];
    assert!(b.wrong(&allowed).is_empty(), "{:?}", b.wrong(&allowed));
    assert!(b.standing().is_empty(), "{:?}", b.standing());
}

#[test]
fn a_restarted_subscriber_whose_cache_misses_part_of_the_outage_names_nothing() {
    // Killed mid-throw and down 0.5 s; on the way back bearer 1's publisher has kept
    // only its last 0.1 s, the others reach back over the outage: bearer 1 shows a
    // gap that is the service's own, not the switch's.
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 63);
    b.run_until(
        |b| b.em.throws() == BASELINE + 2 && b.throw_elapsed_s() > 0.4,
        20,
        on_time,
    );
    b.restart(true);
    let down = b.t_ns;
    let up = b.t_ns + S / 2;
    b.run_until(|b| b.t_ns >= up, 20, |_, _| None);
    if let Some(c) = b.cache.get_mut(0) {
        while c.len() > 10 {
            c.pop_front();
        }
    }
    b.replay_caches();
    b.run(BASELINE + 5, on_time);
    assert!(b.wrong(&[]).is_empty(), "{:?}", b.named);
    // The throw under way: bearer 1's record says how much of it it has no
    // sample for (its peak and energy rest on the rest), though health does not
    // count the service's own gap as the switch's.
    let t = b
        .throws
        .iter()
        .find(|t| t.started_ns <= down && down <= t.ended_ns)
        .expect("the throw under way is recorded");
    let unseen: Vec<f64> = t.bearers.iter().map(|x| x.missing_fraction).collect();
    assert!(
        unseen[0] > 0.1 && unseen[0] > unseen[1] + 0.1,
        "{:?}: {unseen:?}",
        t.outcome
    );
}

#[test]
fn a_throw_recording_holds_each_sample_that_arrived_once_and_nothing_else() {
    use std::collections::{HashMap, HashSet};
    let mut b = Bench::new("case-study-mainline", vec![], 2.5, 41);
    // One batch in forty delivered twice (a cache recovered twice).
    b.repeat = Some((40, S / 4));
    let mut sent: HashMap<(BearerNumber, u64), repoint_api::Sample> = HashMap::new();
    let mut lost: HashSet<(BearerNumber, u64)> = HashSet::new();
    let mut late: HashSet<(BearerNumber, u64)> = HashSet::new();
    let mut lost_t = Vec::new();
    b.run(6, |b, batch| {
        let mid_throw = b.em.sim().is_throwing() && b.throw_elapsed_s() > 0.5;
        let ids: Vec<(BearerNumber, u64)> = batch.samples.iter().map(|s| (batch.bearer, s.seq)).collect();
        // Mid-throw on throw 3: a batch of bearer 2 lost; on throw 5, one of
        // bearer 3 arriving 0.3 s late (past the reorder window: stored, not stepped).
        if mid_throw && b.em.throws() == 3 && batch.bearer == 2 && lost.is_empty() {
            lost.extend(ids);
            lost_t.extend(batch.samples.iter().map(|s| s.t_ns));
            return None;
        }
        for s in &batch.samples {
            sent.insert((batch.bearer, s.seq), *s);
        }
        if mid_throw && b.em.throws() == 5 && batch.bearer == 3 && late.is_empty() {
            late.extend(ids);
            return Some(b.t_ns + 3 * S / 10);
        }
        Some(b.t_ns)
    });
    b.finish();
    assert!(
        !lost.is_empty() && !late.is_empty(),
        "the network did what the test says"
    );
    assert!(b.repeated > 0);
    assert!(b.recordings.len() >= 5, "{} recordings", b.recordings.len());
    let mut recorded = HashSet::new();
    for rec in &b.recordings {
        // Throws 2.5 s apart: one's margin after is the next's margin before, and
        // each recording is whole, so only within one is a sample unique.
        let mut here = HashSet::new();
        let mut last: HashMap<u8, i64> = HashMap::new();
        for r in &rec.rows {
            // Each as it was measured; never one the network lost.
            assert_eq!(
                sent.get(&(r.bearer, r.sample.seq)),
                Some(&r.sample),
                "bearer {} seq {}",
                r.bearer,
                r.sample.seq
            );
            assert!(here.insert((r.bearer, r.sample.seq)), "recorded twice: {r:?}");
            recorded.insert((r.bearer, r.sample.seq));
            // By bearer, then time.
            if let Some(t) = last.insert(r.bearer.get(), r.sample.t_ns) {
                assert!(r.sample.t_ns > t, "bearer {} out of order", r.bearer);
            }
            assert!((rec.from_ns..=rec.to_ns).contains(&r.sample.t_ns));
        }
    }
    assert!(lost.iter().all(|id| !recorded.contains(id)), "a lost sample recorded");
    assert!(
        late.iter().all(|id| recorded.contains(id)),
        "a late sample left out of its throw"
    );
    // The late ones carry no model values: they were never stepped.
    let late_rows: Vec<_> = b
        .recordings
        .iter()
        .flat_map(|r| &r.rows)
        .filter(|r| late.contains(&(r.bearer, r.sample.seq)))
        .collect();
    assert!(late_rows.iter().all(|r| r.model.is_none()));
    // Around the hole the other bearers are whole: bearer 1 was recorded at
    // every instant bearer 2 lost (one clock, jitter under a millisecond).
    let bearer_1: Vec<i64> = b
        .recordings
        .iter()
        .flat_map(|r| &r.rows)
        .filter(|r| r.bearer == 1)
        .map(|r| r.sample.t_ns)
        .collect();
    for t in lost_t {
        assert!(
            bearer_1.iter().any(|t1| (t1 - t).abs() < S / 1000),
            "bearer 1 missing at {t}"
        );
    }
}
