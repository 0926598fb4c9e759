//! Whole-switch dynamics: energy balance, convergence, throws with any working set.

use repoint_plant::switch::FailedBearer;
use repoint_plant::{Direction, LockState, Switch, SwitchSim, presets, profile};

fn sim(working: &[usize], dt: f64) -> SwitchSim {
    SwitchSim::new(presets::case_study(), working, dt).expect("valid sim")
}

/// Electrical energy in = losses + change in stored energy, over a throw each way;
/// the books, for more checks.
fn assert_energy_balance(mut s: SwitchSim) -> repoint_plant::EnergyLedger {
    let e0 = s.stored_energy_j();
    for to in [LockState::Reverse, LockState::Normal] {
        let summary = s.run_throw(to, 4.0, |_| {});
        assert!(summary.duration_s.is_some(), "throw to {to:?} did not lock");
    }
    let l = *s.ledger();
    let stored = s.stored_energy_j() - e0;
    let residual = l.electrical_in_j + l.disturbance_work_j - l.losses_j() - stored;
    assert!(l.electrical_in_j > 100.0, "{l:?}");
    assert!(
        residual.abs() < 0.01 * l.electrical_in_j,
        "residual {residual} J of {} J in ({l:?}, stored change {stored})",
        l.electrical_in_j
    );
    l
}

#[test]
fn energy_balances_within_one_percent_all_working() {
    assert_energy_balance(sim(&[0, 1, 2], 1e-3));
}

#[test]
fn energy_balances_within_one_percent_one_of_three() {
    assert_energy_balance(sim(&[2], 1e-3));
}

#[test]
fn energy_balances_with_a_back_driven_failed_bearer() {
    let mut p = presets::case_study().params;
    p.failed_bearer = FailedBearer::BackDriven;
    let s = SwitchSim::new(Switch::new(p).expect("valid"), &[1, 2], 1e-3).expect("sim");
    // The tie holding the failed cam to the working ones dissipates, and its
    // damping is booked (0.17 J of the 1.0 J the books missed before it was).
    let l = assert_energy_balance(s);
    assert!(l.tie_damping_j > 0.05, "{l:?}");
}

#[test]
fn a_back_driven_failed_bearers_drag_is_in_the_working_bearers_torque() {
    // Bearer 3 alone drags 1 and 2 along: its reported cam torque carries their
    // hoppers (at least the quasi-static profile's peak, which does) and their
    // drivetrains' drag, so it is above the free case's, as its current is.
    let run = |mode| {
        let mut p = presets::case_study().params;
        p.failed_bearer = mode;
        let sw = Switch::new(p).expect("valid");
        let qs = repoint_plant::profile(
            &sw,
            &[2],
            &repoint_plant::quasi_static::stroke_angles(181),
            repoint_plant::Direction::NormalToReverse,
        )
        .expect("profile")
        .bearers[0]
            .peaks
            .max_cam_torque_nm;
        let r = SwitchSim::new(sw, &[2], 1e-3)
            .expect("sim")
            .run_throw(LockState::Reverse, 8.0, |_| {})
            .checked()
            .expect("a throw");
        (qs, r.peak_cam_torque_nm[2], r.peak_current_a[2])
    };
    let (qs_free, free_nm, free_a) = run(FailedBearer::Free);
    let (qs_back, back_nm, back_a) = run(FailedBearer::BackDriven);
    assert!(
        free_nm >= qs_free && back_nm >= qs_back,
        "{free_nm} {qs_free} {back_nm} {qs_back}"
    );
    assert!(
        back_a > free_a && back_nm > free_nm,
        "{back_nm} N·m {back_a} A against {free_nm} N·m {free_a} A"
    );
}

/// State at a fixed time, for convergence checks.
fn state_at(dt: f64, t: f64) -> [f64; 3] {
    let mut s = sim(&[0, 1, 2], dt);
    s.command_throw(LockState::Reverse);
    for _ in 0..(t / dt).round() as usize {
        s.step();
    }
    let b = &s.bearers()[2];
    [b.cam_angle_rad, b.motor.speed_rad_s, b.motor.current_a]
}

#[test]
fn step_halving_converges_at_first_order() {
    let reference = state_at(1.0 / 32_000.0, 0.75);
    let err = |dt: f64| {
        let s = state_at(dt, 0.75);
        // Relative errors, normalised by each quantity's scale in a throw.
        let scale = [std::f64::consts::PI, 150.0, 30.0];
        (0..3)
            .map(|k| ((s[k] - reference[k]) / scale[k]).abs())
            .fold(0.0, f64::max)
    };
    let (e1, e2, e4) = (err(1e-3), err(0.5e-3), err(0.25e-3));
    assert!(e1 < 1e-2, "error at 1 ms too large: {e1}");
    assert!(e1 / e2 > 1.6 && e2 / e4 > 1.6, "not converging: {e1} {e2} {e4}");
}

#[test]
fn every_working_set_throws_both_ways_within_target_time() {
    let target = presets::case_study().params.control.throw_time_s;
    for mask in 1u32..8 {
        let working: Vec<usize> = (0..3).filter(|b| mask & (1 << b) != 0).collect();
        let mut s = sim(&working, 1e-3);
        for to in [LockState::Reverse, LockState::Normal] {
            let t = s.run_throw(to, 4.0, |_| {}).duration_s;
            assert!(t.is_some_and(|t| t <= target), "{working:?} to {to:?}: {t:?}");
            assert_eq!(s.lock_state(), to);
        }
    }
}

