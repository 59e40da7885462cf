//! Trigonometry of the hot paths, equal to libm to rounding and cheaper where its
//! arguments allow: the plant's sin/cos without branches, so that it runs on lanes; a
//! cache of sin/cos for the controller's angles, which move little between calls; and
//! small-angle series of atan2 and asin (each falls back to libm outside its range).

use crate::lanes::{any_lane, Arith, F64s, LANES};

/// sin and cos of `K` angles, each near the value last computed in full: by the angle
/// addition formulas with a Taylor series for the small difference d (|d| ≤ 1/16, series
/// truncated below 1e-20), equal to `sin_cos` to rounding. The controller's resolutions of
/// one reference period evaluate joint angles (and the tool line's turn) within a few
/// milliradians of each other, so almost every evaluation takes the short path.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct TrigCache<const K: usize> {
    #[serde(with = "serde_big_array::BigArray")]
    angle: [f64; K],
    #[serde(with = "serde_big_array::BigArray")]
    sin: [f64; K],
    #[serde(with = "serde_big_array::BigArray")]
    cos: [f64; K],
}

impl<const K: usize> Default for TrigCache<K> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const K: usize> TrigCache<K> {
    pub fn new() -> Self {
        Self {
            angle: [f64::NAN; K],
            sin: [0.0; K],
            cos: [1.0; K],
        }
    }

    /// (sin x, cos x) for slot `k` (< K).
    #[inline]
    pub fn sin_cos(&mut self, k: usize, x: f64) -> (f64, f64) {
        let d = x - self.angle[k];
        if d.abs() <= 0.0625 {
            let (sd, cd) = sin_cos_series(d);
            let (sa, ca) = (self.sin[k], self.cos[k]);
            (sa * cd + ca * sd, ca * cd - sa * sd)
        } else {
            let (s, c) = x.sin_cos();
            self.angle[k] = x;
            self.sin[k] = s;
            self.cos[k] = c;
            (s, c)
        }
    }

    /// Slot `k`'s cached (angle, sin, cos) (for the lanes, which keep a copy).
    #[inline(always)]
    pub(crate) fn slot(&self, k: usize) -> (f64, f64, f64) {
        (self.angle[k], self.sin[k], self.cos[k])
    }

    /// Set slot `k` to (angle, sin, cos), as [`Self::slot`] returns them.
    #[inline(always)]
    pub(crate) fn set_slot(&mut self, k: usize, (angle, sin, cos): (f64, f64, f64)) {
        self.angle[k] = angle;
        self.sin[k] = sin;
        self.cos[k] = cos;
    }
}

/// Beyond this |x| (rad) [`sin_cos`] takes libm: below it, n = round(2x/π) has at most 16
/// bits, so the products n·(π/2)₁ and n·(π/2)₂ of the reduction are exact.
const REDUCED_MAX: f64 = 65536.0;

/// (sin x, cos x), within 1 ulp of libm for |x| ≤ 20 and 2 ulp for |x| ≤ 65536 (measured
/// in the tests), libm itself beyond that and for NaN and ±∞. The plant's kinematics take
/// their joint rotations from it: its reduced path has no branch on the argument, so
/// `sin_cos_lanes` runs it on every lane at once, and each lane is this function's
/// result bit for bit. (libm's `sin_cos` was about 110 instructions per call, 120 calls
/// per controller-mode env step: 7 % of a `residual` step's instructions.)
///
/// The method is fdlibm's (FreeBSD msun's `e_rem_pio2.c`, `k_sin.c` and `k_cos.c`, which
/// the `libm` crate and musl also use): x = n·π/2 + r with π/2 in three parts (Cody and
/// Waite), then its minimax polynomials for sin r and cos r on |r| ≤ π/4, without the
/// reduced argument's tail (which costs at most the second ulp), and the quadrant n mod 4
/// by sign flips and a swap. The `libm` crate's own `sincos` branches on the argument's
/// size and quadrant, so it cannot run on lanes.
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if beyond_reduction(x) {
        x.sin_cos()
    } else {
        reduced_sin_cos(x)
    }
}

