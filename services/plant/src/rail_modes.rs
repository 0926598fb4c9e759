//! The rail pair's inertia: bending modes between the bearers (an option).
//!
//! The paper, and `rail` by default, treat the rail as massless: its loads on the
//! hoppers follow from the hoppers' positions alone. Here the same cantilever is
//! given its mass (rails, fixings, failed bearers' hoppers riding on it) and
//! reduced by Craig-Bampton: Euler-Bernoulli beam elements (Hermite cubics,
//! consistent mass), clamped at the anchor; the working hoppers' displacements
//! `u` are the boundary coordinates, and the interior moves as the static shape
//! they impose (constraint modes `Ψ = −K_ii⁻¹ K_ib`) plus `N` fixed-interface
//! modes `Φ` (`K_ii φ = ω² M_ii φ`, mass-normalised) with modal coordinates `η`
//! measured from static equilibrium under gravity. The reduced equations are
//!
//! `η'' + 2ζΩ η' + Ω² η = −M_qb u''`,
//! `P = P_static(u) + M_eff u'' + M_bq (−2ζΩ η' − Ω² η)`, `M_eff = M_bb − M_bq M_qb`,
//!
//! so the loads on the hoppers gain the rail's residual inertia and its ringing.
//! The residual inertia couples the hoppers; it is lumped at each one as
//! `M_j = Σ_k M_eff,jk r_k / r_j` (`r` the cam radii), exact while the cams turn
//! together, as the one throw trajectory makes them, so that each cam's step can
//! take its own share implicitly (taken explicitly, the coupling is unstable).
//! The condensed stiffness `K_bb + K_bi Ψ` is the quasi-static model's support
//! stiffness (the tests check they agree), so the option adds only inertia. The
//! modes are the rail's between the working hoppers: where a failed bearer's
//! groove floor holds the rail (near the ends, `rail::Supports`), it holds the
//! quasi-static shape, and the modes ring on through it.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::error::{ParamError, Unit, plausible};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RailDynamicsParams {
    /// Fixed-interface bending modes kept in each plane.
    pub modes: usize,
    /// Damping ratio of every mode. Assumed 2 %: a steel rail on slide chairs and
    /// bearers rings for a few tens of cycles. At least 1 %: below it, with many
    /// modes and bearers, the cams' drives and the modes ring up together in this
    /// model at any step tried (0.5 % with 8 modes of 8 bearers), which is not
    /// shown to be the rail's physics rather than the scheme's.
    #[serde(default = "RailDynamicsParams::default_damping_ratio")]
    pub damping_ratio: f64,
}

impl RailDynamicsParams {
    fn default_damping_ratio() -> f64 {
        0.02
    }

    pub fn validate(&self) -> Result<(), ParamError> {
        if !(1..=MAX_MODES).contains(&self.modes) {
            return Err(ParamError::new(
                "modes",
                format!("must be 1 to {MAX_MODES}, got {}", self.modes),
            ));
        }
        plausible("damping_ratio", self.damping_ratio, 0.01, 0.5, Unit::Fraction)
    }
}

/// The most bending modes a plane keeps.
pub const MAX_MODES: usize = 8;

/// Beam elements per metre of movable length (with a node at every bearer).
const ELEMENTS_PER_M: f64 = 4.0;

/// One plane of the reduced rail: matrices between the working bearers (row-major
/// `n × n`, `n × N`) and the modes' frequencies.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneModes {
    /// The residual inertia `M_bb − M_bq M_qb` lumped at each hopper, kg.
    pub m_lumped: Vec<f64>,
    /// Coupling of boundary accelerations into the modes, `M_bq`, kg^½.
    pub m_bq: Vec<f64>,
    /// Fixed-interface natural frequencies `Ω`, rad/s, ascending.
    pub omega_rad_s: Vec<f64>,
    /// The condensed stiffness `K_bb + K_bi Ψ`, N/m (for the tests).
    pub k_condensed: Vec<f64>,
    /// The modes' shapes at every node off the bearers (displacement per unit
    /// modal coordinate, m·kg^-½), one row of `N` per node.
    pub shapes: Vec<Vec<f64>>,
}