#[test]
fn working_bearers_share_load_as_the_model_predicts() {
    // Mid-stroke, each working motor's current should match the torque its own hopper
    // needs (quasi-static), i.e. the bearers do not fight through the rail.
    let sw = presets::case_study();
    let working = [0, 1, 2];
    let prof = profile(
        &sw,
        &working,
        &[std::f64::consts::FRAC_PI_4],
        Direction::NormalToReverse,
    )
    .expect("profile");
    let mut s = sim(&working, 1e-3);
    s.command_throw(LockState::Reverse);
    let mut crossed = false;
    for _ in 0..3000 {
        s.step();
        let th = s.bearers()[2].cam_angle_rad;
        if th >= std::f64::consts::FRAC_PI_4 {
            crossed = true;
            break;
        }
    }
    assert!(crossed);
    for (j, &b) in working.iter().enumerate() {
        let i = s.bearers()[b].motor.current_a;
        let kt = sw.bearers[b].motor.torque_constant_nm_per_a;
        let expect = prof.bearers[j].motor_torque_nm[0] / kt;
        // Within 20% plus 1 A (acceleration and friction are not in the quasi-static model).
        assert!(
            (i - expect).abs() < 0.2 * expect.abs() + 1.0,
            "bearer {}: {i} A vs {expect} A",
            b + 1
        );
    }
}

#[test]
fn one_ms_step_matches_a_ten_times_finer_step() {
    let run = |dt: f64| {
        let mut s = sim(&[2], dt);
        let mut peak = 0.0f64;
        let t = s
            .run_throw(LockState::Reverse, 4.0, |s| {
                peak = peak.max(s.outputs()[2].cam_torque_nm)
            })
            .duration_s;
        (peak, t.expect("locks"))
    };
    let (p1, t1) = run(1e-3);
    let (p2, t2) = run(1e-4);
    assert!((p1 - p2).abs() < 0.01 * p2, "peak cam torque {p1} vs {p2}");
    assert!((t1 - t2).abs() < 0.01 * t2, "throw time {t1} vs {t2}");
}

#[test]
fn failed_bearers_carry_no_load_and_the_survivor_carries_more() {
    let sw = presets::case_study();
    let angles = [0.6];
    let all = profile(&sw, &[0, 1, 2], &angles, Direction::NormalToReverse).expect("profile");
    let one = profile(&sw, &[2], &angles, Direction::NormalToReverse).expect("profile");
    assert_eq!(one.bearers.len(), 1);
    assert!(one.bearers[0].cam_torque_nm[0] > all.bearers[2].cam_torque_nm[0]);
}

#[test]
fn conditions_change_the_plant_not_the_controller() {
    use repoint_plant::condition::{Condition, Obstruction};
    let base = sim(&[2], 1e-3).run_throw(LockState::Reverse, 4.0, |_| {});
    // Friction up: more energy for the same throw; the controller still throws in time.
    let mut s = sim(&[2], 1e-3);
    s.set_condition(
        2,
        Condition {
            friction_factor: 3.0,
            ..Condition::default()
        },
    )
    .expect("valid");
    let worn = s.run_throw(LockState::Reverse, 4.0, |_| {});
    assert!(worn.duration_s.is_some());
    assert!(
        worn.electrical_energy_j > base.electrical_energy_j * 1.1,
        "{} vs {}",
        worn.electrical_energy_j,
        base.electrical_energy_j
    );
    // An obstruction at 60°: peak current rises; its work is accounted for.
    let mut s = sim(&[2], 1e-3);
    let e0 = s.stored_energy_j();
    let obstruction = Obstruction {
        at_rad: 60f64.to_radians(),
        width_rad: 0.2,
        torque_nm: 150.0,
    };
    s.set_condition(
        2,
        Condition {
            obstruction: Some(obstruction),
            ..Condition::default()
        },
    )
    .expect("valid");
    let blocked = s.run_throw(LockState::Reverse, 4.0, |_| {});
    assert!(blocked.peak_current_a[2] > base.peak_current_a[2]);
    let l = *s.ledger();
    assert!(l.disturbance_work_j < -10.0, "{l:?}");
    let residual = l.electrical_in_j + l.disturbance_work_j - l.losses_j() - (s.stored_energy_j() - e0);
    assert!(residual.abs() < 0.01 * l.electrical_in_j);
    // Bad conditions are refused with the field named.
    let e = s
        .set_condition(
            2,
            Condition {
                friction_factor: -1.0,
                ..Condition::default()
            },
        )
        .expect_err("bad");
    assert_eq!(e.field, "bearers[2].condition.friction_factor");
}

