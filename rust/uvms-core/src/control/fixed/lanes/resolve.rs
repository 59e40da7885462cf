//! One redundancy resolution of the planar loop on lanes (`Planar::task` and
//! `FixedLoop::resolve` for the rows x, z, ω_y), and the joints' trigonometry cache lane by
//! lane.

use super::super::planar::Planar;
use super::super::Resolver;
use super::ZERO;
use crate::dynamics::planar_lanes::LPose;
use crate::lanes::{any_lane, build, F64s, Mask, LANES};
use crate::model::Model;
use crate::trig::{atan_series, sin_cos_series, TrigCache};

/// `K` slots of a trigonometry cache, lane by lane ([`TrigCache::sin_cos`]).
pub(super) struct LaneTrig<const K: usize> {
    angle: [F64s; K],
    sin: [F64s; K],
    cos: [F64s; K],
}

impl<const K: usize> LaneTrig<K> {
    /// Lane l from `caches[l]`'s first `K` slots (a fresh cache where `None`).
    pub fn gather<const C: usize>(caches: [Option<&TrigCache<C>>; LANES]) -> Self {
        let fresh = TrigCache::<1>::new().slot(0);
        let mut out = Self {
            angle: [F64s::splat(fresh.0); K],
            sin: [F64s::splat(fresh.1); K],
            cos: [F64s::splat(fresh.2); K],
        };
        for (l, cache) in caches.iter().enumerate() {
            if let Some(cache) = cache {
                for k in 0..K {
                    let (a, s, c) = cache.slot(k);
                    (out.angle[k].0[l], out.sin[k].0[l], out.cos[k].0[l]) = (a, s, c);
                }
            }
        }
        out
    }

    /// Lane `l` into `cache`'s first `K` slots.
    pub fn scatter<const C: usize>(&self, l: usize, cache: &mut TrigCache<C>) {
        for k in 0..K {
            cache.set_slot(k, (self.angle[k].0[l], self.sin[k].0[l], self.cos[k].0[l]));
        }
    }

    /// (sin x, cos x) for slot `k`: the series about the cached angle where it applies,
    /// else libm, which becomes the cached angle: in the `active` lanes (the others'
    /// values are not to be read).
    // (`!(x <= c)`, not `x > c`: a NaN takes libm, as in the scalar code.)
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    #[inline(always)]
    pub fn sin_cos(&mut self, k: usize, x: F64s, active: Mask) -> (F64s, F64s) {
        let d = x - self.angle[k];
        let (sd, cd) = sin_cos_series(d);
        let (sa, ca) = (self.sin[k], self.cos[k]);
        let mut s = sa * cd + ca * sd;
        let mut c = ca * cd - sa * sd;
        let far = |l: usize| active.0[l] & !(d.0[l].abs() <= 0.0625);
        if any_lane(far) {
            for l in 0..LANES {
                if far(l) {
                    let (sl, cl) = x.0[l].sin_cos();
                    (s.0[l], c.0[l]) = (sl, cl);
                    (self.angle[k].0[l], self.sin[k].0[l], self.cos[k].0[l]) = (x.0[l], sl, cl);
                }
            }
        }
        (s, c)
    }
}

/// [`crate::trig::angle`] lane by lane.
#[inline(always)]
pub(super) fn angle(c: F64s, s: F64s) -> F64s {
    let mut out = atan_series(s / c);
    let far = |l: usize| {
        let (c, s) = (c.0[l], s.0[l]);
        !((c > 0.0) & (s.abs() <= 0.0625 * c))
    };
    if any_lane(far) {
        for l in 0..LANES {
            if far(l) {
                out.0[l] = s.0[l].atan2(c.0[l]);
            }
        }
    }
    out
}

/// One resolution's inputs, lane by lane (the arrays by reference: copied, they cost a
/// memcpy each per resolution).
pub(super) struct Inputs<'a, const N: usize, const J: usize> {
    /// Vehicle origin x, z (earth frame).
    pub pos: [F64s; 2],
    /// Attitude matrix entries r00, r02, r20, r22.
    pub rot: [F64s; 4],
    pub q: &'a [F64s; J],
    /// Tool target: origin x, z, its rotation's (cos, sin) = (R₀₀, R₀₂), and its twist
    /// rows x, z, ω_y ([`super::target::LTarget::values`]).
    pub target: &'a [F64s; 7],
    /// The soft start's ramp at this time.
    pub soft: F64s,
    pub gamma: &'a [F64s; N],
    /// ∂J_p3/∂ω_y, where J_p3 is weighted.
    pub g_att: F64s,
}

