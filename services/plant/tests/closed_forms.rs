//! Every submodel against a closed-form result.

use repoint_plant::cam::NORMAL_RAD;
use repoint_plant::rail::Cantilever;
use repoint_plant::sim::{BearerState, DrivetrainInputs, EnergyLedger, step_drivetrain};
use repoint_plant::{Direction, presets, profile};

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-12)
}

#[test]
fn cantilever_tip_load_and_self_weight_match_textbook() {
    let beam = Cantilever {
        ei_n_m2: 1.2756e7,
        length_m: 8.0,
    };
    let (ei, l) = (beam.ei_n_m2, beam.length_m);
    // Tip load: y(L) = P L³ / 3EI, slope P L² / 2EI.
    assert!(rel(beam.influence_m_per_n(l, l), l.powi(3) / (3.0 * ei)) < 1e-12);
    assert!(rel(beam.influence_slope_per_n(l, l), l * l / (2.0 * ei)) < 1e-12);
    // Load at a, deflection at the tip: a²(3L - a) / 6EI, and Maxwell reciprocity.
    let a = 3.0;
    assert!(rel(beam.influence_m_per_n(l, a), a * a * (3.0 * l - a) / (6.0 * ei)) < 1e-12);
    assert_eq!(beam.influence_m_per_n(2.0, 5.0), beam.influence_m_per_n(5.0, 2.0));
    // Uniform load: y(L) = q L⁴ / 8EI.
    let q = 1181.0;
    assert!(rel(beam.uniform_deflection_m(l, q), q * l.powi(4) / (8.0 * ei)) < 1e-12);
}

#[test]
fn propped_cantilever_carries_three_eighths_of_its_weight() {
    let mut params = presets::case_study().params;
    params.rail.fixing_mass_per_bearer_kg = 0.0;
    let sw = repoint_plant::Switch::new(params).expect("valid");
    let sup = sw.supports(&[2]).expect("bearer 3 exists");
    // The hopper lifted by v clear of the failed bearers' groove floors (at 4 m
    // and 6 m): the prop reaction of a uniformly loaded cantilever propped at its
    // free end is 3qL/8, of a point load W at a, W a² (3L - a) / 2L³ (the failed
    // bearers' hoppers ride on the rail and load it), and lifting the prop by v
    // adds 3EI v / L³.
    let v = 0.05;
    let loads = sup.loads(&[v], &[0.0]);
    assert!(loads.groove_n.iter().all(|&g| g == 0.0), "{:?}", loads.groove_n);
    let q = sw.rail.self_weight_n_per_m;
    let l = 8.0f64;
    let w = sw.bearers[0].cam.hopper_weight_n();
    let carried: f64 = [4.0f64, 6.0]
        .iter()
        .map(|a| w * a * a * (3.0 * l - a) / (2.0 * l.powi(3)))
        .sum();
    let k = 3.0 * sw.rail.vertical.ei_n_m2 / l.powi(3);
    let expect = 3.0 * q * l / 8.0 + carried + k * v;
    assert!(
        rel(loads.vertical_n[0], expect) < 1e-9,
        "{} against {expect}",
        loads.vertical_n[0]
    );
    // A back-driven failed bearer holds its hopper on its own cam.
    let mut back = sw.params.clone();
    back.failed_bearer = repoint_plant::switch::FailedBearer::BackDriven;
    let back = repoint_plant::Switch::new(back).expect("valid");
    let held = back.supports(&[2]).expect("bearer 3 exists").loads(&[0.0], &[0.0]);
    assert!(
        rel(held.vertical_n[0], 3.0 * q * l / 8.0) < 1e-9,
        "{}",
        held.vertical_n[0]
    );
    // The deflected shape passes through the imposed point and the anchor.
    let (y, _) = sw.rail.shape_at(&sup, &loads, 8.0);
    assert!((y - v).abs() < 1e-12);
    assert_eq!(sw.rail.shape_at(&sup, &loads, 0.0), (0.0, 0.0));
}

/// A switch of two bearers, at half the movable length and at its end, the
/// rail's weight alone (no fixings, no hopper mass), bearer 1 failed and free.
fn two_span_switch() -> repoint_plant::Switch {
    let mut p = presets::case_study().params;
    p.rail.fixing_mass_per_bearer_kg = 0.0;
    p.actuator.cam.hopper_mass_kg = 0.0;
    p.bearers.truncate(2);
    p.bearers[0].position_m = 4.0;
    p.bearers[1].position_m = 8.0;
    repoint_plant::Switch::new(p).expect("valid")
}

