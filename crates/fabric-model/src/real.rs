//! The scalar the shading code is written over: plain `f32`/`f64`, or forward-mode dual
//! numbers carrying partial derivatives with respect to the material parameters.
//!
//! Shading is written once, generic over [`Real`]; the value renderer instantiates it with
//! `f32`, the Jacobian renderer with [`Dual32`], and the tests with `f64` and [`Dual64`] to
//! check derivatives against central finite differences.

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// ⌊x⌋ as an integer: exact for |x| < 2⁶³, saturating beyond and 0 for NaN, as `as` casts
/// are. The shading's cell lookup and noise hashes take it at every sample, and on
/// x86-64's baseline `f64::floor` is a libm call (4 % of a fit's profile, docs/results.md).
#[inline]
pub fn floor_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// A differentiable real number. Comparisons and branches use [`Real::value`]; a branch
/// therefore picks one smooth piece and differentiates it, which is what the guards in the
/// BRDF rely on to keep derivatives finite.
pub trait Real:
    Copy
    + Debug
    + Send
    + Sync
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    /// A constant (zero derivative).
    fn cst(x: f64) -> Self;
    /// The value, without derivatives.
    fn value(self) -> f64;
    fn sqrt(self) -> Self;
    fn exp(self) -> Self;
    /// `exp(x) - 1`, accurate near zero.
    fn expm1(self) -> Self;
    fn ln(self) -> Self;
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    /// `(sin, cos)` together (one evaluation for floats).
    fn sin_cos(self) -> (Self, Self) {
        (self.sin(), self.cos())
    }
    /// `self * c` for a plain constant: cheaper than `self * cst(c)` for duals.
    fn scale(self, c: f64) -> Self;

    fn zero() -> Self {
        Self::cst(0.0)
    }
    fn one() -> Self {
        Self::cst(1.0)
    }
    fn powi(self, n: u32) -> Self {
        let mut r = Self::one();
        for _ in 0..n {
            r *= self;
        }
        r
    }
    /// `max(self, 0)`, differentiated on the chosen side.
    fn pos(self) -> Self {
        if self.value() > 0.0 {
            self
        } else {
            Self::zero()
        }
    }
    fn is_finite(self) -> bool;
}

macro_rules! impl_real_float {
    ($t:ty) => {
        impl Real for $t {
            #[inline(always)]
            fn cst(x: f64) -> Self {
                x as $t
            }
            #[inline(always)]
            fn value(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline(always)]
            fn expm1(self) -> Self {
                <$t>::exp_m1(self)
            }
            #[inline(always)]
            fn ln(self) -> Self {
                <$t>::ln(self)
            }
            #[inline(always)]
            fn sin(self) -> Self {
                <$t>::sin(self)
            }
            #[inline(always)]
            fn cos(self) -> Self {
                <$t>::cos(self)
            }
            #[inline(always)]
            fn sin_cos(self) -> (Self, Self) {
                <$t>::sin_cos(self)
            }
            #[inline(always)]
            fn scale(self, c: f64) -> Self {
                self * c as $t
            }
            #[inline(always)]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
        }
    };
}
impl_real_float!(f32);
impl_real_float!(f64);

