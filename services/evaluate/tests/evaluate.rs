//! The evaluation on small plans, called as a library: a friction rise is named on
//! its bearer, healthy throws stay quiet, a fault too late to be named fails the
//! targets, and bad plans are refused naming the field.

use repoint_estimator::Quantity;
use repoint_evaluate::{Report, evaluate, parse, parse_in};

const HEALTHY: &str = r#"
seed = 3
[healthy]
switches = 1
throws = 12
ambient_c = [30.0]
supply_v = [112.0]
supply_jitter_v = 3.0
"#;

fn run(plan: &str) -> Report {
    evaluate(&parse(plan).expect("a valid plan")).expect("runs")
}

#[test]
fn a_friction_rise_is_named_on_its_bearer_and_healthy_throws_stay_quiet() {
    let r = run(&format!(
        "{HEALTHY}
[[case]]
kind = \"friction_rise\"
bearer = 3
magnitudes = [2.0]
start_throw = 8
throws = 12
"
    ));
    let case = &r.cases[0];
    assert!(case.right, "{case:?}");
    assert_eq!(case.kind, Some(repoint_emulator::scenario::FaultKind::FrictionRise));
    // Its row in the thresholds: named at 2.0, the estimate near the truth's 2.
    let t = r.thresholds();
    let row = t
        .lines()
        .find(|l| l.starts_with("| friction_rise | "))
        .unwrap_or_else(|| panic!("{t}"));
    let bias: f64 = row
        .trim_end_matches(" |")
        .rsplit("| ")
        .next()
        .and_then(|b| b.parse().ok())
        .unwrap_or_else(|| panic!("{row}"));
    assert!((0.8..1.25).contains(&bias), "estimated / injected {bias}: {row}");
    assert!(
        case.named
            .as_deref()
            .is_some_and(|n| n.contains("baseline on bearer 3")),
        "{case:?}"
    );
    assert!(case.throws_to_name.is_some_and(|n| n <= 3), "{case:?}");
    // Counted by the twin: 12 throws less the skipped one and six learnt.
    assert_eq!(r.healthy.throws_judged, 5, "{:?}", r.healthy);
    assert_eq!(r.healthy.false_alarms, 0, "{:?}", r.healthy);
    assert!(r.meets_targets(), "{}", r.table());
}

#[test]
fn a_fault_too_late_to_be_named_fails_the_targets() {
    let r = run(&format!(
        "{HEALTHY}
[[case]]
kind = \"resistance_rise\"
bearer = 1
magnitudes = [1.3]
start_throw = 8
throws = 8
"
    ));
    assert_eq!(r.cases[0].throws_to_name, None);
    assert!(!r.meets_targets());
    assert!(r.table().contains("not named"));
}

#[test]
fn a_fault_is_still_named_across_lossy_telemetry_and_restarts() {
    let r = run(&format!(
        "{HEALTHY}
[[case]]
name = \"friction rise, lossy, restarted\"
kind = \"friction_rise\"
bearer = 2
magnitudes = [2.0]
start_throw = 8
throws = 14
network = {{ batch_loss = 0.02, reorder = 0.05, reorder_batches = 3, duplicate = 0.02 }}
restarts = {{ before_throws = [5, 11], down_s = 0.5 }}
"
    ));
    let case = &r.cases[0];
    assert!(case.right, "{case:?}");
    assert!(case.wrong_causes.is_empty(), "{case:?}");
}

#[test]
fn a_clock_stepping_mid_throw_costs_no_throw_and_names_nothing() {
    // Throws back to back, so most steps fall mid-motion: NTP-sized steps and a
    // clock set 20 s off and back, each inside a batch. The twin judges every throw a clean network
    // lets it judge, and names nothing.
    let case = |network: &str| {
        format!("[[case]]\nname = \"{network}\"\nthrows = 16\nthrow_interval_s = 2.5\nnetwork = {{ {network} }}\n")
    };
    let steps = [
        "clock_step_every_s = 7.0, clock_step_s = 0.7",
        "clock_step_every_s = 5.0, clock_step_s = -0.15",
        "clock_step_every_s = 31.0, clock_step_s = 20.0",
    ];
    let mut plan = format!("{HEALTHY}{}", case("batch_loss = 0.0"));
    for n in steps {
        plan += &case(n);
    }
    let r = run(&plan);
    let clean = r.cases[0].throws_judged;
    assert!(clean >= 8, "the throws after the baseline: {:?}", r.cases[0]);
    for c in &r.cases[1..] {
        assert!(c.right && c.wrong_causes.is_empty(), "{c:?}");
        assert_eq!(c.throws_judged, clean, "{}: a throw lost to the clock", c.name);
        // The NTP-sized steps back fell inside batches, which the service
        // refuses (their times go back): every throw judged without them. (The
        // 20 s step's way back comes after the run.)
        if !c.name.contains("20.0") {
            assert!(c.batches_refused > 0, "{c:?}");
        }
    }
}