#[test]
fn a_rail_load_factor_scales_the_rails_torque_on_the_cam_and_the_ledger_closes() {
    use repoint_plant::condition::Condition;
    // All three working (one bearer alone cannot lift 1.5 times its load within
    // its current limit), the factor on bearer 3.
    let mut s = sim(&[0, 1, 2], 1e-3);
    s.set_condition(
        2,
        Condition {
            rail_load_factor: 1.5,
            ..Condition::default()
        },
    )
    .expect("valid");
    let e0 = s.stored_energy_j();
    // Each step's load is the rail's at the angles the step started from.
    let (mut last, mut worst) = (None::<Vec<f64>>, 0.0_f64);
    let summary = s.run_throw(LockState::Reverse, 4.0, |sim| {
        if let Some(cams) = &last {
            let design = sim.switch().load_state(sim.supports(), cams).cam_torque_nm[2];
            worst = worst.max((sim.outputs()[2].static_cam_torque_nm - 1.5 * design).abs());
        }
        last = Some(sim.bearers().iter().map(|b| b.cam_angle_rad).collect());
    });
    assert!(summary.duration_s.is_some(), "did not lock");
    assert!(worst < 1e-9, "{worst}");
    let l = *s.ledger();
    assert!(l.disturbance_work_j < -1.0, "{l:?}");
    let residual = l.electrical_in_j + l.disturbance_work_j - l.losses_j() - (s.stored_energy_j() - e0);
    assert!(
        residual.abs() < 0.01 * l.electrical_in_j,
        "{residual} J of {} J",
        l.electrical_in_j
    );
}

#[test]
fn the_greases_friction_follows_the_gearhead_temperature() {
    // exp(−k (T − 20)) with k = 0.02 /K: twice the friction at about −14.7 °C.
    let sw = repoint_plant::presets::case_study();
    let g = &sw.bearers[0].gearhead;
    assert!((g.friction_temperature_factor(20.0) - 1.0).abs() < 1e-15);
    assert!((g.friction_temperature_factor(20.0 - 2f64.ln() / 0.02) - 2.0).abs() < 1e-12);
    let cold = repoint_plant::condition::Condition::default().apply(&sw.bearers[0], -14.657_359_027_997_266);
    let ratio = cold.cam_side_friction_nm_s_per_rad() / sw.bearers[0].cam_side_friction_nm_s_per_rad();
    assert!((ratio - 2.0).abs() < 1e-9, "{ratio}");
    assert_eq!(
        cold.motor, sw.bearers[0].motor,
        "the motor's own friction is not grease"
    );
}

#[test]
fn a_bearer_failing_between_throws_moves_its_load_to_the_others() {
    let mut s = sim(&[0, 1, 2], 1e-3);
    let all = s.run_throw(LockState::Reverse, 4.0, |_| {});
    s.set_working(&[0, 1]).expect("valid");
    let two = s.run_throw(LockState::Normal, 4.0, |_| {});
    assert!(two.duration_s.is_some());
    assert_eq!(two.peak_current_a[2], 0.0);
    assert!(two.peak_current_a[1] > all.peak_current_a[1]);
}

#[test]
fn margins_shrink_as_bearers_fail() {
    use repoint_plant::margins::{Conditions, margins};
    let sw = presets::case_study();
    let at = Conditions {
        supply_voltage_v: 110.0,
        winding_temperature_c: 20.0,
    };
    let m = margins(&sw, at).expect("margins");
    assert_eq!(m.len(), 7);
    let all = &m[0];
    let only3 = m.iter().find(|s| s.scenario.name == "only bearer 3").expect("scenario");
    assert!(all.throw_in_target_time && only3.throw_in_target_time);
    assert!(only3.bearers[0].min_margin_nm < all.bearers[2].min_margin_nm);
    // A sagging supply or a hot motor costs margin; 40 V cannot throw in time on one bearer.
    let weak = margins(
        &sw,
        Conditions {
            supply_voltage_v: 40.0,
            winding_temperature_c: 120.0,
        },
    )
    .expect("margins");
    let weak3 = weak
        .iter()
        .find(|s| s.scenario.name == "only bearer 3")
        .expect("scenario");
    assert!(!weak3.throw_in_target_time, "{weak3:?}");
}

/// 110 V and 20 °C windings, the case study's three bearers as designed.
fn at_20c_as_designed() -> (repoint_plant::margins::Conditions, Vec<repoint_plant::margins::AsFound>) {
    let at = repoint_plant::margins::Conditions {
        supply_voltage_v: 110.0,
        winding_temperature_c: 20.0,
    };
    let found = repoint_plant::margins::AsFound {
        condition: repoint_plant::condition::Condition::default(),
        load_factor: 1.0,
        winding_temperature_c: 20.0,
    };
    (at, vec![found; 3])
}

