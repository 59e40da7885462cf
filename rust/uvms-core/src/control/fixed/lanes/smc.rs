//! The sliding-mode control law of the planar loop on lanes: `FixedLoop::compute` (the
//! pose error of `Planar::pose_error`'s pitch-only branch, e and ė, ζ_r, the terms of
//! [`super::dynamics`], the two Schur complements with their SPD inverses, K1, K2 and
//! the boundary layer) for a lane group at once, as one dispatched call ([`Law`]).
//!
//! Each lane's commanded τ is the scalar code's bit for bit: the same operations in the
//! same order (nalgebra 0.35's for its matrix products: a column-by-column `gemv`, each
//! entry (a₀ b₀ + a₁ b₁) + a₂ b₂ …), and the same factorisations (`SpdFactor`: the
//! adjugate for a 3 x 3 block, LDLᵀ otherwise). Then `apply_actuators`: the thrusts
//! T⁺ τ and their wrench on lanes, kept where they are within every limit (the common
//! case); a lane with a thrust beyond a limit (whose active set depends on the data), or
//! another allocation method, runs it by the scalar code.
//!
//! The rare paths are not restated: a lane whose attitude or reference attitude is not a
//! pure pitch, whose 3 x 3 block needs LDLᵀ (entries beyond about 1e±100), whose blocks
//! are not positive definite, or whose τ is not finite, is marked, and the scalar code
//! computes it (and gives its error). Nothing of a lane's controller is written before
//! then, so that the scalar code starts from the same state.

use super::config::LCfg;
use super::dynamics::dynamics;
use super::resolve::{angle, LaneTrig};
use super::{Loop, ZERO};
use crate::control::smc::apply_actuators;
use crate::lanes::{build, F64s, Mask, LANES};
use crate::linalg::cofactors3;
use crate::model::allocation::{Allocation, MAX_THRUSTERS};
use crate::model::Model;
use crate::state::State;
use nalgebra::SVector;

/// `FixedLoop::compute` for the loops of `loops` (`None`: a lane not to run) at their
/// plant states `states`; returns per lane whether it succeeded, and the lanes the scalar
/// code computed.
pub(super) fn control<const N: usize, const J: usize>(
    model: &Model,
    loops: &mut [Option<&mut Loop<N, J>>; LANES],
    states: &[&State; LANES],
) -> ([bool; LANES], Mask) {
    let (first, run) = super::present(loops);
    // (`trig` is not moved out of the block: the move was a `memcpy` per period.)
    let mut trig;
    let (tau, rare) = {
        let src = super::sources(loops, first);
        let st: [&State; LANES] =
            std::array::from_fn(|l| if run.0[l] { states[l] } else { states[first] });
        trig = LaneTrig::gather(src.map(|l| Some(&l.backend.trig)));
        let plant = LCfg {
            pos: build(|i| F64s::from_fn(|l| st[l].position[i])),
            att: build(|i| F64s::from_fn(|l| st[l].attitude.coords[i])),
            q: build(|i| F64s::from_fn(|l| st[l].q[i])),
        };
        let zeta = build(|c| F64s::from_fn(|l| st[l].zeta[c]));
        let x = LCfg::gather(&src.map(|l| &l.x));
        let zeta_d = build(|c| F64s::from_fn(|l| src[l].zeta_d[c]));
        let zeta_d_dot = build(|c| F64s::from_fn(|l| src[l].zeta_d_dot[c]));
        crate::lanes::dispatch(Law {
            model,
            smc: &src[first].smc,
            plant: &plant,
            zeta: &zeta,
            x: &x,
            zeta_d: &zeta_d,
            zeta_d_dot: &zeta_d_dot,
            trig: &mut trig,
            run,
        })
    };
    let common = Mask(build(|l| run.0[l] & !rare.0[l]));
    let (wrench, within) = allocate(model, &tau, loops, common);
    let nf = N - J;
    let mut done = [false; LANES];
    for (l, lp) in loops.iter_mut().enumerate() {
        let Some(lp) = lp else { continue };
        if rare.0[l] {
            done[l] = lp.compute(model, states[l]).is_ok();
            continue;
        }
        lp.tau_command = SVector::from_fn(|c, _| tau[c].0[l]);
        trig.scatter(l, &mut lp.backend.trig);
        if within.0[l] && lp.smc.allocation == Allocation::Bounded {
            // `apply_actuators` where T⁺ τ is within every limit: its thrusts are in
            // `lp.thrust` already, and its wrench in `wrench`.
            for (i, w) in wrench.iter().take(nf).enumerate() {
                lp.tau_applied[i] = w.0[l];
            }
            for (k, j) in model.joints.iter().enumerate() {
                let t = lp.tau_command[nf + k];
                lp.tau_applied[nf + k] = t.clamp(-j.max_torque, j.max_torque);
            }
        } else {
            apply_actuators(
                model,
                lp.smc.allocation,
                lp.tau_command.as_slice(),
                &mut lp.thrust,
                &mut lp.tau_applied,
            );
        }
        done[l] = true;
    }
    (done, rare & run)
}