macro_rules! define_dual {
    ($name:ident, $t:ty, $doc:literal) => {
        #[doc = $doc]
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub struct $name<const N: usize> {
            pub v: $t,
            pub d: [$t; N],
        }

        impl<const N: usize> $name<N> {
            /// The `i`-th independent variable with value `v`.
            pub fn var(v: f64, i: usize) -> Self {
                let mut d = [0.0; N];
                d[i] = 1.0;
                Self { v: v as $t, d }
            }
            /// Apply the chain rule for a unary function with value `f` and slope `df`.
            #[inline(always)]
            fn chain(self, f: $t, df: $t) -> Self {
                let mut d = self.d;
                for x in d.iter_mut() {
                    *x *= df;
                }
                Self { v: f, d }
            }
        }

        impl<const N: usize> Add for $name<N> {
            type Output = Self;
            #[inline(always)]
            fn add(mut self, o: Self) -> Self {
                self += o;
                self
            }
        }
        impl<const N: usize> AddAssign for $name<N> {
            #[inline(always)]
            fn add_assign(&mut self, o: Self) {
                self.v += o.v;
                for (a, b) in self.d.iter_mut().zip(o.d.iter()) {
                    *a += *b;
                }
            }
        }
        impl<const N: usize> Sub for $name<N> {
            type Output = Self;
            #[inline(always)]
            fn sub(mut self, o: Self) -> Self {
                self -= o;
                self
            }
        }
        impl<const N: usize> SubAssign for $name<N> {
            #[inline(always)]
            fn sub_assign(&mut self, o: Self) {
                self.v -= o.v;
                for (a, b) in self.d.iter_mut().zip(o.d.iter()) {
                    *a -= *b;
                }
            }
        }
        impl<const N: usize> Mul for $name<N> {
            type Output = Self;
            #[inline(always)]
            fn mul(self, o: Self) -> Self {
                let mut d = [0.0; N];
                for i in 0..N {
                    d[i] = self.d[i] * o.v + o.d[i] * self.v;
                }
                Self { v: self.v * o.v, d }
            }
        }
        impl<const N: usize> MulAssign for $name<N> {
            #[inline(always)]
            fn mul_assign(&mut self, o: Self) {
                *self = *self * o;
            }
        }
        impl<const N: usize> Div for $name<N> {
            type Output = Self;
            #[inline(always)]
            fn div(self, o: Self) -> Self {
                let inv = 1.0 / o.v;
                let v = self.v * inv;
                let mut d = [0.0; N];
                for i in 0..N {
                    d[i] = (self.d[i] - v * o.d[i]) * inv;
                }
                Self { v, d }
            }
        }
        impl<const N: usize> Neg for $name<N> {
            type Output = Self;
            #[inline(always)]
            fn neg(self) -> Self {
                self.chain(-self.v, -1.0)
            }
        }

        impl<const N: usize> Real for $name<N> {
            #[inline(always)]
            fn cst(x: f64) -> Self {
                Self {
                    v: x as $t,
                    d: [0.0; N],
                }
            }
            #[inline(always)]
            fn value(self) -> f64 {
                self.v as f64
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                let s = self.v.sqrt();
                // d sqrt at 0 is infinite; callers keep arguments positive, and a zero
                // slope here keeps an exact zero from poisoning the partials with NaN.
                let ds = if s > 0.0 { 0.5 / s } else { 0.0 };
                self.chain(s, ds)
            }
            #[inline(always)]
            fn exp(self) -> Self {
                let e = self.v.exp();
                self.chain(e, e)
            }
            #[inline(always)]
            fn expm1(self) -> Self {
                self.chain(self.v.exp_m1(), self.v.exp())
            }
            #[inline(always)]
            fn ln(self) -> Self {
                self.chain(self.v.ln(), 1.0 / self.v)
            }
            #[inline(always)]
            fn sin(self) -> Self {
                self.chain(self.v.sin(), self.v.cos())
            }
            #[inline(always)]
            fn cos(self) -> Self {
                self.chain(self.v.cos(), -self.v.sin())
            }
            #[inline(always)]
            fn sin_cos(self) -> (Self, Self) {
                let (s, c) = self.v.sin_cos();
                (self.chain(s, c), self.chain(c, -s))
            }
            #[inline(always)]
            fn scale(self, c: f64) -> Self {
                self.chain(self.v * c as $t, c as $t)
            }
            fn is_finite(self) -> bool {
                self.v.is_finite() && self.d.iter().all(|x| x.is_finite())
            }
        }
    };
}

define_dual!(
    Dual32,
    f32,
    "Forward-mode dual number in `f32`: the Jacobian renderer's scalar."
);
define_dual!(
    Dual64,
    f64,
    "Forward-mode dual number in `f64`: used where derivatives are checked."
);

/// Partial derivative `i` of a dual, as `f64`; for plain floats, zero.
pub trait Partials: Real {
    const COUNT: usize;
    fn partial(&self, i: usize) -> f64;
    /// The `i`-th independent variable with value `v` (plain floats ignore `i`).
    fn variable(v: f64, i: usize) -> Self;
}

impl Partials for f32 {
    const COUNT: usize = 0;
    fn partial(&self, _: usize) -> f64 {
        0.0
    }
    fn variable(v: f64, _: usize) -> Self {
        v as f32
    }
}
impl Partials for f64 {
    const COUNT: usize = 0;
    fn partial(&self, _: usize) -> f64 {
        0.0
    }
    fn variable(v: f64, _: usize) -> Self {
        v
    }
}
impl<const N: usize> Partials for Dual32<N> {
    const COUNT: usize = N;
    fn partial(&self, i: usize) -> f64 {
        self.d[i] as f64
    }
    fn variable(v: f64, i: usize) -> Self {
        Self::var(v, i)
    }
}
impl<const N: usize> Partials for Dual64<N> {
    const COUNT: usize = N;
    fn partial(&self, i: usize) -> f64 {
        self.d[i]
    }
    fn variable(v: f64, i: usize) -> Self {
        Self::var(v, i)
    }
}