/// [`sin_cos`]'s reduced path, for any x (valid for |x| ≤ `REDUCED_MAX`): the reduction,
/// the kernels and the quadrant, without a branch.
#[inline(always)]
fn reduced_sin_cos(x: f64) -> (f64, f64) {
    let (t, r) = reduce(x);
    let (s, c) = kernels(r);
    quadrant(t, r, s, c)
}

/// Whether [`sin_cos`] takes libm for x: `!(|x| <= max)`, so that a NaN does.
#[inline(always)]
fn beyond_reduction(x: f64) -> bool {
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    let out = !(x.abs() <= REDUCED_MAX);
    out
}

/// [`sin_cos`] of each lane.
#[inline(always)]
pub(crate) fn sin_cos_lanes(x: F64s) -> (F64s, F64s) {
    // One loop over the lanes of the whole scalar chain, which the compiler vectorizes
    // as one body in registers (as `F64s` operations, one array per step, it cost about
    // 415 instructions per eight-lane call instead of about 115 on AVX2).
    let (mut s, mut c) = (F64s::splat(0.0), F64s::splat(1.0));
    for l in 0..LANES {
        (s.0[l], c.0[l]) = reduced_sin_cos(x.0[l]);
    }
    if any_lane(|l| beyond_reduction(x.0[l])) {
        for l in 0..LANES {
            if beyond_reduction(x.0[l]) {
                (s.0[l], c.0[l]) = x.0[l].sin_cos();
            }
        }
    }
    (s, c)
}

/// (t, r): t = 2x/π + 1.5·2⁵², whose low mantissa bits are n = round(2x/π), and
/// r = x − n·π/2 (π/2 as 31 + 32 bits and a rounded tail: the first two products are
/// exact for |n| < 2¹⁶, and the first two differences exact where r is small).
#[inline(always)]
fn reduce<T: Arith>(x: T) -> (T, T) {
    const MAGIC: f64 = 6755399441055744.0; // 1.5·2⁵²: adding it rounds to an integer
    const PIO2_1: f64 = f64::from_bits(0x3FF921FB_54400000); // the first 31 bits of π/2
    const PIO2_2: f64 = f64::from_bits(0x3DD0B461_1A600000); // the next 32 bits
    const PIO2_2T: f64 = f64::from_bits(0x3BA3198A_2E037073); // π/2 − PIO2_1 − PIO2_2, rounded
    let t = x * std::f64::consts::FRAC_2_PI + T::from(MAGIC);
    let n = t - T::from(MAGIC);
    let r = x - n * PIO2_1 - n * PIO2_2 - n * PIO2_2T;
    (t, r)
}

/// (sin r, cos r) for |r| ≤ π/4 (a little past it where 2x/π rounds near a half):
/// fdlibm's `__kernel_sin` and `__kernel_cos` with a zero tail.
#[inline(always)]
fn kernels<T: Arith>(r: T) -> (T, T) {
    const S: [f64; 6] = [
        f64::from_bits(0xBFC55555_55555549), // -1.66666666666666324e-01
        f64::from_bits(0x3F811111_1110F8A6), // 8.33333333332248946e-03
        f64::from_bits(0xBF2A01A0_19C161D5), // -1.98412698298579493e-04
        f64::from_bits(0x3EC71DE3_57B1FE7D), // 2.75573137070700677e-06
        f64::from_bits(0xBE5AE5E6_8A2B9CEB), // -2.50507602534068634e-08
        f64::from_bits(0x3DE5D93A_5ACFD57C), // 1.58969099521155010e-10
    ];
    const C: [f64; 6] = [
        f64::from_bits(0x3FA55555_5555554C), // 4.16666666666666019e-02
        f64::from_bits(0xBF56C16C_16C15177), // -1.38888888888741096e-03
        f64::from_bits(0x3EFA01A0_19CB1590), // 2.48015872894767294e-05
        f64::from_bits(0xBE927E4F_809C52AD), // -2.75573143513906633e-07
        f64::from_bits(0x3E21EE9E_BDB4B1C4), // 2.08757232129817483e-09
        f64::from_bits(0xBDA8FAE9_BE8838D4), // -1.13596475577881948e-11
    ];
    let one = T::from(1.0);
    let z = r * r;
    let w = z * z;
    let ps = T::from(S[1]) + z * (T::from(S[2]) + z * S[3]) + z * w * (T::from(S[4]) + z * S[5]);
    let s = r + z * r * (T::from(S[0]) + z * ps);
    let pc = z * (T::from(C[0]) + z * (T::from(C[1]) + z * C[2]))
        + w * w * (T::from(C[3]) + z * (T::from(C[4]) + z * C[5]));
    let hz = z * 0.5;
    let v = one - hz;
    let c = v + (((one - v) - hz) + z * pc);
    (s, c)
}