/// Both planes of the rail's bending modes for one working set.
#[derive(Debug, Clone, PartialEq)]
pub struct RailModes {
    pub vertical: PlaneModes,
    pub lateral: PlaneModes,
    pub damping_ratio: f64,
}

impl RailModes {
    /// Modes a plane.
    pub fn count(&self) -> usize {
        self.vertical.omega_rad_s.len()
    }
}

/// A cantilever of bending stiffness `ei_n_m2`, mass per length `mass_kg_per_m`,
/// length `length_m`, with lumped masses `(x, kg)` and the working bearers at
/// `supports_x_m` (the boundary), reduced to `modes` fixed-interface modes.
/// `cam_radius_m` (one per support) weights the lumping of the residual inertia.
pub fn plane_modes(
    ei_n_m2: f64,
    mass_kg_per_m: f64,
    length_m: f64,
    lumped: &[(f64, f64)],
    supports_x_m: &[f64],
    cam_radius_m: &[f64],
    modes: usize,
) -> Result<PlaneModes, ParamError> {
    // Nodes: a uniform grid plus every lumped mass and support, merged.
    let elements = (length_m * ELEMENTS_PER_M).ceil().max(4.0) as usize;
    let mut xs: Vec<f64> = (0..=elements).map(|k| length_m * k as f64 / elements as f64).collect();
    xs.extend(lumped.iter().map(|l| l.0));
    xs.extend(supports_x_m);
    xs.sort_by(f64::total_cmp);
    xs.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
    let node_of = |x: f64| xs.iter().position(|&n| (n - x).abs() < 1e-6);
    // Two DOFs a node (w, w'); node 0 is clamped, so DOF 2k-2, 2k-1 are node k's.
    let dofs = 2 * (xs.len() - 1);
    let (mut k, mut m) = (DMatrix::<f64>::zeros(dofs, dofs), DMatrix::<f64>::zeros(dofs, dofs));
    for e in 0..xs.len() - 1 {
        let l = xs[e + 1] - xs[e];
        let ke = [
            [12.0, 6.0 * l, -12.0, 6.0 * l],
            [6.0 * l, 4.0 * l * l, -6.0 * l, 2.0 * l * l],
            [-12.0, -6.0 * l, 12.0, -6.0 * l],
            [6.0 * l, 2.0 * l * l, -6.0 * l, 4.0 * l * l],
        ];
        let me = [
            [156.0, 22.0 * l, 54.0, -13.0 * l],
            [22.0 * l, 4.0 * l * l, 13.0 * l, -3.0 * l * l],
            [54.0, 13.0 * l, 156.0, -22.0 * l],
            [-13.0 * l, -3.0 * l * l, -22.0 * l, 4.0 * l * l],
        ];
        let (kf, mf) = (ei_n_m2 / l.powi(3), mass_kg_per_m * l / 420.0);
        // Global DOF of local a (element e's nodes e and e + 1), None if clamped.
        let g = |a: usize| (2 * e + a).checked_sub(2);
        for a in 0..4 {
            for b in 0..4 {
                if let (Some(i), Some(j)) = (g(a), g(b)) {
                    k[(i, j)] += kf * ke[a][b];
                    m[(i, j)] += mf * me[a][b];
                }
            }
        }
    }
    for &(x, kg) in lumped {
        if let Some(n) = node_of(x).filter(|&n| n > 0) {
            m[(2 * n - 2, 2 * n - 2)] += kg;
        }
    }
    let boundary: Vec<usize> = supports_x_m
        .iter()
        .map(|&x| node_of(x).filter(|&n| n > 0).map(|n| 2 * n - 2))
        .collect::<Option<_>>()
        .ok_or_else(|| ParamError::new("working", "a bearer is not on the rail"))?;
    let interior: Vec<usize> = (0..dofs).filter(|d| !boundary.contains(d)).collect();
    let pick = |a: &DMatrix<f64>, r: &[usize], c: &[usize]| DMatrix::from_fn(r.len(), c.len(), |i, j| a[(r[i], c[j])]);
    let (kii, kib, kbb) = (
        pick(&k, &interior, &interior),
        pick(&k, &interior, &boundary),
        pick(&k, &boundary, &boundary),
    );
    let (mii, mib, mbb) = (
        pick(&m, &interior, &interior),
        pick(&m, &interior, &boundary),
        pick(&m, &boundary, &boundary),
    );
    let singular = || ParamError::new("rail", "the rail's stiffness or mass matrix is singular");
    let kii_chol = kii.clone().cholesky().ok_or_else(singular)?;
    let psi = -kii_chol.solve(&kib);
    // Fixed-interface modes: M_ii = L Lᵀ, eigenvectors of L⁻¹ K_ii L⁻ᵀ.
    let l = mii.clone().cholesky().ok_or_else(singular)?.l();
    let l_inv = l.clone().try_inverse().ok_or_else(singular)?;
    let a = &l_inv * &kii * l_inv.transpose();
    let a = (&a + a.transpose()) * 0.5;
    let eig = a.symmetric_eigen();
    let mut order: Vec<usize> = (0..eig.eigenvalues.len()).collect();
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let kept: Vec<usize> = order.into_iter().take(modes.min(interior.len())).collect();
    let phi = DMatrix::from_fn(interior.len(), kept.len(), |i, j| {
        // φ = L⁻ᵀ y: mass-normalised (φᵀ M_ii φ = 1).
        (l_inv.transpose() * eig.eigenvectors.column(kept[j]))[i]
    });
    let omega: Vec<f64> = kept.iter().map(|&i| eig.eigenvalues[i].max(0.0).sqrt()).collect();
    let m_bb = &mbb + mib.transpose() * &psi + psi.transpose() * &mib + psi.transpose() * &mii * &psi;
    let m_bq = (mib.transpose() + psi.transpose() * &mii) * &phi;
    let m_eff = m_bb - &m_bq * m_bq.transpose();
    let k_condensed = &kbb + kib.transpose() * &psi;
    // Translational DOFs are the even ones.
    let shapes = interior
        .iter()
        .enumerate()
        .filter(|(_, d)| *d % 2 == 0)
        .map(|(r, _)| phi.row(r).iter().copied().collect())
        .collect();
    let rows = |a: &DMatrix<f64>| -> Vec<f64> { a.transpose().iter().copied().collect() };
    let n = supports_x_m.len();
    let m_lumped = (0..n)
        .map(|j| (0..n).map(|k| m_eff[(j, k)] * cam_radius_m[k]).sum::<f64>() / cam_radius_m[j])
        .collect();
    Ok(PlaneModes {
        m_lumped,
        m_bq: rows(&m_bq),
        omega_rad_s: omega,
        k_condensed: rows(&k_condensed),
        shapes,
    })
}

