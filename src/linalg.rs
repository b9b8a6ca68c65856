//! An SVD that is accurate to round-off: one-sided (Hestenes) Jacobi.
//!
//! nalgebra 0.33's Golub–Kahan SVD occasionally returns factors that do not reconstruct the
//! matrix: on a 3n×6 interaction matrix with two nearly equal singular values (8.5268 and
//! 8.5255) CI found `‖U Σ Vᵀ − L‖ / ‖L‖ = 3.2·10⁻⁵`, and the pseudo-inverse built on it missed the
//! normal equations by 1.1·10⁻³ (nalgebra issues #1172, #983). The reference law and the
//! Kabsch rigid fit cannot rest on that, so both use this decomposition instead.
//!
//! One-sided Jacobi rotates pairs of columns of `A` until they are mutually orthogonal
//! (`A V = U Σ`); its relative accuracy is that of the data, close singular values included
//! (Demmel & Veselić 1992). For the small column counts here (3 or 6) a sweep costs `O(m n²)`
//! and it converges in a handful of sweeps.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum SvdError {
    #[error(
        "SVD of a {rows}×{cols} matrix: needs at least as many rows as columns, and one column"
    )]
    Shape { rows: usize, cols: usize },
    #[error("SVD input has a non-finite entry")]
    NonFinite,
    #[error("Jacobi SVD did not converge in {0} sweeps")]
    NoConvergence(usize),
}

/// `A = U diag(σ) Vᵀ` with `U` m×n with orthonormal columns, `σ` sorted in decreasing order,
/// `V` n×n orthogonal. Columns of `U` for zero singular values complete an orthonormal set.
#[derive(Debug, Clone)]
pub struct Svd {
    pub u: DMatrix<f64>,
    pub singular_values: DVector<f64>,
    pub v: DMatrix<f64>,
}

/// Sweeps before giving up; convergence is quadratic, so real inputs stop after 5–10.
const MAX_SWEEPS: usize = 60;

/// One-sided Jacobi SVD of an m×n matrix with m ≥ n ≥ 1.
pub fn svd(a: &DMatrix<f64>) -> Result<Svd, SvdError> {
    let (m, n) = a.shape();
    if n == 0 || m < n {
        return Err(SvdError::Shape { rows: m, cols: n });
    }
    if !a.iter().all(|x| x.is_finite()) {
        return Err(SvdError::NonFinite);
    }
    let mut w = a.clone();
    let mut v = DMatrix::<f64>::identity(n, n);
    let mut converged = false;
    for _ in 0..MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..n {
            for q in p + 1..n {
                let (alpha, beta, gamma) = {
                    let cp = w.column(p);
                    let cq = w.column(q);
                    (cp.norm_squared(), cq.norm_squared(), cp.dot(&cq))
                };
                if gamma == 0.0 || gamma.abs() <= f64::EPSILON * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                // Rotation that zeroes the (p, q) entry of WᵀW (Rutishauser's stable form).
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = c * t;
                rotate(&mut w, p, q, c, s);
                rotate(&mut v, p, q, c, s);
            }
        }
        if !rotated {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(SvdError::NoConvergence(MAX_SWEEPS));
    }
    // σ_j = ‖w_j‖, sorted in decreasing order with V's columns.
    let norms: Vec<f64> = (0..n).map(|j| w.column(j).norm()).collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| norms[j].total_cmp(&norms[i]));
    let smax = norms[order[0]];
    let mut u = DMatrix::<f64>::zeros(m, n);
    let mut vs = DMatrix::<f64>::zeros(n, n);
    let mut sv = DVector::<f64>::zeros(n);
    let mut missing = Vec::new();
    for (k, &j) in order.iter().enumerate() {
        sv[k] = norms[j];
        vs.set_column(k, &v.column(j));
        // A column at round-off level carries no direction: complete U below instead.
        if norms[j] > smax * f64::EPSILON * m as f64 && norms[j] > 0.0 {
            u.set_column(k, &(w.column(j) / norms[j]));
        } else {
            missing.push(k);
        }
    }
    complete_orthonormal(&mut u, &missing);
    Ok(Svd {
        u,
        singular_values: sv,
        v: vs,
    })
}

fn rotate(x: &mut DMatrix<f64>, p: usize, q: usize, c: f64, s: f64) {
    for i in 0..x.nrows() {
        let xp = x[(i, p)];
        let xq = x[(i, q)];
        x[(i, p)] = c * xp - s * xq;
        x[(i, q)] = s * xp + c * xq;
    }
}

/// Fill the listed columns of `u` with unit vectors orthogonal to all the others (modified
/// Gram–Schmidt on the standard basis vector that keeps most of its length).
fn complete_orthonormal(u: &mut DMatrix<f64>, missing: &[usize]) {
    let (m, n) = u.shape();
    let mut filled: Vec<bool> = (0..n).map(|k| !missing.contains(&k)).collect();
    for &k in missing {
        let mut best: Option<DVector<f64>> = None;
        let mut best_norm = 0.0;
        for e in 0..m {
            let mut x = DVector::<f64>::zeros(m);
            x[e] = 1.0;
            for _ in 0..2 {
                for j in (0..n).filter(|&j| filled[j]) {
                    let d = u.column(j).dot(&x);
                    x -= u.column(j) * d;
                }
            }
            let nx = x.norm();
            if nx > best_norm {
                best_norm = nx;
                best = Some(x);
            }
        }
        // m ≥ n guarantees a standard basis vector with at least 1/√m of its length left.
        let x = best.expect("m ≥ n leaves room for another orthonormal column");
        u.set_column(k, &(x / best_norm));
        filled[k] = true;
    }
}

