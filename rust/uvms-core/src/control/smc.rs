//! Sliding-mode controller of the paper (Sec. 4, Eqs. 25–35), on the nominal model.
//!
//! ```text
//! e   = [ R_E^B(η_d − η) ; q_d − q ]           (Eq. 26; free DOFs only)
//! s   = ζ_d − ζ + Λ e,   ζ_r = ζ_d + Λ e,   ζ̇_r = ζ̇_d + Λ ė
//! τ   = M̂ ζ̇_r + (Ĉ(q, ζ) + D̂(ζ)) ζ_r + Ĝ + K1 s + K2 sat(s/Φ)       (Eq. 25)
//! ```
//!
//! * Pose error, body frame: e_p = Rᵀ(p_d − p) and e_o = log(Rᵀ R_d) (rotation vector in
//!   the body frame; exactly θ_d − θ in the planar case), restricted to the free DOFs.
//!   ė is the exact time derivative of e: ė_p = −ω × e_p + R_e v_d − v and
//!   ė_o = J_r⁻¹(e_o)(ω_d − R_eᵀ ω) with R_e = Rᵀ R_d (J_r the right Jacobian of SO(3));
//!   ė_q = q̇_d − q̇. So ṡ = ζ̇_r − ζ̇ holds exactly, which the Lyapunov argument (Eqs. 27–33)
//!   needs. (To first order ė = ζ_d − ζ, the paper's s(t) = ė + Λe.)
//! * (Ĉ + D̂) ζ_r: the *two-velocity* RNEA [`rnea_two_velocity`] — the Slotine–Li form: the
//!   Coriolis matrix C(q, ζ) is the factorisation Σ J_iᵀ[I_i J̇_i + K(I_i, v_i) J_i] with
//!   the skew body term K(I, v) = (v ×*) I + I (v ×), so that Ṁ − 2C is skew-symmetric
//!   (property 2, tested) and C(q, ζ) ζ = the RNEA bias. D(ζ) ζ_r uses the damping
//!   coefficients at the actual (relative) velocity applied to ζ_r (vehicle: Eq. 6
//!   diagonal; links: strip theory per unit length −½ρC_dD|v_n| w_n, which is positive
//!   semidefinite). With ζ_r = ζ, the two-velocity RNEA equals [`crate::dynamics::rnea`]
//!   exactly (tested), so the law is the paper's. Consequence: along the closed loop
//!   V = ½ sᵀ M s obeys Eq. 30 exactly (up to the zero-order hold of τ), i.e.
//!   V̇ = −sᵀ(D + K1)s − sᵀK2 sat(s/Φ) + sᵀ Δ, Δ = M̃ζ̇_r + (C̃ + D̃)ζ_r + G̃ (with a current
//!   the added-mass terms use the relative velocity and the claim is not made).
//!   The simpler choice "evaluate the RNEA at ζ_r" gives C(ζ_r) ζ_r instead of C(ζ) ζ_r:
//!   the error sᵀ[C(ζ) − C(ζ_r)]ζ_r is quadratic in s and makes the argument only local.
//! * K2 (Eq. 34): [`K2Rule`]. For an unknown payload of mass ≤ m̄ (a point mass at the
//!   tool origin, as [`Model::with_payload`] puts it),
//!   Δ = m M₁ζ̇_r + m C₁(ζ)ζ_r + (m − ρV) G₁ with M₁, C₁, G₁ the terms of a unit point
//!   mass there, computed by the
//!   same recursion (D̃ = 0: the payload adds no drag). `Eq34` is the paper's scalar rule
//!   λ_min(K2) ≥ Δ_M‖ζ̇_r‖ + Δ_C‖ζ_r‖ + Δ_G with Δ_M = m̄ σ_max(J_v)² (‖M̃‖ exactly),
//!   Δ_C‖ζ_r‖ ≔ m̄‖C₁ζ_r‖, Δ_G = max(m̄, ρV̄) g‖J_vᵀe_z‖; `Eq34Componentwise` the
//!   per-DOF bound K2_i ≥ |Δ_i| it implies (Σ K2_i|s_i| ≥ |sᵀΔ| is all that Eq. 32 uses),
//!   much less conservative for the light joints. Both re-evaluated every control step,
//!   times (1 + `k2_margin`), plus the constant `k2`.
//! * Gains ([`SmcConfig`]): Λ diagonal; K1(q) = Γ^½ blockdiag(A_v, A_q) Γ^½ with the
//!   block apparent inertias A_b = ((M̂⁻¹)_bb)⁻¹ of vehicle and arm — positive definite, as
//!   Eqs. 31–33 need, and scaled with the configuration so that the sampled loop keeps its
//!   design rates Γ over the workspace (the paper arm's apparent inertias vary 4x).
//! * Boundary layer: Φ_i = max(K2_i / k_layer,i, Φ_min,i) with k_layer,i = rate_i · m_i(q),
//!   m_i = 1/(M̂⁻¹)_ii: inside the layer the switching term is the linear k_layer,i s_i, so
//!   the layer's gain stays fixed while K2 varies (Slotine & Li 1991, §7.2, time-varying
//!   boundary layer). What the Lyapunov argument then gives: with K2_i ≥ |Δ_i|, DOF i adds
//!   nothing to V̇ outside its layer and at most K2_iΦ_i/4 inside it, so
//!   V̇ ≤ −λ_min(K1)‖s‖² + ¼ Σ K2_iΦ_i and s enters (and stays in) the ball
//!   ‖s‖ ≤ r = √(Σ K2_iΦ_i / (4 λ_min(K1))) — ultimate boundedness instead of s → 0, the
//!   price of the boundary layer. Converged, |e_i| ≈ |Δ_i| / ((K1 + k_layer)_i Λ_i).
//! * Actuators: τ_v → thrusts F = T⁺τ_v (Eq. 35), all scaled by one factor into their
//!   limits (the wrench keeps its direction), τ_v,applied = T F; τ_m clipped to ±max_torque.

