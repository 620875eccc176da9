//! The loss, as a vector of residuals with their Jacobian, for least squares (Gauss–Newton)
//! and for its sum of squares (L-BFGS).
//!
//! - Low frequency: the photo and the render, both averaged down to `lf_size`² over the whole
//!   image, compared on the pixels the fabric covers entirely (background never enters),
//!   relative to the photo's mean level.
//! - Texture: log band energies ([`crate::texture`]) of each channel of the full-resolution
//!   centre crop; phase-free, but not quite at the pixel scale, so the model's crop is lined
//!   up with the photo's pixels ([`crate::crop_align`]), and a JPEG photo's compression is
//!   mirrored on it ([`crate::jpeg`]).
//! - Gain: a weak log-normal prior at 1 (the scene's exposure is its calibration), which only
//!   matters where the data cannot tell gain from albedo.
//!
//! ∂r/∂θ chains each term's derivative with respect to the image with the renderer's
//! forward-mode Jacobian ∂pixel/∂θ.

use crate::crop_align::{crop_offset, CropOffset};
use crate::error::Result;
use crate::jpeg::{round_trip, JpegGrid};
use crate::photo::Photo;
use crate::reparam::Layout;
use crate::texture::Bands;
use fabric_model::param_table::{Quantity, CONTINUOUS};
use fabric_model::render::{render_jacobian_f64, RenderSettings, Window};
use fabric_model::scene::Encoding;
use fabric_model::shading::Lobes;
use fabric_model::{
    render, render_cached, render_jacobian, render_jacobian_cached, render_lobes_cached,
    FabricParams, PreparedScene, SampleGeometry, SensorClamp, CONTINUOUS_COUNT,
};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::VecDeque;
use std::sync::Mutex;

/// Relative step of the densities' finite differences: a small fraction of a yarn's width
/// across the crop, large enough to average over many cell boundaries.
pub const DENSITY_STEP: f64 = 2e-3;

/// Step of the yarn widths' finite differences (a fraction of the cell): a width moves the
/// edges between a yarn and a gap or the yarn under it, which a forward-mode derivative does
/// not see; at this step about a hundredth of every cell changes hands, over thousands of
/// cells in each view, so the sampled loss is smooth at its scale.
pub const WIDTH_STEP: f64 = 0.01;

/// ∂pixel/∂θ of a view, per pixel and channel, as the renderer gave it: f32 from the
/// dual-number renders, f64 from the precise ones. Read through [`PixelJacobians::at`], so
/// that a Jacobian's 10 MB crop is not copied into f64 first (every value the same: an f32
/// widens to f64 exactly).
pub(crate) enum PixelJacobians {
    F32(Vec<[[f32; CONTINUOUS_COUNT]; 3]>),
    F64(Vec<[[f64; CONTINUOUS_COUNT]; 3]>),
}

impl PixelJacobians {
    /// ∂(pixel `i`, channel `c`)/∂θ_`pi`.
    #[inline]
    pub(crate) fn at(&self, i: usize, c: usize, pi: usize) -> f64 {
        match self {
            Self::F32(d) => d[i][c][pi] as f64,
            Self::F64(d) => d[i][c][pi],
        }
    }

    /// Channel `c`'s derivative image along θ_`pi`.
    pub(crate) fn image(&self, c: usize, pi: usize) -> Vec<f64> {
        match self {
            Self::F32(d) => d.iter().map(|q| q[c][pi] as f64).collect(),
            Self::F64(d) => d.iter().map(|q| q[c][pi]).collect(),
        }
    }

    pub(crate) fn len(&self) -> usize {
        match self {
            Self::F32(d) => d.len(),
            Self::F64(d) => d.len(),
        }
    }
}

/// How the loss is sampled: view sizes and samples per pixel.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct LossSettings {
    pub lf_size: u32,
    /// Samples per low-frequency pixel, counting each cluster's (below).
    pub lf_spp: u32,
    /// The low-frequency view's samples come in clusters of this many (a square number),
    /// each one photo pixel wide, and its sensor clamp acts on each cluster's mean: a photo
    /// pixel saturates on the mean of its footprint, not sample by sample. With each sample
    /// clamped on its own, the truth of sharp-highlight held-out photos rendered 3–12 %
    /// darker than its photo (the truth's refitted gain 1.03–1.12; 1.00 with the photo's
    /// pixels mirrored: docs/results.md, "The views' own noise and the sensor clamp at the
    /// truth"). 1 (the default, or a count that does not divide `lf_spp`) clamps every
    /// sample on its own.
    pub lf_cluster: u32,
    pub crop_size: u32,
    pub crop_spp: u32,
    pub texture_weight: f64,
    pub gain_prior_sigma: f64,
    /// The Jacobian is rendered with 1/this of the samples (at least 1): the residuals, and
    /// so the loss every step is judged by, keep all of them, while Gauss–Newton's step
    /// direction needs only an estimate of J (a dual-number sample costs ~3 value samples).
    pub jacobian_spp_divisor: u32,
    /// f64 shading instead of f32 (for derivative checks).
    pub precise: bool,
    /// Where the photo is a JPEG, its compression mirrored on the model's crop before the
    /// band energies (`jpeg.rs`).
    pub mirror_jpeg: bool,
}

/// The default budget's sampling, chosen with 1-D loss profiles through the truth of
/// held-out renders (scripts/eval-objective.sh, docs/results.md): with 16 spp at 64² the
/// low-frequency view's own sampling noise (about 13 % RMS per pixel) is a bias that grows
/// with the specular lobe's sharpness, and a 2-spp crop against photo pixels that integrate
/// their footprint puts aliasing energy into the texture bands the photo lacks; both moved
/// the profiles' minima off the truth. At 32² × 64 spp a roughness profile was still off
/// on `tests/profile.rs` (the variance bias, smaller); 32² × 128 spp centres it. The crop
/// takes 8 spp. The Jacobian takes a quarter of those samples. Each low-frequency sample
/// is clamped on its own (`lf_cluster` 1): clusters of 4 per photo pixel (512 spp) remove the
/// clamp's bias at the truth but left the verdicts as they were at 1.35–1.75× the time
/// (docs/results.md, "The views' own noise and the sensor clamp at the truth").
impl Default for LossSettings {
    fn default() -> Self {
        Self {
            lf_size: 32,
            lf_spp: 128,
            lf_cluster: 1,
            crop_size: 128,
            crop_spp: 8,
            texture_weight: 0.3,
            gain_prior_sigma: std::f64::consts::LN_2,
            jacobian_spp_divisor: 4,
            precise: false,
            mirror_jpeg: true,
        }
    }
}

