//! Never a confident wrong answer: any step gives the throw of the drive's own
//! period, a run outside the model's validity is a failure and not a throw, long
//! throws run to their end, and a fuzz of switches and steps never reports a
//! throw whose energy does not balance.

use repoint_plant::sim::SimFailure;
use repoint_plant::switch::FailedBearer;
use repoint_plant::{LockState, Switch, SwitchParams, SwitchSim, ThrowSummary, presets};

fn throw(params: &SwitchParams, working: &[usize], dt: f64, to: LockState) -> (ThrowSummary, SwitchSim) {
    let mut s = SwitchSim::new(Switch::new(params.clone()).expect("valid"), working, dt).expect("sim");
    if to == LockState::Normal {
        s.rest_at(repoint_plant::cam::REVERSE_RAD);
    }
    let timeout = s.throw_timeout_s();
    (s.run_throw(to, timeout, |_| {}), s)
}

#[test]
fn any_step_gives_the_throw_of_the_drives_period() {
    let p = presets::case_study().params;
    for working in [vec![0, 1, 2], vec![2], vec![1, 2]] {
        let (reference, _) = throw(&p, &working, 1e-3, LockState::Reverse);
        let t_ref = reference.duration_s.expect("locks at 1 ms");
        for dt in [2.5e-4, 2e-3, 4e-3, 6e-3, 8e-3, 1e-2, 2e-2, 5e-2, 0.1] {
            let (s, sim) = throw(&p, &working, dt, LockState::Reverse);
            assert!(s.failure.is_none(), "{working:?} at {dt} s: {:?}", s.failure);
            let t = s
                .duration_s
                .unwrap_or_else(|| panic!("{working:?} at {dt} s did not lock"));
            // Lock is timed to the sub-step it happens in (at most the drive's
            // 1 ms period), not to the caller's step.
            assert!(
                (t - t_ref).abs() <= 2e-3,
                "{working:?} at {dt} s: {t} s against {t_ref} s"
            );
            assert!(
                (s.electrical_energy_j - reference.electrical_energy_j).abs() < 0.03 * reference.electrical_energy_j,
                "{working:?} at {dt} s: {} J against {} J",
                s.electrical_energy_j,
                reference.electrical_energy_j
            );
            let limit = sim.switch().params.drive.current_limit_a;
            assert!(
                s.peak_current_a.iter().all(|&i| i <= 1.05 * limit),
                "{:?}",
                s.peak_current_a
            );
            assert_eq!(sim.substeps(), (dt / 1e-3).ceil().max(1.0) as usize, "at {dt} s");
        }
    }
}

#[test]
fn a_run_with_too_long_a_step_is_a_failure_not_a_throw() {
    // What the guards exist for: 20 and 50 ms steps taken whole (without their
    // sub-steps) leave the model's validity, and say so.
    for dt in [0.02, 0.05] {
        let mut s = SwitchSim::new(presets::case_study(), &[0, 1, 2], dt).expect("sim");
        assert_eq!(s.substeps(), (dt / 1e-3).round() as usize);
        s.force_substeps(1);
        let timeout = s.throw_timeout_s();
        let summary = s.run_throw(LockState::Reverse, timeout, |_| {});
        let failure = summary.checked().expect_err("left its validity");
        assert!(
            matches!(
                failure,
                SimFailure::Overcurrent { .. } | SimFailure::EnergyLedger { .. }
            ),
            "{failure}"
        );
    }
}

#[test]
fn a_long_throw_runs_to_its_end() {
    let mut p = presets::case_study().params;
    p.control.throw_time_s = 20.0;
    let (s, _) = throw(&p, &[0, 1, 2], 1e-3, LockState::Reverse);
    assert!(s.failure.is_none(), "{:?}", s.failure);
    let t = s.duration_s.expect("a 20 s throw locks");
    // Locked when every cam is within its tolerance of the end, before the
    // trajectory ends (1.83 s of 2 s at the shipped throw time).
    assert!((17.0..20.5).contains(&t), "{t} s");
}

/// The contact and shaft laws the step assembles are the textbook ones, written
/// out here independently of the code: at the end of every step of a throw the
/// reported contact force is Modelica's ElastoBacklash of the state (`k·pen + c·ḋ`
/// beyond the free play, never pulling) and the shaft torque `k_s φ + c_s φ'`.
#[test]
fn the_step_runs_the_components_laws() {
    let mut s = SwitchSim::new(presets::case_study(), &[0, 1, 2], 1e-3).expect("sim");
    let mut checked = 0;
    s.run_throw(LockState::Reverse, 4.0, |s| {
        for (i, b) in s.bearers().iter().enumerate() {
            let p = &s.switch().bearers[i];
            let d = p.rack_m_per_gear_rad() * b.gear.input_angle_rad - p.linkage.cam_gear_radius_m * b.cam_angle_rad;
            let rate =
                p.rack_m_per_gear_rad() * b.gear.input_speed_rad_s - p.linkage.cam_gear_radius_m * b.cam_speed_rad_s;
            let (half, k, c) = (
                0.5 * p.linkage.backlash_m,
                p.linkage.contact_stiffness_n_per_m,
                p.linkage.contact_damping_n_s_per_m,
            );
            let law = if d > half {
                (k * (d - half) + c * rate).max(0.0)
            } else if d < -half {
                (k * (d + half) + c * rate).min(0.0)
            } else {
                0.0
            };
            let ran = s.outputs()[i].contact_force_n;
            assert!(
                (law - ran).abs() <= 1e-6 * law.abs().max(1.0),
                "bearer {}: {ran} N against {law} N",
                i + 1
            );
            let twist = b.motor.angle_rad - b.gear.input_angle_rad;
            let g = &p.gearhead;
            let shaft = g.shaft_stiffness_nm_per_rad * twist
                + g.shaft_damping_nm_s_per_rad * (b.motor.speed_rad_s - b.gear.input_speed_rad_s);
            assert!((shaft - s.outputs()[i].shaft_torque_nm).abs() <= 1e-9 * shaft.abs().max(1.0));
            checked += 1;
        }
    });
    assert!(checked > 3000);
}

