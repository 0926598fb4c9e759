//! A twin restored from a checkpoint taken between throws continues exactly as
//! the original: same estimates, same health, same model state, on the same
//! telemetry. (One taken mid-throw lets that throw go unjudged: see
//! `real_telemetry.rs`.)

use repoint_emulator::Scenario;
use repoint_emulator::fleet::{FleetConfig, OFFLINE_EPOCH_NS};
use repoint_emulator::switch::Output;
use repoint_twin_core::{Twin, TwinConfig, TwinOutput};

#[test]
fn a_restored_twin_continues_with_the_same_estimates() {
    restored_twin_continues(repoint_plant::presets::case_study());
}

/// The same with the rail's bending modes (`rail.dynamics`) in the twin's model:
/// the checkpoint carries their state too.
#[test]
fn a_restored_twin_with_a_ringing_rail_continues_the_same() {
    restored_twin_continues(ringing_rail());
}

/// The case study with two bending modes a plane in its rail.
fn ringing_rail() -> repoint_plant::Switch {
    let mut params = repoint_plant::presets::case_study().params;
    params.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
        modes: 2,
        damping_ratio: 0.02,
    });
    repoint_plant::Switch::new(params).expect("valid")
}

fn restored_twin_continues(sw: repoint_plant::Switch) {
    let fleet = FleetConfig {
        switches: 1,
        throw_interval_s: 2.5,
        ..FleetConfig::default()
    };
    let faults = Scenario::from_toml(
        "[[fault]]\nswitch = \"sw-001\"\nbearer = 2\nkind = \"friction_rise\"\nstart_throw = 8\nmagnitude = 2.0\n",
    )
    .expect("scenario");
    let mut em = fleet.build(&faults, OFFLINE_EPOCH_NS).expect("fleet").remove(0);
    let cfg = TwinConfig::default();
    let mut a = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw.clone(), &cfg).expect("twin");
    let mut b: Option<Twin> = None;
    let (mut out, mut ta, mut tb) = (Output::default(), TwinOutput::default(), TwinOutput::default());
    // 9 throws at 2.5 s: the baseline is learnt by throw 7; checkpoint after throw 8.
    for step in 0..(24_000 + 2_000) {
        em.step(&mut out).expect("steps");
        for e in &out.events {
            a.event(e);
            if let Some(b) = &mut b {
                b.event(e);
            }
        }
        for batch in &out.batches {
            a.ingest(batch, &mut ta).expect("a bearer of the switch");
            if let Some(b) = &mut b {
                b.ingest(batch, &mut tb).expect("a bearer of the switch");
            }
        }
        let whole_step = out.batches.len() == 3;
        out.clear();
        if b.is_none() && step >= 19_000 && whole_step && !a.in_throw() {
            let json = a.checkpoint_json().expect("serialises");
            if sw.params.rail.dynamics.is_some() {
                let v: serde_json::Value = serde_json::from_str(&json).expect("JSON");
                let eta = &v["sim"]["rail_modes"][0]["eta"];
                assert!(
                    eta.as_array()
                        .is_some_and(|e| e.iter().any(|x| x.as_f64() != Some(0.0))),
                    "the checkpoint carries no ringing: {eta}"
                );
            }
            let mut fresh = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw.clone(), &cfg).expect("twin");
            let left_fresh = fresh.restore_json(&json).expect("restores");
            assert!(left_fresh.is_empty(), "parts not restored: {left_fresh:?}");
            // A baseline of more bearers than the switch has (a doctored or
            // corrupt checkpoint) is learnt again, not read past its bearers.
            let mut v: serde_json::Value = serde_json::from_str(&json).expect("JSON");
            let resistance = v["monitor"]["baseline"]["resistance"]
                .as_array_mut()
                .expect("a learnt baseline");
            resistance.resize(17, serde_json::json!(1.0));
            let mut other = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw.clone(), &cfg).expect("twin");
            let left = other.restore_json(&v.to_string()).expect("restores the rest");
            assert!(
                left.iter().any(|l| l.to_string().contains("a baseline of 17 bearers")),
                "{left:?}"
            );
            assert_eq!(other.status().health.baseline_throws, 0);
            b = Some(fresh);
            ta = TwinOutput::default();
        }
    }
    let b = b.expect("checkpoint taken");
    let (sa, sb) = (a.status(), b.status());
    assert!(sa.health.baseline_throws >= 6, "{:?}", sa.health);
    assert!(sa.throws >= 9, "{} throws", sa.throws);
    assert_eq!(sa, sb, "the restored twin diverged");
    assert_eq!(ta.rows.len(), tb.rows.len());
    assert_eq!(ta.throws, tb.throws);
}