use crate::dynamics;
use crate::dynamics::data::Data;
use crate::dynamics::two_velocity::{rnea_two_velocity, RneaScratch, TwoVelocityTerms};
use crate::error::{check_scalar, check_vec, ControlError};
use crate::model::allocation::Allocation;

use crate::control::redundancy::DesiredState;
use crate::dynamics::kinematics;
use crate::integrate::State;
use crate::model::Model;
use crate::spatial::skew;
use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen, Vector3};

/// Inverse of the right Jacobian of SO(3) at rotation vector `phi`:
/// d/dt log(R) = J_r⁻¹(φ) ω for Ṙ = R (ω×).
pub fn right_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = phi.norm_squared();
    let k = skew(phi);
    let c = if th2 < 1e-8 {
        1.0 / 12.0 + th2 / 720.0
    } else {
        let th = th2.sqrt();
        1.0 / th2 - (1.0 + th.cos()) / (2.0 * th * th.sin())
    };
    Matrix3::identity() + k * 0.5 + k * k * c
}

/// How K2 is chosen (see the module documentation).
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum K2Rule {
    /// K2 = diag(`k2`) only.
    Constant,
    /// The paper's Eq. 34: scalar K2 = bound · I (plus `k2`).
    Eq34,
    /// The component-wise bound K2_i ≥ |Δ_i| implied by Eq. 34 (plus `k2`).
    #[default]
    Eq34Componentwise,
}

impl std::str::FromStr for K2Rule {
    type Err = crate::error::UnknownName;
    fn from_str(s: &str) -> Result<Self, crate::error::UnknownName> {
        match s {
            "constant" => Ok(Self::Constant),
            "eq34" => Ok(Self::Eq34),
            "eq34_componentwise" | "componentwise" => Ok(Self::Eq34Componentwise),
            _ => Err(crate::error::UnknownName::new(
                "K2 rule",
                s,
                "`constant`, `eq34` or `eq34_componentwise`",
            )),
        }
    }
}

/// The controller's assumption about the unknown payload: a point mass at the tool
/// origin of at most `mass` kg and `volume` m³.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Default)]
pub struct PayloadBound {
    pub mass: f64,
    pub volume: f64,
}

