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
    let path = edited(
        dir.path(),
        &[("torque_constant_nm_per_a = 0.45", "torque_constant_nm_per_a = -0.45")],
    );
    let out = repoint(&["profile", &path]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("actuator.motor.torque_constant_nm_per_a") && err.contains("[0.001, 10]"),
        "{err}"
    );
}

#[test]
fn profile_refuses_a_bearer_that_does_not_exist() {
    let out = repoint(&["profile", "lab-demonstrator", "--working", "2"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bearer 2 does not exist"));
}

/// A preset's text with `edits` applied, written to a file in `dir`.
fn edited(dir: &std::path::Path, edits: &[(&str, &str)]) -> String {
    let mut text = repoint_plant::presets::preset_text("case-study-mainline")
        .expect("preset")
        .to_string();
    for (from, to) in edits {
        assert!(text.contains(from), "{from}");
        text = text.replace(from, to);
    }
    let path = dir.join("switch.toml");
    std::fs::write(&path, text).expect("write");
    path.to_str().expect("utf8 path").to_string()
}

fn throw_json(args: &[&str]) -> serde_json::Value {
    let out = repoint(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

#[test]
fn throw_at_any_step_gives_the_same_throw() {
    let fine = throw_json(&["throw", "case-study-mainline"]);
    for dt in ["0.004", "0.01", "0.05"] {
        let coarse = throw_json(&["throw", "case-study-mainline", "--dt", dt]);
        let (a, b) = (
            fine["duration_s"].as_f64().expect("locked"),
            coarse["duration_s"].as_f64().expect("locked"),
        );
        assert!(
            (a - b).abs() <= dt.parse::<f64>().expect("number") + 0.002,
            "{a} against {b} at {dt}"
        );
        let (ea, eb) = (
            fine["electrical_energy_j"].as_f64().expect("j"),
            coarse["electrical_energy_j"].as_f64().expect("j"),
        );
        assert!((ea - eb).abs() < 0.03 * ea, "{ea} J against {eb} J at {dt}");
        let peak = coarse["bearers"][2]["peak_current_a"].as_f64().expect("peak");
        assert!(peak <= 40.5, "{peak} A beyond the 40 A limit at {dt}");
    }
}

#[test]
fn a_long_throw_is_simulated_to_its_end_and_one_that_does_not_lock_fails() {
    let dir = tempfile::tempdir().expect("tempdir");
    let slow = edited(dir.path(), &[("throw_time_s = 2.0", "throw_time_s = 20.0")]);
    let v = throw_json(&["throw", &slow]);
    assert!(
        v["duration_s"].as_f64().is_some_and(|t| (17.0..20.5).contains(&t)),
        "{v}"
    );
    // A drive too weak to lift the rail with one bearer: the summary, then exit 1,
    // naming the cam that stalled and where. Nothing is claimed of a throw that
    // was not one: no peak check, no verdict on the trajectory.
    let weak = edited(dir.path(), &[("current_limit_a = 40.0", "current_limit_a = 10.0")]);
    let out = repoint(&["throw", &weak, "--working", "3"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("did not lock") && err.contains("bearer 3's cam ended at") && err.contains("10 A current limit"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the summary first");
    assert_eq!(v["duration_s"], serde_json::Value::Null, "{v}");
    assert_eq!(v["held_to_trajectory"], serde_json::Value::Null, "{v}");
    assert_eq!(v["peaks_converged"], serde_json::Value::Null, "{v}");
    assert!(!err.contains("could not be checked"), "{err}");
    // Its cam never left the normal groove: no peaks, not zeros.
    assert_eq!(v["bearers"][2]["peak_cam_torque_nm"], serde_json::Value::Null, "{v}");
    assert!(
        v["bearers"][2]["at_current_limit_s"].as_f64().is_some_and(|t| t > 1.0),
        "{v}"
    );
}

#[test]
fn a_step_too_long_is_refused_naming_the_flag() {
    let out = repoint(&["throw", "case-study-mainline", "--dt", "0.5"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--dt: must be in [0.00001, 0.1] s ("), "{err}");
    assert!(err.contains("got 0.5"), "{err}");
    // Milliseconds typed as seconds.
    let out = repoint(&["throw", "case-study-mainline", "--dt", "1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("did you mean 0.001 s? 1 looks like milliseconds"), "{err}");
}

#[test]
fn a_csv_path_it_cannot_write_fails_before_the_run_saying_why_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("no-such-dir").join("x.csv");
    let out = repoint(&["throw", "case-study-mainline", "--csv", path.to_str().expect("utf-8")]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--csv: cannot write"), "{err}");
    assert_eq!(err.matches("os error").count(), 1, "{err}");
    assert!(
        out.stdout.is_empty(),
        "ran anyway: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    // A run refused for its inputs leaves an existing file as it was.
    let kept = dir.path().join("kept.csv");
    std::fs::write(&kept, "keep\n").expect("written");
    let out = repoint(&[
        "throw",
        "case-study-mainline",
        "--working",
        "7",
        "--csv",
        kept.to_str().expect("utf-8"),
    ]);
    assert!(!out.status.success());
    assert_eq!(std::fs::read_to_string(&kept).expect("read"), "keep\n");
}

#[test]
fn a_length_in_millimetres_is_refused_with_the_slip_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mm = edited(dir.path(), &[("tip_throw_m = 0.16", "tip_throw_m = 160")]);
    let out = repoint(&["throw", &mm]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("rail.tip_throw_m") && err.contains("did you mean 0.16 m?"),
        "{err}"
    );
}

#[test]
fn throw_peaks_follow_the_direction_of_travel() {
    let back = throw_json(&["throw", "case-study-mainline", "--working", "3", "--to", "normal"]);
    let b = &back["bearers"][2];
    assert!(b["peak_cam_torque_nm"].as_f64().is_some_and(|t| t > 100.0), "{back}");
    assert!(
        b["peak_braking_torque_nm"].as_f64().is_some_and(|t| t > 100.0),
        "{back}"
    );
    assert!(back["bearers"][0]["peak_braking_torque_nm"].is_null(), "{back}");
}

#[test]
fn throw_prints_a_summary_that_locked() {
    let out = repoint(&["throw", "lab-demonstrator", "--to", "reverse"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert!(v["duration_s"].as_f64().is_some_and(|t| t > 0.5 && t <= 2.0), "{v}");
}

/// Peaks the step does not resolve are labelled, not reported as normal values:
/// with one rail instead of the pair, the flanks meet harder and the braking
/// peaks read 98, 99 and 161 N·m at 1 ms against 103, 108 and 173 at 10 µs,
/// ledger closed. Its energy and lock time are resolved, and labelled so.
#[test]
fn peaks_the_step_does_not_resolve_are_labelled() {
    let dir = tempfile::tempdir().expect("tempdir");
    let one_rail = edited(dir.path(), &[("rails = 2 ", "rails = 1 ")]);
    let out = repoint(&["throw", &one_rail]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["peaks_converged"], serde_json::json!(false), "{v}");
    assert_eq!(
        (&v["energy_converged"], &v["duration_converged"]),
        (&serde_json::json!(true), &serde_json::json!(true)),
        "{v}"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not resolved by this step") && err.contains("smaller --dt"),
        "{err}"
    );
    // A step short enough resolves them.
    let fine = throw_json(&["throw", &one_rail, "--dt", "1e-5"]);
    assert_eq!(fine["peaks_converged"], serde_json::json!(true), "{fine}");
    // A lock time the step does not resolve (a soft end stop on a fast throw)
    // names the flag that is false, not both.
    let soft = edited(
        dir.path(),
        &[
            (
                "end_stop_stiffness_nm_per_rad = 1.0e6",
                "end_stop_stiffness_nm_per_rad = 1.0e5",
            ),
            ("throw_time_s = 2.0", "throw_time_s = 0.5"),
        ],
    );
    let out = repoint(&["throw", &soft]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(
        (&v["energy_converged"], &v["duration_converged"]),
        (&serde_json::json!(true), &serde_json::json!(false)),
        "the case this is about: {v}"
    );
    assert!(
        err.contains("the lock time is off")
            && err.contains("(duration_converged false)")
            && !err.contains("energy_converged"),
        "{err}"
    );
}

/// A cam the drive did not hold to its trajectory is told apart from a throw: at
/// 0.5 s the drive goes idle short of the grooves and the cams coast in at several
/// times the planned speed (a throw at 0.1 ms; at 1 ms the impact opens the
/// ledger). The case study arrives as planned.
#[test]
fn a_cam_the_drive_did_not_hold_back_is_named() {
    let v = throw_json(&["throw", "case-study-mainline"]);
    assert_eq!(v["held_to_trajectory"], serde_json::json!(true), "{v}");
    let dir = tempfile::tempdir().expect("tempdir");
    let fast = edited(dir.path(), &[("throw_time_s = 2.0", "throw_time_s = 0.5")]);
    let out = repoint(&["throw", &fast, "--dt", "1e-4"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["held_to_trajectory"], serde_json::json!(false), "{v}");
    assert!(err.contains("did not hold it to its trajectory"), "{err}");
}

/// Bearers 0.5 m apart near the toe fight through the rail: the cams lock, and a
/// warning names each drive held at its current limit for much of the throw.
#[test]
fn drives_held_at_their_current_limit_are_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let close = edited(
        dir.path(),
        &[
            ("position_m = 4.0", "position_m = 7.0"),
            ("position_m = 6.0", "position_m = 7.5"),
        ],
    );
    let out = repoint(&["throw", &close]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("bearer 1's drive stood at its 40 A current limit for"),
        "{err}"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert!(
        v["bearers"][0]["at_current_limit_s"].as_f64().is_some_and(|t| t > 0.5),
        "{v}"
    );
    let fine = throw_json(&["throw", "case-study-mainline"]);
    assert_eq!(
        fine["bearers"][0]["at_current_limit_s"],
        serde_json::json!(0.0),
        "{fine}"
    );
    assert_eq!(
        fine["bearers"][0]["at_supply_voltage_s"],
        serde_json::json!(0.0),
        "{fine}"
    );
    // A supply too low for the trajectory: the motors fall behind, and say so.
    let low = edited(dir.path(), &[("supply_voltage_v = 110.0", "supply_voltage_v = 60.0")]);
    let out = repoint(&["throw", &low]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("drive stood at its 60 V supply for") || err.contains("stood at their 60 V supply"),
        "{err}"
    );
}

/// A switch whose bearers stop short of the toe locks without setting its route:
/// the summary says so and the throw exits 1. With bearer 3 (at the toe) failed, its hopper's groove
/// still holds the rail there and the route is set. `--working` takes spaces.
#[test]
fn a_toe_left_open_is_named() {
    let failed = throw_json(&["throw", "case-study-mainline", "--working", "1, 2"]);
    assert_eq!(failed["sets_route"], serde_json::json!(true), "{failed}");
    let dir = tempfile::tempdir().expect("tempdir");
    let short = edited(
        dir.path(),
        &[
            ("position_m = 4.0", "position_m = 3.0"),
            ("position_m = 6.0", "position_m = 4.0"),
            ("position_m = 8.0", "position_m = 5.0"),
        ],
    );
    // The report is written, but the exit code says the route is not set.
    let out = repoint(&["throw", &short]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["sets_route"], serde_json::json!(false), "{v}");
    assert!(v["toe_gap_mm"].as_f64().is_some_and(|g| g > 3.5), "{v}");
    assert!(
        err.contains("toe stands") && err.contains("sets_route is false") && err.contains("did not set the route"),
        "{err}"
    );
}

/// A throw too fast for its drive: the cams coast into their grooves after the
/// drive goes idle. At 1 ms the impact leaves the ledger open, so the throw is
/// taken again at shorter sub-steps, which close it; the note says so, and the
/// report says the cams ran in and the sub-step it was taken at.
#[test]
fn a_throw_too_fast_for_the_drive_says_so() {
    let dir = tempfile::tempdir().expect("tempdir");
    let fast = edited(dir.path(), &[("throw_time_s = 2.0", "throw_time_s = 0.5")]);
    let out = repoint(&["throw", &fast]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["held_to_trajectory"], serde_json::json!(false), "{v}");
    let substep_ms = v["substep_ms"].as_f64().expect("substep_ms");
    assert!(substep_ms < 1.0, "{v}");
    assert!(
        err.contains("energy ledger did not close") && err.contains(&format!("taken at {substep_ms} ms")),
        "{err}"
    );
    // A throw the chosen sub-step resolves is taken at it.
    let out = repoint(&["throw", "case-study-mainline"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["substep_ms"], serde_json::json!(1.0), "{v}");
    // A 0.1 s throw on a 1 kV drive closes its books only at 16x shorter
    // sub-steps (it failed at the 8x the refinement once stopped at), and is
    // the throw a finer --dt gives.
    let fastest = edited(
        dir.path(),
        &[
            ("throw_time_s = 2.0", "throw_time_s = 0.1"),
            ("settle_time_s = 0.2", "settle_time_s = 0.05"),
            ("takeup_time_s = 0.15", "takeup_time_s = 0.02"),
            ("supply_voltage_v = 110.0", "supply_voltage_v = 1000.0"),
            ("current_limit_a = 40.0", "current_limit_a = 2000.0"),
        ],
    );
    let (at_1ms, finer) = (
        throw_json(&["throw", &fastest]),
        throw_json(&["throw", &fastest, "--dt", "5e-5"]),
    );
    assert_eq!(at_1ms["substep_ms"], serde_json::json!(0.0625), "{at_1ms}");
    for key in ["duration_s", "electrical_energy_j"] {
        let (a, b) = (at_1ms[key].as_f64().expect(key), finer[key].as_f64().expect(key));
        assert!((a / b - 1.0).abs() < 0.02, "{key}: {a} at 1 ms, {b} at 0.05 ms");
    }
    assert_eq!(at_1ms["held_to_trajectory"], serde_json::json!(true), "{at_1ms}");
}
