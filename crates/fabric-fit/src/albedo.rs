//! The yarn albedos solved for, everything else held: the loss restricted to one colour
//! channel's four albedos, searched globally.
//!
//! A pixel's radiance is linear in the albedos of the yarn on top (shading.rs: each channel
//! is k_s·specular + k_d·diffuse, the lobes independent of colour). So, the geometry held,
//! each channel of a render is Σⱼ aⱼ Bⱼ over its four albedos a = (warp k_d, warp k_s,
//! weft k_d, weft k_s), and the basis images Bⱼ are the same for every channel: one pass of
//! each view's lobes (the top yarn's specular and diffuse lobe per sample) gives all four.
//! Then every term of the loss in a channel is a cheap function of its a:
//!
//! - the low-frequency view: ½‖g·Σⱼ aⱼ Bⱼ − T‖²/s², a quadratic form;
//! - each texture band: E_b(a) = aᵀ G_b a, with G_b the band's cross-energies of the basis
//!   images' spectra (`texture::Bands::cross_energies`), through the loss's log;
//! - the crop's channel mean (linear) and variance (a quadratic form).
//!
//! The four-dimensional function is searched on a grid over the fit's bounds and refined by a
//! shrinking pattern search, per channel (the colour covariances between channels, the only
//! terms that couple them, are left to the refinement). Gauss–Newton from a start whose
//! colours are a blend of warp and weft, or sit on the wrong yarn in one channel, settles in
//! a trap that the global search over these four numbers does not know (the start's Q grid
//! and `fit::swap_restarts` offer its answer; the full loss decides). The sensor clamp is
//! left out of the solve: a saturated photo pixel then pulls it.
//!
//! The same basis gives the objective's own loss of any albedos at that geometry, the clamp
//! included ([`Objective::basis_loss`]): the low-frequency view keeps every sample of its
//! fabric pixels (the sensor clamps there per sample), the crop its pixels (clamped per
//! pixel). The fit judges every Q level's colours, solved or as they came, and the swaps
//! that exchange albedos, on it (about 2 ms each, against 23 ms for the views' renders).

use crate::error::Result;
use crate::objective::Objective;
use crate::reparam::fit_bounds;
use fabric_model::param_table::{index_of, Quantity, System, CONTINUOUS};
use fabric_model::render::RenderSettings;
use fabric_model::{FabricParams, YarnKind};
use rayon::prelude::*;

type Sym4 = [[f64; 4]; 4];

/// The continuous-parameter columns of channel `c`'s albedos: warp k_d, warp k_s, weft k_d,
/// weft k_s.
pub fn albedo_columns(c: usize) -> [usize; 4] {
    [
        index_of(System::Warp, Quantity::Diffuse(c)),
        index_of(System::Warp, Quantity::Specular(c)),
        index_of(System::Weft, Quantity::Diffuse(c)),
        index_of(System::Weft, Quantity::Specular(c)),
    ]
}

fn quad(m: &Sym4, a: &[f64; 4]) -> f64 {
    let mut s = 0.0;
    for j in 0..4 {
        for l in 0..4 {
            s += a[j] * m[j][l] * a[l];
        }
    }
    s
}

fn dot4(x: &[f64; 4], a: &[f64; 4]) -> f64 {
    (0..4).map(|j| x[j] * a[j]).sum()
}

/// One channel's loss as a function of its four albedos, everything else fixed: the forms
/// every channel shares, against this channel's targets.
struct ChannelLoss<'a> {
    shared: &'a SharedTerms,
    gain: f64,
    /// Low frequency: ½(g²·aᵀHa − 2g·bᵀa + t), H shared.
    lf_b: [f64; 4],
    lf_t: f64,
    /// Texture: per band the target's log energy, and the channel's ε and weight.
    band_target: Vec<f64>,
    eps: f64,
    band_w: f64,
    /// The crop's channel mean and variance targets and weights.
    mean_target: f64,
    mean_w: f64,
    var_target: f64,
    var_w: f64,
}