/// (sin x, cos x) from the kernels' (sin r, cos r) and n mod 4 (t's low bits): no branch,
/// so that a loop over lanes becomes vector code. sin r is r itself for |r| < 2⁻²⁷, as in
/// fdlibm (which keeps sin(−0) = −0).
#[inline(always)]
fn quadrant(t: f64, r: f64, s: f64, c: f64) -> (f64, f64) {
    let q = t.to_bits();
    let s = if r.abs() < 7.450580596923828e-9 { r } else { s };
    let (a, b) = if q & 1 == 0 { (s, c) } else { (c, s) };
    // sin x is −(a) for n ≡ 2, 3 and cos x is −(b) for n ≡ 1, 2 (mod 4).
    let flip_a = (q & 2) << 62;
    let flip_b = (q.wrapping_add(1) & 2) << 62;
    (
        f64::from_bits(a.to_bits() ^ flip_a),
        f64::from_bits(b.to_bits() ^ flip_b),
    )
}

/// (sin d, cos d) for |d| ≤ 1/16: sin d to d⁹/9! and cos d to d¹⁰/10! (the next terms are
/// below 2⁻⁶⁰ of the results), by Estrin's scheme in d²: this is where the kinematics of
/// each resolution start, on the reference's critical path.
#[inline(always)]
pub(crate) fn sin_cos_series<T: Arith>(d: T) -> (T, T) {
    let one = T::from(1.0);
    let d2 = d * d;
    let d4 = d2 * d2;
    let d8 = d4 * d4;
    let sd = d
        * ((one - d2 * (1.0 / 6.0))
            + d4 * (T::from(1.0 / 120.0) - d2 * (1.0 / 5040.0))
            + d8 * (1.0 / 362880.0));
    let cd = (one - d2 * 0.5)
        + d4 * (T::from(1.0 / 24.0) - d2 * (1.0 / 720.0))
        + d8 * (T::from(1.0 / 40320.0) - d2 * (1.0 / 3628800.0));
    (sd, cd)
}

/// atan x for |x| ≤ 1/16: the odd series to x¹³ by Estrin's scheme in x² (depth 3
/// multiplications instead of Horner's 6: this sits on the resolver's critical path,
/// task error → ζ_d).
#[inline(always)]
pub(crate) fn atan_series<T: Arith>(x: T) -> T {
    let one = T::from(1.0);
    let x2 = x * x;
    let x4 = x2 * x2;
    let x8 = x4 * x4;
    let p01 = one - x2 * (1.0 / 3.0);
    let p23 = T::from(1.0 / 5.0) - x2 * (1.0 / 7.0);
    let p45 = T::from(1.0 / 9.0) - x2 * (1.0 / 11.0);
    let q0 = p01 + x4 * p23;
    let q1 = p45 + x4 * (1.0 / 13.0);
    x * (q0 + x8 * q1)
}

/// The rotation angle about y of a rotation about y from its (cos, sin) = (R₀₀, R₀₂), as
/// the rotation vector of [`crate::control::trajectory::rotation_vector`] gives it (in
/// (−π, π]), i.e. atan2(s, c).
///
/// Small angles (|s| ≤ c/16, i.e. |angle| < 3.6°, which the controller's tracking errors
/// almost always are) take the odd series of atan(s/c) to x¹³ (the next term is below
/// 2⁻⁵⁹ of the result), equal to `atan2` to rounding and several times cheaper.
#[inline]
pub fn angle(c: f64, s: f64) -> f64 {
    if c > 0.0 && s.abs() <= 0.0625 * c {
        atan_series(s / c)
    } else {
        s.atan2(c)
    }
}

