//! Twin cams and hopper, paper eq. (10) as corrected.
//!
//! The cams move the hopper (the rail seat) along a semicircle of radius `r_c`:
//! lateral `h = r_c (1 - cos θ_c)`, vertical `v = r_c sin θ_c`, from the normal
//! position `θ_c = 0` to reverse `θ_c = π`. The rail pushes down on the hopper with
//! `P_v` and sideways (towards its unstressed line) with `P_h`; by virtual work the
//! cam torque that holds them is
//!
//! `T_h = r_c [ (P_v + m_h g) cos θ_c + P_h sin θ_c ] + J_h θ_c'' + B_h θ_c'`.
//!
//! (The paper prints `cos(P_v + m_h g) + sin P_h`, a typesetting error.) Past
//! either end the rail drops into its grooves: modelled as stiff, damped end stops
//! that push back, never pull, which is also what locks the switch.

use serde::{Deserialize, Serialize};

use crate::error::{ParamError, Unit, plausible};
use crate::units::{GRAVITY_M_S2, sign3};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CamHopperParams {
    /// Radius of the follower's semicircular path `r_c`, m. Half the throw.
    pub cam_radius_m: f64,
    /// Hopper mass `m_h`, kg.
    pub hopper_mass_kg: f64,
    /// Inertia of cams and hopper about the cam axis `J_h`, kg·m².
    pub inertia_kg_m2: f64,
    /// Cam/hopper friction `B_h`, N·m·s/rad.
    pub friction_nm_s_per_rad: f64,
    /// End-stop (groove) stiffness at the cam, N·m/rad.
    pub end_stop_stiffness_nm_per_rad: f64,
    /// End-stop damping at the cam, N·m·s/rad.
    pub end_stop_damping_nm_s_per_rad: f64,
    /// How close to an end the cam must be to count as locked there, rad.
    pub lock_tolerance_rad: f64,
}

/// Where the switch rails are, from one bearer's cam.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LockState {
    Normal,
    Reverse,
    Moving,
}

/// Plausible cam radii, m: a quarter of a switch's smallest flangeway-clearing
/// throw (about 20 mm) to a quarter of a metre (a half-metre throw at a bearer).
pub const CAM_RADIUS_M: (f64, f64) = (1e-3, 0.25);

pub const NORMAL_RAD: f64 = 0.0;
/// The furthest an end stop gives under the rail's load, rad. Assumed: the stop
/// is the groove's steel seat, which gives micrometres (the case study's
/// 1e6 N·m/rad, a few hundred N·m: some 3e-4 rad); 1 degree, 1.4 mm of hopper
/// travel into the seat at an 80 mm cam, is well past any seat's elastic give,
/// so a cam resting further past its groove is not held by it.
pub const END_STOP_GIVE_LIMIT_RAD: f64 = 0.0175;
pub const REVERSE_RAD: f64 = std::f64::consts::PI;

impl LockState {
    /// The cam angle a throw to this state ends at, rad (normal for `Moving`).
    pub fn end_rad(self) -> f64 {
        match self {
            LockState::Reverse => REVERSE_RAD,
            _ => NORMAL_RAD,
        }
    }
}

