//! Redundancy resolution (paper Sec. 3, Eqs. 16–24) and the reference integrator that
//! turns it into the desired trajectory (η_d, q_d, ζ_d, ζ̇_d) of the controller.
//!
//! * Task: the tool frame in the earth frame, [p_t; ω_t] = J ζ with J =
//!   [`kinematics::jacobian`] (6 x ndof, earth frame). The task rows are a selection of
//!   those six (default: the rows of the free vehicle DOFs, so [x, z, θ_y] for the planar
//!   model and all six in 6-DOF). The task error is e_t = [p_d − p; log(R_d Rᵀ)] (earth
//!   frame; the rotation vector is exactly θ_d − θ about y in the planar case).
//! * Resolution: ζ_d = J⁺ (ẋ_t,d + K_t e_t) + (I − J⁺ J) γ, γ = −κ ∇J_p (Eq. 18, 24).
//!   J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ is the damped least-squares pseudo-inverse: λ = 0 (the exact
//!   Moore–Penrose inverse of Eq. 19) while the smallest singular value σ_min of J is above
//!   the threshold σ₀, and λ² = (1 − (σ_min/σ₀)²) λ_max² below it (Nakamura & Hanafusa
//!   1986; Chiaverini 1997), so that the joint velocities stay bounded through singular
//!   configurations at the price of a task error there. (The rows of J mix m/s and rad/s;
//!   σ₀ is in those mixed units.)
//! * Performance index J_p = J_p1 + J_p2 + J_p3 (Eq. 23), all with diagonal weights:
//!   J_p1 = ½ dᵀ W1 d, d = r_CG − r_CB of the whole system, earth frame (Eq. 20, Han's
//!   index). With W = B the restoring moment is ρ g ∇ (d × e_z) (for z down): only the
//!   *horizontal* part of d produces a moment; the vertical part is a righting arm, which
//!   Eq. 20 also drives to zero. W1 = diag(w, w, 0) is the horizontal-only variant.
//!   J_p2 = ½ Σ W2_i q_J,i², q_J,i = (2 q_i − (q_max + q_min)) / (q_max − q_min) (Eq. 21).
//!   J_p3 = ½ [φ θ] W3 [φ θ]ᵀ, roll and pitch of the vehicle (Eq. 22).
//! * Gradient "with respect to ζ": the vector g with dJ_p/dt = gᵀ ζ along the motion
//!   (ζ are body-frame quasi-velocities, not coordinate rates): ḋ = (J_CG − J_CB) ζ with
//!   J_CG = Σ m_i J_{c,i} / Σ m_i, J_CB = Σ ∇_i J_{b,i} / Σ ∇_i (point Jacobians of each
//!   body's centre of gravity and buoyancy), so g₁ = (J_CG − J_CB)ᵀ W1 d; g₂ on the joint
//!   rates; g₃ = T(Θ)ᵀ [W31 φ, W32 θ, 0]ᵀ on the body rates, with Θ̇ = T(Θ) ω (ZYX Euler-rate
//!   map). Hence, in the null space, dJ_p/dt = −κ gᵀ (I − J⁺J) g ≤ 0.

use crate::control::trajectory::{rotation_vector, TipTarget, TipTrajectory};
use crate::dynamics::data::Data;
use crate::dynamics::expand;
use crate::dynamics::kinematics;
use crate::error::{check_scalar, check_vec, ControlError};
use crate::integrate::State;
use crate::model::Model;
use crate::spatial::Pose;
use nalgebra::{
    Cholesky, DMatrix, DVector, Matrix3, Matrix6, Quaternion, SymmetricEigen, UnitQuaternion,
    Vector3, Vector4,
};