/// Gains of the SMC, one value per DOF of ζ (ndof). Rates in 1/s; K2 in N (vehicle
/// linear rows) or N·m (angular rows and joints).
///
/// * K1(q) = Γ^½ blockdiag(A_v(q), A_q(q)) Γ^½ with Γ = diag(`k1_rate`) and
///   A_b = ((M̂⁻¹)_bb)⁻¹ the apparent inertia of the vehicle block and of the arm block
///   (each with the other one free to react): symmetric positive definite (all that
///   Eqs. 31–33 need of K1), and it follows the configuration, so the rates of the sampled
///   loop (the eigenvalues of M⁻¹K1) stay between 0.39 min Γ and 1.33 max Γ over the workspace of
///   the paper arm, payload or not (a fixed K1 tuned at one configuration reaches 5x its
///   design rate at another and oscillates). Being block-diagonal, a joint error does not
///   command thrust (with the full Γ^½M̂Γ^½ it does, through the vehicle–arm coupling, and
///   a 3° joint error then saturates the thrusters).
/// * Boundary-layer gain k_layer,i(q) = `layer_rate`_i · m_i(q), m_i = 1/(M̂⁻¹)_ii the
///   apparent inertia of DOF i, and Φ_i = max(K2_i/k_layer,i, Φ_min,i).
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug, PartialEq)]
pub struct SmcConfig {
    /// Λ (1/s), > 0.
    pub lambda: Vec<f64>,
    /// Γ (1/s), ≥ 0: K1 = Γ^½ M̂ Γ^½.
    pub k1_rate: Vec<f64>,
    /// Rate of the switching term inside the boundary layer (1/s), > 0.
    pub layer_rate: Vec<f64>,
    /// Constant part of K2 (N or N·m), ≥ 0.
    pub k2: Vec<f64>,
    /// Φ_min (m/s or rad/s), > 0.
    pub phi_min: Vec<f64>,
    pub k2_rule: K2Rule,
    /// Relative margin on the Eq. 34 bound (≥ 0).
    pub k2_margin: f64,
    pub payload_bound: PayloadBound,
    /// Thrust allocation within the thrusters' limits ([`crate::model::allocation`];
    /// default bounded least squares).
    pub allocation: Allocation,
}

/// Per-group rates behind [`SmcConfig::from_tuning`]: [vehicle linear, vehicle angular,
/// joints].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SmcTuning {
    /// Λ (1/s).
    pub lambda: [f64; 3],
    /// Γ (1/s) of K1.
    pub k1_rate: [f64; 3],
    /// Boundary-layer rate (1/s).
    pub layer_rate: [f64; 3],
    /// Φ_min,i = Λ_i · e_min (e_min in m or rad): a floor on the layer for K2 → 0.
    pub e_min: [f64; 3],
    /// Relative margin on the Eq. 34 bound.
    pub k2_margin: f64,
}

impl Default for SmcTuning {
    /// For a 1 ms control period Δt. The sampled loop is stable while the rates of s
    /// (K1 + layer, ≈ Γ + rate over the workspace) times Δt stay well below 1 and Λ Δt ≲ 0.1;
    /// the unknown payload leaves a steady-state error |e_i| ≈ |Δ_i| / (m_i (Γ_i + rate_i) Λ_i)
    /// (Δ the uncompensated payload force), so the products set the accuracy: the vehicle's
    /// translation is heavy and thrust-limited (60/s + 20/s, Λ = 10/s); its pitch matters
    /// at the tool through the 1.1 m reach (150/s + 50/s, Λ = 20/s); the light joints
    /// carry the 10 kg object (≈ 100 rad/s² on joint 3 at the start: 300/s + 100/s,
    /// Λ = 80/s).
    fn default() -> Self {
        Self {
            lambda: [10.0, 20.0, 80.0],
            k1_rate: [60.0, 150.0, 300.0],
            layer_rate: [20.0, 50.0, 100.0],
            e_min: [1e-4, 1e-4, 1e-4],
            k2_margin: 0.1,
        }
    }
}