/// asin x: for |x| ≤ 1/16 (pitch within 3.6°) the series to x¹³ (the next term is below
/// 2⁻⁶¹ of the result), equal to `asin` to rounding; else `asin`.
#[inline]
pub fn asin(x: f64) -> f64 {
    if x.abs() <= 0.0625 {
        asin_series(x)
    } else {
        x.asin()
    }
}

/// [`asin`]'s series, for `f64` and lanes alike.
#[inline(always)]
pub(crate) fn asin_series<T: Arith>(x: T) -> T {
    let x2 = x * x;
    let x4 = x2 * x2;
    let x8 = x4 * x4;
    // Coefficients (2n)! / (4ⁿ (n!)² (2n + 1)), by Estrin's scheme in x².
    let p01 = T::from(1.0) + x2 * (1.0 / 6.0);
    let p23 = T::from(3.0 / 40.0) + x2 * (5.0 / 112.0);
    let p45 = T::from(35.0 / 1152.0) + x2 * (63.0 / 2816.0);
    let q0 = p01 + x4 * p23;
    let q1 = p45 + x4 * (231.0 / 13312.0);
    x * (q0 + x8 * q1)
}

#[cfg(test)]
mod tests {
    use super::{angle, asin, sin_cos, sin_cos_lanes, TrigCache};
    use crate::lanes::{F64s, LANES};

