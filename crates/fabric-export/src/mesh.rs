//! Triangle meshes that carry the fabric: the scene's own surface (plane or cylinder, exact
//! to nanometres) and a draped cloth. Every vertex carries its fabric coordinates (s, t) in
//! millimetres and the direction of +s, so that texture coordinates and tangents follow the
//! weave exactly as the renderer's ray hits do.

use crate::error::{ExportError, Result};
use fabric_model::scene::Surface;
use fabric_model::PreparedScene;
use glam::DVec3;

/// Largest angle (radians) one segment of a curved surface spans: the chord then departs
/// from the arc by r·(1 − cos 0.0025) ≈ 3·10⁻⁶ r.
const MAX_SEGMENT_ANGLE: f64 = 0.005;

#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// Metres.
    pub positions: Vec<[f64; 3]>,
    /// Unit outward normals.
    pub normals: Vec<[f64; 3]>,
    /// Fabric coordinates (s, t), millimetres, after the weave's in-plane rotation.
    pub fabric_mm: Vec<[f64; 2]>,
    /// Unit direction of increasing s (the texture's u): the tangent.
    pub s_axis: Vec<[f64; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// A grid of `nx × ny` quads through `vertex(i, j)` for i ≤ nx, j ≤ ny.
    fn grid(nx: usize, ny: usize, mut vertex: impl FnMut(usize, usize) -> Vertex) -> Self {
        let mut m = Mesh::default();
        for j in 0..=ny {
            for i in 0..=nx {
                let v = vertex(i, j);
                m.positions.push(v.position.to_array());
                m.normals.push(v.normal.normalize().to_array());
                m.fabric_mm.push(v.fabric_mm);
                m.s_axis.push(v.s_axis.normalize().to_array());
            }
        }
        let at = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
        for j in 0..ny {
            for i in 0..nx {
                // Counter-clockwise seen from the normal's side.
                m.triangles.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
                m.triangles.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
            }
        }
        m
    }

    /// The scene's fabric sample as a mesh: a plane in one quad, a cylinder in segments of at
    /// most [`MAX_SEGMENT_ANGLE`]; fabric coordinates include the weave's rotation.
    pub fn of_surface(scene: &PreparedScene) -> Result<Self> {
        let surface = scene.surface();
        let [w, h] = surface.sample_size_mm();
        let (nx, ny) = match &scene.scene.surface {
            Surface::Plane { .. } => (1, 1),
            Surface::Cylinder { radius, warp, .. } => {
                let arc = match warp {
                    fabric_model::scene::CylinderWarp::AlongAxis => w,
                    fabric_model::scene::CylinderWarp::AroundAxis => h,
                };
                let n = (arc / (radius * 1000.0) / MAX_SEGMENT_ANGLE)
                    .ceil()
                    .max(1.0) as usize;
                match warp {
                    fabric_model::scene::CylinderWarp::AlongAxis => (n, 1),
                    fabric_model::scene::CylinderWarp::AroundAxis => (1, n),
                }
            }
        };
        let r = scene.scene.surface.rotation_deg().to_radians();
        let (c, s) = (r.cos(), r.sin());
        let mut missing = false;
        let mesh = Self::grid(nx, ny, |i, j| {
            // Exactly on the sample's edge, shrunk by a rounding's worth so it stays inside.
            let x = (i as f64 / nx as f64 - 0.5) * w * (1.0 - 1e-12);
            let y = (j as f64 / ny as f64 - 0.5) * h * (1.0 - 1e-12);
            let Some(p) = surface.surface_point_at(x, y) else {
                missing = true;
                return Vertex::default();
            };
            Vertex {
                position: p.position,
                normal: p.normal,
                fabric_mm: [x * c + y * s, -x * s + y * c],
                s_axis: p.e_x * c + p.e_y * s,
            }
        });
        if missing {
            return Err(ExportError::Options(
                "the scene's surface could not be meshed".into(),
            ));
        }
        Ok(mesh)
    }

    /// A curtain of `width_mm × height_mm` hanging in folds, centred at the origin, facing +z,
    /// the warp vertical. Its cross-section is parametrised by arc length (the tangent angle
    /// ψ(a) is a sum of sines), so the surface is developable and its texture coordinates are
    /// exact millimetres of cloth: yarns keep their pitch on every fold.
    pub fn drape(width_mm: f64, height_mm: f64) -> Result<Self> {
        if !(width_mm.is_finite() && height_mm.is_finite() && width_mm > 0.0 && height_mm > 0.0) {
            return Err(ExportError::Options(format!(
                "the cloth size {width_mm} x {height_mm} mm must be positive"
            )));
        }
        let psi = |a: f64| {
            let tau = std::f64::consts::TAU;
            0.9 * (tau * a / 70.0).sin() + 0.35 * (tau * a / 31.0 + 1.0).sin()
        };
        // The cross-section, integrated in steps of ≤ 0.05 mm, sampled every ≤ 0.5 mm.
        let nx = (width_mm / 0.5).ceil() as usize;
        let sub = 10;
        let da = width_mm / (nx * sub) as f64;
        let mut xz = vec![[0.0f64; 2]; nx + 1];
        let (mut x, mut z) = (0.0, 0.0);
        for i in 0..nx {
            for k in 0..sub {
                let a = -0.5 * width_mm + (i * sub + k) as f64 * da + 0.5 * da;
                x += psi(a).cos() * da;
                z += psi(a).sin() * da;
            }
            xz[i + 1] = [x, z];
        }
        let centre = xz[nx / 2];
        let mesh = Self::grid(nx, 1, |i, j| {
            let a = -0.5 * width_mm + i as f64 * width_mm / nx as f64;
            let y = (j as f64 - 0.5) * height_mm;
            let p = psi(a);
            let tangent = DVec3::new(p.cos(), 0.0, p.sin());
            Vertex {
                position: DVec3::new(xz[i][0] - centre[0], y, xz[i][1] - centre[1]) * 1e-3,
                normal: tangent.cross(DVec3::Y),
                fabric_mm: [a, y],
                s_axis: tangent,
            }
        });
        Ok(mesh)
    }

    /// The range of cell coordinates (s·ρ_warp/25.4, t·ρ_weft/25.4) over the vertices.
    pub fn cell_bounds(&self, warp_density: f64, weft_density: f64) -> ([f64; 2], [f64; 2]) {
        let mut u = [f64::INFINITY, f64::NEG_INFINITY];
        let mut v = u;
        for st in &self.fabric_mm {
            let [a, b] = crate::bake::BakedFabric::cell_coordinates(
                warp_density,
                weft_density,
                st[0],
                st[1],
            );
            u = [u[0].min(a), u[1].max(a)];
            v = [v[0].min(b), v[1].max(b)];
        }
        (u, v)
    }
}

