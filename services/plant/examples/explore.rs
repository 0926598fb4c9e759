use repoint_plant::{LockState, SwitchSim, presets, quasi_static};
fn main() {
    let sw = presets::case_study();
    let args: Vec<String> = std::env::args().collect();
    let working: Vec<usize> = args
        .get(1)
        .map(|s| s.split(',').map(|x| x.parse::<usize>().unwrap() - 1).collect())
        .unwrap_or(vec![0, 1, 2]);
    let dt: f64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(1e-3);
    let prof = quasi_static::profile(
        &sw,
        &working,
        &quasi_static::stroke_angles(181),
        quasi_static::Direction::NormalToReverse,
    )
    .unwrap();
    for b in &prof.bearers {
        println!("qs bearer {} peaks {:?}", b.bearer, b.peaks);
    }
    let mut sim = SwitchSim::new(sw, &working, dt).unwrap();
    let e0 = sim.stored_energy_j();
    let mut k = 0usize;
    let mut peak_i = 0.0f64;
    let mut peak_t = 0.0f64;
    let every = (0.1 / dt) as usize;
    let s = sim.run_throw(LockState::Reverse, 5.0, |s| {
        k += 1;
        for (i, b) in s.bearers().iter().enumerate() {
            peak_i = peak_i.max(b.motor.current_a.abs());
            if s.is_powered(i) && s.outputs()[i].cam_torque_nm > peak_t {
                peak_t = s.outputs()[i].cam_torque_nm;
                println!(
                    "  newpeak t={:.4} T={:.1} Ts={:.1} th={:.4}",
                    s.time_s(),
                    peak_t,
                    s.outputs()[i].static_cam_torque_nm,
                    b.cam_angle_rad
                );
            }
        }
        if k % every == 0 {
            let b = &s.bearers()[working[0]];
            let o = &s.outputs()[working[0]];
            println!(
                "t={:.2} V={:.1} i={:.2} wm={:.1} th={:.3} T={:.1} Ts={:.1} F={:.0} Tm={:.2}",
                s.time_s(),
                b.voltage_v,
                b.motor.current_a,
                b.motor.speed_rad_s,
                b.cam_angle_rad,
                o.cam_torque_nm,
                o.static_cam_torque_nm,
                o.contact_force_n,
                b.motor.temperature_c
            );
        }
    });
    println!("{s:?} peak_i={peak_i:.2} peak_cam_torque={peak_t:.1}");
    let l = sim.ledger();
    let e1 = sim.stored_energy_j();
    println!(
        "{l:?}\n stored {e0:.2} -> {e1:.2}; residual {:.3} J of {:.1} J",
        l.electrical_in_j - l.losses_j() - (e1 - e0),
        l.electrical_in_j
    );
}
