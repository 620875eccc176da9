//! Registration: where was the phone? On a cylinder scene, find the sample's left and right
//! silhouette edges in the photo and solve the camera's distance, sideways offset and roll
//! so that the scene's own silhouette lands on them (the cylinder's radius is known, so the
//! edges' separation fixes the distance). A photo where no silhouette is found keeps the scene
//! as given, with a warning.

use crate::photo::Photo;
use fabric_model::scene::Surface;
use fabric_model::Scene;
use glam::DVec3;
use serde::Serialize;

/// Working resolution of the edge search (pixels across the photo's square).
const EDGE_SIDE: u32 = 256;
/// Horizontal bands whose silhouette points are measured.
const BANDS: usize = 24;

/// The camera correction found (or not).
#[derive(Clone, Debug, Serialize)]
pub struct Registration {
    pub found: bool,
    /// Camera moved toward the fabric (negative) or away, millimetres.
    pub distance_change_mm: f64,
    /// Camera-to-fabric distance after registration, millimetres.
    pub distance_mm: f64,
    /// Camera moved to the right of the image, millimetres.
    pub sideways_mm: f64,
    /// Camera roll about the viewing direction, degrees (counter-clockwise in the image).
    pub roll_deg: f64,
    /// RMS distance of the measured silhouette points to the solved silhouette, photo pixels.
    pub edge_rms_px: f64,
    /// Silhouette points used.
    pub edge_points: usize,
    /// Why registration was not applied.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
}

/// The scene with its camera moved `dz` mm back along its view direction, `dx` mm to its right
/// and rolled by `roll_deg` (the target moves along: the phone is translated, not turned).
pub fn moved_camera(scene: &Scene, dz_mm: f64, dx_mm: f64, roll_deg: f64) -> Scene {
    let mut s = scene.clone();
    let cam = &scene.camera;
    let pos = DVec3::from(cam.position);
    let target = DVec3::from(cam.target);
    let fwd = (target - pos).normalize();
    let right = fwd.cross(DVec3::from(cam.up)).normalize();
    let up = right.cross(fwd);
    let shift = -fwd * (dz_mm * 1e-3) + right * (dx_mm * 1e-3);
    let r = roll_deg.to_radians();
    // Rolling the camera counter-clockwise turns the scene clockwise in the image.
    let new_up = up * r.cos() - right * r.sin();
    s.camera.position = (pos + shift).to_array();
    s.camera.target = (target + shift).to_array();
    s.camera.up = new_up.to_array();
    s
}

/// Distance from the camera to the nearest fabric point along its view direction, mm.
fn fabric_distance_mm(scene: &Scene) -> Option<f64> {
    let ps = scene.prepare().ok()?;
    let (w, h) = (ps.width() as f64, ps.height() as f64);
    let hit = ps.hit(ps.ray(w * 0.5, h * 0.5))?;
    Some((hit.position - ps.camera_pos).length() * 1e3)
}

/// Silhouette x positions (in `EDGE_SIDE` pixels) on the band rows, for a scene: left and
/// right, `None` where the row shows no edge (the fabric fills or misses the row).
fn model_edges(scene: &Scene, rows: &[f64]) -> Option<Vec<[Option<f64>; 2]>> {
    let mut s = scene.clone();
    s.camera.width = EDGE_SIDE;
    s.camera.height = EDGE_SIDE;
    let ps = s.prepare().ok()?;
    let n = EDGE_SIDE as f64;
    let covered = |x: f64, y: f64| ps.hit(ps.ray(x, y)).is_some();
    let cx = n * 0.5;
    Some(
        rows.iter()
            .map(|&y| {
                if !covered(cx, y) {
                    return [None, None];
                }
                let edge = |outside: f64| {
                    if covered(outside, y) {
                        return None;
                    }
                    let (mut a, mut b) = (outside, cx);
                    for _ in 0..30 {
                        let m = 0.5 * (a + b);
                        if covered(m, y) {
                            b = m
                        } else {
                            a = m
                        }
                    }
                    Some(0.5 * (a + b))
                };
                [edge(0.0), edge(n)]
            })
            .collect(),
    )
}