/// Weights of the performance index (Eq. 23), all diagonal and ≥ 0.
#[derive(Clone, Debug, PartialEq)]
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
#[derive(Clone, Copy, Debug, PartialEq)]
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
#[derive(Clone, Copy, Debug, PartialEq, Default)]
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
    let (sf, cf) = roll.sin_cos();
    let (st, ct) = pitch.sin_cos();
    let tt = st / ct;
    Matrix3::new(1.0, sf * tt, cf * tt, 0.0, cf, -sf, 0.0, sf / ct, cf / ct)
}

/// Roll and pitch (ZYX Euler, rad) of a body → earth rotation.
pub fn roll_pitch(rot: &Matrix3<f64>) -> (f64, f64) {
    let roll = rot[(2, 1)].atan2(rot[(2, 2)]);
    let pitch = -rot[(2, 0)].clamp(-1.0, 1.0).asin();
    (roll, pitch)
}

/// Whole-system centres of gravity and buoyancy (earth frame, m) and their Jacobians
/// with respect to ζ (3 x ndof each): ṙ_CG = J_CG ζ, ṙ_CB = J_CB ζ. Call
/// [`kinematics::update`] first. Matches [`kinematics::centers`].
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
#[derive(Clone, Debug)]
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

    /// J_p at the configuration of `data` (after [`kinematics::update`] with joint angles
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

/// Damped least squares near singularities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DlsConfig {
    /// σ₀: below this smallest singular value of J the damping switches on.
    pub threshold: f64,
    /// λ_max: the damping at σ_min = 0.
    pub max_damping: f64,
}

impl Default for DlsConfig {
    /// σ₀ = 0.05 and λ_max = 0.05 (a 5 % singular value in the mixed m/rad units; λ_max
    /// bounds the rates near rank loss at ≈ 1/(2λ_max) per unit task rate). With the
    /// vehicle free, the UVMS task Jacobian keeps σ_min ≥ 0.9 on the paper's tasks (the
    /// vehicle alone spans them), so the exact pseudo-inverse (Eq. 19) is used there; DLS
    /// acts when a task row is out of reach of every DOF.
    fn default() -> Self {
        Self {
            threshold: 0.05,
            max_damping: 0.05,
        }
    }
}

/// Parameters of the redundancy resolution.
#[derive(Clone, Debug, PartialEq)]
pub struct ResolverConfig {
    /// κ > 0 (Eq. 24), gradient gain; with the index in m² and rad², κ has units 1/s.
    pub kappa: f64,
    /// K_t ≥ 0, task-error feedback rate (1/s) on every task row; 0 is allowed.
    pub task_gain: f64,
    pub weights: IndexWeights,
    pub dls: DlsConfig,
    /// Task rows of [p; ω] (0..6, increasing). Empty = the free vehicle DOFs' rows.
    pub task_rows: Vec<usize>,
    /// Soft start of the null-space motion, s: the reference generator scales κ by the
    /// cubic s(τ) = 3τ² − 2τ³, τ = (t − t₀)/T, over the first T seconds after a reset, so
    /// that ζ_d starts from zero when the plant starts at rest (0 = no ramp: a velocity
    /// step at t₀).
    pub kappa_ramp: f64,
}

impl ResolverConfig {
    /// Inverse kinematics only (γ = 0).
    pub fn inverse_kinematics(model: &Model, task_gain: f64) -> Self {
        Self {
            kappa: 0.0,
            task_gain,
            weights: IndexWeights::none(model.njoints()),
            dls: DlsConfig::default(),
            task_rows: Vec::new(),
            kappa_ramp: 0.0,
        }
    }

    fn rows(&self, model: &Model) -> Vec<usize> {
        if self.task_rows.is_empty() {
            model.free_vehicle.clone()
        } else {
            self.task_rows.clone()
        }
    }

