//! The paper's closed loop (redundancy resolution → reference → SMC → actuators → plant)
//! on fixed-size matrices: the same algorithms as [`crate::control::ClosedLoop`],
//! [`crate::control::redundancy`] and [`crate::control::smc`], compiled for one size of model (`N` DOFs, `M`
//! task rows, `NF` free vehicle DOFs, `J` joints) so that every vector and matrix lives on
//! the stack and every loop has a known length. The environments' controller modes run it
//! ([`crate::batch`]); the general code stays the reference it is tested against (equal to
//! rounding) and the fallback for sizes and settings not compiled here ([`compile`]).
//!
//! Kinematics and the nominal model's dynamics come from a [`Backend`]:
//! [`planar::Planar`] (the in-plane algorithms, for planar models such as `paper-planar`)
//! or [`spatial::Spatial`] (the general spatial algorithms of the crate).
//!
//! Besides the fixed sizes, the reference integrator does no evaluation twice: the
//! resolution at the reference configuration that ends one period is the first RK4 stage
//! of the next (while γ is unchanged), the tool target is sampled once per distinct time,
//! and the final re-resolution of the general code (which only restores its scratch) is
//! skipped. None of this changes a result: each is the same function of the same inputs.

mod lanes;
pub mod planar;
pub mod spatial;

pub(crate) use lanes::{control_group, end_periods};

use crate::control::redundancy::{ramp, IndexValue, IndexWeights};
use crate::control::smc::{apply_actuators, K2Rule};
use crate::control::trajectory::{TipTarget, TipTrajectory};
use crate::control::{ClosedLoop, ControlError, Controller, LoopConfig};
use crate::energy::EnergyMeter;
use crate::integrate::{State, Stepper};
use crate::linalg::SpdFactor;
use crate::model::Model;
use crate::trig::TrigCache;
use nalgebra::{
    Matrix3, Matrix6, Quaternion, SMatrix, SVector, SymmetricEigen, UnitQuaternion, Vector3,
    Vector4,
};

/// What the resolver needs at one configuration, from the [`Backend`].
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct TaskKinematics<const N: usize> {
    /// Task error [p_d − p; log(R_d Rᵀ)] of the tool frame, earth frame (m, rad).
    pub error: [f64; 6],
    /// Tool Jacobian (earth frame, [ṗ; ω] = J ζ).
    pub jac: SMatrix<f64, 6, N>,
    /// d = r_CG − r_CB of the whole system (earth frame, m) and J_CG − J_CB (3 x N).
    pub d: Vector3<f64>,
    pub jd: SMatrix<f64, 3, N>,
    /// Whether the backend must fill `roll`, `pitch` and `euler_rate` (set by the
    /// resolver: only the roll-pitch term J_p3 uses them; when its weights are zero they
    /// stay 0, 0 and the identity, which gives the same J_p3 = 0 and gradient).
    pub attitude: bool,
    /// Vehicle roll and pitch (ZYX Euler, rad) and the Euler-rate map T(roll, pitch)
    /// ([`crate::control::redundancy::euler_rate_matrix`]).
    pub roll: f64,
    pub pitch: f64,
    pub euler_rate: Matrix3<f64>,
    /// r = p_tool − p_vehicle (earth frame, m) when the first six columns of `jac` are
    /// the free vehicle's [v; ω] in that order (set by the spatial backend), else `None`.
    /// Those columns are then `[R, −[r]× R; 0, R]` with R orthonormal, and their share
    /// of J Jᵀ has the closed form `[(1 + |r|²) I − r rᵀ, −[r]×; [r]×, I]`.
    #[serde(skip)]
    pub lever: Option<Vector3<f64>>,
}

impl<const N: usize> Default for TaskKinematics<N> {
    fn default() -> Self {
        Self {
            error: [0.0; 6],
            jac: SMatrix::zeros(),
            d: Vector3::zeros(),
            jd: SMatrix::zeros(),
            attitude: true,
            roll: 0.0,
            pitch: 0.0,
            euler_rate: Matrix3::identity(),
            lever: None,
        }
    }
}

/// The nominal model's terms of the SMC at one state, from the [`Backend`].
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct ControlDynamics<const N: usize> {
    /// M ζ̇_r + C(q, ζ) ζ_r + D(ζ) ζ_r + G (the two-velocity RNEA, joint friction included).
    pub tau: SVector<f64, N>,
    /// Unit point mass at the tool origin: M₁ ζ̇_r, C₁(ζ) ζ_r, G₁.
    pub unit_mass: SVector<f64, N>,
    pub unit_coriolis: SVector<f64, N>,
    pub unit_gravity: SVector<f64, N>,
    /// The mass matrix M̂(q).
    pub mass: SMatrix<f64, N, N>,
}

impl<const N: usize> Default for ControlDynamics<N> {
    fn default() -> Self {
        Self {
            tau: SVector::zeros(),
            unit_mass: SVector::zeros(),
            unit_coriolis: SVector::zeros(),
            unit_gravity: SVector::zeros(),
            mass: SMatrix::zeros(),
        }
    }
}

/// A vehicle pose error in the body frame and its exact time derivative (the SMC's e and ė
/// for the vehicle, see [`crate::control::smc`]).
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, Default)]
pub struct PoseError {
    pub position: Vector3<f64>,
    pub orientation: Vector3<f64>,
    pub position_rate: Vector3<f64>,
    pub orientation_rate: Vector3<f64>,
}