impl CamHopperParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        plausible(
            "cam_radius_m",
            self.cam_radius_m,
            CAM_RADIUS_M.0,
            CAM_RADIUS_M.1,
            Unit::Metre,
        )?;
        // A hopper is a steel rail seat of tens of kilograms (the case study's 60 kg
        // is an assumption); below a kilogram is a slip (0.06: tonnes typed as kg).
        // Exactly 0 is the massless idealisation closed-form checks use.
        if self.hopper_mass_kg != 0.0 {
            plausible("hopper_mass_kg", self.hopper_mass_kg, 1.0, 2000.0, Unit::Kilogram).map_err(|e| {
                let reason = e.reason.replacen("must be in", "must be 0 (no hopper) or in", 1);
                ParamError::new(e.field, reason)
            })?;
        }
        plausible(
            "inertia_kg_m2",
            self.inertia_kg_m2,
            1e-5,
            1000.0,
            Unit::KilogramSquareMetre,
        )?;
        plausible(
            "friction_nm_s_per_rad",
            self.friction_nm_s_per_rad,
            0.0,
            1e5,
            Unit::Other,
        )?;
        plausible(
            "end_stop_stiffness_nm_per_rad",
            self.end_stop_stiffness_nm_per_rad,
            1.0,
            1e10,
            Unit::Other,
        )?;
        plausible(
            "end_stop_damping_nm_s_per_rad",
            self.end_stop_damping_nm_s_per_rad,
            0.0,
            1e8,
            Unit::Other,
        )?;
        plausible("lock_tolerance_rad", self.lock_tolerance_rad, 1e-4, 0.2, Unit::Radian)?;
        Ok(())
    }

    /// Hopper position `(vertical above the groove, lateral from the normal route)`, m,
    /// from the cam angle's `(sin, cos)` (callers often have them already).
    pub fn hopper_position_m(&self, (sin, cos): (f64, f64)) -> (f64, f64) {
        (self.cam_radius_m * sin, self.cam_radius_m * (1.0 - cos))
    }

    /// Hopper velocity `(vertical, lateral)`, m/s, at a cam speed, from the cam
    /// angle's `(sin, cos)`: the path's tangent `r_c (cos θ, sin θ) θ'`.
    pub fn hopper_velocity_m_s(&self, (sin, cos): (f64, f64), cam_speed_rad_s: f64) -> (f64, f64) {
        let v = self.cam_radius_m * cam_speed_rad_s;
        (v * cos, v * sin)
    }

    pub fn lateral_m(&self, cam_angle_rad: f64) -> f64 {
        self.hopper_position_m(crate::trig::sin_cos(cam_angle_rad)).1
    }

    pub fn vertical_m(&self, cam_angle_rad: f64) -> f64 {
        self.hopper_position_m(crate::trig::sin_cos(cam_angle_rad)).0
    }

    /// Static part of eq. (10) from the cam angle's `(sin, cos)`: the cam torque
    /// that balances rail loads `P_v` (down on the hopper) and `P_h` (towards the
    /// rail's unstressed line), N·m.
    pub fn static_torque_nm_sc(&self, (sin, cos): (f64, f64), p_v_n: f64, p_h_n: f64) -> f64 {
        self.cam_radius_m * ((p_v_n + self.hopper_weight_n()) * cos + p_h_n * sin)
    }

    pub fn static_torque_nm(&self, cam_angle_rad: f64, p_v_n: f64, p_h_n: f64) -> f64 {
        self.static_torque_nm_sc(crate::trig::sin_cos(cam_angle_rad), p_v_n, p_h_n)
    }

    pub fn hopper_weight_n(&self) -> f64 {
        self.hopper_mass_kg * GRAVITY_M_S2
    }

    /// Signed penetration into an end stop: negative below normal, positive past reverse.
    pub fn stop_penetration_rad(&self, cam_angle_rad: f64) -> f64 {
        if cam_angle_rad < NORMAL_RAD {
            cam_angle_rad - NORMAL_RAD
        } else if cam_angle_rad > REVERSE_RAD {
            cam_angle_rad - REVERSE_RAD
        } else {
            0.0
        }
    }

    /// Which end stop the cam is in: 1 past reverse, -1 below normal, 0 neither.
    pub fn stop_side(&self, cam_angle_rad: f64) -> i8 {
        sign3(self.stop_penetration_rad(cam_angle_rad))
    }

    /// The end-stop law over a backward-Euler step of `h` in the stop on `side`,
    /// from the cam angle at the step's start: the torque on the cam at the step's
    /// end is `t0 − k ω_c` in the end's cam speed, N·m and N·m·s/rad. With `h = 0`
    /// it is the law itself at that instant.
    pub fn end_stop_over_step(&self, cam_angle_rad: f64, side: i8, h: f64) -> (f64, f64) {
        if side == 0 {
            return (0.0, 0.0);
        }
        let end = if side > 0 { REVERSE_RAD } else { NORMAL_RAD };
        let k = self.end_stop_stiffness_nm_per_rad;
        (-k * (cam_angle_rad - end), k * h + self.end_stop_damping_nm_s_per_rad)
    }

    /// Whether an end-stop torque in the stop on `side` would pull the cam into
    /// it, which a groove cannot (the cam then leaves it).
    pub fn would_pull(torque_nm: f64, side: i8) -> bool {
        torque_nm * f64::from(side) > 0.0
    }

    pub fn end_stop_energy_j(&self, cam_angle_rad: f64) -> f64 {
        let pen = self.stop_penetration_rad(cam_angle_rad);
        0.5 * self.end_stop_stiffness_nm_per_rad * pen * pen
    }

    /// The zone a cam is in: one-sided, a cam in or past its groove is in that
    /// end's zone (see `seated` for one resting there).
    pub fn lock_state(&self, cam_angle_rad: f64) -> LockState {
        if cam_angle_rad <= NORMAL_RAD + self.lock_tolerance_rad {
            LockState::Normal
        } else if cam_angle_rad >= REVERSE_RAD - self.lock_tolerance_rad {
            LockState::Reverse
        } else {
            LockState::Moving
        }
    }

    /// How far a cam at `cam_angle_rad` stands past the groove of `at`, into its
    /// end stop, rad (negative short of it).
    pub fn past_groove_rad(cam_angle_rad: f64, at: LockState) -> f64 {
        match at {
            LockState::Normal => NORMAL_RAD - cam_angle_rad,
            LockState::Reverse => cam_angle_rad - REVERSE_RAD,
            LockState::Moving => f64::NAN,
        }
    }

    /// Whether a cam at `cam_angle_rad` sits in the groove of `at`: in its lock
    /// zone, and no further past it than its end stop can give
    /// (`END_STOP_GIVE_LIMIT_RAD`, or the lock tolerance if wider). One that rests
    /// further past, on an end stop soft enough to give that far under the rail's
    /// load, has its hopper beyond the groove, not in it.
    pub fn seated(&self, cam_angle_rad: f64, at: LockState) -> bool {
        self.lock_state(cam_angle_rad) == at
            && Self::past_groove_rad(cam_angle_rad, at) <= self.lock_tolerance_rad.max(END_STOP_GIVE_LIMIT_RAD)
    }
}
