//! Input guards shared by every algorithm entry point.

use crate::Error;

/// `Err(SizeMismatch)` unless `input == required`.
#[inline]
pub(crate) fn size(what: &'static str, input: usize, required: usize) -> Result<(), Error> {
    if input == required {
        Ok(())
    } else {
        Err(Error::SizeMismatch {
            what,
            input,
            required,
        })
    }
}

/// Checks length and finiteness of a joint-space vector.
#[inline]
pub(crate) fn joint_vector(what: &'static str, x: &[f64], required: usize) -> Result<(), Error> {
    size(what, x.len(), required)?;
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NotFinite {
            what,
            index,
            value: x[index],
        }),
        None => Ok(()),
    }
}

/// `Err(IndexOutOfRange)` unless `index < len`.
#[inline]
pub(crate) fn index(what: &'static str, index: usize, len: usize) -> Result<(), Error> {
    if index < len {
        Ok(())
    } else {
        Err(Error::IndexOutOfRange { what, index, len })
    }
}
