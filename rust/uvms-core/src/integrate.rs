//! Fixed-step integrators of the [`State`] (RK4 by default, Dormand–Prince 5, semi-implicit
//! Euler); the vehicle attitude is integrated as a unit quaternion.

use crate::dynamics;
use crate::dynamics::data::Data;
use crate::dynamics::kinematics;
use crate::dynamics::planar;
use crate::error::DynamicsError;
use crate::model::Model;
pub use crate::state::State;
use nalgebra::{DVector, Quaternion, UnitQuaternion, Vector3, Vector4};

/// Fixed-step integration scheme.
#[derive(serde::Serialize, serde::Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Integrator {
    /// Classical fourth-order Runge–Kutta (4 dynamics evaluations per step).
    #[default]
    Rk4,
    /// Dormand–Prince fifth-order Runge–Kutta (the 5th-order solution of DOPRI5, fixed
    /// step: 6 dynamics evaluations per step).
    Dp5,
    /// Semi-implicit (symplectic) Euler: velocities first, then positions with the new
    /// velocities (1 evaluation per step).
    SemiImplicitEuler,
}

impl Integrator {
    /// The name that [`std::str::FromStr`] parses.
    pub fn name(self) -> &'static str {
        match self {
            Self::Rk4 => "rk4",
            Self::Dp5 => "dp5",
            Self::SemiImplicitEuler => "semi_implicit_euler",
        }
    }
}

impl std::str::FromStr for Integrator {
    type Err = crate::error::UnknownName;
    fn from_str(s: &str) -> Result<Self, crate::error::UnknownName> {
        match s {
            "rk4" => Ok(Self::Rk4),
            "dp5" => Ok(Self::Dp5),
            "semi_implicit_euler" | "euler" => Ok(Self::SemiImplicitEuler),
            _ => Err(crate::error::UnknownName::new(
                "integrator",
                s,
                "`rk4`, `dp5` or `semi_implicit_euler`",
            )),
        }
    }
}

#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub(crate) struct Deriv {
    pub(crate) pos: Vector3<f64>,
    pub(crate) att: Vector4<f64>,
    pub(crate) q: DVector<f64>,
    pub(crate) zeta: DVector<f64>,
}

impl Deriv {
    pub(crate) fn new(model: &Model) -> Self {
        Self {
            pos: Vector3::zeros(),
            att: Vector4::zeros(),
            q: DVector::zeros(model.njoints()),
            zeta: DVector::zeros(model.ndof()),
        }
    }
}

/// Integrator workspace for one model: stepping allocates nothing.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct Stepper {
    pub data: Data,
    k: [Deriv; 6],
    tmp: State,
    /// Whether the model being stepped is planar ([`planar::model_is_planar`], per step).
    planar: bool,
}

impl Stepper {
    pub fn new(model: &Model) -> Self {
        Self {
            data: Data::new(model),
            k: std::array::from_fn(|_| Deriv::new(model)),
            tmp: State::zeros(model),
            planar: false,
        }
    }

    /// Every buffer back to its value from [`Self::new`] (see [`Data::clear`]): for a saved
    /// copy that does not depend on the steps taken before.
    pub fn clear(&mut self) {
        self.data.clear();
        for k in &mut self.k {
            k.pos = Vector3::zeros();
            k.att = Vector4::zeros();
            k.q.fill(0.0);
            k.zeta.fill(0.0);
        }
        self.tmp.position = Vector3::zeros();
        self.tmp.attitude = UnitQuaternion::identity();
        self.tmp.q.fill(0.0);
        self.tmp.zeta.fill(0.0);
        self.planar = false;
    }

    /// Time derivative of `s` under constant generalised force `tau` into `k[idx]`.
    pub(crate) fn derivative(
        model: &Model,
        planar_model: bool,
        data: &mut Data,
        s: &State,
        tau: &[f64],
        d: &mut Deriv,
    ) -> Result<(), DynamicsError> {
        let rot = s.attitude.to_rotation_matrix().into_inner();
        if planar_model && planar::about_y(&rot) {
            planar::update(model, data, &s.position, &rot, s.q.as_slice());
            planar::forward(model, data, s.zeta.as_slice(), tau, d.zeta.as_mut_slice())?;
        } else {
            kinematics::update(model, data, &s.position, &rot, s.q.as_slice());
            dynamics::forward(model, data, s.zeta.as_slice(), tau, d.zeta.as_mut_slice())?;
        }
        // Full body velocity (non-free components zero).
        dynamics::expand(model, s.zeta.as_slice(), data.zeta_full.as_mut_slice());
        let v = Vector3::new(data.zeta_full[0], data.zeta_full[1], data.zeta_full[2]);
        let w = Vector3::new(data.zeta_full[3], data.zeta_full[4], data.zeta_full[5]);
        d.pos = rot * v;
        let qw = s.attitude.quaternion() * Quaternion::from_parts(0.0, w);
        d.att = qw.coords * 0.5;
        let nf = model.nfree_vehicle();
        d.q.copy_from(&s.zeta.rows(nf, model.njoints()));
        Ok(())
    }

    /// Advance `state` by `dt` seconds under constant generalised force `tau` (ndof, the
    /// reduced τ = [τ_v,free, τ_m]) with one step of `scheme`.
    pub fn step(
        &mut self,
        model: &Model,
        state: &mut State,
        tau: &[f64],
        dt: f64,
        scheme: Integrator,
    ) -> Result<(), DynamicsError> {
        self.planar = planar::model_is_planar(model);
        match scheme {
            Integrator::Rk4 => self.rk4(model, state, tau, dt)?,
            Integrator::Dp5 => self.dp5(model, state, tau, dt)?,
            Integrator::SemiImplicitEuler => self.semi_implicit_euler(model, state, tau, dt)?,
        }
        if state.is_finite() {
            Ok(())
        } else {
            Err(DynamicsError::NonFinite)
        }
    }

