//! Drive and throw control.
//!
//! Each powered bearer has its own drive (a four-quadrant bridge on the DC supply,
//! with a current limit) and its own cascade, all following one trajectory:
//!
//! - trajectory: a quintic (minimum-jerk) move of the cam from one end to the
//!   other in the target time, zero speed and acceleration at both ends;
//! - position loop (P) on the cam angle, plus the trajectory's speed as feedforward;
//! - speed loop (PI with anti-windup) on the motor speed, plus a torque
//!   feedforward: the quasi-static cam torque this bearer carries with the
//!   current working set and the trajectory's inertia torque, through the gearhead;
//! - current loop (PI tuned by pole-zero cancellation, `K_p = L ω_c`, `K_i = R ω_c`)
//!   with back-emf feedforward, its output clamped to the supply.
//!
//! Load sharing comes from the feedforward: each working bearer is asked for the
//! torque its own hopper needs given which bearers work, so the feedback loops only
//! correct model error and do not fight each other through the rail.

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, Unit, non_negative, plausible};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveParams {
    /// DC supply at the drive, V (UK point machines: 110 V, NR/L3/SIG/11303).
    pub supply_voltage_v: f64,
    /// Drive current limit, A.
    pub current_limit_a: f64,
    /// The drive's current sensor gain tolerance, relative (±). Nothing the drive
    /// measures separates it from the winding resistance, so a twin's calibrated
    /// resistance (and rail-load factor) carries it in its uncertainty.
    #[serde(default)]
    pub current_sensor_gain_tolerance: f64,
    /// Period of the drive's digital cascade, s. Assumed 1 ms (a 1 kHz loop, the
    /// rate the telemetry is sampled at) where a switch file does not give it. The
    /// cascade runs at this period whatever step the simulation is asked for:
    /// a longer step is cut into sub-steps, so the loops' discrete stability is
    /// the drive's, not the caller's.
    #[serde(default = "default_control_period_s")]
    pub control_period_s: f64,
}

fn default_control_period_s() -> f64 {
    1e-3
}

impl DriveParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        plausible("supply_voltage_v", self.supply_voltage_v, 1.0, 1000.0, Unit::Volt)?;
        plausible("current_limit_a", self.current_limit_a, 0.01, 2000.0, Unit::Ampere)?;
        plausible("control_period_s", self.control_period_s, 1e-5, 0.01, Unit::Second)?;
        plausible(
            "current_sensor_gain_tolerance",
            self.current_sensor_gain_tolerance,
            0.0,
            0.5,
            Unit::Fraction,
        )?;
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlParams {
    /// Target throw time (trajectory duration), s.
    pub throw_time_s: f64,
    /// Cam position loop gain, 1/s.
    pub position_gain_per_s: f64,
    /// Motor speed loop proportional gain, A·s/rad.
    pub speed_kp_a_s_per_rad: f64,
    /// Motor speed loop integral gain, A/rad.
    pub speed_ki_a_per_rad: f64,
    /// Current loop bandwidth, rad/s.
    pub current_bandwidth_rad_s: f64,
    /// Use the model's quasi-static torque as feedforward.
    pub torque_feedforward: bool,
    /// Time after the trajectory ends that the drive holds before going idle, s.
    pub settle_time_s: f64,
    /// Time over which the torque feedforward rises at the start of a throw (so the
    /// backlash is taken up at low torque instead of slammed shut) and falls at its
    /// end (so the rail settles into its grooves instead of being held off them), s.
    pub takeup_time_s: f64,
}

