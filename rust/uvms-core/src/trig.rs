//! Trigonometry of the controller's hot path, equal to libm to rounding and cheaper where
//! its arguments allow: a cache of sin/cos for angles that move little between calls, and
//! small-angle series of atan2 and asin (each falls back to libm outside its range).

use crate::lanes::Arith;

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
    use super::{angle, asin, TrigCache};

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
}