    pub fn validate(&self, model: &Model) -> Result<(), ControlError> {
        check_scalar("kappa", self.kappa, |x| x >= 0.0, "a gradient gain >= 0")?;
        check_scalar("task_gain", self.task_gain, |x| x >= 0.0, "a rate >= 0 1/s")?;
        check_scalar("kappa_ramp", self.kappa_ramp, |x| x >= 0.0, "a time >= 0 s")?;
        check_scalar("dls.threshold", self.dls.threshold, |x| x >= 0.0, "σ₀ >= 0")?;
        check_scalar(
            "dls.max_damping",
            self.dls.max_damping,
            |x| x >= 0.0,
            "λ_max >= 0",
        )?;
        self.weights.validate(model)?;
        let rows = self.rows(model);
        if rows.is_empty() || rows.len() > model.ndof() {
            return Err(ControlError::config(
                "task_rows",
                format!(
                    "expected 1..={} rows of [p; omega], got {}",
                    model.ndof().min(6),
                    rows.len()
                ),
            ));
        }
        if rows.windows(2).any(|w| w[0] >= w[1]) || rows.iter().any(|r| *r >= 6) {
            return Err(ControlError::config(
                "task_rows",
                format!("expected increasing indices in 0..6, got {rows:?}"),
            ));
        }
        Ok(())
    }
}

/// What one resolution step saw.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ResolveInfo {
    /// J_p of the configuration (the resolver's weights).
    pub index: IndexValue,
    /// Task-error norms: position (m) and orientation (rad) of the selected rows.
    pub task_position_error: f64,
    pub task_orientation_error: f64,
    /// Smallest singular value of the task Jacobian (NaN where it was not computed, see
    /// [`RedundancyResolver::sigma_min_always`]), and the DLS damping λ² used.
    pub sigma_min: f64,
    pub damping: f64,
}

/// ζ_d = J⁺(ẋ_d + K_t e_t) + (I − J⁺J)(−κ ∇J_p) at one configuration (allocation-free).
#[derive(Clone, Debug)]
pub struct RedundancyResolver {
    pub config: ResolverConfig,
    pub index: PerformanceIndex,
    /// Compute σ_min for [`ResolveInfo::sigma_min`] at every resolve (default). When
    /// `false`, it is computed only where the damping needs it (σ_min < σ₀) and reported
    /// as NaN elsewhere: an eigen-decomposition per resolve was 40 % of a controller step,
    /// and the batch's controllers do not report it. The result ζ_d is the same.
    pub sigma_min_always: bool,
    rows: Vec<usize>,
    data: Data,
    jac6: DMatrix<f64>,
    /// Task Jacobian (m x ndof) of the last resolve.
    jt: DMatrix<f64>,
    /// J⁺ (ndof x m) of the last resolve.
    pinv: DMatrix<f64>,
    x: DMatrix<f64>,
    jjt: DMatrix<f64>,
    chol: DMatrix<f64>,
    vt: DVector<f64>,
    y: DVector<f64>,
    grad: DVector<f64>,
    h: DVector<f64>,
}

impl RedundancyResolver {
    pub fn new(model: &Model, config: ResolverConfig) -> Result<Self, ControlError> {
        config.validate(model)?;
        let n = model.ndof();
        let rows = config.rows(model);
        let m = rows.len();
        Ok(Self {
            index: PerformanceIndex::new(model, config.weights.clone())?,
            config,
            sigma_min_always: true,
            rows,
            data: Data::new(model),
            jac6: DMatrix::zeros(6, n),
            jt: DMatrix::zeros(m, n),
            pinv: DMatrix::zeros(n, m),
            x: DMatrix::zeros(m, n),
            jjt: DMatrix::zeros(m, m),
            chol: DMatrix::zeros(m, m),
            vt: DVector::zeros(m),
            y: DVector::zeros(m),
            grad: DVector::zeros(n),
            h: DVector::zeros(n),
        })
    }

    /// The task rows in use.
    pub fn task_rows(&self) -> &[usize] {
        &self.rows
    }

    /// The task Jacobian J (m x ndof) of the last [`Self::resolve`].
    pub fn jacobian(&self) -> &DMatrix<f64> {
        &self.jt
    }