/// A vehicle pose: earth-frame origin (m) and body → earth attitude.
#[derive(Clone, Copy, Debug)]
pub struct VehiclePose<'a> {
    pub position: &'a Vector3<f64>,
    pub attitude: &'a UnitQuaternion<f64>,
}

/// Kinematics and nominal dynamics of one kind of model for the fixed-size loop.
pub trait Backend<const N: usize>:
    Clone + Send + Sync + std::fmt::Debug + serde::Serialize + serde::de::DeserializeOwned + 'static
{
    /// Task error, tool and centre Jacobians and roll/pitch at configuration (`pose`,
    /// joint angles `q`) for the tool target `target`, into `out` (entries that are zero for
    /// the backend's kind of model may be left as they are: `out` is only ever written by
    /// this backend).
    fn task(
        &mut self,
        model: &Model,
        pose: VehiclePose<'_>,
        q: &[f64],
        target: &TipTarget,
        out: &mut TaskKinematics<N>,
    );

    /// The SMC's body-frame pose error of `actual` against `desired`, with body twists
    /// (v, ω) of the actual and (v_d, ω_d) of the desired motion (free DOFs, zeros else).
    fn pose_error(
        &self,
        actual: VehiclePose<'_>,
        desired: VehiclePose<'_>,
        twist: (&Vector3<f64>, &Vector3<f64>),
        twist_desired: (&Vector3<f64>, &Vector3<f64>),
    ) -> PoseError;

    /// Forget any values cached from earlier calls (a new episode).
    fn clear_caches(&mut self) {}

    /// Reset the buffers that every call writes before it reads them (for a saved copy
    /// that does not depend on what ran before).
    fn clear_scratch(&mut self) {}

    /// The SMC's nominal-model terms at the plant state (`pose`, `q`, ζ) for ζ_r, ζ̇_r.
    #[allow(clippy::too_many_arguments)]
    fn dynamics(
        &mut self,
        model: &Model,
        pose: VehiclePose<'_>,
        q: &[f64],
        zeta: &SVector<f64, N>,
        zeta_r: &SVector<f64, N>,
        zeta_r_dot: &SVector<f64, N>,
        out: &mut ControlDynamics<N>,
    );
}

/// A reference configuration: vehicle origin, attitude, joints.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug)]
struct Cfg<const J: usize> {
    pos: Vector3<f64>,
    att: UnitQuaternion<f64>,
    q: SVector<f64, J>,
}

#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug)]
struct CfgRate<const J: usize> {
    pos: Vector3<f64>,
    att: Vector4<f64>,
    q: SVector<f64, J>,
}

impl<const J: usize> CfgRate<J> {
    fn zeros() -> Self {
        Self {
            pos: Vector3::zeros(),
            att: Vector4::zeros(),
            q: SVector::zeros(),
        }
    }
}

/// The stage times of RK4, as fractions of the step.
const C: [f64; 4] = [0.0, 0.5, 0.5, 1.0];

/// The settings of [`crate::control::redundancy::ResolverConfig`] in fixed form.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug, PartialEq)]
struct Resolver<const N: usize, const M: usize, const J: usize> {
    kappa: f64,
    task_gain: f64,
    kappa_ramp: f64,
    threshold: f64,
    max_damping: f64,
    #[serde(with = "serde_big_array::BigArray")]
    rows: [usize; M],
    w1: Vector3<f64>,
    w2: SVector<f64, J>,
    w3: [f64; 2],
    buffer_start: f64,
    buffer_weight: f64,
    /// Per joint: q_max + q_min and 1 / (q_max − q_min), rad and 1/rad.
    #[serde(with = "serde_big_array::BigArray")]
    limits: [(f64, f64); J],
    /// For each free DOF k < NF: its index in ν (0..6).
    free: [usize; 6],
    index_active: bool,
}

/// The whole loop for one environment: reference generator, SMC and plant stepper.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
// `Backend` already requires serde of B.
#[serde(bound(serialize = "", deserialize = ""))]
pub struct FixedLoop<B: Backend<N>, const N: usize, const M: usize, const NF: usize, const J: usize>
{
    backend: B,
    resolver: Resolver<N, M, J>,
    smc: Smc<N>,
    config: LoopConfig,
    max_step: f64,
    fd_step: f64,
    substeps: usize,
    stepper: Stepper,
    energy: EnergyMeter,
    // Reference state.
    t: f64,
    t0: f64,
    x: Cfg<J>,
    gamma: SVector<f64, N>,
    zeta_d: SVector<f64, N>,
    zeta_d_dot: SVector<f64, N>,
    /// ζ_d at (x, t) for the current γ is in `zeta_d` (the next RK4 step's first stage).
    zeta_d_fresh: bool,
    /// The tool target of the last sampled time.
    target: TipTarget,
    target_t: f64,
    /// sin and cos of the tool line's turn angle (it moves little between samples).
    line_trig: TrigCache<1>,
    // Controller output.
    tau_command: SVector<f64, N>,
    thrust: Vec<f64>,
    tau_applied: Vec<f64>,
    qdot0: Vec<f64>,
    index: IndexValue,
    kin: TaskKinematics<N>,
    /// The settings' origin: the same for loops cloned from one [`FixedLoop::new`] (their
    /// settings equal, as nothing changes them after it), a new one for each `new` and
    /// each loaded state, so that equal ids prove equal settings (the lanes' `agree`
    /// compares the settings only where they differ). Not saved.
    #[serde(skip)]
    template: Template,
}

