//! Small dense symmetric positive definite solves on fixed-size matrices: LDLᵀ without
//! square roots, for the controller's hot path (several 3x3 to 12x12 factorisations per
//! resolution). nalgebra's `Cholesky` takes a square root per pivot, and its `UDU` has
//! neither a solve nor a definiteness check, hence this one (about 40 lines).

use crate::lanes::Arith;
use nalgebra::SMatrix;

/// The cofactors [c₀₀, c₀₁, c₀₂, c₁₁, c₁₂, c₂₂] and the determinant of the symmetric 3 x 3
/// matrix with lower triangle [a₀₀, a₁₀, a₂₀, a₁₁, a₂₁, a₂₂] (for `f64` and the lanes).
#[inline(always)]
pub(crate) fn cofactors3<T: Arith>(lower: [T; 6]) -> ([T; 6], T) {
    let [a00, a01, a02, a11, a12, a22] = lower;
    let c00 = a11 * a22 - a12 * a12;
    let c01 = a02 * a12 - a01 * a22;
    let c02 = a01 * a12 - a02 * a11;
    let c11 = a00 * a22 - a02 * a02;
    let c12 = a01 * a02 - a00 * a12;
    let c22 = a00 * a11 - a01 * a01;
    let det = a00 * c00 + a01 * c01 + a02 * c02;
    ([c00, c01, c02, c11, c12, c22], det)
}

/// A = L D Lᵀ of a symmetric positive definite M x M matrix (unit lower L, D > 0).
#[derive(Clone, Copy, Debug)]
pub struct Ldlt<const M: usize> {
    /// L below the diagonal (the diagonal is unused).
    l: SMatrix<f64, M, M>,
    /// 1 / D.
    inv_d: [f64; M],
}

// The loops below run over the full range 0..M with `if k < j` guards instead of over the
// triangle (0..j): the compiler then unrolls them into straight-line code (for M = 6 the
// factorisation is about 360 instructions without a branch, against about 600 executed
// in loops), and the pivot test is accumulated instead of returning early. Each entry
// gets the same operations in the same order as in the triangular loops, so the results
// are the same bit for bit (the lanes' copy in `control::fixed::lanes::smc` keeps the
// triangular form). Indexed, as the triangular loops are.
#[allow(clippy::needless_range_loop)]
impl<const M: usize> Ldlt<M> {
    /// The factorisation of the symmetric `a` (its lower triangle is read); `None` unless
    /// every pivot is positive (NaN included), i.e. unless `a` is positive definite.
    #[inline]
    pub fn new(a: &SMatrix<f64, M, M>) -> Option<Self> {
        let mut l = *a;
        let mut d = [0.0; M];
        let mut inv_d = [0.0; M];
        let mut w = [0.0; M];
        // (`dj > 0.0` is false for NaN.)
        let mut positive = true;
        for j in 0..M {
            let mut dj = a[(j, j)];
            for k in 0..M {
                if k < j {
                    w[k] = l[(j, k)] * d[k];
                    dj -= l[(j, k)] * w[k];
                }
            }
            positive &= dj > 0.0;
            d[j] = dj;
            inv_d[j] = 1.0 / dj;
            for i in 0..M {
                if i > j {
                    let mut v = a[(i, j)];
                    for k in 0..M {
                        if k < j {
                            v -= l[(i, k)] * w[k];
                        }
                    }
                    l[(i, j)] = v * inv_d[j];
                }
            }
        }
        positive.then_some(Self { l, inv_d })
    }

    /// Whether the symmetric `a` is positive definite.
    #[inline]
    pub fn is_positive_definite(a: &SMatrix<f64, M, M>) -> bool {
        Self::new(a).is_some()
    }

