//! Lanes across environments (issue 13): one value per environment of a group of
//! [`LANES`] environments, so that the same operation runs on all of them at once.
//!
//! [`F64s`] is a plain `[f64; LANES]` whose operations are element loops marked
//! `#[inline(always)]`. Called inside [`dispatch`], which runs its closure in a function
//! compiled for the best instruction set of the machine (pulp's `Arch`: AVX-512, AVX2 +
//! FMA, or baseline x86-64 / aarch64), the loops become vector instructions of that set.
//! Every operation is the IEEE operation of each lane on its own: no fused multiply-add
//! (Rust never contracts `a * b + c`), no reassociation and no operation across lanes, so
//! a lane's result is the scalar code's bit for bit whatever the instruction set, the
//! lane it sits in or the other lanes' values (see docs/architecture.md, "Lanes").

pub mod stepper;

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// The arithmetic that `f64` and [`F64s`] share, for code written once for both (the
/// same IEEE operations in the same order, so each lane is the scalar result).
pub(crate) trait Arith:
    Copy
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Mul<f64, Output = Self>
    + From<f64>
{
}

impl<T> Arith for T where
    T: Copy
        + std::ops::Add<Output = T>
        + std::ops::Sub<Output = T>
        + std::ops::Mul<Output = T>
        + std::ops::Mul<f64, Output = T>
        + From<f64>
{
}

/// Environments per lane group: 8 f64 fill one AVX-512 register (two AVX2 ones).
pub const LANES: usize = 8;

/// One f64 per lane.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub struct F64s(pub [f64; LANES]);

/// One flag per lane.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Mask(pub [bool; LANES]);

/// `[f(0), f(1), …]` by a plain loop, `#[inline(always)]`. `std::array::from_fn` goes
/// through `core::array::try_from_fn`, which the compiler may leave out of line: then it
/// runs as baseline code, outside the dispatched instruction set (measured: 6 % of a laned
/// torque step's instructions before this).
#[inline(always)]
pub fn build<T: Copy + Default, const K: usize>(mut f: impl FnMut(usize) -> T) -> [T; K] {
    let mut out = [T::default(); K];
    for (i, o) in out.iter_mut().enumerate() {
        *o = f(i);
    }
    out
}

/// Whether `f(l)` holds for any lane l, as one fold over the lanes (a comparison, a mask
/// move and a test in vector code), not a `Mask` built lane by lane and then searched.
/// For the rare-path tests whose lanes are only visited when one of them holds: the
/// visit calls `f` again per lane.
#[inline(always)]
pub fn any_lane(mut f: impl FnMut(usize) -> bool) -> bool {
    let mut any = false;
    for l in 0..LANES {
        any |= f(l);
    }
    any
}

/// The pairs `pairs` as two arrays (of the first and of the second items), in order.
pub fn unzip<A, B, const K: usize>(pairs: [(A, B); K]) -> ([A; K], [B; K]) {
    let mut second: [Option<B>; K] = std::array::from_fn(|_| None);
    let mut i = 0;
    let first = pairs.map(|(a, b)| {
        second[i] = Some(b);
        i += 1;
        a
    });
    (first, second.map(|b| b.expect("every pair visited")))
}

impl Default for F64s {
    fn default() -> Self {
        Self::splat(0.0)
    }
}

impl From<f64> for F64s {
    #[inline(always)]
    fn from(x: f64) -> Self {
        Self::splat(x)
    }
}

impl F64s {
    /// The same value in every lane.
    #[inline(always)]
    pub fn splat(x: f64) -> Self {
        Self([x; LANES])
    }

    /// Lane `l` from `f(l)`.
    #[inline(always)]
    pub fn from_fn(f: impl FnMut(usize) -> f64) -> Self {
        Self(build(f))
    }

    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Self(build(|l| f(self.0[l])))
    }

    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        Self(build(|l| f(self.0[l], o.0[l])))
    }

    #[inline(always)]
    fn test(self, f: impl Fn(f64) -> bool) -> Mask {
        Mask(build(|l| f(self.0[l])))
    }

    #[inline(always)]
    pub fn abs(self) -> Self {
        self.map(f64::abs)
    }

    /// √x (IEEE, correctly rounded), lane by lane.
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }

    /// `f64::max` with `o`, lane by lane (a NaN lane gives `o`).
    #[inline(always)]
    pub fn max(self, o: f64) -> Self {
        self.map(|a| a.max(o))
    }

    /// `f64::clamp` to [`lo`, `hi`], lane by lane (a NaN lane stays NaN).
    #[inline(always)]
    pub fn clamp(self, lo: f64, hi: f64) -> Self {
        self.map(|a| a.clamp(lo, hi))
    }

    /// Lanes that are not finite (NaN or ±∞).
    #[inline(always)]
    pub fn not_finite(self) -> Mask {
        self.test(|x| !x.is_finite())
    }

    /// Lanes where any of `xs` is not finite: Σ x·0 is ±0 where every x is finite and
    /// NaN where one is not, so one test per lane instead of one per entry.
    #[inline(always)]
    pub fn any_not_finite(xs: &[F64s]) -> Mask {
        let mut probe = F64s::splat(0.0);
        for x in xs {
            probe += *x * 0.0;
        }
        probe.test(f64::is_nan)
    }

    /// Lanes that are NaN or ≤ 0 (a pivot that is not positive).
    #[inline(always)]
    pub fn not_positive(self) -> Mask {
        self.test(|x| x.is_nan() || x <= 0.0)
    }

    #[inline(always)]
    pub fn gt(self, o: Self) -> Mask {
        Mask(build(|l| self.0[l] > o.0[l]))
    }

    #[inline(always)]
    pub fn lt(self, o: Self) -> Mask {
        Mask(build(|l| self.0[l] < o.0[l]))
    }

    #[inline(always)]
    pub fn ne(self, o: Self) -> Mask {
        Mask(build(|l| self.0[l] != o.0[l]))
    }

    /// `a` where `m` is set, else `b`, lane by lane (the chosen value's bits, NaN payloads
    /// and signed zeros included).
    // (By bit operations on a mask of all ones or zeros: the compiler vectorises them;
    // written as `if m { a } else { b }` per lane, it chose between the lanes' addresses
    // with a scalar `cmov` per lane.)
    #[inline(always)]
    pub fn select(m: Mask, a: Self, b: Self) -> Self {
        Self(build(|l| {
            let set = u64::from(m.0[l]).wrapping_neg();
            f64::from_bits((a.0[l].to_bits() & set) | (b.0[l].to_bits() & !set))
        }))
    }
}