#[test]
fn a_bearer_near_the_rails_balance_point_after_its_neighbour_fails_is_not_named() {
    // Bearer 1 of the five-bearer file trips: bearer 3 then carries next to
    // nothing for a third of every throw (the rail balances there), which is
    // physics, not a fault. The definition exact, so only the fault is to name.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../emulator/scenarios");
    let plan = format!(
        "{HEALTHY}
[[case]]
kind = \"bearer_failure\"
twin = \"switches/five-bearer.toml\"
bearer = 1
magnitudes = [1.0]
start_throw = 8
throws = 14
"
    );
    let r = evaluate(&parse_in(&plan, &dir).expect("a valid plan")).expect("runs");
    let case = &r.cases[0];
    assert!(case.right && case.wrong_causes.is_empty(), "{case:?}");
}

#[test]
fn bad_plans_are_refused_naming_the_field() {
    for (plan, field) in [
        (
            "[[case]]\nkind = \"friction_rise\"\nbearer = 4\nthrows = 3\n",
            "case[0].bearer",
        ),
        (
            "[[case]]\nkind = \"friction_rise\"\nbearer = 0\nthrows = 3\n",
            "case[0].bearer",
        ),
        ("[[case]]\nkind = \"obstruction\"\nthrows = 3\n", "case[0].bearer"),
        (
            "[[case]]\nthrows = 3\nnetwork = { batch_loss = 2.0 }\n",
            "case[0].network.batch_loss",
        ),
        ("[[case]]\nthrows = 0\n", "case[0].throws"),
        (
            "[[case]]\nthrows = 3\nnetwork = { clock_step_s = 2.0, clock_step_every_s = 1.0 }\n",
            "case[0].network.clock_step_every_s",
        ),
        ("[truth.spread]\nresistance = -0.1\n", "truth.spread.resistance"),
        ("[truth.grease]\nk_per_k = [0.03, 0.01]\n", "truth.grease.k_per_k"),
        ("[truth.ambient]\nmean_c = 10\nswing_c = 80\n", "truth.ambient.swing_c"),
        (
            "[truth.ambient]\nmean_c = 10\nswing_c = 30\n[[case]]\nthrows = 3\nambient_c = -40.0\n",
            "case[0].ambient_c",
        ),
        ("[[case]]\nthrows = 3\nsupply_v = 0.0\n", "case[0].supply_v"),
        (
            "[[case]]\nkind = \"friction_rise\"\nbearer = 1\nmagnitudes = [2.0]\nthrows = 3\non_throws = 4294967295\noff_throws = 4294967295\n",
            "on_throws",
        ),
        ("[[case]]\nthrows = 3\ntwin = \"no-such-switch.toml\"\n", "case[0].twin"),
        (
            "[[case]]\nkind = \"friction_rise\"\nbearer = 1\nmagnitudes = [0.5]\nthrows = 3\n",
            "case[0] (magnitude 0.5).magnitude",
        ),
        (
            "[[case]]\nkind = \"friction_rise\"\nbearer = 1\nmagnitudes = [2.0]\nthrows = 3\non_throws = 2\n",
            "off_throws",
        ),
        (
            "[[case]]\nkind = \"friction_rise\"\nbearer = 1\nmagnitudes = [2.0]\nthrows = 3\nalso = [{ bearer = 2, magnitude = 2.0 }]\n",
            "missing field `kind`",
        ),
        (
            "[[case]]\nkind = \"rail_load_rise\"\nbearer = 2\nmagnitudes = [2.0]\nthrows = 3\nalso = [{ kind = \"obstruction\", bearer = 5, magnitude = 50.0, at_deg = 90.0 }]\n",
            "case[0].also[0].bearer",
        ),
    ] {
        let err = parse(&format!("{HEALTHY}{plan}")).expect_err(plan).to_string();
        assert!(err.contains(field), "{plan}: {err}");
    }
}

/// The issue's spread of the physics around the definition (no current-sensor
/// gain error: the armature equation cannot tell it from the resistance).
const SPREAD: &str = r#"
[truth.spread]
torque_constant = 0.07
resistance = 0.05
inductance = 0.1
friction = 0.3
gearhead_efficiency_abs = 0.04
hopper_mass = 0.2
rail_stiffness = 0.1
backlash_m_abs = 0.0002
[truth.sensors]
current_offset_a = 0.1
temperature_lag_s = 120
"#;