#[test]
fn the_locked_rail_rests_on_a_failed_bearers_groove_as_a_two_span_beam() {
    // Locked (the working hopper at its groove's height), the rail would sag
    // below the failed bearer's groove; the floor holds it there, so the rail is
    // a beam fixed at the anchor and propped at 4 m and 8 m. Clapeyron's three
    // moments for two spans s under q: M0 = -q s²/14, M1 = -3 q s²/28, so the end
    // prop carries 11 q s / 28, the middle one 8 q s / 7 (and the anchor 13 q s / 28).
    let sw = two_span_switch();
    let sup = sw.supports(&[1]).expect("supports");
    assert_eq!(sup.grooves, vec![0]);
    let (q, s) = (sw.rail.self_weight_n_per_m, 4.0);
    let locked = sup.loads(&[0.0], &[0.0]);
    assert!(rel(locked.vertical_n[0], 11.0 * q * s / 28.0) < 1e-9, "{locked:?}");
    assert!(rel(locked.groove_n[0], 8.0 * q * s / 7.0) < 1e-9, "{locked:?}");
    let (y, _) = sw.rail.shape_at(&sup, &locked, 4.0);
    assert!(y.abs() < 1e-12, "{y}");
    // Lifting the end prop lifts the rail off the floor where the propped
    // cantilever's sag at 4 m, q x² (6L² - 4Lx + x²) / 24EI, is taken up by the
    // tip's lift through x² (3L - x) / 2L³: there the floor's push is zero and the
    // load is the propped cantilever's, continuous.
    let (ei, l, x) = (sw.rail.vertical.ei_n_m2, 8.0f64, 4.0f64);
    let sag = |x: f64| -q * x * x * (6.0 * l * l - 4.0 * l * x + x * x) / (24.0 * ei);
    let shape = |x: f64| x * x * (3.0 * l - x) / (2.0 * l.powi(3));
    let lift_off = sag(l) - sag(x) / shape(x);
    let just = |dv: f64| sup.loads(&[lift_off + dv], &[0.0]);
    let (below, above) = (just(-1e-9), just(1e-9));
    assert!(
        below.groove_n[0] > 0.0 && above.groove_n[0] == 0.0,
        "{below:?} {above:?}"
    );
    let k = 3.0 * ei / l.powi(3);
    let propped = 3.0 * q * l / 8.0 + k * lift_off;
    for p in [&below, &above] {
        assert!(rel(p.vertical_n[0], propped) < 1e-5, "{} vs {propped}", p.vertical_n[0]);
    }
    // Between, the floor's push falls linearly to zero.
    let mid = just(-0.5 * lift_off);
    assert!(rel(mid.groove_n[0], 0.5 * locked.groove_n[0]) < 1e-9, "{mid:?}");
}

#[test]
fn a_back_driven_failed_bearers_hopper_is_lifted_by_the_working_cams() {
    // Bearer 3 alone (1 and 2 failed and back-driven, their hoppers on their own
    // cams), and 2 and 3 (1 failed). The working cams' quasi-static work from
    // normal to any angle is the rail's and their own hoppers' potential gained
    // plus the failed hoppers' lift `W r sin θ` (energy balance, trapezoids over
    // 4,001 angles), however many share it.
    let mut p = presets::case_study().params;
    p.failed_bearer = repoint_plant::switch::FailedBearer::BackDriven;
    let sw = repoint_plant::Switch::new(p).expect("valid");
    let angles = repoint_plant::quasi_static::stroke_angles(4_001);
    for (working, failed) in [(vec![2usize], vec![0usize, 1]), (vec![1, 2], vec![0])] {
        let sup = sw.supports(&working).expect("supports");
        let prof =
            repoint_plant::profile(&sw, &working, &angles, repoint_plant::Direction::NormalToReverse).expect("profile");
        let energy = |th: f64| {
            let lift: f64 = (failed.iter())
                .map(|&f| {
                    let cam = &sw.bearers[f].cam;
                    cam.hopper_weight_n() * cam.hopper_position_m(th.sin_cos()).0
                })
                .sum();
            sw.potential_energy_j(&sup, &sw.load_state(&sup, &vec![th; working.len()])) + lift
        };
        let mut work = 0.0;
        for k in 1..angles.len() {
            let t = |k: usize| prof.bearers.iter().map(|b| b.cam_torque_nm[k]).sum::<f64>();
            work += 0.5 * (t(k) + t(k - 1)) * (angles[k] - angles[k - 1]);
            if k % 1_000 == 0 {
                let gained = energy(angles[k]) - energy(angles[0]);
                assert!(
                    (work - gained).abs() < 1e-5 * gained.abs().max(10.0),
                    "{working:?} at {:.3} rad: work {work} J, energy gained {gained} J",
                    angles[k]
                );
            }
        }
    }
}

