//! The SMC's terms of the planar loop on lanes, for one model shared by the lanes (the
//! nominal one): `Planar::dynamics`, i.e. the body poses at the plant state through the
//! joints' trigonometry cache, `planar::rnea_two_velocity` (still water) and
//! `planar::crba`, written out per lane: the same IEEE operations in the same order as
//! the scalar code (nalgebra 0.35's order for its matrix-vector products, products by the
//! zero entries of the joint axes included), so each lane's terms are the scalar ones bit
//! for bit (tested in [`super::smc`]). The one branch on the state, the drag quadrature's
//! split where a link's normal speed changes sign, is computed both ways and selected per
//! lane.

use super::config::LCfg;
use super::resolve::LaneTrig;
use super::ZERO;
use crate::dynamics::planar::{block, Pose2, GL_W, GL_X, PLANE};
use crate::dynamics::planar_lanes::{add_to, cross_force, cross_motion, mat_vec, LPose, M3, V3};
use crate::lanes::{build, F64s, Mask};
use crate::model::hydro::Cylinder;
use crate::model::Model;
use nalgebra::Matrix3;

/// The SMC's terms per lane ([`super::super::ControlDynamics`]): M ζ̇_r + C ζ_r + D ζ_r + G,
/// the unit tool mass's M₁ ζ̇_r, C₁ ζ_r and G₁ (N each), and M̂'s blocks [A B; Bᵀ C]
/// (vehicle 3 x 3, coupling 3 x J, joints J x J; `[row][column]`).
pub(super) struct Terms<const N: usize, const J: usize> {
    pub tau: [F64s; N],
    pub unit_mass: [F64s; N],
    pub unit_coriolis: [F64s; N],
    pub unit_gravity: [F64s; N],
    pub a: M3,
    pub b: [[F64s; J]; 3],
    pub c: [[F64s; J]; J],
}

/// One body's two-velocity RNEA values per lane (`planar::BodyScratch`'s): its pose in
/// the earth frame, twist, reference twist, acceleration and its J̇ζ_r part.
#[derive(Clone, Copy, Default)]
struct Body {
    world: LPose,
    vel: V3,
    w: V3,
    acc: V3,
    avel: V3,
}

/// A constant 3 x 3 matrix in every lane.
#[inline(always)]
fn splat3(m: &Matrix3<f64>) -> M3 {
    build(|r| build(|c| F64s::splat(m[(r, c)])))
}

/// `a + b`, `a − b` and `s b` of in-plane 3-vectors, entry by entry.
#[inline(always)]
fn plus(a: &V3, b: &V3) -> V3 {
    build(|i| a[i] + b[i])
}

#[inline(always)]
fn minus(a: &V3, b: &V3) -> V3 {
    build(|i| a[i] - b[i])
}

/// The joint axis (0, 0, a) times `x`, as nalgebra's `Vector3 * f64` forms it.
#[inline(always)]
fn axis_times(a: f64, x: F64s) -> V3 {
    [0.0 * x, 0.0 * x, a * x]
}

/// `planar::body_coriolis`: v ×* (I w) + I (v × w).
#[inline(always)]
fn body_coriolis(i: &M3, v: &V3, w: &V3) -> V3 {
    plus(
        &cross_force(v, &mat_vec(i, w)),
        &mat_vec(i, &cross_motion(v, w)),
    )
}

/// One Gauss–Legendre segment [s0, s1] of `planar::cylinder_drag_two_velocity`'s normal
/// force and moment, added to `fm` (in the scalar code's order).
#[inline(always)]
fn segment(ab: (F64s, F64s), ce: (F64s, F64s), k_n: f64, s: (F64s, F64s), fm: &mut (F64s, F64s)) {
    let (a, b) = ab;
    let (c, e) = ce;
    let half = 0.5 * (s.1 - s.0);
    let mid = 0.5 * (s.1 + s.0);
    for (xi, wi) in GL_X.iter().zip(GL_W.iter()) {
        let s = mid + half * *xi;
        let f = -k_n * (a + b * s).abs() * (c + e * s) * *wi * half;
        fm.0 += f;
        fm.1 += s * f;
    }
}