#[test]
fn peaks_follow_the_direction_of_travel() {
    let p = presets::case_study().params;
    let (to_reverse, _) = throw(&p, &[2], 1e-3, LockState::Reverse);
    let (to_normal, _) = throw(&p, &[2], 1e-3, LockState::Normal);
    assert!(to_reverse.failure.is_none() && to_normal.failure.is_none());
    // Towards reverse the drive lifts the rail; back to normal the rail's weight
    // and spring drive the cam over much of the stroke and the drive holds back,
    // so both directions' peaks are there and neither is the other's mirror.
    assert!(to_reverse.peak_cam_torque_nm[2] > 300.0, "{to_reverse:?}");
    assert!(to_normal.peak_cam_torque_nm[2] > 100.0, "{to_normal:?}");
    assert!(to_normal.peak_braking_torque_nm[2] > 100.0, "{to_normal:?}");
    assert!((to_normal.peak_cam_torque_nm[2] - to_normal.peak_braking_torque_nm[2]).abs() > 1.0);
}

/// A small deterministic generator (xorshift64*), so a failing case can be re-run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Log-uniform between `lo` and `hi` times `x`.
    fn scale(&mut self, x: f64, lo: f64, hi: f64) -> f64 {
        x * (lo.ln() + self.next() * (hi.ln() - lo.ln())).exp()
    }
}

/// Random switches (every parameter of the actuator, rail and drive scaled over
/// a wide range, 1 to 5 bearers, any working set, either failed-bearer model, a
/// third with the rail's bending modes) at
/// random steps from 0.1 ms to 0.1 s, thrown both ways: a run reported as a throw
/// always closes its energy ledger to 1 %, and most runs are throws.
#[test]
fn fuzz_a_throw_never_reports_an_unbalanced_ledger() {
    let mut rng = Rng(0x5eed_1234_abcd_0042);
    let (mut throws, mut refused, mut failed) = (0, 0, 0);
    for case in 0..120 {
        let mut p = presets::case_study().params;
        let a = &mut p.actuator;
        a.motor.resistance_ohm_20c = rng.scale(a.motor.resistance_ohm_20c, 0.5, 2.0);
        a.motor.inductance_h = rng.scale(a.motor.inductance_h, 0.3, 3.0);
        let k = rng.scale(a.motor.torque_constant_nm_per_a, 0.7, 1.4);
        a.motor.torque_constant_nm_per_a = k;
        a.motor.back_emf_v_s_per_rad = k * rng.scale(1.0, 0.95, 1.05);
        a.motor.rotor_inertia_kg_m2 = rng.scale(a.motor.rotor_inertia_kg_m2, 0.5, 2.0);
        a.gearhead.efficiency = 0.6 + 0.4 * rng.next();
        a.gearhead.shaft_stiffness_nm_per_rad = rng.scale(a.gearhead.shaft_stiffness_nm_per_rad, 0.1, 10.0);
        a.linkage.backlash_m = rng.scale(a.linkage.backlash_m, 0.1, 6.0);
        a.linkage.contact_stiffness_n_per_m = rng.scale(a.linkage.contact_stiffness_n_per_m, 0.1, 10.0);
        a.cam.hopper_mass_kg = rng.scale(a.cam.hopper_mass_kg, 0.3, 2.5);
        a.cam.friction_nm_s_per_rad = rng.scale(a.cam.friction_nm_s_per_rad, 0.2, 5.0);
        a.cam.end_stop_stiffness_nm_per_rad = rng.scale(a.cam.end_stop_stiffness_nm_per_rad, 0.1, 10.0);
        p.rail.movable_length_m = rng.scale(8.0, 0.7, 1.5);
        p.rail.tip_throw_m = rng.scale(0.16, 0.7, 1.3);
        p.drive.supply_voltage_v = rng.scale(110.0, 0.8, 1.3);
        p.control.throw_time_s = rng.scale(2.0, 0.6, 4.0);
        p.failed_bearer = if rng.next() < 0.5 {
            FailedBearer::Free
        } else {
            FailedBearer::BackDriven
        };
        if rng.next() < 0.3 {
            p.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
                modes: 1 + (rng.next() * 4.0) as usize,
                damping_ratio: rng.scale(0.02, 0.5, 5.0),
            });
        }
        let n = 1 + (rng.next() * 5.0) as usize;
        let length = p.rail.movable_length_m;
        p.bearers = (0..n)
            .map(|i| repoint_plant::switch::BearerSpec {
                position_m: length * (i + 1) as f64 / n as f64,
                cam_radius_m: None,
            })
            .collect();
        let mut working: Vec<usize> = (0..n).filter(|_| rng.next() < 0.7).collect();
        if working.is_empty() {
            working.push(n - 1);
        }
        let dt = rng.scale(1e-4, 1.0, 1000.0);
        let Ok(switch) = Switch::new(p) else {
            refused += 1;
            continue;
        };
        let mut s = SwitchSim::new(switch, &working, dt).expect("a valid switch simulates at any step");
        for to in [LockState::Reverse, LockState::Normal] {
            let ledger0 = *s.ledger();
            let stored0 = s.stored_energy_j();
            let timeout = s.throw_timeout_s();
            let summary = s.run_throw(to, timeout, |_| {});
            if let Some(f) = &summary.failure {
                eprintln!("case {case} ({n} bearers, working {working:?}, dt {dt:.5} s) to {to:?}: {f}");
                failed += 1;
                break;
            }
            throws += 1;
            // The test's own ledger, from the public state.
            let l = *s.ledger();
            let input = l.electrical_in_j - ledger0.electrical_in_j + l.disturbance_work_j - ledger0.disturbance_work_j;
            let losses = l.losses_j() - ledger0.losses_j();
            let residual = input - losses - (s.stored_energy_j() - stored0);
            assert!(
                residual.abs() <= 0.01 * (l.electrical_in_j - ledger0.electrical_in_j).abs().max(losses) + 0.01,
                "case {case} ({n} bearers, working {working:?}, dt {dt} s) to {to:?}: {residual} J unaccounted for"
            );
            if summary.duration_s.is_none() {
                break; // a switch too weak to throw stays where it stopped
            }
        }
    }
    eprintln!("{throws} throws, {failed} failed runs, {refused} refused switches");
    assert!(
        throws >= 180,
        "{throws} throws, {failed} failed runs, {refused} refused switches"
    );
}

fn with_rail_modes(mut p: SwitchParams) -> SwitchParams {
    p.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
        modes: 3,
        damping_ratio: 0.02,
    });
    p
}

#[test]
fn the_dynamic_rail_balances_energy_and_agrees_with_the_static_one_when_slow() {
    for working in [vec![0, 1, 2], vec![2]] {
        let mut p = with_rail_modes(presets::case_study().params);
        for to in [LockState::Reverse, LockState::Normal] {
            let (s, _) = throw(&p, &working, 1e-3, to);
            assert!(s.failure.is_none(), "{working:?} to {to:?}: {:?}", s.failure);
            assert!(s.duration_s.is_some());
        }
        // A slow throw: the rail's inertia hardly matters.
        p.control.throw_time_s = 8.0;
        let (dynamic, _) = throw(&p, &working, 1e-3, LockState::Reverse);
        p.rail.dynamics = None;
        let (quasi, _) = throw(&p, &working, 1e-3, LockState::Reverse);
        for &w in &working {
            let (a, b) = (dynamic.peak_cam_torque_nm[w], quasi.peak_cam_torque_nm[w]);
            assert!((a - b).abs() < 0.02 * b, "bearer {}: {a} against {b} N·m", w + 1);
        }
    }
}

