//! `repoint evaluate` on a small plan: a friction rise is named on its bearer within
//! a few throws, and healthy throws raise nothing; a plan whose fault cannot be
//! named within the throws run fails the targets.

use std::process::Command;

fn evaluate(plan: &str) -> (bool, String) {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("plan.toml");
    std::fs::write(&path, plan).expect("plan written");
    let out = Command::new(env!("CARGO_BIN_EXE_repoint"))
        .arg("evaluate")
        .arg(&path)
        .output()
        .expect("runs");
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

const HEALTHY: &str = r#"
seed = 3
[healthy]
switches = 1
throws = 12
ambient_c = [30.0]
supply_v = [112.0]
supply_jitter_v = 3.0
"#;

#[test]
fn a_friction_rise_is_named_on_its_bearer_and_healthy_throws_stay_quiet() {
    let plan = format!(
        "{HEALTHY}
[[case]]
kind = \"friction_rise\"
bearer = 3
magnitudes = [2.0]
start_throw = 8
throws = 12
"
    );
    let (ok, text) = evaluate(&plan);
    assert!(ok, "{text}");
    let row = text.lines().find(|l| l.starts_with("| friction_rise")).expect("a row");
    assert!(
        row.contains("baseline on bearer 3") && row.ends_with("| yes |"),
        "{row}"
    );
    assert!(
        text.contains("5 throws judged (after baselines), 0 with any cause"),
        "{text}"
    );
}

#[test]
fn a_fault_too_late_to_be_named_fails_the_targets() {
    let plan = format!(
        "{HEALTHY}
[[case]]
kind = \"resistance_rise\"
bearer = 1
magnitudes = [1.3]
start_throw = 8
throws = 8
"
    );
    let (ok, text) = evaluate(&plan);
    assert!(!ok, "{text}");
    assert!(text.contains("not named") && text.contains("targets NOT met"), "{text}");
}