    /// `substeps` steps of `dt / substeps` each (a control step with zero-order hold).
    pub fn advance(
        &mut self,
        model: &Model,
        state: &mut State,
        tau: &[f64],
        dt: f64,
        substeps: usize,
        scheme: Integrator,
    ) -> Result<(), DynamicsError> {
        if substeps == 0 {
            return Err(DynamicsError::NoSubsteps);
        }
        let h = dt / substeps as f64;
        for _ in 0..substeps {
            self.step(model, state, tau, h, scheme)?;
        }
        Ok(())
    }

    fn rk4(
        &mut self,
        model: &Model,
        s: &mut State,
        tau: &[f64],
        h: f64,
    ) -> Result<(), DynamicsError> {
        const A: [&[f64]; 3] = [&[0.5], &[0.0, 0.5], &[0.0, 0.0, 1.0]];
        const B: [f64; 4] = [1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0];
        self.explicit_rk(model, s, tau, h, &A, &B)
    }

    /// `x += h Σ_j a_j k_j` over the first `a.len()` stages (attitude renormalised).
    fn add_stages(x: &mut State, k: &[Deriv], a: &[f64], h: f64) {
        let mut att = x.attitude.into_inner().coords;
        for (kj, &aj) in k.iter().zip(a) {
            if aj == 0.0 {
                continue;
            }
            let c = h * aj;
            x.position += kj.pos * c;
            att += kj.att * c;
            x.q.axpy(c, &kj.q, 1.0);
            x.zeta.axpy(c, &kj.zeta, 1.0);
        }
        x.attitude = UnitQuaternion::new_normalize(Quaternion::from(att));
    }

    fn dp5(
        &mut self,
        model: &Model,
        s: &mut State,
        tau: &[f64],
        h: f64,
    ) -> Result<(), DynamicsError> {
        // Dormand & Prince (1980), the fifth-order weights (b7 = 0: six stages suffice).
        const A: [&[f64]; 5] = [
            &[1.0 / 5.0],
            &[3.0 / 40.0, 9.0 / 40.0],
            &[44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0],
            &[
                19372.0 / 6561.0,
                -25360.0 / 2187.0,
                64448.0 / 6561.0,
                -212.0 / 729.0,
            ],
            &[
                9017.0 / 3168.0,
                -355.0 / 33.0,
                46732.0 / 5247.0,
                49.0 / 176.0,
                -5103.0 / 18656.0,
            ],
        ];
        const B: [f64; 6] = [
            35.0 / 384.0,
            0.0,
            500.0 / 1113.0,
            125.0 / 192.0,
            -2187.0 / 6784.0,
            11.0 / 84.0,
        ];
        self.explicit_rk(model, s, tau, h, &A, &B)
    }

    /// One step of the explicit Runge–Kutta method with Butcher tableau rows `a` (stage
    /// i + 1 from stages 0..=i) and weights `b` (one per stage, at most 6 stages).
    fn explicit_rk(
        &mut self,
        model: &Model,
        s: &mut State,
        tau: &[f64],
        h: f64,
        a: &[&[f64]],
        b: &[f64],
    ) -> Result<(), DynamicsError> {
        debug_assert!(b.len() == a.len() + 1 && b.len() <= self.k.len());
        Self::derivative(model, self.planar, &mut self.data, s, tau, &mut self.k[0])?;
        for (stage, row) in a.iter().enumerate() {
            let (done, next) = self.k.split_at_mut(stage + 1);
            self.tmp.copy_from(s);
            Self::add_stages(&mut self.tmp, done, row, h);
            Self::derivative(
                model,
                self.planar,
                &mut self.data,
                &self.tmp,
                tau,
                &mut next[0],
            )?;
        }
        Self::add_stages(s, &self.k, b, h);
        Ok(())
    }

    fn semi_implicit_euler(
        &mut self,
        model: &Model,
        s: &mut State,
        tau: &[f64],
        h: f64,
    ) -> Result<(), DynamicsError> {
        let k = &mut self.k[0];
        Self::derivative(model, self.planar, &mut self.data, s, tau, k)?;
        s.zeta.axpy(h, &k.zeta, 1.0);
        dynamics::expand(model, s.zeta.as_slice(), self.data.zeta_full.as_mut_slice());
        let zf = &self.data.zeta_full;
        let v = Vector3::new(zf[0], zf[1], zf[2]);
        let w = Vector3::new(zf[3], zf[4], zf[5]);
        s.position += s.attitude * v * h;
        s.attitude *= UnitQuaternion::from_scaled_axis(w * h);
        let nf = model.nfree_vehicle();
        for (i, x) in s.q.iter_mut().enumerate() {
            *x += h * s.zeta[nf + i];
        }
        Ok(())
    }
}

/// Total mechanical energy T + V (J) of a state: kinetic energy with added mass plus the
/// gravity/buoyancy potential. Conserved when damping, drag, current and τ are zero.
pub fn mechanical_energy(model: &Model, data: &mut Data, s: &State) -> f64 {
    let rot = s.attitude.to_rotation_matrix().into_inner();
    kinematics::update(model, data, &s.position, &rot, s.q.as_slice());
    dynamics::crba(model, data);
    dynamics::kinetic_energy(data, s.zeta.as_slice()) + kinematics::potential_energy(model, data)
}