#[test]
fn a_lightly_damped_rail_throws_alike_at_any_step() {
    // The rail's modes at the least damping allowed, from one mode to eight, on
    // three bearers and on eight: every step from 0.1 ms to 0.1 s throws, closes
    // its ledger, and agrees with the finest (the cams and the modes solved to
    // agreement; taken from the step's start alone, these rang up past the
    // drive's current limit). Less damping than that is refused, named.
    let eight = |mut p: SwitchParams| {
        p.bearers = (1..=8)
            .map(|k| repoint_plant::switch::BearerSpec {
                position_m: f64::from(k),
                cam_radius_m: None,
            })
            .collect();
        p
    };
    let layouts = [presets::case_study().params, eight(presets::case_study().params)];
    for base in layouts {
        for modes in [1, 3, 8] {
            let mut p = base.clone();
            p.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
                modes,
                damping_ratio: 0.01,
            });
            let working: Vec<usize> = (0..p.bearers.len()).collect();
            let (fine, _) = throw(&p, &working, 1e-4, LockState::Reverse);
            let fine = fine
                .checked()
                .unwrap_or_else(|f| panic!("{modes} modes at 0.1 ms: {f}"));
            for dt in [1e-3, 4e-3, 0.1] {
                let (s, _) = throw(&p, &working, dt, LockState::Reverse);
                let s = s
                    .checked()
                    .unwrap_or_else(|f| panic!("{} bearers, {modes} modes at {dt} s: {f}", working.len()));
                let e = (s.electrical_energy_j - fine.electrical_energy_j).abs() / fine.electrical_energy_j;
                assert!(
                    e < 0.01,
                    "{modes} modes at {dt} s: {} J against {} J",
                    s.electrical_energy_j,
                    fine.electrical_energy_j
                );
                let last = working.len() - 1;
                let t =
                    (s.peak_cam_torque_nm[last] - fine.peak_cam_torque_nm[last]).abs() / fine.peak_cam_torque_nm[last];
                assert!(
                    t < 0.02,
                    "{modes} modes at {dt} s: peak {} against {}",
                    s.peak_cam_torque_nm[last],
                    fine.peak_cam_torque_nm[last]
                );
            }
        }
    }
    let mut p = presets::case_study().params;
    p.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
        modes: 3,
        damping_ratio: 0.005,
    });
    let e = Switch::new(p).expect_err("0.5 % damping");
    assert_eq!(e.field, "rail.dynamics.damping_ratio", "{e}");
    assert!(e.reason.contains("[0.01, 0.5]"), "{e}");
}

#[test]
fn a_drive_short_of_speed_still_brings_its_cams_in_at_the_plans_speed() {
    // The case study comes into its grooves at the trajectory's speed there, both
    // ways. With a gearhead of twice the ratio the trajectory needs more than the
    // motor's no-load speed: the voltage sits at the supply mid-stroke, the cams
    // fall behind, and with the speed loop's integrator held while it does they
    // still come in at the plan's speed. (Before it was held, they ran in at over
    // 4x: the wound-up integrator. A cam that coasts in after its drive went idle
    // is `a_throw_too_fast_for_the_drive_is_followed_to_rest_at_any_step`.)
    let lock = |ratio: f64| {
        let mut p = presets::case_study().params;
        p.actuator.gearhead.ratio = ratio;
        let (s, _) = throw(&p, &[0, 1, 2], 1e-3, LockState::Reverse);
        let s = s.checked().expect("a throw");
        (s.lock_speed_rad_s, s.planned_lock_speed_rad_s)
    };
    let (speeds, planned) = lock(50.0);
    for (v, p) in speeds.iter().zip(&planned) {
        let v = v.expect("locked");
        assert!((v - p).abs() < 0.1 * p, "{v} rad/s against the trajectory's {p}");
    }
    // Thrown back, the same.
    let (back, _) = throw(&presets::case_study().params, &[0, 1, 2], 1e-3, LockState::Normal);
    let back = back.checked().expect("a throw");
    for (v, p) in back.lock_speed_rad_s.iter().zip(&back.planned_lock_speed_rad_s) {
        let v = v.expect("locked");
        assert!(
            (v - p).abs() < 0.1 * p,
            "to normal: {v} rad/s against the trajectory's {p}"
        );
    }
    let (speeds, planned) = lock(100.0);
    for (v, p) in speeds.iter().zip(&planned) {
        let v = v.expect("locked");
        assert!(
            (v - p).abs() < 0.2 * p,
            "ratio 100: {v} rad/s against the trajectory's {p}"
        );
    }
}

