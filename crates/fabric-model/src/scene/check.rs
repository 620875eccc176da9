//! Validation helpers shared by the scene elements: each names the JSON field it checks.

use crate::error::FieldError;
use glam::DVec3;

pub(crate) fn v3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

pub(crate) fn finite3(name: &str, a: [f64; 3]) -> Result<DVec3, FieldError> {
    if a.iter().all(|x| x.is_finite()) {
        Ok(v3(a))
    } else {
        Err(FieldError::new(
            name,
            format!("{a:?} is not a finite vector"),
        ))
    }
}

pub(crate) fn unit(name: &str, a: [f64; 3]) -> Result<DVec3, FieldError> {
    let v = finite3(name, a)?;
    if v.length() < 1e-12 {
        return Err(FieldError::new(name, format!("{a:?} has zero length")));
    }
    Ok(v.normalize())
}

pub(crate) fn positive(name: &str, v: f64) -> Result<f64, FieldError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(FieldError::new(
            name,
            format!("{v} must be a positive number"),
        ))
    }
}
