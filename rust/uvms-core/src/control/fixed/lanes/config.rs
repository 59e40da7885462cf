//! The reference configuration on lanes: [`FixedLoop`](super::super::FixedLoop)'s `add`,
//! `rate` and `rk4_combine` for the planar layout (free DOFs surge, heave, pitch), and the
//! attitude entries a resolution reads (the rotation matrix's and J_p3's).
//!
//! Each function is the scalar one's nalgebra arithmetic written out: the same IEEE
//! operations in the same order (nalgebra 0.35's `UnitQuaternion * Vector3`, quaternion
//! product, `Unit::new_normalize` through the 4-vector `dotx`, `to_rotation_matrix`), zero
//! entries included, so each lane equals the scalar result bit for bit (tested in
//! [`super`]).

use super::super::Cfg;
use super::ZERO;
use crate::lanes::{any_lane, build, F64s, Mask, LANES};
use nalgebra::{Quaternion, SVector, UnitQuaternion, Vector3, Vector4};

/// A reference configuration ([`Cfg`]) lane by lane: vehicle origin (earth frame, m),
/// attitude quaternion (body → earth) as nalgebra's coordinates [i, j, k, w], joint
/// angles (rad).
#[derive(Clone, Copy)]
pub(super) struct LCfg<const J: usize> {
    pub pos: [F64s; 3],
    pub att: [F64s; 4],
    pub q: [F64s; J],
}

/// Its rate (`CfgRate`): ṗ (earth frame), the quaternion's coordinate rates, q̇.
#[derive(Clone, Copy)]
pub(super) struct LRate<const J: usize> {
    pub pos: [F64s; 3],
    pub att: [F64s; 4],
    pub q: [F64s; J],
}

impl<const J: usize> LCfg<J> {
    /// Lane l holds `x[l]`.
    pub fn gather(x: &[&Cfg<J>; LANES]) -> Self {
        Self {
            pos: build(|i| F64s::from_fn(|l| x[l].pos[i])),
            att: build(|i| F64s::from_fn(|l| x[l].att.coords[i])),
            q: build(|i| F64s::from_fn(|l| x[l].q[i])),
        }
    }

    /// Lane `l` as a [`Cfg`].
    pub fn lane(&self, l: usize) -> Cfg<J> {
        let a = &self.att;
        Cfg {
            pos: Vector3::new(self.pos[0].0[l], self.pos[1].0[l], self.pos[2].0[l]),
            att: UnitQuaternion::new_unchecked(Quaternion::from(Vector4::new(
                a[0].0[l], a[1].0[l], a[2].0[l], a[3].0[l],
            ))),
            q: SVector::from_fn(|i, _| self.q[i].0[l]),
        }
    }

    /// `FixedLoop::add`: x ⊕ h d, the quaternion renormalised.
    #[inline(always)]
    pub fn add(&self, d: &LRate<J>, h: f64) -> Self {
        Self {
            pos: build(|i| self.pos[i] + d.pos[i] * h),
            att: normalize(build(|i| self.att[i] + d.att[i] * h)),
            q: build(|i| self.q[i] + d.q[i] * h),
        }
    }

    /// `FixedLoop::rate` for the planar ζ = [u, w, q_pitch, q̇]: ṗ = R(att) v,
    /// the quaternion rate ½ att ⊗ (0, ω), q̇.
    #[inline(always)]
    pub fn rate<const N: usize>(&self, zeta: &[F64s; N]) -> LRate<J> {
        let v = [zeta[0], ZERO, zeta[1]];
        let w = [ZERO, zeta[2], ZERO];
        let att = product(&self.att, &[w[0], w[1], w[2], ZERO]);
        LRate {
            pos: rotate(&self.att, &v),
            att: build(|i| att[i] * 0.5),
            q: build(|i| zeta[N - J + i]),
        }
    }

    /// `FixedLoop::rk4_combine`: one RK4 step of `h` with stage rates `k`.
    #[inline(always)]
    pub fn rk4_combine(&mut self, k: [&LRate<J>; 4], h: f64) {
        let [k1, k2, k3, k4] = k;
        let c = h / 6.0;
        for i in 0..3 {
            self.pos[i] += (k1.pos[i] + k2.pos[i] * 2.0 + k3.pos[i] * 2.0 + k4.pos[i]) * c;
        }
        self.att = normalize(build(|i| {
            self.att[i] + (k1.att[i] + k2.att[i] * 2.0 + k3.att[i] * 2.0 + k4.att[i]) * c
        }));
        for i in 0..J {
            self.q[i] += (k1.q[i] + k2.q[i] * 2.0 + k3.q[i] * 2.0 + k4.q[i]) * c;
        }
    }