/// A margin's σ from its bearer's factors: for the rail-load factor, the
/// quasi-static motor torque at the minimum times its σ (the margin is
/// `available − L·τ_qs − ...`); independent factors add in quadrature; a
/// verdict within 2σ of zero is uncertain, and none with no σ.
#[test]
fn margins_carry_their_estimates_uncertainty() {
    use repoint_plant::margins::{AsFound, DECIDED_SIGMAS, FoundSigma, margins_as_found, margins_with_uncertainty};
    use repoint_plant::quasi_static::{Direction, profile};
    let mut sw = presets::case_study();
    // The estimates' part alone (`the_definitions_tolerances_widen_the_margins_sigma`).
    sw.params.tolerance = repoint_plant::switch::DefinitionTolerance {
        gearhead_efficiency_abs: 0.0,
        hopper_mass: 0.0,
        rail_stiffness: 0.0,
    };
    let (at, found) = at_20c_as_designed();
    let plain = margins_as_found(&sw, at, &found).expect("margins");
    let load = FoundSigma {
        load_factor: 0.05,
        ..FoundSigma::default()
    };
    let with = margins_with_uncertainty(&sw, at, &found, &[load; 3]).expect("margins");
    let tau = |working: &[usize], bearer: usize, angle_rad: f64| {
        let p = profile(&sw, working, &[angle_rad], Direction::NormalToReverse).expect("profile");
        p.bearers
            .iter()
            .find(|b| b.bearer == bearer)
            .expect("bearer")
            .motor_torque_nm[0]
    };
    for (p, w) in plain.iter().zip(&with) {
        let working: Vec<usize> = p.scenario.working.iter().map(|b| b - 1).collect();
        for (bp, bw) in p.bearers.iter().zip(&w.bearers) {
            assert_eq!(
                bp.min_margin_nm, bw.min_margin_nm,
                "the margins themselves are unchanged"
            );
            let expected = 0.05 * tau(&working, bp.bearer, bp.at_cam_angle_rad).abs();
            let sigma = bw.sigma_nm.expect("a σ");
            assert!(
                (sigma - expected).abs() < 2e-3 * expected,
                "{}: {sigma} against {expected}",
                p.scenario.name
            );
        }
        assert!(
            !p.uncertain && p.bearers.iter().all(|b| b.sigma_nm.is_none()),
            "as designed: no σ"
        );
    }
    // Two factors at once: in quadrature, against the margins moved by each σ
    // in turn, taken by the test itself.
    let both = FoundSigma {
        load_factor: 0.05,
        motor_constant_factor: 0.05,
        ..FoundSigma::default()
    };
    let b = margins_with_uncertainty(&sw, at, &found, &[both; 3]).expect("margins");
    let moved = |f: &dyn Fn(&mut AsFound)| {
        let mut m = found.clone();
        m.iter_mut().for_each(f);
        margins_as_found(&sw, at, &m).expect("margins")
    };
    let by_load = moved(&|f| f.load_factor += 0.05);
    let by_constant = moved(&|f| f.condition.motor_constant_factor += 0.05);
    let mut constant_moved_some = false;
    for (((s, l), r), b) in plain.iter().zip(&by_load).zip(&by_constant).zip(&b) {
        for (((p, l), r), b) in s.bearers.iter().zip(&l.bearers).zip(&r.bearers).zip(&b.bearers) {
            let (dl, dr) = (l.min_margin_nm - p.min_margin_nm, r.min_margin_nm - p.min_margin_nm);
            constant_moved_some |= dr.abs() > 1e-3;
            let sigma = b.sigma_nm.expect("σ");
            let expected = dl.hypot(dr);
            assert!(
                (sigma - expected).abs() <= 0.02 * expected + 1e-9,
                "{} bearer {}: {sigma} against {expected}",
                s.scenario.name,
                p.bearer
            );
        }
    }
    assert!(
        constant_moved_some,
        "the case this is about: a motor constant that moves the margin"
    );
    let short = margins_with_uncertainty(&sw, at, &found[..2], &[both; 3]).expect("margins");
    assert!(
        short[0].bearers[2].sigma_nm.is_none(),
        "no σ for a bearer without its factors"
    );
    // An estimate with little support: its margins decide less, and each
    // scenario says so exactly where they do not decide it.
    let loose = FoundSigma {
        load_factor: 0.3,
        friction_factor: 0.5,
        ..FoundSigma::default()
    };
    let m = margins_with_uncertainty(&sw, at, &found, &[loose; 3]).expect("margins");
    assert!(
        m.iter().any(|s| s.uncertain) && m.iter().any(|s| !s.uncertain),
        "{m:#?}"
    );
    // Decided where every margin is beyond 2σ above zero, or any one beyond 2σ
    // below (it cannot throw, whatever the others).
    for s in &m {
        let z: Vec<f64> = (s.bearers.iter())
            .map(|b| b.min_margin_nm / b.sigma_nm.expect("σ"))
            .collect();
        let cannot = z.iter().any(|&z| z < -DECIDED_SIGMAS);
        let can = z.iter().all(|&z| z > DECIDED_SIGMAS);
        assert_eq!(s.uncertain, !(cannot || can), "{s:?}");
    }
    let unsupported = FoundSigma {
        load_factor: f64::INFINITY,
        ..FoundSigma::default()
    };
    let m = margins_with_uncertainty(&sw, at, &found, &[unsupported; 3]).expect("margins");
    assert!(
        m.iter().all(|s| s.uncertain),
        "an estimate with no support decides nothing"
    );
}