/// The thrusts F = T⁺ τ_free of `apply_actuators` (`Thrusters::allocate`) in the `lanes`,
/// written into each lane's `thrust`, and their wrench T F (`Thrusters::wrench`), lane by
/// lane: each sum as `Iterator::sum`'s (from −0, in the same order). Returns the wrench and
/// the lanes whose thrusts are within every limit (where `Allocation::Bounded` keeps them;
/// none without thrusters or with more than [`MAX_THRUSTERS`]). The other lanes' `thrust`
/// is overwritten by `apply_actuators` after this.
fn allocate<const N: usize, const J: usize>(
    model: &Model,
    tau: &[F64s; N],
    loops: &mut [Option<&mut Loop<N, J>>; LANES],
    lanes: Mask,
) -> ([F64s; 6], Mask) {
    let th = &model.thrusters;
    let nf = N - J;
    let mut wrench = [F64s::splat(-0.0); 6];
    // (The loops' `thrust` and `tau_applied` have the model's sizes: [`agree`].)
    if th.is_empty()
        || th.len() > MAX_THRUSTERS
        || nf > 6
        || nf != model.nfree_vehicle()
        || !lanes.any()
    {
        return (wrench, Mask::default());
    }
    let mut within = lanes;
    for (j, t) in th.list.iter().enumerate() {
        let mut f = F64s::splat(-0.0);
        for (i, &ti) in tau.iter().take(nf).enumerate() {
            f += F64s::splat(th.allocation[(j, i)]) * ti;
        }
        within = Mask(build(|l| {
            within.0[l] & (f.0[l] <= t.max_thrust) & (f.0[l] >= t.min_thrust)
        }));
        for (i, w) in wrench.iter_mut().take(nf).enumerate() {
            *w += F64s::splat(th.config_free[(i, j)]) * f;
        }
        for (l, lp) in loops.iter_mut().enumerate() {
            if let Some(lp) = lp {
                if lanes.0[l] {
                    lp.thrust[j] = f.0[l];
                }
            }
        }
    }
    (wrench, within)
}

/// Whether the loops' SMC gains equal the first one's, their thrust and torque arrays have
/// `model`'s sizes (which [`allocate`] relies on), and `model` is in still water (the
/// lanes' dynamics are written for it).
pub(super) fn agree<const N: usize, const J: usize>(
    model: &Model,
    loops: &[Option<&mut Loop<N, J>>; LANES],
) -> bool {
    let mut present = loops.iter().flatten();
    let Some(first) = present.next() else {
        return false;
    };
    let a = &first.smc;
    let still = model.env.current.x == 0.0 && model.env.current.z == 0.0;
    let sized =
        |l: &Loop<N, J>| l.thrust.len() == model.thrusters.len() && l.tau_applied.len() == N;
    still
        && sized(first)
        && present.all(|l| {
            let b = &l.smc;
            // (Clones of one compiled loop have its settings and sizes.)
            l.template == first.template
                || (sized(l)
                    && a.lambda == b.lambda
                    && a.sqrt_rate == b.sqrt_rate
                    && a.layer_rate == b.layer_rate
                    && a.k2 == b.k2
                    && a.phi_min == b.phi_min
                    && a.componentwise == b.componentwise
                    && a.margin == b.margin
                    && a.mass_bound == b.mass_bound
                    && a.weight_bound == b.weight_bound)
        })
}

