//! The number types the model's equations are written over: one cell (`f64`) or several
//! cells side by side in the lanes of a SIMD vector ([`Lanes`]).
//!
//! The equations of the particle, electrolyte and cell modules are generic over [`Real`], so
//! the scalar path and the vector path run the same arithmetic in the same order; they
//! differ only in how the transcendental functions are evaluated. `f64` uses the platform's
//! libm (today's scalar path, bit for bit). [`Lanes`] is `wide::f64x4`, which compiles to
//! two SSE2 registers on the baseline x86-64 target (portable, no runtime detection needed)
//! and to one AVX register when the binary is built with AVX enabled; its exp, ln and
//! sin/cos are polynomial approximations accurate to a few ulp, evaluated on every lane at
//! once instead of one libm call per value.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};
use wide::{CmpEq, CmpGt, CmpLt};

/// Cells per vector in the vector path.
pub const LANE_COUNT: usize = 4;

/// Four cells' values side by side: the vector path's number type.
pub type Lanes = wide::f64x4;

/// A real number, or several independent ones in lanes, with the functions the model needs.
///
/// Every operation acts on each lane independently, so a lane's result never depends on
/// what the other lanes hold.
pub trait Real:
    Copy
    + Debug
    + Default
    + Send
    + Sync
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
{
    /// Number of lanes.
    const LANES: usize;
    /// Every lane set to `value`.
    fn splat(value: f64) -> Self;
    /// Lane `i` set to `f(i)`.
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self;
    /// The value in lane `i`.
    fn lane(self, i: usize) -> f64;
    /// `f` applied lane by lane (for user tables, which have no vector form).
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Self::from_fn(|i| f(self.lane(i)))
    }
    /// e^x.
    fn exp(self) -> Self;
    /// e^x - 1, accurate also for small x.
    fn exp_m1(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Inverse hyperbolic sine.
    fn asinh(self) -> Self;
    /// x^e for a constant exponent.
    fn powf(self, e: f64) -> Self;
    /// (sin x, cos x).
    fn sin_cos(self) -> (Self, Self);
    /// |x|.
    fn abs(self) -> Self;
    /// The larger of each lane and `floor`.
    fn max_f64(self, floor: f64) -> Self;
    /// The smaller of the two, lane by lane.
    fn min(self, other: Self) -> Self;
}

impl Real for f64 {
    const LANES: usize = 1;
    #[inline]
    fn splat(value: f64) -> Self {
        value
    }
    #[inline]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        f(0)
    }
    #[inline]
    fn lane(self, _: usize) -> f64 {
        self
    }
    #[inline]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline]
    fn exp_m1(self) -> Self {
        f64::exp_m1(self)
    }
    #[inline]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline]
    fn asinh(self) -> Self {
        f64::asinh(self)
    }
    #[inline]
    fn powf(self, e: f64) -> Self {
        f64::powf(self, e)
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
    #[inline]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline]
    fn max_f64(self, floor: f64) -> Self {
        f64::max(self, floor)
    }
    #[inline]
    fn min(self, other: Self) -> Self {
        f64::min(self, other)
    }
}

/// 1/k! for k = 2..=13: the Taylor coefficients of e^y - 1 after the first.
const INV_FACTORIALS: [f64; 12] = {
    let mut c = [0.0; 12];
    let mut f = 1.0;
    let mut k = 0;
    while k < 12 {
        f *= (k + 2) as f64;
        c[k] = 1.0 / f;
        k += 1;
    }
    c
};

/// ln 2 split so that `k * LN2_HI` is exact for |k| < 2^11: the high part has 11 zero
/// trailing bits.
const LN2_HI: f64 = 0.693_147_180_559_890_3;
const LN2_LO: f64 = 5.497_923_018_708_371e-14;