/// What the twin does not estimate widens a margin's σ by what it moves the margin:
/// each tolerance a uniform spread (σ = half-width / √3), against the margins of
/// a switch the test moves by that σ itself (every gearhead's efficiency, every
/// hopper's mass, the rail's stiffness rebuilt from its file), in quadrature with
/// the estimates' part.
#[test]
fn the_definitions_tolerances_widen_the_margins_sigma() {
    use repoint_plant::margins::{FoundSigma, margins_as_found, margins_with_uncertainty};
    use repoint_plant::switch::{Bearer, DefinitionTolerance, Switch};
    let (at, found) = at_20c_as_designed();
    let none = DefinitionTolerance {
        gearhead_efficiency_abs: 0.0,
        hopper_mass: 0.0,
        rail_stiffness: 0.0,
    };
    let third = 1.0 / 3.0_f64.sqrt();
    let with_tolerance = |tol: DefinitionTolerance| {
        let mut sw = presets::case_study();
        sw.params.tolerance = tol;
        sw
    };
    let plain = margins_as_found(&with_tolerance(none), at, &found).expect("margins");
    let rebuilt = |f: &dyn Fn(&mut Bearer)| {
        let mut sw = with_tolerance(none);
        for b in &mut sw.bearers {
            f(b);
            *b = Bearer::new(
                b.position_m,
                b.motor.clone(),
                b.gearhead.clone(),
                b.linkage.clone(),
                b.cam.clone(),
            );
        }
        sw
    };
    let stiffer = {
        let mut p = with_tolerance(none).params;
        p.rail.youngs_modulus_pa *= 1.0 + 0.1 * third;
        Switch::new(p).expect("valid")
    };
    let cases = [
        (
            DefinitionTolerance {
                gearhead_efficiency_abs: 0.04,
                ..none
            },
            rebuilt(&|b| b.gearhead.efficiency += 0.04 * third),
        ),
        (
            DefinitionTolerance {
                hopper_mass: 0.2,
                ..none
            },
            rebuilt(&|b| b.cam.hopper_mass_kg *= 1.0 + 0.2 * third),
        ),
        (
            DefinitionTolerance {
                rail_stiffness: 0.1,
                ..none
            },
            stiffer,
        ),
    ];
    let load = FoundSigma {
        load_factor: 0.02,
        ..FoundSigma::default()
    };
    let estimated = margins_with_uncertainty(&with_tolerance(none), at, &found, &[load; 3]).expect("margins");
    for (tol, moved) in cases {
        let by = margins_as_found(&moved, at, &found).expect("margins");
        let alone =
            margins_with_uncertainty(&with_tolerance(tol), at, &found, &[FoundSigma::default(); 3]).expect("margins");
        let both = margins_with_uncertainty(&with_tolerance(tol), at, &found, &[load; 3]).expect("margins");
        let mut moved_some = false;
        for (((s, m), a), (b, e)) in plain.iter().zip(&by).zip(&alone).zip(both.iter().zip(&estimated)) {
            for (((p, m), a), (b, e)) in
                (s.bearers.iter().zip(&m.bearers).zip(&a.bearers)).zip(b.bearers.iter().zip(&e.bearers))
            {
                let expected = (m.min_margin_nm - p.min_margin_nm).abs();
                moved_some |= expected > 0.05;
                let sigma = a.sigma_nm.expect("σ");
                assert!(
                    (sigma - expected).abs() <= 0.05 * expected + 1e-6,
                    "{tol:?}, {} bearer {}: {sigma} against {expected}",
                    s.scenario.name,
                    p.bearer
                );
                let (sb, se) = (b.sigma_nm.expect("σ"), e.sigma_nm.expect("σ"));
                assert!(
                    (sb - sigma.hypot(se)).abs() <= 1e-9 * sb,
                    "{sb} against {sigma} and {se}"
                );
            }
        }
        assert!(moved_some, "{tol:?} moves some margin by over 0.05 N·m");
    }
}

