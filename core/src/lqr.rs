//! Infinite-horizon LQR gains from a model's linearization, for the terminal
//! controller.
//!
//! The continuous algebraic Riccati equation AᵀP + PA − PBR⁻¹BᵀP + Q = 0 is solved
//! with the matrix sign function of the Hamiltonian H = [[A, −BR⁻¹Bᵀ], [−Q, −Aᵀ]]
//! (Newton iteration with determinant scaling, as in Gardiner & Laub): the stable
//! invariant subspace of H is range [I; P], which sign(H) + I annihilates. It is
//! offline code and may allocate.

use nalgebra::DMatrix;

use crate::model::{Location, Matrix, Model, Vector};

/// Why no gain could be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LqrError {
    /// R is not positive definite.
    #[error("R must be positive definite")]
    RNotPositiveDefinite,
    /// The Hamiltonian has eigenvalues on the imaginary axis, or an iterate was
    /// singular: (A, B) is not stabilizable or (A, Q) not detectable.
    #[error("the Riccati equation has no stabilizing solution (check stabilizability and detectability)")]
    NoStabilizingSolution,
    /// The sign iteration did not converge.
    #[error("the matrix sign iteration did not converge")]
    NotConverged,
}

/// The stabilizing solution P of the CARE, for dynamically sized matrices.
pub fn care(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>, LqrError> {
    let n = a.nrows();
    let r_inv = r.clone().cholesky().ok_or(LqrError::RNotPositiveDefinite)?.inverse();
    let g = b * r_inv * b.transpose();
    let mut z = DMatrix::<f64>::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-&g));
    z.view_mut((n, 0), (n, n)).copy_from(&(-q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let mut converged = false;
    for _ in 0..100 {
        let det = z.determinant().abs();
        if !(det.is_finite() && det > 0.0) {
            return Err(LqrError::NoStabilizingSolution);
        }
        let c = det.powf(1.0 / (2.0 * n as f64));
        let zi = z.clone().try_inverse().ok_or(LqrError::NoStabilizingSolution)?;
        let next = (&z / c + zi * c) * 0.5;
        let delta = (&next - &z).norm();
        let scale = next.norm();
        z = next;
        if delta <= 1e-13 * scale {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(LqrError::NotConverged);
    }
    let w11 = z.view((0, 0), (n, n)).clone_owned();
    let w12 = z.view((0, n), (n, n)).clone_owned();
    let w21 = z.view((n, 0), (n, n)).clone_owned();
    let w22 = z.view((n, n), (n, n)).clone_owned();
    let id = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n)).copy_from(&w12);
    lhs.view_mut((n, 0), (n, n)).copy_from(&(w22 + &id));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n)).copy_from(&(-(w11 + &id)));
    rhs.view_mut((n, 0), (n, n)).copy_from(&(-w21));
    let p = lhs
        .svd(true, true)
        .solve(&rhs, 1e-14)
        .map_err(|_| LqrError::NoStabilizingSolution)?;
    let p = (&p + p.transpose()) * 0.5;
    if p.iter().any(|v| !v.is_finite()) {
        return Err(LqrError::NoStabilizingSolution);
    }
    Ok(p)
}

/// The LQR gain K = R⁻¹BᵀP (u = −Kx) and P, for statically sized systems.
pub fn lqr<const N: usize, const M: usize>(
    a: &Matrix<N, N>,
    b: &Matrix<N, M>,
    q: &Matrix<N, N>,
    r: &Matrix<M, M>,
) -> Result<(Matrix<M, N>, Matrix<N, N>), LqrError> {
    let dyn_ = |m: &[f64], rows, cols| DMatrix::from_column_slice(rows, cols, m);
    let p = care(
        &dyn_(a.as_slice(), N, N),
        &dyn_(b.as_slice(), N, M),
        &dyn_(q.as_slice(), N, N),
        &dyn_(r.as_slice(), M, M),
    )?;
    let p = Matrix::<N, N>::from_column_slice(p.as_slice());
    let r_inv = r.cholesky().ok_or(LqrError::RNotPositiveDefinite)?.inverse();
    let k = r_inv * b.transpose() * p;
    // An undetectable or unstabilizable pair still yields a sign, but not a
    // stabilizing P: check the closed loop rather than trust the algebra.
    if !closed_loop_stable(a, b, &k) {
        return Err(LqrError::NoStabilizingSolution);
    }
    Ok((k, p))
}

