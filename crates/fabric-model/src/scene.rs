//! Scenes as data (DESIGN.md 3.6): a pinhole camera, a point light (absolute or a phone flash
//! beside the lens), the surface carrying the fabric, and image formation.
//!
//! Scene units are metres; fabric coordinates are millimetres.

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

/// How the warp lies on a cylinder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CylinderWarp {
    /// Warp yarns run along the cylinder axis.
    AlongAxis,
    /// Warp yarns wrap around the cylinder.
    AroundAxis,
}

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

/// Display encoding for 8/16-bit output.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum Encoding {
    Srgb,
    Linear,
    Gamma(f64),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageFormation {
    /// Linear multiplier on radiance.
    #[serde(default = "one")]
    pub exposure: f64,
    /// Sensor saturation: linear values are clamped to [0, clamp]; null disables.
    #[serde(default = "some_one")]
    pub clamp: Option<f64>,
    #[serde(default = "srgb")]
    pub encoding: Encoding,
    /// Gaussian vignetting: gain exp(−r²/2σ²), r in full-resolution pixels from the centre.
    #[serde(default)]
    pub vignette_sigma_px: Option<f64>,
    /// Linear value of pixels that see no fabric.
    #[serde(default)]
    pub background: [f64; 3],
}

fn one() -> f64 {
    1.0
}
fn some_one() -> Option<f64> {
    Some(1.0)
}
fn srgb() -> Encoding {
    Encoding::Srgb
}

impl Default for ImageFormation {
    fn default() -> Self {
        Self {
            exposure: 1.0,
            clamp: Some(1.0),
            encoding: Encoding::Srgb,
            vignette_sigma_px: None,
            background: [0.0; 3],
        }
    }
}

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

#[derive(Clone, Debug)]
enum PreparedSurface {
    Plane {
        center: DVec3,
        e_x: DVec3,
        e_y: DVec3,
        normal: DVec3,
        half: [f64; 2],
    },
    Cylinder {
        center: DVec3,
        axis: DVec3,
        /// Radial direction at arc coordinate 0 (toward the camera).
        front: DVec3,
        /// axis × front: the direction of increasing arc at arc 0.
        side: DVec3,
        radius: f64,
        warp: CylinderWarp,
        half: [f64; 2],
    },
}

/// A validated scene with its derived vectors, ready to trace.
#[derive(Clone, Debug)]
pub struct PreparedScene {
    pub scene: Scene,
    pub camera_pos: DVec3,
    forward: DVec3,
    right: DVec3,
    up: DVec3,
    tan_half_fov: f64,
    pub light_pos: DVec3,
    surface: PreparedSurface,
    rotation: (f64, f64),
}

fn v3(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

fn finite3(name: &str, a: [f64; 3]) -> Result<DVec3, String> {
    if a.iter().all(|x| x.is_finite()) {
        Ok(v3(a))
    } else {
        Err(format!("{name}: {a:?} is not a finite vector"))
    }
}

fn unit(name: &str, a: [f64; 3]) -> Result<DVec3, String> {
    let v = finite3(name, a)?;
    if v.length() < 1e-12 {
        return Err(format!("{name}: {a:?} has zero length"));
    }
    Ok(v.normalize())
}

fn positive(name: &str, v: f64) -> Result<f64, String> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{name}: {v} must be a positive number"))
    }
}

/// Largest image side accepted (a 16k × 16k render is already 3 GB of f32 RGB).
pub const MAX_IMAGE_SIDE: u32 = 16384;