#[test]
fn the_toe_is_held_by_every_seated_hopper_and_runs_straight_beyond() {
    use repoint_plant::margins::{Conditions, margins};
    use repoint_plant::switch::TOE_GAP_TOLERANCE_M;
    let sw = presets::case_study();
    let l = sw.params.rail.movable_length_m;
    // On the paper's assumption (a failed bearer holds nothing), bearer 1 alone
    // (at a = 4 m) holds the rail on its route there, y(a); the rail beyond is
    // unloaded, so straight: y(L) = y(a) (1 + 3 (L - a) / 2a) for a cantilever
    // loaded at a, 2.5 y(a) at L = 8 m, short of the route's tip throw.
    let a = sw.params.bearers[0].position_m;
    let y_a = sw.rail.reverse_offset_m(a);
    let expected = sw.params.rail.tip_throw_m - y_a * (1.0 + 1.5 * (l - a) / a);
    let (held, unheld) = sw.locked_toe_gaps_m(&[0], LockState::Reverse).expect("gap");
    assert!(
        (unheld - expected).abs() < 1e-9 * expected,
        "{unheld} m against {expected} m"
    );
    assert!(unheld > 0.03, "{unheld}");
    // But locked, the failed bearers' hoppers come down into their grooves (their
    // floors' load beats the rail's pull across), which carry the rail and locate
    // it: the toe is on its route in every scenario.
    assert!(held < 1e-9, "{held}");
    for working in [vec![0, 1, 2], vec![0, 1], vec![1], vec![2]] {
        for to in [LockState::Reverse, LockState::Normal] {
            let (held, _) = sw.locked_toe_gaps_m(&working, to).expect("gap");
            assert!(held < 1e-9, "{working:?} to {to:?}: {held}");
        }
    }
    let t = sim(&[0], 1e-3)
        .run_throw(LockState::Reverse, 4.0, |_| {})
        .checked()
        .expect("a throw");
    assert!(t.sets_route(), "{:?}", t.toe_gap_m);
    let m = margins(
        &sw,
        Conditions {
            supply_voltage_v: 110.0,
            winding_temperature_c: 20.0,
        },
    )
    .expect("margins");
    assert!(m.iter().all(|s| s.sets_route), "{m:?}");
    // A switch whose bearers stop short of the toe (at 3, 4 and 5 m of 8) cannot
    // set its route with all of them working: the rail runs straight past 5 m.
    let mut p = sw.params.clone();
    for (b, x) in p.bearers.iter_mut().zip([3.0, 4.0, 5.0]) {
        b.position_m = x;
    }
    let short = repoint_plant::Switch::new(p).expect("valid");
    let (gap, unheld) = short.locked_toe_gaps_m(&[0, 1, 2], LockState::Reverse).expect("gap");
    assert!(gap > TOE_GAP_TOLERANCE_M && (gap - unheld).abs() < 1e-12, "{gap}");
    let t = SwitchSim::new(short.clone(), &[0, 1, 2], 1e-3)
        .expect("sim")
        .run_throw(LockState::Reverse, 4.0, |_| {});
    let t = t.checked().expect("a throw");
    assert!(
        !t.sets_route() && (t.toe_gap_m.expect("locked") - gap).abs() < 1e-3,
        "{:?}",
        t.toe_gap_m
    );
    let m = margins(
        &short,
        Conditions {
            supply_voltage_v: 110.0,
            winding_temperature_c: 20.0,
        },
    )
    .expect("margins");
    assert!(!m[0].sets_route && m[0].toe_gap_m > TOE_GAP_TOLERANCE_M, "{:?}", m[0]);
    // Light hoppers and no fixings on a 0.3 m throw: the floors' load cannot pull
    // the rail across, the free hoppers hang on their paths and the toe stands
    // where the working hopper alone leaves it.
    let mut p = sw.params.clone();
    p.rail.tip_throw_m = 0.3;
    p.rail.fixing_mass_per_bearer_kg = 0.0;
    p.actuator.cam.hopper_mass_kg = 10.0;
    let light = repoint_plant::Switch::new(p).expect("valid");
    let (held, unheld) = light.locked_toe_gaps_m(&[0], LockState::Reverse).expect("gap");
    assert!(
        held > TOE_GAP_TOLERANCE_M && (held - unheld).abs() < 1e-12,
        "{held} against {unheld}"
    );
}

#[test]
fn a_snapshot_restores_the_same_trajectory() {
    let mut a = sim(&[0, 1, 2], 1e-3);
    a.command_throw(LockState::Reverse);
    for _ in 0..500 {
        a.step_with_voltages(&[Some(30.0), Some(30.0), Some(30.0)]);
    }
    let snap = a.snapshot();
    let mut b = sim(&[0, 1, 2], 1e-3);
    assert_eq!(b.restore(&snap).expect("restores"), vec![], "every part restored");
    for _ in 0..300 {
        a.step_with_voltages(&[Some(30.0), Some(30.0), Some(30.0)]);
        b.step_with_voltages(&[Some(30.0), Some(30.0), Some(30.0)]);
    }
    assert_eq!(a.bearers(), b.bearers());
}

#[test]
fn a_snapshot_restores_the_rails_ringing_too() {
    let mut params = presets::case_study().params;
    params.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
        modes: 3,
        damping_ratio: 0.02,
    });
    let sw = Switch::new(params).expect("valid");
    let drive = [Some(30.0), Some(30.0), Some(30.0)];
    let mut a = SwitchSim::new(sw.clone(), &[0, 1, 2], 1e-3).expect("valid");
    for _ in 0..700 {
        a.step_with_voltages(&drive);
    }
    // A fraction of a micrometre at 30 V: small, but state all the same.
    assert!(
        a.rail_ringing_m().1 > 1e-8,
        "the rail rings mid-throw: {:?}",
        a.rail_ringing_m()
    );
    // Through JSON, as a twin's checkpoint goes.
    let json = serde_json::to_string(&a.snapshot()).expect("serialises");
    let snap: repoint_plant::sim::SimSnapshot = serde_json::from_str(&json).expect("reads back");
    let mut b = SwitchSim::new(sw, &[0, 1, 2], 1e-3).expect("valid");
    assert_eq!(b.restore(&snap).expect("restores"), vec![]);
    assert_eq!(a.rail_ringing_m(), b.rail_ringing_m());
    // An older snapshot, without the modes: the rail restores still in them, and
    // the restore says so.
    let mut c = b.clone();
    let mut old = snap.clone();
    old.rail_modes = None;
    let left = c.restore(&old).expect("restores");
    assert_eq!(
        left.iter().map(|p| p.field).collect::<Vec<_>>(),
        ["snapshot.rail_modes"],
        "{left:?}"
    );
    assert_eq!(c.rail_ringing_m(), (0.0, 0.0));
    for _ in 0..300 {
        a.step_with_voltages(&drive);
        b.step_with_voltages(&drive);
        c.step_with_voltages(&drive);
    }
    assert_eq!(a.bearers(), b.bearers());
    assert_ne!(a.bearers(), c.bearers(), "the modes' state made no difference");
}

