//! The simulation state and fixed-step integrators (RK4 by default, semi-implicit Euler).
//!
//! The vehicle attitude is integrated as a unit quaternion (no Euler-angle singularity);
//! η = [x, y, z, φ, θ, ψ] (ZYX Euler angles, Fossen) is derived from it for the API.

use crate::dynamics;
use crate::dynamics::data::Data;
use crate::dynamics::kinematics;
use crate::dynamics::planar;
use crate::error::DynamicsError;
use crate::model::Model;
use nalgebra::{DVector, Quaternion, UnitQuaternion, Vector3, Vector4};

/// Position, attitude, joint angles and generalised velocity of one UVMS.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// Vehicle origin (centre of buoyancy) in the earth frame (NED), m.
    pub position: Vector3<f64>,
    /// Body → earth attitude.
    pub attitude: UnitQuaternion<f64>,
    /// Joint angles q, rad (n).
    pub q: DVector<f64>,
    /// ζ = [ν_free (body frame), q̇] (ndof), m/s, rad/s.
    pub zeta: DVector<f64>,
}

impl State {
    /// The rest state at the origin, level, with q = 0.
    pub fn zeros(model: &Model) -> Self {
        Self {
            position: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            q: DVector::zeros(model.njoints()),
            zeta: DVector::zeros(model.ndof()),
        }
    }

    /// From η = [x, y, z, φ, θ, ψ] (m, rad; earth frame, ZYX Euler).
    pub fn from_eta(eta: &[f64; 6], q: &[f64], zeta: &[f64]) -> Self {
        Self {
            position: Vector3::new(eta[0], eta[1], eta[2]),
            attitude: UnitQuaternion::from_euler_angles(eta[3], eta[4], eta[5]),
            q: DVector::from_column_slice(q),
            zeta: DVector::from_column_slice(zeta),
        }
    }

    /// η = [x, y, z, φ, θ, ψ] (m, rad), ZYX Euler angles (θ ∈ [−π/2, π/2]).
    pub fn eta(&self) -> [f64; 6] {
        let (r, p, y) = self.attitude.euler_angles();
        [self.position.x, self.position.y, self.position.z, r, p, y]
    }

    /// η as `model` reports it: ZYX Euler angles, except when pitch is the only free
    /// rotation (the paper's planar model), where θ = atan2(R₀₂, R₀₀) ∈ (−π, π] and
    /// φ = ψ = 0 (ZYX would fold a pitch past ±90° into roll = yaw = π).
    pub fn eta_for(&self, model: &Model) -> [f64; 6] {
        let f = &model.free_vehicle;
        if f.contains(&4) && !f.contains(&3) && !f.contains(&5) {
            let r = self.attitude.to_rotation_matrix();
            let m = r.matrix();
            let p = self.position;
            [p.x, p.y, p.z, 0.0, m[(0, 2)].atan2(m[(0, 0)]), 0.0]
        } else {
            self.eta()
        }
    }

    /// Copy `other` into `self` without allocating (same model sizes).
    pub fn copy_from(&mut self, other: &State) {
        self.position = other.position;
        self.attitude = other.attitude;
        self.q.copy_from(&other.q);
        self.zeta.copy_from(&other.zeta);
    }

    pub fn is_finite(&self) -> bool {
        self.position.iter().all(|x| x.is_finite())
            && self.attitude.coords.iter().all(|x| x.is_finite())
            && self.q.iter().all(|x| x.is_finite())
            && self.zeta.iter().all(|x| x.is_finite())
    }
}

/// Fixed-step integration scheme.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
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

#[derive(Clone, Debug)]
struct Deriv {
    pos: Vector3<f64>,
    att: Vector4<f64>,
    q: DVector<f64>,
    zeta: DVector<f64>,
}

impl Deriv {
    fn new(model: &Model) -> Self {
        Self {
            pos: Vector3::zeros(),
            att: Vector4::zeros(),
            q: DVector::zeros(model.njoints()),
            zeta: DVector::zeros(model.ndof()),
        }
    }
}

/// Integrator workspace for one model: stepping allocates nothing.
#[derive(Clone, Debug)]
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

    /// Time derivative of `s` under constant generalised force `tau` into `k[idx]`.
    fn derivative(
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
        let h = dt / substeps.max(1) as f64;
        for _ in 0..substeps.max(1) {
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