/// The linearization (A, B) = (D_x f, h) of `model` at (x, u).
pub fn linearize<P: Model<N, M>, const N: usize, const M: usize>(
    model: &P,
    t: f64,
    q: Location,
    x: &Vector<N>,
    u: &Vector<M>,
) -> (Matrix<N, N>, Matrix<N, M>) {
    let (_, h) = model.affine(t, q, x);
    (model.jacobian(t, q, x, u), h)
}

/// The LQR gain of `model` linearized at the equilibrium (x, u).
pub fn lqr_about<P: Model<N, M>, const N: usize, const M: usize>(
    model: &P,
    x: &Vector<N>,
    u: &Vector<M>,
    q: &Matrix<N, N>,
    r: &Matrix<M, M>,
) -> Result<Matrix<M, N>, LqrError> {
    let (a, b) = linearize(model, 0.0, 0, x, u);
    Ok(lqr(&a, &b, q, r)?.0)
}

/// Whether every eigenvalue of the closed loop A − BK has a negative real part.
pub fn closed_loop_stable<const N: usize, const M: usize>(
    a: &Matrix<N, N>,
    b: &Matrix<N, M>,
    k: &Matrix<M, N>,
) -> bool {
    let cl = a - b * k;
    DMatrix::from_column_slice(N, N, cl.as_slice())
        .complex_eigenvalues()
        .iter()
        .all(|l| l.re < 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn double_integrator_matches_the_known_answer() {
        // ẍ = u, Q = I, R = 1: P = [[√3, 1], [1, √3]], K = [1, √3].
        let a = Matrix::<2, 2>::new(0.0, 1.0, 0.0, 0.0);
        let b = Matrix::<2, 1>::new(0.0, 1.0);
        let (k, p) = lqr(&a, &b, &Matrix::<2, 2>::identity(), &Matrix::<1, 1>::new(1.0)).unwrap();
        let s3 = 3f64.sqrt();
        assert!((k[(0, 0)] - 1.0).abs() < 1e-10 && (k[(0, 1)] - s3).abs() < 1e-10, "{k}");
        assert!((p - Matrix::<2, 2>::new(s3, 1.0, 1.0, s3)).norm() < 1e-10);
    }

    #[test]
    fn riccati_residual_vanishes_for_an_unstable_coupled_system() {
        let a = Matrix::<4, 4>::new(
            0.0, 1.0, 0.0, 0.0, 20.0, 0.0, -5.0, 0.0, 0.0, 0.0, 0.0, 1.0, -10.0, 0.0, 30.0, 0.0,
        );
        let b = Matrix::<4, 2>::new(0.0, 0.0, 1.0, 0.2, 0.0, 0.0, -0.5, 2.0);
        let q = Matrix::<4, 4>::from_diagonal(&Vector::<4>::new(10.0, 1.0, 10.0, 1.0));
        let r = Matrix::<2, 2>::new(1.0, 0.1, 0.1, 0.5);
        let (k, p) = lqr(&a, &b, &q, &r).unwrap();
        let res = a.transpose() * p + p * a - p * b * r.try_inverse().unwrap() * b.transpose() * p + q;
        assert!(res.norm() < 1e-8 * p.norm(), "residual {}", res.norm());
        assert!(closed_loop_stable(&a, &b, &k));
        assert!(!closed_loop_stable(&a, &b, &Matrix::<2, 4>::zeros()));
    }

    #[test]
    fn unstabilizable_systems_are_reported() {
        // An unstable mode the input cannot reach.
        let a = Matrix::<2, 2>::new(1.0, 0.0, 0.0, -1.0);
        let b = Matrix::<2, 1>::new(0.0, 1.0);
        assert!(lqr(&a, &b, &Matrix::<2, 2>::identity(), &Matrix::<1, 1>::new(1.0)).is_err());
    }
}
