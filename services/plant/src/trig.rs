//! `sin_cos` for the cam angles, without a call into libm.
//!
//! The time step takes the sine and cosine of every working cam's angle; glibc's
//! `sincos` is a call that handles any argument and rounding mode, some 115
//! instructions each, 6 % of a step. The angles lie within a few radians of the
//! stroke, where fdlibm's reduction by `π/2` (`π/2` in three parts, the rounding
//! of the reduced angle carried as a tail) and its minimax kernels (the ones most
//! libms descend from) give the same result to within an ulp, relative, also at
//! the multiples of `π/2` the stroke ends on, for about 85. Outside
//! `|x| ≤ REDUCED_MAX_RAD` it is std's.

// fdlibm's constants as it prints them (21 digits); each is the f64 it uses.
#![allow(clippy::excessive_precision)]

use std::f64::consts::FRAC_2_PI;

/// Reduced angles smaller than this take fdlibm's second round (tested: within an
/// ulp either way, on both sides of it).
const CANCELLATION_RAD: f64 = 1.0 / 1024.0;
/// Largest argument reduced here; beyond it, std's `sin_cos` (a cam angle is never
/// near it: the stroke is `[0, π]`).
const REDUCED_MAX_RAD: f64 = 64.0;
/// Below this `sin x = x` and `cos x = 1` once rounded (fdlibm's 2^-27).
const TINY_RAD: f64 = 7.450_580_596_923_828e-9;
/// `π/2` as fdlibm's `pio2_1 + pio2_1t`, and as `pio2_1 + pio2_2 + pio2_2t`: the
/// first two of 33 bits each, so their multiples by `n < 2^20` are exact; the
/// three agree with `π/2` to 1e-37.
const PIO2_1: f64 = 1.570_796_326_734_125_614_17;
const PIO2_1T: f64 = 6.077_100_506_506_192_249_32e-11;
const PIO2_2: f64 = 6.077_100_506_303_965_976_60e-11;
const PIO2_2T: f64 = 2.022_266_248_795_950_631_54e-21;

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

/// `(sin x, cos x)`, within an ulp of std's.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() > REDUCED_MAX_RAD || x.is_nan() {
        return x.sin_cos(); // large, infinite or NaN
    }
    if x.abs() < TINY_RAD {
        return (x, 1.0); // keeps the sign of a zero
    }
    // The nearest multiple of π/2, rounded half away from zero by truncation
    // (`f64::round` is a libm call on baseline x86-64).
    let n = (x * FRAC_2_PI + 0.5f64.copysign(x)) as i32;
    let nf = f64::from(n);
    let t = x - nf * PIO2_1;
    let r = t - nf * PIO2_1T;
    let (s, c) = if r.abs() >= CANCELLATION_RAD {
        kernel(r, 0.0)
    } else {
        // Near a multiple of π/2 (the stroke's ends) the reduced angle is a
        // difference of nearly equal numbers: fdlibm's second round keeps the
        // third part of π/2 and the subtraction's rounding as a tail.
        let w = nf * PIO2_2;
        let r = t - w;
        let w = nf * PIO2_2T - ((t - r) - w);
        let head = r - w;
        kernel(head, (r - head) - w)
    };
    match n & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// fdlibm's kernels of `r + y`, `|r| ≤ π/4`, `y` the tail below `r`'s last bit.
#[inline]
fn kernel(r: f64, y: f64) -> (f64, f64) {
    let z = r * r;
    let v = z * r;
    let p = SIN[1] + z * (SIN[2] + z * (SIN[3] + z * (SIN[4] + z * SIN[5])));
    let sin = r - ((z * (0.5 * y - v * p) - y) - v * SIN[0]);
    let q = z * (COS[0] + z * (COS[1] + z * (COS[2] + z * (COS[3] + z * (COS[4] + z * COS[5])))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let cos = w + (((1.0 - w) - hz) + (z * q - r * y));
    (sin, cos)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units of the last place of std's value (relative, also where
    /// the function is near a zero).
    fn ulps(a: f64, b: f64) -> f64 {
        (a - b).abs() / (f64::EPSILON * b.abs().max(f64::MIN_POSITIVE))
    }

    fn worst(xs: impl Iterator<Item = f64>) -> (f64, f64) {
        xs.fold((0.0f64, 0.0f64), |(ws, wc), x| {
            let ((s, c), (s0, c0)) = (sin_cos(x), x.sin_cos());
            (ws.max(ulps(s, s0)), wc.max(ulps(c, c0)))
        })
    }

    #[test]
    fn within_an_ulp_across_and_beyond_the_stroke() {
        // Dense over [-70, 70]: both branches, every quadrant and its edges.
        let n = 2_000_000;
        let (s, c) = worst((0..=n).map(|k| -70.0 + 140.0 * f64::from(k) / f64::from(n)));
        assert!(s <= 1.0 && c <= 1.0, "sin {s} ulp, cos {c} ulp");
    }

    #[test]
    fn within_an_ulp_next_to_the_multiples_of_half_pi() {
        // The stroke ends on 0 and π: there sin is a difference of nearly equal
        // numbers, which a reduction in two parts gets only to 1e-26 absolute.
        let near = (-40..=40).flat_map(|k| {
            let x = f64::from(k) * std::f64::consts::FRAC_PI_2;
            let (up, down) = (x.next_up(), x.next_down());
            [x, up, up.next_up(), down, down.next_down()]
        });
        let (s, c) = worst(near.filter(|x| *x != 0.0));
        assert!(s <= 1.0 && c <= 1.0, "sin {s} ulp, cos {c} ulp");
        assert_eq!(sin_cos(std::f64::consts::PI).0, std::f64::consts::PI.sin());
        // Both rounds, next to where one hands over to the other.
        let edge = (-8..=8).flat_map(|k| {
            let x = f64::from(k) * std::f64::consts::FRAC_PI_2;
            (-400..=400).map(move |i| x + f64::from(i) / 400.0 * 1.5 * CANCELLATION_RAD)
        });
        let (s, c) = worst(edge.filter(|x| *x != 0.0));
        assert!(s <= 1.0 && c <= 1.0, "at the hand-over: sin {s} ulp, cos {c} ulp");
    }

    #[test]
    fn std_bit_for_bit_at_zero_tiny_and_beyond_its_range() {
        for x in [
            0.0,
            -0.0,
            1e-300,
            -1e-12,
            1e3,
            -1e6,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ] {
            let ((s, c), (s0, c0)) = (sin_cos(x), x.sin_cos());
            assert!(
                s.to_bits() == s0.to_bits() && c.to_bits() == c0.to_bits(),
                "{x}: {s} {c} against {s0} {c0}"
            );
        }
    }
}
