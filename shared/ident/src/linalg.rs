//! Small dense solvers with column scaling.
//!
//! The regressors mix quantities of very different size (θ in deg, its filtered derivatives,
//! a filtered constant near 1/a0), so every solve scales columns to unit norm first and checks
//! the conditioning instead of trusting a raw inverse.

use nalgebra::{DMatrix, DVector, Matrix4, Vector4};

/// Reciprocal condition below which a scaled problem counts as singular.
const RCOND_MIN: f64 = 1e-13;

/// The smallest singular value is a usable fraction of the largest.
fn well_conditioned(smin: f64, smax: f64) -> bool {
    smin.is_finite() && smax.is_finite() && smin > RCOND_MIN * smax
}

/// Least squares min ‖A x − b‖ for rows `a` (N×4) by SVD of the column-scaled matrix.
pub(crate) fn lstsq4(rows: &[[f64; 4]], b: &[f64]) -> Option<Vector4<f64>> {
    let n = rows.len();
    if n < 4 || b.len() != n {
        return None;
    }
    let mut scale = [0.0f64; 4];
    for r in rows {
        for j in 0..4 {
            scale[j] += r[j] * r[j];
        }
    }
    for s in &mut scale {
        *s = s.sqrt();
        if !(*s > 0.0 && s.is_finite()) {
            return None;
        }
    }
    let a = DMatrix::from_fn(n, 4, |i, j| rows[i][j] / scale[j]);
    let rhs = DVector::from_column_slice(b);
    let svd = a.svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if !well_conditioned(smin, smax) {
        return None;
    }
    let x = svd.solve(&rhs, 0.0).ok()?;
    Some(Vector4::from_fn(|j, _| x[j] / scale[j]))
}

/// Solve the square system M x = r (M 4×4, not necessarily symmetric) with row and column
/// equilibration and an SVD conditioning check.
pub(crate) fn solve4(m: &Matrix4<f64>, r: &Vector4<f64>) -> Option<Vector4<f64>> {
    let (ms, dr, dc) = equilibrate(m)?;
    let svd = ms.svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if !well_conditioned(smin, smax) {
        return None;
    }
    let rs = Vector4::from_fn(|i, _| r[i] / dr[i]);
    let xs = svd.solve(&rs, 0.0).ok()?;
    Some(Vector4::from_fn(|j, _| xs[j] / dc[j]))
}

/// Inverse of a 4×4 matrix with the same equilibration and check.
pub(crate) fn inverse4(m: &Matrix4<f64>) -> Option<Matrix4<f64>> {
    let (ms, dr, dc) = equilibrate(m)?;
    let svd = ms.svd(true, true);
    let smax = svd.singular_values.max();
    let smin = svd.singular_values.min();
    if !well_conditioned(smin, smax) {
        return None;
    }
    let inv = svd.pseudo_inverse(0.0).ok()?;
    // M = Dr·Ms·Dc → M⁻¹ = Dc⁻¹·Ms⁻¹·Dr⁻¹.
    Some(Matrix4::from_fn(|i, j| inv[(i, j)] / (dc[i] * dr[j])))
}

/// M = Dr·Ms·Dc with Dc the column norms and Dr the row norms of M·Dc⁻¹.
fn equilibrate(m: &Matrix4<f64>) -> Option<(Matrix4<f64>, [f64; 4], [f64; 4])> {
    let mut dc = [0.0f64; 4];
    for j in 0..4 {
        dc[j] = m.column(j).norm();
    }
    if dc.iter().any(|d| !(*d > 0.0 && d.is_finite())) {
        return None;
    }
    let mc = Matrix4::from_fn(|i, j| m[(i, j)] / dc[j]);
    let mut dr = [0.0f64; 4];
    for i in 0..4 {
        dr[i] = mc.row(i).norm();
    }
    if dr.iter().any(|d| !(*d > 0.0 && d.is_finite())) {
        return None;
    }
    Some((Matrix4::from_fn(|i, j| mc[(i, j)] / dr[i]), dr, dc))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lstsq_recovers_exact_solution_of_badly_scaled_columns() {
        let truth = [28.0, 400.0, 360.0, 600.0];
        let rows: Vec<[f64; 4]> = (0..50)
            .map(|k| {
                let t = f64::from(k);
                [
                    1e-3 * t.sin(),
                    1e-5 * (0.3 * t).cos(),
                    1e-4 * (0.1 * t + 1.0),
                    2.5e-3,
                ]
            })
            .collect();
        let b: Vec<f64> = rows
            .iter()
            .map(|r| (0..4).map(|j| r[j] * truth[j]).sum())
            .collect();
        let x = lstsq4(&rows, &b).unwrap();
        for j in 0..4 {
            assert!((x[j] - truth[j]).abs() < 1e-9 * truth[j], "{j}: {}", x[j]);
        }
        // A repeated column is singular.
        let dup: Vec<[f64; 4]> = rows.iter().map(|r| [r[0], r[0], r[2], r[3]]).collect();
        assert!(lstsq4(&dup, &b).is_none());
    }

    #[test]
    fn solve_and_inverse_agree_with_hand_values() {
        // M = [[2,0,0,0],[0,1e6,0,0],[0,0,3e-6,1e-6],[0,0,0,5]].
        let mut m = Matrix4::zeros();
        m[(0, 0)] = 2.0;
        m[(1, 1)] = 1e6;
        m[(2, 2)] = 3e-6;
        m[(2, 3)] = 1e-6;
        m[(3, 3)] = 5.0;
        let r = Vector4::new(4.0, 3e6, 3e-6 * 7.0 + 1e-6 * 2.0, 10.0);
        let x = solve4(&m, &r).unwrap();
        let expect = [2.0, 3.0, 7.0, 2.0];
        for j in 0..4 {
            assert!((x[j] - expect[j]).abs() < 1e-10, "{j}: {}", x[j]);
        }
        let inv = inverse4(&m).unwrap();
        let id = m * inv;
        for i in 0..4 {
            for j in 0..4 {
                let e = if i == j { 1.0 } else { 0.0 };
                assert!((id[(i, j)] - e).abs() < 1e-10);
            }
        }
        assert!(inverse4(&Matrix4::zeros()).is_none());
    }
}