#[test]
fn a_snapshot_that_does_not_fit_is_refused_whole_or_its_misfits_named() {
    let dynamic = |modes| {
        let mut params = presets::case_study().params;
        params.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
            modes,
            damping_ratio: 0.02,
        });
        Switch::new(params).expect("valid")
    };
    let drive = [Some(30.0), Some(30.0), Some(30.0)];
    let mut three = SwitchSim::new(dynamic(3), &[0, 1, 2], 1e-3).expect("valid");
    for _ in 0..700 {
        three.step_with_voltages(&drive);
    }
    let snap = three.snapshot();

    // Another number of modes: the rail starts still, named; the rest restores.
    let mut two = SwitchSim::new(dynamic(2), &[0, 1, 2], 1e-3).expect("valid");
    let left = two.restore(&snap).expect("restores");
    assert_eq!(left.len(), 1, "{left:?}");
    assert_eq!(left[0].field, "snapshot.rail_modes");
    assert!(left[0].to_string().contains("3 modes"), "{}", left[0]);
    assert_eq!(two.rail_ringing_m(), (0.0, 0.0));
    assert_eq!(two.bearers(), three.bearers());

    // A switch without rail.dynamics drops the modal state, and says so; a
    // snapshot of another age without grease temperatures is named too.
    let mut still = sim(&[0, 1, 2], 1e-3);
    let mut older = snap.clone();
    older.grease_c.clear();
    let left = still.restore(&older).expect("restores");
    let fields: Vec<_> = left.iter().map(|p| p.field).collect();
    assert_eq!(fields, ["snapshot.grease_c", "snapshot.rail_modes"], "{left:?}");

    // Refused part-way: a working set the switch can have (taken first), then a
    // condition out of range. Nothing changes, the rail's ringing included.
    let mut bad = snap.clone();
    bad.working = vec![0, 2];
    bad.conditions[1].friction_factor = -1.0;
    let before = three.snapshot();
    let e = three.restore(&bad).expect_err("refused");
    assert!(e.field.starts_with("snapshot.bearers[1]"), "{e}");
    assert_eq!(three.snapshot(), before, "a refused snapshot changed the simulation");
    assert_eq!(three.supports().working, [0, 1, 2]);

    // Conditions of another count are named and set as a fresh simulation has
    // them, even over a simulation that had others.
    let mut worn = SwitchSim::new(dynamic(3), &[0, 1, 2], 1e-3).expect("valid");
    let mut c = *worn.condition(1);
    c.friction_factor = 2.0;
    worn.set_condition(1, c).expect("valid");
    let mut fewer = snap.clone();
    fewer.conditions.truncate(2);
    let left = worn.restore(&fewer).expect("restores");
    assert_eq!(
        left.iter().map(|p| p.field).collect::<Vec<_>>(),
        ["snapshot.conditions"]
    );
    assert_eq!(worn.condition(1).friction_factor, 1.0, "{:?}", worn.condition(1));
}

#[test]
fn margins_as_found_carry_the_extra_friction_exactly() {
    use repoint_plant::condition::Condition;
    use repoint_plant::margins::{AsFound, Conditions, margins, margins_as_found};
    let sw = presets::case_study();
    let at = Conditions {
        supply_voltage_v: 110.0,
        winding_temperature_c: 20.0,
    };
    let design = margins(&sw, at).expect("margins");
    let as_designed = AsFound {
        condition: Condition::default(),
        load_factor: 1.0,
        winding_temperature_c: 20.0,
    };
    assert_eq!(margins_as_found(&sw, at, &[as_designed; 3]).expect("margins"), design);

    // Friction x2 on bearer 2: the required torque grows by ΔB·ω_m everywhere, so the
    // minimum falls by at least ΔB·ω_m where it was and at most ΔB·ω_m,max.
    let mut worn = [as_designed; 3];
    worn[1].condition.friction_factor = 2.0;
    let found = margins_as_found(&sw, at, &worn).expect("margins");
    let b = &sw.bearers[1];
    let k = b.motor_per_cam();
    let delta_b =
        b.gearhead.viscous_damping_nm_s_per_rad + b.cam_side_friction_nm_s_per_rad() / (k * k * b.gearhead.efficiency);
    let tr = repoint_plant::control::Trajectory {
        from_rad: 0.0,
        to_rad: std::f64::consts::PI,
        start_s: 0.0,
        duration_s: sw.params.control.throw_time_s,
    };
    let speed_at = |theta: f64| {
        (0..=2000)
            .map(|i| tr.at(tr.duration_s * f64::from(i) / 2000.0))
            .min_by(|a, b| (a.0 - theta).abs().total_cmp(&(b.0 - theta).abs()))
            .map_or(0.0, |s| s.1 * k)
    };
    let peak_speed = 1.875 * std::f64::consts::PI / tr.duration_s * k; // minimum jerk: 15/8 of the mean
    let (d, f) = (&design[0].bearers[1], &found[0].bearers[1]);
    let fall = d.min_margin_nm - f.min_margin_nm;
    assert!(fall >= delta_b * speed_at(d.at_cam_angle_rad) * 0.99, "{d:?} {f:?}");
    assert!(fall <= delta_b * peak_speed * 1.01, "{d:?} {f:?}");
    // The other bearers are untouched.
    assert_eq!(design[0].bearers[0], found[0].bearers[0]);
}

