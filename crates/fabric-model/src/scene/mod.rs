//! Scenes as data: a pinhole camera ([`camera`]), a point light ([`light`]), the surface
//! carrying the fabric ([`shape`]) and image formation ([`film`]), one file each, as pbrt-v4
//! splits them. A scene is JSON; [`Scene::prepare`] validates it once and derives what the
//! tracer needs.
//!
//! Scene units are metres; fabric coordinates are millimetres.

mod camera;
pub(crate) mod check;
mod film;
mod light;
pub mod shape;

pub use crate::limits::MAX_IMAGE_SIDE;
pub use camera::{Camera, PreparedCamera};
pub use film::{Encoding, ImageFormation};
pub use light::Light;
pub use shape::{CylinderWarp, PreparedSurface, Surface, SurfacePoint};

use crate::error::{FieldError, ModelError};
use glam::DVec3;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub camera: Camera,
    pub light: Light,
    pub surface: Surface,
    #[serde(default)]
    pub image: ImageFormation,
}

/// A ray hit on the fabric: fabric coordinates and the local macro frame.
#[derive(Clone, Copy, Debug)]
pub struct FabricHit {
    pub position: DVec3,
    pub s_mm: f64,
    pub t_mm: f64,
    /// Fabric s axis, t axis and macro normal (right-handed: s × t = n).
    pub frame: [DVec3; 3],
}

impl FabricHit {
    /// A world direction in the local (s, t, n) frame.
    pub fn to_local(&self, w: DVec3) -> [f64; 3] {
        [
            w.dot(self.frame[0]),
            w.dot(self.frame[1]),
            w.dot(self.frame[2]),
        ]
    }
}

/// A validated scene with its derived vectors, ready to trace.
#[derive(Clone, Debug)]
pub struct PreparedScene {
    pub scene: Scene,
    pub camera_pos: DVec3,
    pub camera: PreparedCamera,
    pub light_pos: DVec3,
    surface: PreparedSurface,
    rotation: (f64, f64),
}

impl Scene {
    pub fn from_json_str(text: &str) -> Result<Self, ModelError> {
        let s: Scene = crate::json::parse(
            text,
            "a scene file",
            &[
                ("schema_version", "a parameter file"),
                ("count", "a dataset description"),
            ],
        )?;
        s.prepare()?;
        Ok(s)
    }

    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("scene serialises")
    }

    /// The default capture scene: a 10 cm sample on a cylinder, phone flash (see docs).
    pub fn default_cylinder() -> Self {
        Self::from_json_str(include_str!("../../../../assets/scenes/cylinder.json"))
            .expect("bundled scene is valid")
    }

    /// Check the scene and derive the vectors the tracer needs.
    pub fn prepare(&self) -> Result<PreparedScene, ModelError> {
        let camera = self.camera.prepare()?;
        let light_pos = self.light.position_for(&camera)?;
        self.image.validate()?;
        let surface = self.surface.prepare(camera.position)?;
        let rot = self.surface.rotation_deg();
        if !rot.is_finite() {
            return Err(FieldError::new("surface.rotation_deg", "must be finite").into());
        }
        let r = rot.to_radians();
        Ok(PreparedScene {
            scene: self.clone(),
            camera_pos: camera.position,
            camera,
            light_pos,
            surface,
            rotation: (r.cos(), r.sin()),
        })
    }
}

impl PreparedScene {
    pub fn width(&self) -> u32 {
        self.scene.camera.width
    }
    pub fn height(&self) -> u32 {
        self.scene.camera.height
    }

    /// The camera ray through a continuous full-resolution image position (pixels, y down).
    pub fn ray(&self, px: f64, py: f64) -> DVec3 {
        self.camera.ray(px, py)
    }

    pub fn surface(&self) -> &PreparedSurface {
        &self.surface
    }

    /// The image position (pixels) where sample coordinates (mm, before the weave's rotation)
    /// are seen, `None` outside the sample or where that point faces away or is hidden.
    pub fn pixel_at(&self, x_mm: f64, y_mm: f64) -> Option<(f64, f64)> {
        let p = self.surface.point_at(x_mm, y_mm)?;
        let (px, py) = self.camera.project(p)?;
        // Visible only if the ray through that pixel hits this very point.
        let sp = self.surface.hit(self.camera_pos, self.ray(px, py))?;
        ((sp.position - p).length() < 1e-6).then_some((px, py))
    }

