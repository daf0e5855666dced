//! Beyond the paper: a pre-configuration measure that knows the impact's direction. Walker's w
//! (eq. 12) weighs all six directions of the tool's motion; the joints, though, are loaded by the
//! one force the impact brings, `τ_impact = J_vᵀ n̂ F` (eq. 7–8 with the impulse along n̂). The
//! **impact load** is that torque per newton, weighted by each joint's torque limit,
//!
//! `ℓ(q) = ½ Σ_i ((J_v(q)ᵀ n̂)_i / τ_max,i)²`,
//!
//! and level 2 lowers it with the same linearised least-squares form as eq. 16:
//! `½ (Δt ∇ℓᵀ q̇ + ℓ)²`, asking ℓ to fall by ℓ per horizon Δt. The gradient is exact:
//! `∂ℓ/∂q_k = Σ_i u_i/τ_max,i² · n̂ᵀ ∂J_v,i/∂q_k` with `u = J_vᵀ n̂`, i.e. `⟨∂J/∂q_k, T⟩` with the
//! 6 × n matrix `T` whose linear rows are `n̂ u_i / τ_max,i²`
//! ([`crate::algorithm::frame_jacobian_derivative_dot_into`]).

use crate::algorithm::frame_jacobian_derivative_dot_into;
use crate::{check, Data, Error, Model};
use nalgebra::{DMatrix, DVector, Matrix6xX, Vector3};

/// Buffers of [`impact_load`] (allocation-free evaluations).
#[derive(Clone, Debug)]
pub struct ImpactLoadWorkspace {
    /// ℓ of the last evaluation.
    pub value: f64,
    /// ∇ℓ of the last evaluation.
    pub grad: DVector<f64>,
    t: Matrix6xX<f64>,
}

impl ImpactLoadWorkspace {
    /// Buffers for `model`.
    pub fn new(model: &Model) -> Self {
        Self {
            value: 0.0,
            grad: DVector::zeros(model.nv),
            t: Matrix6xX::zeros(model.nv),
        }
    }
}

/// ℓ(q) and ∇ℓ(q) at `frame` for the unit normal `normal` and the torque limits `limits`, from
/// the frame Jacobian `jacobian` (6 × n, linear rows first) and the kinematics in `data` of the
/// same q. Allocation-free.
pub fn impact_load(
    model: &Model,
    data: &Data,
    jacobian: &Matrix6xX<f64>,
    frame: usize,
    normal: &Vector3<f64>,
    limits: &[f64],
    ws: &mut ImpactLoadWorkspace,
) -> Result<(), Error> {
    let n = model.nv;
    check::size("torque limits", limits.len(), n)?;
    ws.value = 0.0;
    ws.t.fill(0.0);
    for i in 0..n {
        let u = (0..3).map(|r| jacobian[(r, i)] * normal[r]).sum::<f64>();
        let inv = 1.0 / (limits[i] * limits[i]);
        ws.value += 0.5 * u * u * inv;
        for r in 0..3 {
            ws.t[(r, i)] = normal[r] * u * inv;
        }
    }
    frame_jacobian_derivative_dot_into(model, data, frame, &ws.t, ws.grad.as_mut_slice())
}

/// Writes `½ (Δt ∇ℓᵀ q̇ + ℓ)²` with weight `weight` as one least-squares row at `row`:
/// `A = √weight Δt ∇ℓᵀ`, `b = −√weight ℓ`. `scale` divides ℓ and ∇ℓ (normalisation by ℓ at the
/// first step, as for w). Allocation-free.
pub fn write_impact_load_rows(
    a: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
    row: usize,
    ws: &ImpactLoadWorkspace,
    horizon: f64,
    scale: f64,
    weight: f64,
) {
    let s = weight.max(0.0).sqrt();
    for c in 0..ws.grad.len() {
        a[(row, c)] = s * horizon * scale * ws.grad[c];
    }
    b[row] = -s * scale * ws.value;
}
