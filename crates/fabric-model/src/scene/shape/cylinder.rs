//! A sample wrapped on a cylinder (the paper's capture setup), the warp along or around it.

use super::{half_size, SurfacePoint};
use crate::error::FieldError;
use crate::scene::check::{finite3, positive, unit};
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// How the warp lies on a cylinder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CylinderWarp {
    /// Warp yarns run along the cylinder axis.
    AlongAxis,
    /// Warp yarns wrap around the cylinder.
    AroundAxis,
}

#[derive(Clone, Debug)]
pub struct PreparedCylinder {
    center: DVec3,
    axis: DVec3,
    /// Radial direction at arc coordinate 0 (toward the camera).
    front: DVec3,
    /// axis × front: the direction of increasing arc at arc 0.
    side: DVec3,
    radius: f64,
    warp: CylinderWarp,
    pub(super) half: [f64; 2],
}

impl PreparedCylinder {
    pub fn new(
        center: [f64; 3],
        axis: [f64; 3],
        radius: f64,
        warp: CylinderWarp,
        sample_size_mm: &[f64; 2],
        camera_pos: DVec3,
    ) -> Result<Self, FieldError> {
        let center = finite3("surface.center", center)?;
        let axis = unit("surface.axis", axis)?;
        let radius = positive("surface.radius", radius)?;
        let to_cam = camera_pos - center;
        let front = to_cam - axis * to_cam.dot(axis);
        if front.length() <= radius {
            return Err(FieldError::new(
                "surface",
                "the camera must be outside the cylinder and not on its axis line",
            ));
        }
        let half = half_size(sample_size_mm)?;
        if half[0] * 2.0 > 2.0 * std::f64::consts::PI * radius * 1000.0 {
            return Err(FieldError::new(
                "surface.sample_size_mm",
                format!(
                    "{} mm does not fit around a cylinder of radius {} m",
                    half[0] * 2.0,
                    radius
                ),
            ));
        }
        Ok(Self {
            center,
            axis,
            front: front.normalize(),
            side: axis.cross(front.normalize()),
            radius,
            warp,
            half,
        })
    }

    #[inline]
    pub fn hit(&self, o: DVec3, dir: DVec3) -> Option<SurfacePoint> {
        let (center, axis, radius) = (self.center, self.axis, self.radius);
        // |(o + t d − c)⊥|² = r², ⊥ = component perpendicular to the axis.
        let oc = o - center;
        let oc_p = oc - axis * oc.dot(axis);
        let d_p = dir - axis * dir.dot(axis);
        let a = d_p.length_squared();
        let b = 2.0 * oc_p.dot(d_p);
        let c = oc_p.length_squared() - radius * radius;
        let disc = b * b - 4.0 * a * c;
        if a < 1e-18 || disc < 0.0 {
            return None;
        }
        // Nearest root: the cylinder is solid, its back is never seen.
        let t = (-b - disc.sqrt()) / (2.0 * a);
        if t <= 0.0 {
            return None;
        }
        let p = o + dir * t;
        let rel = p - center;
        let along = rel.dot(axis);
        let radial = (rel - axis * along) / radius;
        // f32 atan2 is 2–3× faster; its 1e-7 rad is 4 nm of arc on a 40 mm radius.
        let angle = (radial.dot(self.side) as f32).atan2(radial.dot(self.front) as f32) as f64;
        let arc_mm = angle * radius * 1000.0;
        let along_mm = along * 1000.0;
        if along_mm.abs() > self.half[1] || arc_mm.abs() > self.half[0] {
            return None;
        }
        // e_u = axis × radial points toward increasing arc; (e_u, axis, radial) is
        // right-handed, as is (−axis, e_u, radial).
        let e_u = axis.cross(radial);
        let (x_mm, y_mm, e_x, e_y) = match self.warp {
            CylinderWarp::AlongAxis => (arc_mm, along_mm, e_u, axis),
            CylinderWarp::AroundAxis => (-along_mm, arc_mm, -axis, e_u),
        };
        Some(SurfacePoint {
            position: p,
            x_mm,
            y_mm,
            e_x,
            e_y,
            normal: radial,
        })
    }

    /// The world point at sample coordinates (mm), `None` outside the sample.
    pub fn point_at(&self, x_mm: f64, y_mm: f64) -> Option<SurfacePoint> {
        let (arc_mm, along_mm) = match self.warp {
            CylinderWarp::AlongAxis => (x_mm, y_mm),
            CylinderWarp::AroundAxis => (y_mm, -x_mm),
        };
        if along_mm.abs() > self.half[1] || arc_mm.abs() > self.half[0] {
            return None;
        }
        let angle = arc_mm / (self.radius * 1000.0);
        let radial = self.front * angle.cos() + self.side * angle.sin();
        let e_u = self.axis.cross(radial);
        let (e_x, e_y) = match self.warp {
            CylinderWarp::AlongAxis => (e_u, self.axis),
            CylinderWarp::AroundAxis => (-self.axis, e_u),
        };
        Some(SurfacePoint {
            position: self.center + self.axis * (along_mm * 1e-3) + radial * self.radius,
            x_mm,
            y_mm,
            e_x,
            e_y,
            normal: radial,
        })
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }
}