impl Scene {
    pub fn from_json_str(text: &str) -> Result<Self, String> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let s: Scene = serde_path_to_error::deserialize(de).map_err(|e| {
            let p = e.path().to_string();
            if p == "." || p == "?" {
                e.inner().to_string()
            } else {
                format!("{p}: {}", e.inner())
            }
        })?;
        s.prepare()?;
        Ok(s)
    }

    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("scene serialises")
    }

    /// The default capture scene: a 10 cm sample on a cylinder, phone flash (see docs).
    pub fn default_cylinder() -> Self {
        Self::from_json_str(include_str!("../../../assets/scenes/cylinder.json"))
            .expect("bundled scene is valid")
    }

    /// Check the scene and derive the vectors the tracer needs.
    pub fn prepare(&self) -> Result<PreparedScene, String> {
        let c = &self.camera;
        let camera_pos = finite3("camera.position", c.position)?;
        let target = finite3("camera.target", c.target)?;
        let forward = unit(
            "camera.target - camera.position",
            (target - camera_pos).to_array(),
        )?;
        let up_hint = unit("camera.up", c.up)?;
        let right = forward.cross(up_hint);
        if right.length() < 1e-9 {
            return Err("camera.up: parallel to the viewing direction".into());
        }
        let right = right.normalize();
        let up = right.cross(forward);
        if !(c.fov_y_deg.is_finite() && c.fov_y_deg > 0.0 && c.fov_y_deg < 179.0) {
            return Err(format!(
                "camera.fov_y_deg: {} is out of range (0, 179)",
                c.fov_y_deg
            ));
        }
        for (n, v) in [("camera.width", c.width), ("camera.height", c.height)] {
            if v == 0 || v > MAX_IMAGE_SIDE {
                return Err(format!("{n}: {v} is out of range [1, {MAX_IMAGE_SIDE}]"));
            }
        }
        let l = &self.light;
        let light_pos = match (l.position, l.flash_offset) {
            (Some(p), None) => finite3("light.position", p)?,
            (None, Some(o)) => {
                let o = finite3("light.flash_offset", o)?;
                camera_pos + right * o.x + up * o.y + forward * o.z
            }
            _ => return Err("light: give exactly one of \"position\" or \"flash_offset\"".into()),
        };
        if !(l.intensity.is_finite() && l.intensity >= 0.0) {
            return Err(format!(
                "light.intensity: {} must be a non-negative number",
                l.intensity
            ));
        }
        let im = &self.image;
        positive("image.exposure", im.exposure)?;
        if let Some(cl) = im.clamp {
            positive("image.clamp", cl)?;
        }
        if let Encoding::Gamma(g) = im.encoding {
            positive("image.encoding.gamma", g)?;
        }
        if let Some(s) = im.vignette_sigma_px {
            positive("image.vignette_sigma_px", s)?;
        }
        if im.background.iter().any(|b| !(b.is_finite() && *b >= 0.0)) {
            return Err(format!(
                "image.background: {:?} must be non-negative",
                im.background
            ));
        }
        let (surface, rot) = match &self.surface {
            Surface::Plane {
                center,
                normal,
                warp_direction,
                sample_size_mm,
                rotation_deg,
            } => {
                let center = finite3("surface.center", *center)?;
                let normal = unit("surface.normal", *normal)?;
                let wd = finite3("surface.warp_direction", *warp_direction)?;
                let e_y = wd - normal * wd.dot(normal);
                if e_y.length() < 1e-9 {
                    return Err("surface.warp_direction: parallel to the normal".into());
                }
                let e_y = e_y.normalize();
                let e_x = e_y.cross(normal);
                let half = half_size(sample_size_mm)?;
                (
                    PreparedSurface::Plane {
                        center,
                        e_x,
                        e_y,
                        normal,
                        half,
                    },
                    *rotation_deg,
                )
            }
            Surface::Cylinder {
                center,
                axis,
                radius,
                warp,
                sample_size_mm,
                rotation_deg,
            } => {
                let center = finite3("surface.center", *center)?;
                let axis = unit("surface.axis", *axis)?;
                let radius = positive("surface.radius", *radius)?;
                let to_cam = camera_pos - center;
                let front = to_cam - axis * to_cam.dot(axis);
                if front.length() <= radius {
                    return Err(
                        "surface: the camera must be outside the cylinder and not on its axis line"
                            .into(),
                    );
                }
                let half = half_size(sample_size_mm)?;
                if half[0] * 2.0 > 2.0 * std::f64::consts::PI * radius * 1000.0 {
                    return Err(format!(
                        "surface.sample_size_mm: {} mm does not fit around a cylinder of radius {} m",
                        half[0] * 2.0,
                        radius
                    ));
                }
                (
                    PreparedSurface::Cylinder {
                        center,
                        axis,
                        front: front.normalize(),
                        side: axis.cross(front.normalize()),
                        radius,
                        warp: *warp,
                        half,
                    },
                    *rotation_deg,
                )
            }
        };
        if !rot.is_finite() {
            return Err("surface.rotation_deg: must be finite".into());
        }
        let r = rot.to_radians();
        Ok(PreparedScene {
            scene: self.clone(),
            camera_pos,
            forward,
            right,
            up,
            tan_half_fov: (c.fov_y_deg.to_radians() * 0.5).tan(),
            light_pos,
            surface,
            rotation: (r.cos(), r.sin()),
        })
    }
}

