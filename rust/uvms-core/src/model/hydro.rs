//! Hydrodynamics of the arm's cylindrical links by strip theory: cross-flow added mass
//! (exact integral, since it is quadratic along the link) and cross-flow drag
//! ½ ρ C_d D |v_n| v_n per unit length plus axial skin friction, integrated by
//! Gauss–Legendre quadrature split at the point of least normal speed (where |v_n| v_n is
//! least smooth), so that force and moment are accurate to well under 1 % of the exact
//! integral (tested against a fine reference).
//!
//! All vectors are in the link frame at the link origin (on the joint axis); the cylinder
//! runs from the origin to `length * dir`.

use crate::spatial::{skew, stack};
use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

/// Geometry and coefficients of one link cylinder.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cylinder {
    /// Unit axis direction in the link frame.
    pub dir: Vector3<f64>,
    /// Length L, m.
    pub length: f64,
    /// Diameter D, m.
    pub diameter: f64,
    /// Cross-flow drag coefficient C_d.
    pub drag_coefficient: f64,
    /// Axial skin-friction coefficient C_f (on the wetted perimeter π D).
    pub skin_friction_coefficient: f64,
}

const GL_X: [f64; 3] = [-0.774_596_669_241_483_4, 0.0, 0.774_596_669_241_483_4];
const GL_W: [f64; 3] = [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0];

/// 6x6 added-mass matrix (linear-first, at the link origin) of a slender cylinder:
/// per unit length `ρ π D²/4 · (C_a (I − d dᵀ) + C_a,axial d dᵀ)`, integrated along the axis.
pub fn cylinder_added_mass(cyl: &Cylinder, ca: f64, ca_axial: f64, rho: f64) -> Matrix6<f64> {
    let d = cyl.dir;
    let area = std::f64::consts::PI * cyl.diameter * cyl.diameter / 4.0;
    let ddt = d * d.transpose();
    let a = (Matrix3::identity() - ddt) * (rho * area * ca) + ddt * (rho * area * ca_axial);
    // The integrand Bᵀ A B with B = [I, −[r]×], r = s d, is quadratic in s: two-point
    // Gauss–Legendre is exact.
    let mut out = Matrix6::zeros();
    let half = cyl.length / 2.0;
    for xi in [-1.0 / 3f64.sqrt(), 1.0 / 3f64.sqrt()] {
        let s = half * (1.0 + xi);
        let rx = skew(&(d * s));
        let mut b = nalgebra::Matrix3x6::zeros();
        b.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        b.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rx));
        out += b.transpose() * a * b * half;
    }
    out
}

/// Drag wrench (linear-first, link frame, at the link origin) on a cylinder whose link
/// moves with twist `v_rel` relative to the water (link frame).
#[inline]
pub fn cylinder_drag(cyl: &Cylinder, v_rel: &Vector6<f64>, rho: f64) -> Vector6<f64> {
    cylinder_drag_two_velocity(cyl, v_rel, v_rel, rho)
}