/// `planar::cylinder_drag_two_velocity` per lane: the quadrature split at the normal
/// speed's zero where it lies inside the link, in the lanes where it does.
#[inline(always)]
fn cylinder_drag_two_velocity(cyl: &Cylinder, v: &V3, w: &V3, rho: f64) -> V3 {
    let (dx, dz) = (cyl.dir.x, cyl.dir.z);
    let (nx, nz) = (dz, -dx);
    let vt = v[0] * dx + v[1] * dz;
    let wt = w[0] * dx + w[1] * dz;
    let ab = (v[0] * nx + v[1] * nz, v[2]);
    let ce = (w[0] * nx + w[1] * nz, w[2]);
    let k_n = 0.5 * rho * cyl.drag_coefficient * cyl.diameter;
    let big_l = F64s::splat(cyl.length);
    let (a, b) = ab;
    let s_star = F64s::from_fn(|l| {
        if b.0[l] != 0.0 {
            -a.0[l] / b.0[l]
        } else {
            -1.0
        }
    });
    let split = Mask(build(|l| (s_star.0[l] > 0.0) & (s_star.0[l] < cyl.length)));
    let mut whole = (ZERO, ZERO);
    if split.0.contains(&false) {
        segment(ab, ce, k_n, (ZERO, big_l), &mut whole);
    }
    let mut parts = (ZERO, ZERO);
    if split.any() {
        segment(ab, ce, k_n, (ZERO, s_star), &mut parts);
        segment(ab, ce, k_n, (s_star, big_l), &mut parts);
    }
    let fn_ = F64s::select(split, parts.0, whole.0);
    let m = F64s::select(split, parts.1, whole.1);
    let k_t = 0.5 * rho * cyl.skin_friction_coefficient * std::f64::consts::PI * cyl.diameter;
    let ft = -k_t * vt.abs() * wt * cyl.length;
    [fn_ * nx + ft * dx, fn_ * nz + ft * dz, m]
}

/// `planar::project_planar`'s step onto the parent: the joint's row of generalised force
/// from the wrench `f` on the body of joint `k`, and `f` in the parent's frame.
#[inline(always)]
fn to_parent(model: &Model, local: &LPose, k: usize, f: &V3) -> (F64s, V3) {
    (model.joints[k].axis.y * f[2], local.force_to_parent(f))
}

/// Body `i`'s wrench in the two-velocity RNEA (still water): I (a + a_v) + K(I, v) w, the
/// vehicle's damping or the link's drag, and the restoring force.
#[inline(always)]
fn body_force(model: &Model, i: usize, b: &Body) -> V3 {
    let env = &model.env;
    let body = &model.bodies[i];
    let (v, w) = (b.vel, b.w);
    let inertia = splat3(&block(&body.inertia));
    let inertial = mat_vec(&inertia, &plus(&b.acc, &b.avel));
    let mut f = plus(&inertial, &body_coriolis(&inertia, &v, &w));
    if i == 0 {
        for (k, &full) in PLANE.iter().enumerate() {
            let d = model.linear_damping[full] + model.quadratic_damping[full] * v[k].abs();
            f[k] += d * w[k];
        }
    } else {
        f = minus(
            &f,
            &cylinder_drag_two_velocity(&model.cylinders[i - 1], &v, &w, env.rho),
        );
    }
    let (gx, gz) = b.world.earth_to_body(ZERO, F64s::splat(env.g));
    let (wg, wb) = (body.mass, -env.rho * body.volume);
    let n = (body.com.z * gx - body.com.x * gz) * wg + (body.cob.z * gx - body.cob.x * gz) * wb;
    minus(&f, &[gx * (wg + wb), gz * (wg + wb), n])
}

