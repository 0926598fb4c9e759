//! The twins' cost per bearer-sample as an instance hosts them: many twins fed in
//! turn, each a batch at a time, so each twin's state comes back cold from memory
//! as it does in the service. Against one twin on the same telemetry (the
//! baseline, same run: its state stays in cache).
//!
//! `cargo bench -p repoint-twin-core --bench fleet -- [--switches N] [--seconds S] [--batch B]`
//! Telemetry comes from the emulated fleet (throwing every 60 s, throws spread
//! over the minute); only `Twin::ingest` is timed. Under `cargo test` it runs a
//! small version.

use repoint_api::SiteId;
use repoint_api::SwitchRef;
use std::hint::black_box;
use std::time::{Duration, Instant};

use repoint_emulator::Scenario;
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS};
use repoint_emulator::switch::Output;
use repoint_twin_core::{Twin, TwinConfig, TwinOutput};

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |v| {
            v.parse().unwrap_or_else(|_| panic!("{name}: not a number: {v}"))
        })
}

/// Ingest `seconds` of the fleet's telemetry: time in ingest, bearer-samples,
/// throws seen, and the fraction of instants at rest.
fn run(switches: usize, seconds: f64, batch: usize) -> (Duration, u64, u64, f64) {
    let fleet = FleetConfig {
        switches,
        batch_samples: batch,
        throw_interval_s: 60.0,
        stagger_s: Some(60.0),
        ..FleetConfig::default()
    };
    let mut em = fleet.build(&Scenario::default(), OFFLINE_EPOCH_NS).expect("fleet");
    let sw = repoint_plant::presets::case_study();
    let cfg = TwinConfig::default();
    let mut twins: Vec<Twin> = (0..switches)
        .map(|i| {
            Twin::new(
                &SwitchRef::new(SiteId::new("site-1").expect("valid"), FleetConfig::switch_id(i)),
                i as i64,
                sw.clone(),
                &cfg,
            )
            .expect("twin")
        })
        .collect();
    let mut out = Output::default();
    let mut tout = TwinOutput::default();
    let (mut spent, mut samples) = (Duration::ZERO, 0u64);
    let steps = (seconds * fleet.rate_hz).round() as u64;
    for _ in 0..steps {
        for (sw, twin) in em.iter_mut().zip(&mut twins) {
            sw.step(&mut out).expect("steps");
            if out.batches.is_empty() {
                continue;
            }
            let t0 = Instant::now();
            for b in &out.batches {
                twin.ingest(b, &mut tout).expect("bearer");
                samples += b.samples.len() as u64;
            }
            spent += t0.elapsed();
            tout = TwinOutput::default();
            out.clear();
        }
    }
    let status: Vec<_> = twins.iter().map(|t| black_box(t.status())).collect();
    let throws = status.iter().map(|s| s.throws).sum();
    let steps: u64 = status.iter().map(|s| s.steps).sum();
    let at_rest: u64 = status.iter().map(|s| s.steps_at_rest).sum();
    (spent, samples, throws, at_rest as f64 / steps.max(1) as f64)
}

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let switches = arg("--switches", if full { 200.0 } else { 3.0 }) as usize;
    let seconds = arg("--seconds", if full { 60.0 } else { 5.0 });
    let batch = arg("--batch", 50.0) as usize;
    let (one, one_n, _, one_rest) = run(1, seconds, batch);
    let one_ns = one.as_nanos() as f64 / one_n as f64;
    println!(
        "1 twin: {one_n} bearer-samples, {one_ns:.0} ns each, {:.1} % of instants at rest",
        one_rest * 100.0
    );
    let (many, many_n, throws, rest) = run(switches, seconds, batch);
    let many_ns = many.as_nanos() as f64 / many_n as f64;
    println!(
        "{switches} twins: {many_n} bearer-samples, {throws} throws, {:.1} % of instants at rest, \
         {many_ns:.0} ns each ({:.2} of one twin); {:.3} % of a core per switch at 1 kHz on three bearers",
        rest * 100.0,
        many_ns / one_ns,
        many_ns * 3000.0 / 1e9 * 100.0
    );
}