#[test]
fn the_rail_potential_is_continuous_and_its_gradient_the_torque_across_a_touch_down() {
    // One of three working: the rail comes down on the failed bearers' floors near
    // the ends. Its potential and cam torque are continuous through it, and the
    // torque is still the potential's gradient on either side.
    let sw = presets::case_study();
    let sup = sw.supports(&[2]).expect("supports");
    let at = |th: f64| {
        let st = sw.load_state(&sup, &[th]);
        (
            sw.potential_energy_j(&sup, &st),
            st.cam_torque_nm[0],
            st.vertical.engaged,
        )
    };
    // The angle at which the rail first touches a floor, by bisection.
    let (mut lo, mut hi) = (0.0, 1.0);
    assert_ne!(at(lo).2, 0, "the locked rail rests on a floor");
    assert_eq!(at(hi).2, 0, "mid-stroke it is clear of them");
    for _ in 0..60 {
        let m = 0.5 * (lo + hi);
        if at(m).2 == 0 { hi = m } else { lo = m }
    }
    let (e_lo, t_lo, _) = at(lo);
    let (e_hi, t_hi, _) = at(hi);
    assert!((e_lo - e_hi).abs() < 1e-9, "{e_lo} vs {e_hi}");
    assert!((t_lo - t_hi).abs() < 1e-6 * t_hi.abs(), "{t_lo} vs {t_hi}");
    let eps = 1e-6;
    for th in [0.02, 0.5 * lo, lo + 0.05, 1.5] {
        let du = (at(th + eps).0 - at(th - eps).0) / (2.0 * eps);
        let t = at(th).1;
        assert!((du - t).abs() < 1e-4 * t.abs().max(1.0), "at {th}: {du} vs {t}");
    }
}

#[test]
fn quasi_static_torque_matches_hand_formula_for_one_bearer() {
    let sw = presets::case_study();
    // Clear of the failed bearers' groove floors (at the ends the rail rests on
    // them: the two-span test).
    let p = profile(&sw, &[2], &[0.6, 1.5, 2.5], Direction::NormalToReverse).expect("profile");
    let b = &sw.bearers[2];
    let r = b.cam.cam_radius_m;
    let (ev, el) = (sw.rail.vertical.ei_n_m2, sw.rail.lateral.ei_n_m2);
    let (kv, kh) = (3.0 * ev / 512.0, 3.0 * el / 512.0);
    let q = sw.rail.self_weight_n_per_m;
    // Weight carried: 3qL/8 plus each fixing's propped-cantilever share a²(3L-a)/2L³,
    // and so the failed bearers' hoppers at 4 m and 6 m, which ride on the rail.
    let share = |a: f64| a * a * (24.0 - a) / 1024.0;
    let w = 3.0 * q
        + sw.rail.fixing_weight_n * [4.0f64, 6.0, 8.0].iter().map(|&a| share(a)).sum::<f64>()
        + sw.bearers[0].cam.hopper_weight_n() * (share(4.0) + share(6.0));
    for (k, &th) in p.cam_angle_rad.iter().enumerate() {
        let pv = kv * r * th.sin() + w;
        let ph = kh * r * (1.0 - th.cos());
        let t = r * ((pv + b.cam.hopper_weight_n()) * th.cos() + ph * th.sin());
        let got = &p.bearers[0];
        assert!(rel(got.p_v_n[k], pv) < 1e-9, "P_v at {th}");
        assert!((got.p_h_n[k] - ph).abs() < 1e-6, "P_h at {th}");
        assert!((got.cam_torque_nm[k] - t).abs() < 1e-6, "T at {th}");
    }
}