/// `Planar::dynamics` (`update::<true>`, `planar::rnea_two_velocity`, `planar::crba`) for
/// the plant configurations `plant` (their rotation entries `rot`, as
/// [`LCfg::rotation`] gives them) and velocities ζ, reference ζ_r and ζ̇_r (N each,
/// ζ = [u, w, q_pitch, q̇]), on `model` in still water (the caller checks). The joint
/// angles' (sin, cos) come from `trig` in the `active` lanes, as the scalar code's cache.
/// The bodies are streamed root to tip (each one's values from its parent's), so that
/// only the joint poses and the wrenches are kept per body.
#[inline(always)]
pub(super) fn dynamics<const N: usize, const J: usize>(
    model: &Model,
    plant: &LCfg<J>,
    rot: &[F64s; 5],
    (zeta, zeta_r, zeta_r_dot): (&[F64s; N], &[F64s; N], &[F64s; N]),
    trig: &mut LaneTrig<J>,
    active: Mask,
) -> Terms<N, J> {
    // `planar::update_with::<true>`: joint k's pose in its parent. (Loops, not closures
    // through `build`: a closure that stays out of line runs as baseline code, measured
    // at 5 % of a `residual` step's instructions here.)
    let mut local = [LPose::default(); J];
    for (k, (l, j)) in local.iter_mut().zip(model.joints.iter()).enumerate() {
        let (s, c) = trig.sin_cos(k, j.axis.y * plant.q[k], active);
        *l = LPose::joint(j.origin_offset_xz, &Pose2::of(&j.origin), s, c);
    }
    // The two-velocity RNEA's forward pass, each body's wrench as it comes.
    let mut cur = Body {
        world: LPose {
            r00: rot[0],
            r02: rot[1],
            r20: rot[2],
            r22: rot[4],
            px: plant.pos[0],
            pz: plant.pos[2],
        },
        vel: [zeta[0], zeta[1], zeta[2]],
        w: [zeta_r[0], zeta_r[1], zeta_r[2]],
        acc: [zeta_r_dot[0], zeta_r_dot[1], zeta_r_dot[2]],
        avel: [ZERO; 3],
    };
    let mut f0 = body_force(model, 0, &cur);
    let mut fl = [[ZERO; 3]; J];
    for (k, fk) in fl.iter_mut().enumerate() {
        let (l, parent) = (&local[k], cur);
        let axis = model.joints[k].axis.y;
        let (qd, qrd, qrdd) = (zeta[3 + k], zeta_r[3 + k], zeta_r_dot[3 + k]);
        let w = plus(&l.motion_to_child(&parent.w), &axis_times(axis, qrd));
        let wr = minus(&w, &axis_times(axis, qrd));
        cur = Body {
            world: parent.world.compose(l),
            vel: plus(&l.motion_to_child(&parent.vel), &axis_times(axis, qd)),
            w,
            acc: plus(&l.motion_to_child(&parent.acc), &axis_times(axis, qrdd)),
            avel: plus(
                &l.motion_to_child(&parent.avel),
                &cross_motion(&wr, &axis_times(axis, qd)),
            ),
        };
        *fk = body_force(model, k + 1, &cur);
    }
    // The backward pass (`project_planar`) and the joints' friction.
    let mut tau_q = [ZERO; J];
    for k in (0..J).rev() {
        let (t, fp) = to_parent(model, &local[k], k, &fl[k]);
        tau_q[k] = t;
        add_to(if k > 0 { &mut fl[k - 1] } else { &mut f0 }, &fp);
    }
    let tau = build(|i| {
        if i < 3 {
            f0[i]
        } else {
            tau_q[i - 3] + model.joints[i - 3].damping * zeta_r[i]
        }
    });
    // A unit point mass at the tool origin of the last body (`project_from_last`); `cur`
    // is that body.
    let c = model.tip.pos;
    let ip = splat3(&block(&crate::spatial::rigid_inertia(
        1.0,
        &c,
        &Matrix3::zeros(),
    )));
    let (gx, gz) = cur.world.earth_to_body(ZERO, F64s::splat(model.env.g));
    let mut wrenches = [
        mat_vec(&ip, &cur.acc),
        plus(
            &mat_vec(&ip, &cur.avel),
            &body_coriolis(&ip, &cur.vel, &cur.w),
        ),
        [-gx, -gz, -(c.z * gx - c.x * gz)],
    ];
    let mut units_q = [[ZERO; J]; 3];
    for k in (0..J).rev() {
        for (wk, uq) in wrenches.iter_mut().zip(units_q.iter_mut()) {
            let (t, fp) = to_parent(model, &local[k], k, wk);
            uq[k] = t;
            *wk = fp;
        }
    }
    let unit = |u: usize| {
        build(|i| {
            if i < 3 {
                wrenches[u][i]
            } else {
                units_q[u][i - 3]
            }
        })
    };
    let (a, b, c) = crba::<J>(model, &local);
    Terms {
        tau,
        unit_mass: unit(0),
        unit_coriolis: unit(1),
        unit_gravity: unit(2),
        a,
        b,
        c,
    }
}

/// `planar::crba` on the joint poses `local`: M̂'s blocks A (3 x 3), B (3 x J) and C
/// (J x J), each entry as the scalar code forms it.
// (Indexed as the scalar code, which walks the chain by index.)
#[allow(clippy::needless_range_loop)]
#[inline(always)]
fn crba<const J: usize>(model: &Model, local: &[LPose; J]) -> (M3, [[F64s; J]; 3], [[F64s; J]; J]) {
    // Composite inertias: the vehicle's, and link k's (body k + 1).
    let mut a = splat3(&block(&model.bodies[0].inertia));
    let mut links: [M3; J] = build(|k| splat3(&block(&model.bodies[k + 1].inertia)));
    for k in (0..J).rev() {
        let ic = local[k].inertia_to_parent(&links[k]);
        let parent = if k > 0 { &mut links[k - 1] } else { &mut a };
        for (row, add) in parent.iter_mut().zip(&ic) {
            for (x, y) in row.iter_mut().zip(add) {
                *x += *y;
            }
        }
    }
    let mut b = [[ZERO; J]; 3];
    let mut c = [[ZERO; J]; J];
    for k in 0..J {
        // Column 3 + k: joint k's axis through its subtree's composite inertia, carried to
        // each ancestor's joint and to the vehicle.
        let axis = model.joints[k].axis.y;
        let mut f: V3 = build(|r| links[k][r][2] * axis);
        c[k][k] = axis * f[2];
        let mut j = k;
        loop {
            f = local[j].force_to_parent(&f);
            if j == 0 {
                for r in 0..3 {
                    b[r][k] = f[r];
                }
                break;
            }
            j -= 1;
            let v = model.joints[j].axis.y * f[2];
            c[j][k] = v;
            c[k][j] = v;
        }
    }
    (a, b, c)
}