/// One resolution's outputs, lane by lane.
pub(super) struct Outputs<const N: usize> {
    pub zeta: [F64s; N],
    pub j1: F64s,
    pub j2: F64s,
    /// Lanes that need the scalar code (a rare path) or failed.
    pub rare: Mask,
}

/// A resolution's tool Jacobian (rows x, z, ω_y) and centre Jacobian (rows x, y, z), by
/// column: scratch that a period's resolutions share. Every resolution writes every column
/// but the centre Jacobian's first two, which stay zero. (Zeroed per resolution, the two
/// arrays cost two `memset` calls each time; as one array of both, the zeroing per period
/// is one `memset` above glibc's `rep stosb` threshold, which valgrind counts per byte.)
pub(super) struct Jacobians<'j, const N: usize> {
    pub tool: &'j mut [[F64s; 3]; N],
    pub centre: &'j mut [[F64s; 3]; N],
}

/// A resolution's model and settings, shared by the lanes.
pub(super) struct Core<'a, const N: usize, const J: usize> {
    pub model: &'a Model,
    pub backend: &'a Planar,
    pub r: &'a Resolver<N, 3, J>,
    pub has_att: bool,
}

impl<const N: usize, const J: usize> Core<'_, N, J> {
    /// `Planar::task` and `FixedLoop::resolve` for the rows x, z, ω_y.
    // (Negated comparisons where the scalar code has them: NaN takes the same side.)
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    #[inline(always)]
    pub fn run(
        &self,
        inp: &Inputs<'_, N, J>,
        trig: &mut LaneTrig<J>,
        active: Mask,
        jacobians: Jacobians<'_, N>,
    ) -> Outputs<N> {
        let (model, p, r) = (self.model, self.backend, self.r);
        let nb = J + 1;
        // Body poses, streamed: each body's origin and its share of r_CG − r_CB.
        let base = LPose {
            r00: inp.rot[0],
            r02: inp.rot[1],
            r20: inp.rot[2],
            r22: inp.rot[3],
            px: inp.pos[0],
            pz: inp.pos[1],
        };
        let mut px = [ZERO; N];
        let mut pz = [ZERO; N];
        let mut ptx = [ZERO; N];
        let mut ptz = [ZERO; N];
        let (mut dx, mut dz) = (ZERO, ZERO);
        let mut w = base;
        for k in 0..nb {
            if k > 0 {
                let j = &model.joints[k - 1];
                let (s, c) = trig.sin_cos(k - 1, inp.q[k - 1] * j.axis.y, active);
                let origin = crate::dynamics::planar::Pose2::of(&j.origin);
                let local = LPose::joint(j.origin_offset_xz, &origin, s, c);
                w = w.compose(&local);
            }
            let (ex, ez) = p.centre[k];
            let wk = p.weight[k];
            let x = w.r00 * ex + w.r02 * ez + w.px * wk;
            let z = w.r20 * ex + w.r22 * ez + w.pz * wk;
            (px[k], pz[k], ptx[k], ptz[k]) = (w.px, w.pz, x, z);
            dx += x;
            dz += z;
        }
        let tip = w.compose(&LPose::splat(&p.tip));
        let [tx, tz, cd, sd, ..] = *inp.target;
        let (ct, st) = (tip.r00, tip.r02);
        let eo = angle(cd * ct + sd * st, sd * ct - cd * st);
        let error = [tx - tip.px, tz - tip.pz, eo];
        if !p.buoyant {
            dx -= inp.pos[0];
            dz -= inp.pos[1];
        }
        let d = [dx, F64s::splat(p.d_y), dz];
        // Tool Jacobian rows x, z, ω_y and centre Jacobian rows x, y, z, by column.
        let (rx, rz) = (tip.px - base.px, tip.pz - base.pz);
        let Jacobians {
            tool: jac,
            centre: jd,
        } = jacobians;
        jac[0] = [base.r00, base.r20, ZERO];
        jac[1] = [base.r02, base.r22, ZERO];
        jac[2] = [rz, -rx, F64s::splat(1.0)];
        jd[2] = [d[2], ZERO, -d[0]];
        let (mut sx, mut sz) = (ZERO, ZERO);
        for i in (1..nb).rev() {
            sx += ptx[i];
            sz += ptz[i];
            let sw = p.subtree_weight[i];
            let a = model.joints[i - 1].axis.y;
            let col = 3 + i - 1;
            jac[col] = [a * (tip.pz - pz[i]), -a * (tip.px - px[i]), F64s::splat(a)];
            jd[col] = [a * (sz - pz[i] * sw), ZERO, -a * (sx - px[i] * sw)];
        }
        let vt: [F64s; 3] = build(|a| inp.target[4 + a] + r.task_gain * error[a]);
        // J Jᵀ's lower triangle [a₀₀, a₁₀, a₂₀, a₁₁, a₂₁, a₂₂] (the scalar code computes
        // the upper one too, with the same products). Columns 0 and 1 (surge and heave)
        // have no ω_y row: their products with it are ±0, which leave the +0 sum +0, so
        // they are skipped.
        const PAIRS: [(usize, usize); 6] = [(0, 0), (1, 0), (2, 0), (1, 1), (2, 1), (2, 2)];
        let mut lower = [ZERO; 6];
        for (c, col) in jac.iter().enumerate() {
            for (acc, &(a, b)) in lower.iter_mut().zip(&PAIRS) {
                if c >= 2 || a < 2 {
                    *acc += col[a] * col[b];
                }
            }
        }
        // `SpdFactor::new` for M = 3, its adjugate form; the other outcomes are rare.
        let a00 = lower[0];
        let (cof, det) = crate::linalg::cofactors3(lower);
        let [c00, c01, c02, c11, c12, c22] = cof;
        let inv_det = 1.0 / det;
        let t2 = r.threshold * r.threshold;
        let trace = ZERO + c00 + c11 + c22;
        let undamped_test = trace * inv_det * t2;
        let cof_bad = F64s::any_not_finite(&cof);
        let mut rare = Mask(build(|l| {
            // (`&`, not `&&`: every test is cheap, and no branch per lane.)
            let adjugate = det.0[l].is_normal() & inv_det.0[l].is_normal() & !cof_bad.0[l];
            let definite = (a00.0[l] > 0.0) & (c22.0[l] > 0.0) & (det.0[l] > 0.0);
            !(adjugate & definite & (undamped_test.0[l] < 1.0))
        }));
        // The index gradient (`Resolver::index_gradient`).
        let mut g = [ZERO; N];
        let (mut j1, mut j2) = (ZERO, ZERO);
        if r.index_active {
            let wd: [F64s; 3] = build(|i| r.w1[i] * d[i]);
            j1 = 0.5 * (d[0] * wd[0] + d[1] * wd[1] + d[2] * wd[2]);
            for (g, col) in g.iter_mut().zip(jd.iter()) {
                *g = col[0] * wd[0] + col[1] * wd[1] + col[2] * wd[2];
            }
            let width = 1.0 - r.buffer_start;
            for j in 0..J {
                let (sum, inv_span) = r.limits[j];
                let qj = (2.0 * inp.q[j] - sum) * inv_span;
                let over = qj.abs() - r.buffer_start;
                let buffered = Mask(build(|l| (r.buffer_weight != 0.0) & !(over.0[l] <= 0.0)));
                let a = F64s::select(buffered, over / width, ZERO);
                let sign = F64s::from_fn(|l| qj.0[l].signum());
                let da = F64s::select(buffered, sign / width, ZERO);
                j2 += 0.5 * r.w2[j] * qj * qj + 0.5 * r.buffer_weight * a * a;
                g[3 + j] += (r.w2[j] * qj + r.buffer_weight * a * da) * 2.0 * inv_span;
            }
            if self.has_att {
                g[2] += inp.g_att;
            }
        }
        let s1 = r.kappa * inp.soft;
        let h: [F64s; N] = build(|c| g[c] * s1 - inp.gamma[c] * inp.soft);
        let mut wv = vt;
        for (a, wa) in wv.iter_mut().enumerate() {
            for (col, hc) in jac.iter().zip(&h) {
                *wa += col[a] * *hc;
            }
        }
        let adj = [[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]];
        let y: [F64s; 3] =
            build(|i| (adj[i][0] * wv[0] + adj[i][1] * wv[1] + adj[i][2] * wv[2]) * inv_det);
        let zeta: [F64s; N] = build(|c| {
            let mut v = -h[c];
            for (a, ya) in y.iter().enumerate() {
                v += jac[c][a] * *ya;
            }
            v
        });
        rare = rare | F64s::any_not_finite(&zeta);
        Outputs { zeta, j1, j2, rare }
    }
}
