//! The reference integrator: (η_d, q_d) follow ζ_d by RK4 from the plant's start; ζ̇_d
//! by a central difference along the flow.

use super::*;
use crate::control::trajectory::{TipTarget, TipTrajectory};
use crate::dynamics::expand;
use crate::error::ControlError;
use crate::integrate::State;
use crate::model::Model;
use crate::spatial::Pose;
use nalgebra::{DVector, Quaternion, UnitQuaternion, Vector3, Vector4};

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
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug, PartialEq)]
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
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug, PartialEq)]
pub struct Reference {
    pub t: f64,
    pub desired: DesiredState,
    pub target: TipTarget,
    pub info: ResolveInfo,
}

#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
struct Cfg {
    pos: Vector3<f64>,
    att: UnitQuaternion<f64>,
    q: DVector<f64>,
}

#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
struct CfgRate {
    pos: Vector3<f64>,
    att: Vector4<f64>,
    q: DVector<f64>,
}

/// The reference integrator: the configuration (η_d, q_d) follows ζ_d of the resolver,
/// integrated by RK4 (steps of at most `max_step`) from the plant's start; ζ̇_d is the
/// derivative of ζ_d along that flow, by a central difference of the resolver over
/// ±`fd_step` s (O(h²); h = 1e-4 s gives ≈ 1e-8 relative accuracy). Allocation-free.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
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
    /// External null-space velocity γ_ext (ndof, default 0), added to −κ∇J_p at every
    /// evaluation and ramped in with it by the soft start (see
    /// [`RedundancyResolver::resolve_with`]).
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
