//! Velocity damping / regularisation: `min ½ λ ‖q̇‖²`, the least-norm tie-break of the last level.

use nalgebra::{DMatrix, DVector};

/// Writes `√λ I` and zeros into rows `row..row + n`. Allocation-free.
pub fn write_damping_rows(
    a: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
    row: usize,
    n: usize,
    lambda: f64,
) {
    let s = lambda.max(0.0).sqrt();
    for i in 0..n {
        for c in 0..n {
            a[(row + i, c)] = if i == c { s } else { 0.0 };
        }
        b[row + i] = 0.0;
    }
}
