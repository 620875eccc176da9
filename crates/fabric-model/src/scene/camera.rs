//! The pinhole camera: where it is, where it looks, its field of view and image size.

use super::check::{finite3, unit};
use crate::error::FieldError;
use crate::limits::MAX_IMAGE_SIDE;
use glam::DVec3;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    pub position: [f64; 3],
    pub target: [f64; 3],
    #[serde(default = "default_up")]
    pub up: [f64; 3],
    /// Vertical field of view, degrees.
    pub fov_y_deg: f64,
    pub width: u32,
    pub height: u32,
}

fn default_up() -> [f64; 3] {
    [0.0, 1.0, 0.0]
}

/// A validated camera with its orthonormal frame.
#[derive(Clone, Debug)]
pub struct PreparedCamera {
    pub position: DVec3,
    pub forward: DVec3,
    pub right: DVec3,
    pub up: DVec3,
    tan_half_fov: f64,
    width: u32,
    height: u32,
}

impl Camera {
    pub fn prepare(&self) -> Result<PreparedCamera, FieldError> {
        let position = finite3("camera.position", self.position)?;
        let target = finite3("camera.target", self.target)?;
        let forward = unit(
            "camera.target - camera.position",
            (target - position).to_array(),
        )?;
        let up_hint = unit("camera.up", self.up)?;
        let right = forward.cross(up_hint);
        if right.length() < 1e-9 {
            return Err(FieldError::new(
                "camera.up",
                "parallel to the viewing direction",
            ));
        }
        let right = right.normalize();
        let up = right.cross(forward);
        if !(self.fov_y_deg.is_finite() && self.fov_y_deg > 0.0 && self.fov_y_deg < 179.0) {
            return Err(FieldError::new(
                "camera.fov_y_deg",
                format!("{} is out of range (0, 179)", self.fov_y_deg),
            ));
        }
        for (n, v) in [("camera.width", self.width), ("camera.height", self.height)] {
            if v == 0 || v > MAX_IMAGE_SIDE {
                return Err(FieldError::new(
                    n,
                    format!("{v} is out of range [1, {MAX_IMAGE_SIDE}]"),
                ));
            }
        }
        Ok(PreparedCamera {
            position,
            forward,
            right,
            up,
            tan_half_fov: (self.fov_y_deg.to_radians() * 0.5).tan(),
            width: self.width,
            height: self.height,
        })
    }
}

impl PreparedCamera {
    /// The ray direction through a continuous full-resolution image position (pixels, y down).
    pub fn ray(&self, px: f64, py: f64) -> DVec3 {
        let w = self.width as f64;
        let h = self.height as f64;
        let aspect = w / h;
        let x = (2.0 * px / w - 1.0) * self.tan_half_fov * aspect;
        let y = (1.0 - 2.0 * py / h) * self.tan_half_fov;
        (self.forward + self.right * x + self.up * y).normalize()
    }

    /// The inverse of [`ray`](Self::ray): the image position (pixels, y down) a world point
    /// projects to, `None` behind the camera.
    pub fn project(&self, world: DVec3) -> Option<(f64, f64)> {
        let d = world - self.position;
        let z = d.dot(self.forward);
        if z <= 1e-12 {
            return None;
        }
        let w = self.width as f64;
        let h = self.height as f64;
        let x = d.dot(self.right) / z / (self.tan_half_fov * w / h);
        let y = d.dot(self.up) / z / self.tan_half_fov;
        Some(((x + 1.0) * 0.5 * w, (1.0 - y) * 0.5 * h))
    }
}