/// The value of each term (sums of squared residuals, halved).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Terms {
    pub low_frequency: f64,
    pub texture: f64,
    pub gain_prior: f64,
    pub total: f64,
}

/// Residuals, and their Jacobian (rows = residuals, columns = the layout's coordinates in
/// natural units: θ_i, then the gain).
pub struct Evaluation {
    pub residuals: Vec<f64>,
    pub jacobian: Option<Vec<Vec<f64>>>,
    pub terms: Terms,
}

/// The photo's side of the loss, and the scene it is compared under.
pub struct Objective {
    pub scene: PreparedScene,
    clamp: Option<f64>,
    pub settings: LossSettings,
    pub(crate) lf: RenderSettings,
    pub(crate) lf_target: Vec<[f64; 3]>,
    pub(crate) lf_mask: Vec<usize>,
    pub(crate) lf_scale: f64,
    pub(crate) crop: RenderSettings,
    /// The photo's crop pixels (linear), and the window they come from: the model's crop
    /// window is this one moved by [`Objective::align_crop`].
    crop_photo: Vec<[f64; 3]>,
    crop_home: Window,
    /// The photo's JPEG compression and the scene's encoding, where the loss mirrors it.
    jpeg: Option<(JpegGrid, Encoding)>,
    pub(crate) bands: Bands,
    pub(crate) crop_target: [Vec<f64>; 3],
    pub(crate) crop_eps: [f64; 3],
    pub(crate) colour_target: [f64; 9],
    /// Normalisers of the colour statistics: the mean level, then the total variance.
    pub(crate) colour_scale: [f64; 2],
    pub render_seed: u64,
    /// The shading points of the views' samples (all spp and Jacobian spp), made once.
    geometry: Vec<SampleGeometry>,
    /// The last value renders of the views ([`RENDER_MEMO`], oldest first). The fit comes
    /// back to points it has rendered: Gauss–Newton evaluates the loss at a trial point and,
    /// where it accepts the step, the Jacobian there (a sixth of a Jacobian's renders); the
    /// stages after a refinement evaluate its answer again. A render is a pure function of
    /// the parameters and the view's settings (its clamp and seed included), so a
    /// remembered one is the same bits.
    renders: Mutex<VecDeque<RememberedRender>>,
}

/// How many value renders [`Objective`] remembers: a Jacobian's four density renders and
/// the views of a few points (of 384 KiB each at most: the 128² crop).
const RENDER_MEMO: usize = 16;

/// A value render of one view: the parameters and settings it was made at, its pixels.
struct RememberedRender {
    params: FabricParams,
    settings: RenderSettings,
    values: Vec<[f64; 3]>,
}

