//! N case-study throws at 1 ms in a bare loop, for counting instructions
//! (`valgrind --tool=callgrind target/release/examples/perf_throws 5`: a throw is
//! the count for 5 less the count for 1, over 4) and for timing builds against
//! each other; it prints the last throw's energy, time and peaks.
use repoint_plant::{LockState, SwitchSim, presets};
fn main() {
    let n: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(5);
    let sw = presets::case_study();
    let base = SwitchSim::new(sw, &[0, 1, 2], 1e-3).expect("valid");
    let mut e = 0.0;
    let mut d = 0.0;
    let mut pk = Vec::new();
    let mut br = Vec::new();
    for _ in 0..n {
        let mut s = base.clone();
        let t = s.run_throw(LockState::Reverse, 4.0, |_| {});
        e = s.ledger().electrical_in_j;
        d = t.duration_s.unwrap_or(f64::NAN);
        pk = t.peak_cam_torque_nm.clone();
        br = t.peak_braking_torque_nm.clone();
    }
    println!("E {e:.9} dur {d:.6} peak {pk:?} brake {br:?}");
}
