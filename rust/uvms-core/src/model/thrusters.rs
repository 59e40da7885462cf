//! Thrusters: the configuration matrix T (τ_v = T F, paper Eq. 15), the allocation
//! F = T⁺ τ_v (Eq. 35, Moore–Penrose pseudo-inverse on the free vehicle DOFs), a
//! saturation that scales all thrusts by one factor so that the produced wrench keeps the
//! commanded direction, and the actuator-disk power model used wherever energy is reported.

use crate::error::ModelError;
use crate::model::allocation::{self, Allocation};
use nalgebra::{DMatrix, Vector3};

/// One fixed thruster.
#[derive(Clone, Debug, PartialEq)]
pub struct Thruster {
    pub name: String,
    /// Body-frame position, m.
    pub position: Vector3<f64>,
    /// Unit body-frame direction of positive thrust.
    pub direction: Vector3<f64>,
    /// Forward limit (> 0) and reverse limit (≤ 0), N.
    pub max_thrust: f64,
    pub min_thrust: f64,
    /// Propeller disk area A, m².
    pub disk_area: f64,
}

/// All thrusters with the matrices derived from them.
#[derive(Clone, Debug, PartialEq)]
pub struct Thrusters {
    pub list: Vec<Thruster>,
    /// T, 6 x k: column j is the body-frame wrench [d_j; r_j × d_j] of unit thrust j.
    pub(crate) config: DMatrix<f64>,
    /// T⁺ on the free vehicle rows: k x nfree. F = T⁺ τ_free.
    pub(crate) allocation: DMatrix<f64>,
    /// T restricted to the free rows: nfree x k.
    pub(crate) config_free: DMatrix<f64>,
}

impl Thrusters {
    /// T (6 x k, body frame at the centre of buoyancy): column j is the wrench
    /// [d_j; r_j × d_j] of unit thrust j. Derived from the thruster list.
    pub fn config(&self) -> &DMatrix<f64> {
        &self.config
    }

    /// T⁺ on the free vehicle rows (k x nfree): F = T⁺ τ_free. Derived.
    pub fn allocation(&self) -> &DMatrix<f64> {
        &self.allocation
    }

    /// T restricted to the free rows (nfree x k). Derived.
    pub fn config_free(&self) -> &DMatrix<f64> {
        &self.config_free
    }

    /// Build T and its pseudo-inverse. With thrusters present, the free rows of T must have
    /// full row rank (every free DOF actuated), or allocation would silently drop a DOF.
    pub fn new(list: Vec<Thruster>, free: &[usize]) -> Result<Self, ModelError> {
        let k = list.len();
        let mut config = DMatrix::zeros(6, k);
        for (j, t) in list.iter().enumerate() {
            let m = t.position.cross(&t.direction);
            for i in 0..3 {
                config[(i, j)] = t.direction[i];
                config[(i + 3, j)] = m[i];
            }
        }
        let config_free = DMatrix::from_fn(free.len(), k, |i, j| config[(free[i], j)]);
        let allocation = if k == 0 || free.is_empty() {
            DMatrix::zeros(0, free.len())
        } else {
            let svd = config_free.clone().svd(true, true);
            let smax = svd.singular_values.max();
            let rank = svd.rank(1e-9 * smax.max(1e-300));
            if rank < free.len() {
                return Err(ModelError::new(
                    "thrusters",
                    format!(
                        "the thrusters actuate only {rank} of the {} free vehicle DOFs",
                        free.len()
                    ),
                ));
            }
            svd.pseudo_inverse(1e-12 * smax)
                .map_err(|e| ModelError::new("thrusters", e.to_string()))?
        };
        Ok(Self {
            list,
            config,
            allocation,
            config_free,
        })
    }

    pub fn len(&self) -> usize {
        self.list.len()
    }

    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// F = T⁺ τ_free (N), unsaturated. `tau_free`: free-DOF body wrench; `out`: k thrusts.
    pub fn allocate(&self, tau_free: &[f64], out: &mut [f64]) {
        for (j, o) in out.iter_mut().enumerate() {
            *o = (0..tau_free.len())
                .map(|i| self.allocation[(j, i)] * tau_free[i])
                .sum();
        }
    }