#[test]
fn a_throw_too_fast_for_the_drive_is_followed_to_rest_at_any_step() {
    // At 0.5 s the drive cannot keep up: it goes idle with the cams still short of
    // their grooves, and they coast in at several times the planned speed. The run
    // follows the impact and any bounce until the cams rest, so every step that
    // gives a throw gives the same one (a coarse step may instead fail the
    // ledger: backward Euler's damping of the impact), and it says the cams ran in.
    let mut p = presets::case_study().params;
    p.control.throw_time_s = 0.5;
    let (fine, sim) = throw(&p, &[0, 1, 2], 1e-4, LockState::Reverse);
    let fine = fine.checked().expect("a throw at 0.1 ms");
    let t_fine = fine.duration_s.expect("locks");
    assert!(!fine.overrun_bearers().is_empty(), "{:?}", fine.lock_speed_rad_s);
    assert!(
        t_fine > p.control.throw_time_s + p.control.settle_time_s,
        "locked at {t_fine} s, before the drive went idle"
    );
    // At rest in the grooves at the end, the drives idle.
    let peak = 1.875 * std::f64::consts::PI / p.control.throw_time_s;
    for b in sim.bearers() {
        assert!(b.cam_speed_rad_s.abs() < 0.01 * peak, "{} rad/s", b.cam_speed_rad_s);
    }
    let mut valid = 0;
    for dt in [2.5e-4, 5e-4, 1e-3, 1e-2, 0.1] {
        let (s, _) = throw(&p, &[0, 1, 2], dt, LockState::Reverse);
        let Ok(s) = s.checked() else { continue };
        valid += 1;
        let t = s.duration_s.expect("locks");
        assert!((t - t_fine).abs() <= 2e-3, "at {dt} s: {t} s against {t_fine} s");
        let e = s.electrical_energy_j / fine.electrical_energy_j - 1.0;
        assert!(e.abs() < 0.01, "at {dt} s: energy off by {e}");
    }
    assert!(valid >= 2, "only {valid} steps gave a throw");
    // Where the ledger stays open (at 1 ms), the throw taken again at shorter
    // sub-steps closes it: every step gives the throw.
    let (plain, _) = throw(&p, &[0, 1, 2], 1e-3, LockState::Reverse);
    assert!(
        matches!(plain.failure, Some(SimFailure::EnergyLedger { .. })),
        "the case this is about: {:?}",
        plain.failure
    );
    for dt in [2.5e-4, 5e-4, 1e-3, 1e-2, 0.1] {
        let mut sim = SwitchSim::new(Switch::new(p.clone()).expect("valid"), &[0, 1, 2], dt).expect("sim");
        let (h, timeout) = (sim.substep_s(), sim.throw_timeout_s());
        let (s, (), factor) = sim.run_resolving_ledger(|sim| (sim.run_throw(LockState::Reverse, timeout, |_| {}), ()));
        let s = s.checked().unwrap_or_else(|e| panic!("at {dt} s: {e}"));
        assert!(factor.is_power_of_two() && factor <= repoint_plant::sim::LEDGER_REFINEMENT_MAX);
        assert_eq!(
            sim.substep_s(),
            h / factor as f64,
            "at {dt} s: the run kept is the refined one"
        );
        let t = s.duration_s.expect("locks");
        assert!(
            (t - t_fine).abs() <= 2e-3,
            "at {dt} s ({factor}x): {t} s against {t_fine} s"
        );
        let e = s.electrical_energy_j / fine.electrical_energy_j - 1.0;
        assert!(e.abs() < 0.01, "at {dt} s ({factor}x): energy off by {e}");
    }
}

/// A throw is over once every cam has rested in its groove for `REST_DWELL_S`,
/// not at the first step it is slow there: a cam bouncing in its groove is
/// slow at each turning point (a one-bearer 0.5 s throw read 0.715 s at 0.1 ms
/// against 0.776 s at 1 ms), and one the rail pulls back out of its groove once
/// the drive goes idle (bearers at 2, 3 and 4 m of 8: bearer 1's rests 0.025 rad
/// short) has not locked, where it read locked as the drive went idle.
#[test]
fn a_throw_ends_with_its_cams_resting_in_their_grooves_not_passing_through_rest() {
    let mut p = presets::case_study().params;
    p.control.throw_time_s = 0.5;
    let times: Vec<f64> = [1e-4, 2.5e-4, 1e-3, 1e-2]
        .iter()
        .map(|&dt| {
            let (s, _) = throw(&p, &[0], dt, LockState::Reverse);
            s.checked()
                .unwrap_or_else(|e| panic!("at {dt}: {e}"))
                .duration_s
                .expect("locks")
        })
        .collect();
    for t in &times {
        assert!((t - times[0]).abs() <= 2e-3, "{times:?}");
    }
    let mut p = presets::case_study().params;
    for (b, x) in p.bearers.iter_mut().zip([2.0, 3.0, 4.0]) {
        b.position_m = x;
    }
    for dt in [1e-4, 1e-3] {
        let (s, sim) = throw(&p, &[0, 1, 2], dt, LockState::Reverse);
        assert!(s.failure.is_none() && s.duration_s.is_none(), "at {dt}: {s:?}");
        let cam = &sim.switch().bearers[0].cam;
        let short_rad =
            -repoint_plant::cam::CamHopperParams::past_groove_rad(sim.bearers()[0].cam_angle_rad, LockState::Reverse);
        assert!(short_rad > cam.lock_tolerance_rad, "at {dt}: {short_rad} rad short");
        assert!(
            sim.bearers()[0].cam_speed_rad_s.abs() < 1e-2,
            "at rest there, not passing"
        );
    }
}

#[test]
fn a_sub_step_too_long_for_the_rails_coupling_is_a_failure() {
    // Eight lightly damped modes stepped at 1 ms whole (the bound cuts the step
    // into 18 sub-steps): the cams and the modes do not agree within a
    // sub-step's passes. The run says so rather than going on, and so does the
    // step to a caller stepping on its own.
    let mut p = presets::case_study().params;
    p.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
        modes: 8,
        damping_ratio: 0.01,
    });
    let sw = Switch::new(p).expect("valid");
    let mut s = SwitchSim::new(sw.clone(), &[0, 1, 2], 1e-3).expect("sim");
    assert!(s.substeps() > 1, "{}", s.substeps());
    s.force_substeps(1);
    let timeout = s.throw_timeout_s();
    let r = s.run_throw(LockState::Reverse, timeout, |_| {});
    let Some(SimFailure::RailCouplingUnsettled { t_s }) = r.failure else {
        panic!("{:?}", r.failure)
    };
    assert!(r.duration_s.is_none() && r.checked().is_err());
    // A caller stepping on its own is told at the same step.
    let mut s = SwitchSim::new(sw, &[0, 1, 2], 1e-3).expect("sim");
    s.force_substeps(1);
    s.command_throw(LockState::Reverse);
    let steps = (timeout / 1e-3) as usize;
    let first = (0..steps).find(|_| {
        s.step();
        matches!(s.last_step_failure(0.0), Some(SimFailure::RailCouplingUnsettled { .. }))
    });
    assert!(
        first.is_some_and(|_| (s.time_s() - t_s).abs() < 1.5e-3),
        "{first:?}: {} s against {t_s} s",
        s.time_s()
    );
    // Within the bound the same switch agrees at every step.
    let mut s = SwitchSim::new(s.switch().clone(), &[0, 1, 2], 1e-3).expect("sim");
    s.command_throw(LockState::Reverse);
    for k in 0..steps {
        s.step();
        assert_eq!(s.last_step_failure(0.0), None, "step {k}");
    }
}

