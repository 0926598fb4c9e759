//! Bad switch definitions are refused with the field and the reason.

use repoint_plant::presets::preset_text;
use repoint_plant::{Switch, SwitchSim, presets};

fn case_study_text() -> String {
    preset_text("case-study-mainline").expect("preset").to_string()
}

fn error_for(edit: impl Fn(String) -> String) -> repoint_plant::ParamError {
    Switch::from_toml(&edit(case_study_text())).expect_err("must be refused")
}

#[test]
fn presets_are_valid() {
    for name in repoint_plant::presets::PRESETS.iter().map(|p| p.name) {
        presets::preset(name).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

#[test]
fn negative_value_names_the_nested_field() {
    let e = error_for(|t| t.replace("inductance_h = 1.5e-3", "inductance_h = -1.5e-3"));
    assert_eq!(e.field, "actuator.motor.inductance_h");
    assert!(e.reason.contains("> 0"), "{e}");
}

#[test]
fn unknown_key_is_refused_with_its_table() {
    let e = error_for(|t| t.replace("ratio = 50.0", "ratio = 50.0\nratoi = 3.0"));
    assert!(e.field.contains("actuator.gearhead"), "{e}");
    assert!(e.reason.contains("ratoi"), "{e}");
}

#[test]
fn wrong_type_is_refused() {
    let e = error_for(|t| t.replace("ratio = 50.0", "ratio = \"fifty\""));
    assert!(e.field.contains("actuator.gearhead.ratio"), "{e}");
}

#[test]
fn unknown_section_lists_the_catalogue() {
    let e = error_for(|t| t.replace("section = \"60E1\"", "section = \"61E9\""));
    assert_eq!(e.field, "rail.section");
    assert!(e.reason.contains("60E1") && e.reason.contains("54E1"), "{e}");
}

#[test]
fn bearer_beyond_the_movable_length_is_refused() {
    let e = error_for(|t| t.replace("position_m = 6.0", "position_m = 9.0"));
    assert_eq!(e.field, "bearers[1].position_m");
}

#[test]
fn cam_that_would_miss_the_route_is_refused() {
    let e = error_for(|t| t.replace("position_m = 4.0", "position_m = 4.0\ncam_radius_m = 0.08"));
    assert_eq!(e.field, "bearers[0].cam_radius_m");
    assert!(e.reason.contains("reverse route"), "{e}");
}

#[test]
fn efficiency_above_one_is_refused() {
    let e = error_for(|t| t.replace("efficiency = 0.90", "efficiency = 1.2"));
    assert_eq!(e.field, "actuator.gearhead.efficiency");
}

#[test]
fn nan_is_refused() {
    let e = error_for(|t| t.replace("hopper_mass_kg = 60.0", "hopper_mass_kg = nan"));
    assert_eq!(e.field, "actuator.cam.hopper_mass_kg");
}

#[test]
fn bad_working_set_is_refused() {
    let e = SwitchSim::new(presets::case_study(), &[3], 1e-3).expect_err("no bearer 4");
    assert_eq!(e.field, "working");
    let e = SwitchSim::new(presets::case_study(), &[], 1e-3).expect_err("none working");
    assert_eq!(e.field, "working");
}