/// The modal state of one plane: coordinates, their rates and accelerations.
#[derive(Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct PlaneState {
    pub eta: Vec<f64>,
    pub eta_rate: Vec<f64>,
    pub eta_acc: Vec<f64>,
    /// The boundary (hopper) velocities at the end of the last step, m/s, and
    /// their accelerations over it, m/s².
    pub u_rate: Vec<f64>,
    pub u_acc: Vec<f64>,
}

impl Clone for PlaneState {
    fn clone(&self) -> Self {
        let mut c = Self::default();
        c.clone_from(self);
        c
    }

    /// Into the vectors it has: the sub-step's passes save and restore the modes
    /// without allocating.
    fn clone_from(&mut self, s: &Self) {
        self.eta.clone_from(&s.eta);
        self.eta_rate.clone_from(&s.eta_rate);
        self.eta_acc.clone_from(&s.eta_acc);
        self.u_rate.clone_from(&s.u_rate);
        self.u_acc.clone_from(&s.u_acc);
    }
}

impl PlaneState {
    pub fn at_rest(n: usize, modes: usize) -> Self {
        Self {
            eta: vec![0.0; modes],
            eta_rate: vec![0.0; modes],
            eta_acc: vec![0.0; modes],
            u_rate: vec![0.0; n],
            u_acc: vec![0.0; n],
        }
    }

    /// Everything still: the rail in its static shape.
    pub fn stop(&mut self) {
        for v in [
            &mut self.eta,
            &mut self.eta_rate,
            &mut self.eta_acc,
            &mut self.u_rate,
            &mut self.u_acc,
        ] {
            v.fill(0.0);
        }
    }
}