#[test]
fn a_sub_step_whose_coupling_does_not_agree_is_taken_again_in_halves() {
    // Two bearers half a metre apart at the tip, one heavily damped mode: at the
    // sub-step the bound gives, the cams and the mode did not agree in 5 ms (a
    // failure); taken again in halves they do, and the throw is the 0.1 ms one.
    let mut p = presets::case_study().params;
    p.bearers = [7.5, 8.0]
        .map(|x| repoint_plant::switch::BearerSpec {
            position_m: x,
            cam_radius_m: None,
        })
        .to_vec();
    p.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
        modes: 1,
        damping_ratio: 0.3,
    });
    let (fine, _) = throw(&p, &[0, 1], 1e-4, LockState::Reverse);
    let (r, _) = throw(&p, &[0, 1], 1e-3, LockState::Reverse);
    assert!(
        fine.failure.is_none() && r.failure.is_none(),
        "{:?} {:?}",
        fine.failure,
        r.failure
    );
    let (t, t_fine) = (r.duration_s.expect("locks"), fine.duration_s.expect("locks"));
    assert!((t - t_fine).abs() < 5e-3, "{t} s against {t_fine} s");
    let e = (r.electrical_energy_j / fine.electrical_energy_j - 1.0).abs();
    assert!(
        e < 2e-3,
        "energy {} J against {} J",
        r.electrical_energy_j,
        fine.electrical_energy_j
    );
}

#[test]
fn the_drive_samples_at_its_own_period_whatever_the_step() {
    // At a 0.25 ms step the cascade still samples every 1 ms: the voltage holds
    // over four steps, then changes.
    let mut s = SwitchSim::new(presets::case_study(), &[2], 2.5e-4).expect("sim");
    s.command_throw(LockState::Reverse);
    let mut volts = Vec::new();
    for _ in 0..400 {
        s.step();
        volts.push(s.bearers()[2].voltage_v);
    }
    let changes = volts.windows(2).filter(|w| w[0] != w[1]).count();
    assert!((90..=100).contains(&changes), "{changes} changes in 100 ms");
    for block in volts.chunks(4) {
        assert!(block.iter().all(|v| *v == block[0]), "{block:?}");
    }
}

/// A peak the step does not resolve is labelled so (`check_peaks`), and one it
/// says is resolved agrees with a step ten times shorter. One rail instead
/// of the pair makes the flanks meet harder mid-stroke: at 1 ms the braking peaks
/// read 98, 99 and 161 N·m, against 103, 108 and 173 at 10 µs.
#[test]
fn the_peak_check_labels_peaks_the_step_does_not_resolve() {
    let mut one_rail = presets::case_study().params;
    one_rail.rail.rails = 1;
    let all = [0, 1, 2];
    let check = |p: &SwitchParams, dt: f64| {
        let mut s = SwitchSim::new(Switch::new(p.clone()).expect("valid"), &all, dt).expect("sim");
        let start = s.clone();
        let timeout = s.throw_timeout_s();
        let summary = s.run_throw(LockState::Reverse, timeout, |_| {});
        assert!(summary.failure.is_none(), "{:?}", summary.failure);
        let c = start.check_peaks(&summary, timeout).expect("the finer run is valid");
        (summary, c)
    };
    let (reference, _) = throw(&one_rail, &all, 1e-5, LockState::Reverse);
    let (coarse, c) = check(&one_rail, 1e-3);
    assert!(!c.converged, "{c:?}");
    // The true error of the bearer it names, the worse of its two peaks.
    let w = c.worst_bearer - 1;
    let true_error = [
        (coarse.peak_cam_torque_nm[w], reference.peak_cam_torque_nm[w]),
        (coarse.peak_braking_torque_nm[w], reference.peak_braking_torque_nm[w]),
    ]
    .iter()
    .map(|(a, b)| (a - b).abs() / b.abs())
    .fold(0.0, f64::max);
    assert!(true_error > 0.05, "the case this test is about: {true_error}");
    // The estimate is of the right size (first order: within a factor of 2).
    assert!(
        c.worst_relative_error > 0.5 * true_error && c.worst_relative_error < 2.0 * true_error,
        "estimated {} against {true_error}",
        c.worst_relative_error
    );
    // Where it says converged, every peak is within its tolerance of the reference
    // (with the reference's own error, a few tenths of a percent, beside it).
    for (p, dt) in [(presets::case_study().params, 1e-3), (one_rail.clone(), 1e-5)] {
        let (s, c) = check(&p, dt);
        let mut fine = SwitchSim::new(Switch::new(p.clone()).expect("valid"), &all, dt).expect("sim");
        fine.force_substeps(10 * fine.substeps());
        let timeout = fine.throw_timeout_s();
        let r = fine.run_throw(LockState::Reverse, timeout, |_| {});
        assert!(c.converged, "{c:?} at {dt}");
        for (a, b) in (s.peak_cam_torque_nm.iter().zip(&r.peak_cam_torque_nm))
            .chain(s.peak_braking_torque_nm.iter().zip(&r.peak_braking_torque_nm))
        {
            assert!((a - b).abs() <= 0.03 * b.abs().max(1.0), "{a} against {b} at {dt}");
        }
    }
}

#[test]
fn a_run_timed_out_before_its_cams_rest_has_no_duration() {
    // Cut off just after the cams enter the lock zone, while the drives still
    // settle them: the throw has not ended, so it has no time.
    let (full, _) = throw(&presets::case_study().params, &[0, 1, 2], 1e-3, LockState::Reverse);
    let t_lock = full.duration_s.expect("locks");
    let mut s = SwitchSim::new(presets::case_study(), &[0, 1, 2], 1e-3).expect("sim");
    let cut = s.run_throw(LockState::Reverse, t_lock + 0.02, |_| {});
    assert_eq!(s.lock_state(), LockState::Reverse, "in the zone at the cut");
    assert_eq!(cut.duration_s, None);
    assert_eq!(cut.toe_gap_m, None);
}

#[test]
fn a_trajectory_faster_than_the_motor_does_not_wind_up_the_speed_loop() {
    // At 1 s the case study's trajectory asks for more back-emf than the 110 V
    // supply gives: the voltage sits at the supply for about 0.4 s. A speed loop
    // that integrated on through it ran the cams into their grooves at 8.5 x the
    // planned speed once the motors caught up; frozen, they come in at 1.5 x.
    let mut p = presets::case_study().params;
    p.control.throw_time_s = 1.0;
    let (s, _) = throw(&p, &[0, 1, 2], 1e-3, LockState::Reverse);
    assert!(s.failure.is_none(), "{:?}", s.failure);
    for (got, planned) in s.lock_speed_rad_s.iter().zip(&s.planned_lock_speed_rad_s) {
        let got = got.expect("locked");
        assert!(got < 2.0 * planned, "came in at {got} rad/s against {planned}");
    }
    assert!(s.overrun_bearers().is_empty());
}

