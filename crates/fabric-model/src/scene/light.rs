//! The point light: placed absolutely, or as a phone flash relative to the camera.

use super::camera::PreparedCamera;
use super::check::finite3;
use crate::error::FieldError;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// A point light, placed absolutely or relative to the camera (right, up, forward), metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Light {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flash_offset: Option<[f64; 3]>,
    /// Radiant intensity (W/sr, arbitrary scale): irradiance is intensity / d².
    pub intensity: f64,
}

impl Light {
    /// Check the light and place it in the world, given the camera it may be attached to.
    pub fn position_for(&self, camera: &PreparedCamera) -> Result<DVec3, FieldError> {
        let pos = match (self.position, self.flash_offset) {
            (Some(p), None) => finite3("light.position", p)?,
            (None, Some(o)) => {
                let o = finite3("light.flash_offset", o)?;
                camera.position + camera.right * o.x + camera.up * o.y + camera.forward * o.z
            }
            _ => {
                return Err(FieldError::new(
                    "light",
                    "give exactly one of \"position\" or \"flash_offset\"",
                ))
            }
        };
        if !(self.intensity.is_finite() && self.intensity >= 0.0) {
            return Err(FieldError::new(
                "light.intensity",
                format!("{} must be a non-negative number", self.intensity),
            ));
        }
        Ok(pos)
    }
}