/// A process-wide unique id of a [`FixedLoop`]'s settings (its `Debug` form leaves the
/// number out: it is not part of the loop's structure or state).
#[derive(Clone, Copy, PartialEq, Eq)]
struct Template(u64);

impl Default for Template {
    /// A new id.
    fn default() -> Self {
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        Self(NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed))
    }
}

impl std::fmt::Debug for Template {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Template")
    }
}

#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
struct Smc<const N: usize> {
    lambda: SVector<f64, N>,
    /// √Γ_a Γ_b factors of K1.
    sqrt_rate: SVector<f64, N>,
    layer_rate: SVector<f64, N>,
    k2: SVector<f64, N>,
    phi_min: SVector<f64, N>,
    componentwise: bool,
    margin: f64,
    mass_bound: f64,
    weight_bound: f64,
    allocation: crate::model::allocation::Allocation,
    dynamics: ControlDynamics<N>,
}

/// Why a closed loop cannot be compiled to the fixed-size form (the general one is used).
fn unsupported(field: &str, why: &str) -> ControlError {
    ControlError::config(
        field,
        format!("not supported by the fixed-size loop: {why}"),
    )
}

impl<B: Backend<N>, const N: usize, const M: usize, const NF: usize, const J: usize>
    FixedLoop<B, N, M, NF, J>
{
    /// The fixed-size form of `general` (its configuration, not its state) for `nominal`
    /// with backend `backend`; an error when the sizes or a setting do not fit.
    pub fn new(general: &ClosedLoop, nominal: &Model, backend: B) -> Result<Self, ControlError> {
        if nominal.ndof() != N || nominal.njoints() != J || nominal.nfree_vehicle() != NF {
            return Err(unsupported("model", "sizes differ"));
        }
        let rg = &general.reference;
        let rc = &rg.resolver.config;
        let rows = rg.resolver.task_rows();
        if rows.len() != M {
            return Err(unsupported("task_rows", "row count differs"));
        }
        let sc = &general.smc.config;
        if sc.k2_rule == K2Rule::Eq34 {
            return Err(unsupported(
                "k2_rule",
                "eq34 (its bound needs the SVD of J_v)",
            ));
        }
        let w: &IndexWeights = &rc.weights;
        let mut free = [0; 6];
        free[..NF].copy_from_slice(&nominal.free_vehicle);
        let resolver = Resolver {
            kappa: rc.kappa,
            task_gain: rc.task_gain,
            kappa_ramp: rc.kappa_ramp,
            threshold: rc.dls.threshold,
            max_damping: rc.dls.max_damping,
            rows: std::array::from_fn(|r| rows[r]),
            w1: Vector3::from(w.w1),
            w2: SVector::from_column_slice(&w.w2),
            w3: w.w3,
            buffer_start: w.limit_buffer.start,
            buffer_weight: w.limit_buffer.weight,
            limits: std::array::from_fn(|k| {
                let j = &nominal.joints[k];
                (j.upper + j.lower, 1.0 / (j.upper - j.lower))
            }),
            free,
            index_active: rc.kappa > 0.0 || !w.is_zero(),
        };
        let pb = sc.payload_bound;
        let smc = Smc {
            lambda: SVector::from_column_slice(&sc.lambda),
            sqrt_rate: SVector::from_iterator(sc.k1_rate.iter().map(|r| r.sqrt())),
            layer_rate: SVector::from_column_slice(&sc.layer_rate),
            k2: SVector::from_column_slice(&sc.k2),
            phi_min: SVector::from_column_slice(&sc.phi_min),
            componentwise: sc.k2_rule == K2Rule::Eq34Componentwise,
            margin: 1.0 + sc.k2_margin,
            mass_bound: pb.mass,
            weight_bound: pb.mass.max(nominal.env.rho * pb.volume),
            allocation: sc.allocation,
            dynamics: ControlDynamics::default(),
        };
        Ok(Self {
            backend,
            resolver,
            smc,
            config: general.config,
            max_step: rg.max_step,
            fd_step: rg.fd_step,
            substeps: rg.substeps,
            stepper: general.stepper.clone(),
            energy: EnergyMeter::default(),
            t: 0.0,
            t0: 0.0,
            x: Cfg {
                pos: Vector3::zeros(),
                att: UnitQuaternion::identity(),
                q: SVector::zeros(),
            },
            gamma: SVector::from_column_slice(rg.gamma.as_slice()),
            zeta_d: SVector::zeros(),
            zeta_d_dot: SVector::zeros(),
            zeta_d_fresh: false,
            target: TipTarget::at_rest(&crate::spatial::Pose::identity()),
            target_t: f64::NAN,
            line_trig: TrigCache::new(),
            tau_command: SVector::zeros(),
            thrust: vec![0.0; nominal.thrusters.len()],
            tau_applied: vec![0.0; N],
            qdot0: vec![0.0; J],
            index: IndexValue::default(),
            kin: TaskKinematics {
                attitude: w.w3 != [0.0; 2],
                ..TaskKinematics::default()
            },
            template: Template::default(),
        })
    }

    /// ζ_d, ζ̇_d of the current reference.
    pub fn desired_rates(&self) -> (&SVector<f64, N>, &SVector<f64, N>) {
        (&self.zeta_d, &self.zeta_d_dot)
    }

    /// The reference configuration (η_d position, attitude, q_d).
    pub fn desired_configuration(&self) -> (Vector3<f64>, UnitQuaternion<f64>, &[f64]) {
        (self.x.pos, self.x.att, self.x.q.as_slice())
    }

    /// τ of Eq. 25 at the last [`Controller::control`].
    pub fn tau_command(&self) -> &[f64] {
        self.tau_command.as_slice()
    }

    /// J_p of the reference configuration (the resolver's weights).
    pub fn index(&self) -> IndexValue {
        self.index
    }

    /// The tool target at `t` into `self.target`: sampled once per distinct time, and not
    /// again while the target stays at rest on the same side of its motion (the same
    /// values bit for bit).
    fn sample(&mut self, trajectory: &TipTrajectory, t: f64) {
        if t != self.target_t {
            let side = trajectory.rest_side(t);
            if side.is_none() || side != trajectory.rest_side(self.target_t) {
                let trig = &mut self.line_trig;
                trajectory.sample_with(t, &mut self.target, |x| trig.sin_cos(0, x));
            }
            self.target_t = t;
        }
    }

    /// ζ_d at configuration `x` and time `t` (Eq. 18 with γ = γ_ext − s κ ∇J_p, DLS as in
    /// [`crate::control::redundancy::RedundancyResolver::resolve_with`]).
    fn resolve(
        &mut self,
        model: &Model,
        trajectory: &TipTrajectory,
        x: &Cfg<J>,
        t: f64,
    ) -> Result<(SVector<f64, N>, IndexValue), ControlError> {
        self.sample(trajectory, t);
        let pose = VehiclePose {
            position: &x.pos,
            attitude: &x.att,
        };
        self.backend
            .task(model, pose, x.q.as_slice(), &self.target, &mut self.kin);
        let k = &self.kin;
        let r = &self.resolver;
        let twist = self.target.twist();
        // The task's rows of J and of the twist. The six rows of a spatial task are the
        // leading ones, a copy (the gather through `rows` cost about 150 instructions, and
        // nalgebra's `fixed_rows(0).into_owned()` through a strided view about 680).
        let leading = r.rows == std::array::from_fn(|a| a);
        let jt = if M == 6 && leading {
            // All six rows: the same column-major storage, one memcpy (`from_fn` copied
            // entry by entry at about 170 instructions).
            SMatrix::<f64, M, N>::from_column_slice(k.jac.as_slice())
        } else if leading {
            SMatrix::<f64, M, N>::from_fn(|a, c| k.jac[(a, c)])
        } else {
            SMatrix::<f64, M, N>::from_fn(|a, c| k.jac[(r.rows[a], c)])
        };
        let vt = SVector::<f64, M>::from_fn(|a, _| {
            let row = if leading { a } else { r.rows[a] };
            twist[row] + r.task_gain * k.error[row]
        });
        // J Jᵀ as Σ_c j_c j_cᵀ over the columns j_c of J: the lower triangle, mirrored
        // (exactly symmetric: entries (a, b) and (b, a) are the same products in the same
        // order, as when both are summed).
        let mut jjt = SMatrix::<f64, M, M>::zeros();
        // The free vehicle's six columns of a six-row task in closed form (see
        // `TaskKinematics::lever`; equal to their sum to rounding, as R Rᵀ = I is),
        // [(1 + |r|²) I − r rᵀ, −[r]×; [r]×, I]: about 200 instructions less than the sum.
        // (The same closed forms of J_v h_v and J_vᵀ w in the solve below cost more than
        // their loops: they break the loops' vectorisation.)
        let first = match k.lever {
            Some(r) if M == 6 && leading && NF == 6 => {
                let rr = r.norm_squared();
                for b in 0..3 {
                    for a in b..3 {
                        let diag = if a == b { 1.0 + rr } else { 0.0 };
                        jjt[(a, b)] = diag - r[a] * r[b];
                    }
                    jjt[(b + 3, b + 3)] = 1.0;
                }
                // The lower-left block [r]×.
                let [x, y, z] = [r.x, r.y, r.z];
                for (a, b, v) in [
                    (3, 1, -z),
                    (3, 2, y),
                    (4, 0, z),
                    (4, 2, -x),
                    (5, 0, -y),
                    (5, 1, x),
                ] {
                    jjt[(a, b)] = v;
                }
                NF
            }
            _ => 0,
        };
        // (A runtime start: with a constant one the compiler unrolls this loop into
        // scalar code that costs more.)
        for c in first..N {
            let col = jt.column(c);
            for b in 0..M {
                for a in b..M {
                    jjt[(a, b)] += col[a] * col[b];
                }
            }
        }
        for b in 1..M {
            for a in 0..b {
                jjt[(a, b)] = jjt[(b, a)];
            }
        }
        // No damping while σ_min ≥ σ₀, i.e. while J Jᵀ − σ₀² I is positive definite (the
        // general code's test); trace((J Jᵀ)⁻¹) < 1/σ₀² proves it from the factorisation
        // that the solve needs anyway, and the test itself runs only when that fails.
        let t2 = r.threshold * r.threshold;
        let mut factor = SpdFactor::new(&jjt);
        let undamped = match &factor {
            Some(f) if f.inverse_trace() * t2 < 1.0 => true,
            Some(_) => {
                SpdFactor::is_positive_definite(&(jjt - SMatrix::<f64, M, M>::identity() * t2))
            }
            None => false,
        };
        if !undamped {
            // σ_min² is the least eigenvalue of J Jᵀ (M ≤ 6 rows; padded as the general
            // code does).
            let mut padded = Matrix6::identity() * (jjt.trace() + 1.0);
            padded.view_mut((0, 0), (M, M)).copy_from(&jjt);
            let sigma_min = SymmetricEigen::new(padded)
                .eigenvalues
                .min()
                .max(0.0)
                .sqrt();
            if sigma_min < r.threshold {
                let damping = (1.0 - (sigma_min / r.threshold).powi(2)) * r.max_damping.powi(2);
                for a in 0..M {
                    jjt[(a, a)] += damping;
                }
                factor = SpdFactor::new(&jjt);
            }
        }
        // (Not `ok_or`: that builds and drops the error on every call.)
        let Some(ch) = factor else {
            return Err(ControlError::Singular);
        };
        let (index, grad) = if r.index_active {
            r.index_gradient(k, &x.q)
        } else {
            (IndexValue::default(), SVector::zeros())
        };
        // The soft start ramps the index and the external null-space velocity in together.
        let soft = ramp(r.kappa_ramp, t - self.t0);
        let h = grad * (r.kappa * soft) - self.gamma * soft;
        // ζ = J⁺ (v_t + J h) − h with J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹: one M-vector solve (J⁺ itself
        // is not needed).
        // Each entry is summed in the order of the scalar sums w_a = v_a + Σ_c J_ac h_c and
        // ζ_c = −h_c + Σ_a J_ac w_a, one column (row) of J at a time for all entries.
        let mut w = vt;
        for c in 0..N {
            let (col, hc) = (jt.column(c), h[c]);
            for a in 0..M {
                w[a] += col[a] * hc;
            }
        }
        ch.solve_mut(&mut w);
        let mut zeta = -h;
        for a in 0..M {
            let wa = w[a];
            for c in 0..N {
                zeta[c] += jt[(a, c)] * wa;
            }
        }
        if zeta.iter().any(|z| !z.is_finite()) {
            return Err(ControlError::Dynamics(crate::DynamicsError::NonFinite));
        }
        Ok((zeta, index))
    }

    /// ẋ of the reference configuration for ζ_d (as `ReferenceGenerator::rate`).
    fn rate(&self, x: &Cfg<J>, zeta: &SVector<f64, N>) -> CfgRate<J> {
        let (v, w) = self.resolver.split(zeta);
        CfgRate {
            pos: x.att * v,
            att: (x.att.quaternion() * Quaternion::from_parts(0.0, w)).coords * 0.5,
            q: SVector::from_fn(|j, _| zeta[NF + j]),
        }
    }

    fn add(x: &Cfg<J>, d: &CfgRate<J>, h: f64) -> Cfg<J> {
        Cfg {
            pos: x.pos + d.pos * h,
            att: UnitQuaternion::new_normalize(Quaternion::from(x.att.coords + d.att * h)),
            q: x.q + d.q * h,
        }
    }

    /// x ⊕ h ζ and x ⊕ (−h) ζ along the exact flow of constant ζ for the attitude (as
    /// `ReferenceGenerator::flow` at h and −h). The two share the body-to-earth velocity
    /// and the rotation (exp(−a) is the conjugate of exp(a), bit for bit), so this equals
    /// two separate flows exactly.
    fn flow_pair(&self, x: &Cfg<J>, zeta: &SVector<f64, N>, h: f64) -> (Cfg<J>, Cfg<J>) {
        let (v, w) = self.resolver.split(zeta);
        let qdot = zeta.fixed_rows::<J>(NF);
        let (mut qp, mut qm) = (x.q, x.q);
        qp.axpy(h, &qdot, 1.0);
        qm.axpy(-h, &qdot, 1.0);
        let dp = x.att * v * h;
        let turn = UnitQuaternion::from_scaled_axis(w * h);
        // nalgebra gives the identity (with +0 imaginary parts) for a tiny rotation at ±h
        // alike; its conjugate would carry −0s.
        let back = if turn.imag() == Vector3::zeros() {
            turn
        } else {
            turn.conjugate()
        };
        (
            Cfg {
                pos: x.pos + dp,
                att: x.att * turn,
                q: qp,
            },
            Cfg {
                pos: x.pos - dp,
                att: x.att * back,
                q: qm,
            },
        )
    }

    /// Advance the reference by `dt` along ζ_d (RK4), then ζ_d and ζ̇_d at the new time.
    fn advance_reference(
        &mut self,
        model: &Model,
        trajectory: &TipTrajectory,
        dt: f64,
    ) -> Result<(), ControlError> {
        let (n, h) = self.reference_steps(dt);
        for _ in 0..n {
            let t = self.t;
            let x = self.x;
            let mut k = [CfgRate::<J>::zeros(); 4];
            for stage in 0..4 {
                let at = if stage == 0 {
                    x
                } else {
                    Self::add(&x, &k[stage - 1], C[stage] * h)
                };
                let z = if stage == 0 && self.zeta_d_fresh {
                    self.zeta_d
                } else {
                    self.resolve(model, trajectory, &at, t + C[stage] * h)?.0
                };
                k[stage] = self.rate(&at, &z);
            }
            self.zeta_d_fresh = false;
            Self::rk4_combine(&mut self.x, &k, h);
            self.t = t + h;
        }
        self.finish(model, trajectory)
    }

    /// The number of RK4 steps and their length for a reference advance of `dt`.
    fn reference_steps(&self, dt: f64) -> (usize, f64) {
        let by_step = if self.max_step > 0.0 {
            (dt / self.max_step).ceil() as usize
        } else {
            1
        };
        let n = self.substeps.max(by_step).max(1);
        (n, dt / n as f64)
    }

    /// `x` advanced by one RK4 step of `h` with stage rates `k`.
    fn rk4_combine(x: &mut Cfg<J>, k: &[CfgRate<J>; 4], h: f64) {
        let [k1, k2, k3, k4] = k;
        let c = h / 6.0;
        x.pos += (k1.pos + k2.pos * 2.0 + k3.pos * 2.0 + k4.pos) * c;
        let att = x.att.coords + (k1.att + k2.att * 2.0 + k3.att * 2.0 + k4.att) * c;
        x.att = UnitQuaternion::new_normalize(Quaternion::from(att));
        for i in 0..J {
            x.q[i] += c * (k1.q[i] + 2.0 * k2.q[i] + 2.0 * k3.q[i] + k4.q[i]);
        }
    }

    /// ζ_d and ζ̇_d (central difference along the flow) at the reference (x, t).
    fn finish(&mut self, model: &Model, trajectory: &TipTrajectory) -> Result<(), ControlError> {
        let (t, h, x) = (self.t, self.fd_step, self.x);
        let (z, index) = self.resolve(model, trajectory, &x, t)?;
        let (xp, xm) = self.flow_pair(&x, &z, h);
        let (zp, _) = self.resolve(model, trajectory, &xp, t + h)?;
        let (zm, _) = self.resolve(model, trajectory, &xm, t - h)?;
        self.zeta_d = z;
        self.zeta_d_dot = (zp - zm) / (2.0 * h);
        self.zeta_d_fresh = true;
        self.index = index;
        Ok(())
    }

    /// Eq. 25 at plant state `state` for the current reference, on the nominal model; then
    /// thruster allocation and torque limits (as `SlidingModeController::compute`).
    fn compute(&mut self, nominal: &Model, state: &State) -> Result<(), ControlError> {
        let r = &self.resolver;
        let smc = &mut self.smc;
        let zeta = SVector::<f64, N>::from_column_slice(state.zeta.as_slice());
        let (v, w) = r.split(&zeta);
        let (vd, wd) = r.split(&self.zeta_d);
        let pe = self.backend.pose_error(
            VehiclePose {
                position: &state.position,
                attitude: &state.attitude,
            },
            VehiclePose {
                position: &self.x.pos,
                attitude: &self.x.att,
            },
            (&v, &w),
            (&vd, &wd),
        );
        let mut e = SVector::<f64, N>::zeros();
        let mut e_dot = SVector::<f64, N>::zeros();
        for k in 0..NF {
            let i = r.free[k];
            (e[k], e_dot[k]) = if i < 3 {
                (pe.position[i], pe.position_rate[i])
            } else {
                (pe.orientation[i - 3], pe.orientation_rate[i - 3])
            };
        }
        for j in 0..J {
            e[NF + j] = self.x.q[j] - state.q[j];
            e_dot[NF + j] = self.zeta_d[NF + j] - zeta[NF + j];
        }
        let zeta_r = self.zeta_d + smc.lambda.component_mul(&e);
        let zeta_r_dot = self.zeta_d_dot + smc.lambda.component_mul(&e_dot);
        let s = zeta_r - zeta;
        let dy = &mut smc.dynamics;
        self.backend.dynamics(
            nominal,
            VehiclePose {
                position: &state.position,
                attitude: &state.attitude,
            },
            state.q.as_slice(),
            &zeta,
            &zeta_r,
            &zeta_r_dot,
            dy,
        );
        let not_pd = || ControlError::Dynamics(crate::DynamicsError::NotPositiveDefinite);
        // K1 = Γ^½ blockdiag(A_v, A_q) Γ^½ with A_b = ((M̂⁻¹)_bb)⁻¹, and m_k = 1/(M̂⁻¹)_kk.
        // With M̂ = [A B; Bᵀ C] (vehicle, joints), (M̂⁻¹)_vv = S_A⁻¹ and (M̂⁻¹)_qq = S_C⁻¹
        // for the Schur complements S_A = A − B C⁻¹ Bᵀ and S_C = C − Bᵀ A⁻¹ B, so A_v = S_A
        // and A_q = S_C: two half-size inverses (independent of each other) instead of
        // inverting M̂ and then its blocks. M̂ is positive definite iff A and S_C are.
        let (a_v, a_q, minv_diag) = {
            let m = &dy.mass;
            // The blocks by index (a view's `into_owned` copies the 6 x 6 block at about
            // 450 instructions).
            let a = SMatrix::<f64, NF, NF>::from_fn(|i, j| m[(i, j)]);
            let b = SMatrix::<f64, NF, J>::from_fn(|i, j| m[(i, NF + j)]);
            let c = SMatrix::<f64, J, J>::from_fn(|i, j| m[(NF + i, NF + j)]);
            let a_inv = SpdFactor::new(&a).ok_or_else(not_pd)?.inverse();
            let c_inv = SpdFactor::new(&c).ok_or_else(not_pd)?.inverse();
            let s_a = a - b * c_inv * b.transpose();
            let s_c = c - b.transpose() * a_inv * b;
            // Of S_A⁻¹ and S_C⁻¹ only the diagonals are needed (bit for bit as in the
            // whole inverses).
            let s_a_inv = SpdFactor::new(&s_a).ok_or_else(not_pd)?.inverse_diagonal();
            let s_c_inv = SpdFactor::new(&s_c).ok_or_else(not_pd)?.inverse_diagonal();
            let diag =
                SVector::<f64, N>::from_fn(
                    |k, _| {
                        if k < NF {
                            s_a_inv[k]
                        } else {
                            s_c_inv[k - NF]
                        }
                    },
                );
            (s_a, s_c, diag)
        };
        let u = smc.sqrt_rate.component_mul(&s);
        let k1s = SVector::<f64, N>::from_fn(|k, _| {
            let v = if k < NF {
                (a_v.row(k) * u.fixed_rows::<NF>(0))[0]
            } else {
                (a_q.row(k - NF) * u.fixed_rows::<J>(NF))[0]
            };
            smc.sqrt_rate[k] * v
        });
        for k in 0..N {
            let bound = if smc.componentwise {
                smc.mass_bound * (dy.unit_mass[k] + dy.unit_coriolis[k]).abs()
                    + smc.weight_bound * dy.unit_gravity[k].abs()
            } else {
                0.0
            };
            let k2 = smc.k2[k] + smc.margin * bound;
            let layer_gain = smc.layer_rate[k] / minv_diag[k];
            let phi = (k2 / layer_gain).max(smc.phi_min[k]);
            self.tau_command[k] = dy.tau[k] + k1s[k] + k2 * (s[k] / phi).clamp(-1.0, 1.0);
        }
        if self.tau_command.iter().any(|x| !x.is_finite()) {
            return Err(ControlError::Dynamics(crate::DynamicsError::NonFinite));
        }
        apply_actuators(
            nominal,
            self.smc.allocation,
            self.tau_command.as_slice(),
            &mut self.thrust,
            &mut self.tau_applied,
        );
        Ok(())
    }
}