/// Two-velocity strip-theory drag D(v) w (link frame, at the link origin): per unit length
/// −½ρC_dD |v_n| w_n and axial −½ρC_f πD |v_t| w_t, for the relative twist `v` and a
/// reference twist `w` (the sliding-mode controller's D(ζ)ζ_r); `w = v` is the drag.
/// Quadrature: 3-point Gauss–Legendre on each side of the point of least |v_n|.
pub fn cylinder_drag_two_velocity(
    cyl: &Cylinder,
    v: &Vector6<f64>,
    w: &Vector6<f64>,
    rho: f64,
) -> Vector6<f64> {
    let d = cyl.dir;
    let vl = Vector3::new(v[0], v[1], v[2]);
    let wl = Vector3::new(w[0], w[1], w[2]);
    // Point velocities along the axis: v + s (ω × d). Their axial parts are constant.
    let vt = vl.dot(&d);
    let a_n = vl - d * vt;
    let b = Vector3::new(v[3], v[4], v[5]).cross(&d);
    let wt = wl.dot(&d);
    let c_n = wl - d * wt;
    let e = Vector3::new(w[3], w[4], w[5]).cross(&d);
    let k_n = 0.5 * rho * cyl.drag_coefficient * cyl.diameter;
    let big_l = cyl.length;
    let mut force = Vector3::zeros();
    let mut moment = Vector3::zeros();
    let mut segment = |s0: f64, s1: f64| {
        let half = 0.5 * (s1 - s0);
        let mid = 0.5 * (s1 + s0);
        for (xi, wi) in GL_X.iter().zip(GL_W.iter()) {
            let s = mid + half * xi;
            let vn = a_n + b * s;
            let f = (c_n + e * s) * (-k_n * vn.norm() * wi * half);
            force += f;
            moment += (d * s).cross(&f);
        }
    };
    let bb = b.norm_squared();
    let s_star = if bb > 0.0 { -a_n.dot(&b) / bb } else { -1.0 };
    if s_star > 0.0 && s_star < big_l {
        segment(0.0, s_star);
        segment(s_star, big_l);
    } else {
        segment(0.0, big_l);
    }
    // Axial skin friction, uniform along the link: no moment about the origin (on the axis).
    let k_t = 0.5 * rho * cyl.skin_friction_coefficient * std::f64::consts::PI * cyl.diameter;
    force -= d * (k_t * vt.abs() * wt * big_l);
    stack(&force, &moment)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cyl() -> Cylinder {
        Cylinder {
            dir: Vector3::new(0.0, 0.0, 1.0),
            length: 0.5,
            diameter: 0.12,
            drag_coefficient: 1.1,
            skin_friction_coefficient: 0.0,
        }
    }

    /// Midpoint-rule reference with many strips.
    fn reference(c: &Cylinder, v_rel: &Vector6<f64>, rho: f64) -> Vector6<f64> {
        let n = 20_000;
        let ds = c.length / n as f64;
        let v = Vector3::new(v_rel[0], v_rel[1], v_rel[2]);
        let w = Vector3::new(v_rel[3], v_rel[4], v_rel[5]);
        let k = 0.5 * rho * c.drag_coefficient * c.diameter;
        let (mut f, mut m) = (Vector3::zeros(), Vector3::zeros());
        for i in 0..n {
            let s = (i as f64 + 0.5) * ds;
            let r = c.dir * s;
            let vp = v + w.cross(&r);
            let vn = vp - c.dir * vp.dot(&c.dir);
            let df = vn * (-k * vn.norm() * ds);
            f += df;
            m += r.cross(&df);
        }
        stack(&f, &m)
    }

    #[test]
    fn pure_rotation_closed_form() {
        // ω about the joint (y axis), link along z: M = ½ρC_dD ω|ω| L⁴/4, F = ½ρC_dD ω|ω| L³/3.
        let c = cyl();
        let rho = 1025.0;
        for omega in [0.7, -1.3, 2.0] {
            let wr = cylinder_drag(&c, &Vector6::new(0.0, 0.0, 0.0, 0.0, omega, 0.0), rho);
            let k = 0.5 * rho * c.drag_coefficient * c.diameter * omega * omega.abs();
            let m_exact = -k * c.length.powi(4) / 4.0;
            let f_exact = -k * c.length.powi(3) / 3.0; // along +x for ω>0 is resisted: −x
            assert!((wr[4] - m_exact).abs() < 1e-12 * m_exact.abs(), "{wr:?}");
            assert!((wr[0] - f_exact).abs() < 1e-12 * f_exact.abs(), "{wr:?}");
        }
    }

    #[test]
    fn general_motion_within_one_percent() {
        let c = Cylinder {
            dir: Vector3::new(0.6, 0.0, 0.8),
            ..cyl()
        };
        // Deterministic pseudo-random twists, including ones with a stagnation point inside
        // the link and near-parallel normal velocities.
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let mut worst: f64 = 0.0;
        for _ in 0..2000 {
            let v = Vector6::new(rnd(), rnd(), rnd(), 3.0 * rnd(), 3.0 * rnd(), 3.0 * rnd());
            let got = cylinder_drag(&c, &v, 1025.0);
            let exact = reference(&c, &v, 1025.0);
            let (gf, ef) = (got.fixed_rows::<3>(0), exact.fixed_rows::<3>(0));
            let (gm, em) = (got.fixed_rows::<3>(3), exact.fixed_rows::<3>(3));
            assert!(
                (gf - ef).norm() <= 0.01 * ef.norm() + 1e-9,
                "force {got:?} vs {exact:?}"
            );
            assert!(
                (gm - em).norm() <= 0.01 * em.norm() + 1e-9,
                "moment {got:?} vs {exact:?}"
            );
            worst = worst
                .max((gf - ef).norm() / ef.norm())
                .max((gm - em).norm() / em.norm());
        }
        println!("worst relative error {worst:.2e}");
    }

    #[test]
    fn drag_dissipates() {
        let c = Cylinder {
            skin_friction_coefficient: 0.01,
            ..cyl()
        };
        let v = Vector6::new(0.3, -0.2, 0.5, 1.0, -2.0, 0.4);
        assert!(cylinder_drag(&c, &v, 1025.0).dot(&v) < 0.0);
    }

    #[test]
    fn added_mass_closed_forms() {
        let c = cyl();
        let rho = 1000.0;
        let ma = cylinder_added_mass(&c, 1.0, 0.0, rho);
        let m = rho * std::f64::consts::PI * 0.06 * 0.06 * 0.5;
        assert!((ma[(0, 0)] - m).abs() < 1e-12);
        assert!(ma[(2, 2)].abs() < 1e-12);
        // About the joint end: ρ π r² L³/3.
        let iyy = rho * std::f64::consts::PI * 0.06 * 0.06 * 0.125 / 3.0;
        assert!((ma[(4, 4)] - iyy).abs() < 1e-12);
        assert!((ma - ma.transpose()).norm() < 1e-12);
    }
}