/// The control law's inputs for one lane group (each lane's plant state and reference),
/// as one dispatched operation; its output is τ_command (N) and the rare lanes. (The
/// lanes' arrays by reference: moved into the call, they cost a memcpy.)
struct Law<'a, const N: usize, const J: usize> {
    model: &'a Model,
    /// The first loop's gains (shared by the lanes: [`agree`]).
    smc: &'a super::super::Smc<N>,
    /// The plant's configuration and ζ.
    plant: &'a LCfg<J>,
    zeta: &'a [F64s; N],
    /// The reference configuration, ζ_d and ζ̇_d.
    x: &'a LCfg<J>,
    zeta_d: &'a [F64s; N],
    zeta_d_dot: &'a [F64s; N],
    trig: &'a mut LaneTrig<J>,
    run: Mask,
}

impl<const N: usize, const J: usize> pulp::WithSimd for Law<'_, N, J> {
    type Output = ([F64s; N], Mask);
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) -> ([F64s; N], Mask) {
        self.run()
    }
}

/// `a b` for an R x K and a K x C matrix (`[row][column]`), in nalgebra's order: each
/// entry a_i0 b_0j, then + a_ik b_kj for k = 1, 2, …
#[inline(always)]
fn product<const R: usize, const K: usize, const C: usize>(
    a: &[[F64s; K]; R],
    b: &[[F64s; C]; K],
) -> [[F64s; C]; R] {
    let mut out = [[ZERO; C]; R];
    for (o, ai) in out.iter_mut().zip(a) {
        for (j, oj) in o.iter_mut().enumerate() {
            let mut v = ai[0] * b[0][j];
            for k in 1..K {
                v = ai[k] * b[k][j] + v;
            }
            *oj = v;
        }
    }
    out
}

/// Rows `f(0)`, `f(1)`, … (`build` for arrays of arrays, which have no `Default` for a
/// generic length).
#[inline(always)]
fn build_rows<const R: usize, const C: usize>(
    mut f: impl FnMut(usize) -> [F64s; C],
) -> [[F64s; C]; R] {
    let mut out = [[ZERO; C]; R];
    for (i, o) in out.iter_mut().enumerate() {
        *o = f(i);
    }
    out
}

/// `a − b`, entry by entry.
#[inline(always)]
fn difference<const R: usize, const C: usize>(
    a: &[[F64s; C]; R],
    b: &[[F64s; C]; R],
) -> [[F64s; C]; R] {
    let mut out = *a;
    for (o, bi) in out.iter_mut().zip(b) {
        for (x, y) in o.iter_mut().zip(bi) {
            *x -= *y;
        }
    }
    out
}