impl<const N: usize, const M: usize, const J: usize> Resolver<N, M, J> {
    /// (v, ω) of the vehicle from a reduced ζ (zeros on the DOFs that are not free).
    #[inline]
    fn split(&self, zeta: &SVector<f64, N>) -> (Vector3<f64>, Vector3<f64>) {
        // The two layouts of the compiled models directly (free DOFs are sorted, so six
        // are 0..6, and the planar three are surge, heave, pitch): this runs about ten times
        // per period. (N − J is the free-DOF count, a constant of the instance.)
        let nf = N - J;
        if nf == 6 {
            return (
                Vector3::new(zeta[0], zeta[1], zeta[2]),
                Vector3::new(zeta[3], zeta[4], zeta[5]),
            );
        }
        if nf == 3 && self.free[..3] == [0, 2, 4] {
            return (
                Vector3::new(zeta[0], 0.0, zeta[1]),
                Vector3::new(0.0, zeta[2], 0.0),
            );
        }
        // Otherwise selected by comparison rather than stored at a computed index and
        // loaded back (which waits on store forwarding).
        let full: [f64; 6] = std::array::from_fn(|i| {
            let mut v = 0.0;
            for k in 0..nf {
                if self.free[k] == i {
                    v = zeta[k];
                }
            }
            v
        });
        (
            Vector3::new(full[0], full[1], full[2]),
            Vector3::new(full[3], full[4], full[5]),
        )
    }

