//! The evaluation on small plans, called as a library: a friction rise is named on
//! its bearer, healthy throws stay quiet, a fault too late to be named fails the
//! targets, and bad plans are refused naming the field.

use repoint_evaluate::{Report, evaluate, parse};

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
    ] {
        let err = parse(&format!("{HEALTHY}{plan}")).expect_err(plan).to_string();
        assert!(err.contains(field), "{plan}: {err}");
    }
}
