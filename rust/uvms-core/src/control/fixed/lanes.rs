//! The reference advance of the planar fixed-size loop ([`FixedLoop`] on the [`Planar`]
//! backend) for [`LANES`] environments at once (issue 10): the redundancy resolutions of
//! a control period, one environment per lane.
//!
//! Each lane's result is [`FixedLoop::advance_reference`]'s for that environment, bit for
//! bit. The resolution itself (the in-plane task kinematics, J Jᵀ, its factorisation, the
//! index gradient and the solve) runs on lanes, in the same operations and order as
//! [`Planar`]'s `task` and `FixedLoop::resolve`. The rest of a period (sampling the tool
//! target, the configuration's RK4 updates, the rates and the flow of the central
//! difference) is done per lane by the scalar code itself. The trigonometry cache of each
//! lane is kept as the scalar code keeps it: the series where it applies, libm per lane
//! where it does not.
//!
//! The rare paths are not restated: a lane whose resolution needs damping (σ_min below
//! the threshold, or a trace test that fails), LDLᵀ for an ill-scaled J Jᵀ, a tool target
//! that is not a rotation about y, or that fails (singular, not finite), is marked; its
//! controller is left as it was, and at the end of the period the scalar code advances it
//! from there. Nothing of a lane's controller is written before the period ends, so that
//! fallback starts from the same state. Tested in `tests/batch.rs` (lanes on and off).

use super::planar::{self, Planar};
use super::{Cfg, CfgRate, FixedLoop, Resolver, C};
use crate::control::redundancy::{ramp, IndexValue};
use crate::control::trajectory::{TipTarget, TipTrajectory};
use crate::control::Controller;
use crate::dynamics::planar::about_y;
use crate::dynamics::planar_lanes::LPose;
use crate::lanes::{build, F64s, Mask, LANES};
use crate::model::Model;
use crate::trig::{atan_series, sin_cos_series, TrigCache};
use nalgebra::{Matrix3, SVector};

type Loop<const N: usize, const J: usize> = FixedLoop<Planar, N, 3, 3, J>;

const ZERO: F64s = F64s([0.0; LANES]);