/// Run one drivetrain for `seconds` against a constant cam load at voltage `v`.
fn run_drivetrain(v: f64, load_nm: f64, seconds: f64, start_angle: f64) -> BearerState {
    let sw = presets::case_study();
    let b = &sw.bearers[2];
    let mut s = BearerState {
        cam_angle_rad: start_angle,
        ..Default::default()
    };
    s.gear.input_angle_rad = start_angle / b.cam_per_motor();
    s.motor.angle_rad = s.gear.input_angle_rad;
    s.motor.temperature_c = 20.0;
    s.gear.temperature_c = 20.0;
    let mut ledger = EnergyLedger::default();
    let inputs = DrivetrainInputs {
        voltage_v: Some(v),
        load_nm,
        ..Default::default()
    };
    for _ in 0..(seconds / 1e-3) as usize {
        step_drivetrain(b, &mut s, &inputs, 1e-3, 20.0, &mut ledger);
    }
    s
}

#[test]
fn motor_reaches_closed_form_steady_speed() {
    let sw = presets::case_study();
    let b = &sw.bearers[2];
    let (m, g) = (&b.motor, &b.gearhead);
    let (v, load) = (30.0, 200.0);
    let s = run_drivetrain(v, load, 0.8, 0.2);
    // Whole chain in steady state: V = R i + K_v ω, K_t i = (B_m + B_g) ω + e k (T_L + B_c k ω).
    let k = b.cam_per_motor();
    let r = m.resistance_ohm(s.motor.temperature_c);
    let e = 1.0 / g.efficiency;
    let bc = b.cam_side_friction_nm_s_per_rad();
    let omega = (m.torque_constant_nm_per_a * v / r - e * k * load)
        / (m.torque_constant_nm_per_a * m.back_emf_v_s_per_rad / r
            + m.viscous_friction_nm_s_per_rad
            + g.viscous_damping_nm_s_per_rad
            + e * k * k * bc);
    assert!(
        rel(s.motor.speed_rad_s, omega) < 1e-3,
        "{} vs {omega}",
        s.motor.speed_rad_s
    );
    // And the motor module's own closed form, with the load it sees at its shaft.
    let shaft_load = e * k * (load + bc * k * omega) + g.viscous_damping_nm_s_per_rad * omega;
    let motor_only = m.steady_speed_rad_s(v, shaft_load, s.motor.temperature_c);
    assert!(rel(s.motor.speed_rad_s, motor_only) < 1e-3);
}

#[test]
fn stalled_motor_draws_closed_form_current_and_less_when_hot() {
    // Driven backwards into the normal end stop: the rotor stalls, so I = V / R(τ).
    let s = run_drivetrain(-12.0, 0.0, 2.0, NORMAL_RAD);
    let sw = presets::case_study();
    let m = &sw.bearers[2].motor;
    assert!(s.motor.speed_rad_s.abs() < 1e-3, "{s:?}");
    let expect = m.stall_current_a(-12.0, s.motor.temperature_c);
    assert!(
        rel(s.motor.current_a, expect) < 1e-3,
        "{} vs {expect}",
        s.motor.current_a
    );
    // Copper at +50 K: resistance up by α·50, stall current and torque down.
    let hot = m.stall_current_a(12.0, 70.0);
    let cold = m.stall_current_a(12.0, 20.0);
    assert!(rel(cold / hot, 1.0 + 0.00393 * 50.0) < 1e-12);
}

#[test]
fn motor_temperature_follows_first_order_closed_form() {
    let sw = presets::case_study();
    let m = &sw.bearers[2].motor;
    // Constant current I with R fixed (α = 0): τ(t) = amb + I²R/K_h (1 - exp(-t K_h / C)).
    let mut m0 = m.clone();
    m0.resistance_alpha_per_k = 0.0;
    let (i, dt) = (20.0, 0.1);
    let mut t = 20.0;
    for _ in 0..(600.0 / dt) as usize {
        t += dt * m0.temperature_rate_k_s(i, t, 20.0);
    }
    let rise = i * i * m0.resistance_ohm_20c / m0.heat_dissipation_w_per_k;
    let expect = 20.0 + rise * (1.0 - (-600.0 * m0.heat_dissipation_w_per_k / m0.heat_capacity_j_per_k).exp());
    assert!((t - expect).abs() < 0.01 * rise, "{t} vs {expect}");
}

