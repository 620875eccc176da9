//! Registration: where was the phone? On a cylinder scene, find the sample's left and right
//! silhouette edges in the photo and solve the camera's distance, sideways offset and roll
//! so that the scene's own silhouette lands on them (the cylinder's radius is known, so the
//! edges' separation fixes the distance). A photo where no silhouette is found keeps the scene
//! as given, with a warning.

use crate::photo::Photo;
use fabric_model::scene::Surface;
use fabric_model::Scene;
use fabric_model::{render_cached, RenderSettings, SampleGeometry};
use glam::DVec3;
use serde::Serialize;

/// Working resolution of the edge search (pixels across the photo's square), at most: a
/// millimetre of camera distance moves the edges by a third of a pixel at this size.
const EDGE_SIDE: u32 = 1024;
/// Resolution at which edges are found (yarns average out).
const COARSE_SIDE: u32 = 256;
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
fn model_edges(scene: &Scene, rows: &[f64], side: u32) -> Option<Vec<[Option<f64>; 2]>> {
    let mut s = scene.clone();
    s.camera.width = side;
    s.camera.height = side;
    let ps = s.prepare().ok()?;
    let n = side as f64;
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

/// The silhouette edge near `guess` along one band's profile (channel sums), with sub-pixel
/// position, or `None` when no edge stands out. `left`: fabric to the right of the edge.
///
/// The strongest jump between neighbouring pixels marks the edge (a grazing fabric is dim,
/// but it still jumps from the background; the shading inside only ramps). The position
/// within the pixel comes from the partial coverage of the edge pixels: the fabric "mass"
/// between the background level and the extrapolated fabric level.
fn find_edge(profile: &[f64], guess: f64, reach: f64, left: bool) -> Option<f64> {
    let n = profile.len() as i64;
    // Work as if the fabric is to the right: mirror right edges.
    let at = |i: i64| -> f64 {
        let i = i.clamp(0, n - 1);
        if left {
            profile[i as usize]
        } else {
            profile[(n - 1 - i) as usize]
        }
    };
    let g = if left { guess } else { n as f64 - guess };
    let lo = ((g - reach).floor() as i64).max(6);
    let hi = ((g + reach).ceil() as i64).min(n - 4);
    if hi <= lo + 2 {
        return None;
    }
    // Jump between pixel x−1 and x, over a two-pixel gap to tolerate a partial pixel.
    let jump = |x: i64| (at(x + 1) - at(x - 2)).abs();
    let (x, best) = (lo..hi)
        .map(|x| (x, jump(x)))
        .max_by(|a, b| a.1.total_cmp(&b.1))?;
    let mut jumps: Vec<f64> = (lo..hi).map(jump).collect();
    jumps.sort_by(f64::total_cmp);
    let median = jumps[jumps.len() / 2];
    let level: f64 = profile.iter().sum::<f64>() / n as f64;
    let bg = (at(x - 6) + at(x - 5) + at(x - 4) + at(x - 3)) / 4.0;
    let fab = 2.0 * at(x + 2) - at(x + 3);
    let contrast = fab - bg;
    if best < 2.0 * median || contrast.abs() < 0.02 * level.max(1e-3) || best < 1e-3 {
        return None;
    }
    // Covered pixels among x−2..=x+1, from the fabric mass.
    let mass: f64 = (x - 2..=x + 1)
        .map(|i| ((at(i) - bg) / contrast).clamp(0.0, 1.0))
        .sum();
    let edge = (x + 2) as f64 - mass;
    Some(if left { edge } else { n as f64 - edge })
}

/// The grey fabric of the edge templates.
fn template_params() -> fabric_model::FabricParams {
    fabric_model::FabricParams::defaults(fabric_model::params::PatternSpec::Builtin(
        fabric_model::BuiltinPattern::Plain,
    ))
}

/// The shift δ (fine pixels) that best maps the template's edge at `edge` onto the photo's
/// edge found near `x`: least squares of photo ≈ a + A·template(· − δ) over a window that
/// starts on the background side and ends inside the fabric.
fn match_shift(
    photo: &[f64],
    tpl: &[f64],
    x: f64,
    edge: f64,
    reach: f64,
    left: bool,
) -> Option<f64> {
    let n = photo.len() as i64;
    let tat = |v: f64| {
        let i = v.floor() as i64;
        let t = v - i as f64;
        let g = |j: i64| tpl[j.clamp(0, n - 1) as usize];
        g(i) * (1.0 - t) + g(i + 1) * t
    };
    let guess = x - edge;
    let span = 2.0 * reach;
    // Window in photo pixels around the photo edge: mostly fabric side.
    let (a, b) = if left {
        ((x - reach) as i64, (x + span) as i64)
    } else {
        ((x - span) as i64, (x + reach) as i64)
    };
    let (a, b) = (a.max(0), b.min(n));
    if b - a < 8 {
        return None;
    }
    let cost = |d: f64| -> f64 {
        let (mut st, mut stt, mut sp, mut spt, mut spp) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let m = (b - a) as f64;
        for i in a..b {
            let t = tat(i as f64 - d);
            let p = photo[i as usize];
            st += t;
            stt += t * t;
            sp += p;
            spt += p * t;
            spp += p * p;
        }
        let var_t = stt - st * st / m;
        if var_t <= 1e-12 {
            return f64::MAX;
        }
        let cov = spt - sp * st / m;
        spp - sp * sp / m - cov * cov / var_t
    };
    let mut best = (f64::MAX, guess);
    let steps = 80;
    for i in 0..=steps {
        let d = guess - reach + 2.0 * reach * i as f64 / steps as f64;
        let c = cost(d);
        if c < best.0 {
            best = (c, d);
        }
    }
    let h = reach / steps as f64;
    let (mut lo, mut hi) = (best.1 - h, best.1 + h);
    for _ in 0..30 {
        let (c, d) = (hi - 0.618 * (hi - lo), lo + 0.618 * (hi - lo));
        if cost(c) < cost(d) {
            hi = d
        } else {
            lo = c
        }
    }
    Some(0.5 * (lo + hi))
}

/// How far from its silhouette the template is read, in [`match_shift`]'s reaches: its
/// window (a reach to the background side, two to the fabric's) at shifts within a reach
/// of the guess reads the template within three reaches of the edge (and a pixel to
/// interpolate); four leave a margin.
const STRIP_REACH: f64 = 4.0;

/// The edge template: `fabric` rendered at 1 sample per pixel only where [`match_shift`]
/// reads it, a strip around each side's silhouette points over the bands' rows (`bands`,
/// as fractions of the height), black elsewhere. The strips' pixels are the whole image's
/// render bit for bit (`SampleGeometry::of_pixels`), at about a fifth of its samples.
fn edge_strips(
    fabric: &fabric_model::FabricParams,
    ps: &fabric_model::PreparedScene,
    edges: &[[Option<f64>; 2]],
    bands: (f64, f64),
    margin: f64,
) -> Option<Vec<[f32; 3]>> {
    let st = RenderSettings::full(ps, 1, 5);
    let (w, h) = (st.width, st.height);
    let mut img = vec![[0.0f32; 3]; (w * h) as usize];
    let y0 = (bands.0 * h as f64).floor().max(0.0) as u32;
    let y1 = ((bands.1 * h as f64).ceil() + 1.0).min(h as f64) as u32;
    for s in 0..2 {
        let xs: Vec<f64> = edges.iter().filter_map(|e| e[s]).collect();
        if xs.is_empty() || y1 <= y0 {
            continue;
        }
        let lo = xs.iter().cloned().fold(f64::MAX, f64::min);
        let hi = xs.iter().cloned().fold(f64::MIN, f64::max);
        let x0 = (lo - margin).floor().max(0.0) as u32;
        let x1 = (hi + margin).ceil().min(w as f64) as u32;
        if x1 <= x0 {
            continue;
        }
        let part = SampleGeometry::of_pixels(ps, &st, (x0, y0, x1, y1)).ok()?;
        let strip = render_cached(fabric, ps, &part, None).ok()?;
        let sw = x1 - x0;
        for j in 0..y1 - y0 {
            for i in 0..sw {
                img[((y0 + j) * w + x0 + i) as usize] = strip.rgb[(j * sw + i) as usize];
            }
        }
    }
    Some(img)
}

/// Solve the camera from the photo's silhouette; returns the registered scene (the input scene
/// on failure) and what was found. `scene` is at the photo's resolution.
pub fn register(photo: &Photo, scene: &Scene) -> (Scene, Registration) {
    register_with(photo, scene, &template_params())
}

/// [`register`] with `fabric` as the edge templates' fabric (its limb shades as the photo's
/// does where `fabric` is the photo's).
pub fn register_with(
    photo: &Photo,
    scene: &Scene,
    fabric: &fabric_model::FabricParams,
) -> (Scene, Registration) {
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
    // Edges are found at a coarse size, where the yarns average out, and placed at a fine
    // one from the partial coverage of the pixels around them.
    let side = EDGE_SIDE.min(photo.side);
    let coarse = COARSE_SIDE.min(side);
    let n = side as f64;
    let k = n / coarse as f64;
    let full = [0.0, 0.0, photo.side as f64, photo.side as f64];
    let (fine_img, coarse_img) = (
        photo.area_resample(full, side),
        photo.area_resample(full, coarse),
    );
    // Band rows over the middle 70 % of the height (the sample's ends may enter the frame).
    let rows: Vec<f64> = (0..BANDS)
        .map(|b| n * (0.15 + 0.7 * (b as f64 + 0.5) / BANDS as f64))
        .collect();
    let band_h = 0.7 / BANDS as f64;
    let Some(nominal_edges) = model_edges(scene, &rows, side) else {
        return fail("the scene cannot be traced");
    };
    let profile = |img: &[[f32; 3]], size: u32, y_frac: f64| -> Vec<f64> {
        let y0 = ((y_frac - band_h * 0.5) * size as f64) as u32;
        let y1 = (((y_frac + band_h * 0.5) * size as f64) as u32).clamp(y0 + 1, size);
        let mut p = vec![0.0f64; size as usize];
        for yy in y0..y1 {
            for (x, v) in p.iter_mut().enumerate() {
                let q = img[(yy * size) as usize + x];
                *v += (q[0] + q[1] + q[2]) as f64 / (y1 - y0) as f64;
            }
        }
        p
    };
    let mut coarse_points: Vec<(usize, usize, f64)> = Vec::new(); // (row, side, x at `side`)
    let fine_profiles: Vec<Vec<f64>> = rows
        .iter()
        .map(|&y| profile(&fine_img, side, y / n))
        .collect();
    for (b, &y) in rows.iter().enumerate() {
        let pc = profile(&coarse_img, coarse, y / n);
        for s in 0..2 {
            let Some(guess) = nominal_edges[b][s] else {
                continue;
            };
            if let Some(xc) = find_edge(&pc, guess / k, 0.12 * coarse as f64, s == 0) {
                coarse_points.push((b, s, xc * k));
            }
        }
    }
    // Place each edge by matching the photo's profile around it with the profile of a
    // render under the current camera (a grey fabric): the dim ramp of a grazing fabric then
    // biases nothing, since the template has it too.
    type Templates = (Vec<Vec<f64>>, Vec<[Option<f64>; 2]>);
    let reach = 3.0 * k;
    let template = |sc: &Scene| -> Option<Templates> {
        let mut t = sc.clone();
        t.camera.width = side;
        t.camera.height = side;
        t.image.background = [0.0; 3];
        let ps = t.prepare().ok()?;
        let edges = model_edges(sc, &rows, side)?;
        let bands = (
            rows[0] / n - band_h * 0.5,
            rows[BANDS - 1] / n + band_h * 0.5,
        );
        let img = edge_strips(fabric, &ps, &edges, bands, STRIP_REACH * reach)?;
        let profiles = rows.iter().map(|&y| profile(&img, side, y / n)).collect();
        Some((profiles, edges))
    };
    let place = |sc: &Scene| -> Option<Vec<(usize, usize, f64)>> {
        let (tp, te) = template(sc)?;
        Some(
            coarse_points
                .iter()
                .filter_map(|&(b, s, xc)| {
                    let e = te[b][s]?;
                    let d = match_shift(&fine_profiles[b], &tp[b], xc, e, reach, s == 0)?;
                    Some((b, s, e + d))
                })
                .collect(),
        )
    };
    let Some(mut points) = place(scene) else {
        return fail("the scene cannot be traced");
    };
    if per_side(&points, 0) < 6 || per_side(&points, 1) < 6 {
        return fail(
            "no cylinder silhouette was found in the photo; the scene's camera is used as given",
        );
    }
    // Gauss–Newton on (dz, dx, roll) with numeric derivatives; outliers dropped once.
    let residuals = |q: &[f64; 3], pts: &[(usize, usize, f64)]| -> Option<Vec<f64>> {
        let edges = model_edges(&moved_camera(scene, q[0], q[1], q[2]), &rows, side)?;
        pts.iter()
            .map(|&(b, s, x)| edges[b][s].map(|m| m - x))
            .collect()
    };
    let mut q = [0.0f64; 3];
    let steps = [0.5, 0.2, 0.2];
    // Edges found on the texture instead of the silhouette: drop what the nominal camera
    // puts far off before solving (a real offset moves all points together, so the median
    // absorbs it).
    {
        let Some(r) = residuals(&q, &points) else {
            return fail("the silhouette solve left the scene");
        };
        let mut sorted = r.clone();
        sorted.sort_by(f64::total_cmp);
        let med = sorted[sorted.len() / 2];
        let mut dev: Vec<f64> = r.iter().map(|v| (v - med).abs()).collect();
        dev.sort_by(f64::total_cmp);
        let cut = (4.0 * dev[dev.len() / 2]).max(2.0 * k) + 0.1 * n * 0.05;
        points = points
            .into_iter()
            .zip(r)
            .filter(|(_, r)| (r - med).abs() <= cut)
            .map(|(p, _)| p)
            .collect();
        if per_side(&points, 0) < 6 || per_side(&points, 1) < 6 {
            return fail("the silhouette points disagree; the scene's camera is used as given");
        }
    }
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
            // Bounded steps: a bad point must not throw the camera across the room.
            let limit = [5.0, 5.0, 3.0];
            let d: [f64; 3] = std::array::from_fn(|i| d[i].clamp(-limit[i], limit[i]));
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
            // Templates under the solved camera: their ramps now match the photo's.
            let keep: Vec<(usize, usize)> = points.iter().map(|p| (p.0, p.1)).collect();
            let Some(again) = place(&moved_camera(scene, q[0], q[1], q[2])) else {
                return fail("the silhouette solve left the scene");
            };
            points = again
                .into_iter()
                .filter(|p| keep.contains(&(p.0, p.1)))
                .collect();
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
        let (s, mut r) = fail(
            "the silhouette found does not fit the cylinder; the scene's camera is used as given",
        );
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
    if d.is_nan() || d.abs() <= 1e-300 {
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
        let scene = nominal(1024);
        for (dz, dx, roll, bg) in [
            (-10.0, 3.0, 0.0, [0.0; 3]),
            (10.0, -4.0, 2.0, [0.3, 0.5, 0.2]),
            (0.0, 0.0, 0.0, [0.9, 0.9, 0.9]),
        ] {
            let photo = photo_from(&moved_camera(&scene, dz, dx, roll), bg);
            let (_, reg) = register(&photo, &scene);
            assert!(reg.found, "{reg:?}");
            eprintln!("{dz} {dx} {roll}: {reg:?}");
            assert!((reg.distance_change_mm - dz).abs() < 0.6, "{dz} {reg:?}");
            assert!((reg.sideways_mm - dx).abs() < 0.2, "{dx} {reg:?}");
            assert!((reg.roll_deg - roll).abs() < 0.2, "{roll} {reg:?}");
        }
    }

    /// The photo's own fabric as the template: its limb darkens as the photo's does, and the
    /// camera lands nearer the truth, its silhouette points closer to the solved one.
    #[test]
    fn the_photos_fabric_registers_better_than_the_grey_template() {
        let scene = nominal(1024);
        let mut dark = FabricParams::example_twill();
        for y in [&mut dark.warp, &mut dark.weft] {
            y.diffuse = y.diffuse.map(|v| v * 0.4);
            y.roughness *= 0.5;
        }
        for fabric in [FabricParams::example_twill(), dark] {
            let mut s = scene.clone();
            s.image.background = [0.0; 3];
            let ps = s.prepare().unwrap();
            let img = render(&fabric, &ps, &RenderSettings::full(&ps, 4, 1), None).unwrap();
            let photo = Photo::from_linear(1024, img.rgb);
            let (_, grey) = register(&photo, &scene);
            let (_, own) = register_with(&photo, &scene, &fabric);
            assert!(grey.found && own.found);
            assert!(own.edge_rms_px < grey.edge_rms_px, "{grey:?} {own:?}");
            let (g, o) = (grey.distance_change_mm.abs(), own.distance_change_mm.abs());
            assert!(o < g && o < 0.05, "{grey:?} {own:?}");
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
