//! A recorded simulation: per-step samples of each working bearer.

use repoint_plant::{LockState, SwitchSim, ThrowSummary};

/// One sample of one bearer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub time_s: f64,
    pub voltage_v: f64,
    pub current_a: f64,
    pub motor_speed_rad_s: f64,
    pub cam_angle_rad: f64,
    pub cam_torque_nm: f64,
    pub static_cam_torque_nm: f64,
}

/// Samples of every working bearer over a throw.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Bearer numbers, from 1.
    pub bearers: Vec<usize>,
    /// `samples[k][j]`: step `k`, working bearer `j`.
    pub samples: Vec<Vec<Sample>>,
    pub summary: ThrowSummary,
}

impl Trace {
    /// Run a throw of `sim` to `to`, recording every step.
    pub fn record(sim: &mut SwitchSim, to: LockState, timeout_s: f64) -> Trace {
        let working = sim.supports().working.clone();
        let mut samples = Vec::new();
        let t0 = sim.time_s();
        let summary = sim.run_throw(to, timeout_s, |s| {
            let row = working
                .iter()
                .map(|&w| {
                    let b = &s.bearers()[w];
                    let o = &s.outputs()[w];
                    Sample {
                        time_s: s.time_s() - t0,
                        voltage_v: b.voltage_v,
                        current_a: b.motor.current_a,
                        motor_speed_rad_s: b.motor.speed_rad_s,
                        cam_angle_rad: b.cam_angle_rad,
                        cam_torque_nm: o.cam_torque_nm,
                        static_cam_torque_nm: o.static_cam_torque_nm,
                    }
                })
                .collect();
            samples.push(row);
        });
        Trace {
            bearers: working.iter().map(|w| w + 1).collect(),
            samples,
            summary,
        }
    }

    /// The trace as a result: an error if its throw left the model's validity.
    pub fn checked(self) -> Result<Trace, repoint_plant::SimFailure> {
        match &self.summary.failure {
            Some(f) => Err(f.clone()),
            None => Ok(self),
        }
    }

    /// Largest value of `f` over the trace, per working bearer.
    pub fn peak(&self, f: impl Fn(&Sample) -> f64) -> Vec<f64> {
        (0..self.bearers.len())
            .map(|j| {
                self.samples
                    .iter()
                    .map(|row| f(&row[j]))
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect()
    }

    pub fn to_csv(&self) -> String {
        let mut s = String::from(
            "time_s,bearer,voltage_v,current_a,motor_speed_rad_s,cam_angle_rad,cam_torque_nm,static_cam_torque_nm\n",
        );
        for row in &self.samples {
            for (j, x) in row.iter().enumerate() {
                s.push_str(&format!(
                    // Time to the µs: a step may be as short as 10 µs.
                    "{:.6},{},{:.3},{:.4},{:.3},{:.5},{:.3},{:.3}\n",
                    x.time_s,
                    self.bearers[j],
                    x.voltage_v,
                    x.current_a,
                    x.motor_speed_rad_s,
                    x.cam_angle_rad,
                    x.cam_torque_nm,
                    x.static_cam_torque_nm
                ));
            }
        }
        s
    }
}