/// [`Controller::end_period`] of the lane group's controllers whose `ok` is set, with
/// `ok` cleared where it fails: on lanes when every one of them is a planar
/// [`FixedLoop`] of one size and the same settings, else one by one. Returns, when the
/// lanes ran, the lanes that the scalar code advanced instead (a rare path).
pub(crate) fn end_periods(
    nominal: &Model,
    lanes: [(&mut (dyn Controller + 'static), &TipTrajectory); LANES],
    ok: &mut [bool; LANES],
) -> Option<Mask> {
    let [l0, l1, l2, l3, l4, l5, l6, l7] = lanes;
    let mut controllers = [l0.0, l1.0, l2.0, l3.0, l4.0, l5.0, l6.0, l7.0];
    let lines = [l0.1, l1.1, l2.1, l3.1, l4.1, l5.1, l6.1, l7.1];
    macro_rules! sizes {
        ($(($j:literal, $n:literal)),*) => {
            $(if let Some(rare) = laned::<$n, $j>(nominal, &mut controllers, &lines, ok) {
                return Some(rare);
            })*
        };
    }
    sizes!((1, 4), (2, 5), (3, 6), (4, 7), (5, 8), (6, 9));
    for ((cl, line), ok) in controllers.iter_mut().zip(lines).zip(ok.iter_mut()) {
        if *ok {
            *ok = cl.end_period(nominal, line).is_ok();
        }
    }
    None
}

/// The lane path for `Loop<N, J>`, if every controller to advance is one and they agree;
/// returns its rare lanes if it ran.
fn laned<const N: usize, const J: usize>(
    nominal: &Model,
    controllers: &mut [&mut (dyn Controller + 'static); LANES],
    lines: &[&TipTrajectory; LANES],
    ok: &mut [bool; LANES],
) -> Option<Mask> {
    let mut it = controllers.iter_mut().zip(ok.iter());
    let mut loops: [Option<&mut Loop<N, J>>; LANES] = std::array::from_fn(|_| {
        let (cl, &ok) = it.next().expect("a lane");
        if ok {
            cl.as_any_mut().and_then(|a| a.downcast_mut::<Loop<N, J>>())
        } else {
            None
        }
    });
    let wanted = ok.iter().filter(|&&o| o).count();
    if loops.iter().filter(|l| l.is_some()).count() != wanted
        || wanted == 0
        || !agree(nominal, &loops)
    {
        return None;
    }
    let (done, rare) = advance(nominal, &mut loops, lines);
    for (ok, done) in ok.iter_mut().zip(done) {
        *ok &= done;
    }
    Some(rare)
}

/// Whether the loops share every setting the lanes take from the first one, and the
/// model's shape is the one they are written for.
fn agree<const N: usize, const J: usize>(
    nominal: &Model,
    loops: &[Option<&mut Loop<N, J>>; LANES],
) -> bool {
    let mut present = loops.iter().flatten();
    let Some(first) = present.next() else {
        return false;
    };
    let r = &first.resolver;
    let b = &first.backend;
    let shape = nominal.bodies.len() == J + 1
        && nominal.joints.len() == J
        && r.rows == [0, 2, 4]
        && r.free[..3] == [0, 2, 4];
    shape
        && present.all(|l| {
            l.resolver == *r
                && l.config == first.config
                && l.max_step == first.max_step
                && l.substeps == first.substeps
                && l.fd_step == first.fd_step
                && l.kin.attitude == first.kin.attitude
                && l.backend.same_constants(b, J + 1)
        })
}

/// The trigonometry cache of the joints, lane by lane ([`TrigCache::sin_cos`]).
struct LaneTrig<const J: usize> {
    angle: [F64s; J],
    sin: [F64s; J],
    cos: [F64s; J],
}

impl<const J: usize> LaneTrig<J> {
    fn gather<const N: usize>(loops: &[Option<&mut Loop<N, J>>; LANES]) -> Self {
        let fresh = TrigCache::<1>::new().slot(0);
        let mut out = Self {
            angle: [F64s::splat(fresh.0); J],
            sin: [F64s::splat(fresh.1); J],
            cos: [F64s::splat(fresh.2); J],
        };
        for (l, lp) in loops.iter().enumerate() {
            if let Some(lp) = lp {
                for k in 0..J {
                    let (a, s, c) = lp.backend.trig.slot(k);
                    (out.angle[k].0[l], out.sin[k].0[l], out.cos[k].0[l]) = (a, s, c);
                }
            }
        }
        out
    }

    fn scatter(&self, l: usize, cache: &mut TrigCache<{ crate::dynamics::planar::MAX_BODIES }>) {
        for k in 0..J {
            cache.set_slot(k, (self.angle[k].0[l], self.sin[k].0[l], self.cos[k].0[l]));
        }
    }

    /// (sin x, cos x) for slot `k`: the series about the cached angle where it applies,
    /// else libm, which becomes the cached angle in the `active` lanes.
    // (`!(x <= c)`, not `x > c`: a NaN takes libm, as in the scalar code.)
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    #[inline(always)]
    fn sin_cos(&mut self, k: usize, x: F64s, active: Mask) -> (F64s, F64s) {
        let d = x - self.angle[k];
        let (sd, cd) = sin_cos_series(d);
        let (sa, ca) = (self.sin[k], self.cos[k]);
        let mut s = sa * cd + ca * sd;
        let mut c = ca * cd - sa * sd;
        let far = Mask(build(|l| !(d.0[l].abs() <= 0.0625)));
        if far.any() {
            for l in 0..LANES {
                if far.0[l] {
                    let (sl, cl) = x.0[l].sin_cos();
                    (s.0[l], c.0[l]) = (sl, cl);
                    if active.0[l] {
                        (self.angle[k].0[l], self.sin[k].0[l], self.cos[k].0[l]) = (x.0[l], sl, cl);
                    }
                }
            }
        }
        (s, c)
    }
}

/// [`crate::trig::angle`] lane by lane.
#[inline(always)]
fn angle(c: F64s, s: F64s) -> F64s {
    let mut out = atan_series(s / c);
    let far = Mask(build(|l| {
        let (c, s) = (c.0[l], s.0[l]);
        !(c > 0.0 && s.abs() <= 0.0625 * c)
    }));
    if far.any() {
        for l in 0..LANES {
            if far.0[l] {
                out.0[l] = s.0[l].atan2(c.0[l]);
            }
        }
    }
    out
}

/// One resolution's inputs, lane by lane.
struct Inputs<const N: usize, const J: usize> {
    /// Vehicle origin x, z (earth frame).
    pos: [F64s; 2],
    /// Attitude matrix entries r00, r02, r20, r22.
    rot: [F64s; 4],
    q: [F64s; J],
    /// Tool target: origin x, z, and its rotation's (cos, sin) = (R₀₀, R₀₂).
    target: [F64s; 4],
    /// Target twist rows x, z, ω_y.
    twist: [F64s; 3],
    /// The soft start's ramp at this time.
    soft: F64s,
    gamma: [F64s; N],
    /// ∂J_p3/∂ω_y, where J_p3 is weighted.
    g_att: F64s,
}

/// One resolution's outputs, lane by lane.
struct Outputs<const N: usize> {
    zeta: [F64s; N],
    j1: F64s,
    j2: F64s,
    /// Lanes that need the scalar code (a rare path) or failed.
    rare: Mask,
}

struct Core<'a, const N: usize, const J: usize> {
    model: &'a Model,
    backend: &'a Planar,
    r: &'a Resolver<N, 3, J>,
    has_att: bool,
    inp: &'a Inputs<N, J>,
    trig: &'a mut LaneTrig<J>,
    active: Mask,
}

impl<const N: usize, const J: usize> pulp::WithSimd for Core<'_, N, J> {
    type Output = Outputs<N>;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) -> Outputs<N> {
        self.run()
    }
}

impl<const N: usize, const J: usize> Core<'_, N, J> {
    /// `Planar::task` and `FixedLoop::resolve` for the rows x, z, ω_y.
    // (Negated comparisons where the scalar code has them: NaN takes the same side.)
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    #[inline(always)]
    fn run(self) -> Outputs<N> {
        let (model, p, r, inp) = (self.model, self.backend, self.r, self.inp);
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
                let (s, c) = self
                    .trig
                    .sin_cos(k - 1, inp.q[k - 1] * j.axis.y, self.active);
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
        let [tx, tz, cd, sd] = inp.target;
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
        let mut jac = [[ZERO; 3]; N];
        let mut jd = [[ZERO; 3]; N];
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
        let vt: [F64s; 3] = build(|a| inp.twist[a] + r.task_gain * error[a]);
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
        let mut rare = Mask(build(|l| {
            let adjugate = det.0[l].is_normal()
                && inv_det.0[l].is_normal()
                && cof.iter().all(|c| c.0[l].is_finite());
            let definite = a00.0[l] > 0.0 && c22.0[l] > 0.0 && det.0[l] > 0.0;
            !(adjugate && definite && undamped_test.0[l] < 1.0)
        }));
        // The index gradient (`Resolver::index_gradient`).
        let mut g = [ZERO; N];
        let (mut j1, mut j2) = (ZERO, ZERO);
        if r.index_active {
            let wd: [F64s; 3] = build(|i| r.w1[i] * d[i]);
            j1 = 0.5 * (d[0] * wd[0] + d[1] * wd[1] + d[2] * wd[2]);
            for (g, col) in g.iter_mut().zip(&jd) {
                *g = col[0] * wd[0] + col[1] * wd[1] + col[2] * wd[2];
            }
            let width = 1.0 - r.buffer_start;
            for j in 0..J {
                let (sum, inv_span) = r.limits[j];
                let qj = (2.0 * inp.q[j] - sum) * inv_span;
                let over = qj.abs() - r.buffer_start;
                let buffered = Mask(build(|l| r.buffer_weight != 0.0 && !(over.0[l] <= 0.0)));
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
        for z in &zeta {
            rare = rare | z.not_finite();
        }
        Outputs { zeta, j1, j2, rare }
    }
}

/// A period's reference advance of up to [`LANES`] planar loops (`None`: a lane not to
/// advance); returns per lane whether it succeeded, and the lanes the scalar code
/// advanced.
fn advance<const N: usize, const J: usize>(
    model: &Model,
    loops: &mut [Option<&mut Loop<N, J>>; LANES],
    lines: &[&TipTrajectory; LANES],
) -> ([bool; LANES], Mask) {
    let first = loops.iter().flatten().next().expect("a loop to advance");
    let dt = first.config.control_dt;
    let (n, h) = first.reference_steps(dt);
    let fd = first.fd_step;
    let x0 = first.x;
    let run = Mask(build(|l| loops[l].is_some()));
    let saved: [Option<(TipTarget, f64, TrigCache<1>)>; LANES] = std::array::from_fn(|l| {
        loops[l]
            .as_ref()
            .map(|lp| (lp.target, lp.target_t, lp.line_trig.clone()))
    });
    let mut st = Run {
        trig: LaneTrig::gather(loops),
        inp: Inputs {
            pos: [ZERO; 2],
            rot: [ZERO; 4],
            q: [ZERO; J],
            target: [ZERO; 4],
            twist: [ZERO; 3],
            soft: ZERO,
            gamma: [ZERO; N],
            g_att: ZERO,
        },
        rare: Mask::default(),
    };
    let mut x: [Cfg<J>; LANES] = std::array::from_fn(|l| loops[l].as_ref().map_or(x0, |lp| lp.x));
    let mut t: [f64; LANES] = build(|l| loops[l].as_ref().map_or(0.0, |lp| lp.t));
    let mut fresh: [bool; LANES] = build(|l| loops[l].as_ref().is_some_and(|lp| lp.zeta_d_fresh));
    for _ in 0..n {
        let mut k = [[CfgRate::<J>::zeros(); 4]; LANES];
        for stage in 0..4 {
            let at: [Cfg<J>; LANES] = std::array::from_fn(|l| {
                if stage == 0 {
                    x[l]
                } else {
                    Loop::<N, J>::add(&x[l], &k[l][stage - 1], C[stage] * h)
                }
            });
            let active = Mask(build(|l| run.0[l] && !(stage == 0 && fresh[l])));
            let times = build(|l| t[l] + C[stage] * h);
            let (z, _) = st.resolve(model, loops, lines, &at, &times, active);
            for (l, lp) in loops.iter().enumerate() {
                if let Some(lp) = lp {
                    let z = if active.0[l] { &z[l] } else { &lp.zeta_d };
                    k[l][stage] = lp.rate(&at[l], z);
                }
            }
        }
        fresh = [false; LANES];
        for l in 0..LANES {
            if run.0[l] {
                Loop::<N, J>::rk4_combine(&mut x[l], &k[l], h);
                t[l] += h;
            }
        }
    }
    // `FixedLoop::finish`.
    let (z, index) = st.resolve(model, loops, lines, &x, &t, run);
    let pairs: [(Cfg<J>, Cfg<J>); LANES] = std::array::from_fn(|l| {
        loops[l]
            .as_ref()
            .map_or((x0, x0), |lp| lp.flow_pair(&x[l], &z[l], fd))
    });
    let xp = std::array::from_fn(|l| pairs[l].0);
    let xm = std::array::from_fn(|l| pairs[l].1);
    let (zp, _) = st.resolve(model, loops, lines, &xp, &build(|l| t[l] + fd), run);
    let (zm, _) = st.resolve(model, loops, lines, &xm, &build(|l| t[l] - fd), run);
    let mut done = [false; LANES];
    for (l, lp) in loops.iter_mut().enumerate() {
        let Some(lp) = lp else { continue };
        if st.rare.0[l] {
            let (target, target_t, line_trig) = saved[l].clone().expect("a saved lane");
            (lp.target, lp.target_t, lp.line_trig) = (target, target_t, line_trig);
            done[l] = FixedLoop::advance_reference(&mut **lp, model, lines[l], dt).is_ok();
        } else {
            lp.x = x[l];
            lp.t = t[l];
            lp.zeta_d = z[l];
            lp.zeta_d_dot = (zp[l] - zm[l]) / (2.0 * fd);
            lp.zeta_d_fresh = true;
            lp.index = index[l];
            st.trig.scatter(l, &mut lp.backend.trig);
            done[l] = true;
        }
    }
    (done, st.rare & run)
}

/// The lanes' state through a period.
struct Run<const N: usize, const J: usize> {
    trig: LaneTrig<J>,
    /// The inputs of the last resolution (a lane that is not active keeps its last ones:
    /// its results are not read).
    inp: Inputs<N, J>,
    /// Lanes that the scalar code will advance instead.
    rare: Mask,
}

impl<const N: usize, const J: usize> Run<N, J> {
    /// `FixedLoop::resolve` in the `active` lanes at configurations `at` and times `t`:
    /// ζ and the index value per lane (zeros elsewhere).
    #[allow(clippy::type_complexity)]
    fn resolve(
        &mut self,
        model: &Model,
        loops: &mut [Option<&mut Loop<N, J>>; LANES],
        lines: &[&TipTrajectory; LANES],
        at: &[Cfg<J>; LANES],
        t: &[f64; LANES],
        active: Mask,
    ) -> ([SVector<f64, N>; LANES], [IndexValue; LANES]) {
        let inp = &mut self.inp;
        let mut j3 = [0.0; LANES];
        let mut first = None;
        for (l, lp) in loops.iter_mut().enumerate() {
            let Some(lp) = lp else { continue };
            if !active.0[l] {
                continue;
            }
            first.get_or_insert(l);
            lp.sample(lines[l], t[l]);
            let tg = &lp.target;
            if !about_y(&tg.rotation) {
                self.rare.0[l] = true;
            }
            let x = &at[l];
            let rot = x.att.to_rotation_matrix().into_inner();
            inp.pos[0].0[l] = x.pos.x;
            inp.pos[1].0[l] = x.pos.z;
            for (v, (i, j)) in inp.rot.iter_mut().zip([(0, 0), (0, 2), (2, 0), (2, 2)]) {
                v.0[l] = rot[(i, j)];
            }
            for k in 0..J {
                inp.q[k].0[l] = x.q[k];
            }
            inp.target[0].0[l] = tg.position.x;
            inp.target[1].0[l] = tg.position.z;
            inp.target[2].0[l] = tg.rotation[(0, 0)];
            inp.target[3].0[l] = tg.rotation[(0, 2)];
            inp.twist[0].0[l] = tg.linear_velocity.x;
            inp.twist[1].0[l] = tg.linear_velocity.z;
            inp.twist[2].0[l] = tg.angular_velocity.y;
            let r = &lp.resolver;
            inp.soft.0[l] = ramp(r.kappa_ramp, t[l] - lp.t0);
            for c in 0..N {
                inp.gamma[c].0[l] = lp.gamma[c];
            }
            let (roll, pitch, euler_rate) = if lp.kin.attitude {
                planar::attitude(&rot)
            } else {
                (0.0, 0.0, Matrix3::identity())
            };
            let (j3l, gw) = r.attitude_term(roll, pitch, &euler_rate);
            j3[l] = j3l;
            if let Some(gw) = gw {
                inp.g_att.0[l] = gw[1];
            }
        }
        let mut zeta = [SVector::<f64, N>::zeros(); LANES];
        let mut index = [IndexValue::default(); LANES];
        let Some(first) = first else {
            return (zeta, index);
        };
        let lp = loops[first].as_ref().expect("an active lane");
        let out = crate::lanes::dispatch(Core {
            model,
            backend: &lp.backend,
            r: &lp.resolver,
            has_att: lp.resolver.w3 != [0.0; 2],
            inp,
            trig: &mut self.trig,
            active,
        });
        let index_active = lp.resolver.index_active;
        for l in 0..LANES {
            if !active.0[l] {
                continue;
            }
            self.rare.0[l] |= out.rare.0[l];
            for (z, o) in zeta[l].iter_mut().zip(&out.zeta) {
                *z = o.0[l];
            }
            if index_active {
                index[l] = IndexValue {
                    j1: out.j1.0[l],
                    j2: out.j2.0[l],
                    j3: j3[l],
                };
            }
        }
        (zeta, index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::builder::Method;
    use crate::control::trajectory::TimeScaling;
    use crate::dynamics::kinematics;
    use crate::env::{ActionMode, TaskConfig};
    use crate::integrate::State;
    use crate::Data;
    use nalgebra::Vector3;

    /// Uniform in [−1, 1) from an LCG step of `s`.
    fn uniform(s: &mut u64) -> f64 {
        *s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// Eight planar loops (index `method`, σ₀ = `threshold` if given) from different
    /// starts, tool lines, start times and null-space actions, advanced `periods` periods
    /// on lanes and one by one (lane `skip` not at all), with the SMC run at a plant state
    /// 0.1 rad off in between (so that its trigonometry cache and the reference's take
    /// turns). Asserts equal saved states and ζ_d, ζ̇_d bit for bit after every period;
    /// returns the rare lanes of each period.
    fn lanes_against_scalar(
        method: Method,
        threshold: Option<f64>,
        skip: Option<usize>,
        periods: usize,
    ) -> Vec<Mask> {
        let model = Model::preset("paper-planar").unwrap();
        let nominal = model.with_payload(0.0, 0.0).unwrap();
        let cfg = TaskConfig {
            action_mode: ActionMode::Residual,
            controller_index: method,
            ..TaskConfig::default()
        };
        let mut cl = crate::env::controller::general(&model, &cfg).unwrap();
        if let Some(t) = threshold {
            cl.reference.resolver.config.dls.threshold = t;
        }
        let ctl = super::super::compile(cl, &nominal);
        let mut rng = 7u64;
        let mut laned: Vec<Box<dyn Controller>> = Vec::new();
        let mut scalar: Vec<Box<dyn Controller>> = Vec::new();
        let mut lines = Vec::new();
        let mut smc_states = Vec::new();
        for l in 0..LANES {
            let mut state = State::zeros(&model);
            for (q, j) in state.q.iter_mut().zip(model.joints.iter()) {
                let (mid, half) = (0.5 * (j.lower + j.upper), 0.5 * (j.upper - j.lower));
                // Every other lane inside the joint-limit buffer (above 0.8).
                let at = if l % 2 == 0 {
                    0.85 + 0.1 * uniform(&mut rng).abs()
                } else {
                    0.6
                };
                *q = mid + at * half * uniform(&mut rng).signum();
            }
            state.position = Vector3::new(uniform(&mut rng), 0.0, uniform(&mut rng));
            let mut data = Data::new(&model);
            let rot = state.attitude.to_rotation_matrix().into_inner();
            kinematics::update(&model, &mut data, &state.position, &rot, state.q.as_slice());
            let start = kinematics::end_effector(&model, &data);
            let offset = Vector3::new(uniform(&mut rng), 0.0, uniform(&mut rng));
            let turn = Vector3::new(0.0, 0.3 * uniform(&mut rng), 0.0);
            let t0 = 0.01 * l as f64;
            let line =
                TipTrajectory::line_by(start, offset, turn, t0, 0.2, TimeScaling::Cubic).unwrap();
            let gamma: Vec<f64> = (0..model.ndof()).map(|_| 0.2 * uniform(&mut rng)).collect();
            for set in [&mut laned, &mut scalar] {
                let mut c = ctl.boxed_clone();
                c.set_gamma(&gamma);
                c.reset(&nominal, &state, &line, t0).unwrap();
                set.push(c);
            }
            let mut off = state.clone();
            off.q.add_scalar_mut(0.1);
            smc_states.push(off);
            lines.push(line);
        }
        let mut rare = Vec::new();
        for p in 0..periods {
            let mut ok = [true; LANES];
            if let Some(s) = skip {
                ok[s] = false;
            }
            for l in 0..LANES {
                for c in [&mut laned[l], &mut scalar[l]] {
                    if (p + l) % 3 == 0 {
                        // A new γ clears the fresh first stage in this lane only.
                        let g: Vec<f64> =
                            (0..model.ndof()).map(|k| 0.01 * (p + k) as f64).collect();
                        c.set_gamma(&g);
                    }
                    c.control(&nominal, &smc_states[l]).unwrap();
                }
            }
            let mut it = laned.iter_mut().zip(&lines);
            let group = std::array::from_fn(|_| {
                let (c, line) = it.next().unwrap();
                (c.as_mut(), line)
            });
            let mask = end_periods(&nominal, group, &mut ok).expect("the lanes ran");
            rare.push(mask);
            for l in 0..LANES {
                if Some(l) == skip {
                    continue;
                }
                assert!(ok[l], "lane {l} failed in period {p}");
                scalar[l].end_period(&nominal, &lines[l]).unwrap();
                let (a, b) = (laned[l].desired_zeta(), scalar[l].desired_zeta());
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(a.0), bits(b.0), "ζ_d, lane {l}, period {p}");
                assert_eq!(bits(a.1), bits(b.1), "ζ̇_d, lane {l}, period {p}");
                assert!(
                    laned[l].save().unwrap() == scalar[l].save().unwrap(),
                    "saved state, lane {l}, period {p} ({method:?}, σ₀ {threshold:?})"
                );
            }
        }
        rare
    }

    #[test]
    fn the_laned_reference_is_the_scalar_one_bit_for_bit() {
        for method in Method::ALL {
            let rare = lanes_against_scalar(method, None, None, 30);
            // The paper's tasks keep σ_min well above σ₀: the lanes do it all.
            assert!(rare.iter().all(|m| !m.any()), "{method:?}: {rare:?}");
        }
        lanes_against_scalar(Method::Proposed, None, Some(3), 12);
    }

    #[test]
    fn lanes_on_a_rare_path_fall_back_to_the_scalar_code() {
        // σ₀ above every σ_min: every lane damped, every period.
        let rare = lanes_against_scalar(Method::Proposed, Some(3.0), None, 5);
        assert!(rare.iter().all(|m| m.0 == [true; LANES]));
        // Some σ₀ between the lanes' σ_min (or their trace bounds): a mixed group.
        let mixed = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2]
            .into_iter()
            .any(|t| {
                let rare = lanes_against_scalar(Method::Proposed, Some(t), Some(5), 5);
                rare.iter().any(|m| m.any() && m.0.contains(&false))
            });
        assert!(
            mixed,
            "no threshold gave a group with rare and common lanes"
        );
    }
}
