//! The `repoint` binary end to end: profile answers, and bad input is refused with
//! the field named.

use std::process::Command;

fn repoint(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_repoint"))
        .args(args)
        .output()
        .expect("runs")
}

#[test]
fn profile_of_a_preset_as_csv_and_json() {
    let out = repoint(&["profile", "case-study-mainline", "--working", "3", "--points", "19"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = String::from_utf8(out.stdout).expect("utf8");
    assert_eq!(csv.lines().count(), 20, "{csv}");
    assert!(csv.starts_with("cam_angle_rad,"));
    let out = repoint(&["profile", "case-study-mainline", "--layout", "y", "--format", "json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["bearers"].as_array().map(Vec::len), Some(3));
    assert!(
        v["bearers"][2]["peaks"]["max_cam_torque_nm"]
            .as_f64()
            .is_some_and(|t| t > 100.0)
    );
}

#[test]
fn profile_refuses_a_bad_file_naming_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("bad.toml");
    let text = repoint_plant::presets::preset_text("case-study-mainline")
        .expect("preset")
        .replace("torque_constant_nm_per_a = 0.45", "torque_constant_nm_per_a = -0.45");
    std::fs::write(&path, text).expect("write");
    let out = repoint(&["profile", path.to_str().expect("utf8 path")]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("actuator.motor.torque_constant_nm_per_a") && err.contains("> 0"),
        "{err}"
    );
}

#[test]
fn profile_refuses_a_bearer_that_does_not_exist() {
    let out = repoint(&["profile", "lab-demonstrator", "--working", "2"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bearer 2 does not exist"));
}

#[test]
fn throw_prints_a_summary_that_locked() {
    let out = repoint(&["throw", "lab-demonstrator", "--to", "reverse"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert!(v["duration_s"].as_f64().is_some_and(|t| t > 0.5 && t <= 2.0), "{v}");
}
