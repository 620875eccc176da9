//! The yarn lattice's phase across the photo: the densities, and the camera's distance,
//! from where the model's yarns line up with the photo's, crop by crop.
//!
//! The loss's texture term compares band energies, which do not see a yarn's position, and
//! its low-frequency term does not resolve yarns: neither pins a density below a few tenths
//! of a percent, yet in a view other than the capture's a density off by 0.2 % moves every
//! yarn far from the centre, and the novel-view error of most held-out fits was mostly that
//! (docs/results.md, "where the novel-view error comes from"). Here the model's crop is lined
//! up with the photo's ([`crate::crop_align`]) at crops away from the centre: at each crop
//! centre `p` with offset `o`, the photo shows the yarn lattice point the model shows at
//! `p + o`, whose lattice coordinates (u = s · ρ_warp / 25.4, v = t · ρ_weft / 25.4) the
//! model's scene gives by tracing that pixel. The densities, the camera's distance and the
//! lattice's phase are then solved by least squares so that the model's lattice at every
//! `p` is the one observed there: a density scales the lattice coordinates linearly with
//! the distance from the centre, the camera's distance moves the cylinder's foreshortening
//! toward its limbs, which is what tells the two apart on a cylinder.
//!
//! The offsets are found within [`crate::crop_align::ALIGN_RANGE_PX`] of where the model
//! puts the crop, so the crops go out in rounds ([`REACHES`]), each solved before the next:
//! near the centre a density off by 1 % moves a crop by a pixel or two; once corrected, the
//! next reach sees what is left.

use crate::crop_align::crop_offset;
use crate::error::Result;
use crate::photo::Photo;
use crate::register::moved_camera;
use fabric_model::render::{RenderSettings, Window};
use fabric_model::yarn::MM_PER_INCH;
use fabric_model::{FabricParams, PreparedScene, Scene, SensorClamp};
use rayon::prelude::*;
use serde::Serialize;

/// Distances of the crops from the photo's centre, as fractions of its side, one round each.
pub const REACHES: [f64; 4] = [0.0625, 0.167, 0.29, 0.4];

/// The nearest reach tried where the first of [`REACHES`] does not line up: the first
/// reach's crops take a density error of about 1.5 % (3 pixels at 192 from the centre at
/// 3072²); at a quarter of that reach, 6 %. On held-out photos 37 and 43 the refinement had
/// moved a weft density 2.5 % and 4.4 % off, and no round stood (docs/results.md).
const MIN_REACH: f64 = REACHES[0] / 4.0;

/// The most a round may move a density from where the stage started (relative): the
/// nearest crops take about 6 %, so a solution farther off is one the crops do not
/// determine. On a striped render (`scripts/eval-colours.sh`, seed 8008, photo 10) a
/// round's solve put the weft at 2 · 10⁻⁶⁴ yarns per inch, and the next round's render
/// ended the fit with an error.
const MAX_DENSITY_CHANGE: f64 = 0.1;

/// Side of each crop, as a fraction of the photo's side (96 pixels at 3072²).
const CROP_FRACTION: f64 = 1.0 / 32.0;

/// Samples per pixel of each crop's renders.
const CROP_SPP: u32 = 2;

/// The camera's distance is solved only where the crops reach this far from the centre
/// across the cylinder (a fraction of the side): nearer, its foreshortening is a density.
const DISTANCE_REACH: f64 = 0.25;

/// The camera's moves stand only where the crops give its distance this well (mm): the
/// silhouette gives it to 0.1–0.6 mm, and on the held-out renders the phase's densities
/// came out worse than the registration's wherever the error was above this (photos 6 and
/// 29: 0.57 and 1.1 mm, the limbs' crops lost; docs/results.md).
pub const MAX_DISTANCE_SE_MM: f64 = 0.2;

/// A crop's lattice coordinates may disagree with the solution by at most this (yarns)
/// for a round to stand: more is a crop lined up a yarn or a repeat away.
const MAX_RESIDUAL_YARNS: f64 = 0.15;

/// What the lattice's phase gave.
#[derive(Clone, Debug, Serialize)]
pub struct PhaseFit {
    /// Warp and weft densities, yarns per inch.
    pub densities: [f64; 2],
    /// The camera moved back along its view by this much (mm), and that move's standard
    /// error from the crops' scatter (NaN where no round tried). Where the error is above
    /// [`MAX_DISTANCE_SE_MM`] the camera stays (`distance_solved` false).
    pub distance_change_mm: f64,
    pub distance_se_mm: f64,
    pub distance_solved: bool,
    /// The camera moved right (mm, along the image's x) where the distance was solved: a
    /// sideways error the silhouette leaves looks, across a cylinder, much like a distance
    /// (docs/results.md).
    pub sideways_change_mm: f64,
    /// Crops lined up in the last round that stood, and their RMS disagreement (yarns).
    pub crops: usize,
    pub rms_yarns: f64,
    /// Rounds that stood: of [`REACHES`], and any nearer ones tried first.
    pub rounds: usize,
}