    /// Trace a ray from the camera; `None` where it misses the fabric sample.
    pub fn hit(&self, dir: DVec3) -> Option<FabricHit> {
        let sp = self.surface.hit(self.camera_pos, dir)?;
        // In-plane rotation of the weave within the sample.
        let (c, s) = self.rotation;
        let s_dir = sp.e_x * c + sp.e_y * s;
        let t_dir = -sp.e_x * s + sp.e_y * c;
        Some(FabricHit {
            position: sp.position,
            s_mm: sp.x_mm * c + sp.y_mm * s,
            t_mm: -sp.x_mm * s + sp.y_mm * c,
            frame: [s_dir, t_dir, sp.normal],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::check::v3;
    use super::*;

    fn plane_scene() -> Scene {
        Scene::from_json_str(include_str!("../../../../assets/scenes/plane.json")).unwrap()
    }

    #[test]
    fn bundled_scenes_load() {
        let c = Scene::default_cylinder().prepare().unwrap();
        let p = plane_scene().prepare().unwrap();
        assert!(c.width() > 0 && p.width() > 0);
    }

    #[test]
    fn ray_cylinder_hit_is_on_the_surface() {
        let sc = Scene::default_cylinder();
        let ps = sc.prepare().unwrap();
        let (center, axis, radius) = match sc.surface {
            Surface::Cylinder {
                center,
                axis,
                radius,
                ..
            } => (v3(center), v3(axis).normalize(), radius),
            _ => unreachable!(),
        };
        let mut hits = 0;
        for i in 0..33 {
            for j in 0..33 {
                let px = (i as f64 + 0.5) / 33.0 * ps.width() as f64;
                let py = (j as f64 + 0.5) / 33.0 * ps.height() as f64;
                let d = ps.ray(px, py);
                if let Some(h) = ps.hit(d) {
                    hits += 1;
                    let rel = h.position - center;
                    let perp = rel - axis * rel.dot(axis);
                    assert!((perp.length() - radius).abs() < 1e-12);
                    // Frame: orthonormal, right-handed, normal outward and facing the camera.
                    let [s, t, n] = h.frame;
                    assert!((s.cross(t) - n).length() < 1e-12);
                    assert!((n - perp / radius).length() < 1e-12);
                    assert!(n.dot(ps.camera_pos - h.position) > 0.0);
                }
            }
        }
        assert!(hits > 33 * 33 / 3, "{hits}");
    }

    #[test]
    fn centre_pixel_maps_to_sample_centre() {
        for sc in [Scene::default_cylinder(), plane_scene()] {
            let ps = sc.prepare().unwrap();
            let d = ps.ray(ps.width() as f64 / 2.0, ps.height() as f64 / 2.0);
            let h = ps.hit(d).expect("centre ray hits");
            assert!(
                h.s_mm.abs() < 1e-9 && h.t_mm.abs() < 1e-9,
                "{} {}",
                h.s_mm,
                h.t_mm
            );
        }
    }

    #[test]
    fn plane_mapping_is_metric_and_rotates() {
        let mut sc = plane_scene();
        let ps = sc.prepare().unwrap();
        // Shoot at a known point of the plane: 10 mm along the warp from the centre.
        let (center, wd) = match &sc.surface {
            Surface::Plane {
                center,
                warp_direction,
                ..
            } => (v3(*center), v3(*warp_direction).normalize()),
            _ => unreachable!(),
        };
        let target = center + wd * 0.01;
        let h = ps.hit((target - ps.camera_pos).normalize()).unwrap();
        assert!((h.t_mm - 10.0).abs() < 1e-9 && h.s_mm.abs() < 1e-9);
        if let Surface::Plane { rotation_deg, .. } = &mut sc.surface {
            *rotation_deg = 90.0;
        }
        let ps = sc.prepare().unwrap();
        let h = ps.hit((target - ps.camera_pos).normalize()).unwrap();
        assert!(
            (h.s_mm - 10.0).abs() < 1e-9 && h.t_mm.abs() < 1e-9,
            "{} {}",
            h.s_mm,
            h.t_mm
        );
    }

    #[test]
    fn cylinder_arc_length_is_exact() {
        let sc = Scene::default_cylinder();
        let ps = sc.prepare().unwrap();
        let (center, axis, radius) = match sc.surface {
            Surface::Cylinder {
                center,
                axis,
                radius,
                ..
            } => (v3(center), v3(axis).normalize(), radius),
            _ => unreachable!(),
        };
        let front = {
            let tc = ps.camera_pos - center;
            (tc - axis * tc.dot(axis)).normalize()
        };
        let side = axis.cross(front);
        let ang = 0.3f64;
        let p = center + (front * ang.cos() + side * ang.sin()) * radius + axis * 0.012;
        let h = ps.hit((p - ps.camera_pos).normalize()).unwrap();
        assert!((h.s_mm - ang * radius * 1000.0).abs() < 1e-5);
        assert!((h.t_mm - 12.0).abs() < 1e-9);
    }

    #[test]
    fn misses_and_coverage_edges() {
        let ps = Scene::default_cylinder().prepare().unwrap();
        // Straight up and away from everything.
        assert!(ps.hit(-ps.camera.forward).is_none());
        // The image corners look past the cylinder's silhouette.
        assert!(ps.hit(ps.ray(0.5, ps.height() as f64 / 2.0)).is_none());
    }

    #[test]
    fn bad_scenes_are_refused() {
        let good = plane_scene().to_json_pretty();
        let edit = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
            f(&mut v);
            Scene::from_json_str(&v.to_string())
                .unwrap_err()
                .to_string()
        };
        assert!(edit(&|v| v["camera"]["fov_y_deg"] = 0.0.into()).contains("fov"));
        assert!(edit(&|v| v["camera"]["width"] = 0.into()).contains("width"));
        assert!(
            edit(&|v| v["light"]["position"] = serde_json::json!([0, 0, 1]))
                .contains("exactly one")
        );
        assert!(
            edit(&|v| v["surface"]["normal"] = serde_json::json!([0, 0, 0]))
                .contains("zero length")
        );
        assert!(edit(&|v| v["surface"]["type"] = "sphere".into()).contains("sphere"));
        assert!(edit(&|v| v["camera"]["lens"] = 1.into()).contains("unknown field"));
        assert!(edit(&|v| v["surface"]["radius"] = 1.into()).contains("unknown field"));
        assert!(
            edit(&|v| v["image"]["encoding"] = serde_json::json!({"gamma": -1.0}))
                .contains("gamma")
        );
    }

    #[test]
    fn surface_points_carry_the_hit_frame() {
        for ps in [
            Scene::default_cylinder().prepare().unwrap(),
            plane_scene().prepare().unwrap(),
        ] {
            for (px, py) in [(256.3, 256.1), (300.0, 100.5), (180.2, 400.9)] {
                let h = ps.surface.hit(ps.camera_pos, ps.ray(px, py)).unwrap();
                let p = ps.surface.surface_point_at(h.x_mm, h.y_mm).unwrap();
                // The hit's f32 atan2 (cylinder.rs) moves it by nanometres.
                assert!((p.position - h.position).length() < 1e-7);
                for (a, b) in [(p.e_x, h.e_x), (p.e_y, h.e_y), (p.normal, h.normal)] {
                    assert!((a - b).length() < 1e-6, "{a} vs {b}");
                }
            }
            let [w, h] = ps.surface.sample_size_mm();
            assert!(ps.surface.surface_point_at(w * 0.5 + 1.0, 0.0).is_none());
            assert!(ps.surface.surface_point_at(0.0, h * 0.5 - 1.0).is_some());
        }
    }

    #[test]
    fn pixel_at_inverts_hit() {
        for ps in [
            Scene::default_cylinder().prepare().unwrap(),
            plane_scene().prepare().unwrap(),
        ] {
            let mut seen = 0;
            for (px, py) in [(256.3, 256.1), (300.0, 100.5), (180.2, 400.9), (20.0, 30.0)] {
                let Some(hit) = ps.surface.hit(ps.camera_pos, ps.ray(px, py)) else {
                    continue;
                };
                seen += 1;
                let (qx, qy) = ps.pixel_at(hit.x_mm, hit.y_mm).unwrap();
                // The hit uses an f32 atan2 (see cylinder.rs): 1e-4 px is 3 nm here.
                assert!(
                    (qx - px).abs() < 1e-4 && (qy - py).abs() < 1e-4,
                    "{px},{py} -> {qx},{qy}"
                );
            }
            assert!(seen >= 3);
            // Outside the sample.
            assert!(ps.pixel_at(1e4, 0.0).is_none());
        }
    }
}