    /// J⁺ (ndof x m) of the last [`Self::resolve`].
    pub fn pinv(&self) -> &DMatrix<f64> {
        &self.pinv
    }

    /// ∇_ζ J_p (ndof) of the last [`Self::resolve`].
    pub fn gradient(&self) -> &DVector<f64> {
        &self.grad
    }

    /// The null-space projector I − J⁺J (ndof x ndof) of the last resolve into `out`.
    pub fn projector(&self, out: &mut DMatrix<f64>) {
        let n = self.pinv.nrows();
        for a in 0..n {
            for b in 0..n {
                let pj: f64 = (0..self.rows.len())
                    .map(|r| self.pinv[(a, r)] * self.jt[(r, b)])
                    .sum();
                out[(a, b)] = if a == b { 1.0 } else { 0.0 } - pj;
            }
        }
    }

    /// The earth-frame scratch of the last configuration (body poses).
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// ζ_d (ndof, into `zeta`) at configuration (`pos` earth-frame vehicle origin, `rot`
    /// body → earth, `q` joint angles) for the target `target`.
    pub fn resolve(
        &mut self,
        model: &Model,
        pos: &Vector3<f64>,
        rot: &Matrix3<f64>,
        q: &[f64],
        target: &TipTarget,
        zeta: &mut [f64],
    ) -> Result<ResolveInfo, ControlError> {
        self.resolve_scaled(model, pos, rot, q, target, 1.0, zeta)
    }

    /// [`Self::resolve`] with κ multiplied by `kappa_scale` (the soft start).
    #[allow(clippy::too_many_arguments)]
    pub fn resolve_scaled(
        &mut self,
        model: &Model,
        pos: &Vector3<f64>,
        rot: &Matrix3<f64>,
        q: &[f64],
        target: &TipTarget,
        kappa_scale: f64,
        zeta: &mut [f64],
    ) -> Result<ResolveInfo, ControlError> {
        self.resolve_with(model, pos, rot, q, target, kappa_scale, None, zeta)
    }