/// The observed lattice coordinates at one crop centre.
struct Observation {
    pixel: [f64; 2],
    uv: [f64; 2],
}

/// Densities and camera distance from the lattice's phase, starting from `p` in `scene`
/// (at the photo's resolution, the clamp at gain 1 in `clamp`); `None` where not even the
/// first round's crops line up.
pub fn phase_fit(
    photo: &Photo,
    scene: &Scene,
    clamp: Option<f64>,
    p: &FabricParams,
    gain: f64,
    seed: u64,
) -> Result<Option<PhaseFit>> {
    let cylinder = matches!(scene.surface, fabric_model::scene::Surface::Cylinder { .. });
    let mut state = Solution {
        densities: [p.warp.density, p.weft.density],
        dz_mm: 0.0,
        dx_mm: 0.0,
        phase: [0.0; 2],
    };
    let mut best: Option<PhaseFit> = None;
    // Every round's observations stand: what the photo shows at a pixel does not depend on
    // the model that found it.
    let mut obs: Vec<Observation> = Vec::new();
    let start = [p.warp.density, p.weft.density];
    let mut reaches: Vec<f64> = REACHES.iter().rev().copied().collect();
    let mut rounds = 0;
    while let Some(reach) = reaches.pop() {
        let moved = moved_camera(scene, state.dz_mm, state.dx_mm, 0.0);
        let ps = moved.prepare()?;
        let mut q = p.clone();
        q.warp.density = state.densities[0];
        q.weft.density = state.densities[1];
        let seen = observe(photo, &ps, clamp, &q, gain, seed, reach)?;
        let kept = obs.len();
        // The centre is seen once.
        let centre = obs.first().map(|o| o.pixel);
        obs.extend(seen.into_iter().filter(|o| Some(o.pixel) != centre));
        let mut with_distance = cylinder && reach >= DISTANCE_REACH;
        let mut solved = solve_robust(scene, &mut obs, kept, &state, with_distance)?;
        let mut attempted_se = f64::NAN;
        if let Some((_, fit)) = solved.as_ref().filter(|_| with_distance) {
            attempted_se = fit.distance_se_mm;
            if !(attempted_se <= MAX_DISTANCE_SE_MM) {
                // The limbs' crops did not pin the camera: the registration's stands.
                with_distance = false;
                solved = solve_robust(scene, &mut obs, kept, &state, false)?;
            }
        }
        let stands = solved.as_ref().is_some_and(|(next, fit)| {
            fit.worst <= MAX_RESIDUAL_YARNS && within_reach(&next.densities, &start)
        });
        let Some((next, fit)) = solved.filter(|_| stands) else {
            obs.truncate(kept);
            if best.is_none() && reach / 2.0 >= MIN_REACH {
                // Nothing stood yet: the densities may be off by more than this reach's
                // crops can take. Half the reach, then this one again.
                reaches.extend([reach, reach / 2.0]);
                continue;
            }
            break;
        };
        rounds += 1;
        state = next;
        best = Some(PhaseFit {
            densities: state.densities,
            distance_change_mm: state.dz_mm,
            sideways_change_mm: state.dx_mm,
            distance_se_mm: if attempted_se.is_nan() {
                best.as_ref().map_or(f64::NAN, |b| b.distance_se_mm)
            } else {
                attempted_se
            },
            distance_solved: with_distance || best.as_ref().is_some_and(|b| b.distance_solved),
            crops: obs.len(),
            rms_yarns: fit.rms,
            rounds,
        });
    }
    Ok(best)
}

/// Whether every density of a round's solution is finite and within [`MAX_DENSITY_CHANGE`]
/// of the densities the stage started from.
fn within_reach(densities: &[f64; 2], start: &[f64; 2]) -> bool {
    densities
        .iter()
        .zip(start)
        .all(|(d, s)| (d / s - 1.0).abs() <= MAX_DENSITY_CHANGE)
}

/// The unknowns: densities, the camera's move back and right, and the lattice's phase at
/// the origin.
#[derive(Clone, Copy, Debug)]
struct Solution {
    densities: [f64; 2],
    dz_mm: f64,
    dx_mm: f64,
    phase: [f64; 2],
}