/// The strongest colour step near `guess` along one band's profile, with sub-pixel position,
/// or `None` when the step does not stand out of the texture.
fn find_step(profile: &[[f64; 3]], guess: f64, reach: f64) -> Option<f64> {
    const K: usize = 5;
    let n = profile.len();
    let lo = ((guess - reach).floor().max(K as f64)) as usize;
    let hi = ((guess + reach).ceil() as usize).min(n - K);
    if hi <= lo + 2 {
        return None;
    }
    let step = |x: usize| -> f64 {
        (0..3)
            .map(|c| {
                let l: f64 = profile[x - K..x].iter().map(|p| p[c]).sum::<f64>() / K as f64;
                let r: f64 = profile[x..x + K].iter().map(|p| p[c]).sum::<f64>() / K as f64;
                (l - r).abs()
            })
            .sum()
    };
    let scores: Vec<f64> = (lo..hi).map(step).collect();
    let (imax, &best) = scores
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    let mut sorted = scores.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let level: f64 = profile.iter().map(|p| p.iter().sum::<f64>()).sum::<f64>() / n as f64;
    if best < 3.0 * median || best < 0.02 * level.max(1e-3) || best < 1e-3 {
        return None;
    }
    // Parabola through the peak and its neighbours. A step at x sits between pixels x−1 and x.
    let off = if imax > 0 && imax + 1 < scores.len() {
        let (a, b, c) = (scores[imax - 1], scores[imax], scores[imax + 1]);
        let d = a - 2.0 * b + c;
        if d < 0.0 {
            (0.5 * (a - c) / d).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    Some((lo + imax) as f64 + off)
}

/// Solve the camera from the photo's silhouette; returns the registered scene (the input scene
/// on failure) and what was found. `scene` is at the photo's resolution.
pub fn register(photo: &Photo, scene: &Scene) -> (Scene, Registration) {
    let nominal = fabric_distance_mm(scene).unwrap_or(f64::NAN);
    let fail = |why: &str| {
        (
            scene.clone(),
            Registration {
                found: false,
                distance_change_mm: 0.0,
                distance_mm: nominal,
                sideways_mm: 0.0,
                roll_deg: 0.0,
                edge_rms_px: f64::NAN,
                edge_points: 0,
                warning: Some(why.to_string()),
            },
        )
    };
    if !matches!(scene.surface, Surface::Cylinder { .. }) {
        return fail("the scene's surface is not a cylinder: no silhouette to register on");
    }
    let n = EDGE_SIDE as f64;
    let small = photo.area_resample([0.0, 0.0, photo.side as f64, photo.side as f64], EDGE_SIDE);
    // Band rows over the middle 70 % of the height (the sample's ends may enter the frame).
    let rows: Vec<f64> = (0..BANDS)
        .map(|b| n * (0.15 + 0.7 * (b as f64 + 0.5) / BANDS as f64))
        .collect();
    let band_h = 0.7 * n / BANDS as f64;
    let Some(nominal_edges) = model_edges(scene, &rows) else {
        return fail("the scene cannot be traced");
    };
    let reach = 0.12 * n;
    let mut points: Vec<(usize, usize, f64)> = Vec::new(); // (row, side, x)
    for (b, &y) in rows.iter().enumerate() {
        let (y0, y1) = ((y - band_h * 0.5) as u32, ((y + band_h * 0.5) as u32).min(EDGE_SIDE));
        let mut profile = vec![[0.0f64; 3]; EDGE_SIDE as usize];
        for yy in y0..y1 {
            for (x, p) in profile.iter_mut().enumerate() {
                let v = small[(yy * EDGE_SIDE) as usize + x];
                for c in 0..3 {
                    p[c] += v[c] as f64 / (y1 - y0) as f64;
                }
            }
        }
        for side in 0..2 {
            let Some(guess) = nominal_edges[b][side] else {
                continue;
            };
            if let Some(x) = find_step(&profile, guess, reach) {
                points.push((b, side, x));
            }
        }
    }
    if per_side(&points, 0) < 6 || per_side(&points, 1) < 6 {
        return fail("no cylinder silhouette was found in the photo; the scene's camera is used as given");
    }
    // Gauss–Newton on (dz, dx, roll) with numeric derivatives; outliers dropped once.
    let residuals = |q: &[f64; 3], pts: &[(usize, usize, f64)]| -> Option<Vec<f64>> {
        let edges = model_edges(&moved_camera(scene, q[0], q[1], q[2]), &rows)?;
        pts.iter()
            .map(|&(b, s, x)| edges[b][s].map(|m| m - x))
            .collect()
    };
    let mut q = [0.0f64; 3];
    let steps = [0.5, 0.2, 0.2];
    for round in 0..2 {
        for _ in 0..10 {
            let Some(r0) = residuals(&q, &points) else {
                return fail("the silhouette solve left the scene");
            };
            let mut jac = vec![[0.0f64; 3]; r0.len()];
            for k in 0..3 {
                let mut qk = q;
                qk[k] += steps[k];
                let Some(rk) = residuals(&qk, &points) else {
                    return fail("the silhouette solve left the scene");
                };
                for i in 0..r0.len() {
                    jac[i][k] = (rk[i] - r0[i]) / steps[k];
                }
            }
            let mut a = [[0.0f64; 3]; 3];
            let mut g = [0.0f64; 3];
            for (row, r) in jac.iter().zip(&r0) {
                for i in 0..3 {
                    g[i] += row[i] * r;
                    for j in 0..3 {
                        a[i][j] += row[i] * row[j];
                    }
                }
            }
            for (i, ai) in a.iter_mut().enumerate() {
                ai[i] *= 1.0 + 1e-6;
                ai[i] += 1e-9;
            }
            let Some(d) = solve3(a, g) else { break };
            for k in 0..3 {
                q[k] -= d[k];
            }
            if d.iter().zip(&steps).all(|(d, s)| d.abs() < 1e-3 * s) {
                break;
            }
        }
        if round == 0 {
            let Some(r) = residuals(&q, &points) else {
                return fail("the silhouette solve left the scene");
            };
            let mut abs: Vec<f64> = r.iter().map(|v| v.abs()).collect();
            abs.sort_by(f64::total_cmp);
            let cut = (3.0 * abs[abs.len() / 2]).max(0.75);
            points = points
                .into_iter()
                .zip(r)
                .filter(|(_, r)| r.abs() <= cut)
                .map(|(p, _)| p)
                .collect();
            if per_side(&points, 0) < 6 || per_side(&points, 1) < 6 {
                return fail("the silhouette points disagree; the scene's camera is used as given");
            }
        }
    }
    let Some(r) = residuals(&q, &points) else {
        return fail("the silhouette solve left the scene");
    };
    let scale = photo.side as f64 / n;
    let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt() * scale;
    let registered = moved_camera(scene, q[0], q[1], q[2]);
    let dist = fabric_distance_mm(&registered).unwrap_or(f64::NAN);
    let plausible = q.iter().all(|v| v.is_finite())
        && q[0].abs() < 0.5 * nominal
        && q[1].abs() < 0.3 * nominal
        && q[2].abs() < 20.0
        && rms < 2.0 * scale;
    let reg = Registration {
        found: plausible,
        distance_change_mm: q[0],
        distance_mm: dist,
        sideways_mm: q[1],
        roll_deg: q[2],
        edge_rms_px: rms,
        edge_points: points.len(),
        warning: None,
    };
    if !plausible {
        let (s, mut r) = fail("the silhouette found does not fit the cylinder; the scene's camera is used as given");
        r.edge_rms_px = rms;
        return (s, r);
    }
    (registered, reg)
}

fn per_side(points: &[(usize, usize, f64)], side: usize) -> usize {
    points.iter().filter(|p| p.1 == side).count()
}

fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&a);
    if !(d.abs() > 1e-300) {
        return None;
    }
    let mut x = [0.0; 3];
    for (k, xk) in x.iter_mut().enumerate() {
        let mut m = a;
        for i in 0..3 {
            m[i][k] = b[i];
        }
        *xk = det(&m) / d;
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fabric_model::{render, FabricParams, RenderSettings};

    fn photo_from(scene: &Scene, background: [f64; 3]) -> Photo {
        let mut s = scene.clone();
        s.image.background = background;
        let ps = s.prepare().unwrap();
        let img = render(
            &FabricParams::example_twill(),
            &ps,
            &RenderSettings::full(&ps, 2, 1),
            None,
        )
        .unwrap();
        Photo::from_linear(ps.width(), img.rgb)
    }

    fn nominal(side: u32) -> Scene {
        let mut s = Scene::default_cylinder();
        s.camera.width = side;
        s.camera.height = side;
        s
    }

    #[test]
    fn recovers_distance_offset_and_roll() {
        let scene = nominal(512);
        for (dz, dx, roll, bg) in [
            (-10.0, 3.0, 0.0, [0.0; 3]),
            (10.0, -4.0, 2.0, [0.3, 0.5, 0.2]),
            (0.0, 0.0, 0.0, [0.9, 0.9, 0.9]),
        ] {
            let photo = photo_from(&moved_camera(&scene, dz, dx, roll), bg);
            let (_, reg) = register(&photo, &scene);
            assert!(reg.found, "{reg:?}");
            assert!((reg.distance_change_mm - dz).abs() < 1.0, "{dz} {reg:?}");
            assert!((reg.sideways_mm - dx).abs() < 0.4, "{dx} {reg:?}");
            assert!((reg.roll_deg - roll).abs() < 0.4, "{roll} {reg:?}");
        }
    }

    #[test]
    fn no_silhouette_falls_back_with_a_warning() {
        let scene = nominal(512);
        let grey = Photo::from_linear(512, vec![[0.2; 3]; 512 * 512]);
        let (s, reg) = register(&grey, &scene);
        assert!(!reg.found && reg.warning.is_some());
        assert_eq!(s, scene);
    }
}