#[test]
fn cam_torque_is_the_gradient_of_rail_potential_by_virtual_work() {
    for layout in [repoint_plant::Layout::Offset, repoint_plant::Layout::Y] {
        let mut p = presets::case_study().params;
        p.layout = layout;
        let sw = repoint_plant::Switch::new(p).expect("valid");
        let sup = sw.supports(&[0, 1, 2]).expect("supports");
        let angles = [0.3, 1.1, 2.4];
        let st = sw.load_state(&sup, &angles);
        let stiffness = sw.stiffness_matrix(&sup, &st);
        let eps = 1e-6;
        for j in 0..3 {
            let mut up = angles;
            let mut dn = angles;
            up[j] += eps;
            dn[j] -= eps;
            let (su, sd) = (sw.load_state(&sup, &up), sw.load_state(&sup, &dn));
            let du = (sw.potential_energy_j(&sup, &su) - sw.potential_energy_j(&sup, &sd)) / (2.0 * eps);
            assert!(
                (du - st.cam_torque_nm[j]).abs() < 1e-4 * st.cam_torque_nm[j].abs().max(1.0),
                "{layout:?} T{j}"
            );
            for i in 0..3 {
                let dk = (su.cam_torque_nm[i] - sd.cam_torque_nm[i]) / (2.0 * eps);
                let k = stiffness[i * 3 + j];
                assert!(
                    (dk - k).abs() < 1e-3 * k.abs().max(1.0),
                    "{layout:?} K{i}{j}: {dk} vs {k}"
                );
            }
        }
    }
}

#[test]
fn backlash_contact_is_continuous_and_never_pulls() {
    let l = &presets::case_study().bearers[0].linkage;
    let half = 0.5 * l.backlash_m;
    assert_eq!(l.contact_force_n(0.0, 1.0), 0.0);
    assert_eq!(l.contact_force_n(half, 0.0), 0.0);
    assert!(l.contact_force_n(half + 1e-9, 0.0) < 1.0); // continuous at first contact
    assert!(l.contact_force_n(half + 1e-5, 0.0) > 0.0);
    assert!(l.contact_force_n(-half - 1e-5, 0.0) < 0.0);
    // Separating fast: the damper would pull; the contact force stays at zero.
    assert_eq!(l.contact_force_n(half + 1e-6, -10.0), 0.0);
    assert_eq!(l.contact_force_n(-half - 1e-6, 10.0), 0.0);
}

#[test]
fn a_switch_at_rest_cools_as_stepping_it_would_in_one_closed_form_step() {
    use repoint_plant::SwitchSim;
    let sw = presets::preset("case-study-mainline").expect("preset").clone();
    let mut stepped = SwitchSim::new(sw.clone(), &sw.all_bearers(), 1e-3).expect("sim");
    // Settle at the normal stop with the drives open, then warm the windings.
    let open = vec![None; sw.bearers.len()];
    for _ in 0..2000 {
        stepped.step_with_voltages(&open);
    }
    assert!(stepped.at_rest(1e-3, 1e-3), "{:?}", stepped.bearers()[0]);
    let mut snap = stepped.snapshot();
    for b in &mut snap.bearers {
        b.motor.temperature_c += 30.0;
        b.gear.temperature_c += 10.0;
    }
    assert_eq!(stepped.restore(&snap).expect("restore"), vec![]);
    let mut rested = SwitchSim::new(sw.clone(), &sw.all_bearers(), 1e-3).expect("sim");
    assert_eq!(rested.restore(&snap).expect("restore"), vec![]);
    let seconds = 600.0;
    for _ in 0..(seconds * 1e3) as usize {
        stepped.step_with_voltages(&open);
    }
    rested.rest(seconds);
    for (a, b) in stepped.bearers().iter().zip(rested.bearers()) {
        // Euler's (1 − h/τ)^n against exp(−t/τ): equal to O(h/τ) of the change.
        assert!(
            (a.motor.temperature_c - b.motor.temperature_c).abs() < 1e-3,
            "{a:?} {b:?}"
        );
        assert!((a.gear.temperature_c - b.gear.temperature_c).abs() < 1e-3);
        assert!((a.cam_angle_rad - b.cam_angle_rad).abs() < 1e-9, "nothing moved");
    }
    assert!((stepped.time_s() - rested.time_s()).abs() < 1e-6);
    let cooled = snap.bearers[0].motor.temperature_c - rested.bearers()[0].motor.temperature_c;
    assert!(cooled > 1.0, "cooled {cooled} K in 10 min");
}