impl ChannelLoss<'_> {
    fn value(&self, a: &[f64; 4]) -> f64 {
        let g = self.gain;
        let sh = self.shared;
        let lf = 0.5 * (g * g * quad(&sh.lf_h, a) - 2.0 * g * dot4(&self.lf_b, a) + self.lf_t);
        let mut tex = 0.0;
        for (gb, t) in sh.band_g.iter().zip(&self.band_target) {
            let e = (g * g * quad(gb, a)).max(0.0);
            let r = ((e + self.eps).ln() - t) * self.band_w;
            tex += 0.5 * r * r;
        }
        let rm = (g * dot4(&sh.mean, a) - self.mean_target) * self.mean_w;
        let rv = (g * g * quad(&sh.var, a) - self.var_target) * self.var_w;
        lf.max(0.0) + tex + 0.5 * (rm * rm + rv * rv)
    }

    /// The lowest value over the box `lo..hi`: a grid of `GRID` levels per albedo, then a
    /// pattern search whose step halves until it is a thousandth of the box.
    fn minimise(&self, lo: [f64; 4], hi: [f64; 4]) -> [f64; 4] {
        const GRID: usize = 7;
        let at = |idx: [usize; 4]| -> [f64; 4] {
            std::array::from_fn(|j| lo[j] + (hi[j] - lo[j]) * idx[j] as f64 / (GRID - 1) as f64)
        };
        let mut best = (f64::INFINITY, lo);
        for k in 0..GRID.pow(4) {
            let idx = [
                k % GRID,
                (k / GRID) % GRID,
                (k / GRID / GRID) % GRID,
                k / GRID.pow(3),
            ];
            let a = at(idx);
            let v = self.value(&a);
            if v < best.0 {
                best = (v, a);
            }
        }
        let mut step: [f64; 4] = std::array::from_fn(|j| (hi[j] - lo[j]) / (GRID - 1) as f64);
        while step
            .iter()
            .zip(lo.iter().zip(&hi))
            .any(|(s, (l, h))| *s > 1e-3 * (h - l))
        {
            let centre = best.1;
            for k in 0..81 {
                let off = [k % 3, (k / 3) % 3, (k / 9) % 3, k / 27];
                let a: [f64; 4] = std::array::from_fn(|j| {
                    (centre[j] + (off[j] as f64 - 1.0) * step[j]).clamp(lo[j], hi[j])
                });
                let v = self.value(&a);
                if v < best.0 {
                    best = (v, a);
                }
            }
            if best.1 == centre {
                step.iter_mut().for_each(|s| *s *= 0.5);
            }
        }
        best.1
    }
}

/// The four basis images of a view (warp k_d, warp k_s, weft k_d, weft k_s), the same for
/// every channel: the lobes do not depend on colour. The low-frequency view keeps its
/// fabric pixels only (the objective's mask, in its order), and each of their samples: its
/// sensor clamp acts per sample.
struct Basis {
    lf: Vec<[f64; 4]>,
    lf_samples: Vec<[f32; 4]>,
    crop: Vec<[f64; 4]>,
}

/// A geometry's basis images and the forms every channel's loss shares: the loss of any
/// albedos at that geometry, and their solve.
pub(crate) struct AlbedoBasis {
    basis: Basis,
    shared: SharedTerms,
}

impl Objective {
    /// `p` with every albedo the loss at `p`'s geometry and `gain` prefers, searched per
    /// channel over the fit's bounds; the columns in `held` keep their values.
    pub fn solve_albedos(
        &self,
        p: &FabricParams,
        gain: f64,
        held: &[usize],
    ) -> Result<FabricParams> {
        let basis = self.albedo_basis(p)?;
        Ok(self.solve_with(&basis, p, gain, held))
    }

    /// The basis images at `p`'s geometry (its albedos do not matter): one lobe pass of
    /// each view.
    pub(crate) fn albedo_basis(&self, p: &FabricParams) -> Result<AlbedoBasis> {
        let basis = self.basis(p)?;
        let shared = self.shared_terms(&basis);
        Ok(AlbedoBasis { basis, shared })
    }

    /// As [`Objective::solve_albedos`], on a basis already rendered at `p`'s geometry.
    pub(crate) fn solve_with(
        &self,
        b: &AlbedoBasis,
        p: &FabricParams,
        gain: f64,
        held: &[usize],
    ) -> FabricParams {
        let solved: Vec<[f64; 4]> = (0..3)
            .into_par_iter()
            .map(|c| {
                let cols = albedo_columns(c);
                let mut lo = [0.0; 4];
                let mut hi = [0.0; 4];
                for j in 0..4 {
                    let (a, b) = fit_bounds(cols[j]);
                    let inset = 1e-3 * (b - a);
                    (lo[j], hi[j]) = if held.contains(&cols[j]) {
                        let v = CONTINUOUS[cols[j]].get(p);
                        (v, v)
                    } else {
                        (a + inset, b - inset)
                    };
                }
                self.channel_loss(c, gain, &b.basis, &b.shared)
                    .minimise(lo, hi)
            })
            .collect();
        let mut q = p.clone();
        for (c, a) in solved.iter().enumerate() {
            for (j, &i) in albedo_columns(c).iter().enumerate() {
                CONTINUOUS[i].set(&mut q, a[j]);
            }
        }
        q
    }