    /// The general form: ζ_d = J⁺(ẋ_d + K_t e_t) + (I − J⁺J)(γ_ext − s κ ∇J_p) with
    /// `kappa_scale` s and an external null-space velocity `gamma` (ndof, e.g. a learned
    /// policy's; `None` = 0). Only its null-space part acts on ζ_d.
    #[allow(clippy::too_many_arguments)]
    pub fn resolve_with(
        &mut self,
        model: &Model,
        pos: &Vector3<f64>,
        rot: &Matrix3<f64>,
        q: &[f64],
        target: &TipTarget,
        kappa_scale: f64,
        gamma: Option<&[f64]>,
        zeta: &mut [f64],
    ) -> Result<ResolveInfo, ControlError> {
        let m = self.rows.len();
        let n = model.ndof();
        kinematics::update(model, &mut self.data, pos, rot, q);
        kinematics::jacobian(model, &self.data, &mut self.jac6);
        for (r, &row) in self.rows.iter().enumerate() {
            for c in 0..n {
                self.jt[(r, c)] = self.jac6[(row, c)];
            }
        }
        // Task error and commanded task velocity.
        let tip = kinematics::end_effector(model, &self.data);
        let ep = target.position - tip.pos;
        let eo = rotation_vector(&(target.rotation * tip.rot.transpose()));
        let twist = target.twist();
        let (mut pe, mut oe) = (0.0, 0.0);
        for (r, &row) in self.rows.iter().enumerate() {
            let e = if row < 3 { ep[row] } else { eo[row - 3] };
            if row < 3 {
                pe += e * e;
            } else {
                oe += e * e;
            }
            self.vt[r] = twist[row] + self.config.task_gain * e;
        }
        // J Jᵀ, its smallest eigenvalue (σ_min²), the damping.
        let mut trace = 0.0;
        for a in 0..m {
            for b in 0..m {
                let v: f64 = (0..n).map(|c| self.jt[(a, c)] * self.jt[(b, c)]).sum();
                self.jjt[(a, b)] = v;
            }
            trace += self.jjt[(a, a)];
        }
        let mut padded = Matrix6::identity() * (trace + 1.0);
        for a in 0..m {
            for b in 0..m {
                padded[(a, b)] = self.jjt[(a, b)];
            }
        }
        // Away from singularities σ_min ≥ σ₀, i.e. J Jᵀ − σ₀² I is positive definite, and
        // there is no damping: a 6x6 Cholesky decides that at a fraction of the cost of
        // the eigen-decomposition that σ_min itself needs.
        let dls = &self.config.dls;
        let t2 = dls.threshold * dls.threshold;
        let undamped =
            !self.sigma_min_always && (padded - Matrix6::identity() * t2).cholesky().is_some();
        let (sigma_min, damping) = if undamped {
            (f64::NAN, 0.0)
        } else {
            let sigma_min = SymmetricEigen::new(padded)
                .eigenvalues
                .min()
                .max(0.0)
                .sqrt();
            let damping = if sigma_min < dls.threshold {
                (1.0 - (sigma_min / dls.threshold).powi(2)) * dls.max_damping.powi(2)
            } else {
                0.0
            };
            (sigma_min, damping)
        };
        for a in 0..m {
            self.jjt[(a, a)] += damping;
        }
        // J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ = ((J Jᵀ + λ² I)⁻¹ J)ᵀ.
        let mut work = std::mem::replace(&mut self.chol, DMatrix::zeros(0, 0));
        work.copy_from(&self.jjt);
        let ch = match Cholesky::new(work) {
            Some(ch) => ch,
            None => {
                self.chol = DMatrix::zeros(m, m);
                return Err(ControlError::Singular);
            }
        };
        self.x.copy_from(&self.jt);
        ch.solve_mut(&mut self.x);
        self.chol = ch.unpack();
        for a in 0..n {
            for r in 0..m {
                self.pinv[(a, r)] = self.x[(r, a)];
            }
        }
        // Index and its gradient.
        let index = if self.config.kappa > 0.0 || !self.index.weights.is_zero() {
            self.index
                .evaluate(model, &self.data, q, Some(self.grad.as_mut_slice()))
        } else {
            self.grad.fill(0.0);
            IndexValue::default()
        };
        // With h = κ g − γ_ext: ζ = J⁺ v_t − (h − J⁺ (J h)).
        let kappa = self.config.kappa * kappa_scale;
        for (a, h) in self.h.iter_mut().enumerate() {
            *h = kappa * self.grad[a] - gamma.map_or(0.0, |g| g[a]);
        }
        for r in 0..m {
            self.y[r] = (0..n).map(|c| self.jt[(r, c)] * self.h[c]).sum();
        }
        for (a, z) in zeta.iter_mut().enumerate() {
            let mut v = -self.h[a];
            for r in 0..m {
                v += self.pinv[(a, r)] * (self.vt[r] + self.y[r]);
            }
            *z = v;
        }
        if zeta.iter().any(|z| !z.is_finite()) {
            return Err(ControlError::Dynamics(crate::DynamicsError::NonFinite));
        }
        Ok(ResolveInfo {
            index,
            task_position_error: pe.sqrt(),
            task_orientation_error: oe.sqrt(),
            sigma_min,
            damping,
        })
    }
}

/// The cubic soft start: 0 for u ≤ 0, 3τ² − 2τ³ with τ = u/T on [0, T], 1 after (and 1
/// for T = 0).
pub fn ramp(duration: f64, u: f64) -> f64 {
    if duration <= 0.0 {
        return 1.0;
    }
    crate::control::trajectory::TimeScaling::Cubic
        .eval(u / duration)
        .0
}

