//! Cheap when nothing moves, on telemetry as sensors give it: between throws the
//! twin holds its model still (not stepped) once the measurements show the
//! switch at rest, for switches that match their definition and switches that
//! differ from it (physics and sensors drawn), and it still follows and judges
//! every throw.

use repoint_api::{SiteId, SwitchId};
use repoint_emulator::EmulatedSwitch;
use repoint_emulator::fleet::OFFLINE_EPOCH_NS;
use repoint_emulator::rng::Rng;
use repoint_emulator::sensors::SensorParams;
use repoint_emulator::switch::Output;
use repoint_emulator::truth::TruthSpec;
use repoint_twin_core::{Twin, TwinConfig, TwinOutput};

/// A throw keeps the twin stepping for its 2.0 s trajectory, the settling after
/// it (0.2 s in the plant's own throw) and the detector's wait for the switch to
/// settle; rest comes 0.1 s after that. Generous beside those: 4 s.
const MAX_STEPPED_PER_THROW_S: f64 = 4.0;

struct Run {
    steps: u64,
    at_rest: u64,
    throws: u64,
    emulated_throws: u32,
    causes: Vec<String>,
}

fn run(truth: &TruthSpec, seed: u64, seconds: f64, first_throw_s: f64, interval_s: f64) -> Run {
    let definition = repoint_plant::presets::case_study();
    let drawn = truth.draw(&definition, &mut Rng::new(seed)).expect("draws");
    let cfg = TwinConfig::default();
    let mut em = EmulatedSwitch::new(
        SiteId::new("site-1").expect("valid"),
        SwitchId::new("sw-001").expect("valid"),
        drawn.switch,
        cfg.sample_rate_hz,
        50,
        SensorParams::default(),
        vec![],
        seed,
        interval_s,
        first_throw_s,
        OFFLINE_EPOCH_NS,
    )
    .expect("emulator");
    em.set_truth(&drawn.sensors, None);
    let mut twin = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, definition, &cfg).expect("twin");
    let mut out = Output::default();
    let mut tout = TwinOutput::default();
    for _ in 0..(seconds * cfg.sample_rate_hz) as u64 {
        em.step(&mut out).expect("steps");
        for b in &out.batches {
            twin.ingest(b, &mut tout).expect("bearer");
        }
        out.clear();
    }
    let s = twin.status();
    Run {
        steps: s.steps,
        at_rest: s.steps_at_rest,
        throws: s.throws,
        emulated_throws: em.throws(),
        causes: s.health.causes.iter().map(|c| c.message.clone()).collect(),
    }
}

fn differing() -> TruthSpec {
    toml_spec(
        "[spread]\ntorque_constant = 0.05\nresistance = 0.05\nfriction = 0.2\ngearhead_efficiency_abs = 0.03\n\
         hopper_mass = 0.05\nrail_stiffness = 0.05\nbacklash_m_abs = 0.0002\n\
         [sensors]\ncurrent_gain = 0.02\ncurrent_offset_a = 0.05\ntemperature_lag_s = 30.0\n",
    )
}

fn toml_spec(s: &str) -> TruthSpec {
    let spec: TruthSpec = toml::from_str(s).expect("parses");
    spec.validate("truth").expect("valid");
    spec
}

#[test]
fn between_throws_the_twin_rests_and_every_throw_is_still_judged() {
    let dt_s = 1.0 / TwinConfig::default().sample_rate_hz;
    for (name, truth) in [("as defined", TruthSpec::default()), ("differing", differing())] {
        for seed in [1, 2, 3] {
            let r = run(&truth, seed, 40.0, 0.7, 12.0);
            let stepped_s = (r.steps - r.at_rest) as f64 * dt_s;
            eprintln!(
                "{name}, seed {seed}: {} throws, the model stepped {stepped_s:.2} s of 40 s",
                r.throws
            );
            assert_eq!(
                r.throws,
                u64::from(r.emulated_throws),
                "{name}, seed {seed}: every throw followed"
            );
            assert!(r.throws >= 3, "{name}, seed {seed}: {} throws", r.throws);
            assert!(
                stepped_s <= MAX_STEPPED_PER_THROW_S * r.throws as f64,
                "{name}, seed {seed}: the model stepped {stepped_s:.1} s over {} throws in 40 s",
                r.throws
            );
            assert!(r.causes.is_empty(), "{name}, seed {seed}: {:?}", r.causes);
        }
    }
}

#[test]
fn a_switch_that_never_moves_is_at_rest_from_its_first_tenth_of_a_second() {
    let r = run(&differing(), 4, 20.0, 1e9, 1e9);
    assert_eq!(r.throws, 0);
    let stepped_s = (r.steps - r.at_rest) as f64 / TwinConfig::default().sample_rate_hz;
    assert!(stepped_s <= 0.2, "stepped {stepped_s} s of 20 s at rest");
}

#[test]
fn a_twin_started_while_its_switch_lies_reverse_follows_it_there_before_it_rests() {
    let cfg = TwinConfig::default();
    let definition = repoint_plant::presets::case_study();
    let mut em = EmulatedSwitch::new(
        SiteId::new("site-1").expect("valid"),
        SwitchId::new("sw-001").expect("valid"),
        definition.clone(),
        cfg.sample_rate_hz,
        50,
        SensorParams::default(),
        vec![],
        5,
        1e9,
        0.5,
        OFFLINE_EPOCH_NS,
    )
    .expect("emulator");
    let mut out = Output::default();
    // The switch throws to reverse before the twin exists (no checkpoint: it
    // starts at normal).
    for _ in 0..(5.0 * cfg.sample_rate_hz) as u64 {
        em.step(&mut out).expect("steps");
        out.clear();
    }
    let mut twin = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, definition, &cfg).expect("twin");
    let mut tout = TwinOutput::default();
    for _ in 0..(10.0 * cfg.sample_rate_hz) as u64 {
        em.step(&mut out).expect("steps");
        for b in &out.batches {
            twin.ingest(b, &mut tout).expect("bearer");
        }
        out.clear();
    }
    let s = twin.status();
    assert_eq!(format!("{:?}", s.position), "Reverse", "{:?}", s.bearers);
    assert!(
        s.steps_at_rest as f64 > 0.8 * s.steps as f64,
        "{} of {}",
        s.steps_at_rest,
        s.steps
    );
}
