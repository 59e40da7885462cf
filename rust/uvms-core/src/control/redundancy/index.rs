//! The performance index J_p (Eqs. 20–23, plus the joint-limit buffer) and its ζ-gradient:
//! weights, values, the whole-system centre Jacobians.

use crate::dynamics::data::Data;
use crate::error::{check_scalar, check_vec, ControlError};
use crate::model::Model;
use nalgebra::{DMatrix, Matrix3, Vector3};

/// Weights of the performance index (Eq. 23), all diagonal and ≥ 0.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug, PartialEq)]
pub struct IndexWeights {
    /// diag(W1) on d = r_CG − r_CB (earth frame x, y, z), 1/m².
    pub w1: [f64; 3],
    /// diag(W2) on the normalised joint positions q_J (n values, dimensionless).
    pub w2: Vec<f64>,
    /// diag(W3) on [roll, pitch], 1/rad².
    pub w3: [f64; 2],
    /// A joint-limit activation buffer (not in the paper; off by default).
    pub limit_buffer: LimitBuffer,
}

/// A joint-limit term that acts only near the limits (an activation buffer, as in the
/// inequality tasks of task-priority UVMS control): J_pb = ½ w Σ_i a_i² with
/// a_i = max(0, |q_J,i| − β) / (1 − β), zero while every normalised joint position |q_J,i|
/// is at most β and w/2 per joint at a limit. Not part of the paper's index (Eq. 23), whose
/// quadratic J_p2 alone lets the paper's controller reach the limits on some tasks (see
/// `docs/env.md`).
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq)]
pub struct LimitBuffer {
    /// β ∈ [0, 1): where the buffer starts, as a fraction of each joint's half range.
    pub start: f64,
    /// w ≥ 0 (0: off).
    pub weight: f64,
}

impl LimitBuffer {
    pub const OFF: Self = Self {
        start: 0.0,
        weight: 0.0,
    };

    /// (a, da/dq_J) of normalised joint position `q_j`.
    fn activation(&self, q_j: f64) -> (f64, f64) {
        let over = q_j.abs() - self.start;
        if self.weight == 0.0 || over <= 0.0 {
            return (0.0, 0.0);
        }
        let width = 1.0 - self.start;
        (over / width, q_j.signum() / width)
    }
}

impl Default for LimitBuffer {
    fn default() -> Self {
        Self::OFF
    }
}

impl IndexWeights {
    /// Han's index alone (Eq. 20): W1 = I, W2 = W3 = 0.
    pub fn han(njoints: usize) -> Self {
        Self {
            w1: [1.0; 3],
            w2: vec![0.0; njoints],
            w3: [0.0; 2],
            limit_buffer: LimitBuffer::OFF,
        }
    }

    /// No index at all (γ = 0: inverse kinematics only).
    pub fn none(njoints: usize) -> Self {
        Self {
            w1: [0.0; 3],
            w2: vec![0.0; njoints],
            w3: [0.0; 2],
            limit_buffer: LimitBuffer::OFF,
        }
    }

    /// The same weights with W1's vertical entry zeroed: J_p1 on the horizontal offset
    /// only (the part of r_CG − r_CB that produces a restoring moment).
    pub fn horizontal_only(mut self) -> Self {
        self.w1[2] = 0.0;
        self
    }

    pub fn validate(&self, model: &Model) -> Result<(), ControlError> {
        let nonneg = |x: f64| x >= 0.0;
        check_vec("w1", &self.w1, 3, nonneg, "weights >= 0, 1/m^2")?;
        check_vec(
            "w2",
            &self.w2,
            model.njoints(),
            nonneg,
            "one weight >= 0 per joint",
        )?;
        check_vec(
            "w3",
            &self.w3,
            2,
            nonneg,
            "[roll, pitch] weights >= 0, 1/rad^2",
        )?;
        let b = &self.limit_buffer;
        check_scalar(
            "limit_buffer.start",
            b.start,
            |x| (0.0..1.0).contains(&x),
            "a fraction in [0, 1)",
        )?;
        check_scalar("limit_buffer.weight", b.weight, nonneg, "a weight >= 0")
    }