#[test]
fn a_drivetrain_held_still_keeps_its_angles_and_is_at_rest() {
    use repoint_plant::SwitchSim;
    use repoint_plant::sim::StateCorrection;
    let sw = presets::case_study();
    let mut sim = SwitchSim::new(sw.clone(), &sw.all_bearers(), 1e-3).expect("sim");
    let open = vec![None; sw.bearers.len()];
    for _ in 0..2000 {
        sim.step_with_voltages(&open);
    }
    assert!(sim.at_rest(1e-3, 1e-3));
    // A measurement puts the cam 10 mrad off the model's own rest: the rail's
    // load then drives it, and the regularised friction cannot hold it.
    let c = StateCorrection {
        cam_angle_rad: 0.01,
        ..StateCorrection::default()
    };
    sim.correct(0, &c);
    for _ in 0..20 {
        sim.step_with_voltages(&open);
    }
    assert!(!sim.at_rest(1e-3, 1e-3), "{:?}", sim.bearers()[0]);
    let before = sim.bearers().to_vec();
    sim.hold();
    assert!(sim.at_rest(1e-3, 1e-3));
    for (a, b) in before.iter().zip(sim.bearers()) {
        assert_eq!(a.cam_angle_rad, b.cam_angle_rad);
        assert_eq!(a.motor.angle_rad, b.motor.angle_rad);
        assert_eq!(a.gear.input_angle_rad, b.gear.input_angle_rad);
        assert_eq!(
            (b.motor.speed_rad_s, b.gear.input_speed_rad_s, b.cam_speed_rad_s),
            (0.0, 0.0, 0.0)
        );
        assert_eq!(b.motor.current_a, 0.0);
    }
}

/// The rail's bending modes (`rail.dynamics`) against the textbook cantilever:
/// `ω_k = (β_k L)² √(EI / μL⁴)` with `β L` = 1.8751, 4.6941 free at the tip and
/// 3.9266 pinned there; and the reduced model's condensed stiffness is the
/// quasi-static model's support stiffness.
#[test]
fn rail_modes_match_the_cantilevers_frequencies_and_the_static_stiffness() {
    use repoint_plant::rail_modes::plane_modes;
    let (ei, mu, l): (f64, f64, f64) = (1.2756e7, 120.42, 8.0);
    let scale = (ei / mu).sqrt() / (l * l);
    let free = plane_modes(ei, mu, l, &[], &[], &[], 2).expect("modes");
    assert!(
        rel(free.omega_rad_s[0], 1.8751f64.powi(2) * scale) < 1e-4,
        "{:?}",
        free.omega_rad_s
    );
    assert!(
        rel(free.omega_rad_s[1], 4.6941f64.powi(2) * scale) < 1e-3,
        "{:?}",
        free.omega_rad_s
    );
    let propped = plane_modes(ei, mu, l, &[], &[l], &[0.08], 1).expect("modes");
    assert!(
        rel(propped.omega_rad_s[0], 3.9266f64.powi(2) * scale) < 1e-4,
        "{:?}",
        propped.omega_rad_s
    );
    // Statically the reduced rail is the quasi-static one.
    let mut p = presets::case_study().params;
    p.rail.dynamics = Some(repoint_plant::rail_modes::RailDynamicsParams {
        modes: 3,
        damping_ratio: 0.02,
    });
    let sw = repoint_plant::Switch::new(p).expect("valid");
    let sup = sw.supports(&[0, 1, 2]).expect("supports");
    let modes = sw.rail_modes(&[0, 1, 2]).expect("modes").expect("asked for");
    for i in 0..3 {
        for j in 0..3 {
            let (kv, kh) = (
                modes.vertical.k_condensed[i * 3 + j],
                modes.lateral.k_condensed[i * 3 + j],
            );
            assert!(
                (kv - sup.k_vertical(i, j)).abs() < 1e-7 * sup.k_vertical(0, 0).abs(),
                "{kv} {}",
                sup.k_vertical(i, j)
            );
            assert!(
                (kh - sup.k_lateral(i, j)).abs() < 1e-7 * sup.k_lateral(0, 0).abs(),
                "{kh} {}",
                sup.k_lateral(i, j)
            );
        }
    }
}

