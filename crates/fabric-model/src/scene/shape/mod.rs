//! The surfaces that carry the fabric. Each shape maps a camera ray to a point with fabric
//! coordinates (before the weave's in-plane rotation) and its macro frame; a new surface
//! (a mesh, say) is a new file here and one variant of [`Surface`].

mod cylinder;
mod plane;

pub use cylinder::{CylinderWarp, PreparedCylinder};
pub use plane::PreparedPlane;

use crate::error::FieldError;
use glam::DVec3;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase", deny_unknown_fields)]
pub enum Surface {
    Plane {
        center: [f64; 3],
        normal: [f64; 3],
        /// Direction of the warp yarns (projected into the plane).
        warp_direction: [f64; 3],
        /// Sample size (across the warp, along the warp), millimetres.
        sample_size_mm: [f64; 2],
        /// In-plane rotation of the weave inside the sample, degrees.
        #[serde(default)]
        rotation_deg: f64,
    },
    Cylinder {
        /// A point on the axis, at the sample's middle.
        center: [f64; 3],
        axis: [f64; 3],
        radius: f64,
        warp: CylinderWarp,
        /// Sample size (around the axis as arc length, along the axis), millimetres.
        sample_size_mm: [f64; 2],
        #[serde(default)]
        rotation_deg: f64,
    },
}

/// Where a ray meets a surface: sample coordinates (mm, before the weave rotation), the
/// sample's axes there and the outward normal.
#[derive(Clone, Copy, Debug)]
pub struct SurfacePoint {
    pub position: DVec3,
    pub x_mm: f64,
    pub y_mm: f64,
    pub e_x: DVec3,
    pub e_y: DVec3,
    pub normal: DVec3,
}

/// A validated surface, ready to intersect.
#[derive(Clone, Debug)]
pub enum PreparedSurface {
    Plane(PreparedPlane),
    Cylinder(PreparedCylinder),
}

impl Surface {
    /// The in-plane rotation of the weave, degrees.
    pub fn rotation_deg(&self) -> f64 {
        match self {
            Surface::Plane { rotation_deg, .. } | Surface::Cylinder { rotation_deg, .. } => {
                *rotation_deg
            }
        }
    }

    /// Check the surface (the camera position matters: a cylinder must be seen from outside).
    pub fn prepare(&self, camera_pos: DVec3) -> Result<PreparedSurface, FieldError> {
        Ok(match self {
            Surface::Plane {
                center,
                normal,
                warp_direction,
                sample_size_mm,
                ..
            } => PreparedSurface::Plane(PreparedPlane::new(
                *center,
                *normal,
                *warp_direction,
                sample_size_mm,
            )?),
            Surface::Cylinder {
                center,
                axis,
                radius,
                warp,
                sample_size_mm,
                ..
            } => PreparedSurface::Cylinder(PreparedCylinder::new(
                *center,
                *axis,
                *radius,
                *warp,
                sample_size_mm,
                camera_pos,
            )?),
        })
    }
}

impl PreparedSurface {
    /// The world point at sample coordinates (mm, before the weave rotation), `None`
    /// outside the sample: the inverse of [`hit`](Self::hit).
    pub fn point_at(&self, x_mm: f64, y_mm: f64) -> Option<DVec3> {
        self.surface_point_at(x_mm, y_mm).map(|p| p.position)
    }

    /// The point at sample coordinates with its frame, as [`hit`](Self::hit) gives it there:
    /// what a mesh of the surface (the export) is built from.
    pub fn surface_point_at(&self, x_mm: f64, y_mm: f64) -> Option<SurfacePoint> {
        match self {
            PreparedSurface::Plane(p) => p.point_at(x_mm, y_mm),
            PreparedSurface::Cylinder(c) => c.point_at(x_mm, y_mm),
        }
    }

    /// The sample's size (mm) across and along the warp, before the weave's rotation.
    pub fn sample_size_mm(&self) -> [f64; 2] {
        let h = match self {
            PreparedSurface::Plane(p) => p.half,
            PreparedSurface::Cylinder(c) => c.half,
        };
        [h[0] * 2.0, h[1] * 2.0]
    }

    /// Intersect the ray `o + t·dir`; `None` where it misses the sample.
    #[inline]
    pub fn hit(&self, o: DVec3, dir: DVec3) -> Option<SurfacePoint> {
        match self {
            PreparedSurface::Plane(p) => p.hit(o, dir),
            PreparedSurface::Cylinder(c) => c.hit(o, dir),
        }
    }
}

/// Half the sample size, each side checked positive.
pub(crate) fn half_size(s: &[f64; 2]) -> Result<[f64; 2], FieldError> {
    super::check::positive("surface.sample_size_mm[0]", s[0])?;
    super::check::positive("surface.sample_size_mm[1]", s[1])?;
    Ok([s[0] * 0.5, s[1] * 0.5])
}