/// The lattice coordinates the photo shows at the crops `reach` (fraction of the side)
/// from the centre (and at the centre), by lining the model's crops up with the photo's.
fn observe(
    photo: &Photo,
    ps: &PreparedScene,
    clamp: Option<f64>,
    p: &FabricParams,
    gain: f64,
    seed: u64,
    reach: f64,
) -> Result<Vec<Observation>> {
    let side = photo.side as f64;
    let n = ((side * CROP_FRACTION).round() as u32).max(16);
    let c = side / 2.0;
    let d = (reach * side).round();
    let centres = [[0.0, 0.0], [d, 0.0], [-d, 0.0], [0.0, d], [0.0, -d]];
    // The crops side by side: each is a few renders of 96² pixels, too small to keep two
    // cores busy alone; each is lined up as it would be alone, and they are kept in order.
    let seen: Vec<Option<Observation>> = centres
        .par_iter()
        .map(|&[dx, dy]| {
            let (x0, y0) = (
                (c + dx - n as f64 / 2.0).round(),
                (c + dy - n as f64 / 2.0).round(),
            );
            if x0 < 0.0 || y0 < 0.0 || x0 + n as f64 > side || y0 + n as f64 > side {
                return Ok(None);
            }
            let window = Window {
                x0,
                y0,
                x1: x0 + n as f64,
                y1: y0 + n as f64,
            };
            let corners = [
                [x0, y0],
                [window.x1, y0],
                [x0, window.y1],
                [window.x1, window.y1],
            ];
            if corners.iter().any(|&[x, y]| ps.hit(ps.ray(x, y)).is_none()) {
                return Ok(None);
            }
            let st = RenderSettings {
                window,
                width: n,
                height: n,
                spp: CROP_SPP,
                seed: seed ^ 0x1a77,
                clamp: clamp.map(|level| SensorClamp {
                    level: level / gain.max(1e-12),
                    per_sample: false,
                }),
            };
            let target = photo_crop(photo, [x0 as u32, y0 as u32], n);
            let Some(o) = crop_offset(p, ps, &st, &target)? else {
                return Ok(None);
            };
            let centre = [x0 + n as f64 / 2.0, y0 + n as f64 / 2.0];
            Ok(lattice_at(
                ps,
                p.warp.density,
                p.weft.density,
                [centre[0] + o.offset[0], centre[1] + o.offset[1]],
            )
            .map(|uv| Observation { pixel: centre, uv }))
        })
        .collect::<Result<_>>()?;
    Ok(seen.into_iter().flatten().collect())
}

/// The photo's `n`² pixels from `origin`, linear RGB in f64, row-major.
pub fn photo_crop(photo: &Photo, origin: [u32; 2], n: u32) -> Vec<[f64; 3]> {
    (0..n * n)
        .map(|k| {
            photo
                .at(origin[0] + k % n, origin[1] + k / n)
                .map(|v| v as f64)
        })
        .collect()
}

/// The model's lattice coordinates (u, v) seen at a pixel.
fn lattice_at(ps: &PreparedScene, warp: f64, weft: f64, px: [f64; 2]) -> Option<[f64; 2]> {
    let h = ps.hit(ps.ray(px[0], px[1]))?;
    Some([h.s_mm * warp / MM_PER_INCH, h.t_mm * weft / MM_PER_INCH])
}

