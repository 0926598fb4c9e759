//! Plant-model speed: a whole throw, a quasi-static profile and the torque margins.
//!
//! `cargo bench -p repoint-plant`. Targets (issues 2, 16): a 2 s three-bearer throw
//! at the 1 ms step at least 5,000 times faster than real time; a 181-angle,
//! 3-bearer profile within 50 µs. The 0.1 ms step is the baseline in the same run;
//! the margins as found (no σ) are the baseline of the margins with their σ.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use repoint_plant::quasi_static::{Direction, profile, stroke_angles};
use repoint_plant::{LockState, SwitchSim, presets};

fn throw(c: &mut Criterion) {
    let sw = presets::case_study();
    let mut g = c.benchmark_group("throw");
    let mut dynamic = sw.params.clone();
    dynamic.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
        modes: 3,
        damping_ratio: 0.02,
    });
    let dynamic = repoint_plant::Switch::new(dynamic).expect("valid");
    for (name, switch, dt) in [
        ("three_bearers_2s_1ms", &sw, 1e-3),
        ("three_bearers_2s_4ms_in_substeps", &sw, 4e-3),
        ("three_bearers_2s_0.1ms", &sw, 1e-4),
        ("three_bearers_2s_1ms_rail_modes", &dynamic, 1e-3),
    ] {
        let base = SwitchSim::new(switch.clone(), &[0, 1, 2], dt).expect("valid");
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut s = base.clone();
                black_box(s.run_throw(LockState::Reverse, 4.0, |_| {}))
            })
        });
    }
    g.finish();
}

fn quasi_static(c: &mut Criterion) {
    let sw = presets::case_study();
    let angles = stroke_angles(181);
    c.bench_function("profile/181_angles_3_bearers", |b| {
        b.iter(|| black_box(profile(&sw, &[0, 1, 2], &angles, Direction::NormalToReverse).expect("valid")))
    });
}

/// Every scenario's margins (7 for three bearers): as found, and with their σ
/// (the estimates' four factors and the definition's three tolerances, each one
/// more set of scenarios), what REST's margins and a viewed twin's throw end cost.
fn margins(c: &mut Criterion) {
    use repoint_plant::condition::Condition;
    use repoint_plant::margins::{AsFound, Conditions, FoundSigma, margins_as_found, margins_with_uncertainty};
    let sw = presets::case_study();
    let at = Conditions {
        supply_voltage_v: 110.0,
        winding_temperature_c: 20.0,
    };
    let found = vec![
        AsFound {
            condition: Condition::default(),
            load_factor: 1.0,
            winding_temperature_c: 30.0,
        };
        3
    ];
    let sigma = [FoundSigma {
        friction_factor: 0.02,
        resistance_factor: 0.01,
        motor_constant_factor: 0.001,
        load_factor: 0.02,
    }; 3];
    let mut g = c.benchmark_group("margins");
    g.bench_function("as_found_3_bearers", |b| {
        b.iter(|| black_box(margins_as_found(&sw, at, &found).expect("valid")))
    });
    g.bench_function("with_sigma_3_bearers", |b| {
        b.iter(|| black_box(margins_with_uncertainty(&sw, at, &found, &sigma).expect("valid")))
    });
    g.finish();
}

criterion_group!(benches, throw, quasi_static, margins);
criterion_main!(benches);