    /// J_p and g = ∇_ζ J_p (as `PerformanceIndex::evaluate`).
    fn index_gradient(
        &self,
        k: &TaskKinematics<N>,
        q: &SVector<f64, J>,
    ) -> (IndexValue, SVector<f64, N>) {
        let wd = self.w1.component_mul(&k.d);
        let j1 = 0.5 * k.d.dot(&wd);
        let mut g = k.jd.transpose() * wd;
        let nf = N - J;
        let mut j2 = 0.0;
        for j in 0..J {
            let (sum, inv_span) = self.limits[j];
            let qj = (2.0 * q[j] - sum) * inv_span;
            let over = qj.abs() - self.buffer_start;
            let (a, da) = if self.buffer_weight == 0.0 || over <= 0.0 {
                (0.0, 0.0)
            } else {
                let width = 1.0 - self.buffer_start;
                (over / width, qj.signum() / width)
            };
            j2 += 0.5 * self.w2[j] * qj * qj + 0.5 * self.buffer_weight * a * a;
            g[nf + j] += (self.w2[j] * qj + self.buffer_weight * a * da) * 2.0 * inv_span;
        }
        let (j3, gw) = self.attitude_term(k.roll, k.pitch, &k.euler_rate);
        if let Some(gw) = gw {
            for kk in 0..nf {
                let i = self.free[kk];
                if i >= 3 {
                    g[kk] += gw[i - 3];
                }
            }
        }
        (IndexValue { j1, j2, j3 }, g)
    }

