//! The results of many varied throws in full precision (step lengths, working
//! subsets, back-driven failed bearers, the Y layout, conditions, rail modes, the
//! lab preset, given voltages), to compare two builds: a change meant to keep
//! results prints the same lines.
use repoint_plant::condition::{Condition, Obstruction};
use repoint_plant::rail::Layout;
use repoint_plant::rail_modes::RailDynamicsParams;
use repoint_plant::switch::FailedBearer;
use repoint_plant::{LockState, Switch, SwitchSim, presets};

fn report(name: &str, s: &mut SwitchSim) {
    for to in [LockState::Reverse, LockState::Normal] {
        let t = s.run_throw(to, s.throw_timeout_s(), |_| {});
        println!("{name} {to:?}: {t:?}");
    }
    println!("{name} ledger: {:?}", s.ledger());
    println!("{name} bearers: {:?}", s.bearers());
}

fn main() {
    let cs = presets::case_study();
    for dt in [1e-3, 4e-3, 1e-4, 2.5e-2] {
        let mut s = SwitchSim::new(cs.clone(), &[0, 1, 2], dt).expect("valid");
        report(&format!("case dt {dt}"), &mut s);
    }
    for working in [vec![0, 2], vec![1, 2], vec![2]] {
        let mut s = SwitchSim::new(cs.clone(), &working, 1e-3).expect("valid");
        report(&format!("case working {working:?}"), &mut s);
    }
    let mut p = cs.params.clone();
    p.failed_bearer = FailedBearer::BackDriven;
    let bd = Switch::new(p).expect("valid");
    let mut s = SwitchSim::new(bd, &[0, 1], 1e-3).expect("valid");
    report("back-driven", &mut s);
    let mut p = cs.params.clone();
    p.layout = Layout::Y;
    let y = Switch::new(p).expect("valid");
    let mut s = SwitchSim::new(y.clone(), &[0, 1, 2], 1e-3).expect("valid");
    report("Y", &mut s);
    let mut s = SwitchSim::new(y, &[1, 2], 1e-3).expect("valid");
    report("Y working [1,2]", &mut s);
    let mut s = SwitchSim::new(cs.clone(), &[0, 1, 2], 1e-3).expect("valid");
    s.set_condition(
        0,
        Condition {
            friction_factor: 2.0,
            extra_backlash_m: 1e-3,
            ..Condition::default()
        },
    )
    .expect("ok");
    s.set_condition(
        1,
        Condition {
            obstruction: Some(Obstruction {
                at_rad: 1.2,
                width_rad: 0.3,
                torque_nm: 150.0,
            }),
            torque_ripple_fraction: 0.05,
            ..Condition::default()
        },
    )
    .expect("ok");
    s.set_condition(
        2,
        Condition {
            rail_load_factor: 1.3,
            resistance_factor: 1.5,
            motor_constant_factor: 0.95,
            ..Condition::default()
        },
    )
    .expect("ok");
    s.set_ambient_temperature_c(-10.0);
    report("conditions", &mut s);
    for modes in [1, 3] {
        let mut p = cs.params.clone();
        p.rail.dynamics = Some(RailDynamicsParams {
            modes,
            damping_ratio: 0.02,
        });
        let d = Switch::new(p).expect("valid");
        let mut s = SwitchSim::new(d, &[0, 1, 2], 1e-3).expect("valid");
        report(&format!("modes {modes}"), &mut s);
    }
    let lab = presets::preset("lab-demonstrator").expect("valid");
    let w = lab.all_bearers();
    let mut s = SwitchSim::new(lab, &w, 1e-3).expect("valid");
    report("lab", &mut s);
    // Given voltages: a bang of 50 V on two bearers then open circuit.
    let mut s = SwitchSim::new(cs.clone(), &[0, 1, 2], 1e-3).expect("valid");
    for k in 0..600 {
        let v = if k < 300 { Some(50.0) } else { None };
        s.step_with_voltages(&[v, v, Some(-5.0)]);
    }
    println!("given: {:?} {:?} {:?}", s.bearers(), s.outputs(), s.ledger());
}