#[test]
fn a_state_correction_moves_the_drivetrain_rigidly() {
    use repoint_plant::sim::StateCorrection;
    let mid_throw = || {
        let mut s = sim(&[0, 1, 2], 1e-3);
        s.command_throw(LockState::Reverse);
        for _ in 0..600 {
            s.step();
        }
        s
    };
    let mut s = mid_throw();
    let before = s.bearers()[1];
    s.correct(
        1,
        &StateCorrection {
            current_a: 0.5,
            motor_speed_rad_s: 2.0,
            cam_angle_rad: 0.01,
        },
    );
    let after = s.bearers()[1];
    let k = s.switch().bearers[1].motor_per_cam();
    assert!((after.motor.current_a - before.motor.current_a - 0.5).abs() < 1e-12);
    assert!((after.cam_angle_rad - before.cam_angle_rad - 0.01).abs() < 1e-12);
    assert!((after.cam_speed_rad_s - before.cam_speed_rad_s - 2.0 / k).abs() < 1e-12);
    // No spring state changes: shaft twist and its rate are kept.
    let twist = |b: &repoint_plant::BearerState| b.motor.angle_rad - b.gear.input_angle_rad;
    let twist_rate = |b: &repoint_plant::BearerState| b.motor.speed_rad_s - b.gear.input_speed_rad_s;
    assert!((twist(&after) - twist(&before)).abs() < 1e-12);
    assert!((twist_rate(&after) - twist_rate(&before)).abs() < 1e-12);
    // The other bearers are untouched.
    assert_eq!(s.bearers()[0], mid_throw().bearers()[0]);
}

#[test]
fn the_locked_rail_rests_in_the_failed_bearers_grooves_and_lifts_off_them() {
    // One of three working (the others failed and free): locked at either end the
    // rail is never below a failed bearer's groove and rests on at least one;
    // mid-stroke it is clear of them all, their push zero.
    for working in [vec![2], vec![0, 2], vec![1]] {
        let mut s = sim(&working, 1e-3);
        let failed: Vec<f64> = (0..3)
            .filter(|i| !working.contains(i))
            .map(|i| s.switch().bearers[i].position_m)
            .collect();
        let floors = |s: &SwitchSim| {
            let angles: Vec<f64> = working.iter().map(|&w| s.bearers()[w].cam_angle_rad).collect();
            s.switch().load_state(s.supports(), &angles).loads.groove_n
        };
        let mut cleared = false;
        for to in [LockState::Reverse, LockState::Normal] {
            let summary = s
                .run_throw(to, s.throw_timeout_s(), |s| {
                    let mid = (working.iter()).all(|&w| (s.bearers()[w].cam_angle_rad - 1.57).abs() < 0.3);
                    if mid {
                        assert!(floors(s).iter().all(|&g| g == 0.0), "{working:?}: {:?}", floors(s));
                        cleared = true;
                    }
                })
                .checked()
                .expect("a throw");
            assert!(summary.duration_s.is_some(), "{working:?} to {to:?}");
            let (v, _) = s.rail_shape_m(&failed);
            assert!(v.iter().all(|&y| y > -1e-9), "{working:?} {to:?}: {v:?} below a groove");
            let push = floors(&s);
            assert!(push.iter().any(|&g| g > 0.0), "{working:?} {to:?}: {push:?}");
        }
        assert!(cleared, "{working:?}: never mid-stroke");
    }
}

#[test]
fn a_bridge_opened_with_current_in_the_windings_books_their_half_l_i_squared() {
    // Mid-throw, the drives' bridges opened: the windings' ½ L I² leaves the
    // stored energy and is booked as spent in the bridge, so the step's books
    // close (without it they missed exactly that).
    let mut s = sim(&[0, 1, 2], 1e-3);
    s.command_throw(LockState::Reverse);
    for _ in 0..600 {
        s.step();
    }
    let half_li2: f64 = (s.bearers().iter().zip(&s.switch().bearers))
        .map(|(b, p)| 0.5 * p.motor.inductance_h * b.motor.current_a.powi(2))
        .sum();
    assert!(half_li2 > 1e-3, "{half_li2} J: no current to open on");
    let (l0, e0) = (*s.ledger(), s.stored_energy_j());
    s.step_with_voltages(&[None, None, None]);
    let l = *s.ledger();
    assert!(s.bearers().iter().all(|b| b.motor.current_a == 0.0));
    let booked = l.bridge_open_j - l0.bridge_open_j;
    assert!((booked - half_li2).abs() < 1e-12 * half_li2, "{booked} vs {half_li2}");
    let residual = (l.electrical_in_j - l0.electrical_in_j) + (l.disturbance_work_j - l0.disturbance_work_j)
        - (l.losses_j() - l0.losses_j())
        - (s.stored_energy_j() - e0);
    assert!(residual.abs() < 0.1 * half_li2, "{residual} J unbooked of {half_li2} J");
}