    /// `FixedLoop::flow_pair` for the planar ζ = [u, w, q_pitch, q̇] in the `run` lanes:
    /// x ⊕ h ζ and x ⊕ (−h) ζ along the exact flow of constant ζ (the other lanes keep x).
    /// nalgebra's arithmetic written out: `axpy` (h q̇ + q), `UnitQuaternion * Vector3`,
    /// `UnitQuaternion::from_scaled_axis` (the exponential of (0, ω h / 2): the identity
    /// where |ω h / 2|² ≤ ε², else (ω h / 2 · sin n / n, cos n) with n = |ω h / 2|, sin and
    /// cos by libm lane by lane), the conjugate turn for −h, and the quaternion products.
    // (`!(x <= c)`: a NaN turns, as in nalgebra's `exp_eps`.)
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    #[inline(always)]
    pub fn flow_pair<const N: usize>(&self, zeta: &[F64s; N], h: f64, run: Mask) -> (Self, Self) {
        let v = [zeta[0], ZERO, zeta[1]];
        let w = [ZERO, zeta[2], ZERO];
        let dp = rotate(&self.att, &v).map(|c| c * h);
        let half: [F64s; 3] = build(|i| (w[i] * h) / 2.0);
        let nn = ZERO + ((half[0] * half[0] + half[1] * half[1]) + half[2] * half[2]);
        let eps = f64::EPSILON;
        let turning = Mask(build(|l| run.0[l] & !(nn.0[l] <= eps * eps)));
        let n = nn.sqrt();
        let (mut sn, mut cs) = (ZERO, ZERO);
        for l in 0..LANES {
            if turning.0[l] {
                (sn.0[l], cs.0[l]) = (n.0[l].sin(), n.0[l].cos());
            }
        }
        let k = sn / n;
        let one = F64s::splat(1.0);
        let turn = [
            F64s::select(turning, half[0] * k, ZERO),
            F64s::select(turning, half[1] * k, ZERO),
            F64s::select(turning, half[2] * k, ZERO),
            F64s::select(turning, cs, one),
        ];
        // The identity (+0 imaginary parts) where the turn has none, else the conjugate.
        let still = Mask(build(|l| {
            (turn[0].0[l] == 0.0) & (turn[1].0[l] == 0.0) & (turn[2].0[l] == 0.0)
        }));
        let back = [
            F64s::select(still, turn[0], -turn[0]),
            F64s::select(still, turn[1], -turn[1]),
            F64s::select(still, turn[2], -turn[2]),
            turn[3],
        ];
        let (att_p, att_m) = (product(&self.att, &turn), product(&self.att, &back));
        let qdot = |i: usize| zeta[N - J + i];
        let pick = |a: F64s, b: F64s| F64s::select(run, a, b);
        (
            Self {
                pos: build(|i| pick(self.pos[i] + dp[i], self.pos[i])),
                att: build(|i| pick(att_p[i], self.att[i])),
                q: build(|i| pick(qdot(i) * h + self.q[i], self.q[i])),
            },
            Self {
                pos: build(|i| pick(self.pos[i] - dp[i], self.pos[i])),
                att: build(|i| pick(att_m[i], self.att[i])),
                q: build(|i| pick(qdot(i) * -h + self.q[i], self.q[i])),
            },
        )
    }

    /// The entries R₀₀, R₀₂, R₂₀, R₂₁, R₂₂ of the attitude's rotation matrix
    /// (`UnitQuaternion::to_rotation_matrix`).
    #[inline(always)]
    pub fn rotation(&self) -> [F64s; 5] {
        let [i, j, k, w] = self.att;
        let (ww, ii, jj, kk) = (w * w, i * i, j * j, k * k);
        let wj = w * j * 2.0;
        let ik = i * k * 2.0;
        let jk = j * k * 2.0;
        let wi = w * i * 2.0;
        [
            ww + ii - jj - kk,
            wj + ik,
            ik - wj,
            wi + jk,
            ww - ii - jj + kk,
        ]
    }
}

/// `Unit::new_normalize` of a quaternion's coordinates: c / |c|, with |c|² as nalgebra's
/// norm sums a 4-vector ((c₀² + c₂²) + (c₁² + c₃²), added to 0).
#[inline(always)]
fn normalize(c: [F64s; 4]) -> [F64s; 4] {
    let [a, b, cc, d] = build::<F64s, 4>(|i| c[i] * c[i]);
    let n = (ZERO + ((a + cc) + (b + d))).sqrt();
    build(|i| c[i] / n)
}

/// The quaternion product a ⊗ b in coordinates [i, j, k, w] (nalgebra's `Mul`).
#[inline(always)]
fn product(a: &[F64s; 4], b: &[F64s; 4]) -> [F64s; 4] {
    [
        a[3] * b[0] + a[0] * b[3] + a[1] * b[2] - a[2] * b[1],
        a[3] * b[1] - a[0] * b[2] + a[1] * b[3] + a[2] * b[0],
        a[3] * b[2] + a[0] * b[1] - a[1] * b[0] + a[2] * b[3],
        a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2],
    ]
}

