//! A linear Kalman filter over a few slowly varying parameters (random walk),
//! updated by scalar measurements `z = h·x + v`, with its innovation statistics.
//!
//! Sequential scalar updates are exact for measurements with independent noise and
//! need no matrix inverse. The covariance update is Joseph's form, which stays
//! symmetric and positive under rounding over millions of updates.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Normalised innovation squared, `ν²/S`: about 1 on average when the filter's
/// noise model is right, larger when the model or its noise levels are wrong.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Nis {
    /// Exponentially weighted mean of accepted updates (over about `NIS_WINDOW`).
    pub mean: f64,
    pub accepted: u64,
    /// Updates refused because their NIS exceeded the gate (outliers).
    pub gated: u64,
}

/// Updates the NIS mean averages over.
const NIS_WINDOW: f64 = 2000.0;

impl Nis {
    fn record(&mut self, nis: f64) {
        self.accepted += 1;
        let w = 1.0 / (self.accepted as f64).min(NIS_WINDOW);
        self.mean += w * (nis - self.mean);
    }
}

/// What one update did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Update {
    /// Used: the innovation `z - h·x` before the update, and its NIS.
    Accepted { innovation: f64, nis: f64 },
    /// Refused as an outlier.
    Gated { innovation: f64, nis: f64 },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "Stored", try_from = "Stored")]
pub struct ParamFilter<const N: usize> {
    x: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    /// Random-walk variance per unit of the driving variable (time in motion), per parameter.
    q: SVector<f64, N>,
    nis: Nis,
}

impl<const N: usize> ParamFilter<N> {
    /// Start at `x0` with standard deviations `sigma0` and random-walk rates `q`
    /// (variance per unit of `predict`'s argument).
    pub fn new(x0: [f64; N], sigma0: [f64; N], q: [f64; N]) -> Self {
        Self {
            x: SVector::from(x0),
            p: SMatrix::from_diagonal(&SVector::from(sigma0).component_mul(&SVector::from(sigma0))),
            q: SVector::from(q),
            nis: Nis::default(),
        }
    }

    /// Let the parameters wander: `P += diag(q)·units`.
    pub fn predict(&mut self, units: f64) {
        for i in 0..N {
            self.p[(i, i)] += self.q[i] * units;
        }
    }

    /// Set the random-walk rates (the configuration's, over a restored filter's).
    pub fn set_q(&mut self, q: [f64; N]) {
        self.q = SVector::from(q);
    }

    /// Widen the uncertainty by `var` on every parameter (a gap, a repair).
    pub fn widen(&mut self, var: [f64; N]) {
        for (i, v) in var.iter().enumerate() {
            self.p[(i, i)] += v;
        }
    }

    /// One scalar measurement `z = h·x + v`, `v ~ N(0, r)`; refused when its NIS
    /// exceeds `gate`.
    pub fn update(&mut self, h: [f64; N], z: f64, r: f64, gate: f64) -> Update {
        let h = SVector::from(h);
        let innovation = z - h.dot(&self.x);
        let ph = self.p * h;
        let s = h.dot(&ph) + r;
        let nis = innovation * innovation / s;
        if !nis.is_finite() || nis > gate {
            self.nis.gated += 1;
            return Update::Gated { innovation, nis };
        }
        let k = ph / s;
        self.x += k * innovation;
        let a = SMatrix::<f64, N, N>::identity() - k * h.transpose();
        self.p = a * self.p * a.transpose() + k * k.transpose() * r;
        self.nis.record(nis);
        Update::Accepted { innovation, nis }
    }

    pub fn value(&self, i: usize) -> f64 {
        self.x[i]
    }

    pub fn sigma(&self, i: usize) -> f64 {
        self.p[(i, i)].max(0.0).sqrt()
    }

    pub fn nis(&self) -> Nis {
        self.nis
    }

    /// Start again from `x0` with `sigma0`, keeping the noise model.
    pub fn reset(&mut self, x0: [f64; N], sigma0: [f64; N]) {
        *self = Self {
            q: self.q,
            ..Self::new(x0, sigma0, [0.0; N])
        };
    }
}

/// The stored form (checkpoints): plain vectors, row-major covariance.
#[derive(Serialize, Deserialize)]
struct Stored {
    x: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    nis: Nis,
}

impl<const N: usize> From<ParamFilter<N>> for Stored {
    fn from(f: ParamFilter<N>) -> Self {
        Self {
            x: f.x.iter().copied().collect(),
            p: f.p.transpose().iter().copied().collect(),
            q: f.q.iter().copied().collect(),
            nis: f.nis,
        }
    }
}

impl<const N: usize> TryFrom<Stored> for ParamFilter<N> {
    type Error = String;
    fn try_from(s: Stored) -> Result<Self, String> {
        if s.x.len() != N || s.q.len() != N || s.p.len() != N * N {
            return Err(format!(
                "a filter of {N} parameters needs {N} values and {} covariances",
                N * N
            ));
        }
        Ok(Self {
            x: SVector::from_column_slice(&s.x),
            p: SMatrix::from_row_slice(&s.p),
            q: SVector::from_column_slice(&s.q),
            nis: s.nis,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Estimating a constant from noisy readings is the sample mean, with variance
    /// `σ²/n` once the prior is negligible: the closed form of a scalar Kalman filter.
    #[test]
    fn a_constant_is_estimated_as_the_mean_with_the_right_variance() {
        let mut f = ParamFilter::<1>::new([0.0], [1e3], [0.0]);
        let readings = [2.1, 1.9, 2.05, 1.95, 2.0, 2.2, 1.8];
        for z in readings {
            f.update([1.0], z, 0.01, f64::INFINITY);
        }
        let n = readings.len() as f64;
        let mean = readings.iter().sum::<f64>() / n;
        assert!((f.value(0) - mean).abs() < 1e-6);
        assert!((f.sigma(0) - (0.01 / n).sqrt()).abs() < 1e-6);
    }

    /// Two parameters of a line `z = a·u + b` from exact points are recovered.
    #[test]
    fn a_line_is_recovered_and_outliers_are_gated() {
        let mut f = ParamFilter::<2>::new([0.0, 0.0], [10.0, 10.0], [0.0, 0.0]);
        for i in 0..200 {
            let u = f64::from(i % 17) - 8.0;
            f.update([u, 1.0], 1.5 * u - 0.7, 1e-4, 25.0);
        }
        assert!((f.value(0) - 1.5).abs() < 1e-6 && (f.value(1) + 0.7).abs() < 1e-6);
        assert!(matches!(f.update([1.0, 1.0], 100.0, 1e-4, 25.0), Update::Gated { .. }));
        assert!((f.value(0) - 1.5).abs() < 1e-6, "an outlier must not move the estimate");
    }

    #[test]
    fn it_round_trips_through_its_stored_form() {
        let mut f = ParamFilter::<2>::new([1.0, 2.0], [0.1, 0.2], [1e-4, 2e-4]);
        f.update([0.3, 0.7], 2.0, 0.01, 25.0);
        let json = serde_json::to_string(&f).expect("serialises");
        let g: ParamFilter<2> = serde_json::from_str(&json).expect("deserialises");
        assert_eq!(f, g);
        assert!(serde_json::from_str::<ParamFilter<3>>(&json).is_err());
    }
}