    pub fn is_zero(&self) -> bool {
        self.w1
            .iter()
            .chain(self.w2.iter())
            .chain(self.w3.iter())
            .chain(std::iter::once(&self.limit_buffer.weight))
            .all(|w| *w == 0.0)
    }
}

/// The three terms of J_p at one configuration.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Default)]
pub struct IndexValue {
    /// ½ dᵀ W1 d.
    pub j1: f64,
    /// ½ q_Jᵀ W2 q_J.
    pub j2: f64,
    /// ½ [φ θ] W3 [φ θ]ᵀ.
    pub j3: f64,
}

impl IndexValue {
    pub fn total(&self) -> f64 {
        self.j1 + self.j2 + self.j3
    }
}

/// ZYX Euler-rate map T(Θ): [φ̇, θ̇, ψ̇] = T(φ, θ) ω for the body angular velocity ω
/// (Fossen's T_Θ; singular at θ = ±90°).
pub fn euler_rate_matrix(roll: f64, pitch: f64) -> Matrix3<f64> {
    euler_rate_matrix_sin_cos(roll.sin_cos(), pitch.sin_cos())
}

/// [`euler_rate_matrix`] from (sin, cos) of roll and of pitch.
#[inline]
pub fn euler_rate_matrix_sin_cos((sf, cf): (f64, f64), (st, ct): (f64, f64)) -> Matrix3<f64> {
    let tt = st / ct;
    Matrix3::new(1.0, sf * tt, cf * tt, 0.0, cf, -sf, 0.0, sf / ct, cf / ct)
}

/// Roll and pitch (ZYX Euler, rad) of a body → earth rotation.
pub fn roll_pitch(rot: &Matrix3<f64>) -> (f64, f64) {
    roll_pitch_with(rot, f64::atan2, f64::asin)
}

/// [`roll_pitch`] with the roll's atan2(y, x) and the pitch's asin taken from `atan2` and
/// `asin`, e.g. the series of [`crate::trig`] for the small angles of a vehicle that
/// stays near level.
#[inline]
pub fn roll_pitch_with(
    rot: &Matrix3<f64>,
    atan2: impl Fn(f64, f64) -> f64,
    asin: impl Fn(f64) -> f64,
) -> (f64, f64) {
    let roll = atan2(rot[(2, 1)], rot[(2, 2)]);
    let pitch = -asin(rot[(2, 0)].clamp(-1.0, 1.0));
    (roll, pitch)
}

/// Whole-system centres of gravity and buoyancy (earth frame, m) and their Jacobians
/// with respect to ζ (3 x ndof each): ṙ_CG = J_CG ζ, ṙ_CB = J_CB ζ. Call
/// [`kinematics::update`](crate::dynamics::kinematics::update) first. Matches [`kinematics::centers`](crate::dynamics::kinematics::centers).
pub fn center_jacobians(
    model: &Model,
    data: &Data,
    jcg: &mut DMatrix<f64>,
    jcb: &mut DMatrix<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let nb = model.bodies.len();
    let (mut m_tot, mut v_tot) = (0.0, 0.0);
    let (mut mc, mut vb) = (Vector3::zeros(), Vector3::zeros());
    for (b, w) in model.bodies.iter().zip(data.world.iter()) {
        m_tot += b.mass;
        v_tot += b.volume;
        mc += w.transform_point(&b.com) * b.mass;
        vb += w.transform_point(&b.cob) * b.volume;
    }
    let base = &data.world[0];
    let r_cg = mc / m_tot;
    let r_cb = if v_tot > 0.0 { vb / v_tot } else { base.pos };
    for (k, &i) in model.free_vehicle.iter().enumerate() {
        let (lg, lb) = if i < 3 {
            let e = base.rot.column(i).into_owned();
            (e, e)
        } else {
            let e = base.rot.column(i - 3).into_owned();
            (e.cross(&(r_cg - base.pos)), e.cross(&(r_cb - base.pos)))
        };
        jcg.fixed_view_mut::<3, 1>(0, k).copy_from(&lg);
        jcb.fixed_view_mut::<3, 1>(0, k).copy_from(&lb);
    }
    // Joint k moves bodies k+1 .. nb-1 (a serial chain): accumulate the subtree moments
    // from the tip down.
    let nf = model.nfree_vehicle();
    let (mut sm, mut sv) = (Vector3::zeros(), Vector3::zeros());
    let (mut m_sub, mut v_sub) = (0.0, 0.0);
    for i in (1..nb).rev() {
        let b = &model.bodies[i];
        let w = &data.world[i];
        sm += w.transform_point(&b.com) * b.mass;
        sv += w.transform_point(&b.cob) * b.volume;
        m_sub += b.mass;
        v_sub += b.volume;
        let axis = w.rot * model.joints[i - 1].axis;
        let cg = axis.cross(&(sm - w.pos * m_sub)) / m_tot;
        let cb = if v_tot > 0.0 {
            axis.cross(&(sv - w.pos * v_sub)) / v_tot
        } else {
            Vector3::zeros()
        };
        jcg.fixed_view_mut::<3, 1>(0, nf + i - 1).copy_from(&cg);
        jcb.fixed_view_mut::<3, 1>(0, nf + i - 1).copy_from(&cb);
    }
    (r_cg, r_cb)
}

