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
    finite(what, x)
}

/// `Err(NotFinite)` at the first element of `x` that is not finite.
#[inline]
pub(crate) fn finite(what: &'static str, x: &[f64]) -> Result<(), Error> {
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

/// `Err(OutOfRange)` unless `ok`; `expected` states the domain of `what` in words.
#[inline]
pub(crate) fn within(
    what: &'static str,
    value: f64,
    ok: bool,
    expected: &'static str,
) -> Result<(), Error> {
    if ok {
        Ok(())
    } else {
        Err(Error::OutOfRange {
            what,
            value,
            expected,
        })
    }
}

/// `Err(OutOfRange)` unless `value` is finite and > 0.
#[inline]
pub(crate) fn positive(what: &'static str, value: f64) -> Result<(), Error> {
    within(
        what,
        value,
        value.is_finite() && value > 0.0,
        "finite and > 0",
    )
}

/// `Err(OutOfRange)` unless `value` is finite and ≥ 0.
#[inline]
pub(crate) fn non_negative(what: &'static str, value: f64) -> Result<(), Error> {
    within(
        what,
        value,
        value.is_finite() && value >= 0.0,
        "finite and ≥ 0",
    )
}
