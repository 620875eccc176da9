//! A flat sample: a rectangle in a plane, the warp along a given direction.

use super::{half_size, SurfacePoint};
use crate::error::FieldError;
use crate::scene::check::{finite3, unit};
use glam::DVec3;

#[derive(Clone, Debug)]
pub struct PreparedPlane {
    center: DVec3,
    e_x: DVec3,
    e_y: DVec3,
    normal: DVec3,
    pub(super) half: [f64; 2],
}

impl PreparedPlane {
    pub fn new(
        center: [f64; 3],
        normal: [f64; 3],
        warp_direction: [f64; 3],
        sample_size_mm: &[f64; 2],
    ) -> Result<Self, FieldError> {
        let center = finite3("surface.center", center)?;
        let normal = unit("surface.normal", normal)?;
        let wd = finite3("surface.warp_direction", warp_direction)?;
        let e_y = wd - normal * wd.dot(normal);
        if e_y.length() < 1e-9 {
            return Err(FieldError::new(
                "surface.warp_direction",
                "parallel to the normal",
            ));
        }
        let e_y = e_y.normalize();
        let e_x = e_y.cross(normal);
        let half = half_size(sample_size_mm)?;
        Ok(Self {
            center,
            e_x,
            e_y,
            normal,
            half,
        })
    }

    #[inline]
    pub fn hit(&self, o: DVec3, dir: DVec3) -> Option<SurfacePoint> {
        let denom = dir.dot(self.normal);
        if denom >= -1e-12 {
            return None; // parallel, or seen from behind
        }
        let t = (self.center - o).dot(self.normal) / denom;
        if t <= 0.0 {
            return None;
        }
        let p = o + dir * t;
        let d = p - self.center;
        let (x, y) = (d.dot(self.e_x) * 1000.0, d.dot(self.e_y) * 1000.0);
        if x.abs() > self.half[0] || y.abs() > self.half[1] {
            return None;
        }
        Some(SurfacePoint {
            position: p,
            x_mm: x,
            y_mm: y,
            e_x: self.e_x,
            e_y: self.e_y,
            normal: self.normal,
        })
    }

    /// The world point at sample coordinates (mm), `None` outside the sample.
    pub fn point_at(&self, x_mm: f64, y_mm: f64) -> Option<SurfacePoint> {
        if x_mm.abs() > self.half[0] || y_mm.abs() > self.half[1] {
            return None;
        }
        Some(SurfacePoint {
            position: self.center + (self.e_x * x_mm + self.e_y * y_mm) * 1e-3,
            x_mm,
            y_mm,
            e_x: self.e_x,
            e_y: self.e_y,
            normal: self.normal,
        })
    }
}
