//! Closed-loop inverse kinematics, eq. 4: `min ‖J q̇ − (ẋ_d + K_p (x_d − x))‖²`.

use crate::spatial::Se3;
use nalgebra::{DMatrix, DVector, Matrix6xX, Vector6};

/// The 6-D pose error `x_d − x` of eq. 4 in world axes, linear part first: the position error
/// `p_d − p` and the orientation error as the rotation vector of `R_d Rᵀ` (the world-frame
/// angle-axis that turns the current orientation into the desired one), so that with the
/// world-aligned Jacobian `J q̇ = ẋ_d + K_p e` drives `e → 0` exponentially for small errors.
pub fn pose_error(desired: &Se3, current: &Se3) -> Vector6<f64> {
    let dp = desired.translation - current.translation;
    let dr = crate::spatial::log3(&(desired.rotation * current.rotation.transpose()));
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// What eq. 4 is made of at one instant.
#[derive(Clone, Copy, Debug)]
pub struct ClikTerms<'a> {
    /// The tool's 6 × n world-aligned Jacobian J.
    pub jacobian: &'a Matrix6xX<f64>,
    /// The desired twist ẋ_d (linear, angular; world).
    pub desired_twist: Vector6<f64>,
    /// The pose error `x_d − x` of [`pose_error`].
    pub error: Vector6<f64>,
    /// The diagonal of K_p (linear, then angular) [1/s].
    pub gains: Vector6<f64>,
}

/// Writes the CLIK rows (eq. 4) with weight `weight` into rows `row..row + 6` of `a` and `b`:
/// `A = √w J`, `b = √w (ẋ_d + K_p e)`. Allocation-free.
pub fn write_clik_rows(
    a: &mut DMatrix<f64>,
    b: &mut DVector<f64>,
    row: usize,
    terms: &ClikTerms,
    weight: f64,
) {
    let s = weight.sqrt();
    for r in 0..6 {
        for c in 0..terms.jacobian.ncols() {
            a[(row + r, c)] = s * terms.jacobian[(r, c)];
        }
        b[row + r] = s * (terms.desired_twist[r] + terms.gains[r] * terms.error[r]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::axis_angle;
    use nalgebra::Vector3;

    #[test]
    fn pose_error_is_the_world_rotation_vector() {
        let current = Se3::new(axis_angle(&Vector3::x(), 0.3), Vector3::new(0.1, 0.2, 0.3));
        let turn = axis_angle(&Vector3::new(0.0, 0.6, 0.8), 0.2);
        let desired = Se3::new(turn * current.rotation, Vector3::new(0.2, 0.2, 0.1));
        let e = pose_error(&desired, &current);
        assert!((e.fixed_rows::<3>(0) - Vector3::new(0.1, 0.0, -0.2)).norm() < 1e-15);
        assert!((e.fixed_rows::<3>(3) - Vector3::new(0.0, 0.6, 0.8) * 0.2).norm() < 1e-14);
    }
}
