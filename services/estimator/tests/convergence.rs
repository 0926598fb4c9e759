//! The estimator against an emulated switch with known injected conditions: it
//! must recover them within stated tolerances from noisy, quantised telemetry.

use repoint_api::{DriveStatus, Sample};
use repoint_emulator::Scenario;
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS};
use repoint_estimator::{EstimatorParams, SwitchEstimator, ThrowDirection, ThrowStats};

/// Run one emulated switch with `faults` (TOML) for `seconds`, feeding every step's
/// samples to an estimator; returns it and each throw's statistics.
fn run(faults: &str, seconds: f64) -> (SwitchEstimator, Vec<Vec<ThrowStats>>) {
    let fleet = FleetConfig {
        switches: 1,
        throw_interval_s: 2.5,
        ..FleetConfig::default()
    };
    let scenario = Scenario::from_toml(faults).expect("scenario");
    let mut emulated = fleet.build(&scenario, OFFLINE_EPOCH_NS).expect("fleet");
    let switch = repoint_plant::presets::case_study();
    let mut est = SwitchEstimator::new(&switch, EstimatorParams::default(), 1e-3).expect("estimator");
    let mut pending: Vec<Vec<Sample>> = vec![Vec::new(); 3];
    repoint_emulator::fleet::run_offline(
        &mut emulated,
        seconds,
        1000.0,
        |b| pending[b.bearer.index()].extend(&b.samples),
        |_| {},
    )
    .expect("runs");
    let steps = pending.iter().map(Vec::len).min().unwrap_or(0);
    let mut throws = Vec::new();
    let (mut in_throw, mut idle) = (false, 0);
    for k in 0..steps {
        let samples: Vec<Option<Sample>> = pending.iter().map(|p| Some(p[k])).collect();
        let driving = samples.iter().flatten().any(|s| s.drive_status == DriveStatus::Running);
        if driving && !in_throw {
            let cam = f64::from(pending[0][k].cam_angle_rad);
            let dir = if cam < 1.5 {
                ThrowDirection::NormalToReverse
            } else {
                ThrowDirection::ReverseToNormal
            };
            est.throw_started(dir);
            in_throw = true;
        }
        est.step(&samples);
        idle = if driving { 0 } else { idle + 1 };
        if in_throw && idle > 20 {
            throws.push(est.throw_ended());
            in_throw = false;
        }
    }
    (est, throws)
}

#[test]
fn healthy_bearers_are_estimated_as_designed() {
    let (est, throws) = run("", 12.0);
    assert!(throws.len() >= 4, "{} throws", throws.len());
    for (b, e) in est.estimates().iter().enumerate() {
        assert!((e.resistance_factor - 1.0).abs() < 0.02, "bearer {}: {e:?}", b + 1);
        assert!((e.friction_factor - 1.0).abs() < 0.1, "bearer {}: {e:?}", b + 1);
        assert!((e.load_factor - 1.0).abs() < 0.05, "bearer {}: {e:?}", b + 1);
        // The noise model is consistent: mean NIS near 1, few outliers.
        assert!((0.3..3.0).contains(&e.electrical_nis), "bearer {}: {e:?}", b + 1);
        assert!((0.3..3.0).contains(&e.mechanical_nis), "bearer {}: {e:?}", b + 1);
        assert!(e.mechanical_gated_fraction < 0.02, "bearer {}: {e:?}", b + 1);
    }
}

#[test]
fn injected_friction_resistance_and_backlash_are_recovered() {
    let faults = r#"
        [[fault]]
        switch = "sw-001"
        bearer = 2
        kind = "friction_rise"
        magnitude = 1.8
        [[fault]]
        switch = "sw-001"
        bearer = 3
        kind = "resistance_rise"
        magnitude = 1.2
        [[fault]]
        switch = "sw-001"
        bearer = 1
        kind = "backlash_growth"
        magnitude = 0.001
    "#;
    let (worn, _) = run(faults, 12.0);
    let (healthy, _) = run("", 12.0);
    let (w, h) = (worn.estimates(), healthy.estimates());
    assert!((w[1].friction_factor - 1.8).abs() < 0.1, "{:?}", w[1]);
    assert!((w[0].friction_factor - 1.0).abs() < 0.1, "{:?}", w[0]);
    assert!((w[2].resistance_factor - 1.2).abs() < 0.02, "{:?}", w[2]);
    assert!((w[1].resistance_factor - 1.0).abs() < 0.02, "{:?}", w[1]);
    for d in 0..2 {
        let grown = w[0].flank_gap_m[d].expect("flank gap") - h[0].flank_gap_m[d].expect("flank gap");
        assert!((grown - 0.001).abs() < 0.0001, "direction {d}: +{grown} m");
        let other = w[1].flank_gap_m[d].expect("flank gap") - h[1].flank_gap_m[d].expect("flank gap");
        assert!(other.abs() < 0.0001, "bearer 2, direction {d}: {other} m");
    }
}

#[test]
fn an_obstruction_shows_at_its_cam_angle() {
    let faults = r#"
        [[fault]]
        switch = "sw-001"
        bearer = 1
        kind = "obstruction"
        magnitude = 150.0
        at_deg = 120.0
        width_deg = 15.0
    "#;
    let (_, throws) = run(faults, 6.0);
    let last = &throws[throws.len() - 1];
    let (peak, at) = last[0].peak_excess(20).expect("bins filled");
    assert!((at.to_degrees() - 120.0).abs() < 10.0, "peak at {}°", at.to_degrees());
    assert!(peak > 60.0, "{peak} N·m");
    let (other, _) = last[1].peak_excess(20).expect("bins filled");
    assert!(other < 30.0, "bearer 2 shows {other} N·m");
}