#[test]
fn the_floors_that_touch_are_the_one_consistent_set_whatever_the_start() {
    // Five bearers, several failed and free: at angles near both ends (where
    // floors touch) and across the stroke, the settled floors are consistent (no
    // floor pulls, the rail is nowhere below a floor, a floor that pushes has the
    // rail on it), they are the only consistent set of the 2^n (brute force), and
    // settling from any other set finds them.
    let mut p = presets::case_study().params;
    p.bearers = [2.0, 3.5, 5.0, 6.5, 8.0]
        .iter()
        .map(|&x| repoint_plant::switch::BearerSpec {
            position_m: x,
            cam_radius_m: None,
        })
        .collect();
    let sw = repoint_plant::Switch::new(p).expect("valid");
    let mut checked = 0;
    for working in [vec![4], vec![2, 4], vec![0, 4], vec![1, 3], vec![3]] {
        let sup = sw.supports(&working).expect("supports");
        let ng = sup.grooves.len();
        for base in [0.0, 0.01, 0.04, 0.1, 0.3, 1.5, 2.9, 3.1, std::f64::consts::PI] {
            let angles: Vec<f64> = (0..working.len()).map(|j| base + 0.003 * j as f64).collect();
            let st = sw.load_state(&sup, &angles);
            assert!(st.floors_settled);
            let heights: Vec<f64> = (working.iter().zip(&angles))
                .map(|(&w, a)| sw.bearers[w].cam.hopper_position_m(a.sin_cos()).0)
                .collect();
            let laterals = vec![0.0; working.len()];
            let consistent = |loads: &repoint_plant::rail::RailLoads| {
                sup.groove_x_m.iter().enumerate().all(|(g, &x)| {
                    let (v, _) = sw.rail.shape_at(&sup, loads, x);
                    let push = loads.groove_n[g];
                    v >= -1e-9 && push >= -1e-5 && (push <= 1e-5 || v.abs() < 1e-9)
                })
            };
            let mut settled = repoint_plant::rail::RailLoads::default();
            sup.loads_into(&st.vertical, &heights, &laterals, &mut settled);
            assert!(consistent(&settled), "{working:?} at {base}: {settled:?}");
            let mut feasible = Vec::new();
            for mask in 0..(1u32 << ng) {
                let vs = sup.vertical_support(mask);
                let mut loads = repoint_plant::rail::RailLoads::default();
                sup.loads_into(&vs, &heights, &laterals, &mut loads);
                if consistent(&loads) {
                    feasible.push((mask, loads));
                }
                let mut warm = sup.vertical_support(mask);
                assert!(sup.settle(&heights, &mut warm));
                assert_eq!(warm.engaged, st.vertical.engaged, "{working:?} at {base} from {mask:b}");
            }
            assert!(!feasible.is_empty());
            // Only the settled set, or sets that differ by a floor touching with no
            // push (the same loads).
            for (mask, loads) in &feasible {
                for (a, b) in loads.vertical_n.iter().zip(&settled.vertical_n) {
                    assert!(
                        (a - b).abs() < 1e-6 * b.abs().max(1.0),
                        "{working:?} at {base}: {mask:b}"
                    );
                }
            }
            checked += usize::from(st.vertical.engaged != 0);
        }
    }
    assert!(checked >= 10, "only {checked} states with a floor touching");
}

#[test]
fn a_free_hopper_seats_where_its_load_beats_the_rails_pull_all_the_way_down() {
    use repoint_plant::switch::seats_free_hopper;
    // The rail's pull along the path, `k (δ − r ε²/2) ε`, at its largest over ε
    // (searched on a fine grid) is the threshold the closed form gives.
    let (k, gap, r) = (4.0e5, 0.01, 0.08);
    let largest = (1..200_000)
        .map(|i| {
            let e = f64::from(i) * 1e-5;
            k * (gap - 0.5 * r * e * e) * e
        })
        .fold(0.0f64, f64::max);
    assert!(seats_free_hopper(1.0001 * largest, k, gap, r));
    assert!(!seats_free_hopper(0.9999 * largest, k, gap, r));
    // On its groove already, any load seats it.
    assert!(seats_free_hopper(1e-9, k, 0.0, r));
}
