use crate::{check, Data, Error};
use nalgebra::DVector;

/// Factorises the mass matrix of the last [`super::crba`] / [`super::compute_mass_and_gravity`],
/// `M = L Lᵀ`, into the preallocated factor of `data` (nalgebra's Cholesky, reusing its storage).
/// Allocation-free.
pub fn compute_mass_cholesky(data: &mut Data) -> Result<(), Error> {
    let chol = data.mass_cholesky.take();
    let mut storage = match chol {
        Some(c) => c.unpack_dirty(),
        None => data.mass_matrix.clone(),
    };
    storage.copy_from(&data.mass_matrix);
    let chol = nalgebra::Cholesky::new_unchecked(storage);
    let n = data.mass_matrix.nrows();
    let l = chol.l_dirty();
    let bad = (0..n).find(|&i| !(l[(i, i)].is_finite() && l[(i, i)] > 0.0));
    let pivot = bad.map(|i| l[(i, i)]);
    data.mass_cholesky = Some(chol);
    data.cholesky_valid = bad.is_none();
    match (bad, pivot) {
        (Some(index), Some(value)) => Err(Error::NotPositiveDefinite { index, value }),
        _ => Ok(()),
    }
}

/// `x ← M⁻¹ x` with the factor of [`compute_mass_cholesky`]. Allocation-free.
pub fn mass_inverse_mul_mut(data: &Data, x: &mut DVector<f64>) -> Result<(), Error> {
    check::size("x", x.len(), data.mass_matrix.nrows())?;
    match (&data.mass_cholesky, data.cholesky_valid) {
        (Some(c), true) => {
            c.solve_mut(x);
            Ok(())
        }
        _ => Err(Error::NotFactorised),
    }
}
