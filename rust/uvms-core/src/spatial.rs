//! Spatial (6-D) vector algebra, Featherstone style, in the **linear-first** ordering used
//! by the paper's ζ = [ν, q̇]: a twist is `[v; ω]` (m/s, rad/s) and a wrench `[f; n]`
//! (N, N·m), both expressed in some body frame and taken at that frame's origin.
//!
//! Featherstone's book orders spatial vectors angular-first; every formula here is the
//! same with the blocks swapped.

use nalgebra::{Matrix3, Matrix6, Rotation3, Unit, Vector3, Vector6};

/// 3x3 skew-symmetric matrix `[a]×` with `[a]× b = a × b`.
#[inline]
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Linear part `[v]` of a linear-first spatial 6-vector.
#[inline]
pub fn lin(x: &Vector6<f64>) -> Vector3<f64> {
    Vector3::new(x[0], x[1], x[2])
}

/// Angular part `[ω]` (or moment `[n]`) of a linear-first spatial 6-vector.
#[inline]
pub fn ang(x: &Vector6<f64>) -> Vector3<f64> {
    Vector3::new(x[3], x[4], x[5])
}

/// Stack a linear and an angular 3-vector into a linear-first 6-vector.
#[inline]
pub fn stack(l: &Vector3<f64>, a: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(l.x, l.y, l.z, a.x, a.y, a.z)
}

/// Motion cross product `V × M` (both twists in the same frame).
#[inline]
pub fn cross_motion(v: &Vector6<f64>, m: &Vector6<f64>) -> Vector6<f64> {
    let (vl, va, ml, ma) = (lin(v), ang(v), lin(m), ang(m));
    stack(&(va.cross(&ml) + vl.cross(&ma)), &va.cross(&ma))
}

/// Force cross product `V ×* F` (twist V, wrench F, same frame).
#[inline]
pub fn cross_force(v: &Vector6<f64>, f: &Vector6<f64>) -> Vector6<f64> {
    let (vl, va, fl, fa) = (lin(v), ang(v), lin(f), ang(f));
    stack(&va.cross(&fl), &(va.cross(&fa) + vl.cross(&fl)))
}

/// A rigid transform of a child frame relative to its parent: a point with child
/// coordinates `x` has parent coordinates `rot * x + pos`.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation from child to parent coordinates (columns: child axes in the parent).
    pub rot: Matrix3<f64>,
    /// Child origin in parent coordinates, m.
    pub pos: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    pub fn identity() -> Self {
        Self {
            rot: Matrix3::identity(),
            pos: Vector3::zeros(),
        }
    }

    pub fn new(rot: Matrix3<f64>, pos: Vector3<f64>) -> Self {
        Self { rot, pos }
    }

    /// Pose from a translation and roll-pitch-yaw angles (rad), `R = Rz(yaw) Ry(pitch) Rx(roll)`.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        Self {
            rot: *Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).matrix(),
            pos: Vector3::from(xyz),
        }
    }

    /// Composition: `self ∘ child`, the pose of a grandchild frame in this pose's parent.
    #[inline]
    pub fn compose(&self, child: &Pose) -> Pose {
        Pose {
            rot: self.rot * child.rot,
            pos: self.rot * child.pos + self.pos,
        }
    }

    /// Map a point from child to parent coordinates.
    #[inline]
    pub fn transform_point(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rot * x + self.pos
    }

    /// Transform a twist given in parent coordinates (at the parent origin) into child
    /// coordinates (at the child origin).
    #[inline]
    pub fn motion_to_child(&self, v: &Vector6<f64>) -> Vector6<f64> {
        let (vl, va) = (lin(v), ang(v));
        let rt = self.rot.transpose();
        stack(&(rt * (vl + va.cross(&self.pos))), &(rt * va))
    }

    /// Transform a wrench given in child coordinates (at the child origin) into parent
    /// coordinates (at the parent origin).
    #[inline]
    pub fn force_to_parent(&self, f: &Vector6<f64>) -> Vector6<f64> {
        let fl = self.rot * lin(f);
        let fa = self.rot * ang(f) + self.pos.cross(&fl);
        stack(&fl, &fa)
    }

    /// The 6x6 motion transform `X` (parent → child) with `motion_to_child(v) = X v`.
    /// Its transpose maps child wrenches to parent wrenches.
    pub fn motion_matrix(&self) -> Matrix6<f64> {
        let rt = self.rot.transpose();
        let mut x = Matrix6::zeros();
        x.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
        x.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-rt * skew(&self.pos)));
        x.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
        x
    }

    /// `Xᵀ A X` for a symmetric 6x6 inertia-like matrix `A` given in child coordinates (at
    /// the child origin): the same matrix in parent coordinates at the parent origin, with
    /// `X = motion_matrix()`. Blockwise (rotate, then shift), about 3x cheaper than two
    /// 6x6 products.
    pub fn inertia_to_parent(&self, a: &Matrix6<f64>) -> Matrix6<f64> {
        let r = &self.rot;
        let a11 = r * a.fixed_view::<3, 3>(0, 0) * r.transpose();
        let a12 = r * a.fixed_view::<3, 3>(0, 3) * r.transpose();
        let a22 = r * a.fixed_view::<3, 3>(3, 3) * r.transpose();
        // T A' Tᵀ with T = [[1, 0], [P, 1]], P = [p]×, Pᵀ = −P.
        let p = skew(&self.pos);
        let b12 = a12 - a11 * p;
        let b22 = a22 + p * a12 - a12.transpose() * p - p * a11 * p;
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&a11);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&b12);
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&b12.transpose());
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&b22);
        out
    }
}