    /// J_p3 at (`roll`, `pitch`) and, when its weights are not zero, its gradient with
    /// respect to ω (body frame) through the Euler-rate map `euler_rate`.
    #[inline]
    fn attitude_term(
        &self,
        roll: f64,
        pitch: f64,
        euler_rate: &Matrix3<f64>,
    ) -> (f64, Option<Vector3<f64>>) {
        let j3 = 0.5 * (self.w3[0] * roll * roll + self.w3[1] * pitch * pitch);
        if self.w3[0] != 0.0 || self.w3[1] != 0.0 {
            let w = Vector3::new(self.w3[0] * roll, self.w3[1] * pitch, 0.0);
            (j3, Some(euler_rate.transpose() * w))
        } else {
            (j3, None)
        }
    }
}

impl<B: Backend<N>, const N: usize, const M: usize, const NF: usize, const J: usize> Controller
    for FixedLoop<B, N, M, NF, J>
{
    fn reset(
        &mut self,
        nominal: &Model,
        state: &State,
        trajectory: &TipTrajectory,
        t0: f64,
    ) -> Result<(), ControlError> {
        self.energy = EnergyMeter::default();
        self.x = Cfg {
            pos: state.position,
            att: state.attitude,
            q: SVector::from_column_slice(state.q.as_slice()),
        };
        self.t = t0;
        self.t0 = t0;
        self.target_t = f64::NAN;
        // A new episode starts from empty caches, so that it does not depend on the last.
        self.line_trig = TrigCache::new();
        self.backend.clear_caches();
        self.finish(nominal, trajectory)
    }

    fn control(&mut self, nominal: &Model, state: &State) -> Result<(), ControlError> {
        self.compute(nominal, state)
    }

    fn advance(
        &mut self,
        plant: &Model,
        nominal: &Model,
        state: &mut State,
        trajectory: &TipTrajectory,
    ) -> Result<(), ControlError> {
        let n = self.config.physics_substeps;
        let h = self.config.control_dt / n as f64;
        for _ in 0..n {
            self.qdot0.copy_from_slice(&state.zeta.as_slice()[NF..]);
            self.stepper
                .step(plant, state, &self.tau_applied, h, self.config.integrator)?;
            self.energy.accumulate(
                plant,
                &self.thrust,
                &self.tau_applied[NF..],
                &self.qdot0,
                &state.zeta.as_slice()[NF..],
                h,
            );
        }
        self.end_period(nominal, trajectory)
    }

    fn loop_config(&self) -> LoopConfig {
        self.config
    }

    fn meter(&mut self, plant: &Model, qdot0: &[f64], qdot1: &[f64], h: f64) {
        self.energy.accumulate(
            plant,
            &self.thrust,
            &self.tau_applied[NF..],
            qdot0,
            qdot1,
            h,
        );
    }

    fn end_period(
        &mut self,
        nominal: &Model,
        trajectory: &TipTrajectory,
    ) -> Result<(), ControlError> {
        FixedLoop::advance_reference(self, nominal, trajectory, self.config.control_dt)
    }

    fn advance_reference(
        &mut self,
        nominal: &Model,
        trajectory: &TipTrajectory,
        dt: f64,
    ) -> Result<(), ControlError> {
        FixedLoop::advance_reference(self, nominal, trajectory, dt)
    }

    fn set_gamma(&mut self, gamma: &[f64]) {
        if gamma != self.gamma.as_slice() {
            self.gamma.copy_from_slice(gamma);
            self.zeta_d_fresh = false;
        }
    }

    fn actuators(&self) -> (&[f64], &[f64]) {
        (&self.thrust, &self.tau_applied)
    }

    fn actuators_mut(&mut self) -> (&mut [f64], &mut [f64]) {
        (&mut self.thrust, &mut self.tau_applied)
    }

    fn energy(&self) -> &EnergyMeter {
        &self.energy
    }

    fn desired_zeta(&self) -> (&[f64], &[f64]) {
        (self.zeta_d.as_slice(), self.zeta_d_dot.as_slice())
    }

    fn boxed_clone(&self) -> Box<dyn Controller> {
        Box::new(self.clone())
    }

    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        Some(self)
    }

    fn save(&self) -> Result<Vec<u8>, String> {
        // As `ClosedLoop`'s: the plant stepper and q̇₀ saved cleared.
        // The task kinematics, the backend's buffers and the SMC's terms are scratch too
        // (every resolution or control law writes them before reading), and the lanes
        // leave them as they were ([`lanes`]).
        let mut saved = self.clone();
        saved.stepper.clear();
        saved.qdot0.fill(0.0);
        saved.kin = TaskKinematics {
            attitude: self.kin.attitude,
            ..TaskKinematics::default()
        };
        saved.backend.clear_scratch();
        saved.smc.dynamics = ControlDynamics::default();
        crate::control::save_bytes(&saved)
    }

    fn load(&mut self, bytes: &[u8]) -> Result<(), String> {
        crate::control::load_bytes(self, bytes)
    }
}