/// The performance index J_p (Eq. 23) with its ζ-gradient; holds its weights and the
/// scratch for the centre Jacobians.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct PerformanceIndex {
    pub weights: IndexWeights,
    jcg: DMatrix<f64>,
    jcb: DMatrix<f64>,
}

impl PerformanceIndex {
    pub fn new(model: &Model, weights: IndexWeights) -> Result<Self, ControlError> {
        weights.validate(model)?;
        let n = model.ndof();
        Ok(Self {
            weights,
            jcg: DMatrix::zeros(3, n),
            jcb: DMatrix::zeros(3, n),
        })
    }

    /// J_p at the configuration of `data` (after [`kinematics::update`](crate::dynamics::kinematics::update) with joint angles
    /// `q`); with `grad` (ndof), also g = ∇_ζ J_p such that dJ_p/dt = gᵀ ζ.
    pub fn evaluate(
        &mut self,
        model: &Model,
        data: &Data,
        q: &[f64],
        grad: Option<&mut [f64]>,
    ) -> IndexValue {
        let w = &self.weights;
        let (r_cg, r_cb) = center_jacobians(model, data, &mut self.jcg, &mut self.jcb);
        let d = r_cg - r_cb;
        let wd = Vector3::new(w.w1[0] * d.x, w.w1[1] * d.y, w.w1[2] * d.z);
        let j1 = 0.5 * d.dot(&wd);
        let mut j2 = 0.0;
        let buffer = &w.limit_buffer;
        for (k, jt) in model.joints.iter().enumerate() {
            let qj = (2.0 * q[k] - (jt.upper + jt.lower)) / (jt.upper - jt.lower);
            let (a, _) = buffer.activation(qj);
            j2 += 0.5 * w.w2[k] * qj * qj + 0.5 * buffer.weight * a * a;
        }
        let (roll, pitch) = roll_pitch(&data.world[0].rot);
        let j3 = 0.5 * (w.w3[0] * roll * roll + w.w3[1] * pitch * pitch);
        if let Some(g) = grad {
            let nf = model.nfree_vehicle();
            for (k, gk) in g.iter_mut().enumerate() {
                *gk = (0..3)
                    .map(|r| (self.jcg[(r, k)] - self.jcb[(r, k)]) * wd[r])
                    .sum();
            }
            for (k, jt) in model.joints.iter().enumerate() {
                let span = jt.upper - jt.lower;
                let qj = (2.0 * q[k] - (jt.upper + jt.lower)) / span;
                let (a, da) = buffer.activation(qj);
                g[nf + k] += (w.w2[k] * qj + buffer.weight * a * da) * 2.0 / span;
            }
            if w.w3[0] != 0.0 || w.w3[1] != 0.0 {
                let t = euler_rate_matrix(roll, pitch);
                let a = Vector3::new(w.w3[0] * roll, w.w3[1] * pitch, 0.0);
                let gw = t.transpose() * a;
                for (k, &i) in model.free_vehicle.iter().enumerate() {
                    if i >= 3 {
                        g[k] += gw[i - 3];
                    }
                }
            }
        }
        IndexValue { j1, j2, j3 }
    }
}
