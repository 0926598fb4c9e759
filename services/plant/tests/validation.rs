//! Bad switch definitions are refused with the field and the reason.

use repoint_plant::presets::preset_text;
use repoint_plant::{LockState, Switch, SwitchSim, presets};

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
    assert!(e.reason.contains("[0.000001, 1] H"), "{e}");
}

#[test]
fn unknown_key_is_refused_with_its_table() {
    let e = error_for(|t| t.replace("ratio = 50.0", "ratio = 50.0\nratoi = 3.0"));
    assert!(e.field.contains("actuator.gearhead"), "{e}");
    assert!(e.reason.contains("ratoi"), "{e}");
}

/// A missing field is named by its own path, not by the table before it (the
/// span serde gives points at the table holding it).
#[test]
fn missing_field_is_named_by_its_path() {
    let drop = |t: String, line: &str| {
        let kept: Vec<&str> = t.lines().filter(|l| !l.trim_start().starts_with(line)).collect();
        kept.join("\n")
    };
    for (line, field) in [
        ("supply_voltage_v", "drive.supply_voltage_v"),
        ("ratio = 50.0", "actuator.gearhead.ratio"),
        ("inductance_h", "actuator.motor.inductance_h"),
        ("layout", "layout"),
        ("name =", "name"),
    ] {
        let e = error_for(|t| drop(t, line));
        assert_eq!(e.field, field, "{e}");
        assert!(e.reason.contains("missing field"), "{e}");
    }
    // A syntax error names its line and column.
    let e = error_for(|t| t.replace("ratio = 50.0", "ratio = 50,0"));
    assert_eq!(e.field, "file", "{e}");
    assert!(e.reason.contains("line 43"), "{e}");
    let e = error_for(|t| t.replace("[drive]", "[drive_]"));
    assert!(e.field == "drive" || e.field == "drive_", "{e}");
}