#[test]
fn a_narrow_lock_zone_is_no_overrun_for_a_tracking_drive() {
    // At 1e-4 rad the plan's speed at the zone's edge is about 0.01 rad/s, and a
    // drive tracking its 2 s trajectory comes in a few hundredths over it.
    let mut p = presets::case_study().params;
    p.actuator.cam.lock_tolerance_rad = 1e-4;
    let (s, _) = throw(&p, &[0, 1, 2], 1e-3, LockState::Reverse);
    assert!(s.failure.is_none(), "{:?}", s.failure);
    assert!(s.duration_s.is_some());
    assert!(s.overrun_bearers().is_empty(), "{:?}", s.overrun_bearers());
}

#[test]
fn a_failure_is_where_it_happened_whatever_the_callers_step() {
    // An end stop far too soft to hold the cam: the current trips its bound within
    // milliseconds. At 0.1 s steps (1 ms sub-steps) the run stops at the sub-step
    // that crossed it, as at 1 ms; it used to run on to the step's end and report
    // that time and a current far past the trip.
    let mut p = presets::case_study().params;
    p.actuator.cam.end_stop_stiffness_nm_per_rad = 1.0;
    let failure = |dt: f64| throw(&p, &[0, 1, 2], dt, LockState::Reverse).0.failure;
    let at_1ms = failure(1e-3).expect("trips");
    assert!(
        matches!(at_1ms, SimFailure::Overcurrent { .. } | SimFailure::Overspeed { .. }),
        "{at_1ms:?}"
    );
    for dt in [1e-2, 0.1] {
        assert_eq!(failure(dt), Some(at_1ms.clone()), "at {dt} s");
    }
}

#[test]
fn a_drive_held_at_its_current_limit_for_much_of_a_throw_is_named() {
    // The case study's drives touch their limit at most briefly. Bearers 0.5 m
    // apart near the toe fight through the rail: one is held at its limit for
    // much of the throw, though the cams lock.
    let (fine, _) = throw(&presets::case_study().params, &[0, 1, 2], 1e-3, LockState::Reverse);
    assert!(
        fine.current_limited_bearers(fine.duration_s.expect("locks")).is_empty(),
        "{:?}",
        fine.at_current_limit_s
    );
    let mut p = presets::case_study().params;
    p.bearers[0].position_m = 7.0;
    p.bearers[1].position_m = 7.5;
    let (s, _) = throw(&p, &[0, 1, 2], 1e-3, LockState::Reverse);
    let d = s.duration_s.expect("locks");
    let limited = s.current_limited_bearers(d);
    assert!(!limited.is_empty(), "{:?} of {d} s", s.at_current_limit_s);
    for (_, t) in limited {
        assert!(
            t > repoint_plant::sim::AT_LIMIT_SHARE * d && t <= d + 1.0,
            "{t} s of {d}"
        );
    }
    // Never at the supply in the case study; on 60 V (a 2 s stroke's peak speed
    // takes 66 V of back-emf, and the winding's drop on top) the motors stand at
    // it mid-stroke.
    assert!(fine.voltage_limited_bearers(fine.duration_s.expect("locks")).is_empty());
    let mut p = presets::case_study().params;
    p.drive.supply_voltage_v = 60.0;
    let (s, _) = throw(&p, &[0, 1, 2], 1e-3, LockState::Reverse);
    let over_s = s.duration_s.unwrap_or(4.0);
    assert!(
        !s.voltage_limited_bearers(over_s).is_empty(),
        "{:?}",
        s.at_supply_voltage_s
    );
}

#[test]
fn a_verdict_on_the_trajectory_that_depends_on_the_step_is_flagged() {
    // At 0.7 s the drive saturates and the cams' speed into the grooves is set by
    // how the step resolves the catch-up: at 1 ms bearer 3 came in at over twice
    // the plan, at 0.25 ms and below none did. The check says they disagree.
    let mut p = presets::case_study().params;
    p.control.throw_time_s = 0.7;
    let start = SwitchSim::new(Switch::new(p).expect("valid"), &[0, 1, 2], 1e-3).expect("sim");
    let timeout = start.throw_timeout_s();
    let coarse = start.clone().run_throw(LockState::Reverse, timeout, |_| {});
    let check = start.check_peaks(&coarse, timeout).expect("checked");
    let (fine, finest) = check.overrun_at_finer.expect("the verdicts differ");
    let here: Vec<usize> = coarse.overrun_bearers().iter().map(|o| o.0).collect();
    assert!(here != fine || here != finest, "{here:?} {fine:?} {finest:?}");
    // The case study's verdict holds at every step.
    let cs = SwitchSim::new(presets::case_study(), &[0, 1, 2], 1e-3).expect("sim");
    let t = cs.clone().run_throw(LockState::Reverse, timeout, |_| {});
    assert_eq!(cs.check_peaks(&t, timeout).expect("checked").overrun_at_finer, None);
}

#[test]
fn a_value_past_its_bound_reads_apart_from_it() {
    let f = SimFailure::Overspeed {
        bearer: 3,
        t_s: 1.258,
        speed_rad_s: 366.74,
        bound_rad_s: 366.666,
    };
    assert!(
        f.to_string()
            .contains("reached 366.74 rad/s at t = 1.258 s, beyond 366.67 rad/s"),
        "{f}"
    );
    let f = SimFailure::Overcurrent {
        bearer: 1,
        t_s: 0.005,
        current_a: 72.61,
        bound_a: 60.0,
    };
    assert!(
        f.to_string().contains("reached 72.6 A at t = 0.005 s, beyond 60.0 A"),
        "{f}"
    );
}

/// A damped mesh whose flanks part faster than the spring relaxes: the contact is
/// clipped (no force) and the elastic energy it gives up is the damper's. Before,
/// the active set flipped on and off to the end of its passes and booked damping
/// on a contact its solve had off: the ledger was 164 J over at 3e5 N/m at every
/// step (the rail drives the cams over centre and the flanks part).
#[test]
fn a_clipped_mesh_contact_closes_the_ledger_at_any_step() {
    for k in [3e5, 1e4] {
        let mut p = presets::case_study().params;
        p.actuator.linkage.contact_stiffness_n_per_m = k;
        for dt in [1e-3, 1e-4] {
            let (summary, _) = throw(&p, &[0, 1, 2], dt, LockState::Reverse);
            assert!(summary.failure.is_none(), "{k} N/m at {dt} s: {:?}", summary.failure);
            // At 1e4 N/m the rack gives 0.75 m under the drive's force: no lock.
            assert!(
                k < 1e5 || summary.duration_s.is_some(),
                "{k} N/m at {dt} s: did not lock"
            );
        }
    }
}

