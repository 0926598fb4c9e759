//! Plant-model speed: a whole throw and a quasi-static profile.
//!
//! `cargo bench -p repoint-plant`. Targets (issue 2): a 2 s three-bearer throw at
//! least 5,000 times faster than real time; a 181-angle, 3-bearer profile within 50 µs.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use repoint_plant::quasi_static::{Direction, profile, stroke_angles};
use repoint_plant::{LockState, SwitchSim, presets};

fn throw(c: &mut Criterion) {
    let sw = presets::case_study();
    let mut g = c.benchmark_group("throw");
    for (name, dt) in [
        ("three_bearers_2s_2ms", 2e-3),
        ("three_bearers_2s_1ms", 1e-3),
        ("three_bearers_2s_0.1ms", 1e-4),
    ] {
        let base = SwitchSim::new(sw.clone(), &[0, 1, 2], dt).expect("valid");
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

criterion_group!(benches, throw, quasi_static);
criterion_main!(benches);