impl Mask {
    #[inline(always)]
    pub fn any(self) -> bool {
        self.0.iter().any(|&b| b)
    }
}

impl std::ops::BitOr for Mask {
    type Output = Mask;
    #[inline(always)]
    fn bitor(self, o: Mask) -> Mask {
        Mask(build(|l| self.0[l] | o.0[l]))
    }
}

impl std::ops::BitAnd for Mask {
    type Output = Mask;
    #[inline(always)]
    fn bitand(self, o: Mask) -> Mask {
        Mask(build(|l| self.0[l] & o.0[l]))
    }
}

macro_rules! binary {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for F64s {
            type Output = F64s;
            #[inline(always)]
            fn $f(self, o: F64s) -> F64s {
                self.zip(o, |a, b| a $op b)
            }
        }
        impl $tr<f64> for F64s {
            type Output = F64s;
            #[inline(always)]
            fn $f(self, o: f64) -> F64s {
                self.map(|a| a $op o)
            }
        }
        impl $tr<F64s> for f64 {
            type Output = F64s;
            #[inline(always)]
            fn $f(self, o: F64s) -> F64s {
                o.map(|b| self $op b)
            }
        }
    };
}

binary!(Add, add, +);
binary!(Sub, sub, -);
binary!(Mul, mul, *);
binary!(Div, div, /);

impl AddAssign for F64s {
    #[inline(always)]
    fn add_assign(&mut self, o: F64s) {
        *self = *self + o;
    }
}

impl SubAssign for F64s {
    #[inline(always)]
    fn sub_assign(&mut self, o: F64s) {
        *self = *self - o;
    }
}

impl Neg for F64s {
    type Output = F64s;
    #[inline(always)]
    fn neg(self) -> F64s {
        self.map(|a| -a)
    }
}

/// Run `op` compiled for the best instruction set this CPU has (pulp's runtime dispatch).
///
/// `op` is a [`pulp::WithSimd`] whose `with_simd` is `#[inline(always)]`, as is
/// everything it calls: only code inlined into the dispatched function is compiled for the
/// instruction set. (A closure is a `WithSimd` too, but its body is a function of its own
/// that is not inlined there, so it runs as baseline code whatever the machine.)
#[inline(always)]
pub fn dispatch<Op: pulp::WithSimd>(op: Op) -> Op::Output {
    pulp::Arch::new().dispatch(op)
}

/// The instruction set [`dispatch`] runs on this machine: "avx512", "avx2" or "scalar".
pub fn instruction_set() -> &'static str {
    match pulp::Arch::new() {
        #[cfg(target_arch = "x86_64")]
        pulp::Arch::V4(_) => "avx512",
        #[cfg(target_arch = "x86_64")]
        pulp::Arch::V3(_) => "avx2",
        _ => "scalar",
    }
}

/// The instruction sets [`dispatch_as`] can run on this machine, best first.
pub fn instruction_sets() -> Vec<&'static str> {
    let mut out = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        if pulp::x86::V4::try_new().is_some() {
            out.push("avx512");
        }
        if pulp::x86::V3::try_new().is_some() {
            out.push("avx2");
        }
    }
    out.push("scalar");
    out
}

/// [`dispatch`] on a named instruction set (one of [`instruction_sets`]), for tests and
/// benchmarks that compare them; `None` if this machine lacks it or the name is unknown.
#[inline(always)]
pub fn dispatch_as<Op: pulp::WithSimd>(isa: &str, op: Op) -> Option<Op::Output> {
    match isa {
        #[cfg(target_arch = "x86_64")]
        "avx512" => pulp::x86::V4::try_new().map(|s| pulp::Simd::vectorize(s, op)),
        #[cfg(target_arch = "x86_64")]
        "avx2" => pulp::x86::V3::try_new().map(|s| pulp::Simd::vectorize(s, op)),
        "scalar" => Some(pulp::Simd::vectorize(pulp::Scalar::new(), op)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn operations_are_the_scalar_ones_lane_by_lane() {
        let a = F64s::from_fn(|l| (l as f64 - 3.5) * 0.37);
        let b = F64s::from_fn(|l| 1.0 / (l as f64 + 0.25));
        for isa in instruction_sets() {
            let got = dispatch_as(isa, || {
                (a * b + a / b - (-a).abs(), F64s::select(a.gt(b), a, b))
            })
            .unwrap();
            for l in 0..LANES {
                let (x, y) = (a.0[l], b.0[l]);
                assert_eq!(
                    got.0 .0[l].to_bits(),
                    (x * y + x / y - (-x).abs()).to_bits()
                );
                assert_eq!(got.1 .0[l], if x > y { x } else { y });
            }
        }
    }
}