/// The energy and the lock time are checked against the finer runs as the peaks
/// are: a switch whose cams, on a loose mesh (3 mm of backlash) and a weak drive
/// that stands at its supply, crash through the backlash and into their grooves,
/// closes its ledger at 1 ms but reads its energy 14 % off; the check says so.
/// The same switch on a 30 s throw passes at 1 ms, where its check at 0.25 ms
/// fails the ledger: the throw is then not one (`check_peaks` is an error).
#[test]
fn the_check_labels_an_energy_the_step_does_not_resolve() {
    let mut p = presets::case_study().params;
    p.layout = repoint_plant::Layout::Y;
    p.failed_bearer = FailedBearer::BackDriven;
    p.rail.section = "54E1".into();
    (p.rail.rails, p.rail.movable_length_m, p.rail.tip_throw_m) = (1, 5.0, 0.0391);
    p.bearers = (0..6)
        .map(|k| repoint_plant::switch::BearerSpec {
            position_m: 2.0 + 0.5 * f64::from(k),
            cam_radius_m: None,
        })
        .collect();
    let a = &mut p.actuator;
    a.linkage.backlash_m = 3e-3;
    (a.cam.hopper_mass_kg, a.cam.inertia_kg_m2) = (0.0, 0.856);
    (a.gearhead.efficiency, a.gearhead.ratio) = (0.774, 30.0);
    a.motor.resistance_ohm_20c = 3.0632;
    (a.motor.back_emf_v_s_per_rad, a.motor.torque_constant_nm_per_a) = (2.0, 2.0);
    (p.drive.current_limit_a, p.drive.supply_voltage_v) = (20.7, 48.0);
    let c = &mut p.control;
    (c.throw_time_s, c.speed_kp_a_s_per_rad, c.speed_ki_a_per_rad) = (16.0, 0.0148, 0.3375);
    let working = [1, 2, 3, 4, 5];
    let run = |p: &SwitchParams, dt: f64| {
        let mut s = SwitchSim::new(Switch::new(p.clone()).expect("valid"), &working, dt).expect("sim");
        s.rest_at(repoint_plant::cam::REVERSE_RAD);
        let (start, timeout) = (s.clone(), s.throw_timeout_s());
        let summary = s.run_throw(LockState::Normal, timeout, |_| {});
        assert!(summary.failure.is_none(), "{:?} at {dt}", summary.failure);
        (summary, start)
    };
    let (coarse, start) = run(&p, 1e-3);
    let timeout = start.throw_timeout_s();
    let check = start.check_peaks(&coarse, timeout).expect("the finer runs are valid");
    assert!(!check.energy_converged(), "{check:?}");
    let (reference, _) = run(&p, 1e-5);
    let true_error =
        (coarse.electrical_energy_j - reference.electrical_energy_j).abs() / reference.electrical_energy_j.abs();
    assert!(true_error > 0.05, "the case this test is about: {true_error}");
    assert!(
        check.energy_relative_error > 0.5 * true_error && check.energy_relative_error < 2.0 * true_error,
        "estimated {} against {true_error}",
        check.energy_relative_error
    );
    let mut slow = p.clone();
    slow.control.throw_time_s = 30.0;
    let (coarse, start) = run(&slow, 1e-3);
    let timeout = start.throw_timeout_s();
    let finer = start.check_peaks(&coarse, timeout).expect_err("a finer run fails");
    assert!(
        matches!(finer.failure, SimFailure::EnergyLedger { .. }) && finer.substep_s == 2.5e-4,
        "{finer}"
    );
    // The case study's energy and lock time are resolved at 1 ms.
    let cs = SwitchSim::new(presets::case_study(), &[0, 1, 2], 1e-3).expect("sim");
    let (mut s, timeout) = (cs.clone(), cs.throw_timeout_s());
    let t = s.run_throw(LockState::Reverse, timeout, |_| {});
    let c = cs.check_peaks(&t, timeout).expect("checked");
    assert!(
        c.energy_converged() && c.duration_converged() && c.lock_resolved(),
        "{c:?}"
    );
    // Where a finer run does not lock, the lock is no result (`repoint throw` fails).
    let mut unlocked = t.clone();
    unlocked.duration_s = None;
    for (fine, finest) in [(&t, &unlocked), (&unlocked, &t)] {
        let c = repoint_plant::sim::PeakCheck::of(&t, fine, finest, 4, 6.25e-5);
        assert!(!c.lock_resolved() && !c.duration_converged(), "{c:?}");
    }
}

/// Time at the supply counts only while motoring: a motor the rail overhauls
/// past its no-load speed with the voltage pinned is not short of speed. One
/// working bearer of 16 (back-driven failed ones) on a 16 m rail stands at its
/// current limit, catches up, and is run over centre by the rail at 254 rad/s with
/// +110 V on it and its current reversed: 0.34 s "at the supply" counted before,
/// where 0.22 s were motoring.
#[test]
fn a_motor_the_rail_overhauls_is_not_short_of_speed() {
    let mut p = presets::case_study().params;
    p.failed_bearer = FailedBearer::BackDriven;
    p.rail.movable_length_m = 16.0;
    p.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
        modes: 8,
        damping_ratio: 0.01,
    });
    p.bearers = (0..16)
        .map(|k| repoint_plant::switch::BearerSpec {
            position_m: 8.5 + 0.5 * f64::from(k),
            cam_radius_m: None,
        })
        .collect();
    p.drive.current_limit_a = 80.0;
    let mut s = SwitchSim::new(Switch::new(p).expect("valid"), &[15], 1e-3).expect("sim");
    let timeout = s.throw_timeout_s();
    // Step by step, as the summary should count it: at the supply, motoring or not.
    let (mut motoring_s, mut overhauled_s) = (0.0, 0.0);
    let t = s.run_throw(LockState::Reverse, timeout, |s| {
        let b = &s.bearers()[15];
        if s.is_throwing() && b.voltage_v.abs() >= repoint_plant::sim::AT_LIMIT_FRACTION * s.supply_voltage_v() {
            if b.voltage_v * b.motor.current_a > 0.0 {
                motoring_s += s.dt_s();
            } else {
                overhauled_s += s.dt_s();
            }
        }
    });
    assert!(t.failure.is_none(), "{:?}", t.failure);
    // The case: short of torque, then run in by the rail with the voltage pinned.
    let d = t.duration_s.expect("locks");
    assert!(
        t.at_current_limit_s[15] > repoint_plant::sim::AT_LIMIT_SHARE * d,
        "{t:?}"
    );
    assert!(!t.overrun_bearers().is_empty(), "{t:?}");
    assert!(overhauled_s > 0.05, "{overhauled_s} s overhauled");
    assert!(
        (t.at_supply_voltage_s[15] - motoring_s).abs() < 1.5e-3,
        "{} s at the supply against {motoring_s} s motoring",
        t.at_supply_voltage_s[15]
    );
}

