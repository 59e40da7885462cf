//! Per-thread scratch for dynamics and kinematics ([`Data`]), allocated once per model so
//! that no evaluation on the stepping path allocates (Pinocchio's Model/Data split).

use crate::dynamics::planar::PlanarData;
use crate::model::Model;
use crate::spatial::Pose;
use nalgebra::{DMatrix, DVector, Matrix6, Vector6};

/// Scratch buffers sized for one model. Not shared between threads.
#[derive(serde::Serialize, serde::Deserialize, Clone, Debug)]
pub struct Data {
    /// Body `i ≥ 1` in its parent's frame at the current q (index 0 unused).
    pub local: Vec<Pose>,
    /// Body frames in the earth frame (index 0: the vehicle).
    pub world: Vec<Pose>,
    /// Body twists, spatial accelerations and net wrenches (body frames).
    pub vel: Vec<Vector6<f64>>,
    pub acc: Vec<Vector6<f64>>,
    pub force: Vec<Vector6<f64>>,
    /// Composite inertias (CRBA).
    pub composite: Vec<Matrix6<f64>>,
    /// Full mass matrix over [ν (6), q̇ (n)] (filled by the spatial CRBA only).
    pub mass_full: DMatrix<f64>,
    /// Reduced mass matrix over ζ = [ν_free, q̇] (ndof x ndof).
    pub mass: DMatrix<f64>,
    /// Reduced bias forces h(η, q, ζ) = C ζ + D ζ + G (ndof).
    pub bias: DVector<f64>,
    /// Full generalised force from RNEA (6 + n).
    pub tau_full: DVector<f64>,
    /// Full velocity and acceleration (6 + n), scratch for expanding reduced vectors.
    pub zeta_full: DVector<f64>,
    pub zeta_dot_full: DVector<f64>,
    /// Cholesky workspace and right-hand side / solution (ndof).
    pub chol: DMatrix<f64>,
    pub rhs: DVector<f64>,
    /// Scratch of the in-plane algorithms ([`crate::dynamics::planar`]).
    pub(crate) planar: PlanarData,
}

impl Data {
    pub fn new(model: &Model) -> Self {
        let nb = model.bodies.len();
        let nfull = 6 + model.njoints();
        let n = model.ndof();
        Self {
            local: vec![Pose::identity(); nb],
            world: vec![Pose::identity(); nb],
            vel: vec![Vector6::zeros(); nb],
            acc: vec![Vector6::zeros(); nb],
            force: vec![Vector6::zeros(); nb],
            composite: vec![Matrix6::zeros(); nb],
            mass_full: DMatrix::zeros(nfull, nfull),
            mass: DMatrix::zeros(n, n),
            bias: DVector::zeros(n),
            tau_full: DVector::zeros(nfull),
            zeta_full: DVector::zeros(nfull),
            zeta_dot_full: DVector::zeros(nfull),
            chol: DMatrix::zeros(n, n),
            rhs: DVector::zeros(n),
            planar: PlanarData::new(nb),
        }
    }

    /// Every buffer back to its value from [`Self::new`] (the sizes kept): scratch holds
    /// nothing a computation reads before writing, so this only makes a saved copy
    /// independent of what ran before (allocates the planar scratch anew).
    pub fn clear(&mut self) {
        self.local.fill(Pose::identity());
        self.world.fill(Pose::identity());
        for v in [&mut self.vel, &mut self.acc, &mut self.force] {
            v.fill(Vector6::zeros());
        }
        self.composite.fill(Matrix6::zeros());
        for m in [&mut self.mass_full, &mut self.mass, &mut self.chol] {
            m.fill(0.0);
        }
        for v in [
            &mut self.bias,
            &mut self.tau_full,
            &mut self.zeta_full,
            &mut self.zeta_dot_full,
            &mut self.rhs,
        ] {
            v.fill(0.0);
        }
        self.planar = PlanarData::new(self.local.len());
    }
}
