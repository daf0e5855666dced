//! Joint mid-range (limit avoidance) task, eq. 17: `min α ‖(q − q̄) / q^max‖²`, linearised one
//! step ahead as `q → q + Δt q̇`.

use crate::Model;
use nalgebra::{DMatrix, DVector};

/// Writes eq. 17 with weight α into rows `row..row + n`:
/// `A = √α Δt diag(1/s)`, `b = −√α (q − q̄)/s`, so `½‖A q̇ − b‖² = ½ α ‖(q + Δt q̇ − q̄)/s‖²`.
/// `q̄` is the middle of each joint's range and `s` its half-range, which makes the term
/// dimensionless and equal to 1 at a limit (the paper's `q^max`, "the joint limit positions",
/// taken relative to the middle). Joints without finite limits get zero rows. `horizon` is the Δt
/// \[s\]. Allocation-free.
pub fn write_midrange_rows(
    a: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
    row: usize,
    model: &Model,
    q: &[f64],
    horizon: f64,
    alpha: f64,
) {
    let s = alpha.max(0.0).sqrt();
    for (i, j) in model.joints.iter().enumerate() {
        for c in 0..model.nv {
            a[(row + i, c)] = 0.0;
        }
        let (lo, hi) = (j.limits.lower, j.limits.upper);
        if lo.is_finite() && hi.is_finite() && hi > lo {
            let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
            a[(row + i, i)] = s * horizon / half;
            b[row + i] = -s * (q[i] - mid) / half;
        } else {
            b[row + i] = 0.0;
        }
    }
}