    /// The loss of `p`'s albedos with gain `gain` (no gain prior) at the basis' geometry:
    /// the objective's own, sensor clamp included, from the basis images instead of two
    /// renders (a tenth of the time).
    pub(crate) fn basis_loss(&self, b: &AlbedoBasis, p: &FabricParams, gain: f64) -> f64 {
        let a: [[f64; 4]; 3] =
            std::array::from_fn(|c| albedo_columns(c).map(|i| CONTINUOUS[i].get(p)));
        let level = self.clamp().map(|l| l / gain.max(1e-12));
        // A basis sample's channel `c` at these albedos, unclamped.
        let channel = |c: usize, x: [f64; 4]| -> f64 { (0..4).map(|j| a[c][j] * x[j]).sum() };
        // A sample's or pixel's three channels, clamped where the sensor clamps.
        let value = |x: [f64; 4]| -> [f64; 3] {
            std::array::from_fn(|c| {
                let v = channel(c, x);
                level.map_or(v, |cl| v.min(cl))
            })
        };
        let spp = self.lf.spp as usize;
        // Each cluster of samples (a photo pixel) clamps on its mean.
        let k = self.lf_cluster() as usize;
        let lf: Vec<[f64; 3]> = match level {
            None => b.basis.lf.iter().map(|&x| value(x)).collect(),
            Some(cl) => b
                .basis
                .lf_samples
                .chunks(spp)
                .map(|px| {
                    let mut sum = [0.0; 3];
                    for run in px.chunks(k) {
                        let mut m = [0.0; 3];
                        for q in run {
                            let x = q.map(|v| v as f64);
                            (0..3).for_each(|c| m[c] += channel(c, x));
                        }
                        for c in 0..3 {
                            let mean = m[c] / run.len() as f64;
                            sum[c] += mean.min(cl) * run.len() as f64;
                        }
                    }
                    sum.map(|s| s / spp as f64)
                })
                .collect(),
        };
        let crop: Vec<[f64; 3]> = b.basis.crop.iter().map(|&x| value(x)).collect();
        self.loss_of_views(&lf, &crop, gain)
    }

    /// One pass of each view's lobes (`render_lobes_cached`): a sample's basis is its top
    /// yarn's diffuse and specular lobes in that yarn's two places. The crop lies on the
    /// fabric (a sample that misses adds nothing).
    fn basis(&self, p: &FabricParams) -> Result<Basis> {
        // Four albedos per channel describe a fabric of one colour per yarn system: the fit
        // reads colour orders after its last solve (`colour_order::fit_colour_orders`).
        debug_assert!(
            !p.has_colour_orders(),
            "the albedo basis has one colour per system"
        );
        let lobes = |st: &RenderSettings| -> Result<Vec<[f32; 4]>> {
            Ok(self
                .view_lobes(p, st)?
                .into_iter()
                .map(|s| match s {
                    Some(l) if l.kind == YarnKind::Warp => [l.diffuse, l.specular, 0.0, 0.0],
                    Some(l) => [0.0, 0.0, l.diffuse, l.specular],
                    None => [0.0; 4],
                })
                .collect())
        };
        let mean = |px: &[[f32; 4]]| -> [f64; 4] {
            std::array::from_fn(|j| px.iter().map(|q| q[j] as f64).sum::<f64>() / px.len() as f64)
        };
        // The mask's pixels are covered by every sample (the mask is the coverage-1 pixels
        // of this geometry), so none of theirs misses.
        let all = lobes(&self.lf)?;
        let spp = self.lf.spp as usize;
        let lf_samples: Vec<[f32; 4]> = self
            .lf_mask
            .iter()
            .flat_map(|&i| all[i * spp..(i + 1) * spp].iter().copied())
            .collect();
        let lf = lf_samples.chunks(spp).map(mean).collect();
        let crop = lobes(&self.crop)?
            .chunks(self.crop.spp as usize)
            .map(mean)
            .collect();
        Ok(Basis {
            lf,
            lf_samples,
            crop,
        })
    }