/// The desired state the controller tracks.
#[derive(Clone, Debug, PartialEq)]
pub struct DesiredState {
    /// η_d: vehicle origin (earth frame, m) and attitude (body → earth).
    pub position: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    /// q_d, rad (n).
    pub q: DVector<f64>,
    /// ζ_d = [ν_d,free (body frame of the desired pose), q̇_d] (ndof).
    pub zeta: DVector<f64>,
    /// ζ̇_d (ndof).
    pub zeta_dot: DVector<f64>,
}

impl DesiredState {
    pub fn new(model: &Model) -> Self {
        Self {
            position: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            q: DVector::zeros(model.njoints()),
            zeta: DVector::zeros(model.ndof()),
            zeta_dot: DVector::zeros(model.ndof()),
        }
    }

    /// η_d = [x, y, z, φ, θ, ψ] (m, rad).
    pub fn eta(&self) -> [f64; 6] {
        let (r, p, y) = self.attitude.euler_angles();
        [self.position.x, self.position.y, self.position.z, r, p, y]
    }
}

/// The reference at time `t`: desired state, tool target and what the resolver saw.
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    pub t: f64,
    pub desired: DesiredState,
    pub target: TipTarget,
    pub info: ResolveInfo,
}

#[derive(Clone, Debug)]
struct Cfg {
    pos: Vector3<f64>,
    att: UnitQuaternion<f64>,
    q: DVector<f64>,
}

#[derive(Clone, Debug)]
struct CfgRate {
    pos: Vector3<f64>,
    att: Vector4<f64>,
    q: DVector<f64>,
}

/// The reference integrator: the configuration (η_d, q_d) follows ζ_d of the resolver,
/// integrated by RK4 (steps of at most `max_step`) from the plant's start; ζ̇_d is the
/// derivative of ζ_d along that flow, by a central difference of the resolver over
/// ±`fd_step` s (O(h²); h = 1e-4 s gives ≈ 1e-8 relative accuracy). Allocation-free.
#[derive(Clone, Debug)]
pub struct ReferenceGenerator {
    pub resolver: RedundancyResolver,
    pub reference: Reference,
    /// RK4 steps per call of [`Self::advance`] (at least; see `max_step`).
    pub substeps: usize,
    /// Longest RK4 step, s (default 1 ms): the null-space flow is stiff — its fastest rate
    /// is about κ·W3 (675/s with the paper setup), and RK4 is stable only for steps
    /// below 2.8/rate — so `advance(dt)` takes max(`substeps`, ⌈dt/max_step⌉) steps.
    pub max_step: f64,
    /// Time step of the ζ̇_d central difference, s.
    pub fd_step: f64,
    /// Time of the last reset (start of the κ soft start), s.
    pub t0: f64,
    /// External null-space velocity γ_ext (ndof, default 0) added to −κ∇J_p at every
    /// evaluation (see [`RedundancyResolver::resolve_with`]).
    pub gamma: DVector<f64>,
    k: [CfgRate; 4],
    x: Cfg,
    tmp: Cfg,
    z: DVector<f64>,
    zp: DVector<f64>,
    zm: DVector<f64>,
    full: DVector<f64>,
    target: TipTarget,
}

impl ReferenceGenerator {
    pub fn new(model: &Model, config: ResolverConfig) -> Result<Self, ControlError> {
        let n = model.ndof();
        let nj = model.njoints();
        let rate = || CfgRate {
            pos: Vector3::zeros(),
            att: Vector4::zeros(),
            q: DVector::zeros(nj),
        };
        let cfg = || Cfg {
            pos: Vector3::zeros(),
            att: UnitQuaternion::identity(),
            q: DVector::zeros(nj),
        };
        let target = TipTarget::at_rest(&Pose::identity());
        Ok(Self {
            resolver: RedundancyResolver::new(model, config)?,
            reference: Reference {
                t: 0.0,
                desired: DesiredState::new(model),
                target,
                info: ResolveInfo::default(),
            },
            substeps: 1,
            max_step: 1e-3,
            fd_step: 1e-4,
            t0: 0.0,
            gamma: DVector::zeros(n),
            k: std::array::from_fn(|_| rate()),
            x: cfg(),
            tmp: cfg(),
            z: DVector::zeros(n),
            zp: DVector::zeros(n),
            zm: DVector::zeros(n),
            full: DVector::zeros(6 + nj),
            target,
        })
    }