    /// Thrusts `out` (k, N) for the free-DOF body wrench `tau_free` (nf; N, N·m) by
    /// `method` ([`crate::model::allocation`]), within every thruster's limits. Returns the
    /// fraction of the wrench produced: the one scale factor for [`Allocation::Scaled`];
    /// 1 − ‖T F − τ‖ / ‖τ‖ for [`Allocation::Bounded`] (1 when it is produced exactly).
    /// With more than [`allocation::MAX_THRUSTERS`] thrusters `Bounded` scales.
    pub fn allocate_within_limits(
        &self,
        method: Allocation,
        tau_free: &[f64],
        out: &mut [f64],
    ) -> f64 {
        self.allocate(tau_free, out);
        let k = self.list.len();
        if method == Allocation::Scaled || k > allocation::MAX_THRUSTERS {
            return self.saturate(out);
        }
        if self
            .list
            .iter()
            .zip(out.iter())
            .all(|(t, f)| *f <= t.max_thrust && *f >= t.min_thrust)
        {
            return 1.0;
        }
        self.bounded(tau_free, out)
    }

    /// [`Allocation::Bounded`] where T⁺ τ leaves a limit: the bounded least-squares thrusts
    /// in `out`, and the fraction of the wrench produced. (Out of line, as the rare case, so
    /// that the common path's code stays small; its effect was not measured on its own.)
    #[cold]
    #[inline(never)]
    fn bounded(&self, tau_free: &[f64], out: &mut [f64]) -> f64 {
        let k = self.list.len();
        let mut lower = [0.0; allocation::MAX_THRUSTERS];
        let mut upper = [0.0; allocation::MAX_THRUSTERS];
        for (j, t) in self.list.iter().enumerate() {
            lower[j] = t.min_thrust;
            upper[j] = t.max_thrust;
        }
        allocation::bounded_least_squares(
            &self.config_free,
            &lower[..k],
            &upper[..k],
            tau_free,
            out,
        );
        let mut produced = [0.0; 6];
        self.wrench(out, &mut produced[..tau_free.len()]);
        let (mut err, mut norm) = (0.0, 0.0);
        for (p, &tau) in produced.iter().zip(tau_free) {
            err += (p - tau) * (p - tau);
            norm += tau * tau;
        }
        if !(norm.is_finite() && err.is_finite()) {
            0.0 // a non-finite wrench: nothing of it is produced (the caller flags it)
        } else if norm > 0.0 {
            (1.0 - (err / norm).sqrt()).max(0.0)
        } else {
            1.0
        }
    }

    /// Scale all thrusts by the one factor s ∈ (0, 1] that brings every thrust within its
    /// limits: the wrench T F keeps its direction. Returns s.
    pub fn saturate(&self, thrust: &mut [f64]) -> f64 {
        let mut s: f64 = 1.0;
        for (t, f) in self.list.iter().zip(thrust.iter()) {
            if *f > t.max_thrust {
                s = s.min(t.max_thrust / f);
            } else if *f < t.min_thrust {
                s = s.min(t.min_thrust / f);
            }
        }
        if s < 1.0 {
            thrust.iter_mut().for_each(|f| *f *= s);
        }
        s
    }

    /// τ_free = T_free F: the free-DOF body wrench that thrusts `thrust` produce.
    pub fn wrench(&self, thrust: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = thrust
                .iter()
                .enumerate()
                .map(|(j, f)| self.config_free[(i, j)] * f)
                .sum();
        }
    }

    /// Ideal (actuator-disk, momentum theory) shaft power of each thruster at rest in the
    /// water, summed: Σ |T_j|^{3/2} / √(2 ρ A_j), W. The one energy model for thrusters.
    pub fn ideal_power(&self, thrust: &[f64], rho: f64) -> f64 {
        // |T|^{3/2} as |T| √|T| (one square root instead of a power).
        let p: f64 = self
            .list
            .iter()
            .zip(thrust.iter())
            .map(|(t, f)| {
                let a = f.abs();
                a * a.sqrt() / (2.0 * t.disk_area).sqrt()
            })
            .sum();
        p / rho.sqrt()
    }
}