    /// What every channel shares: the low-frequency Gram matrix, the crop basis' band
    /// cross-energies, means and covariance.
    fn shared_terms(&self, basis: &Basis) -> SharedTerms {
        let s2 = self.lf_scale * self.lf_scale;
        let mut lf_h = [[0.0; 4]; 4];
        for b in &basis.lf {
            for j in 0..4 {
                for l in 0..4 {
                    lf_h[j][l] += b[j] * b[l] / s2;
                }
            }
        }
        let images: Vec<Vec<f64>> = (0..4)
            .map(|j| basis.crop.iter().map(|q| q[j]).collect())
            .collect();
        let spectra: Vec<_> = images.par_iter().map(|x| self.bands.spectrum(x)).collect();
        let nb = self.bands.count();
        let mut band_g = vec![[[0.0; 4]; 4]; nb];
        for j in 0..4 {
            for l in j..4 {
                let e = self.bands.cross_energies(&spectra[j], &spectra[l]);
                for b in 0..nb {
                    band_g[b][j][l] = e[b];
                    band_g[b][l][j] = e[b];
                }
            }
        }
        let n = images[0].len() as f64;
        let mean: [f64; 4] = std::array::from_fn(|j| images[j].iter().sum::<f64>() / n);
        let mut var = [[0.0; 4]; 4];
        for j in 0..4 {
            for l in 0..4 {
                var[j][l] = images[j]
                    .iter()
                    .zip(&images[l])
                    .map(|(x, y)| (x - mean[j]) * (y - mean[l]))
                    .sum::<f64>()
                    / n;
            }
        }
        SharedTerms {
            lf_h,
            band_g,
            mean,
            var,
        }
    }

    /// Channel `c`'s loss: the shared terms against that channel's targets.
    fn channel_loss<'a>(
        &self,
        c: usize,
        gain: f64,
        basis: &Basis,
        shared: &'a SharedTerms,
    ) -> ChannelLoss<'a> {
        let s2 = self.lf_scale * self.lf_scale;
        let (mut lf_b, mut lf_t) = ([0.0; 4], 0.0);
        for (b, &i) in basis.lf.iter().zip(&self.lf_mask) {
            let t = self.lf_target[i][c];
            for j in 0..4 {
                lf_b[j] += b[j] * t / s2;
            }
            lf_t += t * t / s2;
        }
        let eps = self.crop_eps[c];
        let nb = self.bands.count();
        ChannelLoss {
            shared,
            gain,
            lf_b,
            lf_t,
            band_target: self.crop_target[c].iter().map(|t| (t + eps).ln()).collect(),
            eps,
            band_w: (self.settings.texture_weight / (3 * nb) as f64).sqrt(),
            mean_target: self.colour_target[c],
            mean_w: self.colour_weight(c).1,
            var_target: self.colour_target[3 + c],
            var_w: self.colour_weight(3 + c).1,
        }
    }
}

/// What every channel's loss shares: the low-frequency Gram matrix H, the crop basis' band
/// cross-energies G_b, means and covariance.
struct SharedTerms {
    lf_h: Sym4,
    band_g: Vec<Sym4>,
    mean: [f64; 4],
    var: Sym4,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objective::LossSettings;
    use crate::photo::Photo;
    use crate::reparam::Layout;
    use fabric_model::Scene;

    fn scene() -> fabric_model::PreparedScene {
        let mut s = Scene::default_cylinder();
        s.camera.width = 256;
        s.camera.height = 256;
        // Nothing saturates: the basis images leave the clamp out.
        s.image.exposure = 0.3;
        s.prepare().unwrap()
    }

    fn photo_of(p: &FabricParams, ps: &fabric_model::PreparedScene) -> Photo {
        crate::photo::rendered(p, ps)
    }

    fn settings() -> LossSettings {
        LossSettings {
            lf_size: 16,
            lf_spp: 256,
            crop_size: 64,
            crop_spp: 16,
            ..LossSettings::default()
        }
    }

    /// Magenta weft over a white warp, the contrast of one channel on the weft.
    fn truth() -> FabricParams {
        let mut p = FabricParams::example_twill();
        p.warp.diffuse = [0.7, 0.8, 0.85];
        p.warp.specular = [0.9, 0.9, 0.95];
        p.weft.diffuse = [0.9, 0.05, 0.85];
        p.weft.specular = [0.95, 0.4, 0.95];
        p
    }