/// A checkpoint of an older version, without the parts added since (the
/// estimator's and the monitor's state, the data-quality window, the rail's modes): it restores, and each
/// missing part is named.
#[test]
fn an_older_checkpoint_restores_naming_what_it_lacks() {
    let sw = ringing_rail();
    let cfg = TwinConfig::default();
    let a = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw.clone(), &cfg).expect("twin");
    let mut v: serde_json::Value = serde_json::from_str(&a.checkpoint_json().expect("serialises")).expect("JSON");
    for key in ["estimator", "monitor", "recent"] {
        v.as_object_mut().expect("an object").remove(key);
    }
    v["sim"].as_object_mut().expect("an object").remove("rail_modes");
    let mut b = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw, &cfg).expect("twin");
    let left = b.restore_json(&v.to_string()).expect("restores");
    let mut fields: Vec<&str> = left.iter().map(|p| p.field).collect();
    fields.sort_unstable();
    assert_eq!(
        fields,
        [
            "checkpoint.estimator",
            "checkpoint.monitor",
            "checkpoint.recent",
            "snapshot.rail_modes"
        ],
        "{left:?}"
    );
}

/// A checkpoint learnt against another definition of the switch (registered
/// again with another motor constant) is refused, so the twin starts fresh
/// rather than judge the new definition by a baseline of the old; one without a
/// definition (an older version) restores; the same definition restores, and
/// one that differs only in its tolerances.
#[test]
fn a_checkpoint_of_another_definition_is_refused() {
    let sw = repoint_plant::presets::case_study();
    let cfg = TwinConfig::default();
    let a = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw.clone(), &cfg).expect("twin");
    let json = a.checkpoint_json().expect("serialises");
    let mut p = sw.params.clone();
    p.actuator.motor.torque_constant_nm_per_a *= 0.92;
    let other = repoint_plant::Switch::new(p).expect("valid");
    let mut b = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, other.clone(), &cfg).expect("twin");
    let e = b.restore_json(&json).expect_err("another definition");
    assert!(e.to_string().contains("another definition"), "{e}");
    let mut v: serde_json::Value = serde_json::from_str(&json).expect("JSON");
    v.as_object_mut().expect("an object").remove("definition");
    let mut c = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, other, &cfg).expect("twin");
    assert!(c.restore_json(&v.to_string()).is_ok());
    let mut d = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw.clone(), &cfg).expect("twin");
    assert!(d.restore_json(&json).is_ok());
    // Only its tolerances changed (how sure the file is, the margins' σ): the
    // same switch, and what was learnt of it stands.
    let mut p = sw.params.clone();
    p.tolerance.gearhead_efficiency_abs = 0.02;
    let surer = repoint_plant::Switch::new(p).expect("valid");
    let mut e = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, surer, &cfg).expect("twin");
    assert!(e.restore_json(&json).is_ok());
    // A checkpoint from before the tolerances (no such key) reads them as defaults.
    let mut v: serde_json::Value = serde_json::from_str(&json).expect("JSON");
    let definition = v
        .get_mut("definition")
        .and_then(|d| d.as_object_mut())
        .expect("a definition");
    assert!(definition.remove("tolerance").is_some());
    let mut f = Twin::new(&"site-1/sw-001".parse().expect("valid"), 1, sw, &cfg).expect("twin");
    assert!(f.restore_json(&v.to_string()).is_ok());
}