/// A 3-vector over any [`Real`]: glam covers only `f32`/`f64`, and the shading needs duals.
#[derive(Clone, Copy, Debug)]
pub struct V3<R> {
    pub x: R,
    pub y: R,
    pub z: R,
}

impl<R: Real> V3<R> {
    #[inline(always)]
    pub fn new(x: R, y: R, z: R) -> Self {
        Self { x, y, z }
    }
    pub fn from_f64(v: [f64; 3]) -> Self {
        Self::new(R::cst(v[0]), R::cst(v[1]), R::cst(v[2]))
    }
    #[inline(always)]
    pub fn dot(self, o: Self) -> R {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    #[inline(always)]
    pub fn length_squared(self) -> R {
        self.dot(self)
    }
    #[inline(always)]
    pub fn scale(self, s: R) -> Self {
        Self::new(self.x * s, self.y * s, self.z * s)
    }
    #[inline(always)]
    pub fn plus(self, o: Self) -> Self {
        Self::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
    /// Unit vector, or `fallback` where the length is (numerically) zero.
    #[inline(always)]
    pub fn normalize_or(self, fallback: Self) -> Self {
        let l2 = self.length_squared();
        if l2.value() > 1e-24 {
            self.scale(R::one() / l2.sqrt())
        } else {
            fallback
        }
    }
    pub fn to_f64(self) -> [f64; 3] {
        [self.x.value(), self.y.value(), self.z.value()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_i64_is_floor() {
        let mut xs = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.999_999,
            -2.000_001,
            1e15 + 0.5,
        ];
        xs.extend([
            -1e15 - 0.5,
            4.6e18,
            -4.6e18,
            f64::MAX,
            f64::MIN,
            f64::INFINITY,
        ]);
        let mut z = 0x1234_5678_u64;
        for _ in 0..10_000 {
            z = z
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            xs.push(((z >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2e6);
        }
        for x in xs {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
        assert_eq!(floor_i64(f64::NAN), 0);
    }

    fn check<const N: usize>(f: impl Fn(Dual64<1>) -> Dual64<1>, g: impl Fn(f64) -> f64, x: f64) {
        let d = f(Dual64::<1>::var(x, 0));
        let h = 1e-6;
        let fd = (g(x + h) - g(x - h)) / (2.0 * h);
        assert!((d.v - g(x)).abs() < 1e-12, "value");
        assert!(
            (d.d[0] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
            "{} vs {}",
            d.d[0],
            fd
        );
    }

    #[test]
    fn dual_rules_match_finite_differences() {
        check::<1>(|x| x * x * x, |x| x * x * x, 0.7);
        check::<1>(Real::sqrt, f64::sqrt, 0.3);
        check::<1>(Real::exp, f64::exp, -1.3);
        check::<1>(Real::expm1, f64::exp_m1, 1e-3);
        check::<1>(Real::ln, f64::ln, 2.5);
        check::<1>(|x| Real::sin(x) / Real::cos(x), f64::tan, 0.4);
        check::<1>(
            |x| Dual64::cst(1.0) / (x - Dual64::cst(3.0)),
            |x| 1.0 / (x - 3.0),
            0.4,
        );
        check::<1>(|x| -x.scale(2.5) + x.powi(4), |x| -2.5 * x + x.powi(4), 0.9);
    }

    #[test]
    fn sqrt_of_zero_has_finite_slope() {
        let z = Real::sqrt(Dual32::<2>::var(0.0, 1));
        assert!(z.is_finite());
    }

    #[test]
    fn normalize_falls_back_on_zero() {
        let z = V3::<f64>::new(0.0, 0.0, 0.0);
        let n = z.normalize_or(V3::new(0.0, 0.0, 1.0));
        assert_eq!(n.to_f64(), [0.0, 0.0, 1.0]);
        let v = V3::<f64>::new(3.0, 0.0, 4.0).normalize_or(z);
        assert!((v.x - 0.6).abs() < 1e-15 && (v.z - 0.8).abs() < 1e-15);
    }
}
