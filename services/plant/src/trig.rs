//! `sin_cos` for the time step's cam angles, without a call into libm.
//!
//! The step takes the sine and cosine of every working cam's angle; glibc's
//! `sincos` is a call that handles any argument and rounding mode, some 115
//! instructions each, 6 % of a step. The angles lie within a few radians of the
//! stroke, where a reduction by `π/2` in two parts and fdlibm's minimax kernels
//! (the ones most libms descend from) give the same result to within an ulp or
//! two for 65. Outside `|x| ≤ REDUCED_MAX_RAD` it is std's.

// fdlibm's constants as it prints them (21 digits); each is the f64 it uses.
#![allow(clippy::excessive_precision)]

use std::f64::consts::FRAC_2_PI;

/// Largest argument reduced here; beyond it, std's `sin_cos` (a cam angle is never
/// near it: the stroke is `[0, π]`).
const REDUCED_MAX_RAD: f64 = 64.0;
/// `π/2` split as fdlibm's `pio2_1` (its first 33 bits, so `n · PIO2_HI` is exact
/// for `n < 2^20`) and the rest.
const PIO2_HI: f64 = 1.570_796_326_734_125_614_17;
const PIO2_LO: f64 = 6.077_100_506_506_192_249_32e-11;

// fdlibm's `__kernel_sin` and `__kernel_cos` coefficients, |x| ≤ π/4, lowest
// order first.
const SIN: [f64; 6] = [
    -1.666_666_666_666_663_243_48e-01,
    8.333_333_333_322_489_461_24e-03,
    -1.984_126_982_985_794_931_34e-04,
    2.755_731_370_707_006_767_89e-06,
    -2.505_076_025_340_686_341_95e-08,
    1.589_690_995_211_550_102_21e-10,
];
const COS: [f64; 6] = [
    4.166_666_666_666_660_190_37e-02,
    -1.388_888_888_887_410_957_49e-03,
    2.480_158_728_947_672_941_78e-05,
    -2.755_731_435_139_066_330_35e-07,
    2.087_572_321_298_174_827_90e-09,
    -1.135_964_755_778_819_482_65e-11,
];

/// `(sin x, cos x)`, within 2 ulp of std's.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() > REDUCED_MAX_RAD || x.is_nan() {
        return x.sin_cos(); // large, infinite or NaN
    }
    // The nearest multiple of π/2, rounded half away from zero by truncation
    // (`f64::round` is a libm call on baseline x86-64).
    let n = (x * FRAC_2_PI + 0.5f64.copysign(x)) as i32;
    let nf = f64::from(n);
    let r = (x - nf * PIO2_HI) - nf * PIO2_LO;
    let (s, c) = kernel(r);
    match n & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// fdlibm's kernels without the tail term, `|r| ≤ π/4`.
#[inline]
fn kernel(r: f64) -> (f64, f64) {
    let z = r * r;
    let sin = r + z * r * horner(&SIN, z);
    let q = z * z * horner(&COS, z);
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let cos = w + (((1.0 - w) - hz) + q);
    (sin, cos)
}

/// `c[0] + z (c[1] + z (c[2] + ...))`, written out (a fold costs a few
/// instructions more).
#[inline]
fn horner(c: &[f64; 6], z: f64) -> f64 {
    c[0] + z * (c[1] + z * (c[2] + z * (c[3] + z * (c[4] + z * c[5]))))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units of the last place at the larger of the two magnitudes
    /// (near a zero of the function an absolute ulp of 1 is what any libm gives).
    fn ulps(a: f64, b: f64) -> f64 {
        let scale = a.abs().max(b.abs()).max(f64::MIN_POSITIVE);
        (a - b).abs() / (f64::EPSILON * scale.max(2f64.powi(-30)))
    }

    #[test]
    fn matches_std_across_and_beyond_the_stroke() {
        let (mut worst_s, mut worst_c) = (0.0f64, 0.0f64);
        let n = 2_000_000;
        for k in 0..=n {
            // Dense over [-70, 70]: both branches, every quadrant and its edges.
            let x = -70.0 + 140.0 * k as f64 / n as f64;
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            worst_s = worst_s.max(ulps(s, s0));
            worst_c = worst_c.max(ulps(c, c0));
        }
        assert!(worst_s <= 2.0 && worst_c <= 2.0, "sin {worst_s} ulp, cos {worst_c} ulp");
    }

    #[test]
    fn exact_where_it_matters_and_std_beyond_its_range() {
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        for k in -4..=4 {
            // The quadrant's edges: the multiple of π/2 closest to a float.
            let x = f64::from(k) * std::f64::consts::FRAC_PI_2;
            let ((s, c), (s0, c0)) = (sin_cos(x), x.sin_cos());
            assert!(
                (s - s0).abs() <= 2e-16 && (c - c0).abs() <= 2e-16,
                "{x}: {s} {c} against {s0} {c0}"
            );
        }
        for x in [1e3, -1e6, f64::INFINITY, f64::NAN] {
            let ((s, c), (s0, c0)) = (sin_cos(x), x.sin_cos());
            assert!(s.to_bits() == s0.to_bits() && c.to_bits() == c0.to_bits(), "{x}");
        }
    }
}