impl SmcTuning {
    /// The default rates scaled for a control period `dt` (s): unchanged up to 2 ms (the
    /// default is stable there: ≈ (1.33 Γ + 2.4 rate) Δt ≈ 1.3 < 2 for the joints), and
    /// multiplied by 2 ms/Δt above, which keeps the sampled loop stable at the price of
    /// accuracy (the payload error grows as Δt²: at 20 ms, 100x).
    pub fn for_control_period(dt: f64) -> Self {
        let d = Self::default();
        let k = if dt > 2e-3 { 2e-3 / dt } else { 1.0 };
        Self {
            lambda: d.lambda.map(|x| x * k),
            k1_rate: d.k1_rate.map(|x| x * k),
            layer_rate: d.layer_rate.map(|x| x * k),
            ..d
        }
    }
}

impl SmcConfig {
    /// Per-DOF vectors from per-group rates.
    pub fn from_tuning(
        model: &Model,
        tuning: &SmcTuning,
        k2_rule: K2Rule,
        payload_bound: PayloadBound,
    ) -> Result<Self, ControlError> {
        check_vec("lambda", &tuning.lambda, 3, |x| x > 0.0, "rates > 0 1/s")?;
        check_vec(
            "k1_rate",
            &tuning.k1_rate,
            3,
            |x| x >= 0.0,
            "rates >= 0 1/s",
        )?;
        check_vec(
            "layer_rate",
            &tuning.layer_rate,
            3,
            |x| x > 0.0,
            "rates > 0 1/s",
        )?;
        check_vec("e_min", &tuning.e_min, 3, |x| x > 0.0, "errors > 0")?;
        let n = model.ndof();
        let group = |k: usize| {
            if k >= model.nfree_vehicle() {
                2
            } else if model.free_vehicle[k] < 3 {
                0
            } else {
                1
            }
        };
        let by = |a: &[f64; 3]| (0..n).map(|k| a[group(k)]).collect::<Vec<f64>>();
        Ok(SmcConfig {
            lambda: by(&tuning.lambda),
            k1_rate: by(&tuning.k1_rate),
            layer_rate: by(&tuning.layer_rate),
            k2: vec![0.0; n],
            phi_min: (0..n)
                .map(|k| tuning.lambda[group(k)] * tuning.e_min[group(k)])
                .collect(),
            k2_rule,
            k2_margin: tuning.k2_margin,
            payload_bound,
            allocation: Allocation::default(),
        })
    }

    pub fn validate(&self, model: &Model) -> Result<(), ControlError> {
        let n = model.ndof();
        check_vec(
            "lambda",
            &self.lambda,
            n,
            |x| x > 0.0,
            "Λ_i > 0 1/s per DOF",
        )?;
        check_vec(
            "k1_rate",
            &self.k1_rate,
            n,
            |x| x >= 0.0,
            "Γ_i >= 0 1/s per DOF",
        )?;
        check_vec(
            "layer_rate",
            &self.layer_rate,
            n,
            |x| x > 0.0,
            "> 0 1/s per DOF",
        )?;
        check_vec("k2", &self.k2, n, |x| x >= 0.0, "K2_i >= 0 per DOF")?;
        check_vec(
            "phi_min",
            &self.phi_min,
            n,
            |x| x > 0.0,
            "Φ_min > 0 per DOF",
        )?;
        check_scalar("k2_margin", self.k2_margin, |x| x >= 0.0, ">= 0")?;
        check_scalar(
            "payload_bound.mass",
            self.payload_bound.mass,
            |x| x >= 0.0,
            "kg >= 0",
        )?;
        check_scalar(
            "payload_bound.volume",
            self.payload_bound.volume,
            |x| x >= 0.0,
            "m^3 >= 0",
        )
    }
}

