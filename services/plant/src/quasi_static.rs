//! Quasi-static analysis: what the rail asks of each working bearer over a stroke.
//!
//! All working bearers move in phase; at each cam angle the rail loads follow from
//! the imposed hopper positions (rail module), the cam torque from eq. (10) without
//! inertia and friction, and the motor torque from the gearhead and linkage ratio
//! and efficiency (`1/η` when the motor drives the load, `η` when the rail drives
//! the motor). This is how the paper sized the actuator, and what torque margins
//! are computed from. Back-driven failed bearers (`FailedBearer::BackDriven`)
//! turn in phase too, their hoppers on their own cams: the working cams share
//! the torque that takes (eq. 10 with no rail load; their drivetrains' drag is
//! viscous and vanishes quasi-statically), as the simulation's tie shares it.

use serde::Serialize;

use crate::cam::{NORMAL_RAD, REVERSE_RAD};
use crate::error::ParamError;
use crate::switch::{FailedBearer, LoadState, Switch};

/// Direction of a throw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    NormalToReverse,
    ReverseToNormal,
}

impl Direction {
    /// Sign of the cam speed in this direction.
    pub fn sign(self) -> f64 {
        match self {
            Direction::NormalToReverse => 1.0,
            Direction::ReverseToNormal => -1.0,
        }
    }
}

/// One working bearer's loads over the stroke.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BearerProfile {
    /// Bearer number, from 1.
    pub bearer: usize,
    pub position_m: f64,
    pub cam_radius_m: f64,
    pub p_v_n: Vec<f64>,
    pub p_h_n: Vec<f64>,
    pub cam_torque_nm: Vec<f64>,
    pub motor_torque_nm: Vec<f64>,
    pub peaks: Peaks,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Peaks {
    /// Largest cam torque the bearer must deliver (driving), N·m, and where.
    pub max_cam_torque_nm: f64,
    pub max_cam_torque_at_rad: f64,
    /// Largest torque the rail returns (cam driven by the rail), N·m, and where.
    pub min_cam_torque_nm: f64,
    pub min_cam_torque_at_rad: f64,
    pub max_motor_torque_nm: f64,
    pub max_p_v_n: f64,
    pub max_abs_p_h_n: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Profile {
    pub switch: String,
    pub direction: Direction,
    pub cam_angle_rad: Vec<f64>,
    pub bearers: Vec<BearerProfile>,
}

/// `count` evenly spaced cam angles over the stroke, normal to reverse.
pub fn stroke_angles(count: usize) -> Vec<f64> {
    let n = count.max(2);
    (0..n)
        .map(|k| NORMAL_RAD + (REVERSE_RAD - NORMAL_RAD) * k as f64 / (n - 1) as f64)
        .collect()
}

/// The quasi-static profile for `working` bearers (0-based) at `angles`.
pub fn profile(
    switch: &Switch,
    working: &[usize],
    angles: &[f64],
    direction: Direction,
) -> Result<Profile, ParamError> {
    let sup = switch.supports(working)?;
    let n = sup.len();
    let mut bearers: Vec<BearerProfile> = sup
        .working
        .iter()
        .map(|&b| BearerProfile {
            bearer: b + 1,
            position_m: switch.bearers[b].position_m,
            cam_radius_m: switch.bearers[b].cam.cam_radius_m,
            p_v_n: Vec::with_capacity(angles.len()),
            p_h_n: Vec::with_capacity(angles.len()),
            cam_torque_nm: Vec::with_capacity(angles.len()),
            motor_torque_nm: Vec::with_capacity(angles.len()),
            peaks: Peaks::default(),
        })
        .collect();
    let back_driven = switch.failed_as(working, FailedBearer::BackDriven);
    let mut state = LoadState::default();
    let mut cams = vec![0.0; n];
    for &theta in angles {
        cams.fill(theta);
        switch.load_state_into(&sup, &cams, &mut state);
        let sc = crate::trig::sin_cos(theta);
        let share_nm = crate::switch::tie_share_nm(
            (back_driven.iter())
                .map(|&f| switch.bearers[f].cam.static_torque_nm_sc(sc, 0.0, 0.0))
                .sum::<f64>(),
            n,
        );
        for (j, bp) in bearers.iter_mut().enumerate() {
            let b = &switch.bearers[sup.working[j]];
            let t = state.cam_torque_nm[j] + share_nm;
            let driving = t * direction.sign();
            let e = b.gearhead.steady_efficiency_factor(driving);
            bp.p_v_n.push(state.loads.vertical_n[j]);
            bp.p_h_n.push(state.loads.lateral_n[j]);
            bp.cam_torque_nm.push(t);
            bp.motor_torque_nm.push(e * t * b.cam_per_motor());
        }
    }
    for bp in &mut bearers {
        bp.peaks = peaks(angles, bp);
    }
    Ok(Profile {
        switch: switch.params.name.clone(),
        direction,
        cam_angle_rad: angles.to_vec(),
        bearers,
    })
}

fn peaks(angles: &[f64], bp: &BearerProfile) -> Peaks {
    let mut p = Peaks {
        max_cam_torque_nm: f64::NEG_INFINITY,
        min_cam_torque_nm: f64::INFINITY,
        ..Peaks::default()
    };
    for (k, &a) in angles.iter().enumerate() {
        let t = bp.cam_torque_nm[k];
        if t > p.max_cam_torque_nm {
            p.max_cam_torque_nm = t;
            p.max_cam_torque_at_rad = a;
        }
        if t < p.min_cam_torque_nm {
            p.min_cam_torque_nm = t;
            p.min_cam_torque_at_rad = a;
        }
        p.max_motor_torque_nm = p.max_motor_torque_nm.max(bp.motor_torque_nm[k].abs());
        p.max_p_v_n = p.max_p_v_n.max(bp.p_v_n[k]);
        p.max_abs_p_h_n = p.max_abs_p_h_n.max(bp.p_h_n[k].abs());
    }
    p
}

impl Profile {
    /// CSV: one row per cam angle and bearer.
    pub fn to_csv(&self) -> String {
        let mut s =
            String::from("cam_angle_rad,cam_angle_deg,bearer,position_m,p_v_n,p_h_n,cam_torque_nm,motor_torque_nm\n");
        for (k, a) in self.cam_angle_rad.iter().enumerate() {
            for b in &self.bearers {
                s.push_str(&format!(
                    "{:.6},{:.3},{},{},{:.3},{:.3},{:.4},{:.5}\n",
                    a,
                    a.to_degrees(),
                    b.bearer,
                    b.position_m,
                    b.p_v_n[k],
                    b.p_h_n[k],
                    b.cam_torque_nm[k],
                    b.motor_torque_nm[k]
                ));
            }
        }
        s
    }
}