/// Gauss–Newton on the observations: the lattice coordinates `state` predicts at each crop
/// centre against those observed. Returns the solution, the RMS and the largest residual
/// (yarns); `None` where the crops do not determine it.
///
/// With `with_distance`, the camera's move back and its move sideways are unknowns too. A
/// sideways move is, about the cylinder's axis, a turn of the lattice (its phase) and a pan
/// of the view; the pan shifts the lattice coordinates by an amount that grows toward both
/// limbs alike, where the distance's foreshortening grows with opposite signs. Left out, the
/// silhouette's sideways error of 0.05–0.1 mm went into the distance: 0.2–0.4 mm, and as
/// much in the densities (held-out photos 20, 21, 34; docs/results.md).
fn solve(
    scene: &Scene,
    obs: &[Observation],
    start: &Solution,
    with_distance: bool,
) -> Result<Option<(Solution, Fit)>> {
    // Sample coordinates (mm) of each crop centre, in the scene with the camera moved.
    let coords = |dz: f64, dx: f64| -> Result<Option<Vec<[f64; 2]>>> {
        let ps = moved_camera(scene, dz, dx, 0.0).prepare()?;
        Ok(obs
            .iter()
            .map(|o| {
                ps.hit(ps.ray(o.pixel[0], o.pixel[1]))
                    .map(|h| [h.s_mm, h.t_mm])
            })
            .collect())
    };
    // Unknowns: ln of each density's scale, the two phases, the camera's moves (mm).
    let unknowns = if with_distance { 6 } else { 4 };
    if obs.len() * 2 < unknowns + 2 {
        return Ok(None);
    }
    // Residuals (yarns) and their Jacobian rows at `x`.
    let linearise = |x: &Solution| -> Result<Option<(Vec<f64>, Vec<Vec<f64>>)>> {
        let h = 0.01;
        let Some(st0) = coords(x.dz_mm, x.dx_mm)? else {
            return Ok(None);
        };
        let mut moves = Vec::new();
        if with_distance {
            for (dz, dx) in [(x.dz_mm + h, x.dx_mm), (x.dz_mm, x.dx_mm + h)] {
                match coords(dz, dx)? {
                    Some(v) => moves.push(v),
                    None => return Ok(None),
                }
            }
        }
        let (mut res, mut rows) = (Vec::new(), Vec::new());
        for (k, o) in obs.iter().enumerate() {
            for a in 0..2 {
                let scale = x.densities[a] / MM_PER_INCH;
                let u = st0[k][a] * scale;
                res.push(u + x.phase[a] - o.uv[a]);
                let mut row = vec![0.0; unknowns];
                row[a] = u;
                row[2 + a] = 1.0;
                for (m, st1) in moves.iter().enumerate() {
                    row[4 + m] = (st1[k][a] - st0[k][a]) / h * scale;
                }
                rows.push(row);
            }
        }
        Ok(Some((res, rows)))
    };
    let mut x = *start;
    for _ in 0..4 {
        let Some((res, rows)) = linearise(&x)? else {
            return Ok(None);
        };
        let (jtj, jtr) = normal_equations(&res, &rows);
        let Some(step) = solve_linear(jtj, jtr) else {
            return Ok(None);
        };
        x = Solution {
            densities: [
                x.densities[0] * (-step[0]).exp(),
                x.densities[1] * (-step[1]).exp(),
            ],
            phase: [x.phase[0] - step[2], x.phase[1] - step[3]],
            dz_mm: if with_distance {
                x.dz_mm - step[4]
            } else {
                x.dz_mm
            },
            dx_mm: if with_distance {
                x.dx_mm - step[5]
            } else {
                x.dx_mm
            },
        };
    }
    let Some((res, rows)) = linearise(&x)? else {
        return Ok(None);
    };
    let rms = (res.iter().map(|r| r * r).sum::<f64>() / res.len() as f64).sqrt();
    let worst = res.iter().fold(0.0f64, |m, r| m.max(r.abs()));
    // The camera's standard error: the residuals' variance times its diagonal entry of
    // (JᵀJ)⁻¹.
    let distance_se_mm = if with_distance && res.len() > unknowns {
        let (jtj, _) = normal_equations(&res, &rows);
        let mut e = vec![0.0; unknowns];
        e[4] = 1.0;
        let variance = res.iter().map(|r| r * r).sum::<f64>() / (res.len() - unknowns) as f64;
        solve_linear(jtj, e).map_or(f64::INFINITY, |c| (variance * c[4]).sqrt())
    } else {
        f64::NAN
    };
    Ok(Some((
        x,
        Fit {
            rms,
            worst,
            distance_se_mm,
        },
    )))
}

/// JᵀJ and Jᵀr of residuals `res` with Jacobian rows `rows`.
fn normal_equations(res: &[f64], rows: &[Vec<f64>]) -> (Vec<Vec<f64>>, Vec<f64>) {
    let n = rows.first().map_or(0, Vec::len);
    let mut jtj = vec![vec![0.0; n]; n];
    let mut jtr = vec![0.0; n];
    for (r, row) in res.iter().zip(rows) {
        for i in 0..n {
            jtr[i] += row[i] * r;
            for j in 0..n {
                jtj[i][j] += row[i] * row[j];
            }
        }
    }
    (jtj, jtr)
}

/// How well a solution explains the observations (yarns), and the camera's standard error.
struct Fit {
    rms: f64,
    worst: f64,
    distance_se_mm: f64,
}

/// [`solve`], dropping the worst of the observations after the first `kept` one at a time
/// while the largest residual is above [`MAX_RESIDUAL_YARNS`]: a crop lined up a yarn or a
/// repeat away stands out.
fn solve_robust(
    scene: &Scene,
    obs: &mut Vec<Observation>,
    kept: usize,
    state: &Solution,
    with_distance: bool,
) -> Result<Option<(Solution, Fit)>> {
    let mut solved = solve(scene, obs, state, with_distance)?;
    while let Some((x, fit)) = solved.as_ref() {
        if fit.worst <= MAX_RESIDUAL_YARNS || obs.len() <= kept.max(5) {
            break;
        }
        let at = worst_observation(scene, obs, x)?;
        obs.remove(at);
        solved = solve(scene, obs, state, with_distance)?;
    }
    Ok(solved)
}