impl ControlParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        plausible("throw_time_s", self.throw_time_s, 0.1, 60.0, Unit::Second)?;
        plausible(
            "position_gain_per_s",
            self.position_gain_per_s,
            0.0,
            1000.0,
            Unit::Other,
        )?;
        plausible(
            "speed_kp_a_s_per_rad",
            self.speed_kp_a_s_per_rad,
            0.0,
            1000.0,
            Unit::Other,
        )?;
        plausible("speed_ki_a_per_rad", self.speed_ki_a_per_rad, 0.0, 1e5, Unit::Other)?;
        plausible(
            "current_bandwidth_rad_s",
            self.current_bandwidth_rad_s,
            1.0,
            1e5,
            Unit::Other,
        )?;
        plausible("settle_time_s", self.settle_time_s, 0.0, 10.0, Unit::Second)?;
        non_negative("takeup_time_s", self.takeup_time_s)?;
        if self.takeup_time_s > 0.5 * self.throw_time_s {
            return Err(ParamError::new(
                "takeup_time_s",
                format!(
                    "must be at most half of throw_time_s ({} s), {} s, got {} s{}",
                    self.throw_time_s,
                    0.5 * self.throw_time_s,
                    self.takeup_time_s,
                    if self.takeup_time_s > 10.0 && self.takeup_time_s * 1e-3 <= 0.5 * self.throw_time_s {
                        format!(
                            "; did you mean {} s? {} looks like milliseconds",
                            self.takeup_time_s * 1e-3,
                            self.takeup_time_s
                        )
                    } else {
                        String::new()
                    }
                ),
            ));
        }
        Ok(())
    }
}

/// A minimum-jerk move of the cam between two angles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    pub from_rad: f64,
    pub to_rad: f64,
    pub start_s: f64,
    pub duration_s: f64,
}

impl Trajectory {
    /// Angle, speed and acceleration at `t_s`.
    pub fn at(&self, t_s: f64) -> (f64, f64, f64) {
        let d = self.to_rad - self.from_rad;
        let tau = ((t_s - self.start_s) / self.duration_s).clamp(0.0, 1.0);
        let (t2, t3) = (tau * tau, tau * tau * tau);
        let s = t3 * (10.0 - 15.0 * tau + 6.0 * t2);
        let ds = 30.0 * t2 * (1.0 - tau) * (1.0 - tau);
        let dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau);
        let (ds, dds) = if tau <= 0.0 || tau >= 1.0 {
            (0.0, 0.0)
        } else {
            (ds, dds)
        };
        (
            self.from_rad + d * s,
            d * ds / self.duration_s,
            d * dds / (self.duration_s * self.duration_s),
        )
    }

    /// Envelope of the torque feedforward: a smooth rise over the first `takeup_s`
    /// (the backlash closes at low torque) and a smooth fall over the last (the
    /// grooves, not the motor, take the rail's load as it drops in).
    pub fn takeup(&self, t_s: f64, takeup_s: f64) -> f64 {
        if takeup_s <= 0.0 {
            return 1.0;
        }
        let smooth = |x: f64| {
            let x = x.clamp(0.0, 1.0);
            x * x * (3.0 - 2.0 * x)
        };
        smooth((t_s - self.start_s) / takeup_s) * smooth((self.end_s() - t_s) / takeup_s)
    }

    /// The largest speed on the way, at mid-throw: `15/8` of the mean (minimum
    /// jerk), rad/s.
    pub fn peak_speed_rad_s(&self) -> f64 {
        1.875 * (self.to_rad - self.from_rad).abs() / self.duration_s
    }

    pub fn end_s(&self) -> f64 {
        self.start_s + self.duration_s
    }

    /// The speed the trajectory has where it passes `angle_rad` (on its way, else
    /// 0), rad/s: found by bisection on its time, along which its angle is monotone.
    pub fn speed_at_angle_rad_s(&self, angle_rad: f64) -> f64 {
        let d = self.to_rad - self.from_rad;
        let along = (angle_rad - self.from_rad) / d;
        if !(0.0..1.0).contains(&along) {
            return 0.0;
        }
        let (mut lo, mut hi) = (self.start_s, self.end_s());
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if (self.at(mid).0 - self.from_rad) / d < along {
                lo = mid
            } else {
                hi = mid
            }
        }
        self.at(0.5 * (lo + hi)).1
    }
}

/// What one bearer's controller measures and is told, each sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlInputs {
    pub reference: (f64, f64, f64),
    pub cam_angle_rad: f64,
    pub motor_speed_rad_s: f64,
    pub current_a: f64,
    /// Feedforward motor torque, N·m.
    pub feedforward_nm: f64,
    /// Motor speed per cam speed (gearhead and linkage).
    pub motor_per_cam: f64,
    pub resistance_ohm: f64,
    pub inductance_h: f64,
    pub torque_constant_nm_per_a: f64,
    pub back_emf_v_s_per_rad: f64,
    /// The supply the bridge has now (a sagging feeder gives less than the
    /// drive's rated `supply_voltage_v`), V: the voltage is limited to it.
    pub supply_voltage_v: f64,
}

