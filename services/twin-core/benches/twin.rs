//! The twin's cost per bearer-sample, and what time alignment adds, against the
//! model step it runs per instant (the baseline, same run).
//!
//! `cargo bench -p repoint-twin-core`. Three seconds of emulated telemetry of a
//! three-bearer switch (one throw, 10-sample batches) go through the whole twin
//! (`Twin::ingest`: sequencer, model, estimator, throw detector, health), in order
//! and with a fifth of the batches 30 ms late; through the sequencer alone; and,
//! as the baseline, through `SwitchSim::step_with_voltages` on the same voltages.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use repoint_api::TelemetryBatch;
use repoint_emulator::Scenario;
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS};
use repoint_plant::SwitchSim;
use repoint_twin_core::{Released, Sequencer, SequencerParams, Twin, TwinConfig, TwinOutput};

fn one_throw() -> Vec<TelemetryBatch> {
    let fleet = FleetConfig {
        switches: 1,
        throw_interval_s: 10.0,
        ..FleetConfig::default()
    };
    let mut em = fleet.build(&Scenario::default(), OFFLINE_EPOCH_NS).expect("fleet");
    let mut batches = Vec::new();
    repoint_emulator::fleet::run_offline(&mut em, 3.0, 1000.0, |b| batches.push(b.clone()), |_| {}).expect("runs");
    batches
}

/// Every fifth batch held back three batches (30 ms at 1 kHz on three bearers).
fn reordered(batches: &[TelemetryBatch]) -> Vec<TelemetryBatch> {
    let mut out: Vec<TelemetryBatch> = Vec::with_capacity(batches.len());
    let mut held: Vec<(usize, TelemetryBatch)> = Vec::new();
    for (i, b) in batches.iter().enumerate() {
        if i % 5 == 0 {
            held.push((i + 9, b.clone()));
        } else {
            out.push(b.clone());
        }
        held.retain(|(due, b)| {
            let now = *due <= i;
            if now {
                out.push(b.clone());
            }
            !now
        });
    }
    out.extend(held.into_iter().map(|(_, b)| b));
    out
}

fn twin(c: &mut Criterion) {
    let batches = one_throw();
    let late = reordered(&batches);
    let sw = repoint_plant::presets::case_study();
    let cfg = TwinConfig::default();
    let samples: u64 = batches.iter().map(|b| b.samples.len() as u64).sum();
    let mut g = c.benchmark_group("per_throw");
    g.throughput(Throughput::Elements(samples));
    for (name, input) in [("twin_in_order", &batches), ("twin_a_fifth_30ms_late", &late)] {
        g.bench_function(name, |b| {
            let mut out = TwinOutput::default();
            b.iter(|| {
                let mut t = Twin::new(&"site-1/sw-001".parse().expect("valid"), 0, sw.clone(), &cfg).expect("twin");
                for batch in input {
                    t.ingest(batch, &mut out).expect("bearer");
                    out.rows.clear();
                }
                black_box(t.status().steps)
            })
        });
    }
    g.bench_function("sequencer_alone", |b| {
        let mut out = Vec::new();
        b.iter(|| {
            let mut s = Sequencer::new(3, 1000.0, SequencerParams::default());
            for batch in &late {
                for x in &batch.samples {
                    s.push(batch.bearer.index(), *x, &mut out);
                }
                for r in out.drain(..) {
                    if let Released::Step { samples, .. } = r {
                        s.recycle(samples);
                    }
                }
            }
            black_box(s.quality()[0].samples)
        })
    });
    g.bench_function("model_step_baseline", |b| {
        // The voltages per instant, as the twin steps them.
        let n = samples as usize / 3;
        let mut voltages = vec![vec![None; 3]; n];
        for batch in &batches {
            for s in &batch.samples {
                let i = (s.seq as usize).saturating_sub(1).min(n - 1);
                voltages[i][batch.bearer.index()] = Some(f64::from(s.terminal_voltage_v));
            }
        }
        b.iter(|| {
            let mut sim = SwitchSim::new(sw.clone(), &[0, 1, 2], 1e-3).expect("sim");
            for v in &voltages {
                sim.step_with_voltages(v);
            }
            black_box(sim.bearers()[0])
        })
    });
    g.finish();
}

criterion_group!(benches, twin);
criterion_main!(benches);