    #[test]
    fn the_small_pitch_series_equals_asin_to_rounding() {
        for k in -3000..=3000 {
            let x = k as f64 * (0.1 / 3000.0);
            for v in [x, x * (1.0 + 1e-15), x.next_up()] {
                let (ours, libm) = (asin(v), v.asin());
                assert!(
                    (ours - libm).abs() <= 2.0 * f64::EPSILON * libm.abs(),
                    "asin {v}: {ours} vs {libm}"
                );
            }
        }
        assert_eq!(asin(0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(asin(-0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(asin(1.0), 1.0f64.asin());
        assert!(asin(f64::NAN).is_nan());
    }

    #[test]
    fn the_trig_cache_equals_sin_cos_to_rounding() {
        let mut cache = TrigCache::<1>::new();
        // Walk an angle in steps up to 0.05 rad (within and past the series' range) and
        // back, around several bases.
        let mut x = -3.0f64;
        let mut step = 0.0137f64;
        for i in 0..20_000 {
            if i % 997 == 0 {
                step = -step * 1.7;
                if step.abs() > 0.2 {
                    step = 0.0011f64.copysign(step);
                }
            }
            x += step;
            let (s, c) = cache.sin_cos(0, x);
            let (s0, c0) = x.sin_cos();
            assert!(
                (s - s0).abs() <= 3.0 * f64::EPSILON && (c - c0).abs() <= 3.0 * f64::EPSILON,
                "x {x}: ({s}, {c}) vs ({s0}, {c0})"
            );
        }
    }

    #[test]
    fn the_small_angle_series_equals_atan2_to_rounding() {
        // Angles across the series' range and past it, as unit (cos, sin) pairs and scaled.
        for k in -2000..=2000 {
            let a = k as f64 * 1e-4 * std::f64::consts::PI;
            for scale in [1.0, 1.0 + 1e-15, 0.75] {
                let (s, c) = a.sin_cos();
                let (s, c) = (s * scale, c * scale);
                let (ours, libm) = (angle(c, s), s.atan2(c));
                assert!(
                    (ours - libm).abs() <= 4.0 * f64::EPSILON * libm.abs(),
                    "angle {a}: {ours} vs {libm}"
                );
            }
        }
        assert_eq!(angle(1.0, 0.0), 0.0);
        assert_eq!(angle(1.0, -0.0).to_bits(), (-0.0f64).atan2(1.0).to_bits());
        assert_eq!(angle(-1.0, 0.0), std::f64::consts::PI);
        assert!(angle(f64::NAN, 0.1).is_nan() && angle(1.0, f64::NAN).is_nan());
    }
    /// The distance of two f64 in ulps (0 for equal ones, ±0 included).
    fn ulps(a: f64, b: f64) -> u64 {
        let key = |x: f64| {
            let i = x.to_bits() as i64;
            if i < 0 {
                i64::MIN.wrapping_sub(i)
            } else {
                i
            }
        };
        key(a).abs_diff(key(b))
    }

    #[test]
    fn sin_cos_is_within_an_ulp_of_libm() {
        // A dense grid and a pseudo-random sweep (an LCG: no dependency) over each range,
        // both signs; the bound is 1 ulp to |x| = 20 and 2 ulp to the reduction's limit.
        let mut u = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            u = u
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (u >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut worst = [0u64; 2];
        for (range, bound) in [
            (1e-6, 1),
            (1.0, 1),
            (4.0, 1),
            (20.0, 1),
            (1000.0, 2),
            (65536.0, 2),
        ] {
            for i in 0..100_000 {
                let grid = (i as f64 + 0.5) / 100_000.0 * range;
                for x in [grid, -grid, next() * range, -next() * range] {
                    let (s, c) = sin_cos(x);
                    let (s0, c0) = x.sin_cos();
                    let (es, ec) = (ulps(s, s0), ulps(c, c0));
                    assert!(
                        es <= bound && ec <= bound,
                        "x {x}: ({s}, {c}) vs ({s0}, {c0})"
                    );
                    let k = usize::from(range > 20.0);
                    worst[k] = worst[k].max(es).max(ec);
                }
            }
        }
        // The bounds are what the method gives, not slack: both are reached.
        assert_eq!(worst, [1, 2]);
        // Next to multiples of π/2, where the reduction cancels, and past its limit.
        for k in 1..40_000 {
            let m = k as f64 * std::f64::consts::FRAC_PI_2;
            for x in [m, m.next_down(), m.next_up(), -m] {
                let ((s, c), (s0, c0)) = (sin_cos(x), x.sin_cos());
                assert!(ulps(s, s0) <= 1 && ulps(c, c0) <= 1, "x {x}");
            }
        }
        for x in [65536.0f64.next_up(), 1e6, -1e300, f64::MAX] {
            assert_eq!(sin_cos(x), x.sin_cos(), "x {x}");
        }
    }

    #[test]
    fn sin_cos_keeps_the_special_values() {
        for x in [0.0f64, -0.0, 1e-300, -1e-300, 5e-324, -5e-324, 1e-9] {
            let (s, c) = sin_cos(x);
            assert_eq!((s.to_bits(), c), (x.to_bits(), 1.0), "x {x}");
        }
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let (s, c) = sin_cos(x);
            assert!(s.is_nan() && c.is_nan(), "x {x}");
        }
        assert_eq!(
            sin_cos(std::f64::consts::FRAC_PI_2).1,
            std::f64::consts::FRAC_PI_2.cos()
        );
    }

    #[test]
    fn sin_cos_on_lanes_is_the_scalar_function_bit_for_bit() {
        // Lanes of every kind side by side: ordinary, huge (libm), NaN, ±∞, ±0, tiny.
        let specials = [
            0.0,
            -0.0,
            1e-300,
            f64::NAN,
            f64::INFINITY,
            -1e7,
            65536.0,
            -65536.5,
        ];
        let mut x = 0.37f64;
        for i in 0..20_000 {
            let xs = F64s::from_fn(|l| {
                x = (x * 3.7 + 0.91).rem_euclid(41.0) - 20.5;
                if (i + l) % 7 == 0 {
                    specials[(i + 3 * l) % specials.len()]
                } else {
                    x * (1.0 + l as f64)
                }
            });
            let (s, c) = sin_cos_lanes(xs);
            for l in 0..LANES {
                let (s0, c0) = sin_cos(xs.0[l]);
                assert_eq!(
                    (s.0[l].to_bits(), c.0[l].to_bits()),
                    (s0.to_bits(), c0.to_bits()),
                    "lane {l}, x {}",
                    xs.0[l]
                );
            }
        }
    }
}
