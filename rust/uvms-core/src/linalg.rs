//! Small dense symmetric positive definite solves on fixed-size matrices: LDLᵀ without
//! square roots, for the controller's hot path (several 3x3 to 12x12 factorisations per
//! resolution). nalgebra's `Cholesky` takes a square root per pivot, and its `UDU` has
//! neither a solve nor a definiteness check, hence this one (about 40 lines).

use nalgebra::SMatrix;

/// A = L D Lᵀ of a symmetric positive definite M x M matrix (unit lower L, D > 0).
#[derive(Clone, Copy, Debug)]
pub struct Ldlt<const M: usize> {
    /// L below the diagonal (the diagonal is unused).
    l: SMatrix<f64, M, M>,
    /// 1 / D.
    inv_d: [f64; M],
}

impl<const M: usize> Ldlt<M> {
    /// The factorisation of the symmetric `a` (its lower triangle is read); `None` unless
    /// every pivot is positive (NaN included), i.e. unless `a` is positive definite.
    #[inline]
    pub fn new(a: &SMatrix<f64, M, M>) -> Option<Self> {
        let mut l = *a;
        let mut d = [0.0; M];
        let mut inv_d = [0.0; M];
        let mut w = [0.0; M];
        for j in 0..M {
            let mut dj = a[(j, j)];
            for k in 0..j {
                w[k] = l[(j, k)] * d[k];
                dj -= l[(j, k)] * w[k];
            }
            if dj.is_nan() || dj <= 0.0 {
                return None;
            }
            d[j] = dj;
            inv_d[j] = 1.0 / dj;
            for i in j + 1..M {
                let mut v = a[(i, j)];
                for k in 0..j {
                    v -= l[(i, k)] * w[k];
                }
                l[(i, j)] = v * inv_d[j];
            }
        }
        Some(Self { l, inv_d })
    }

    /// Whether the symmetric `a` is positive definite.
    #[inline]
    pub fn is_positive_definite(a: &SMatrix<f64, M, M>) -> bool {
        Self::new(a).is_some()
    }

    /// trace(A⁻¹) = Σ_j ‖column j of L⁻¹ᵀ … ‖: Σ_i Σ_j (L⁻¹)_ji² / D_j. An upper bound of
    /// 1/λ_min(A), so trace(A⁻¹) < 1/c proves λ_min(A) > c.
    #[inline]
    pub fn inverse_trace(&self) -> f64 {
        let mut sum = 0.0;
        // Column i of L⁻¹ by forward substitution on e_i.
        for i in 0..M {
            let mut col = [0.0; M];
            col[i] = 1.0;
            sum += self.inv_d[i];
            for j in i + 1..M {
                let v: f64 = -(i..j).map(|k| self.l[(j, k)] * col[k]).sum::<f64>();
                col[j] = v;
                sum += v * v * self.inv_d[j];
            }
        }
        sum
    }

    /// Solve A X = B in place (B: M x K).
    #[inline]
    pub fn solve_mut<const K: usize>(&self, b: &mut SMatrix<f64, M, K>) {
        let l = &self.l;
        for c in 0..K {
            for i in 0..M {
                let mut v = b[(i, c)];
                for k in 0..i {
                    v -= l[(i, k)] * b[(k, c)];
                }
                b[(i, c)] = v;
            }
            for i in 0..M {
                b[(i, c)] *= self.inv_d[i];
            }
            for i in (0..M).rev() {
                let mut v = b[(i, c)];
                for k in i + 1..M {
                    v -= l[(k, i)] * b[(k, c)];
                }
                b[(i, c)] = v;
            }
        }
    }

    /// A⁻¹.
    #[inline]
    pub fn inverse(&self) -> SMatrix<f64, M, M> {
        let mut x = SMatrix::<f64, M, M>::identity();
        self.solve_mut(&mut x);
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Matrix6, SMatrix};

    #[test]
    fn solves_and_inverts_like_cholesky_and_rejects_indefinite_matrices() {
        let b = SMatrix::<f64, 6, 6>::from_fn(|i, j| ((i * 7 + j * 3) % 5) as f64 - 2.0);
        let a: Matrix6<f64> = b * b.transpose() + Matrix6::identity() * 0.5;
        let f = Ldlt::new(&a).unwrap();
        let inv = f.inverse();
        assert!((a * inv - Matrix6::identity()).norm() < 1e-12);
        let reference = a.cholesky().unwrap().inverse();
        assert!((inv - reference).norm() < 1e-12 * reference.norm());
        let mut rhs = SMatrix::<f64, 6, 2>::from_fn(|i, j| (i + 2 * j) as f64);
        let want = a.cholesky().unwrap().solve(&rhs);
        f.solve_mut(&mut rhs);
        assert!((rhs - want).norm() < 1e-12 * want.norm());
        // Indefinite, semidefinite and NaN matrices fail, as Cholesky does.
        let indefinite = Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert!(!Ldlt::is_positive_definite(&indefinite));
        assert!(indefinite.cholesky().is_none());
        let singular = Matrix3::new(1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert!(!Ldlt::is_positive_definite(&singular));
        assert!(!Ldlt::is_positive_definite(
            &(Matrix3::identity() * f64::NAN)
        ));
        assert!(Ldlt::is_positive_definite(&Matrix3::identity()));
        // trace(A⁻¹) bounds 1/λ_min from above.
        assert!((f.inverse_trace() - reference.trace()).abs() < 1e-12 * reference.trace());
        let lambda_min = a.symmetric_eigenvalues().min();
        assert!(f.inverse_trace() >= 1.0 / lambda_min);
    }
}
