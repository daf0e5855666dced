//! Level 2 by default (beyond the paper): the optimum of eq. 16 + eq. 17, approached smoothly.
//!
//! **Which optimum.** As least-squares rows, β · eq. 16 + α · eq. 17 have the gradient
//! `−β ŵ Δt ∇ŵ + α Δt S⁻²(q − q̄)` at q̇ = 0, so level 2 is at rest exactly where, in the null
//! space of level 1, `∇Φ = 0` for the potential
//!
//! `Φ(q) = ½ σ β m̂(q)² − ½ α ‖S⁻¹(q − q̄)‖²`
//!
//! (m̂ the normalised measure, σ = +1 for Walker's w, which is raised, and −1 for the impact load
//! ℓ, which is lowered; q̄ and S the middles and half-ranges of eq. 17). The Δt cancels: it sets
//! how fast level 2 moves, not where it stops.
//!
//! **Why not eq. 16 as written.** Eq. 16 asks `Δt ∇ŵᵀq̇ = ŵ` every period: w is to double within
//! Δt. That rate does not fall as the optimum nears (near it ∇w → 0 and the velocity the row asks,
//! `ŵ/(Δt ‖∇ŵ‖)`, grows without bound), so the arm runs on its velocity bounds until the gradient
//! turns, and then stops within a few periods: on the Panda an order of magnitude above its
//! acceleration limits, and the joint impedance turns that stop into the largest joint-2 torque
//! of the experiment. It stays selectable (`preconfiguration.formulation = "paper"`).
//!
//! **How it is approached.** Level 2 asks a velocity along the projected ascent direction
//! `d = P ∇Φ` (P the null-space projector of level 1's Jacobian):
//!
//! `q̇₂ = v_b tanh(s / (T v_b)) d̂`,  `s = ∇Φᵀd̂ / (−κ)`,  `κ = d̂ᵀ ∇²Φ d̂`,
//!
//! where `s` is the Newton step to the maximum of Φ along d̂ (its curvature κ from the exact
//! mid-range Hessian and one finite difference of the measure's exact gradient along d̂), T the
//! time constant (`preconfiguration.time_constant`) and `v_b` the velocity budget (the speed
//! along d̂ at which the fastest joint reaches `preconfiguration.velocity_budget` of its velocity
//! bound). Far from the optimum the null-space motion cruises at the budget; within `T v_b` of it
//! the request falls with the distance, so the optimum is approached exponentially with time
//! constant T, decelerating at about `v_b / T`, and the tanh joins the two without a kink (no
//! jerk step). Where Φ is not concave along d̂ (κ ≥ 0) there is no Newton step and the request is
//! the budget. The request lies in the null space, so level 1 (and the tool) does not see it.

use crate::Model;
use nalgebra::{DMatrix, DVector, Matrix6, Matrix6xX, Vector6};

/// `∇Φ = c ∇m − α S⁻²(q − q̄)` at `q` into `out`, with `c = σ β m̂ s` the coefficient of the
/// measure's gradient `grad_m` (m̂ = s m the normalised measure, s its scale; module docs).
/// Joints without finite limits have no mid-range term. Allocation-free.
pub fn potential_gradient(
    model: &Model,
    q: &[f64],
    coefficient: f64,
    grad_m: &DVector<f64>,
    alpha: f64,
    out: &mut DVector<f64>,
) {
    for (i, j) in model.joints.iter().enumerate() {
        let mut g = coefficient * grad_m[i];
        if let Some((mid, half)) = midrange(j) {
            g -= alpha * (q[i] - mid) / (half * half);
        }
        out[i] = g;
    }
}

/// `d̂ᵀ ∇²(−½ α ‖S⁻¹(q − q̄)‖²) d̂ = −α Σ d̂ᵢ²/sᵢ²`: the mid-range part of κ, exact.
pub fn midrange_curvature(model: &Model, direction: &DVector<f64>, alpha: f64) -> f64 {
    model
        .joints
        .iter()
        .enumerate()
        .filter_map(|(i, j)| midrange(j).map(|(_, half)| direction[i].powi(2) / (half * half)))
        .sum::<f64>()
        * -alpha
}

/// The middle and half-range of a joint with finite limits (eq. 17's q̄ and s).
fn midrange(j: &crate::multibody::Joint) -> Option<(f64, f64)> {
    let (lo, hi) = (j.limits.lower, j.limits.upper);
    (lo.is_finite() && hi.is_finite() && hi > lo).then_some((0.5 * (lo + hi), 0.5 * (hi - lo)))
}

