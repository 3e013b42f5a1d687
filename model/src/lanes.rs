//! The number types the model's equations are written over: one cell (`f64`) or eight cells
//! side by side in the lanes of a vector ([`Lanes`], with its own exp, ln and sin/cos), so
//! that both run the same arithmetic in the same order. How the two copies of the vector
//! stepper are built and measured: docs/performance.md ("Cell stepping").

use super::exp_table::{EXP2_64THS, LN2_64_HI, LN2_64_LO};
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// Cells per vector in the vector path.
pub const LANE_COUNT: usize = 8;

/// Eight cells' values side by side: the vector path's number type.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C, align(64))]
pub struct Lanes([f64; LANE_COUNT]);

impl Lanes {
    /// The eight values.
    #[inline(always)]
    pub fn to_array(self) -> [f64; LANE_COUNT] {
        self.0
    }

    /// `f` of each lane.
    #[inline(always)]
    fn each(self, f: impl Fn(f64) -> f64) -> Self {
        Self(std::array::from_fn(|i| f(self.0[i])))
    }

    /// `f` of each pair of lanes.
    #[inline(always)]
    fn zip(self, other: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let (a, b) = (self.0, other.0);
        Self(std::array::from_fn(|i| f(a[i], b[i])))
    }

    /// `value` in the lanes where `pick` holds of this vector, `otherwise` elsewhere.
    #[inline(always)]
    fn select(self, pick: impl Fn(f64) -> bool, value: f64, otherwise: Self) -> Self {
        self.zip(otherwise, |x, o| if pick(x) { value } else { o })
    }

    /// The bits of each lane, put through `f` (for exponent arithmetic).
    #[inline(always)]
    fn map_bits(self, f: impl Fn(u64) -> u64) -> Self {
        self.each(|x| f64::from_bits(f(x.to_bits())))
    }

    /// Round to nearest (ties to even) for |x| < 2^51, by the add-and-subtract of
    /// [`ROUND_SHIFT`]: plain additions, which vectorise on every target (`f64::round` needs
    /// SSE4.1).
    #[inline(always)]
    fn round_small(self) -> Self {
        self.each(|x| (x + ROUND_SHIFT) - ROUND_SHIFT)
    }
}

/// 1.5 * 2^52: for an integral-valued |n| < 2^51, `n + ROUND_SHIFT` holds n + 2^51 in its low
/// mantissa bits, and for any |x| < 2^51 `x + ROUND_SHIFT` rounds x to such an n.
const ROUND_SHIFT: f64 = 6_755_399_441_055_744.0;

/// Above this, exp and exp_m1 are +inf: there 64 x / ln 2 rounds to 2^16 and 2^k would
/// overflow. libm's overflows at 709.7827, so the lanes give +inf 0.006 early, where a
/// finite result would be within 0.6 % of the largest double.
const EXP_OVERFLOW: f64 = 709.777;

impl From<[f64; LANE_COUNT]> for Lanes {
    #[inline(always)]
    fn from(values: [f64; LANE_COUNT]) -> Self {
        Self(values)
    }
}

/// Lane-by-lane arithmetic operators, with another vector and with an `f64` on the right.
macro_rules! lane_ops {
    ($($trait:ident $method:ident $assign:ident $assign_method:ident $op:tt),*) => {$(
        impl $trait for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $method(self, rhs: Lanes) -> Lanes {
                self.zip(rhs, |a, b| a $op b)
            }
        }
        impl $trait<f64> for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $method(self, rhs: f64) -> Lanes {
                self.each(|a| a $op rhs)
            }
        }
        impl $assign for Lanes {
            #[inline(always)]
            fn $assign_method(&mut self, rhs: Lanes) {
                *self = *self $op rhs;
            }
        }
    )*};
}

lane_ops!(
    Add add AddAssign add_assign +,
    Sub sub SubAssign sub_assign -,
    Mul mul MulAssign mul_assign *,
    Div div DivAssign div_assign /
);