    /// The soft-start factor of κ at time t.
    pub fn kappa_scale(&self, t: f64) -> f64 {
        ramp(self.resolver.config.kappa_ramp, t - self.t0)
    }

    #[allow(clippy::too_many_arguments)]
    fn eval(
        resolver: &mut RedundancyResolver,
        target: &mut TipTarget,
        model: &Model,
        trajectory: &TipTrajectory,
        x: &Cfg,
        t: f64,
        t0: f64,
        gamma: &DVector<f64>,
        zeta: &mut DVector<f64>,
    ) -> Result<ResolveInfo, ControlError> {
        trajectory.sample(t, target);
        let rot = x.att.to_rotation_matrix().into_inner();
        let scale = ramp(resolver.config.kappa_ramp, t - t0);
        resolver.resolve_with(
            model,
            &x.pos,
            &rot,
            x.q.as_slice(),
            target,
            scale,
            Some(gamma.as_slice()),
            zeta.as_mut_slice(),
        )
    }

    fn rate(
        model: &Model,
        full: &mut DVector<f64>,
        x: &Cfg,
        zeta: &DVector<f64>,
        out: &mut CfgRate,
    ) {
        expand(model, zeta.as_slice(), full.as_mut_slice());
        let v = Vector3::new(full[0], full[1], full[2]);
        let w = Vector3::new(full[3], full[4], full[5]);
        out.pos = x.att * v;
        out.att = (x.att.quaternion() * Quaternion::from_parts(0.0, w)).coords * 0.5;
        out.q.copy_from(&full.rows(6, model.njoints()));
    }

    fn add(out: &mut Cfg, x: &Cfg, d: &CfgRate, h: f64) {
        out.pos = x.pos + d.pos * h;
        out.att = UnitQuaternion::new_normalize(Quaternion::from(x.att.coords + d.att * h));
        out.q.copy_from(&x.q);
        out.q.axpy(h, &d.q, 1.0);
    }

    /// x ⊕ h ζ along the exact flow of constant ζ for the attitude (R exp([ω]h)), first
    /// order for position and joints (enough for the central difference).
    fn flow(
        model: &Model,
        full: &mut DVector<f64>,
        out: &mut Cfg,
        x: &Cfg,
        zeta: &DVector<f64>,
        h: f64,
    ) {
        expand(model, zeta.as_slice(), full.as_mut_slice());
        let v = Vector3::new(full[0], full[1], full[2]);
        let w = Vector3::new(full[3], full[4], full[5]);
        out.pos = x.pos + x.att * v * h;
        out.att = x.att * UnitQuaternion::from_scaled_axis(w * h);
        out.q.copy_from(&x.q);
        out.q.axpy(h, &full.rows(6, model.njoints()), 1.0);
    }

    /// Start the reference at the configuration of `state` (its velocity is ignored) at
    /// time `t0`, and compute ζ_d, ζ̇_d there.
    pub fn reset(
        &mut self,
        model: &Model,
        state: &State,
        trajectory: &TipTrajectory,
        t0: f64,
    ) -> Result<(), ControlError> {
        if state.q.len() != model.njoints() {
            return Err(ControlError::config(
                "state.q",
                format!(
                    "expected {} joint angles, got {}",
                    model.njoints(),
                    state.q.len()
                ),
            ));
        }
        self.x.pos = state.position;
        self.x.att = state.attitude;
        self.x.q.copy_from(&state.q);
        self.reference.t = t0;
        self.t0 = t0;
        self.finish(model, trajectory)
    }

