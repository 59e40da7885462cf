//! The simulation state of one UVMS: vehicle position and attitude (a unit quaternion: no
//! Euler-angle singularity), joint angles and the generalised velocity ζ = [ν_free, q̇];
//! η = [x, y, z, φ, θ, ψ] (ZYX Euler angles, Fossen) is derived from it for the API.

use crate::model::Model;
use nalgebra::{DVector, UnitQuaternion, Vector3};

/// Position, attitude, joint angles and generalised velocity of one UVMS.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug, PartialEq)]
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
