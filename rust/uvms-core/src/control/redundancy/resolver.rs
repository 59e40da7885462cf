//! The redundancy resolution at one configuration: ζ_d = J⁺(ẋ_d + K_t e) + (I − J⁺J)γ
//! (Eqs. 18–19, 24) with damped least squares near singularities.

use super::*;
use crate::control::trajectory::{rotation_vector, TipTarget};
use crate::dynamics::data::Data;
use crate::dynamics::kinematics;
use crate::error::{check_scalar, ControlError};
use crate::model::Model;
use nalgebra::{Cholesky, DMatrix, DVector, Matrix3, Matrix6, SymmetricEigen, Vector3};

/// Damped least squares near singularities.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq)]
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
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug, PartialEq)]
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
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Default)]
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
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct RedundancyResolver {
    pub config: ResolverConfig,
    pub index: PerformanceIndex,
    /// Compute σ_min for [`ResolveInfo::sigma_min`] at every resolve (default). When
    /// `false`, it is computed only where the damping needs it (σ_min < σ₀) and reported
    /// as NaN elsewhere: the eigen-decomposition it needs is most of a resolve's cost,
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

    /// The general form: ζ_d = J⁺(ẋ_d + K_t e_t) + (I − J⁺J) s (γ_ext − κ ∇J_p) with
    /// `kappa_scale` s (the soft start, which ramps the external null-space velocity in
    /// with the index's) and an external null-space velocity `gamma` (ndof, e.g. a learned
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
        // With h = s (κ g − γ_ext): ζ = J⁺ v_t − (h − J⁺ (J h)).
        let kappa = self.config.kappa * kappa_scale;
        for (a, h) in self.h.iter_mut().enumerate() {
            *h = kappa * self.grad[a] - kappa_scale * gamma.map_or(0.0, |g| g[a]);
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