    /// Advance the reference by `dt` s along ζ_d (RK4, `substeps` steps), then compute
    /// ζ_d and ζ̇_d at the new time.
    pub fn advance(
        &mut self,
        model: &Model,
        trajectory: &TipTrajectory,
        dt: f64,
    ) -> Result<(), ControlError> {
        let by_step = if self.max_step > 0.0 {
            (dt / self.max_step).ceil() as usize
        } else {
            1
        };
        let n = self.substeps.max(by_step).max(1);
        let h = dt / n as f64;
        let t0 = self.t0;
        for _ in 0..n {
            let t = self.reference.t;
            let Self {
                resolver,
                k,
                x,
                tmp,
                z,
                full,
                target,
                gamma,
                ..
            } = self;
            // Classical RK4: stage s at t + C[s] h from x + C[s] h k[s − 1].
            const C: [f64; 4] = [0.0, 0.5, 0.5, 1.0];
            for stage in 0..4 {
                let (done, rest) = k.split_at_mut(stage);
                let at: &Cfg = if stage == 0 {
                    x
                } else {
                    Self::add(tmp, x, &done[stage - 1], C[stage] * h);
                    tmp
                };
                let ts = t + C[stage] * h;
                Self::eval(resolver, target, model, trajectory, at, ts, t0, gamma, z)?;
                Self::rate(model, full, at, z, &mut rest[0]);
            }
            let [k1, k2, k3, k4] = k;
            let c = h / 6.0;
            x.pos += (k1.pos + k2.pos * 2.0 + k3.pos * 2.0 + k4.pos) * c;
            let att = x.att.coords + (k1.att + k2.att * 2.0 + k3.att * 2.0 + k4.att) * c;
            x.att = UnitQuaternion::new_normalize(Quaternion::from(att));
            for i in 0..x.q.len() {
                x.q[i] += c * (k1.q[i] + 2.0 * k2.q[i] + 2.0 * k3.q[i] + k4.q[i]);
            }
            self.reference.t = t + h;
        }
        self.finish(model, trajectory)
    }

    /// ζ_d and ζ̇_d at the current reference configuration and time.
    fn finish(&mut self, model: &Model, trajectory: &TipTrajectory) -> Result<(), ControlError> {
        let t = self.reference.t;
        let t0 = self.t0;
        let h = self.fd_step;
        let Self {
            resolver,
            x,
            tmp,
            z,
            zp,
            zm,
            full,
            target,
            reference,
            gamma,
            ..
        } = self;
        // ζ_d at (x, t) first, then at x ⊕ ±h ζ_d.
        let _ = Self::eval(resolver, target, model, trajectory, x, t, t0, gamma, z)?;
        Self::flow(model, full, tmp, x, z, h);
        Self::eval(
            resolver,
            target,
            model,
            trajectory,
            tmp,
            t + h,
            t0,
            gamma,
            zp,
        )?;
        Self::flow(model, full, tmp, x, z, -h);
        Self::eval(
            resolver,
            target,
            model,
            trajectory,
            tmp,
            t - h,
            t0,
            gamma,
            zm,
        )?;
        // Evaluate at x last so that the resolver's Jacobian, J⁺ and info are those of x.
        let info = Self::eval(resolver, target, model, trajectory, x, t, t0, gamma, z)?;
        let d = &mut reference.desired;
        d.position = x.pos;
        d.attitude = x.att;
        d.q.copy_from(&x.q);
        d.zeta.copy_from(z);
        for i in 0..d.zeta_dot.len() {
            d.zeta_dot[i] = (zp[i] - zm[i]) / (2.0 * h);
        }
        reference.target = *target;
        reference.info = info;
        Ok(())
    }
}
