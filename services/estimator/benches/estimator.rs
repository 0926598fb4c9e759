//! Estimator cost per bearer-sample, against the model step the twin already runs
//! per sample (the baseline, same run).
//!
//! `cargo bench -p repoint-estimator`. One recorded throw of a three-bearer switch
//! (2,500 steps of emulated telemetry) is fed through `SwitchEstimator::step` and
//! `correct`, and through `SwitchSim::step_with_voltages` on the same voltages.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use repoint_api::Sample;
use repoint_emulator::Scenario;
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS};
use repoint_estimator::{EstimatorParams, SwitchEstimator, ThrowDirection};
use repoint_plant::SwitchSim;

fn one_throw() -> Vec<Vec<Option<Sample>>> {
    let fleet = FleetConfig {
        switches: 1,
        throw_interval_s: 10.0,
        ..FleetConfig::default()
    };
    let mut em = fleet.build(&Scenario::default(), OFFLINE_EPOCH_NS).expect("fleet");
    let mut per_bearer: Vec<Vec<Sample>> = vec![Vec::new(); 3];
    repoint_emulator::fleet::run_offline(
        &mut em,
        3.0,
        1000.0,
        |b| per_bearer[b.bearer.index()].extend(&b.samples),
        |_| {},
    )
    .expect("runs");
    let n = per_bearer.iter().map(Vec::len).min().unwrap_or(0);
    (500..n)
        .map(|k| per_bearer.iter().map(|p| Some(p[k])).collect())
        .collect()
}

fn estimator(c: &mut Criterion) {
    let steps = one_throw();
    let sw = repoint_plant::presets::case_study();
    let bearer_samples = (steps.len() * 3) as u64;
    let mut g = c.benchmark_group("per_throw");
    g.throughput(Throughput::Elements(bearer_samples));
    g.bench_function("estimator_step_and_correct", |b| {
        let model = SwitchSim::new(sw.clone(), &[0, 1, 2], 1e-3).expect("sim");
        let mut corrections = Vec::new();
        b.iter(|| {
            let mut e = SwitchEstimator::new(&sw, EstimatorParams::default(), 1e-3).expect("estimator");
            e.throw_started(ThrowDirection::NormalToReverse);
            for s in &steps {
                e.step(s);
                e.correct(s, model.bearers(), &mut corrections);
            }
            black_box(e.throw_ended())
        })
    });
    g.bench_function("model_step_baseline", |b| {
        let voltages: Vec<Vec<Option<f64>>> = steps
            .iter()
            .map(|s| s.iter().map(|x| x.map(|x| f64::from(x.terminal_voltage_v))).collect())
            .collect();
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

criterion_group!(benches, estimator);
criterion_main!(benches);