/// Integrator states of one bearer's cascade.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ControllerState {
    pub speed_integral_a: f64,
    pub current_integral_v: f64,
}

/// One sample of the cascade: returns the terminal voltage to apply, V.
pub fn cascade(p: &ControlParams, drive: &DriveParams, s: &mut ControllerState, u: &ControlInputs, dt_s: f64) -> f64 {
    let (theta_ref, omega_ref, _) = u.reference;
    let cam_speed_cmd = omega_ref + p.position_gain_per_s * (theta_ref - u.cam_angle_rad);
    let speed_err = cam_speed_cmd * u.motor_per_cam - u.motor_speed_rad_s;
    let ff_a = if p.torque_feedforward {
        u.feedforward_nm / u.torque_constant_nm_per_a
    } else {
        0.0
    };
    let i_unclamped = ff_a + p.speed_kp_a_s_per_rad * speed_err + s.speed_integral_a;
    let i_ref = i_unclamped.clamp(-drive.current_limit_a, drive.current_limit_a);
    let wc = p.current_bandwidth_rad_s;
    let i_err = i_ref - u.current_a;
    let v_unclamped = u.back_emf_v_s_per_rad * u.motor_speed_rad_s + u.inductance_h * wc * i_err + s.current_integral_v;
    let v = v_unclamped.clamp(-u.supply_voltage_v, u.supply_voltage_v);
    // Anti-windup: each loop integrates only while its output is not limited, and
    // the speed loop also only while the current loop can follow it: with the
    // voltage at the supply (a trajectory faster than the motor's speed on it) the
    // current is what the back-emf leaves, and an integrator still running winds
    // up, then drives the cams past their trajectory once the speed comes down.
    if v == v_unclamped {
        s.current_integral_v += u.resistance_ohm * wc * i_err * dt_s;
        if i_ref == i_unclamped {
            s.speed_integral_a += p.speed_ki_a_per_rad * speed_err * dt_s;
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A motor at its no-load speed on the supply, asked for a little more: the
    /// current reference is within its limit, but the voltage is at the supply.
    /// Neither integrator moves, whether the supply is the rated one or a sagging
    /// feeder's, and the voltage is the supply the bridge has.
    #[test]
    fn the_integrators_hold_while_the_voltage_is_at_the_supply() {
        let sw = crate::presets::case_study();
        let (control, drive) = (&sw.params.control, &sw.params.drive);
        let m = &sw.bearers[0].motor;
        for supply_v in [drive.supply_voltage_v, 0.6 * drive.supply_voltage_v] {
            let no_load_rad_s = supply_v / m.back_emf_v_s_per_rad;
            let per_cam = sw.bearers[0].motor_per_cam();
            let u = ControlInputs {
                reference: (1.0, no_load_rad_s / per_cam + 0.01, 0.0),
                cam_angle_rad: 1.0,
                motor_speed_rad_s: no_load_rad_s,
                current_a: 0.0,
                feedforward_nm: 0.0,
                motor_per_cam: per_cam,
                resistance_ohm: m.resistance_ohm(20.0),
                inductance_h: m.inductance_h,
                torque_constant_nm_per_a: m.torque_constant_nm_per_a,
                back_emf_v_s_per_rad: m.back_emf_v_s_per_rad,
                supply_voltage_v: supply_v,
            };
            let mut s = ControllerState::default();
            let i_ref = control.speed_kp_a_s_per_rad * 0.01 * per_cam;
            assert!(i_ref > 0.0 && i_ref < drive.current_limit_a, "{i_ref} A");
            for _ in 0..100 {
                let v = cascade(control, drive, &mut s, &u, drive.control_period_s);
                assert_eq!(v, supply_v);
            }
            assert_eq!(s, ControllerState::default(), "at {supply_v} V");
        }
    }
}