/// `SpdFactor::new(a)?.inverse()` of the symmetric M x M `a` (its lower triangle read):
/// the adjugate over the determinant for M = 3, else by LDLᵀ; and the lanes where the
/// scalar code takes another path (LDLᵀ for a 3 x 3 matrix outside the adjugate's range)
/// or fails (not positive definite, NaN included), whose inverse is not meaningful.
// (Negated comparisons where the scalar code has them: NaN takes the same side; indexed
// as the scalar code.)
#[allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]
#[inline(always)]
fn spd_inverse<const M: usize>(a: &[[F64s; M]; M]) -> ([[F64s; M]; M], Mask) {
    let mut out = [[ZERO; M]; M];
    if M == 3 {
        let lower = [a[0][0], a[1][0], a[2][0], a[1][1], a[2][1], a[2][2]];
        let (cof, det) = cofactors3(lower);
        let inv_det = 1.0 / det;
        let cof_bad = F64s::any_not_finite(&cof);
        let fail = Mask(build(|l| {
            // (`&`, not `&&`: no branch per lane.)
            let adjugate = det.0[l].is_normal() & inv_det.0[l].is_normal() & !cof_bad.0[l];
            let definite = (lower[0].0[l] > 0.0) & (cof[5].0[l] > 0.0) & (det.0[l] > 0.0);
            !(adjugate & definite)
        }));
        let [c00, c01, c02, c11, c12, c22] = cof;
        let adj = [[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]];
        for (o, row) in out.iter_mut().zip(&adj) {
            for (x, c) in o.iter_mut().zip(row) {
                *x = *c * inv_det;
            }
        }
        return (out, fail);
    }
    // `Ldlt::new`, then `Ldlt::inverse` (its solve on the identity).
    let mut l = *a;
    let mut d = [ZERO; M];
    let mut inv_d = [ZERO; M];
    let mut w = [ZERO; M];
    let mut fail = Mask::default();
    for j in 0..M {
        let mut dj = a[j][j];
        for k in 0..j {
            w[k] = l[j][k] * d[k];
            dj -= l[j][k] * w[k];
        }
        fail = fail | dj.not_positive();
        d[j] = dj;
        inv_d[j] = 1.0 / dj;
        for i in j + 1..M {
            let mut v = a[i][j];
            for k in 0..j {
                v -= l[i][k] * w[k];
            }
            l[i][j] = v * inv_d[j];
        }
    }
    for (i, row) in out.iter_mut().enumerate() {
        row[i] = F64s::splat(1.0);
    }
    for c in 0..M {
        for i in 0..M {
            let mut v = out[i][c];
            for k in 0..i {
                v -= l[i][k] * out[k][c];
            }
            out[i][c] = v;
        }
        for i in 0..M {
            out[i][c] = out[i][c] * inv_d[i];
        }
        for i in (0..M).rev() {
            let mut v = out[i][c];
            for k in i + 1..M {
                v -= l[k][i] * out[k][c];
            }
            out[i][c] = v;
        }
    }
    (out, fail)
}

impl<const N: usize, const J: usize> Law<'_, N, J> {
    /// `FixedLoop::compute` up to `apply_actuators`: τ_command, and the rare lanes.
    #[inline(always)]
    fn run(self) -> ([F64s; N], Mask) {
        let smc = self.smc;
        let (p, x, z, zd) = (self.plant, self.x, self.zeta, self.zeta_d);
        // `Planar::pose_error`, its pitch-only branch (ζ's vehicle rows are u, w, q_pitch).
        let pitch_only = |a: &[F64s; 4], l: usize| (a[0].0[l] == 0.0) & (a[2].0[l] == 0.0);
        let mut rare = Mask(build(|l| !(pitch_only(&p.att, l) & pitch_only(&x.att, l))));
        let rot = p.rotation();
        let rd = x.rotation();
        let (c, s) = (rot[0], rot[1]);
        let (cd, sd) = (rd[0], rd[1]);
        let (ce, se) = (c * cd + s * sd, c * sd - s * cd);
        let (dpx, dpz) = (x.pos[0] - p.pos[0], x.pos[2] - p.pos[2]);
        let (epx, epz) = (c * dpx - s * dpz, s * dpx + c * dpz);
        let wy = z[2];
        let eo = angle(ce, se);
        let e: [F64s; N] = build(|k| match k {
            0 => epx,
            1 => epz,
            2 => eo,
            _ => x.q[k - 3] - p.q[k - 3],
        });
        let e_dot: [F64s; N] = build(|k| match k {
            0 => -wy * epz + ce * zd[0] + se * zd[1] - z[0],
            1 => wy * epx - se * zd[0] + ce * zd[1] - z[1],
            2 => zd[2] - wy,
            _ => zd[k] - z[k],
        });
        let zeta_r: [F64s; N] = build(|k| zd[k] + smc.lambda[k] * e[k]);
        let zeta_r_dot: [F64s; N] = build(|k| self.zeta_d_dot[k] + smc.lambda[k] * e_dot[k]);
        let s: [F64s; N] = build(|k| zeta_r[k] - z[k]);
        let dy = dynamics::<N, J>(
            self.model,
            p,
            &rot,
            (z, &zeta_r, &zeta_r_dot),
            self.trig,
            self.run,
        );
        // K1's blocks: the Schur complements S_A = A − B C⁻¹ Bᵀ and S_C = C − Bᵀ A⁻¹ B of
        // M̂ = [A B; Bᵀ C], and the diagonal of M̂⁻¹ from their inverses.
        let (a, b, cc) = (&dy.a, &dy.b, &dy.c);
        let bt: [[F64s; 3]; J] = build_rows(|j| [b[0][j], b[1][j], b[2][j]]);
        let (a_inv, fa) = spd_inverse(a);
        let (c_inv, fc) = spd_inverse(cc);
        let s_a = difference(a, &product(&product(b, &c_inv), &bt));
        let s_c = difference(cc, &product(&product(&bt, &a_inv), b));
        let (s_a_inv, fsa) = spd_inverse(&s_a);
        let (s_c_inv, fsc) = spd_inverse(&s_c);
        rare = rare | fa | fc | fsa | fsc;
        let u: [F64s; N] = build(|k| smc.sqrt_rate[k] * s[k]);
        let mut tau = [ZERO; N];
        for k in 0..N {
            let (diag, k1) = if k < 3 {
                let row = &s_a[k];
                let mut v = row[0] * u[0];
                for j in 1..3 {
                    v = row[j] * u[j] + v;
                }
                (s_a_inv[k][k], v)
            } else {
                let row = &s_c[k - 3];
                let mut v = row[0] * u[3];
                for j in 1..J {
                    v = row[j] * u[3 + j] + v;
                }
                (s_c_inv[k - 3][k - 3], v)
            };
            let k1s = smc.sqrt_rate[k] * k1;
            let bound = if smc.componentwise {
                smc.mass_bound * (dy.unit_mass[k] + dy.unit_coriolis[k]).abs()
                    + smc.weight_bound * dy.unit_gravity[k].abs()
            } else {
                ZERO
            };
            let k2 = smc.k2[k] + smc.margin * bound;
            let layer_gain = smc.layer_rate[k] / diag;
            let phi = (k2 / layer_gain).max(smc.phi_min[k]);
            tau[k] = dy.tau[k] + k1s + k2 * (s[k] / phi).clamp(-1.0, 1.0);
        }
        (tau, rare | F64s::any_not_finite(&tau))
    }
}