#[test]
fn a_switch_off_its_datasheet_is_calibrated_judged_against_itself_and_its_faults_named() {
    let r = run(&format!(
        "seed = 5
{SPREAD}
[healthy]
switches = 2
throws = 16
ambient_c = [5.0, 30.0]
supply_v = [110.0]
supply_jitter_v = 3.0

[[case]]
kind = \"rail_load_rise\"
bearer = 2
magnitudes = [1.8]
start_throw = 8
throws = 14
also = [{{ kind = \"friction_rise\", bearer = 3, magnitude = 2.0, start_throw = 8 }}]

[[case]]
name = \"obstruction, intermittent\"
kind = \"obstruction\"
bearer = 1
magnitudes = [150.0]
at_deg = 110.0
start_throw = 8
on_throws = 2
off_throws = 2
throws = 16
"
    ));
    assert_eq!(r.healthy.false_alarms, 0, "{}", r.table());
    assert_eq!(r.healthy.throws_judged, 18, "{:?}", r.healthy);
    for case in &r.cases {
        assert!(case.right, "{}", r.table());
    }
    // R(20 °C) and K_e within 2 % of the truth on every bearer; K_t with K_e; the
    // definition itself was further off than that somewhere.
    let rows = |q: Quantity| r.calibration.iter().filter(move |c| c.quantity == q);
    for q in [
        Quantity::Resistance20c,
        Quantity::BackEmfConstant,
        Quantity::TorqueConstant,
    ] {
        assert_eq!(rows(q).count(), 6, "{q:?}");
        for c in rows(q) {
            let err = c.calibrated / c.truth - 1.0;
            assert!(
                err.abs() < 0.02,
                "{q:?} bearer {} of {}: {:+.2}%",
                c.bearer,
                c.switch,
                100.0 * err
            );
        }
        assert!(
            rows(q).any(|c| (c.definition / c.truth - 1.0).abs() > 0.02),
            "{q:?}: the spread drew nothing"
        );
    }
    for c in rows(Quantity::CurrentOffset) {
        assert!((c.calibrated - c.truth).abs() < 0.01, "{c:?}");
    }
    for c in rows(Quantity::RailLoadFactor) {
        assert!((c.calibrated / c.truth - 1.0).abs() < 0.1, "{c:?}");
    }
    // The margins against the truth's: every scenario of both healthy switches and
    // of the rail-load case (and of the obstruction's if it is off at the end), none decided
    // wrongly, and their σ honest. From the estimates alone it was not: 12 of 48
    // bearer margins of this run within 2 σ (some 15 σ out), where what the twin
    // does not estimate (the gearhead's efficiency above all) moves them more.
    let margins = |run: &'static str| r.margins.iter().filter(move |m| m.run.starts_with(run));
    assert_eq!(margins("healthy-").count(), 14, "{}", r.margins_table());
    assert_eq!(margins("rail_load_rise").count(), 7, "{}", r.margins_table());
    assert!(!r.margins.iter().any(|m| m.wrongly_decided()), "{}", r.margins_table());
    let z: Vec<f64> = (r.margins.iter().flat_map(|m| &m.bearers))
        .map(|b| ((b.twin_nm - b.truth_nm) / b.sigma_nm.expect("estimated")).abs())
        .collect();
    let within = z.iter().filter(|&&z| z <= 2.0).count();
    assert!(
        within as f64 >= 0.85 * z.len() as f64 && z.iter().all(|&z| z <= 4.0),
        "{within} of {} within 2 σ: {z:?}\n{}",
        z.len(),
        r.margins_table()
    );
}

#[test]
fn a_cold_morning_that_doubles_the_greases_friction_is_not_a_friction_rise() {
    // The day compressed to 2 h, starting at its warmest: the switch cools 60 K of
    // air (its gearhead, lagging, some 40 K) over the hour after its baseline;
    // with k = 0.03 /K its friction rises 3x. The twin's definition says 0.02.
    let r = run(r#"
seed = 9
[truth.grease]
k_per_k = [0.03, 0.03]
[truth.ambient]
mean_c = 5
swing_c = 30
period_h = 2
start_h = 0.5
[healthy]
switches = 1
throws = 160
throw_interval_s = 22
ambient_c = [5.0]
supply_v = [110.0]
"#);
    let (lo, hi) = r.healthy.ambient_range_c.expect("an ambient range");
    assert!(hi - lo > 50.0, "{lo} to {hi}");
    assert_eq!(r.healthy.false_alarms, 0, "{}", r.table());
    // Learnt from those throws: the coefficient moved from the prior to the truth.
    let k: Vec<f64> = r
        .calibration
        .iter()
        .filter(|c| c.quantity == Quantity::FrictionTemperatureCoeff)
        .map(|c| c.calibrated)
        .collect();
    assert_eq!(k.len(), 3);
    for k in k {
        assert!((k - 0.03).abs() < 0.006, "{k}");
    }
}