#[derive(Clone, Copy, Default)]
struct Vertex {
    position: DVec3,
    normal: DVec3,
    fabric_mm: [f64; 2],
    s_axis: DVec3,
}

#[cfg(test)]
mod tests {
    use super::*;
    use fabric_model::Scene;

    fn length(a: [f64; 3], b: [f64; 3]) -> f64 {
        DVec3::from(a).distance(DVec3::from(b))
    }

    /// Mesh vertices are where the renderer's rays hit the same fabric coordinates.
    #[test]
    fn surface_mesh_matches_ray_hits() {
        let mut sc = Scene::default_cylinder();
        if let Surface::Cylinder { rotation_deg, .. } = &mut sc.surface {
            *rotation_deg = 30.0;
        }
        let ps = sc.prepare().unwrap();
        let m = Mesh::of_surface(&ps).unwrap();
        assert!(m.triangles.len() > 500);
        let mut checked = 0;
        for (i, p) in m.positions.iter().enumerate().step_by(37) {
            let dir = (DVec3::from(*p) - ps.camera_pos).normalize();
            let Some(hit) = ps.hit(dir) else { continue };
            if length(hit.position.to_array(), *p) > 1e-6 {
                continue; // the vertex faces away from the camera
            }
            checked += 1;
            let [s, t] = m.fabric_mm[i];
            assert!((hit.s_mm - s).abs() < 1e-4 && (hit.t_mm - t).abs() < 1e-4);
            assert!(length(hit.frame[0].to_array(), m.s_axis[i]) < 1e-6);
            assert!(length(hit.frame[2].to_array(), m.normals[i]) < 1e-6);
        }
        assert!(checked > 5, "{checked}");
    }

    /// The drape is developable: its texture coordinates are millimetres along the cloth.
    #[test]
    fn drape_keeps_lengths() {
        let m = Mesh::drape(240.0, 300.0).unwrap();
        for tri in &m.triangles {
            for (a, b) in [(tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])] {
                let (a, b) = (a as usize, b as usize);
                let world = length(m.positions[a], m.positions[b]) * 1000.0;
                let (da, db) = (m.fabric_mm[a], m.fabric_mm[b]);
                let fabric = ((da[0] - db[0]).powi(2) + (da[1] - db[1]).powi(2)).sqrt();
                assert!(
                    (world - fabric).abs() < 1e-3 * fabric.max(1.0),
                    "{world} {fabric}"
                );
            }
        }
        for (n, s) in m.normals.iter().zip(&m.s_axis) {
            assert!(DVec3::from(*n).dot(DVec3::from(*s)).abs() < 1e-9);
        }
        assert!(Mesh::drape(0.0, 10.0).is_err());
    }
}