/// The definition's tolerances (`[tolerance]`, the margins' σ): the defaults where
/// a file gives none, one out of its range named, an unknown key refused.
#[test]
fn a_tolerance_out_of_range_is_named() {
    let text = case_study_text();
    let (without, _) = text
        .split_once("[tolerance]")
        .expect("the preset states its tolerances");
    let sw = Switch::from_toml(without).expect("valid without them");
    assert_eq!(
        sw.params.tolerance,
        repoint_plant::switch::DefinitionTolerance::default()
    );
    let given = Switch::from_toml(&text.replace("hopper_mass = 0.2 ", "hopper_mass = 0.05 ")).expect("valid");
    assert_eq!(given.params.tolerance.hopper_mass, 0.05);
    let e = error_for(|t| t.replace("hopper_mass = 0.2 ", "hopper_mass = 2.0 "));
    assert_eq!(e.field, "tolerance.hopper_mass", "{e}");
    assert!(e.reason.contains("0 to 0.9, got 2"), "{e}");
    let e = error_for(|t| t.replace("hopper_mass = 0.2 ", "hopper_mas = 0.2 "));
    assert!(
        e.field.starts_with("tolerance") && e.reason.contains("hopper_mas"),
        "{e}"
    );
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
fn an_inductance_in_millihenries_typed_as_henries_is_refused_by_its_time_constant() {
    // 0.8 H is in the inductance's own range, but on 0.2 Ω it is a 4 s
    // armature time constant.
    let e = error_for(|t| t.replace("inductance_h = 1.5e-3", "inductance_h = 0.8"));
    assert_eq!(e.field, "actuator.motor.inductance_h");
    assert!(e.reason.contains("L/R of 4.000e0 s"), "{e}");
    assert!(
        e.reason.contains("did you mean 0.0008 H? 0.8 looks like millihenries"),
        "{e}"
    );
}

#[test]
fn bearer_beyond_the_movable_length_is_refused() {
    let e = error_for(|t| t.replace("position_m = 6.0", "position_m = 9.0"));
    assert_eq!(e.field, "bearers[1].position_m");
    assert!(!e.reason.contains("did you mean"), "{e}");
    // Millimetres typed as metres.
    let e = error_for(|t| t.replace("position_m = 6.0", "position_m = 6000.0"));
    assert_eq!(e.field, "bearers[1].position_m");
    assert!(
        e.reason.contains("did you mean 6 m? 6000 looks like millimetres"),
        "{e}"
    );
}

#[test]
fn bearers_closer_than_a_bearer_pitch_are_refused() {
    let e = error_for(|t| t.replace("position_m = 6.0", "position_m = 7.75"));
    assert_eq!(e.field, "bearers[2].position_m");
    assert!(
        e.reason
            .contains("closer than 0.5 m to bearers[1] at 7.75 m (0.2500 m apart)"),
        "{e}"
    );
    // Half a metre apart is a layout.
    let text = case_study_text().replace("position_m = 6.0", "position_m = 7.5");
    assert!(Switch::from_toml(&text).is_ok());
}

#[test]
fn a_bearer_at_the_heel_is_refused_for_the_cam_it_would_need() {
    // The route's offset there needs a cam of micrometres, which no given radius
    // may be: the same range holds for a radius taken from the route.
    let e = error_for(|t| t.replace("position_m = 4.0", "position_m = 0.01"));
    assert_eq!(e.field, "bearers[0].position_m");
    assert!(e.reason.contains("cam radius must be 0.001 to 0.25 m"), "{e}");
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

#[test]
fn implausible_values_are_refused_with_the_unit_slip_named() {
    // Each: the edit, the field, and what the reason must say.
    let cases = [
        (
            "tip_throw_m = 0.16",
            "tip_throw_m = 160",
            "rail.tip_throw_m",
            "did you mean 0.16 m? 160 looks like millimetres",
        ),
        (
            "movable_length_m = 8.0",
            "movable_length_m = 8000",
            "rail.movable_length_m",
            "looks like millimetres",
        ),
        (
            "backlash_m = 5.0e-4",
            "backlash_m = 0.5",
            "actuator.linkage.backlash_m",
            "did you mean 0.0005 m or 0.005 m? 0.5 looks like millimetres or centimetres",
        ),
        (
            "hopper_mass_kg = 60.0",
            "hopper_mass_kg = 1e12",
            "actuator.cam.hopper_mass_kg",
            "must be 0 (no hopper) or in [1, 2000] kg",
        ),
        (
            "hopper_mass_kg = 60.0",
            "hopper_mass_kg = 0.06",
            "actuator.cam.hopper_mass_kg",
            "did you mean 60 kg? 0.06 looks like tonnes",
        ),
        (
            "hopper_mass_kg = 60.0",
            "hopper_mass_kg = 60000",
            "actuator.cam.hopper_mass_kg",
            "looks like grams",
        ),
        (
            "resistance_ohm_20c = 0.20",
            "resistance_ohm_20c = 1e300",
            "actuator.motor.resistance_ohm_20c",
            "[0.001, 100] Ω",
        ),
        (
            "resistance_ohm_20c = 0.20",
            "resistance_ohm_20c = 200",
            "actuator.motor.resistance_ohm_20c",
            "looks like milliohms",
        ),
        (
            "inductance_h = 1.5e-3",
            "inductance_h = 1.5e3",
            "actuator.motor.inductance_h",
            "looks like microhenries",
        ),
        (
            "lock_tolerance_rad = 0.0175",
            "lock_tolerance_rad = 1.0",
            "actuator.cam.lock_tolerance_rad",
            "looks like degrees",
        ),
        (
            "pinion_radius_m = 0.05",
            "pinion_radius_m = 50",
            "actuator.linkage.pinion_radius_m",
            "did you mean 0.05 m or 0.5 m?",
        ),
        (
            "current_limit_a = 40.0",
            "current_limit_a = 1e9",
            "drive.current_limit_a",
            "[0.01, 2000]",
        ),
        (
            "tip_throw_m = 0.16",
            "tip_throw_m = 16",
            "rail.tip_throw_m",
            "did you mean 0.016 m or 0.16 m? 16 looks like millimetres or centimetres",
        ),
        (
            "throw_time_s = 2.0",
            "throw_time_s = 2000",
            "control.throw_time_s",
            "did you mean 2 s? 2000 looks like milliseconds",
        ),
        (
            "efficiency = 0.90",
            "efficiency = 90",
            "actuator.gearhead.efficiency",
            "did you mean 0.9? 90 looks like percent",
        ),
        (
            "ambient_temperature_c = 20.0",
            "ambient_temperature_c = 293.15",
            "ambient_temperature_c",
            "looks like kelvin",
        ),
        (
            "youngs_modulus_pa = 210e9",
            "youngs_modulus_pa = 210",
            "rail.youngs_modulus_pa",
            "looks like gigapascals",
        ),
        (
            "supply_voltage_v = 110.0",
            "supply_voltage_v = 110000.0",
            "drive.supply_voltage_v",
            "must be in [1, 1000] V, got 110000; did you mean 110 V? 110000 looks like millivolts",
        ),
        (
            "current_limit_a = 40.0",
            "current_limit_a = 1e308",
            "drive.current_limit_a",
            "must be in [0.01, 2000] A, got 1e308",
        ),
        (
            "takeup_time_s = 0.15",
            "takeup_time_s = 150",
            "control.takeup_time_s",
            "must be at most half of throw_time_s (2 s), 1 s, got 150 s; did you mean 0.15 s? 150 looks like milliseconds",
        ),
    ];
    for (from, to, field, says) in cases {
        let e = error_for(|t| {
            assert!(t.contains(from), "{from}");
            t.replace(from, to)
        });
        assert_eq!(e.field, field, "{to}: {e}");
        assert!(e.reason.contains(says), "{to}: {e}");
    }
}

#[test]
fn loops_too_fast_for_the_drive_period_are_refused_with_the_bound() {
    let e = error_for(|t| t.replace("current_bandwidth_rad_s = 300.0", "current_bandwidth_rad_s = 3000.0"));
    assert_eq!(e.field, "control.current_bandwidth_rad_s");
    assert!(e.reason.contains("at most 1000 rad/s"), "{e}");
    // A faster drive loop allows it.
    Switch::from_toml(
        &case_study_text()
            .replace("current_bandwidth_rad_s = 300.0", "current_bandwidth_rad_s = 3000.0")
            .replace(
                "current_limit_a = 40.0",
                "current_limit_a = 40.0\ncontrol_period_s = 1e-4",
            ),
    )
    .expect("a 10 kHz drive closes a 3000 rad/s current loop");
    let e = error_for(|t| t.replace("speed_kp_a_s_per_rad = 0.10", "speed_kp_a_s_per_rad = 5.0"));
    assert_eq!(e.field, "control.speed_kp_a_s_per_rad");
    assert!(e.reason.contains("at most 1.3333 A·s/rad"), "{e}");
    // The speed loop's integral: K_i ≤ K_p ω_c / 2, 15 A/rad at 0.1 A·s/rad behind
    // a 300 rad/s current loop (at 1e5 a throw locked at 1 ms that finer steps
    // did not lock; sampled at 1 ms the loop diverges from about 18).
    for ki in ["15.1", "50.0", "1e5"] {
        let e = error_for(|t| t.replace("speed_ki_a_per_rad = 1.5", &format!("speed_ki_a_per_rad = {ki}")));
        assert_eq!(e.field, "control.speed_ki_a_per_rad");
        assert!(e.reason.contains("at most 15 A/rad"), "{ki}: {e}");
    }
    Switch::from_toml(&case_study_text().replace("speed_ki_a_per_rad = 1.5", "speed_ki_a_per_rad = 15.0"))
        .expect("at the bound");
    // No proportional action: no integral is stable.
    let e = error_for(|t| t.replace("speed_kp_a_s_per_rad = 0.10", "speed_kp_a_s_per_rad = 0.0"));
    assert_eq!(e.field, "control.speed_ki_a_per_rad");
}

#[test]
fn a_step_beyond_the_longest_is_refused_with_the_bound() {
    let e = SwitchSim::new(presets::case_study(), &[0, 1, 2], 0.5).expect_err("0.5 s");
    assert_eq!(e.field, "dt_s");
    assert!(e.reason.contains("[0.00001, 0.1] s"), "{e}");
    // And one too short to be worth its time.
    let e = SwitchSim::new(presets::case_study(), &[0, 1, 2], 1e-9).expect_err("1 ns");
    assert_eq!(e.field, "dt_s");
    assert!(e.reason.contains("[0.00001, 0.1] s"), "{e}");
}

/// The case study's rail at 20 m with four bearers 1.2 m apart at its tip.
fn four_bearers_at_a_20_m_rails_tip() -> String {
    case_study_text()
        .replace("movable_length_m = 8.0", "movable_length_m = 20.0")
        .replace("position_m = 4.0", "position_m = 16.5")
        .replace("position_m = 6.0", "position_m = 17.7")
        .replace(
            "position_m = 8.0",
            "position_m = 18.9\n\n[[bearers]]\nposition_m = 20.0",
        )
}

#[test]
fn a_dynamic_rail_with_too_few_modes_for_its_bearers_is_refused_with_the_count_that_works() {
    // Four bearers 1.2 m apart at the tip of a 20 m rail: with one mode the
    // rail's mass left beside it, lumped at the second bearer, is negative (a
    // throw's first step then ran its motor to 7,700 rad/s).
    let text = four_bearers_at_a_20_m_rails_tip();
    let with = |modes: usize| {
        let sw = Switch::from_toml(&format!("{text}\n[rail.dynamics]\nmodes = {modes}\n")).expect("valid alone");
        let all = sw.all_bearers();
        SwitchSim::new(sw, &all, 1e-3)
    };
    let e = with(1).expect_err("one mode");
    assert_eq!(e.field, "rail.dynamics.modes");
    assert!(
        e.reason.contains("x = 17.7 m") && e.reason.contains("take at least 2"),
        "{e}"
    );
    with(2).expect("two modes carry them");
}

#[test]
fn a_dynamic_rail_without_a_damping_ratio_takes_the_assumed_two_percent() {
    let text = case_study_text() + "\n[rail.dynamics]\nmodes = 3\n";
    let sw = Switch::from_toml(&text).expect("valid");
    let d = sw.params.rail.dynamics.expect("dynamics");
    assert_eq!((d.modes, d.damping_ratio), (3, 0.02));
}

#[test]
fn a_route_that_would_bend_the_rail_past_yield_is_refused() {
    // 160 mm over 2 m: E 3 δ / L² at the foot's edge (75 mm) is 1.89 GPa.
    let e = error_for(|t| {
        t.replace("movable_length_m = 8.0", "movable_length_m = 2.0")
            .replace("position_m = 4.0", "position_m = 1.0")
            .replace("position_m = 6.0", "position_m = 1.5")
            .replace("position_m = 8.0", "position_m = 2.0")
    });
    assert_eq!(e.field, "rail.tip_throw_m");
    assert!(e.reason.contains("to 1890 MPa at the anchor"), "{e}");
    assert!(e.reason.contains("past rail steel's yield (500 MPa)"), "{e}");
    // The largest throw there: σ L² / (3 E w/2), 42 mm. The shortest rail for
    // 160 mm, E 3 δ (w/2) / σ = L², is 3.89 m: just past it the switch is
    // accepted. The Y layout bends each way by half as much.
    assert!(e.reason.contains("at most 42 mm of throw"), "{e}");
    let at = |length: &str, layout: &str| {
        let text = case_study_text()
            .replace("movable_length_m = 8.0", &format!("movable_length_m = {length}"))
            .replace("position_m = 8.0", &format!("position_m = {length}"))
            .replace("position_m = 6.0", "position_m = 3.0")
            .replace("position_m = 4.0", "position_m = 2.0")
            .replace("layout = \"offset\"", layout);
        Switch::from_toml(&text).map(|_| ())
    };
    assert!(at("3.9", "layout = \"offset\"").is_ok());
    assert_eq!(
        at("3.85", "layout = \"offset\"").expect_err("past yield").field,
        "rail.tip_throw_m"
    );
    assert!(at("3.85", "layout = \"y\"").is_ok());
    // Bearers short of the toe hold the rail on the route only out to the last,
    // and bend it harder at the anchor: (3L − a)/2L times, 1.2 with the last at
    // 2.5 m of 4.2 (429 MPa held to the toe, 515 here).
    let short = |last: &str| {
        let text = case_study_text()
            .replace("movable_length_m = 8.0", "movable_length_m = 4.2")
            .replace("position_m = 4.0", "position_m = 1.5")
            .replace("position_m = 6.0", "position_m = 2.0")
            .replace("position_m = 8.0", &format!("position_m = {last}"));
        Switch::from_toml(&text).map(|_| ())
    };
    short("4.2").expect("held to the toe: 429 MPa");
    let e = short("2.5").expect_err("past yield");
    assert!(e.reason.contains("to 515 MPa"), "{e}");
}

/// Four bearers 1.2 m apart at a 20 m rail's tip hold with 2 modes, but the
/// three left when the last trips need 5 (the counts that hold them are not
/// contiguous): a trip takes the least that holds, where the file's count was
/// only checked with every bearer in, and a repair goes back to the file's. A
/// working set chosen outright is still refused with the count that works.
#[test]
fn a_trip_the_rails_modes_do_not_hold_takes_the_least_count_that_does() {
    let text = four_bearers_at_a_20_m_rails_tip();
    let sw = Switch::from_toml(&format!("{text}\n[rail.dynamics]\nmodes = 2\n")).expect("valid");
    let e = SwitchSim::new(sw.clone(), &[0, 1, 2], 1e-3).expect_err("chosen outright");
    assert_eq!(e.field, "rail.dynamics.modes");
    assert!(e.reason.contains("take at least 5"), "{e}");

    let mut sim = SwitchSim::new(sw.clone(), &sw.all_bearers(), 1e-3).expect("all four hold");
    assert_eq!(sim.rail_mode_count(), Some(2));
    sim.set_working(&[0, 1, 2]).expect("a trip is followed");
    assert_eq!(sim.rail_mode_count(), Some(5));
    // A valid run (its ledger closed, nothing past its bounds), locked or not: the
    // three drives fight through so short a span of rail.
    sim.run_throw(LockState::Reverse, 10.0, |_| {})
        .checked()
        .expect("a valid run");
    sim.set_working(&sw.all_bearers()).expect("repaired");
    assert_eq!(sim.rail_mode_count(), Some(2));

    // A working set refused changes nothing: the same throw follows (refused
    // here by its supports, the first thing `set_working` asks, as before; the
    // rail's modes are asked before anything changes now, too).
    let mut a = SwitchSim::new(sw.clone(), &sw.all_bearers(), 1e-3).expect("valid");
    let mut b = a.clone();
    a.set_working(&[0, 7]).expect_err("no bearer 8");
    assert_eq!(a.supports().working, b.supports().working);
    let (ta, tb) = (
        a.run_throw(LockState::Reverse, 10.0, |_| {}),
        b.run_throw(LockState::Reverse, 10.0, |_| {}),
    );
    assert_eq!(format!("{ta:?}"), format!("{tb:?}"));
}