/// Everything the controller computed at one control step (preallocated).
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug, PartialEq)]
pub struct SmcOutput {
    /// e, ė, s, ζ_r, ζ̇_r (ndof each).
    pub e: DVector<f64>,
    pub e_dot: DVector<f64>,
    pub s: DVector<f64>,
    pub zeta_r: DVector<f64>,
    pub zeta_r_dot: DVector<f64>,
    /// K2_i and Φ_i in use (ndof).
    pub k2: DVector<f64>,
    pub phi: DVector<f64>,
    /// The paper's scalar Eq. 34 right-hand side at this step (0 without a payload bound).
    pub eq34_bound: f64,
    /// τ of Eq. 25 (ndof).
    pub tau_command: DVector<f64>,
    /// Thrusts after allocation and saturation (k), N.
    pub thrust: DVector<f64>,
    /// The common thrust scale factor of the saturation, (0, 1].
    pub thrust_scale: f64,
    /// What the actuators produce: [T F; clip(τ_m)] (ndof).
    pub tau_applied: DVector<f64>,
    /// Number of joints whose torque was clipped.
    pub joints_clipped: usize,
}

impl SmcOutput {
    pub fn new(model: &Model) -> Self {
        let n = model.ndof();
        let z = || DVector::zeros(n);
        Self {
            e: z(),
            e_dot: z(),
            s: z(),
            zeta_r: z(),
            zeta_r_dot: z(),
            k2: z(),
            phi: z(),
            eq34_bound: 0.0,
            tau_command: z(),
            thrust: DVector::zeros(model.thrusters.len()),
            thrust_scale: 1.0,
            tau_applied: z(),
            joints_clipped: 0,
        }
    }
}

/// Thrust allocation within the limits (`allocation`) and joint-torque clipping for a
/// commanded τ (ndof): writes thrusts (k) and the applied τ (ndof); returns (the fraction
/// of the free-DOF wrench produced, joints clipped).
pub(crate) fn apply_actuators(
    model: &Model,
    allocation: Allocation,
    tau_command: &[f64],
    thrust: &mut [f64],
    tau_applied: &mut [f64],
) -> (f64, usize) {
    let nf = model.nfree_vehicle();
    let scale = if model.thrusters.is_empty() {
        tau_applied[..nf].copy_from_slice(&tau_command[..nf]);
        1.0
    } else {
        let s = model
            .thrusters
            .allocate_within_limits(allocation, &tau_command[..nf], thrust);
        model.thrusters.wrench(thrust, &mut tau_applied[..nf]);
        s
    };
    let mut clipped = 0;
    for (k, j) in model.joints.iter().enumerate() {
        let t = tau_command[nf + k];
        let c = t.clamp(-j.max_torque, j.max_torque);
        if c != t {
            clipped += 1;
        }
        tau_applied[nf + k] = c;
    }
    (scale, clipped)
}

/// The sliding-mode controller: configuration plus scratch (allocation-free `compute`).
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct SlidingModeController {
    pub config: SmcConfig,
    data: Data,
    scratch: RneaScratch,
    jac6: DMatrix<f64>,
    vfull: DVector<f64>,
    dfull: DVector<f64>,
    chol: DMatrix<f64>,
    minv: DMatrix<f64>,
    /// K1 of the last `compute` (ndof x ndof).
    k1: DMatrix<f64>,
    /// Per-block scratch (vehicle: nfree, arm: njoints) for the block apparent
    /// inertias: (M̂⁻¹)_bb, Cholesky work, its inverse.
    blocks: [[DMatrix<f64>; 3]; 2],
}

/// `out = a⁻¹` for a symmetric positive definite `a` by Cholesky in `work` (no
/// allocation; all three the same square size). False if `a` is not positive definite.
fn spd_inverse(work: &mut DMatrix<f64>, a: &DMatrix<f64>, out: &mut DMatrix<f64>) -> bool {
    let n = a.nrows();
    let mut w = std::mem::replace(work, DMatrix::zeros(0, 0));
    w.copy_from(a);
    match nalgebra::Cholesky::new(w) {
        Some(ch) => {
            out.fill_with_identity();
            ch.solve_mut(out);
            *work = ch.unpack();
            true
        }
        None => {
            *work = DMatrix::zeros(n, n);
            false
        }
    }
}