impl Real for Lanes {
    const LANES: usize = LANE_COUNT;
    #[inline]
    fn splat(value: f64) -> Self {
        Lanes::splat(value)
    }
    #[inline]
    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
        Lanes::from([f(0), f(1), f(2), f(3)])
    }
    #[inline]
    fn lane(self, i: usize) -> f64 {
        self.as_array_ref()[i]
    }
    #[inline]
    fn exp(self) -> Self {
        // wide returns 0 beyond |x| = 708.39 on both sides; overflow must give +inf, as libm.
        // And NaN must stay NaN (wide maps it to 0), so that a broken state is caught.
        let e = self
            .cmp_gt(Lanes::splat(708.39))
            .blend(Lanes::splat(f64::INFINITY), Lanes::exp(self));
        self.is_nan().blend(self, e)
    }
    #[inline]
    fn exp_m1(self) -> Self {
        // x = k ln 2 + y with |y| <= ln 2 / 2, so e^x - 1 = 2^k (e^y - 1) + (2^k - 1). e^y - 1
        // is its Taylor polynomial to y^13: the truncation is under 0.35^13 / 14! (1.2e-17)
        // relative. 2^k - 1 is exact for the k that occur (below -40 the result is -1, as
        // e^-40 is under half an ulp of 1), and for |x| < ln 2 / 2, k = 0 and nothing
        // cancels: a few ulp everywhere, with one polynomial and no branch.
        let k = (self * std::f64::consts::LOG2_E)
            .round()
            .max(Lanes::splat(-60.0))
            .min(Lanes::splat(1023.0));
        let y = k.mul_neg_add(Lanes::splat(LN2_HI), self);
        let y = k.mul_neg_add(Lanes::splat(LN2_LO), y);
        let mut poly = Lanes::splat(INV_FACTORIALS[11]);
        for &c in INV_FACTORIALS[..11].iter().rev() {
            poly = poly.mul_add(y, Lanes::splat(c));
        }
        let e_y_m1 = (poly * y).mul_add(y, y);
        // 2^k from its exponent bits: k + 1023 + 2^52 holds k + 1023 in its low bits.
        let biased = k + (1023.0 + 4_503_599_627_370_496.0);
        let two_k: Lanes = bytemuck::cast(bytemuck::cast::<_, wide::u64x4>(biased) << 52);
        let r = e_y_m1.mul_add(two_k, two_k - 1.0);
        let r = self
            .cmp_lt(Lanes::splat(-40.0))
            .blend(Lanes::splat(-1.0), r);
        let r = self
            .cmp_gt(Lanes::splat(709.78))
            .blend(Lanes::splat(f64::INFINITY), r);
        self.is_nan().blend(self, r)
    }
    #[inline]
    fn ln(self) -> Self {
        // wide's ln writes x = m 2^e with m in [sqrt(1/2), sqrt 2] and adds e ln 2 in two
        // parts, but its low part is the single-precision -2.12194440e-4, 5.47e-14 above the
        // double value: every binade away from 1 adds 5.47e-14. Take e back out of the result
        // (round(log2 x); off by one only within an ulp of a half-binade, where the error
        // stays as before) and subtract that excess.
        const LOW_PART_EXCESS: f64 = -2.12194440e-4 - -0.000_212_194_440_054_690_58;
        let approx = Lanes::ln(self);
        let binades = (approx * std::f64::consts::LOG2_E).round();
        let corrected = binades.mul_neg_add(Lanes::splat(LOW_PART_EXCESS), approx);
        let ln = approx.is_finite().blend(corrected, approx);
        // wide gives NaN at 0; libm's -inf keeps the sign of a vanishing concentration.
        self.cmp_eq(Lanes::splat(0.0))
            .blend(Lanes::splat(f64::NEG_INFINITY), ln)
    }
    #[inline]
    fn sqrt(self) -> Self {
        Lanes::sqrt(self)
    }
    #[inline]
    fn asinh(self) -> Self {
        // asinh|x| = ln(|x| + sqrt(x^2 + 1)); near 0 the logarithm's argument is 1 + |x| to
        // within an ulp, so the absolute error stays at an ulp (the overpotentials it feeds
        // are absolute quantities). Odd symmetry restores the sign.
        let a = self.abs();
        let r = Real::ln(a + (a * a + 1.0).sqrt());
        r.copysign(self)
    }
    #[inline]
    fn powf(self, e: f64) -> Self {
        Lanes::powf(self, e)
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        Lanes::sin_cos(self)
    }
    #[inline]
    fn abs(self) -> Self {
        Lanes::abs(self)
    }
    #[inline]
    fn max_f64(self, floor: f64) -> Self {
        Lanes::max(self, Lanes::splat(floor))
    }
    #[inline]
    fn min(self, other: Self) -> Self {
        Lanes::min(self, other)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Largest error of the vector form against libm over `xs`, relative to
    /// `max(|libm|, floor)`: relative for `floor` 0, absolute where |libm| < `floor`.
    fn worst(
        xs: &[f64],
        floor: f64,
        vector: impl Fn(Lanes) -> Lanes,
        libm: impl Fn(f64) -> f64,
    ) -> f64 {
        xs.chunks_exact(LANE_COUNT)
            .flat_map(|c| {
                let v = vector(Lanes::from_fn(|i| c[i]));
                (0..LANE_COUNT).map(move |i| (c[i], v.lane(i)))
            })
            .map(|(x, got)| {
                let want = libm(x);
                (got - want).abs() / want.abs().max(floor).max(f64::MIN_POSITIVE)
            })
            .fold(0.0, f64::max)
    }

    fn grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
            .collect()
    }

    // Tolerances: a few ulp (2.2e-16) for the polynomial kernels; the bounds stated in the
    // implementations for the compositions (asinh near 0).
    #[test]
    fn vector_functions_agree_with_libm() {
        let wide_range = grid(-40.0, 40.0, 4001);
        assert!(worst(&wide_range, 0.0, Real::exp, f64::exp) < 1e-15);
        // ln near 1 is an absolute quantity; elsewhere relative. asinh likewise.
        let positive = grid(1e-6, 1e4, 4001);
        assert!(worst(&positive, 1.0, Real::ln, f64::ln) < 1e-15);
        assert!(worst(&wide_range, 1.0, Real::asinh, f64::asinh) < 1e-15);
        let tiny: Vec<f64> = grid(-1.0, 1.0, 4001).iter().map(|x| x * 1e-6).collect();
        assert!(worst(&tiny, 0.0, Real::exp_m1, f64::exp_m1) < 1e-15);
        assert!(worst(&grid(-3.0, 3.0, 4001), 0.0, Real::exp_m1, f64::exp_m1) < 1e-15);
        // The particle modes' range (every mode, any step) and beyond the -40 cut.
        assert!(worst(&grid(-60.0, 40.0, 4001), 0.0, Real::exp_m1, f64::exp_m1) < 1e-15);
        let pow = worst(&positive, 0.0, |x| Real::powf(x, 0.37), |x| x.powf(0.37));
        assert!(pow < 1e-15, "{pow:e}");
        let angles = grid(0.0, 6.0, 4001);
        assert!(worst(&angles, 1.0, |x| Real::sin_cos(x).0, f64::sin) < 1e-15);
        assert!(worst(&angles, 1.0, |x| Real::sin_cos(x).1, f64::cos) < 1e-15);
    }

    #[test]
    fn exp_overflows_to_infinity_and_underflows_to_zero() {
        let v = Real::exp(Lanes::from([800.0, -800.0, 0.0, f64::INFINITY]));
        assert_eq!(v.to_array(), [f64::INFINITY, 0.0, 1.0, f64::INFINITY]);
        assert!(Real::exp(Lanes::splat(f64::NAN)).lane(0).is_nan());
        let m = Real::exp_m1(Lanes::from([800.0, -800.0, 0.0, 709.0]));
        assert_eq!(m.to_array()[..3], [f64::INFINITY, -1.0, 0.0]);
        assert!((m.lane(3) / 709f64.exp_m1() - 1.0).abs() < 1e-15);
        assert!(Real::exp_m1(Lanes::splat(f64::NAN)).lane(0).is_nan());
        let logs = Real::ln(Lanes::from([0.0, f64::INFINITY, -1.0, 1.0]));
        assert_eq!(logs.to_array()[..2], [f64::NEG_INFINITY, f64::INFINITY]);
        assert!(logs.lane(2).is_nan() && logs.lane(3) == 0.0);
    }

    #[test]
    fn lanes_are_independent() {
        let a = Real::asinh(Lanes::from([1.0, -2.0, 3.0, f64::NAN]));
        let b = Real::asinh(Lanes::from([1.0, -2.0, 3.0, 0.5]));
        assert_eq!(a.to_array()[..3], b.to_array()[..3]);
    }
}