fn half_size(s: &[f64; 2]) -> Result<[f64; 2], String> {
    positive("surface.sample_size_mm[0]", s[0])?;
    positive("surface.sample_size_mm[1]", s[1])?;
    Ok([s[0] * 0.5, s[1] * 0.5])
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
        let w = self.width() as f64;
        let h = self.height() as f64;
        let aspect = w / h;
        let x = (2.0 * px / w - 1.0) * self.tan_half_fov * aspect;
        let y = (1.0 - 2.0 * py / h) * self.tan_half_fov;
        (self.forward + self.right * x + self.up * y).normalize()
    }

    /// Trace a ray from the camera; `None` where it misses the fabric sample.
    pub fn hit(&self, dir: DVec3) -> Option<FabricHit> {
        let o = self.camera_pos;
        let (x_mm, y_mm, e_x, e_y, n, p) = match &self.surface {
            PreparedSurface::Plane {
                center,
                e_x,
                e_y,
                normal,
                half,
            } => {
                let denom = dir.dot(*normal);
                if denom >= -1e-12 {
                    return None; // parallel, or seen from behind
                }
                let t = (*center - o).dot(*normal) / denom;
                if t <= 0.0 {
                    return None;
                }
                let p = o + dir * t;
                let d = p - *center;
                let (x, y) = (d.dot(*e_x) * 1000.0, d.dot(*e_y) * 1000.0);
                if x.abs() > half[0] || y.abs() > half[1] {
                    return None;
                }
                (x, y, *e_x, *e_y, *normal, p)
            }
            PreparedSurface::Cylinder {
                center,
                axis,
                front,
                side,
                radius,
                warp,
                half,
            } => {
                // |(o + t d − c)⊥|² = r², ⊥ = component perpendicular to the axis.
                let oc = o - *center;
                let oc_p = oc - *axis * oc.dot(*axis);
                let d_p = dir - *axis * dir.dot(*axis);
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
                let rel = p - *center;
                let along = rel.dot(*axis);
                let radial = (rel - *axis * along) / *radius;
                // f32 atan2 is 2–3× faster; its 1e-7 rad is 4 nm of arc on a 40 mm radius.
                let angle = (radial.dot(*side) as f32).atan2(radial.dot(*front) as f32) as f64;
                let arc_mm = angle * radius * 1000.0;
                let along_mm = along * 1000.0;
                if along_mm.abs() > half[1] || arc_mm.abs() > half[0] {
                    return None;
                }
                // e_u = axis × radial points toward increasing arc; (e_u, axis, radial) is
                // right-handed, as is (−axis, e_u, radial).
                let e_u = axis.cross(radial);
                match warp {
                    CylinderWarp::AlongAxis => (arc_mm, along_mm, e_u, *axis, radial, p),
                    CylinderWarp::AroundAxis => (-along_mm, arc_mm, -*axis, e_u, radial, p),
                }
            }
        };
        // In-plane rotation of the weave within the sample.
        let (c, s) = self.rotation;
        let s_dir = e_x * c + e_y * s;
        let t_dir = -e_x * s + e_y * c;
        Some(FabricHit {
            position: p,
            s_mm: x_mm * c + y_mm * s,
            t_mm: -x_mm * s + y_mm * c,
            frame: [s_dir, t_dir, n],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane_scene() -> Scene {
        Scene::from_json_str(include_str!("../../../assets/scenes/plane.json")).unwrap()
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
        assert!(ps.hit(-ps.forward).is_none());
        // The image corners look past the cylinder's silhouette.
        assert!(ps.hit(ps.ray(0.5, ps.height() as f64 / 2.0)).is_none());
    }

    #[test]
    fn bad_scenes_are_refused() {
        let good = plane_scene().to_json_pretty();
        let edit = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
            f(&mut v);
            Scene::from_json_str(&v.to_string()).unwrap_err()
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
}