impl SlidingModeController {
    pub fn new(nominal: &Model, config: SmcConfig) -> Result<Self, ControlError> {
        config.validate(nominal)?;
        Ok(Self {
            config,
            data: Data::new(nominal),
            scratch: RneaScratch::new(nominal),
            jac6: DMatrix::zeros(6, nominal.ndof()),
            vfull: DVector::zeros(6 + nominal.njoints()),
            dfull: DVector::zeros(6 + nominal.njoints()),
            chol: DMatrix::zeros(nominal.ndof(), nominal.ndof()),
            minv: DMatrix::zeros(nominal.ndof(), nominal.ndof()),
            k1: DMatrix::zeros(nominal.ndof(), nominal.ndof()),
            blocks: [nominal.nfree_vehicle(), nominal.njoints()]
                .map(|m| std::array::from_fn(|_| DMatrix::zeros(m, m))),
        })
    }

    /// K1 (ndof x ndof, symmetric positive definite) of the last `compute`.
    pub fn k1(&self) -> &DMatrix<f64> {
        &self.k1
    }

    /// The unit-payload terms (M₁ζ̇_r, C₁ζ_r, G₁) of the last `compute`.
    pub fn scratch(&self) -> &RneaScratch {
        &self.scratch
    }

    /// Eq. 25 at plant state `state` for the desired state `desired`, on the nominal model;
    /// then thruster allocation and torque limits. Writes everything into `out`.
    pub fn compute(
        &mut self,
        nominal: &Model,
        state: &State,
        desired: &DesiredState,
        out: &mut SmcOutput,
    ) -> Result<(), ControlError> {
        let nf = nominal.nfree_vehicle();
        let nj = nominal.njoints();
        let n = nf + nj;
        let cfg = &self.config;
        let rot = state.attitude.to_rotation_matrix().into_inner();
        let rot_d = desired.attitude.to_rotation_matrix().into_inner();
        kinematics::update(
            nominal,
            &mut self.data,
            &state.position,
            &rot,
            state.q.as_slice(),
        );

        // Errors (body frame) and their exact derivatives.
        let re = rot.transpose() * rot_d;
        let ep = rot.transpose() * (desired.position - state.position);
        let eo = crate::control::trajectory::rotation_vector(&re);
        dynamics::expand(nominal, state.zeta.as_slice(), self.vfull.as_mut_slice());
        dynamics::expand(nominal, desired.zeta.as_slice(), self.dfull.as_mut_slice());
        let (v, w) = (
            Vector3::new(self.vfull[0], self.vfull[1], self.vfull[2]),
            Vector3::new(self.vfull[3], self.vfull[4], self.vfull[5]),
        );
        let (vd, wd) = (
            Vector3::new(self.dfull[0], self.dfull[1], self.dfull[2]),
            Vector3::new(self.dfull[3], self.dfull[4], self.dfull[5]),
        );
        let ep_dot = -w.cross(&ep) + re * vd - v;
        let eo_dot = right_jacobian_inverse(&eo) * (wd - re.transpose() * w);
        for (k, &i) in nominal.free_vehicle.iter().enumerate() {
            let (x, xd) = if i < 3 {
                (ep[i], ep_dot[i])
            } else {
                (eo[i - 3], eo_dot[i - 3])
            };
            out.e[k] = x;
            out.e_dot[k] = xd;
        }
        for j in 0..nj {
            out.e[nf + j] = desired.q[j] - state.q[j];
            out.e_dot[nf + j] = desired.zeta[nf + j] - state.zeta[nf + j];
        }
        for k in 0..n {
            out.zeta_r[k] = desired.zeta[k] + cfg.lambda[k] * out.e[k];
            out.zeta_r_dot[k] = desired.zeta_dot[k] + cfg.lambda[k] * out.e_dot[k];
            out.s[k] = out.zeta_r[k] - state.zeta[k];
        }

        // Nominal model terms, two-velocity.
        rnea_two_velocity(
            nominal,
            &self.data,
            &mut self.scratch,
            state.zeta.as_slice(),
            out.zeta_r.as_slice(),
            out.zeta_r_dot.as_slice(),
            TwoVelocityTerms::ALL,
            out.tau_command.as_mut_slice(),
        );

        // K2 (Eq. 34) and the boundary layer.
        let pb = cfg.payload_bound;
        let weight_bound = pb.mass.max(nominal.env.rho * pb.volume);
        let sc = &self.scratch;
        out.eq34_bound = 0.0;
        if pb.mass > 0.0 || pb.volume > 0.0 {
            kinematics::jacobian(nominal, &self.data, &mut self.jac6);
            let jv = self.jac6.rows(0, 3);
            let mut jjt: Matrix3<f64> = Matrix3::zeros();
            for a in 0..3 {
                for b in 0..3 {
                    jjt[(a, b)] = (0..n).map(|c| jv[(a, c)] * jv[(b, c)]).sum();
                }
            }
            let sigma2 = SymmetricEigen::new(jjt).eigenvalues.max().max(0.0);
            let zr_dot_norm = out.zeta_r_dot.norm();
            let g_norm = sc.unit_gravity.norm();
            out.eq34_bound = pb.mass * sigma2 * zr_dot_norm
                + pb.mass * sc.unit_coriolis.norm()
                + weight_bound * g_norm;
        }
        // M̂⁻¹, the block apparent inertias A_b = ((M̂⁻¹)_bb)⁻¹ of the vehicle and of the
        // arm (K1 = Γ^½ blockdiag(A_v, A_q) Γ^½), and the apparent inertias of the single
        // DOFs m_i = 1/(M̂⁻¹)_ii (boundary-layer gain).
        dynamics::crba(nominal, &mut self.data);
        let not_pd = ControlError::Dynamics(crate::DynamicsError::NotPositiveDefinite);
        if !spd_inverse(&mut self.chol, &self.data.mass, &mut self.minv) {
            return Err(not_pd);
        }
        self.k1.fill(0.0);
        for (b, (start, len)) in [(0, nf), (nf, nj)].into_iter().enumerate() {
            if len == 0 {
                continue;
            }
            let [sub, work, inv] = &mut self.blocks[b];
            sub.copy_from(&self.minv.view((start, start), (len, len)));
            if !spd_inverse(work, sub, inv) {
                return Err(not_pd);
            }
            for i in 0..len {
                for j in 0..len {
                    let (a, c) = (start + i, start + j);
                    self.k1[(a, c)] = (cfg.k1_rate[a] * cfg.k1_rate[c]).sqrt() * inv[(i, j)];
                }
            }
        }
        let margin = 1.0 + cfg.k2_margin;
        for k in 0..n {
            let k2 = cfg.k2[k]
                + margin
                    * match cfg.k2_rule {
                        K2Rule::Constant => 0.0,
                        K2Rule::Eq34 => out.eq34_bound,
                        K2Rule::Eq34Componentwise => {
                            pb.mass * (sc.unit_mass[k] + sc.unit_coriolis[k]).abs()
                                + weight_bound * sc.unit_gravity[k].abs()
                        }
                    };
            let layer_gain = cfg.layer_rate[k] / self.minv[(k, k)];
            let phi = (k2 / layer_gain).max(cfg.phi_min[k]);
            out.k2[k] = k2;
            out.phi[k] = phi;
            let s = out.s[k];
            let k1s: f64 = (0..n).map(|c| self.k1[(k, c)] * out.s[c]).sum();
            out.tau_command[k] += k1s + k2 * (s / phi).clamp(-1.0, 1.0);
        }
        if out.tau_command.iter().any(|x| !x.is_finite()) {
            return Err(ControlError::Dynamics(crate::DynamicsError::NonFinite));
        }
        let (scale, clipped) = apply_actuators(
            nominal,
            self.config.allocation,
            out.tau_command.as_slice(),
            out.thrust.as_mut_slice(),
            out.tau_applied.as_mut_slice(),
        );
        out.thrust_scale = scale;
        out.joints_clipped = clipped;
        Ok(())
    }
}