/// a × b (nalgebra's `cross`).
#[inline(always)]
fn cross(a: &[F64s; 3], b: &[F64s; 3]) -> [F64s; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// The unit quaternion `q` applied to `v` (nalgebra's `UnitQuaternion * Vector3`:
/// t = 2 q_v × v, v + w t + q_v × t).
#[inline(always)]
fn rotate(q: &[F64s; 4], v: &[F64s; 3]) -> [F64s; 3] {
    let qv = [q[0], q[1], q[2]];
    let t = cross(&qv, v).map(|x| x * 2.0);
    let c = cross(&qv, &t);
    build(|i| t[i] * q[3] + c[i] + v[i])
}

/// Roll, pitch and the Euler-rate map's (1, 1) entry cos(roll) of a pure-pitch attitude
/// from its rotation entries R₂₀, R₂₁, R₂₂ (`planar::attitude`, lane by lane).
// (`!(x <= c)` as in `trig::asin`: a NaN takes libm.)
#[allow(clippy::neg_cmp_op_on_partial_ord)]
#[inline(always)]
pub(super) fn roll_pitch(r20: F64s, r21: F64s, r22: F64s) -> (F64s, F64s, F64s) {
    let mut roll = ZERO;
    let mut sign = ZERO;
    // atan2(a, b) for a = ±0 (a pure pitch) by selects, in vector code; the other lanes
    // (rare: a roll) by libm after the loop.
    for l in 0..LANES {
        let (a, b) = (r21.0[l], r22.0[l]);
        let ahead = (b > 0.0) | ((b == 0.0) & b.is_sign_positive());
        roll.0[l] = if ahead {
            a
        } else {
            std::f64::consts::PI.copysign(a)
        };
        sign.0[l] = if b < 0.0 { -1.0 } else { 1.0 };
    }
    let general = |l: usize| !((r21.0[l] == 0.0) & !r22.0[l].is_nan());
    if any_lane(general) {
        for l in 0..LANES {
            if general(l) {
                roll.0[l] = r21.0[l].atan2(r22.0[l]);
            }
        }
    }
    let x = F64s::from_fn(|l| r20.0[l].clamp(-1.0, 1.0));
    let far = |l: usize| !(x.0[l].abs() <= 0.0625);
    let mut asin = crate::trig::asin_series(x);
    if any_lane(far) {
        for l in 0..LANES {
            if far(l) {
                asin.0[l] = x.0[l].asin();
            }
        }
    }
    (roll, -asin, sign)
}

#[cfg(test)]
mod tests {
    use super::roll_pitch;
    use crate::control::fixed::planar::attitude;
    use crate::lanes::{F64s, LANES};
    use nalgebra::Matrix3;

    #[test]
    fn roll_pitch_on_lanes_is_the_scalar_attitude_bit_for_bit() {
        // (R₂₀, R₂₁, R₂₂) per lane: pure pitch on both sides of ±90° and at it, signed
        // zeros, a roll (R₂₁ ≠ 0: libm's atan2 after the loop), NaN and out-of-range
        // entries; groups where no lane and where every lane takes the libm path.
        let (s, c) = 0.7f64.sin_cos();
        let entries = [
            (-s, 0.0, c),
            (s, -0.0, c),
            (-s, 0.0, -c),
            (s, -0.0, -c),
            (-1.0, 0.0, 0.0),
            (1.0, -0.0, -0.0),
            (0.0, 0.0, 1.0),
            (-0.0, -0.0, -1.0),
            (-s, 0.3, c * 0.9),
            (0.2, -0.4, -0.8),
            (f64::NAN, 0.0, c),
            (-s, 0.0, f64::NAN),
            (1.5, f64::NAN, -c),
            (-2.0, 0.0, 1e-300),
        ];
        let groups = [
            [0, 1, 2, 3, 4, 5, 6, 7],
            [8, 1, 9, 3, 10, 11, 12, 13],
            [8, 9, 12, 8, 9, 12, 8, 9],
            [13, 0, 5, 2, 11, 6, 1, 10],
        ];
        for group in groups {
            let lane = |k: usize| entries[group[k]];
            let (roll, pitch, c_roll) = roll_pitch(
                F64s::from_fn(|l| lane(l).0),
                F64s::from_fn(|l| lane(l).1),
                F64s::from_fn(|l| lane(l).2),
            );
            for l in 0..LANES {
                let (r20, r21, r22) = lane(l);
                let rot = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, r20, r21, r22);
                let (roll0, pitch0, e) = attitude(&rot);
                let bits = |x: f64| x.to_bits();
                assert_eq!(
                    (bits(roll.0[l]), bits(pitch.0[l]), bits(c_roll.0[l])),
                    (bits(roll0), bits(pitch0), bits(e[(1, 1)])),
                    "lane {l}: {:?}",
                    lane(l)
                );
            }
        }
    }
}