#[cfg(test)]
mod tests {
    use super::super::control_group;
    use super::super::tests::uniform;
    use crate::control::trajectory::{TimeScaling, TipTrajectory};
    use crate::control::Controller;
    use crate::lanes::LANES;
    use crate::model::Model;
    use crate::state::State;
    use nalgebra::{UnitQuaternion, Vector3};

    /// A random plant state of `model`: pitch within ±0.3 rad, joints within their
    /// limits, ζ within ±`speed`.
    fn state(model: &Model, rng: &mut u64, speed: f64) -> State {
        let mut s = State::zeros(model);
        s.position = Vector3::new(uniform(rng), 0.0, uniform(rng));
        s.attitude = UnitQuaternion::from_euler_angles(0.0, 0.3 * uniform(rng), 0.0);
        for (q, j) in s.q.iter_mut().zip(model.joints.iter()) {
            *q = 0.5 * (j.lower + j.upper) + 0.45 * (j.upper - j.lower) * uniform(rng);
        }
        for z in s.zeta.iter_mut() {
            *z = speed * uniform(rng);
        }
        s
    }

    /// The SMC of eight paper loops on lanes and one by one, at random plant states
    /// (slow and fast, so that the links' drag quadrature splits in some lanes), and with
    /// a non-finite state in lane 5: every output, the trigonometry caches and the saved
    /// state bit for bit, the failing lane failing alike (by the scalar code).
    #[test]
    fn the_laned_smc_is_the_scalar_one_bit_for_bit() {
        let (model, nominal, ctl) = super::super::tests::paper_loop();
        let mut rng = 11u64;
        let (mut laned, mut scalar, mut starts) = (Vec::new(), Vec::new(), Vec::new());
        for l in 0..LANES {
            let start = state(&model, &mut rng, 0.0);
            starts.push(start.clone());
            let mut data = crate::Data::new(&model);
            let rot = start.attitude.to_rotation_matrix().into_inner();
            crate::dynamics::kinematics::update(
                &model,
                &mut data,
                &start.position,
                &rot,
                start.q.as_slice(),
            );
            let tip = crate::dynamics::kinematics::end_effector(&model, &data);
            let line = TipTrajectory::line_by(
                tip,
                Vector3::new(0.2, 0.0, -0.1),
                Vector3::new(0.0, 0.1, 0.0),
                0.0,
                1.0,
                TimeScaling::Cubic,
            )
            .unwrap();
            let mut c = ctl.boxed_clone();
            c.reset(&nominal, &start, &line, 0.01 * l as f64).unwrap();
            laned.push(c.boxed_clone());
            scalar.push(c);
        }
        let mut failed = 0;
        // Lanes whose thrusts are within every limit (on lanes) and at a limit (by the
        // scalar code's bounded allocation).
        let mut saturated = [0; 2];
        for round in 0..12 {
            let speed = if round % 2 == 0 { 0.05 } else { 1.0 };
            // Every third round at the start states, near the references: small thrusts.
            let mut states: Vec<State> = if round % 3 == 2 {
                starts.clone()
            } else {
                (0..LANES).map(|_| state(&model, &mut rng, speed)).collect()
            };
            if round == 7 {
                states[5].zeta[1] = f64::NAN;
            }
            let mut it = laned.iter_mut().zip(&states);
            let group: [(&mut (dyn Controller + 'static), &State); LANES] =
                std::array::from_fn(|_| {
                    let (c, s) = it.next().unwrap();
                    (c.as_mut(), s)
                });
            let mut ok = [true; LANES];
            let rare = control_group(&nominal, group, &mut ok).expect("the lanes ran");
            for l in 0..LANES {
                let want = scalar[l].control(&nominal, &states[l]).is_ok();
                assert_eq!(ok[l], want, "lane {l}, round {round}");
                assert_eq!(rare.0[l], !want, "lane {l}, round {round}");
                if !want {
                    failed += 1;
                    continue;
                }
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let (a, b) = (laned[l].actuators(), scalar[l].actuators());
                let at_limit =
                    b.0.iter()
                        .zip(&nominal.thrusters.list)
                        .any(|(f, t)| *f >= t.max_thrust || *f <= t.min_thrust);
                saturated[usize::from(at_limit)] += 1;
                assert_eq!(bits(a.0), bits(b.0), "thrusts, lane {l}, round {round}");
                assert_eq!(bits(a.1), bits(b.1), "τ, lane {l}, round {round}");
                assert!(
                    laned[l].save().unwrap() == scalar[l].save().unwrap(),
                    "saved state, lane {l}, round {round}"
                );
            }
        }
        assert_eq!(failed, 1);
        assert!(saturated[0] > 0 && saturated[1] > 0, "{saturated:?}");
    }

    /// The lanes run only for loops whose thrust arrays have the model's size: a model with
    /// one more thruster than the loops were compiled for is refused (the scalar code then
    /// runs), and the loops' own model is taken. So is a group with a loop of another
    /// compilation (another template, equal gains) for that five-thruster model.
    #[test]
    fn the_lanes_refuse_a_model_with_another_thruster_count() {
        type L = super::super::Loop<6, 3>;
        let (_, nominal, mut ctl) = super::super::tests::paper_loop();
        let mut list = nominal.thrusters.list.clone();
        list.push(list[0].clone());
        let mut other = nominal.clone();
        other.thrusters = std::sync::Arc::new(
            crate::model::thrusters::Thrusters::new(list, &nominal.free_vehicle)
                .expect("thrusters"),
        );
        let cfg = crate::env::TaskConfig {
            action_mode: crate::env::ActionMode::Residual,
            ..crate::env::TaskConfig::default()
        };
        let general = crate::env::controller::general(&other, &cfg).unwrap();
        let mut ctl5 = super::super::super::compile(general, &other);
        let lp = ctl
            .as_any_mut()
            .and_then(|a| a.downcast_mut::<L>())
            .expect("a loop");
        let lp5 = ctl5
            .as_any_mut()
            .and_then(|a| a.downcast_mut::<L>())
            .expect("a loop");
        let mut loops: [Option<&mut L>; LANES] = Default::default();
        loops[0] = Some(lp);
        assert!(super::agree(&nominal, &loops));
        assert!(!super::agree(&other, &loops));
        loops[1] = Some(lp5);
        assert!(!super::agree(&nominal, &loops));
    }
}