impl PlaneModes {
    /// The modes' restoring and damping forces on each hopper, N: the explicit part
    /// of the rail's dynamic load (its lumped inertia is left to the implicit step).
    pub fn explicit_load_n(&self, s: &PlaneState, zeta: f64, out: &mut [f64]) {
        let q = self.omega_rad_s.len();
        for (j, out) in out.iter_mut().enumerate() {
            let mut p = 0.0;
            for (m, w) in self.omega_rad_s.iter().enumerate() {
                p -= self.m_bq[j * q + m] * (2.0 * zeta * w * s.eta_rate[m] + w * w * s.eta[m]);
            }
            *out = p;
        }
    }

    /// Advance the modes over `h` with the boundary accelerations `s.u_acc`
    /// (constant over the step; Newmark's average acceleration, which conserves a
    /// mode's energy when undamped). Returns the energy the modal damping took, J.
    pub fn advance(&self, s: &mut PlaneState, zeta: f64, h: f64) -> f64 {
        let (n, q) = (s.u_acc.len(), self.omega_rad_s.len());
        let mut lost = 0.0;
        for (m, &w) in self.omega_rad_s.iter().enumerate() {
            let force: f64 = -(0..n).map(|j| self.m_bq[j * q + m] * s.u_acc[j]).sum::<f64>();
            let (c, k) = (2.0 * zeta * w, w * w);
            let (x0, v0, a0) = (s.eta[m], s.eta_rate[m], s.eta_acc[m]);
            let x_pred = x0 + h * v0 + 0.25 * h * h * a0;
            let v_pred = v0 + 0.5 * h * a0;
            let a1 = (force - c * v_pred - k * x_pred) / (1.0 + 0.5 * h * c + 0.25 * h * h * k);
            let v1 = v_pred + 0.5 * h * a1;
            s.eta[m] = x_pred + 0.25 * h * h * a1;
            s.eta_rate[m] = v1;
            s.eta_acc[m] = a1;
            lost += h * c * (0.5 * (v0 + v1)).powi(2);
        }
        lost
    }

    /// Let the modes ring down freely for `duration_s` (the hoppers still), in
    /// closed form; returns the energy their damping took, J.
    pub fn ring_down(&self, s: &mut PlaneState, zeta: f64, duration_s: f64) -> f64 {
        let before = self.energy_j(s);
        for (m, &w) in self.omega_rad_s.iter().enumerate() {
            let wd = w * (1.0 - zeta * zeta).sqrt();
            let (x0, v0) = (s.eta[m], s.eta_rate[m]);
            let decay = (-zeta * w * duration_s).exp();
            let (sin, cos) = (wd * duration_s).sin_cos();
            let x = decay * (x0 * cos + (v0 + zeta * w * x0) / wd * sin);
            let v = decay * (v0 * cos - (zeta * w * v0 + w * w * x0) / wd * sin);
            (s.eta[m], s.eta_rate[m], s.eta_acc[m]) = (x, v, -2.0 * zeta * w * v - w * w * x);
        }
        s.u_rate.fill(0.0);
        s.u_acc.fill(0.0);
        before - self.energy_j(s)
    }

    /// Kinetic energy of the rail in this plane and its modes' strain energy, J:
    /// `½ Σ M_j u'_j² + ½ |η' + M_qb u'|² + ½ |Ω η|²`, the energy whose forces the
    /// model applies (the lumped residual inertia and the modes).
    pub fn energy_j(&self, s: &PlaneState) -> f64 {
        let (n, q) = (s.u_rate.len(), self.omega_rad_s.len());
        let mut e = 0.0;
        for j in 0..n {
            e += 0.5 * self.m_lumped[j] * s.u_rate[j].powi(2);
        }
        for (m, w) in self.omega_rad_s.iter().enumerate() {
            let modal_rate = s.eta_rate[m] + (0..n).map(|j| self.m_bq[j * q + m] * s.u_rate[j]).sum::<f64>();
            e += 0.5 * (modal_rate.powi(2) + (w * s.eta[m]).powi(2));
        }
        e
    }

    /// The rail's largest displacement from its quasi-static shape anywhere along
    /// it (magnitude), m.
    pub fn ringing_m(&self, s: &PlaneState) -> f64 {
        self.shapes
            .iter()
            .map(|row| row.iter().zip(&s.eta).map(|(p, e)| p * e).sum::<f64>().abs())
            .fold(0.0, f64::max)
    }
}
