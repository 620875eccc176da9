//! Validation helpers shared by the scene elements: each names the JSON field it checks.

use glam::DVec3;

pub(crate) fn v3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

pub(crate) fn finite3(name: &str, a: [f64; 3]) -> Result<DVec3, String> {
    if a.iter().all(|x| x.is_finite()) {
        Ok(v3(a))
    } else {
        Err(format!("{name}: {a:?} is not a finite vector"))
    }
}

pub(crate) fn unit(name: &str, a: [f64; 3]) -> Result<DVec3, String> {
    let v = finite3(name, a)?;
    if v.length() < 1e-12 {
        return Err(format!("{name}: {a:?} has zero length"));
    }
    Ok(v.normalize())
}

pub(crate) fn positive(name: &str, v: f64) -> Result<f64, String> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{name}: {v} must be a positive number"))
    }
}