    #[test]
    fn a_render_is_its_basis_images_weighted_by_the_albedos() {
        let ps = scene();
        let p = truth();
        let obj = Objective::new(&photo_of(&p, &ps), &ps, settings(), &p, 1).unwrap();
        let basis = obj.basis(&p).unwrap();
        let lf_pixels: Vec<usize> = obj.lf_mask.clone();
        let crop_pixels: Vec<usize> = (0..basis.crop.len()).collect();
        for (view, b, pixels) in [
            (obj.lf, &basis.lf, &lf_pixels),
            (obj.crop, &basis.crop, &crop_pixels),
        ] {
            let (v, _) = obj
                .render_view(
                    &p,
                    &RenderSettings {
                        clamp: None,
                        ..view
                    },
                    false,
                )
                .unwrap();
            for c in 0..3 {
                let a = albedo_columns(c).map(|i| CONTINUOUS[i].get(&p));
                for (k, &i) in pixels.iter().enumerate() {
                    let sum: f64 = (0..4).map(|j| a[j] * b[k][j]).sum();
                    assert!(
                        (sum - v[i][c]).abs() <= 1e-4 * (1.0 + v[i][c].abs()),
                        "{c} {i}: {sum} {}",
                        v[i][c]
                    );
                }
            }
        }
    }

    #[test]
    fn the_basis_loss_is_the_objective_clamp_included() {
        let ps = scene();
        let t = truth();
        let obj = Objective::new(&photo_of(&t, &ps), &ps, settings(), &t, 1).unwrap();
        let layout = Layout {
            free: (0..fabric_model::CONTINUOUS_COUNT).collect(),
            gain: false,
        };
        let mut other = t.clone();
        other.warp.diffuse = [0.3, 0.6, 0.2];
        other.weft.specular = [0.5, 0.9, 0.7];
        let basis = obj.albedo_basis(&t).unwrap();
        // At gain 10 the sensor clamp (1) cuts the highlights, per sample in the
        // low-frequency view and per pixel in the crop.
        let a = albedo_columns(1).map(|i| CONTINUOUS[i].get(&other));
        let cut = basis
            .basis
            .lf_samples
            .iter()
            .filter(|q| 10.0 * (0..4).map(|j| a[j] * q[j] as f64).sum::<f64>() > 1.0)
            .count();
        assert!(cut > 0, "nothing saturates at gain 10");
        for (p, gain) in [(&t, 1.0), (&other, 1.0), (&other, 1.3), (&other, 10.0)] {
            let exact = obj.evaluate(&layout, p, gain, false).unwrap().terms.total;
            let closed = obj.basis_loss(&basis, p, gain);
            assert!(
                (closed - exact).abs() <= 1e-4 * exact + 1e-9,
                "{closed} against {exact}"
            );
        }
    }

    #[test]
    fn the_solve_finds_colours_on_the_right_yarn_from_a_trap() {
        let ps = scene();
        let t = truth();
        let obj = Objective::new(&photo_of(&t, &ps), &ps, settings(), &t, 1).unwrap();
        // The green contrast put on the wrong yarn, the other channels blended.
        let mut trap = t.clone();
        trap.warp.diffuse = [0.8, 0.5, 0.85];
        trap.warp.specular = [0.9, 0.4, 0.95];
        trap.weft.diffuse = [0.8, 0.7, 0.85];
        trap.weft.specular = [0.9, 0.95, 0.95];
        let layout = Layout {
            free: (0..fabric_model::CONTINUOUS_COUNT).collect(),
            gain: false,
        };
        let loss = |p: &FabricParams| obj.evaluate(&layout, p, 1.0, false).unwrap().terms.total;
        let solved = obj.solve_albedos(&trap, 1.0, &[]).unwrap();
        // As low as the truth's own loss (the split between a yarn's diffuse and specular
        // albedo is loose; which yarn carries the green is not).
        let (l_solved, l_trap, l_truth) = (loss(&solved), loss(&trap), loss(&t));
        assert!(
            l_solved < 0.5 * l_trap && l_solved < 1.1 * l_truth,
            "{l_solved} {l_trap} {l_truth}"
        );
        assert!(
            (solved.weft.diffuse[1] - t.weft.diffuse[1]).abs() < 0.15,
            "{:?}",
            solved.weft.diffuse
        );
        assert!(
            (solved.warp.diffuse[1] - t.warp.diffuse[1]).abs() < 0.15,
            "{:?}",
            solved.warp.diffuse
        );
        // A held albedo stays.
        let held = [index_of(System::Weft, Quantity::Diffuse(1))];
        let kept = obj.solve_albedos(&trap, 1.0, &held).unwrap();
        assert_eq!(kept.weft.diffuse[1], trap.weft.diffuse[1]);
    }
}