    /// trace(A⁻¹) = Σ_i Σ_j (L⁻¹)_ji² / D_j. An upper bound of 1/λ_min(A), so
    /// trace(A⁻¹) < 1/c proves λ_min(A) > c.
    #[inline]
    pub fn inverse_trace(&self) -> f64 {
        let mut sum = 0.0;
        // Column i of L⁻¹ by forward substitution on e_i (rows i..M; the rows above are 0).
        for i in 0..M {
            let mut col = [0.0; M];
            col[i] = 1.0;
            sum += self.inv_d[i];
            for j in 0..M {
                if j > i {
                    let mut s = 0.0;
                    for k in 0..M {
                        if k >= i && k < j {
                            s += self.l[(j, k)] * col[k];
                        }
                    }
                    col[j] = -s;
                    sum += col[j] * col[j] * self.inv_d[j];
                }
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
                for k in 0..M {
                    if k < i {
                        v -= l[(i, k)] * b[(k, c)];
                    }
                }
                b[(i, c)] = v;
            }
            for i in 0..M {
                b[(i, c)] *= self.inv_d[i];
            }
            for i in (0..M).rev() {
                let mut v = b[(i, c)];
                for k in 0..M {
                    if k > i {
                        v -= l[(k, i)] * b[(k, c)];
                    }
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

    /// The diagonal of A⁻¹, as [`Self::inverse`] gives it bit for bit (for finite
    /// factors). Entry i of the solve on e_i needs only rows i..M: above row i the forward
    /// substitution gives +0 (from +0, subtracting ±0 stays +0), so row r > i starts at
    /// +0 − L_ri·1 as there, and the back substitution of row i reads only rows below it.
    #[inline]
    pub fn inverse_diagonal(&self) -> [f64; M] {
        let l = &self.l;
        std::array::from_fn(|i| {
            let mut b = [0.0; M];
            for r in 0..M {
                if r >= i {
                    let mut v = if r == i { 1.0 } else { 0.0 };
                    for k in 0..M {
                        if k >= i && k < r {
                            v -= l[(r, k)] * b[k];
                        }
                    }
                    b[r] = v;
                }
            }
            for r in 0..M {
                b[r] *= self.inv_d[r];
            }
            for r in (0..M).rev() {
                if r >= i {
                    let mut v = b[r];
                    for k in 0..M {
                        if k > r {
                            v -= l[(k, r)] * b[k];
                        }
                    }
                    b[r] = v;
                }
            }
            b[i]
        })
    }
}

/// A symmetric positive definite M x M matrix prepared for solves: by its adjugate when
/// M = 3, else by [`Ldlt`]. The 3 x 3 form has one division and no chain of dependent
/// pivots (LDLᵀ has three, each waiting on the last), which is what the controller's
/// 3-row resolutions and 3 x 3 blocks wait on; it equals LDLᵀ to rounding for the
/// well-conditioned matrices they factor (tested below).
#[derive(Clone, Copy, Debug)]
pub enum SpdFactor<const M: usize> {
    Ldlt(Ldlt<M>),
    /// The adjugate of A (M = 3) and 1 / det A.
    Adjugate {
        adj: SMatrix<f64, M, M>,
        inv_det: f64,
    },
}

impl<const M: usize> SpdFactor<M> {
    /// The factorisation of the symmetric `a`; `None` unless `a` is positive definite
    /// (NaN included). For M = 3 by Sylvester's criterion: the leading principal minors
    /// a₀₀, a₀₀a₁₁ − a₀₁² and det A positive (LDLᵀ's pivots are their ratios).
    #[inline(always)]
    pub fn new(a: &SMatrix<f64, M, M>) -> Option<Self> {
        if M != 3 {
            return Ldlt::new(a).map(Self::Ldlt);
        }
        let lower = [
            a[(0, 0)],
            a[(1, 0)],
            a[(2, 0)],
            a[(1, 1)],
            a[(2, 1)],
            a[(2, 2)],
        ];
        let (cofactors, det) = cofactors3(lower);
        let (a00, c22) = (lower[0], cofactors[5]);
        let inv_det = 1.0 / det;
        // The determinant is a cube of the entries, so the form holds only while det,
        // 1/det and every cofactor are finite and normal (entries within about 1e±100);
        // outside that LDLᵀ decides and solves. Written so that NaN fails.
        if !(det.is_normal() && inv_det.is_normal() && cofactors.iter().all(|c| c.is_finite())) {
            return Ldlt::new(a).map(Self::Ldlt);
        }
        if !(a00 > 0.0 && c22 > 0.0 && det > 0.0) {
            return None;
        }
        let mut adj = SMatrix::<f64, M, M>::zeros();
        for ((i, j), v) in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
            .into_iter()
            .zip(cofactors)
        {
            adj[(i, j)] = v;
            adj[(j, i)] = v;
        }
        Some(Self::Adjugate { adj, inv_det })
    }

    /// Whether the symmetric `a` is positive definite.
    #[inline(always)]
    pub fn is_positive_definite(a: &SMatrix<f64, M, M>) -> bool {
        Self::new(a).is_some()
    }

    /// trace(A⁻¹) (see [`Ldlt::inverse_trace`]).
    #[inline(always)]
    pub fn inverse_trace(&self) -> f64 {
        match self {
            Self::Ldlt(f) => f.inverse_trace(),
            Self::Adjugate { adj, inv_det } => adj.trace() * inv_det,
        }
    }

    /// Solve A X = B in place (B: M x K).
    #[inline(always)]
    pub fn solve_mut<const K: usize>(&self, b: &mut SMatrix<f64, M, K>) {
        match self {
            Self::Ldlt(f) => f.solve_mut(b),
            Self::Adjugate { adj, inv_det } => *b = (adj * *b) * *inv_det,
        }
    }

    /// A⁻¹.
    #[inline(always)]
    pub fn inverse(&self) -> SMatrix<f64, M, M> {
        match self {
            Self::Ldlt(f) => f.inverse(),
            Self::Adjugate { adj, inv_det } => adj * *inv_det,
        }
    }

    /// The diagonal of A⁻¹, as [`Self::inverse`] gives it bit for bit (see
    /// [`Ldlt::inverse_diagonal`]).
    #[inline(always)]
    pub fn inverse_diagonal(&self) -> [f64; M] {
        match self {
            Self::Ldlt(f) => f.inverse_diagonal(),
            Self::Adjugate { adj, inv_det } => std::array::from_fn(|k| adj[(k, k)] * *inv_det),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Matrix6, SMatrix};

    /// Uniform numbers in [-1, 1) from a xorshift generator seeded with `seed`.
    fn uniform(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
    }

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

    #[test]
    fn the_3x3_adjugate_form_equals_ldlt_to_rounding_and_agrees_on_definiteness() {
        let mut next = uniform(0x9e37_79b9_7f4a_7c15);
        for case in 0..2000 {
            // J Jᵀ of a 3 x 6 J, the resolver's matrix, with condition numbers up to ~1e4.
            let j = SMatrix::<f64, 3, 6>::from_fn(|_, _| next());
            let mut a: Matrix3<f64> = j * j.transpose();
            if case % 2 == 1 {
                a[(2, 2)] += 1e-4;
                let u = a.symmetric_eigen();
                let l = u.eigenvalues.map(|e| e.max(1e-4 * u.eigenvalues.max()));
                a = u.eigenvectors * Matrix3::from_diagonal(&l) * u.eigenvectors.transpose();
                a = (a + a.transpose()) * 0.5;
            }
            let (fast, slow) = (SpdFactor::new(&a).unwrap(), Ldlt::new(&a).unwrap());
            let cond = {
                let e = a.symmetric_eigenvalues();
                e.max() / e.min()
            };
            let tol = 8.0 * f64::EPSILON * cond;
            let (fi, si) = (fast.inverse(), slow.inverse());
            assert!((fi - si).norm() <= tol * si.norm(), "case {case}: inverse");
            let (ft, st) = (fast.inverse_trace(), slow.inverse_trace());
            assert!((ft - st).abs() <= tol * st, "case {case}: inverse trace");
            let mut x = SMatrix::<f64, 3, 2>::from_fn(|_, _| next());
            let mut y = x;
            fast.solve_mut(&mut x);
            slow.solve_mut(&mut y);
            assert!((x - y).norm() <= tol * y.norm(), "case {case}: solve");
            // Definiteness of A − t I for t on both sides of λ_min, away from it by more
            // than rounding: both forms agree.
            let lmin = a.symmetric_eigenvalues().min();
            for t in [0.5, 0.999, 1.001, 2.0] {
                let shifted = a - Matrix3::identity() * (t * lmin);
                assert_eq!(
                    SpdFactor::is_positive_definite(&shifted),
                    Ldlt::is_positive_definite(&shifted),
                    "case {case}: shift {t}"
                );
                assert_eq!(SpdFactor::is_positive_definite(&shifted), t < 1.0);
            }
        }
        let indefinite = Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let singular = Matrix3::new(1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let negative = Matrix3::new(-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0);
        for bad in [
            indefinite,
            singular,
            negative,
            Matrix3::identity() * f64::NAN,
        ] {
            assert!(!SpdFactor::is_positive_definite(&bad));
        }
        // Out of the adjugate's range (det or 1/det not normal, or an infinite entry): LDLᵀ
        // decides, so tiny and huge scales are accepted and infinities refused as there.
        for (scale, ok) in [
            (1e-110, true),
            (1e110, true),
            (1e200, true),
            (f64::INFINITY, false),
        ] {
            let a = Matrix3::from_diagonal(&nalgebra::Vector3::new(scale, 2.0 * scale, scale));
            let f = SpdFactor::new(&a);
            assert_eq!(f.is_some(), ok, "scale {scale}");
            assert_eq!(Ldlt::is_positive_definite(&a), ok);
            if let Some(f) = f {
                let inv = f.inverse();
                assert!(inv.iter().all(|x| x.is_finite()));
                assert!((inv[(0, 0)] * scale - 1.0).abs() < 1e-15, "scale {scale}");
            }
        }
        // Other sizes are LDLᵀ itself.
        let a = Matrix6::<f64>::identity() * 2.0;
        assert!(matches!(SpdFactor::new(&a), Some(SpdFactor::Ldlt(_))));
    }

    /// `inverse_diagonal` is the diagonal of `inverse` bit for bit, for both factor forms
    /// and several sizes, on random SPD matrices from well to badly conditioned ones.
    #[test]
    fn the_inverse_diagonal_is_the_inverses_diagonal_bit_for_bit() {
        fn check<const M: usize>(next: &mut impl FnMut() -> f64, case: usize) -> usize {
            let j = SMatrix::<f64, M, 8>::from_fn(|_, _| next());
            let mut a: SMatrix<f64, M, M> = j * j.transpose();
            // Every third case nearly singular in one direction, every fifth scaled.
            if case % 3 == 1 {
                let v = SMatrix::<f64, M, 1>::from_fn(|_, _| next());
                a = a * 1e-6 + v * v.transpose();
            }
            if case % 5 == 2 {
                a *= 1e-3;
            }
            // For M = 3 `SpdFactor` is the adjugate form, and LDLᵀ is checked beside it; for
            // other sizes `SpdFactor` is LDLᵀ itself.
            let ldlt = if M == 3 {
                Ldlt::new(&a).map(SpdFactor::Ldlt)
            } else {
                None
            };
            let mut checked = 0;
            for f in [SpdFactor::new(&a), ldlt].into_iter().flatten() {
                let (diag, inv) = (f.inverse_diagonal(), f.inverse());
                for k in 0..M {
                    assert_eq!(
                        diag[k].to_bits(),
                        inv[(k, k)].to_bits(),
                        "case {case}, M {M}, k {k}"
                    );
                }
                checked += 1;
            }
            checked
        }
        let mut next = uniform(0x2545_f491_4f6c_dd1d);
        let mut forms = 0;
        for case in 0..500 {
            forms += check::<2>(&mut next, case);
            forms += check::<3>(&mut next, case);
            forms += check::<4>(&mut next, case);
            forms += check::<5>(&mut next, case);
            forms += check::<6>(&mut next, case);
            forms += check::<7>(&mut next, case);
        }
        // Every matrix factors (J Jᵀ of a full-rank J is positive definite), both ways for
        // M = 3: 500 x (5 + 2) factorisations.
        assert_eq!(forms, 500 * 7, "factorisations checked");
    }
}