/// A ledger that does not close says which way it missed.
#[test]
fn a_ledger_failure_says_which_way_it_missed() {
    let lost = SimFailure::EnergyLedger {
        residual_j: 20.0,
        scale_j: 1000.0,
    }
    .to_string();
    assert!(
        lost.contains("energy was lost") && lost.contains("numerical damping"),
        "{lost}"
    );
    let made = SimFailure::EnergyLedger {
        residual_j: -20.0,
        scale_j: 1000.0,
    }
    .to_string();
    assert!(
        made.contains("no source supplied") && !made.contains("a shorter step resolves"),
        "{made}"
    );
    let nan = SimFailure::EnergyLedger {
        residual_j: f64::NAN,
        scale_j: 1000.0,
    }
    .to_string();
    assert!(nan.contains("not a number"), "{nan}");
}

/// Peak currents are checked with the torques: one bearer at the toe of a 30 m
/// rail through 3 mm of backlash reads its torques alike at 1 ms and 0.1 ms, but
/// its peak current 7.37 A against 7.58; the check says the peaks are not resolved.
#[test]
fn the_check_covers_peak_currents() {
    let mut p = presets::case_study().params;
    (p.ambient_temperature_c, p.failed_bearer) = (-20.0, FailedBearer::BackDriven);
    (p.rail.rails, p.rail.movable_length_m, p.rail.tip_throw_m) = (1, 30.0, 0.12);
    p.bearers = vec![repoint_plant::switch::BearerSpec {
        position_m: 30.0,
        cam_radius_m: None,
    }];
    let c = &mut p.control;
    (c.throw_time_s, c.speed_kp_a_s_per_rad, c.speed_ki_a_per_rad) = (10.0, 0.0257, 0.3848);
    p.drive.current_limit_a = 20.5;
    let a = &mut p.actuator;
    (a.cam.inertia_kg_m2, a.cam.hopper_mass_kg) = (0.379, 30.0);
    a.gearhead.efficiency = 0.872;
    (a.motor.torque_constant_nm_per_a, a.motor.back_emf_v_s_per_rad) = (1.7543, 1.7543);
    a.motor.resistance_ohm_20c = 2.2044;
    a.linkage.backlash_m = 3e-3;
    let sim = |dt: f64| SwitchSim::new(Switch::new(p.clone()).expect("valid"), &[0], dt).expect("sim");
    let start = sim(1e-3);
    let timeout = start.throw_timeout_s();
    let coarse = start.clone().run_throw(LockState::Reverse, timeout, |_| {});
    let fine = sim(1e-4).run_throw(LockState::Reverse, timeout, |_| {});
    assert!(
        coarse.failure.is_none() && fine.failure.is_none(),
        "{coarse:?} {fine:?}"
    );
    // The torques agree; the current does not.
    for (a, b) in [
        (coarse.peak_cam_torque_nm[0], fine.peak_cam_torque_nm[0]),
        (coarse.peak_braking_torque_nm[0], fine.peak_braking_torque_nm[0]),
    ] {
        assert!((a - b).abs() < 0.005 * b, "{a} against {b}");
    }
    assert!((coarse.peak_current_a[0] - fine.peak_current_a[0]).abs() > 0.02 * fine.peak_current_a[0]);
    let check = start.check_peaks(&coarse, timeout).expect("checked");
    assert!(!check.converged, "{check:?}");
}

#[test]
fn a_winding_past_its_insulation_limit_is_a_failure() {
    // A motor with next to no heat capacity or dissipation on a slow throw: its
    // winding heats without bound, and the run fails when it passes class H.
    let mut p = presets::case_study().params;
    p.actuator.motor.heat_capacity_j_per_k = 1.0;
    p.actuator.motor.heat_dissipation_w_per_k = 1e-3;
    p.control.throw_time_s = 30.0;
    let (s, sim) = throw(&p, &[0, 1, 2], 1e-3, LockState::Reverse);
    match s.failure {
        Some(SimFailure::Overheated {
            temperature_c, bound_c, ..
        }) => {
            assert_eq!(bound_c, repoint_plant::motor::WINDING_LIMIT_C);
            assert!(
                temperature_c > bound_c && temperature_c < bound_c + 5.0,
                "{temperature_c}"
            );
        }
        other => panic!("{other:?}"),
    }
    assert!(s.duration_s.is_none() || s.failure.is_some());
    let hottest = sim.bearers().iter().map(|b| b.motor.temperature_c).fold(0.0, f64::max);
    assert!(hottest > 180.0, "{hottest}");
    // The case study's own motor stays far below it over the same slow throw.
    let mut p = presets::case_study().params;
    p.control.throw_time_s = 30.0;
    let (s, sim) = throw(&p, &[0, 1, 2], 1e-3, LockState::Reverse);
    assert!(s.failure.is_none() && s.duration_s.is_some(), "{:?}", s.failure);
    assert!(sim.bearers().iter().all(|b| b.motor.temperature_c < 60.0));
}

#[test]
fn a_cam_resting_past_its_groove_is_not_locked() {
    // An end stop soft enough to give a third of a radian under the load: the cam
    // comes to rest in the lock zone but past its groove, so the throw did not lock.
    let mut p = presets::preset("lab-demonstrator").expect("preset").params;
    p.actuator.cam.end_stop_stiffness_nm_per_rad = 100.0;
    p.actuator.cam.end_stop_damping_nm_s_per_rad = 0.0;
    let (s, sim) = throw(&p, &[0], 1e-3, LockState::Reverse);
    let cam = &sim.switch().bearers[0].cam;
    let theta = sim.bearers()[0].cam_angle_rad;
    assert!(theta - std::f64::consts::PI > 10.0 * cam.lock_tolerance_rad, "{theta}");
    assert_eq!(cam.lock_state(theta), LockState::Reverse);
    assert!(!cam.seated(theta, LockState::Reverse));
    assert!(repoint_plant::cam::CamHopperParams::past_groove_rad(theta, LockState::Reverse) > 0.3);
    assert_eq!(s.duration_s, None, "{s:?}");
    // The preset's own end stop seats it.
    let p = presets::preset("lab-demonstrator").expect("preset").params;
    let (s, sim) = throw(&p, &[0], 1e-3, LockState::Reverse);
    assert!(s.duration_s.is_some(), "{s:?}");
    assert!(
        sim.switch().bearers[0]
            .cam
            .seated(sim.bearers()[0].cam_angle_rad, LockState::Reverse)
    );
}