/// The fastest form of `general` for `nominal`: a [`FixedLoop`] when its sizes and
/// settings are among the compiled ones (planar models with 1–6 joints and three task rows
/// on the in-plane backend; six free DOFs with 1–6 joints and six task rows on the
/// spatial one), else `general` itself.
pub fn compile(general: ClosedLoop, nominal: &Model) -> Box<dyn Controller> {
    match compiled(&general, nominal) {
        Some(fixed) => fixed,
        None => Box::new(general),
    }
}

fn compiled(general: &ClosedLoop, nominal: &Model) -> Option<Box<dyn Controller>> {
    let nj = nominal.njoints();
    let m = general.reference.resolver.task_rows().len();
    macro_rules! try_sizes {
        ($backend:expr, $nf:literal, $m:literal, [$(($j:literal, $n:literal)),*]) => {
            match nj {
                $($j => FixedLoop::<_, $n, $m, $nf, $j>::new(general, nominal, $backend)
                    .ok()
                    .map(|l| Box::new(l) as Box<dyn Controller>),)*
                _ => None,
            }
        };
    }
    if planar::Planar::applies(nominal) && m == 3 {
        let b = planar::Planar::new(nominal);
        try_sizes!(b, 3, 3, [(1, 4), (2, 5), (3, 6), (4, 7), (5, 8), (6, 9)])
    } else if nominal.nfree_vehicle() == 6 && m == 6 {
        let b = spatial::Spatial::new(nominal);
        try_sizes!(b, 6, 6, [(1, 7), (2, 8), (3, 9), (4, 10), (5, 11), (6, 12)])
    } else {
        None
    }
}