impl Neg for Lanes {
    type Output = Lanes;
    #[inline(always)]
    fn neg(self) -> Lanes {
        self.each(|a| -a)
    }
}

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
    /// The value in lane `i`, read in place (a vector taken by value to read one lane was
    /// copied whole first: 16 % of a step in the batch's transposition).
    fn lane(&self, i: usize) -> f64;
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
    fn lane(&self, _: usize) -> f64 {
        *self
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

/// 1/k! for k = 2..=6: the Taylor coefficients of e^r - 1 after the first.
const TAYLOR_EXP_M1: [f64; 5] = [0.5, 1.0 / 6.0, 1.0 / 24.0, 1.0 / 120.0, 1.0 / 720.0];

/// ln 2 split so that `k * LN2_HI` is exact for |k| < 2^11: the high part has 11 zero
/// trailing bits.
const LN2_HI: f64 = 0.693_147_180_559_890_3;
const LN2_LO: f64 = 5.497_923_018_708_371e-14;

/// pi/2 in three parts, the first two with 27 zero trailing bits, so that `k * part` is
/// exact for |k| < 2^26 (the reduction of sin/cos): the high bits of pi/2, the next 27, and
/// the rest rounded to double.
const FRAC_PI_2_PARTS: [f64; 3] = [
    1.570_796_310_901_641_8,
    1.589_325_471_229_585_7e-8,
    6.123_233_995_736_766e-17,
];

/// 2 / (2k + 1) for k = 1..=10: the series 2 atanh(s) = 2s + s (2/3 s^2 + 2/5 s^4 + ...).
const ATANH_SERIES: [f64; 10] = {
    let mut c = [0.0; 10];
    let mut k = 0;
    while k < 10 {
        c[k] = 2.0 / (2 * k + 3) as f64;
        k += 1;
    }
    c
};

/// (-1)^(j+1) / (first + 2j)! for j = 0..N: the Taylor coefficients of sin (first = 3) and
/// cos (first = 2) after their leading term, in powers of x^2.
const fn alternating_inverse_factorials<const N: usize>(first: usize) -> [f64; N] {
    let mut c = [0.0; N];
    let mut j = 0;
    while j < N {
        let mut factorial = 1.0;
        let mut k = 2;
        while k <= first + 2 * j {
            factorial *= k as f64;
            k += 1;
        }
        c[j] = if j % 2 == 0 { -1.0 } else { 1.0 } / factorial;
        j += 1;
    }
    c
}

/// Horner's rule: `coefficients[0] + y (coefficients[1] + y (...))`.
#[inline(always)]
fn horner(y: Lanes, coefficients: &[f64]) -> Lanes {
    let (&last, rest) = coefficients.split_last().expect("a polynomial has terms");
    let mut acc = Lanes::splat(last);
    for &c in rest.iter().rev() {
        acc = acc * y + c;
    }
    acc
}

/// The core of exp and exp_m1: with x = (64 k + j) ln 2 / 64 + r, |r| <= ln 2 / 128 (up to
/// rounding), returns (2^k hi_j, 2^k lo_j, e^r - 1), where hi_j + lo_j = 2^(j/64)
/// ([`EXP2_64THS`]) and e^r - 1 is its Taylor polynomial to r^(`degree`).
///
/// Degree 5 leaves 0.0055^6 / 720 (4e-17) relative to e^x, enough for exp; exp_m1, relative
/// to e^r - 1 itself when k = j = 0, takes degree 6 (0.0055^6 / 5040, 6e-18). Beyond
/// [`EXP_OVERFLOW`] or for NaN the lanes hold garbage that [`exp_limits`] replaces: the
/// index is masked to the table and the exponent arithmetic wraps, so nothing there can
/// fault.
#[inline(always)]
fn reduce_exp(x: Lanes, degree: usize) -> (Lanes, Lanes, Lanes) {
    // n = round(64 x / ln 2) by the add-and-subtract of ROUND_SHIFT, which leaves n + 2^51
    // in the low bits of t: j = n mod 64 in the lowest six, k = floor(n / 64) above them.
    let t = x * (64.0 * std::f64::consts::LOG2_E) + ROUND_SHIFT;
    let n = t - ROUND_SHIFT;
    let r = (x - n * LN2_64_HI) - n * LN2_64_LO;
    let (mut s_hi, mut s_lo) = ([0.0; LANE_COUNT], [0.0; LANE_COUNT]);
    for i in 0..LANE_COUNT {
        let bits = t.0[i].to_bits();
        let (hi, lo) = EXP2_64THS[(bits & 63) as usize];
        // (bits >> 6) << 52 is k << 52 (the 2^51 offset and t's exponent shift out): the
        // exponent field of 2^k once 1023 is added.
        let two_k = f64::from_bits(((bits >> 6) << 52).wrapping_add(1023 << 52));
        s_hi[i] = hi * two_k;
        s_lo[i] = lo * two_k;
    }
    let p = (horner(r, &TAYLOR_EXP_M1[..degree - 1]) * r) * r + r;
    (Lanes(s_hi), Lanes(s_lo), p)
}

/// `r`, an exp-like result of `x`, with the lanes below `low` set to `low_value`, those above
/// [`EXP_OVERFLOW`] to +inf, and NaN kept.
#[inline(always)]
fn exp_limits(x: Lanes, r: Lanes, low: f64, low_value: f64) -> Lanes {
    let r = x.select(|x| x < low, low_value, r);
    let r = x.select(|x| x > EXP_OVERFLOW, f64::INFINITY, r);
    x.zip(r, |x, r| if x.is_nan() { x } else { r })
}

impl Real for Lanes {
    const LANES: usize = LANE_COUNT;
    #[inline(always)]
    fn splat(value: f64) -> Self {
        Self([value; LANE_COUNT])
    }
    #[inline(always)]
    fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        Self(std::array::from_fn(f))
    }
    #[inline(always)]
    fn lane(&self, i: usize) -> f64 {
        self.0[i]
    }
    #[inline(always)]
    fn exp(self) -> Self {
        // e^x = 2^k 2^(j/64) (1 + (e^r - 1)), with 2^(j/64) to double precision: a few ulp.
        // Below -708.3 (where 2^k would leave the normal range) the result is 0, not the
        // subnormal or tiny normal libm gives; above EXP_OVERFLOW +inf; NaN stays. The model
        // never comes near either end.
        let (s, _, p) = reduce_exp(self, 5);
        exp_limits(self, s * p + s, -708.3, 0.0)
    }
    #[inline(always)]
    fn exp_m1(self) -> Self {
        // e^x - 1 = (2^k hi_j - 1) + (2^k hi_j (e^r - 1) + 2^k lo_j). The first difference is
        // exact for 2^k hi_j in [1/2, 2] and otherwise at least 1/2 in size, so nothing
        // cancels; lo_j keeps the table's rounding out of small results. For |x| < ln 2 / 128,
        // k = j = 0 and the result is the polynomial alone. Below -40 the result is -1, as
        // e^-40 is under half an ulp of 1: a few ulp everywhere, with no branch.
        let (s, s_lo, p) = reduce_exp(self, 6);
        exp_limits(self, (s - 1.0) + (s * p + s_lo), -40.0, -1.0)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        // x = 2^e m with m in [sqrt(1/2), sqrt 2), f = m - 1 (exact), s = f / (2 + f):
        // ln m = 2 atanh s = f - (f^2/2 - s (f^2/2 + R)), R = s^2 (2/3 + 2/5 s^2 + ...),
        // the series to s^20 (|s| < 0.172: truncation under 1e-17 relative). Subnormal
        // inputs are scaled by 2^54 first.
        const TWO_54: f64 = 18_014_398_509_481_984.0;
        let tiny = self.each(|x| if x < f64::MIN_POSITIVE { x * TWO_54 } else { x });
        let shift = self.each(|x| if x < f64::MIN_POSITIVE { 54.0 } else { 0.0 });
        // The mantissa in [1, 2), and the exponent as an f64 from its bits.
        let m = tiny.map_bits(|b| (b & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
        let e = tiny.map_bits(|b| (b >> 52) | 0x4330_0000_0000_0000)
            - (4_503_599_627_370_496.0 + 1023.0)
            - shift;
        let big = m.each(|m| {
            if m > std::f64::consts::SQRT_2 {
                1.0
            } else {
                0.0
            }
        });
        let m = m.zip(big, |m, b| if b == 1.0 { m * 0.5 } else { m });
        let e = e + big;
        let f = m - 1.0;
        let s = f / (f + 2.0);
        let z = s * s;
        let r = horner(z, &ATANH_SERIES) * z;
        let hfsq = f * f * 0.5;
        let ln_m = f - (hfsq - s * (hfsq + r));
        let ln = e * LN2_HI + (ln_m + e * LN2_LO);
        // ln 0 = -inf, ln of a negative or NaN is NaN, ln +inf = +inf.
        let ln = self.select(|x| x == 0.0, f64::NEG_INFINITY, ln);
        let ln = self.select(|x| x == f64::INFINITY, f64::INFINITY, ln);
        self.select(|x| x.is_nan() || x < 0.0, f64::NAN, ln)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.each(f64::sqrt)
    }
    #[inline(always)]
    fn asinh(self) -> Self {
        // asinh|x| = ln(|x| + sqrt(x^2 + 1)); near 0 the logarithm's argument is 1 + |x| to
        // within an ulp, so the absolute error stays at an ulp (the overpotentials it feeds
        // are absolute quantities). Odd symmetry restores the sign.
        let a = self.abs();
        let r = Real::ln(a + (a * a + 1.0).sqrt());
        r.zip(self, f64::copysign)
    }
    #[inline(always)]
    fn powf(self, e: f64) -> Self {
        // e^(e ln x): the product's rounding adds |e ln x| ulp (a few at the exchange-current
        // arguments); x = 0 gives 0 through e^-inf.
        Real::exp(Real::ln(self) * e)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        // x = k pi/2 + r, |r| <= pi/4, with pi/2 in three parts (exact products for
        // |k| < 2^26, so a few ulp for |x| < 1e7); sin r and cos r by their Taylor series to
        // r^17 and r^18 (truncation under (pi/4)^19 / 19!, 1e-19 relative); the quadrant
        // k mod 4 picks (+-sin r, +-cos r).
        const SIN: [f64; 8] = alternating_inverse_factorials(3);
        const COS: [f64; 9] = alternating_inverse_factorials(2);
        let k = (self * std::f64::consts::FRAC_2_PI).round_small();
        let [p1, p2, p3] = FRAC_PI_2_PARTS;
        let r = ((self - k * p1) - k * p2) - k * p3;
        let z = r * r;
        let sin_r = horner(z, &SIN) * z * r + r;
        let cos_r = horner(z, &COS) * z + 1.0;
        // k mod 4 from the low bits of k + 1.5 * 2^52 (k + 2^51 in the mantissa).
        let quadrant = (k + ROUND_SHIFT).map_bits(|b| (b & 3) | 0x4330_0000_0000_0000)
            - 4_503_599_627_370_496.0;
        let signed = |q: f64, s: f64, c: f64, sin: bool| match (q as u8, sin) {
            (0, true) | (3, false) => s,
            (1, true) | (0, false) => c,
            (2, true) | (1, false) => -s,
            _ => -c,
        };
        let pick = |sin: bool| {
            Self(std::array::from_fn(|i| {
                signed(quadrant.0[i], sin_r.0[i], cos_r.0[i], sin)
            }))
        };
        (pick(true), pick(false))
    }
    #[inline(always)]
    fn abs(self) -> Self {
        self.each(f64::abs)
    }
    #[inline(always)]
    fn max_f64(self, floor: f64) -> Self {
        self.each(|x| if x > floor { x } else { floor })
    }
    #[inline(always)]
    fn min(self, other: Self) -> Self {
        self.zip(other, |a, b| if a < b { a } else { b })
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
        // Every binade, and densely around 1 (the concentration ratios).
        let binades: Vec<f64> = grid(-700.0, 700.0, 4001).iter().map(|e| e.exp()).collect();
        assert!(worst(&binades, 1.0, Real::ln, f64::ln) < 1e-15);
        assert!(worst(&grid(0.5, 2.0, 4001), 1.0, Real::ln, f64::ln) < 1e-15);
        assert!(worst(&grid(-700.0, 700.0, 4001), 0.0, Real::exp, f64::exp) < 1e-15);
        let angles = grid(-6.0, 6.0, 4001);
        assert!(worst(&angles, 1.0, |x| Real::sin_cos(x).0, f64::sin) < 1e-15);
        assert!(worst(&angles, 1.0, |x| Real::sin_cos(x).1, f64::cos) < 1e-15);
    }

    #[test]
    fn exp_overflows_to_infinity_and_underflows_to_zero() {
        let inf = f64::INFINITY;
        let x = [800.0, -800.0, 0.0, inf, -inf, 709.7, -708.0, 709.78];
        let v = Real::exp(Lanes::from(x)).to_array();
        assert_eq!(v[..6], [inf, 0.0, 1.0, inf, 0.0, 709.7f64.exp()]);
        // Near both ends: a few ulp of libm's; past EXP_OVERFLOW +inf.
        assert!((v[6] / (-708f64).exp() - 1.0).abs() < 1e-15);
        assert_eq!(v[7], inf);
        assert!(Real::exp(Lanes::splat(f64::NAN)).lane(0).is_nan());
        let m = Real::exp_m1(Lanes::from([
            800.0, -800.0, 0.0, 709.0, -inf, -40.5, 1e-300, -0.0,
        ]));
        assert_eq!(m.to_array()[..3], [inf, -1.0, 0.0]);
        assert!((m.lane(3) / 709f64.exp_m1() - 1.0).abs() < 1e-15);
        assert_eq!(m.to_array()[4..], [-1.0, -1.0, 1e-300, 0.0]);
        assert!(Real::exp_m1(Lanes::splat(f64::NAN)).lane(0).is_nan());
        let logs = Real::ln(Lanes::from([
            0.0,
            inf,
            -1.0,
            1.0,
            2.0,
            0.5,
            1e-310,
            f64::NAN,
        ]));
        assert_eq!(logs.to_array()[..2], [f64::NEG_INFINITY, inf]);
        assert!(logs.lane(2).is_nan() && logs.lane(3) == 0.0 && logs.lane(7).is_nan());
        assert!((logs.lane(6) / 1e-310f64.ln() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn reduction_constants_split_exactly() {
        let low_bits = |x: f64, n: u32| x.to_bits() & ((1 << n) - 1);
        let [hi, mid, lo] = FRAC_PI_2_PARTS;
        assert_eq!((low_bits(hi, 27), low_bits(mid, 27)), (0, 0));
        assert_eq!(hi + mid, std::f64::consts::FRAC_PI_2);
        assert!((lo - 6.123_233_995_736_766e-17).abs() < 1e-32);
        assert_eq!(low_bits(LN2_HI, 11), 0);
        assert_eq!(LN2_HI + LN2_LO, std::f64::consts::LN_2);
    }

    #[test]
    fn lanes_are_independent() {
        let x = [1.0, -2.0, 3.0, 0.25, -0.5, 6.0, 7.0, f64::NAN];
        let a = Real::asinh(Lanes::from(x));
        let b = Real::asinh(Lanes::from([x[0], x[1], x[2], x[3], x[4], x[5], x[6], 0.5]));
        assert_eq!(a.to_array()[..7], b.to_array()[..7]);
    }
}