impl Svd {
    /// Numerical rank: singular values above `rel_tol · σ_max`.
    pub fn rank(&self, rel_tol: f64) -> usize {
        let smax = self.singular_values[0];
        self.singular_values
            .iter()
            .filter(|s| **s > rel_tol * smax)
            .count()
    }

    /// `A⁺ b = V Σ⁺ Uᵀ b`, with singular values at or below `rel_tol · σ_max` treated as zero.
    pub fn solve_pinv(&self, b: &DVector<f64>, rel_tol: f64) -> DVector<f64> {
        let smax = self.singular_values[0];
        let utb = self.u.transpose() * b;
        let mut y = DVector::<f64>::zeros(self.v.ncols());
        for k in 0..y.len() {
            let s = self.singular_values[k];
            if s > rel_tol * smax {
                y[k] = utb[k] / s;
            }
        }
        &self.v * y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn check(a: &DMatrix<f64>, tol: f64) -> Svd {
        let d = svd(a).unwrap();
        let n = a.ncols();
        let rec = &d.u * DMatrix::from_diagonal(&d.singular_values) * d.v.transpose();
        assert!(
            (rec - a).norm() <= tol * a.norm().max(1.0),
            "reconstruction"
        );
        let i = DMatrix::<f64>::identity(n, n);
        assert!((d.u.transpose() * &d.u - &i).norm() < 1e-12, "UᵀU = I");
        assert!((d.v.transpose() * &d.v - &i).norm() < 1e-12, "VᵀV = I");
        for k in 1..n {
            assert!(d.singular_values[k - 1] >= d.singular_values[k]);
        }
        d
    }

    #[test]
    fn hand_derived_cases() {
        // diag(3, 2) padded with a zero row: σ = (3, 2).
        let a = DMatrix::from_row_slice(3, 2, &[0.0, 2.0, 3.0, 0.0, 0.0, 0.0]);
        let d = check(&a, 1e-15);
        assert_eq!(d.singular_values.as_slice(), &[3.0, 2.0]);
        // [[1, 1], [1, 1]]: σ = (2, 0), U completed to an orthonormal pair.
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 1.0, 1.0]);
        let d = check(&a, 1e-15);
        assert!((d.singular_values[0] - 2.0).abs() < 1e-15);
        assert!(d.singular_values[1].abs() < 1e-15);
        // Zero matrix: σ = 0, U and V still orthonormal.
        check(&DMatrix::zeros(4, 3), 0.0);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(matches!(
            svd(&DMatrix::zeros(2, 3)),
            Err(SvdError::Shape { .. })
        ));
        let mut a = DMatrix::<f64>::identity(3, 3);
        a[(1, 1)] = f64::NAN;
        assert_eq!(svd(&a).unwrap_err(), SvdError::NonFinite);
    }

    #[test]
    fn close_singular_values_are_resolved() {
        // U diag(8.5268, 8.5255, 1) Vᵀ with random orthogonal factors: the case that defeats
        // nalgebra 0.33's SVD keeps full accuracy here.
        let q1 = DMatrix::from_fn(9, 9, |i, j| ((i * 7 + j * 3) as f64).sin())
            .qr()
            .q();
        let q2 = DMatrix::from_fn(3, 3, |i, j| ((i * 5 + j * 2 + 1) as f64).cos())
            .qr()
            .q();
        let s = DMatrix::from_row_slice(3, 3, &[8.5268, 0.0, 0.0, 0.0, 8.5255, 0.0, 0.0, 0.0, 1.0]);
        let a = q1.columns(0, 3) * s * q2.transpose();
        let d = check(&a, 1e-14);
        for (got, want) in d.singular_values.iter().zip([8.5268, 8.5255, 1.0]) {
            assert!((got - want).abs() < 1e-13, "{got} vs {want}");
        }
    }

    proptest! {
        #[test]
        fn reconstructs_random_matrices(m in 1usize..20, extra in 0usize..10,
                                        vals in proptest::collection::vec(-10.0..10.0f64, 300)) {
            let n = m.min(6);
            let rows = n + extra;
            let a = DMatrix::from_fn(rows, n, |i, j| vals[i * n + j]);
            check(&a, 1e-13);
            // Least squares: Aᵀ(A x − b) = 0 for x = A⁺ b on full-rank A.
            let b = DVector::from_fn(rows, |i, _| vals[299 - i]);
            let d = svd(&a).unwrap();
            if d.rank(1e-10) == n {
                let x = d.solve_pinv(&b, 1e-12);
                let r = a.transpose() * (&a * &x - &b);
                prop_assert!(r.norm() <= 1e-10 * (1.0 + a.norm() * a.norm() * b.norm()));
            }
        }
    }
}
