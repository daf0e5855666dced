//! The dynamic impact measure task, eq. 16: `min ½ Δt² q̇ᵀ ∇w ∇wᵀ q̇ − w Δt ∇wᵀ q̇`, the
//! Hessian-free surrogate of maximising the linearised `w(q + Δt q̇)` (eq. 13–15).

use nalgebra::{DMatrix, DVector};

/// Writes eq. 16 with weight β as one least-squares row at `row`: since
/// `½ (Δt ∇wᵀ q̇ − w)² = ½ Δt² q̇ᵀ∇w∇wᵀq̇ − w Δt ∇wᵀq̇ + ½ w²`, eq. 16 is `½‖A q̇ − b‖²` with
/// `A = √β Δt ∇wᵀ`, `b = √β w` up to a constant, which leaves the minimisers unchanged.
/// `horizon` is the Δt of eq. 14 \[s\]. Allocation-free.
pub fn write_impact_measure_rows(
    a: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
    row: usize,
    w: f64,
    grad: &DVector<f64>,
    horizon: f64,
    beta: f64,
) {
    let s = beta.max(0.0).sqrt();
    for c in 0..grad.len() {
        a[(row, c)] = s * horizon * grad[c];
    }
    b[row] = s * w;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_row_reproduces_eq_16_up_to_a_constant() {
        let grad = DVector::from_vec(vec![0.3, -1.0, 0.2]);
        let (w, dt, beta) = (2.0, 0.01, 0.7);
        let mut a = DMatrix::zeros(1, 3);
        let mut b = DVector::zeros(1);
        write_impact_measure_rows(&mut a, &mut b, 0, w, &grad, dt, beta);
        for v in [[0.1, 0.2, 0.3], [-1.0, 0.5, 2.0]] {
            let v = DVector::from_row_slice(&v);
            let lsq = 0.5 * (&a * &v - &b).norm_squared();
            let g = grad.dot(&v);
            let eq16 = beta * (0.5 * dt * dt * g * g - w * dt * g);
            assert!((lsq - eq16 - 0.5 * beta * w * w).abs() < 1e-12);
        }
    }
}