/// `out = g − Jᵀ (J Jᵀ)⁻¹ J g`: g without its part in the row space of the 6 × n Jacobian J, i.e.
/// its projection onto level 1's null space. Exact (a damped inverse would leave a part of the
/// row space in `out` that does not vanish as the null-space part does); a singular J falls back
/// to `(J Jᵀ + λ I)⁻¹` with λ = 1e-9 · tr(J Jᵀ). Allocation-free.
pub fn project_onto_null_space(
    jacobian: &Matrix6xX<f64>,
    g: &DVector<f64>,
    out: &mut DVector<f64>,
) {
    let n = g.len();
    let mut gram = Matrix6::<f64>::zeros();
    let mut jg = Vector6::<f64>::zeros();
    for r in 0..6 {
        for c in 0..6 {
            gram[(r, c)] = (0..n).map(|k| jacobian[(r, k)] * jacobian[(c, k)]).sum();
        }
        jg[r] = (0..n).map(|k| jacobian[(r, k)] * g[k]).sum();
    }
    let y = match gram.cholesky() {
        Some(ch) => ch.solve(&jg),
        None => {
            let lambda = 1e-9 * gram.trace().max(f64::MIN_POSITIVE);
            for r in 0..6 {
                gram[(r, r)] += lambda;
            }
            gram.cholesky().map_or(Vector6::zeros(), |ch| ch.solve(&jg))
        }
    };
    for k in 0..n {
        out[k] = g[k] - (0..6).map(|r| jacobian[(r, k)] * y[r]).sum::<f64>();
    }
}

/// The speed along d̂ at which the joint nearest its bound reaches `fraction` of it:
/// `fraction / maxᵢ(|d̂ᵢ| / v̄ᵢ)` with `v̄ᵢ = velocity_scale · (URDF velocity limit)`.
pub fn budget_speed(
    model: &Model,
    direction: &DVector<f64>,
    velocity_scale: f64,
    fraction: f64,
) -> f64 {
    let worst = model
        .joints
        .iter()
        .enumerate()
        .map(|(i, j)| direction[i].abs() / (velocity_scale * j.limits.velocity).max(1e-12))
        .fold(0.0, f64::max);
    if worst > 0.0 {
        fraction / worst
    } else {
        0.0
    }
}

/// `v_b tanh(s / (T v_b))` with the Newton step `s = slope / (−curvature)` (∞ unless the
/// curvature is negative): the speed level 2 asks along d̂ (module docs). ≥ 0, ≤ `budget`.
pub fn newton_speed(slope: f64, curvature: f64, budget: f64, time_constant: f64) -> f64 {
    if !(budget > 0.0 && slope > 0.0) {
        return 0.0;
    }
    if curvature.is_nan() || curvature >= 0.0 {
        return budget;
    }
    let step = slope / -curvature;
    budget * (step / (time_constant * budget)).tanh()
}

/// Writes `½‖q̇ − request‖²` as the rows `row..row + n` of `a`, `b` (identity, request).
/// Allocation-free.
pub fn write_velocity_rows(
    a: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
    row: usize,
    request: &DVector<f64>,
) {
    let n = request.len();
    for i in 0..n {
        for c in 0..n {
            a[(row + i, c)] = if i == c { 1.0 } else { 0.0 };
        }
        b[row + i] = request[i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_speed_is_the_budget_far_away_and_the_step_over_t_near() {
        // A concave Φ with curvature −4 and slope 2 is 0.5 from its maximum.
        let (slope, kappa, t) = (2.0, -4.0, 0.5);
        // A large budget: the request is the Newton step over T, the exponential approach.
        let near = newton_speed(slope, kappa, 1e4, t);
        assert!((near - 0.5 / t).abs() < 1e-6, "{near}");
        // A small budget caps it.
        assert!((newton_speed(slope, kappa, 0.1, t) - 0.1).abs() < 1e-6);
        // No maximum along d̂: the budget. No slope: nothing.
        assert_eq!(newton_speed(slope, 3.0, 0.2, t), 0.2);
        assert_eq!(newton_speed(0.0, kappa, 0.2, t), 0.0);
        assert_eq!(newton_speed(f64::NAN, kappa, 0.2, t), 0.0);
    }

    #[test]
    fn the_projection_removes_the_row_space() {
        let mut jac = Matrix6xX::<f64>::zeros(7);
        for r in 0..6 {
            for c in 0..7 {
                jac[(r, c)] = ((r * 7 + c) as f64 * 0.37).sin() + if r == c { 2.0 } else { 0.0 };
            }
        }
        let g = DVector::from_fn(7, |i, _| (i as f64 * 1.3).cos());
        let mut d = DVector::zeros(7);
        project_onto_null_space(&jac, &g, &mut d);
        let jd = &jac * &d;
        assert!(jd.norm() < 1e-9 * g.norm(), "{}", jd.norm());
        // d is the part of g along the null space: g − d is orthogonal to d.
        assert!((g - &d).dot(&d).abs() < 1e-9);
        assert!(d.norm() > 1e-3);
    }
}