/// The observation farthest from solution `x`, by its larger axis' residual.
fn worst_observation(scene: &Scene, obs: &[Observation], x: &Solution) -> Result<usize> {
    let ps = moved_camera(scene, x.dz_mm, x.dx_mm, 0.0).prepare()?;
    let miss = |o: &Observation| -> f64 {
        match lattice_at(&ps, x.densities[0], x.densities[1], o.pixel) {
            Some(uv) => (0..2)
                .map(|a| (uv[a] + x.phase[a] - o.uv[a]).abs())
                .fold(0.0, f64::max),
            None => f64::INFINITY,
        }
    };
    Ok((0..obs.len())
        .max_by(|&i, &j| miss(&obs[i]).total_cmp(&miss(&obs[j])))
        .unwrap_or(0))
}

/// Solve the small symmetric system `a x = b` (Gaussian elimination, partial pivoting);
/// `None` where it is singular.
fn solve_linear(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    for col in 0..n {
        let piv = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if !(a[piv][col].abs() > 1e-12) {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for row in col + 1..n {
            let f = a[row][col] / a[col][col];
            for k in col..n {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|k| a[i][k] * x[k]).sum();
        x[i] = (b[i] - s) / a[i][i];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fabric_model::{render, Scene};

    #[test]
    fn a_round_stands_only_near_where_it_started() {
        let start = [100.0, 80.0];
        assert!(within_reach(&[105.0, 74.0], &start));
        assert!(!within_reach(&[100.0, 1.8e-64], &start));
        assert!(!within_reach(&[111.0, 80.0], &start));
        assert!(!within_reach(&[f64::NAN, 80.0], &start));
        assert!(!within_reach(&[100.0, f64::INFINITY], &start));
    }

    /// A render taken as the photo, its camera 0.3 mm farther and 0.08 mm to the right of
    /// where the fit's scene says: from densities off by +0.4 % and −0.3 %, both densities
    /// come back within 0.05 % and the camera's moves within a few hundredths of a
    /// millimetre; from a weft 4 % off, the same by way of nearer crops. A photo with no
    /// yarns gives nothing.
    #[test]
    fn densities_and_the_camera_come_back_from_the_phase() {
        let side = 3072u32;
        let mut scene = Scene::default_cylinder();
        scene.camera.width = side;
        scene.camera.height = side;
        scene.image.clamp = None;
        let truth_scene = moved_camera(&scene, 0.3, 0.08, 0.0).prepare().unwrap();
        let p = FabricParams::example_twill();
        let st = RenderSettings::full(&truth_scene, 1, 5);
        let photo = Photo::from_linear(side, render(&p, &truth_scene, &st, None).unwrap().rgb);
        let mut start = p.clone();
        start.warp.density *= 1.004;
        start.weft.density *= 0.997;
        let found = phase_fit(&photo, &scene, None, &start, 1.0, 0)
            .unwrap()
            .expect("the lattice lines up");
        eprintln!("{found:?}");
        let want = [p.warp.density, p.weft.density];
        for a in 0..2 {
            assert!(
                (found.densities[a] / want[a] - 1.0).abs() < 5e-4,
                "{found:?}"
            );
        }
        assert!((found.distance_change_mm - 0.3).abs() < 0.05, "{found:?}");
        assert!((found.sideways_change_mm - 0.08).abs() < 0.03, "{found:?}");
        assert_eq!(found.rounds, REACHES.len());

        // A weft 4 % off drifts the first reach's crops beyond what they take: nearer
        // rounds first, then the same answer.
        let mut far = p.clone();
        far.weft.density *= 0.96;
        let found = phase_fit(&photo, &scene, None, &far, 1.0, 0)
            .unwrap()
            .expect("the lattice lines up from nearer crops");
        for a in 0..2 {
            assert!(
                (found.densities[a] / want[a] - 1.0).abs() < 5e-4,
                "{found:?}"
            );
        }
        assert!(found.rounds > REACHES.len(), "{found:?}");

        let flat = Photo::from_linear(side, vec![[0.2, 0.2, 0.2]; (side * side) as usize]);
        assert!(phase_fit(&flat, &scene, None, &start, 1.0, 0)
            .unwrap()
            .is_none());
    }
}