/// The crop's colour statistics: the three channel means, then the six entries of the colour
/// covariance (rr, gg, bb, rg, rb, gb). Phase-free, and they say which yarn has which colour
/// (a power spectrum per channel cannot tell warp red and weft blue from the reverse).
fn colour_stats(v: &[[f64; 3]]) -> [f64; 9] {
    let n = v.len() as f64;
    let mut m = [0.0; 3];
    for q in v {
        for c in 0..3 {
            m[c] += q[c] / n;
        }
    }
    let mut out = [m[0], m[1], m[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    for q in v {
        let d = [q[0] - m[0], q[1] - m[1], q[2] - m[2]];
        for (k, (a, b)) in COV_PAIRS.iter().enumerate() {
            out[3 + k] += d[*a] * d[*b] / n;
        }
    }
    out
}

const COV_PAIRS: [(usize, usize); 6] = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];

/// ∂colour_stats/∂θ_p for each parameter column `pi`.
fn colour_stats_jacobian(v: &[[f64; 3]], d: &PixelJacobians, cols: &[usize]) -> Vec<[f64; 9]> {
    let n = v.len() as f64;
    let st = colour_stats(v);
    cols.iter()
        .map(|&pi| {
            let mut dm = [0.0; 3];
            for i in 0..d.len() {
                for c in 0..3 {
                    dm[c] += d.at(i, c, pi) / n;
                }
            }
            let mut out = [dm[0], dm[1], dm[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
            for (i, q) in v.iter().enumerate().take(d.len()) {
                let x = [q[0] - st[0], q[1] - st[1], q[2] - st[2]];
                let dx = [0, 1, 2].map(|c| d.at(i, c, pi) - dm[c]);
                for (k, (a, b)) in COV_PAIRS.iter().enumerate() {
                    out[3 + k] += (dx[*a] * x[*b] + x[*a] * dx[*b]) / n;
                }
            }
            out
        })
        .collect()
}

/// The centre crop window of an image of `side` pixels.
pub fn crop_window(side: u32, size: u32) -> Window {
    let x0 = ((side - size) / 2) as f64;
    Window {
        x0,
        y0: x0,
        x1: x0 + size as f64,
        y1: x0 + size as f64,
    }
}

impl Objective {
    /// `scene` is the registered photo scene (camera at the photo's resolution).
    pub fn new(
        photo: &Photo,
        scene: &PreparedScene,
        settings: LossSettings,
        probe: &FabricParams,
        seed: u64,
    ) -> Result<Self> {
        let side = photo.side;
        // The FFT wants a power of two.
        let mut crop_size = settings.crop_size.max(16).next_power_of_two();
        while crop_size > side || crop_size > settings.crop_size.max(16) {
            crop_size /= 2;
        }
        let mut s = scene.scene.clone();
        let clamp = s.image.clamp.take();
        let scene = s.prepare()?;
        let lf = RenderSettings {
            window: Window::full(&scene),
            width: settings.lf_size,
            height: settings.lf_size,
            spp: settings.lf_spp,
            seed,
            clamp: None,
        };
        let crop = RenderSettings {
            window: crop_window(side, crop_size),
            width: crop_size,
            height: crop_size,
            spp: settings.crop_spp,
            seed: seed ^ 0x5eed,
            clamp: None,
        };
        // The fabric mask does not depend on the parameters: coverage of a probe render.
        let cov = render(probe, &scene, &lf, None)?.coverage;
        let lf_target: Vec<[f64; 3]> = photo
            .area_resample([0.0, 0.0, side as f64, side as f64], settings.lf_size)
            .iter()
            .map(|p| p.map(|v| v as f64))
            .collect();
        let lf_mask: Vec<usize> = (0..cov.len()).filter(|&i| cov[i] >= 1.0).collect();
        let mean = lf_mask
            .iter()
            .map(|&i| lf_target[i].iter().sum::<f64>() / 3.0)
            .sum::<f64>()
            / lf_mask.len().max(1) as f64;
        let lf_scale = (mean.max(1e-4)) * ((lf_mask.len().max(1) * 3) as f64).sqrt();
        let bands = Bands::new(crop_size as usize);
        let w = &crop.window;
        let crop_px: Vec<[f32; 3]> = (w.y0 as u32..w.y1 as u32)
            .flat_map(|y| (w.x0 as u32..w.x1 as u32).map(move |x| (x, y)))
            .map(|(x, y)| photo.at(x, y))
            .collect();
        let crop_target: [Vec<f64>; 3] = std::array::from_fn(|c| {
            bands.energies(&crop_px.iter().map(|p| p[c] as f64).collect::<Vec<_>>())
        });
        let crop_f64: Vec<[f64; 3]> = crop_px.iter().map(|p| p.map(|v| v as f64)).collect();
        let colour_target = colour_stats(&crop_f64);
        let colour_scale = [
            ((colour_target[0] + colour_target[1] + colour_target[2]) / 3.0).max(1e-4),
            (colour_target[3] + colour_target[4] + colour_target[5]).max(1e-8),
        ];
        let crop_eps = std::array::from_fn(|c| {
            1e-3 * crop_target[c].iter().sum::<f64>() / crop_target[c].len() as f64 + 1e-12
        });
        let encoding = scene.scene.image.encoding;
        let jpeg = photo
            .jpeg
            .filter(|_| settings.mirror_jpeg)
            .map(|g| (g, encoding));
        let div = settings.jacobian_spp_divisor.max(1);
        // A cluster count that does not divide a view's samples clamps them one by one.
        let cluster_of = |spp: u32| {
            let k = settings.lf_cluster.max(1);
            if spp % k == 0 {
                k
            } else {
                1
            }
        };
        let mut geometry = Vec::new();
        for view in [lf, crop] {
            for spp in [view.spp, (view.spp / div).max(1)] {
                if geometry.iter().any(|g: &SampleGeometry| {
                    g.settings().spp == spp && g.settings().window == view.window
                }) {
                    continue;
                }
                let st = RenderSettings { spp, ..view };
                let k = cluster_of(spp);
                geometry.push(if view == lf && k > 1 {
                    // One cluster per photo pixel: the photo's pixels clamp on their mean.
                    let footprint = settings.lf_size as f64 / side as f64;
                    SampleGeometry::clustered(&scene, &st, k, footprint)?
                } else {
                    SampleGeometry::new(&scene, &st)?
                });
            }
        }
        Ok(Self {
            scene,
            clamp,
            settings,
            lf,
            lf_target,
            lf_mask,
            lf_scale,
            crop,
            crop_photo: crop_f64,
            crop_home: crop.window,
            jpeg,
            bands,
            crop_target,
            crop_eps,
            colour_target,
            colour_scale,
            render_seed: seed,
            geometry,
            renders: Mutex::new(VecDeque::new()),
        })
    }

    /// Lines the model's crop up with the photo's ([`crate::crop_align`]): the crop window
    /// moves to the offset from the photo's where the render at `p` and `gain` correlates
    /// best with the photo's crop, where that correlates better than no offset. Returns the
    /// offset found, moved or not; `None` where the render does not resemble the photo's
    /// crop pixel for pixel.
    pub fn align_crop(&mut self, p: &FabricParams, gain: f64) -> Result<Option<CropOffset>> {
        let home = RenderSettings {
            window: self.crop_home,
            ..self.crop
        };
        let st = self.clamped(&home, gain, false);
        let found = crop_offset(p, &self.scene, &st, &self.crop_photo)?;
        if let Some(o) = found.filter(CropOffset::worth_moving) {
            let w = self.crop_home;
            self.set_crop_window(Window {
                x0: w.x0 + o.offset[0],
                y0: w.y0 + o.offset[1],
                x1: w.x1 + o.offset[0],
                y1: w.y1 + o.offset[1],
            })?;
        }
        Ok(found)
    }

    /// The model's crop window, as [`Objective::align_crop`] left it.
    pub fn crop_window(&self) -> Window {
        self.crop.window
    }

    /// The model's crop rendered over `window`, its cached sample geometry made again.
    fn set_crop_window(&mut self, window: Window) -> Result<()> {
        let old = self.crop;
        self.geometry
            .retain(|g| !(g.settings().window == old.window && g.settings().width == old.width));
        self.crop.window = window;
        let div = self.settings.jacobian_spp_divisor.max(1);
        for spp in [self.crop.spp, (self.crop.spp / div).max(1)] {
            let st = RenderSettings { spp, ..self.crop };
            if self.geometry.iter().all(|g| *g.settings() != st) {
                self.geometry.push(SampleGeometry::new(&self.scene, &st)?);
            }
        }
        // The crop's window is part of each render's key; the memory is cleared all the same.
        self.renders.lock().unwrap().clear();
        Ok(())
    }

    /// The low-frequency view's samples per photo pixel, as its geometry was made: its
    /// per-sample clamp acts on each such cluster's mean.
    pub(crate) fn lf_cluster(&self) -> u32 {
        self.geometry_of(&self.lf)
            .map_or(1, SampleGeometry::cluster)
    }

    /// Pixels of the fabric in the low-frequency view.
    pub fn mask_len(&self) -> usize {
        self.lf_mask.len()
    }

    /// `st` with the photo's sensor clamp, in the units of a render at gain 1: the photo
    /// saturates at `clamp` after the gain. The low-frequency view clamps every sample (each
    /// stands for one of the many sensor pixels a view pixel averages); the crop, at the
    /// photo's own resolution, clamps each pixel.
    pub(crate) fn clamped(
        &self,
        st: &RenderSettings,
        gain: f64,
        per_sample: bool,
    ) -> RenderSettings {
        RenderSettings {
            clamp: self.clamp.map(|level| SensorClamp {
                level: level / gain.max(1e-12),
                per_sample,
            }),
            ..*st
        }
    }

    /// The view's values at its own samples and, with `jac`, ∂pixel/∂θ at
    /// 1/`jacobian_spp_divisor` of them.
    fn view(
        &self,
        p: &FabricParams,
        st: &RenderSettings,
        jac: bool,
    ) -> Result<(Vec<[f64; 3]>, Option<PixelJacobians>)> {
        self.view_with(p, st, jac, self.settings.jacobian_spp_divisor)
    }

    /// `st` with 1/`div` of its samples (at least one), for a Jacobian.
    fn fewer(st: &RenderSettings, div: u32) -> RenderSettings {
        RenderSettings {
            spp: (st.spp / div.max(1)).max(1),
            ..*st
        }
    }

    fn view_with(
        &self,
        p: &FabricParams,
        st: &RenderSettings,
        jac: bool,
        div: u32,
    ) -> Result<(Vec<[f64; 3]>, Option<PixelJacobians>)> {
        let div = div.max(1);
        if !jac || div == 1 {
            return self.render_view(p, st, jac);
        }
        let (v, _) = self.render_view(p, st, false)?;
        let (_, d) = self.render_view(p, &Self::fewer(st, div), true)?;
        Ok((v, d))
    }

    pub(crate) fn render_view(
        &self,
        p: &FabricParams,
        st: &RenderSettings,
        jac: bool,
    ) -> Result<(Vec<[f64; 3]>, Option<PixelJacobians>)> {
        let cached = self.geometry_of(st);
        Ok(match (jac, self.settings.precise) {
            (false, false) => {
                if let Some(values) = self.remembered(p, st) {
                    return Ok((values, None));
                }
                let img = match cached {
                    Some(g) => render_cached(p, &self.scene, g, st.clamp)?,
                    None => render(p, &self.scene, st, None)?,
                };
                let values: Vec<[f64; 3]> = img.rgb.iter().map(|v| v.map(|x| x as f64)).collect();
                self.remember(p, st, &values);
                (values, None)
            }
            (true, false) => {
                let img = match cached {
                    Some(g) => render_jacobian_cached(p, &self.scene, g, st.clamp)?,
                    None => render_jacobian(p, &self.scene, st, None)?,
                };
                (
                    img.image.rgb.iter().map(|v| v.map(|x| x as f64)).collect(),
                    Some(PixelJacobians::F32(img.jacobian)),
                )
            }
            (_, true) => {
                let px = render_jacobian_f64(p, &self.scene, st)?;
                let v = px.iter().map(|q| q.0).collect();
                (
                    v,
                    jac.then(|| PixelJacobians::F64(px.iter().map(|q| q.1).collect())),
                )
            }
        })
    }

    /// Mean fabric colour of the render at `p` (gain 1) and of the photo, low-frequency view.
    pub fn mean_colours(&self, p: &FabricParams) -> Result<Option<([f64; 3], [f64; 3])>> {
        if self.lf_mask.is_empty() {
            return Ok(None);
        }
        let (v, _) = self.view(p, &self.lf, false)?;
        let (mut m, mut t) = ([0.0; 3], [0.0; 3]);
        for &i in &self.lf_mask {
            for c in 0..3 {
                m[c] += v[i][c];
                t[c] += self.lf_target[i][c];
            }
        }
        let k = self.lf_mask.len() as f64;
        Ok(Some((m.map(|x| x / k), t.map(|x| x / k))))
    }

    /// Colour statistic `k`: the power of the gain it scales with (means 1, covariances 2)
    /// and its residual weight (its normaliser and the texture weight, split nine ways).
    pub(crate) fn colour_weight(&self, k: usize) -> (i32, f64) {
        let wc = (self.settings.texture_weight / 9.0).sqrt();
        if k < 3 {
            (1, wc / self.colour_scale[0])
        } else {
            (2, wc / self.colour_scale[1])
        }
    }

    /// The photo's sensor clamp, in linear units after the gain.
    pub(crate) fn clamp(&self) -> Option<f64> {
        self.clamp
    }

    /// Every sample's top yarn and lobes in view `st` (unclamped) at `p`
    /// (`fabric_model::render::render_lobes_cached`).
    pub(crate) fn view_lobes(
        &self,
        p: &FabricParams,
        st: &RenderSettings,
    ) -> Result<Vec<Option<Lobes<f32>>>> {
        let g = self
            .geometry_of(st)
            .expect("the objective's views have their geometry made with it");
        Ok(render_lobes_cached(p, g)?)
    }

    /// A remembered value render of `st` at `p`, made the most recent.
    fn remembered(&self, p: &FabricParams, st: &RenderSettings) -> Option<Vec<[f64; 3]>> {
        let mut renders = self.renders.lock().unwrap();
        let i = renders
            .iter()
            .position(|r| r.settings == *st && r.params == *p)?;
        let r = renders.remove(i)?;
        let values = r.values.clone();
        renders.push_back(r);
        Some(values)
    }

    /// Remember a value render, forgetting the oldest beyond [`RENDER_MEMO`].
    fn remember(&self, p: &FabricParams, st: &RenderSettings, values: &[[f64; 3]]) {
        let mut renders = self.renders.lock().unwrap();
        if renders.len() == RENDER_MEMO {
            renders.pop_front();
        }
        renders.push_back(RememberedRender {
            params: p.clone(),
            settings: *st,
            values: values.to_vec(),
        });
    }

    /// The cached sample geometry of view `st` (its clamp aside), where it was made.
    fn geometry_of(&self, st: &RenderSettings) -> Option<&SampleGeometry> {
        let unclamped = RenderSettings { clamp: None, ..*st };
        self.geometry.iter().find(|g| *g.settings() == unclamped)
    }

    /// The low-frequency residual of pixel `i`, channel `c`, rendered as `value` at `gain`.
    fn lf_residual(&self, i: usize, c: usize, value: f64, gain: f64) -> f64 {
        (gain * value - self.lf_target[i][c]) / self.lf_scale
    }

    /// The loss (no gain prior) of views already rendered at `gain` with their clamps: the
    /// low-frequency view's fabric pixels in the mask's order, and the crop.
    pub(crate) fn loss_of_views(&self, lf: &[[f64; 3]], crop: &[[f64; 3]], gain: f64) -> f64 {
        let mut total = 0.0;
        for (v, &i) in lf.iter().zip(&self.lf_mask) {
            for c in 0..3 {
                let r = self.lf_residual(i, c, v[c], gain);
                total += 0.5 * r * r;
            }
        }
        total
            + self
                .texture_residuals_of(crop, gain)
                .iter()
                .map(|r| 0.5 * r * r)
                .sum::<f64>()
    }

    /// The texture residuals alone, values only.
    fn texture_residuals(&self, p: &FabricParams, gain: f64) -> Result<Vec<f64>> {
        let (v, _) = self.view(p, &self.clamped(&self.crop, gain, false), false)?;
        Ok(self.texture_residuals_of(&v, gain))
    }

    /// The crop (rendered at `gain`, in its units) as the photo's JPEG would leave it, where
    /// the photo is one (`jpeg.rs`): on the photo crop's block grid, whatever offset the
    /// model's crop was lined up at (its pixels stand for the photo crop's).
    fn as_photographed(&self, v: &[[f64; 3]], gain: f64) -> Option<Vec<[f64; 3]>> {
        let (grid, encoding) = self.jpeg?;
        let phase = [
            (self.crop_home.x0 as u32 + grid.origin[0]) as usize,
            (self.crop_home.y0 as u32 + grid.origin[1]) as usize,
        ];
        let n = self.crop.width as usize;
        Some(round_trip(v, n, gain, phase, grid.quality, encoding))
    }

    /// The texture term the answer `p` would leave against a photo of itself: its crop
    /// rendered again as the held-out photos are (twice the crop's samples, another seed,
    /// through the photo's JPEG where it is one) taken as the photo's crop. What the
    /// model's sampling noise alone leaves at `p`: the texture term's floor there, which
    /// varies with the fabric (the truths' own texture terms on 40 held-out photos were
    /// 3.7 · 10⁻⁵ – 0.053; docs/results.md, "The restarts' gate against the answer's floor").
    pub fn texture_floor(&self, p: &FabricParams, gain: f64) -> Result<f64> {
        let st = self.clamped(&self.crop, gain, false);
        let (model, _) = self.view(p, &st, false)?;
        let again = RenderSettings {
            spp: 2 * st.spp,
            seed: st.seed ^ 0xf1002,
            ..st
        };
        let (photo, _) = self.render_view(p, &again, false)?;
        let photographed = self.as_photographed(&photo, gain);
        let banded = photographed.as_deref().unwrap_or(&photo);
        let g2 = gain * gain;
        let target: [Vec<f64>; 3] = std::array::from_fn(|c| {
            self.bands
                .energies(&banded.iter().map(|q| q[c]).collect::<Vec<_>>())
                .iter()
                .map(|e| g2 * e)
                .collect()
        });
        let stats = colour_stats(&photo);
        let colours: [f64; 9] =
            std::array::from_fn(|k| gain.powi(self.colour_weight(k).0) * stats[k]);
        let r = self.texture_residuals_against(&model, gain, &target, &colours);
        Ok(r.iter().map(|x| 0.5 * x * x).sum())
    }

    /// The texture residuals of a crop rendered at `gain` with its clamp.
    fn texture_residuals_of(&self, v: &[[f64; 3]], gain: f64) -> Vec<f64> {
        self.texture_residuals_against(v, gain, &self.crop_target, &self.colour_target)
    }

    /// As [`Objective::texture_residuals_of`], against the band energies and colour
    /// statistics of another crop.
    fn texture_residuals_against(
        &self,
        v: &[[f64; 3]],
        gain: f64,
        crop_target: &[Vec<f64>; 3],
        colour_target: &[f64; 9],
    ) -> Vec<f64> {
        let nb = self.bands.count();
        let wt = (self.settings.texture_weight / (3 * nb) as f64).sqrt();
        let mut out = Vec::with_capacity(3 * nb);
        let photographed = self.as_photographed(v, gain);
        let banded = photographed.as_deref().unwrap_or(v);
        let energies: Vec<Vec<f64>> = (0..3)
            .into_par_iter()
            .map(|c| {
                self.bands
                    .energies(&banded.iter().map(|q| q[c]).collect::<Vec<_>>())
            })
            .collect();
        for (c, e) in energies.into_iter().enumerate() {
            let eps = self.crop_eps[c];
            for b in 0..nb {
                let model = gain * gain * e[b] + eps;
                out.push((model.ln() - (crop_target[c][b] + eps).ln()) * wt);
            }
        }
        let stats = colour_stats(v);
        for k in 0..9 {
            let (pow, w) = self.colour_weight(k);
            out.push((gain.powi(pow) * stats[k] - colour_target[k]) * w);
        }
        out
    }

    /// Residuals (and, with `jac`, their Jacobian) at `p` with overall gain `gain`.
    pub fn evaluate(
        &self,
        layout: &Layout,
        p: &FabricParams,
        gain: f64,
        jac: bool,
    ) -> Result<Evaluation> {
        self.evaluate_with(layout, p, gain, jac, self.settings.jacobian_spp_divisor)
    }

    /// As [`Objective::evaluate`], the Jacobian from every sample: for the Laplace
    /// uncertainty, where the Jacobian's own noise would read as information.
    pub fn evaluate_exact(
        &self,
        layout: &Layout,
        p: &FabricParams,
        gain: f64,
    ) -> Result<Evaluation> {
        self.evaluate_with(layout, p, gain, true, 1)
    }

    fn evaluate_with(
        &self,
        layout: &Layout,
        p: &FabricParams,
        gain: f64,
        jac: bool,
        div: u32,
    ) -> Result<Evaluation> {
        let cols = layout.dim();
        let gcol = layout.gain.then_some(layout.free.len());
        let mut res = Vec::new();
        let mut rows: Vec<Vec<f64>> = Vec::new();
        let mut terms = Terms::default();

        // Low frequency. Clamped samples carry no derivative; the gain's column counts them
        // as if they were not clamped (the render returns only their mean), which slows
        // Gauss–Newton's gain step on saturated highlights but leaves the loss exact.
        let lf_st = self.clamped(&self.lf, gain, true);
        let crop_st = self.clamped(&self.crop, gain, false);
        let (lf_v, lf_d) = self.view_with(p, &lf_st, jac, div)?;
        let (crop_v, crop_d) = self.view_with(p, &crop_st, jac, div)?;
        let (v, d) = (lf_v, lf_d);
        for &i in &self.lf_mask {
            for c in 0..3 {
                let r = self.lf_residual(i, c, v[i][c], gain);
                res.push(r);
                terms.low_frequency += 0.5 * r * r;
                if let Some(d) = &d {
                    let mut row = vec![0.0; cols];
                    for (k, &pi) in layout.free.iter().enumerate() {
                        row[k] = gain * d.at(i, c, pi) / self.lf_scale;
                    }
                    if let Some(g) = gcol {
                        row[g] = v[i][c] / self.lf_scale;
                    }
                    rows.push(row);
                }
            }
        }

        // Texture: log band energies, each channel. Through a JPEG photo's compression the
        // residuals take the compressed crop's energies, and the rows the log-derivatives of
        // the uncompressed one's (quantisation has no useful derivative).
        let (v, d) = (crop_v, crop_d);
        let nb = self.bands.count();
        let wt = (self.settings.texture_weight / (3 * nb) as f64).sqrt();
        let photographed = self.as_photographed(&v, gain);
        let g2 = gain * gain;
        // The three channels' band energies side by side (each a chain of FFTs).
        let banded: Vec<(Vec<f64>, Option<Vec<Vec<f64>>>, Option<Vec<f64>>)> = (0..3)
            .into_par_iter()
            .map(|c| {
                let img: Vec<f64> = v.iter().map(|q| q[c]).collect();
                let (e, de) = match &d {
                    Some(d) => {
                        // The densities' texture columns are finite differences (below): their
                        // forward-mode images are left empty, and their spectra not computed.
                        let dimg: Vec<Vec<f64>> = layout
                            .free
                            .iter()
                            .map(|&pi| match CONTINUOUS[pi].quantity {
                                Quantity::Density => Vec::new(),
                                _ => d.image(c, pi),
                            })
                            .collect();
                        let (e, de) = self.bands.energies_with_jacobian(&img, &dimg);
                        (e, Some(de))
                    }
                    None => (self.bands.energies(&img), None),
                };
                let compressed = photographed.as_ref().map(|p| {
                    self.bands
                        .energies(&p.iter().map(|q| q[c]).collect::<Vec<_>>())
                });
                (e, de, compressed)
            })
            .collect();
        for (c, (e, de, compressed)) in banded.into_iter().enumerate() {
            let eps = self.crop_eps[c];
            for b in 0..nb {
                let model = g2 * e[b] + eps;
                let seen = compressed.as_ref().map_or(model, |ej| g2 * ej[b] + eps);
                let r = (seen.ln() - (self.crop_target[c][b] + eps).ln()) * wt;
                res.push(r);
                terms.texture += 0.5 * r * r;
                if let Some(de) = &de {
                    let mut row = vec![0.0; cols];
                    for k in 0..layout.free.len() {
                        row[k] = g2 * de[b][k] / model * wt;
                    }
                    if let Some(g) = gcol {
                        row[g] = 2.0 * gain * e[b] / model * wt;
                    }
                    rows.push(row);
                }
            }
        }
        let stats = colour_stats(&v);
        let dstats = d
            .as_ref()
            .map(|d| colour_stats_jacobian(&v, d, &layout.free));
        for k in 0..9 {
            let (pow, w) = self.colour_weight(k);
            let g = gain.powi(pow);
            let r = (g * stats[k] - self.colour_target[k]) * w;
            res.push(r);
            terms.texture += 0.5 * r * r;
            if let Some(ds) = &dstats {
                let mut row = vec![0.0; cols];
                for (j, dj) in ds.iter().enumerate() {
                    row[j] = g * dj[k] * w;
                }
                if let Some(gc) = gcol {
                    row[gc] = pow as f64 * gain.powi(pow - 1) * stats[k] * w;
                }
                rows.push(row);
            }
        }

        // Gain prior (1e-2: far weaker than the data wherever the data speaks).
        if let Some(g) = gcol {
            let w = 0.1 / self.settings.gain_prior_sigma;
            let r = gain.ln() * w;
            res.push(r);
            terms.gain_prior = 0.5 * r * r;
            if jac {
                let mut row = vec![0.0; cols];
                row[g] = w / gain;
                rows.push(row);
            }
        }
        terms.total = terms.low_frequency + terms.texture + terms.gain_prior;

        // Texture density columns by central differences: a density moves the yarn cells'
        // boundaries across the crop, and a forward-mode derivative has no boundary term.
        // They take the crop's full sampling: from a quarter of it (a third faster per fit)
        // or as forward differences, the refinement ended at up to 1.6× and 2.6× the loss
        // on held-out photos (docs/results.md): the 2-spp crop's aliasing is another
        // objective's derivative, and the texture loss is rough at the step's scale. The
        // low-frequency view averages over many cells, where the boundary terms cancel in
        // expectation, and keeps its forward-mode column (see the test below).
        if jac {
            let v0 = p.continuous();
            let tex0 = self.lf_mask.len() * 3;
            // Every density's two renders side by side: each is a small render whose band
            // energies run on one thread.
            let densities: Vec<(usize, f64)> = layout
                .free
                .iter()
                .enumerate()
                .filter(|(_, &pi)| CONTINUOUS[pi].quantity == Quantity::Density)
                .map(|(k, &pi)| (k, DENSITY_STEP * v0[pi]))
                .collect();
            let at = |k: usize, x: f64| -> Result<Vec<f64>> {
                let mut v = v0;
                v[layout.free[k]] = x;
                let mut q = p.clone();
                q.set_continuous(&v);
                self.texture_residuals(&q, gain)
            };
            let columns: Vec<Result<(Vec<f64>, Vec<f64>)>> = densities
                .par_iter()
                .map(|&(k, h)| {
                    let x = v0[layout.free[k]];
                    let (rp, rm) = rayon::join(|| at(k, x + h), || at(k, x - h));
                    Ok((rp?, rm?))
                })
                .collect();
            for (&(k, h), column) in densities.iter().zip(columns) {
                let (rp, rm) = column?;
                for (i, (a, b)) in rp.iter().zip(&rm).enumerate() {
                    rows[tex0 + i][k] = (a - b) / (2.0 * h);
                }
            }
        }
        if jac {
            self.width_columns(layout, p, gain, &mut rows)?;
        }
        Ok(Evaluation {
            residuals: res,
            jacobian: jac.then_some(rows),
            terms,
        })
    }

    /// The yarn widths' columns of every residual by finite differences at [`WIDTH_STEP`]
    /// (central, one-sided at the bound of full width): the edge between a yarn and what
    /// shows beside it moves with the width, and the low-frequency view's boundary terms do
    /// not cancel as the density's do (a wider yarn covers more, it does not move over).
    fn width_columns(
        &self,
        layout: &Layout,
        p: &FabricParams,
        gain: f64,
        rows: &mut [Vec<f64>],
    ) -> Result<()> {
        let v0 = p.continuous();
        for (k, &pi) in layout.free.iter().enumerate() {
            if CONTINUOUS[pi].quantity != Quantity::Width {
                continue;
            }
            let valid = CONTINUOUS[pi].valid;
            let (lo, hi) = (
                (v0[pi] - WIDTH_STEP).max(valid.min),
                (v0[pi] + WIDTH_STEP).min(valid.max),
            );
            let at = |x: f64| -> Result<Vec<f64>> {
                let mut v = v0;
                v[pi] = x;
                let mut q = p.clone();
                q.set_continuous(&v);
                Ok(self.evaluate(layout, &q, gain, false)?.residuals)
            };
            let (rp, rm) = (at(hi)?, at(lo)?);
            for (row, (a, b)) in rows.iter_mut().zip(rp.iter().zip(&rm)) {
                row[k] = (a - b) / (hi - lo);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fabric_model::{RenderSettings as RS, Scene};

    /// A photo of `truth` on the default cylinder at `side`² (2 spp), with the scene's
    /// exposure or `exposure`.
    fn photo_of(truth: &FabricParams, side: u32, exposure: Option<f64>) -> (PreparedScene, Photo) {
        let mut sc = Scene::default_cylinder();
        sc.camera.width = side;
        sc.camera.height = side;
        if let Some(e) = exposure {
            sc.image.exposure = e;
        }
        let ps = sc.prepare().unwrap();
        let img = render(truth, &ps, &RS::full(&ps, 2, 9), None).unwrap();
        (ps, Photo::from_linear(side, img.rgb))
    }

    /// A Jacobian evaluated where the last value-only evaluation was reuses its views: the
    /// same residuals and Jacobian as without it.
    #[test]
    fn the_jacobian_after_a_value_at_the_same_point_is_unchanged() {
        let truth = FabricParams::example_twill();
        let (ps, photo) = photo_of(&truth, 128, None);
        let settings = LossSettings {
            lf_size: 16,
            lf_spp: 16,
            crop_size: 32,
            crop_spp: 4,
            ..LossSettings::default()
        };
        let mut p = truth.clone();
        p.weft.roughness *= 1.3;
        let layout = Layout {
            free: (0..CONTINUOUS_COUNT).collect(),
            gain: true,
        };
        let fresh = Objective::new(&photo, &ps, settings, &p, 1).unwrap();
        let want = fresh.evaluate(&layout, &p, 1.2, true).unwrap();
        let obj = Objective::new(&photo, &ps, settings, &p, 1).unwrap();
        let value = obj.evaluate(&layout, &p, 1.2, false).unwrap();
        assert_eq!(obj.renders.lock().unwrap().len(), 2);
        let got = obj.evaluate(&layout, &p, 1.2, true).unwrap();
        assert_eq!(value.residuals, want.residuals);
        assert_eq!(got.residuals, want.residuals);
        assert_eq!(got.jacobian, want.jacobian);
        // Another gain (another clamp) is not taken from the cache.
        let other = obj.evaluate(&layout, &p, 0.7, true).unwrap();
        let other_fresh = fresh.evaluate(&layout, &p, 0.7, true).unwrap();
        assert_eq!(other.residuals, other_fresh.residuals);
        // The memory keeps the last renders only; a point forgotten renders the same again.
        for k in 0..RENDER_MEMO {
            let mut q = p.clone();
            q.warp.roughness *= 1.0 + 0.01 * (k + 1) as f64;
            obj.evaluate(&layout, &q, 1.2, false).unwrap();
        }
        assert_eq!(obj.renders.lock().unwrap().len(), RENDER_MEMO);
        let again = obj.evaluate(&layout, &p, 1.2, false).unwrap();
        assert_eq!(again.residuals, value.residuals);
    }

    /// The full loss's gradient Jᵀr against central finite differences, every coordinate.
    #[test]
    fn gradient_matches_finite_differences() {
        let mut truth = FabricParams::example_twill();
        truth.noise_level = 3;
        // Nothing saturates: a clamped pixel's derivative is exactly zero (render.rs tests
        // it), and the jumps of the clamp would swamp the secant comparison below.
        let (ps, photo) = photo_of(&truth, 256, Some(0.3));
        assert!((0..256).all(|y| (0..256).all(|x| photo.at(x, y).iter().all(|&v| v < 0.9 / 1.1))));
        let settings = LossSettings {
            lf_size: 32,
            lf_spp: 16,
            crop_size: 64,
            crop_spp: 2,
            precise: true,
            jacobian_spp_divisor: 1,
            ..LossSettings::default()
        };
        let mut start = truth.clone();
        start.warp.density *= 1.03;
        start.weft.roughness *= 1.2;
        start.warp.diffuse[1] *= 0.9;
        start.optical_thickness = 0.7;
        // One width inside its range (a central secant), one at full width (one-sided).
        start.weft.width = 0.85;
        let obj = Objective::new(&photo, &ps, settings, &start, 1).unwrap();
        let layout = Layout {
            free: (0..CONTINUOUS_COUNT).collect(),
            gain: true,
        };
        let gain = 1.1;
        let ev = obj.evaluate(&layout, &start, gain, true).unwrap();
        let j = ev.jacobian.unwrap();
        let grad: Vec<f64> = (0..layout.dim())
            .map(|k| j.iter().zip(&ev.residuals).map(|(row, r)| row[k] * r).sum())
            .collect();
        let cost =
            |p: &FabricParams, g: f64| obj.evaluate(&layout, p, g, false).unwrap().terms.total;
        let lf_rows = obj.mask_len() * 3;
        let v0 = start.continuous();
        for k in 0..layout.dim() {
            if k < CONTINUOUS_COUNT && CONTINUOUS[k].quantity == Quantity::Density {
                // The sampled loss jumps where a sample crosses a cell boundary. Low frequency:
                // a step too small to cross any, against the cost. Texture: the column must
                // be the central difference of the texture residuals that `evaluate` itself
                // returns, at the objective's own step (the secant is the derivative of the
                // loss a user sees at that scale; J·r(θ) and the cost's secant differ by the
                // jumps' curvature, so they are not compared).
                let h = 1e-8 * v0[k];
                let at = |x: f64| {
                    let mut v = v0;
                    v[k] = x;
                    let mut q = start.clone();
                    q.set_continuous(&v);
                    obj.evaluate(&layout, &q, gain, false).unwrap()
                };
                let (ea, eb) = (at(v0[k] + h), at(v0[k] - h));
                let fd = (ea.terms.low_frequency - eb.terms.low_frequency) / (2.0 * h);
                let g: f64 = (0..lf_rows).map(|i| j[i][k] * ev.residuals[i]).sum();
                assert!(
                    (fd - g).abs() <= 0.02 * fd.abs().max(g.abs()) + 1e-9,
                    "{} (low frequency): {g} vs finite difference {fd}",
                    layout.names()[k]
                );
                let h = DENSITY_STEP * v0[k];
                let (ra, rb) = (at(v0[k] + h).residuals, at(v0[k] - h).residuals);
                for i in lf_rows..j.len() - 1 {
                    let secant = (ra[i] - rb[i]) / (2.0 * h);
                    assert!(
                        (j[i][k] - secant).abs() <= 1e-9 * (1.0 + secant.abs()),
                        "{} (texture row {i}): {} vs the residuals' secant {secant}",
                        layout.names()[k],
                        j[i][k]
                    );
                }
                continue;
            }
            if k < CONTINUOUS_COUNT && CONTINUOUS[k].quantity == Quantity::Width {
                // Every row is the secant of the residuals `evaluate` returns at the
                // objective's width step, one-sided at a full width.
                let at = |x: f64| {
                    let mut v = v0;
                    v[k] = x;
                    let mut q = start.clone();
                    q.set_continuous(&v);
                    obj.evaluate(&layout, &q, gain, false).unwrap().residuals
                };
                let (hi, lo) = ((v0[k] + WIDTH_STEP).min(1.0), v0[k] - WIDTH_STEP);
                let (ra, rb) = (at(hi), at(lo));
                let mut moved = 0;
                for i in 0..j.len() {
                    let secant = (ra[i] - rb[i]) / (hi - lo);
                    assert!(
                        (j[i][k] - secant).abs() <= 1e-9 * (1.0 + secant.abs()),
                        "{} (row {i}): {} vs the residuals' secant {secant}",
                        layout.names()[k],
                        j[i][k]
                    );
                    moved += (secant != 0.0) as usize;
                }
                assert!(moved > 100, "{}: {moved} rows move", layout.names()[k]);
                continue;
            }
            let (fd, h) = if k < CONTINUOUS_COUNT {
                let h = 1e-5 * (1.0 + v0[k].abs());
                let mut a = v0;
                let mut b = v0;
                a[k] += h;
                b[k] -= h;
                let (mut pa, mut pb) = (start.clone(), start.clone());
                pa.set_continuous(&a);
                pb.set_continuous(&b);
                ((cost(&pa, gain) - cost(&pb, gain)) / (2.0 * h), h)
            } else {
                let h = 1e-6;
                (
                    (cost(&start, gain + h) - cost(&start, gain - h)) / (2.0 * h),
                    h,
                )
            };
            let scale = grad.iter().map(|g| g.abs()).fold(0.0, f64::max);
            let tol = 1e-6 * scale + 1e-5 * fd.abs();
            assert!(
                (fd - grad[k]).abs() <= tol,
                "{}: analytic {} vs finite difference {fd} (h {h})",
                layout.names()[k],
                grad[k]
            );
        }
    }
}