/// Rotation matrix of angle `q` (rad) about a unit axis.
#[inline]
pub fn axis_rotation(axis: &Vector3<f64>, q: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&Unit::new_unchecked(*axis), q).matrix()
}

/// [`axis_rotation`] for an angle q ≠ 0 given by (sin q, cos q): nalgebra's
/// `Rotation3::from_axis_angle` formula (Rodrigues'), term for term, so that with libm's
/// `q.sin_cos()` it is [`axis_rotation`] bit for bit (which is the identity at q = 0).
#[inline]
pub fn axis_rotation_sin_cos(axis: &Vector3<f64>, (sin, cos): (f64, f64)) -> Matrix3<f64> {
    let (ux, uy, uz) = (axis.x, axis.y, axis.z);
    let (sqx, sqy, sqz) = (ux * ux, uy * uy, uz * uz);
    let one_m_cos = 1.0 - cos;
    Matrix3::new(
        sqx + (1.0 - sqx) * cos,
        ux * uy * one_m_cos - uz * sin,
        ux * uz * one_m_cos + uy * sin,
        ux * uy * one_m_cos + uz * sin,
        sqy + (1.0 - sqy) * cos,
        uy * uz * one_m_cos - ux * sin,
        ux * uz * one_m_cos - uy * sin,
        uy * uz * one_m_cos + ux * sin,
        sqz + (1.0 - sqz) * cos,
    )
}

/// Spatial inertia (linear-first) of a rigid body with mass `m` (kg), centre of mass `c`
/// (m) and rotational inertia `ic` about the centre of mass (kg·m²), all in the body frame,
/// taken at the body-frame origin: `[[m·1, −m[c]×], [m[c]×, I_c − m[c]×[c]×]]`.
pub fn rigid_inertia(m: f64, c: &Vector3<f64>, ic: &Matrix3<f64>) -> Matrix6<f64> {
    let cx = skew(c);
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * m));
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-cx * m));
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&(cx * m));
    out.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(ic - cx * cx * m));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose() -> Pose {
        Pose::from_xyz_rpy([0.3, -0.2, 0.5], [0.4, -0.7, 1.1])
    }

    /// Rodrigues' formula from (sin, cos) is nalgebra's `from_axis_angle` bit for bit with
    /// libm's sin/cos, for unit axes in every direction and angles of both signs.
    #[test]
    fn axis_rotation_from_sin_cos_is_from_axis_angle_exactly() {
        let axes = [
            Vector3::x(),
            Vector3::y(),
            -Vector3::z(),
            Vector3::new(1.0, -2.0, 0.5).normalize(),
            Vector3::new(-0.3, 0.1, 0.9).normalize(),
        ];
        for axis in &axes {
            for q in [1e-300, -1e-9, 0.37, -1.2, 3.0, -7.5, 1e5] {
                let a = axis_rotation(axis, q);
                let b = axis_rotation_sin_cos(axis, q.sin_cos());
                for (x, y) in a.iter().zip(b.iter()) {
                    assert_eq!(x.to_bits(), y.to_bits(), "axis {axis:?}, q {q}");
                }
            }
        }
    }

    #[test]
    fn motion_matrix_matches_direct_transform() {
        let p = pose();
        let v = Vector6::new(0.1, -0.4, 0.3, 1.2, -0.5, 0.8);
        let f = Vector6::new(2.0, 1.0, -3.0, 0.5, 0.1, -0.2);
        let x = p.motion_matrix();
        assert!((x * v - p.motion_to_child(&v)).norm() < 1e-14);
        assert!((x.transpose() * f - p.force_to_parent(&f)).norm() < 1e-14);
        // Power is frame-invariant: (Xv)·f_child = v·(Xᵀ f_child).
        assert!(((x * v).dot(&f) - v.dot(&p.force_to_parent(&f))).abs() < 1e-14);
    }

    #[test]
    fn inertia_transform_matches_matrix_form() {
        let p = pose();
        let mut a = Matrix6::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 - 4.0);
        a = a + a.transpose();
        let x = p.motion_matrix();
        assert!((p.inertia_to_parent(&a) - x.transpose() * a * x).norm() < 1e-12 * a.norm());
    }

    #[test]
    fn cross_products_are_dual() {
        let v = Vector6::new(0.1, -0.4, 0.3, 1.2, -0.5, 0.8);
        let m = Vector6::new(-0.7, 0.2, 0.9, 0.3, 0.6, -1.1);
        let f = Vector6::new(2.0, 1.0, -3.0, 0.5, 0.1, -0.2);
        // (v × m)·f = −m·(v ×* f)
        let lhs = cross_motion(&v, &m).dot(&f);
        let rhs = -m.dot(&cross_force(&v, &f));
        assert!((lhs - rhs).abs() < 1e-14);
    }

    #[test]
    fn rigid_inertia_momentum() {
        let c = Vector3::new(0.1, 0.0, 0.2);
        let ic = Matrix3::from_diagonal(&Vector3::new(1.0, 2.0, 3.0));
        let i = rigid_inertia(4.0, &c, &ic);
        let v = Vector6::new(0.3, 0.1, -0.2, 0.5, -0.4, 0.9);
        let p = i * v;
        let vc = lin(&v) + ang(&v).cross(&c);
        assert!((lin(&p) - vc * 4.0).norm() < 1e-14);
        let h = ic * ang(&v) + c.cross(&(vc * 4.0));
        assert!((ang(&p) - h).norm() < 1e-14);
    }
}
