//! The parallel renderer: values (f32) and values with the Jacobian ∂pixel/∂θ (forward-mode
//! duals), from the same shading code.
//!
//! Each output pixel covers a rectangle of a window of the full image; samples inside it are
//! a Hammersley set with a per-pixel Cranley–Patterson shift (stratified for any count,
//! deterministic for a seed). Pixels are independent, so rows run in parallel with rayon and
//! the result does not depend on the thread count.

use crate::error::ModelError;
use crate::limits::{MAX_IMAGE_SIDE, MAX_SPP};
use crate::params::{FabricParams, CONTINUOUS_COUNT};
use crate::real::{Dual32, Dual64, Partials};
use crate::sampler::PixelSampler;
use crate::scene::PreparedScene;
use crate::shading::{
    lobes, local_to_global, shade, Lobes, NoiseCache, Shader, ShadingPoint, LOCAL_COUNT,
};
use rayon::prelude::*;

/// A rectangle of the full-resolution image, in pixels (x right, y down).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Window {
    pub fn full(scene: &PreparedScene) -> Self {
        Self {
            x0: 0.0,
            y0: 0.0,
            x1: scene.width() as f64,
            y1: scene.height() as f64,
        }
    }
}

/// What to render: which part of the image, at which resolution, how many samples.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    pub window: Window,
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub seed: u64,
    /// A sensor clamp of this render's own, after the scene's exposure and before its clamp
    /// (`None`: only the scene's). The fitter uses it to mirror how a photo saturates.
    pub clamp: Option<SensorClamp>,
}

/// Where a sensor saturates: linear values above `level` read `level` and do not respond to
/// the parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorClamp {
    pub level: f64,
    /// Clamp every sample rather than the pixel's mean: an output pixel that stands for the
    /// average of many sensor pixels (a downsampled view of a photo) sees each of them
    /// saturate on its own, so averaging first would overestimate a highlight.
    pub per_sample: bool,
}

impl RenderSettings {
    /// The whole image at the scene's own resolution.
    pub fn full(scene: &PreparedScene, spp: u32, seed: u64) -> Self {
        Self {
            window: Window::full(scene),
            width: scene.width(),
            height: scene.height(),
            spp,
            seed,
            clamp: None,
        }
    }
    pub fn validate(&self) -> Result<(), ModelError> {
        let w = &self.window;
        if !(w.x0.is_finite() && w.y0.is_finite() && w.x1 > w.x0 && w.y1 > w.y0) {
            return Err(ModelError::Render(format!(
                "render window {w:?} is empty or not finite"
            )));
        }
        let side = 1..=MAX_IMAGE_SIDE;
        if !side.contains(&self.width) || !side.contains(&self.height) {
            return Err(ModelError::Render(format!(
                "output size {}x{} is out of range [1, {MAX_IMAGE_SIDE}]",
                self.width, self.height
            )));
        }
        if !(1..=MAX_SPP).contains(&self.spp) {
            return Err(ModelError::Render(format!(
                "samples per pixel {} is out of range [1, {MAX_SPP}]",
                self.spp
            )));
        }
        Ok(())
    }
}

/// A linear RGB image with its fabric coverage (fraction of samples that hit the fabric).
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<[f32; 3]>,
    pub coverage: Vec<f32>,
}

/// A render with ∂pixel/∂θ: `jacobian[p][c][i]` is the derivative of channel `c` of pixel
/// `p` with respect to continuous parameter `i` (ordered as `CONTINUOUS_NAMES`).
#[derive(Clone, Debug)]
pub struct JacobianImage {
    pub image: Image,
    pub jacobian: Vec<[[f32; CONTINUOUS_COUNT]; 3]>,
}

/// One pixel's result in full precision.
#[derive(Clone, Copy)]
struct PixelOut {
    value: [f64; 3],
    coverage: f64,
    d: [[f64; CONTINUOUS_COUNT]; 3],
}

/// The shading point of sample `i` of output pixel (ix, iy), `None` where it misses the
/// fabric: everything about a sample that the fabric's parameters do not change.
fn sample_point(
    scene: &PreparedScene,
    st: &RenderSettings,
    sampler: &PixelSampler,
    ix: u32,
    iy: u32,
    i: u32,
) -> Option<ShadingPoint> {
    let (u, v) = sampler.sample(i);
    point_at(scene, st, ix, iy, (u, v))
}

/// The shading point at position `(u, v)` (in pixel units, 0..1 inside the pixel; a little
/// outside is allowed) of output pixel (ix, iy).
fn point_at(
    scene: &PreparedScene,
    st: &RenderSettings,
    ix: u32,
    iy: u32,
    (u, v): (f64, f64),
) -> Option<ShadingPoint> {
    let w = &st.window;
    let sx = (w.x1 - w.x0) / st.width as f64;
    let sy = (w.y1 - w.y0) / st.height as f64;
    let im = &scene.scene.image;
    let px = w.x0 + (ix as f64 + u) * sx;
    let py = w.y0 + (iy as f64 + v) * sy;
    let hit = scene.hit(scene.ray(px, py))?;
    let to_light = scene.light_pos - hit.position;
    let d2 = to_light.length_squared();
    let mut irradiance = im.exposure * scene.scene.light.intensity / d2;
    if let Some(s) = im.vignette_sigma_px {
        let (cx, cy) = (scene.width() as f64 * 0.5, scene.height() as f64 * 0.5);
        irradiance *= (-0.5 / (s * s) * ((px - cx).powi(2) + (py - cy).powi(2))).exp();
    }
    Some(ShadingPoint {
        s_mm: hit.s_mm,
        t_mm: hit.t_mm,
        wi: hit.to_local(to_light / d2.sqrt()),
        wo: hit.to_local((scene.camera_pos - hit.position).normalize()),
        irradiance,
    })
}

/// The shading points of every sample of a view, computed once: a fit renders the same
/// views of the same scene hundreds of times with other parameters, and the camera ray,
/// the surface hit and the light and view directions were a quarter of each render
/// (docs/results.md). Rendering through it gives the same pixels as rendering directly.
pub struct SampleGeometry {
    /// The view (its clamp is not part of the geometry: it is given per render).
    settings: RenderSettings,
    /// `settings.spp` points per pixel, pixels row-major; `None` for a sample that misses.
    points: Vec<Option<ShadingPoint>>,
    /// Each run of this many consecutive samples of a pixel stands for one sensor pixel
    /// ([`SampleGeometry::clustered`]): a per-sample clamp acts on their mean.
    cluster: u32,
}

/// The shading points of view `st` as `st.spp / cluster` clusters per pixel, each
/// `cluster` points stratified over a square `footprint` output pixels wide around a
/// centre; the centres are the pixel's stratified set of that many samples.
fn clustered_points(
    scene: &PreparedScene,
    st: &RenderSettings,
    cluster: u32,
    footprint: f64,
) -> Vec<Option<ShadingPoint>> {
    let centres = st.spp / cluster;
    let side = (cluster as f64).sqrt().round().max(1.0) as u32;
    (0..st.height)
        .into_par_iter()
        .flat_map_iter(|iy| {
            (0..st.width).flat_map(move |ix| {
                let sampler = PixelSampler::new(st.seed, ix, iy, centres);
                let jitter = PixelSampler::new(st.seed ^ 0xc1a5_7e55, ix, iy, cluster);
                (0..centres).flat_map(move |c| {
                    let (cu, cv) = sampler.sample(c);
                    (0..cluster).map(move |j| {
                        // A side × side grid of strata, jittered by the second set.
                        let (ju, jv) = jitter.sample((j + c) % cluster);
                        let (gx, gy) = ((j % side) as f64, (j / side) as f64);
                        let du = ((gx + ju) / side as f64 - 0.5) * footprint;
                        let dv = ((gy + jv) / side as f64 - 0.5) * footprint;
                        point_at(scene, st, ix, iy, (cu + du, cv + dv))
                    })
                })
            })
        })
        .collect()
}

/// The shading points of the pixels `x0..x1` × `y0..y1` of the view `st`, `st.spp` per
/// pixel, pixels row-major, each sample seeded by its pixel in `st`.
fn sample_points(
    scene: &PreparedScene,
    st: &RenderSettings,
    (x0, y0, x1, y1): (u32, u32, u32, u32),
) -> Vec<Option<ShadingPoint>> {
    let n = st.spp;
    (y0..y1)
        .into_par_iter()
        .flat_map_iter(|iy| {
            (x0..x1).flat_map(move |ix| {
                let sampler = PixelSampler::new(st.seed, ix, iy, n);
                (0..n).map(move |i| sample_point(scene, st, &sampler, ix, iy, i))
            })
        })
        .collect()
}

impl SampleGeometry {
    pub fn new(scene: &PreparedScene, st: &RenderSettings) -> Result<Self, ModelError> {
        st.validate()?;
        Ok(Self {
            settings: RenderSettings { clamp: None, ..*st },
            points: sample_points(scene, st, (0, 0, st.width, st.height)),
            cluster: 1,
        })
    }

    /// The view `st` sampled as clusters of `cluster` points (a square number), each over a
    /// square `footprint` output pixels wide: a downsampled view of a photo whose sensor
    /// pixels clamp on their own mean, with each cluster standing for one sensor pixel
    /// (`footprint` is then the sensor pixel's width in output pixels). `st.spp` counts
    /// every point and must be a multiple of `cluster`.
    pub fn clustered(
        scene: &PreparedScene,
        st: &RenderSettings,
        cluster: u32,
        footprint: f64,
    ) -> Result<Self, ModelError> {
        st.validate()?;
        if cluster == 0 || st.spp % cluster != 0 {
            return Err(ModelError::Render(format!(
                "{} samples per pixel do not make clusters of {cluster}",
                st.spp
            )));
        }
        Ok(Self {
            settings: RenderSettings { clamp: None, ..*st },
            points: clustered_points(scene, st, cluster, footprint),
            cluster,
        })
    }

    /// The samples a per-sample clamp averages before it clamps (1 unless clustered).
    pub fn cluster(&self) -> u32 {
        self.cluster
    }

    /// The pixels `x0..x1` × `y0..y1` of the view `st` alone, each sampled exactly as
    /// `st`'s own render samples it (a sample's position is seeded by its pixel in `st`):
    /// rendered through it, a part of a view gives that part's pixels of the whole view's
    /// render, bit for bit, at the cost of its own pixels.
    pub fn of_pixels(
        scene: &PreparedScene,
        st: &RenderSettings,
        (x0, y0, x1, y1): (u32, u32, u32, u32),
    ) -> Result<Self, ModelError> {
        st.validate()?;
        if !(x0 < x1 && y0 < y1 && x1 <= st.width && y1 <= st.height) {
            return Err(ModelError::Render(format!(
                "pixels {x0}..{x1} × {y0}..{y1} are not a part of a {}×{} view",
                st.width, st.height
            )));
        }
        let points = sample_points(scene, st, (x0, y0, x1, y1));
        let w = &st.window;
        let (sx, sy) = (
            (w.x1 - w.x0) / st.width as f64,
            (w.y1 - w.y0) / st.height as f64,
        );
        let window = Window {
            x0: w.x0 + x0 as f64 * sx,
            y0: w.y0 + y0 as f64 * sy,
            x1: w.x0 + x1 as f64 * sx,
            y1: w.y0 + y1 as f64 * sy,
        };
        Ok(Self {
            settings: RenderSettings {
                window,
                width: x1 - x0,
                height: y1 - y0,
                clamp: None,
                ..*st
            },
            points,
            cluster: 1,
        })
    }

    /// The view it was made for (without a clamp).
    pub fn settings(&self) -> &RenderSettings {
        &self.settings
    }

    fn pixel(&self, ix: u32, iy: u32) -> &[Option<ShadingPoint>] {
        let n = self.settings.spp as usize;
        let k = (iy as usize * self.settings.width as usize + ix as usize) * n;
        &self.points[k..k + n]
    }
}

/// Where a render's samples come from: computed as it goes, or a view's cached geometry.
#[derive(Clone, Copy)]
enum Samples<'a> {
    Direct,
    Cached(&'a SampleGeometry),
}

/// Render one pixel at output position (ix, iy).
fn render_pixel<R: Partials>(
    sh: &Shader<R>,
    scene: &PreparedScene,
    samples: Samples,
    st: &RenderSettings,
    ix: u32,
    iy: u32,
    cache: &mut NoiseCache,
) -> PixelOut {
    let im = &scene.scene.image;
    let n = st.spp;
    let sample_clamp = st.clamp.filter(|c| c.per_sample).map(|c| c.level);
    // The pixel's clamps, strictest first: this render's own (per pixel), then the scene's.
    let pixel_clamp = match (st.clamp.filter(|c| !c.per_sample), im.clamp) {
        (Some(a), Some(b)) => Some(a.level.min(b)),
        (Some(a), None) => Some(a.level),
        (None, b) => b,
    };
    let mut out = PixelOut {
        value: [0.0; 3],
        coverage: 0.0,
        d: [[0.0; CONTINUOUS_COUNT]; 3],
    };
    let mut hits = 0u32;
    let mut add = |pt: &ShadingPoint| {
        hits += 1;
        let (kind, rgb) = shade(sh, pt, cache);
        // Only a Jacobian render scatters partials: value renders skip the table.
        let map = (R::COUNT > 0).then(|| local_to_global(kind));
        for c in 0..3 {
            let v = rgb[c].value();
            if let Some(cl) = sample_clamp.filter(|&cl| v > cl) {
                out.value[c] += cl;
                continue;
            }
            out.value[c] += v;
            if let Some(map) = &map {
                for (l, &g) in map.iter().enumerate() {
                    out.d[c][g] += rgb[c].partial(l);
                }
            }
        }
    };
    match samples {
        Samples::Direct => {
            let sampler = PixelSampler::new(st.seed, ix, iy, n);
            for i in 0..n {
                if let Some(pt) = sample_point(scene, st, &sampler, ix, iy, i) {
                    add(&pt);
                }
            }
        }
        Samples::Cached(g) => match sample_clamp.filter(|_| g.cluster > 1) {
            Some(cl) => {
                for run in g.pixel(ix, iy).chunks(g.cluster as usize) {
                    add_cluster(sh, run, cl, &mut out, &mut hits, cache);
                }
            }
            None => g.pixel(ix, iy).iter().flatten().for_each(&mut add),
        },
    }
    let inv = 1.0 / n as f64;
    out.coverage = hits as f64 * inv;
    let miss = 1.0 - out.coverage;
    for c in 0..3 {
        out.value[c] = out.value[c] * inv + im.background[c] * miss;
        if let Some(cl) = pixel_clamp {
            if out.value[c] > cl {
                // A saturated sensor pixel does not respond to the parameters.
                out.value[c] = cl;
                if R::COUNT > 0 {
                    out.d[c] = [0.0; CONTINUOUS_COUNT];
                }
                continue;
            }
        }
        if R::COUNT > 0 {
            for g in 0..CONTINUOUS_COUNT {
                out.d[c][g] *= inv;
            }
        }
    }
    out
}

/// One cluster of samples (a sensor pixel) into `out`: each channel of the cluster's mean
/// over its hits clamped at `cl`, a clamped channel with no derivatives.
fn add_cluster<R: Partials>(
    sh: &Shader<R>,
    run: &[Option<ShadingPoint>],
    cl: f64,
    out: &mut PixelOut,
    hits: &mut u32,
    cache: &mut NoiseCache,
) {
    let mut value = [0.0; 3];
    let mut d = [[0.0; CONTINUOUS_COUNT]; 3];
    let mut h = 0u32;
    for pt in run.iter().flatten() {
        h += 1;
        let (kind, rgb) = shade(sh, pt, cache);
        let map = (R::COUNT > 0).then(|| local_to_global(kind));
        for c in 0..3 {
            value[c] += rgb[c].value();
            if let Some(map) = &map {
                for (l, &g) in map.iter().enumerate() {
                    d[c][g] += rgb[c].partial(l);
                }
            }
        }
    }
    if h == 0 {
        return;
    }
    *hits += h;
    for c in 0..3 {
        if value[c] > cl * h as f64 {
            out.value[c] += cl * h as f64;
            continue;
        }
        out.value[c] += value[c];
        if R::COUNT > 0 {
            for g in 0..CONTINUOUS_COUNT {
                out.d[c][g] += d[c][g];
            }
        }
    }
}

/// Progress callback: called with the number of rows just finished.
pub type Progress<'a> = Option<&'a (dyn Fn(u64) + Sync)>;

fn prepare<R: Partials>(
    params: &FabricParams,
    st: &RenderSettings,
) -> Result<Shader<R>, ModelError> {
    st.validate()?;
    params.validate().map_err(ModelError::Params)?;
    Shader::<R>::new(params)
}

/// Render into preallocated row-major buffers, one rayon task per row. `jacobian`, when
/// given, receives ∂pixel/∂θ (R must then carry partials).
#[allow(clippy::too_many_arguments)]
fn render_into<R: Partials>(
    sh: &Shader<R>,
    scene: &PreparedScene,
    samples: Samples,
    st: &RenderSettings,
    progress: Progress,
    rgb: &mut [[f32; 3]],
    coverage: &mut [f32],
    jacobian: Option<&mut [[[f32; CONTINUOUS_COUNT]; 3]]>,
) {
    let w = st.width as usize;
    // One noise cache per rayon job, kept across its rows (NoiseCache: it never changes a pixel).
    let row = |cache: &mut NoiseCache,
               iy: usize,
               rgb: &mut [[f32; 3]],
               cov: &mut [f32],
               mut jac: Option<&mut [[[f32; CONTINUOUS_COUNT]; 3]]>| {
        for ix in 0..w {
            let p = render_pixel(sh, scene, samples, st, ix as u32, iy as u32, cache);
            rgb[ix] = p.value.map(|v| v as f32);
            cov[ix] = p.coverage as f32;
            if let Some(j) = jac.as_deref_mut() {
                j[ix] = p.d.map(|r| r.map(|x| x as f32));
            }
        }
        if let Some(p) = progress {
            p(1);
        }
    };
    let rows = rgb
        .par_chunks_mut(w)
        .zip(coverage.par_chunks_mut(w))
        .enumerate();
    match jacobian {
        None => rows.for_each_init(NoiseCache::default, |cache, (iy, (r, c))| {
            row(cache, iy, r, c, None)
        }),
        Some(jac) => rows
            .zip(jac.par_chunks_mut(w))
            .for_each_init(NoiseCache::default, |cache, ((iy, (r, c)), j)| {
                row(cache, iy, r, c, Some(j))
            }),
    }
}

fn blank_image(st: &RenderSettings) -> Image {
    let n = st.width as usize * st.height as usize;
    Image {
        width: st.width,
        height: st.height,
        rgb: vec![[0.0; 3]; n],
        coverage: vec![0.0; n],
    }
}

/// Render values only (f32 shading).
pub fn render(
    params: &FabricParams,
    scene: &PreparedScene,
    st: &RenderSettings,
    progress: Progress,
) -> Result<Image, ModelError> {
    render_values(params, scene, Samples::Direct, st, progress)
}

/// Render values and ∂pixel/∂θ for every continuous parameter (f32 dual numbers).
pub fn render_jacobian(
    params: &FabricParams,
    scene: &PreparedScene,
    st: &RenderSettings,
    progress: Progress,
) -> Result<JacobianImage, ModelError> {
    render_values_and_jacobian(params, scene, Samples::Direct, st, progress)
}

/// [`render`] of `geometry`'s view (made from `scene`), with the sensor clamp `clamp`.
pub fn render_cached(
    params: &FabricParams,
    scene: &PreparedScene,
    geometry: &SampleGeometry,
    clamp: Option<SensorClamp>,
) -> Result<Image, ModelError> {
    let st = RenderSettings {
        clamp,
        ..geometry.settings
    };
    render_values(params, scene, Samples::Cached(geometry), &st, None)
}

/// [`render_jacobian`] of `geometry`'s view (made from `scene`), with the sensor clamp `clamp`.
pub fn render_jacobian_cached(
    params: &FabricParams,
    scene: &PreparedScene,
    geometry: &SampleGeometry,
    clamp: Option<SensorClamp>,
) -> Result<JacobianImage, ModelError> {
    let st = RenderSettings {
        clamp,
        ..geometry.settings
    };
    render_values_and_jacobian(params, scene, Samples::Cached(geometry), &st, None)
}

/// Every sample of `geometry`'s view, in the view's order (pixels row-major, `spp` each):
/// the top yarn's kind, its colour and its specular and diffuse lobes before the albedos
/// ([`crate::shading::lobes`]), or `None` where it misses the fabric. A sample's value in a
/// channel is k_s·specular + k_d·diffuse of that yarn's colour, so one pass gives a fit the value of
/// any albedos at this geometry, a per-sample clamp included (the render is linear in the
/// albedos, the clamp is not).
pub fn render_lobes_cached(
    params: &FabricParams,
    geometry: &SampleGeometry,
) -> Result<Vec<Option<Lobes<f32>>>, ModelError> {
    let sh = prepare::<f32>(params, &geometry.settings)?;
    let n = (geometry.settings.spp * geometry.settings.width) as usize;
    Ok(geometry
        .points
        .par_chunks(n)
        .map_init(NoiseCache::default, |cache, row| {
            row.iter()
                .map(|pt| pt.as_ref().map(|pt| lobes(&sh, pt, cache)))
                .collect::<Vec<_>>()
        })
        .flatten_iter()
        .collect())
}

fn render_values(
    params: &FabricParams,
    scene: &PreparedScene,
    samples: Samples,
    st: &RenderSettings,
    progress: Progress,
) -> Result<Image, ModelError> {
    let sh = prepare::<f32>(params, st)?;
    let mut img = blank_image(st);
    render_into(
        &sh,
        scene,
        samples,
        st,
        progress,
        &mut img.rgb,
        &mut img.coverage,
        None,
    );
    Ok(img)
}

fn render_values_and_jacobian(
    params: &FabricParams,
    scene: &PreparedScene,
    samples: Samples,
    st: &RenderSettings,
    progress: Progress,
) -> Result<JacobianImage, ModelError> {
    let sh = prepare::<Dual32<LOCAL_COUNT>>(params, st)?;
    let mut image = blank_image(st);
    let mut jacobian = vec![[[0.0; CONTINUOUS_COUNT]; 3]; image.rgb.len()];
    render_into(
        &sh,
        scene,
        samples,
        st,
        progress,
        &mut image.rgb,
        &mut image.coverage,
        Some(&mut jacobian),
    );
    Ok(JacobianImage { image, jacobian })
}

/// Full-precision pixels in f64 (the reference for f32 accuracy and for derivative checks).
fn render_pixels_f64<R: Partials>(
    params: &FabricParams,
    scene: &PreparedScene,
    st: &RenderSettings,
) -> Result<Vec<PixelOut>, ModelError> {
    let sh = prepare::<R>(params, st)?;
    Ok((0..st.height)
        .into_par_iter()
        .flat_map_iter(|iy| {
            let mut cache = NoiseCache::default();
            let sh = &sh;
            (0..st.width)
                .map(move |ix| render_pixel(sh, scene, Samples::Direct, st, ix, iy, &mut cache))
                .collect::<Vec<_>>()
        })
        .collect())
}

/// Values only, with f64 shading.
pub fn render_f64(
    params: &FabricParams,
    scene: &PreparedScene,
    st: &RenderSettings,
) -> Result<Vec<[f64; 3]>, ModelError> {
    Ok(render_pixels_f64::<f64>(params, scene, st)?
        .into_iter()
        .map(|p| p.value)
        .collect())
}

/// One pixel's value and Jacobian rows, in f64.
pub type PixelJacobian64 = ([f64; 3], [[f64; CONTINUOUS_COUNT]; 3]);

/// Values and Jacobian in f64 (for derivative checks against finite differences).
pub fn render_jacobian_f64(
    params: &FabricParams,
    scene: &PreparedScene,
    st: &RenderSettings,
) -> Result<Vec<PixelJacobian64>, ModelError> {
    Ok(render_pixels_f64::<Dual64<LOCAL_COUNT>>(params, scene, st)?
        .into_iter()
        .map(|p| (p.value, p.d))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::CONTINUOUS_NAMES;
    use crate::pattern::YarnKind;
    use crate::scene::Scene;

    fn small(scene: &PreparedScene, w: u32, spp: u32) -> RenderSettings {
        RenderSettings {
            width: w,
            height: w,
            ..RenderSettings::full(scene, spp, 7)
        }
    }

    /// 24² pixels over a 300² part of the default view, off its centre.
    fn part_of_the_view(scene: &PreparedScene, spp: u32) -> RenderSettings {
        RenderSettings {
            window: Window {
                x0: 100.0,
                y0: 80.0,
                x1: 400.0,
                y1: 380.0,
            },
            ..small(scene, 24, spp)
        }
    }

    #[test]
    fn renders_are_deterministic_and_thread_independent() {
        let p = FabricParams::example_twill();
        let sc = Scene::default_cylinder().prepare().unwrap();
        let st = small(&sc, 48, 4);
        let a = render(&p, &sc, &st, None).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let b = pool.install(|| render(&p, &sc, &st, None).unwrap());
        assert_eq!(a, b);
        let c = render(&p, &sc, &RenderSettings { seed: 8, ..st }, None).unwrap();
        assert_ne!(a.rgb, c.rgb);
    }

    /// Through a view's cached geometry, values and Jacobians are the direct render's, bit
    /// for bit, with and without a clamp.
    #[test]
    fn cached_geometry_renders_the_same_pixels() {
        let p = FabricParams::example_twill();
        let sc = Scene::default_cylinder().prepare().unwrap();
        let st = part_of_the_view(&sc, 5);
        let g = SampleGeometry::new(&sc, &st).unwrap();
        for clamp in [
            None,
            Some(SensorClamp {
                level: 0.2,
                per_sample: true,
            }),
        ] {
            let st = RenderSettings { clamp, ..st };
            assert_eq!(
                render(&p, &sc, &st, None).unwrap(),
                render_cached(&p, &sc, &g, clamp).unwrap()
            );
            let (a, b) = (
                render_jacobian(&p, &sc, &st, None).unwrap(),
                render_jacobian_cached(&p, &sc, &g, clamp).unwrap(),
            );
            assert_eq!(a.image, b.image);
            assert_eq!(a.jacobian, b.jacobian);
        }
    }

    /// A clustered geometry's per-sample clamp acts on each cluster's mean: between the
    /// per-sample clamp's value and the unclamped one, channel by channel, never above the
    /// level per cluster; without a clamp its pixels estimate the same means as the plain
    /// geometry's; a cluster that does not divide the samples is refused; a saturated
    /// cluster carries no derivative.
    #[test]
    fn clusters_clamp_on_their_mean() {
        let mut p = FabricParams::example_twill();
        p.warp.roughness = 0.03;
        p.weft.roughness = 0.03;
        let sc = Scene::default_cylinder().prepare().unwrap();
        let st = part_of_the_view(&sc, 64);
        let plain = SampleGeometry::new(&sc, &st).unwrap();
        let clustered = SampleGeometry::clustered(&sc, &st, 4, 0.05).unwrap();
        assert_eq!(clustered.cluster(), 4);
        assert!(SampleGeometry::clustered(&sc, &st, 3, 0.05).is_err());
        let free = render_cached(&p, &sc, &clustered, None).unwrap();
        let free_plain = render_cached(&p, &sc, &plain, None).unwrap();
        let mean =
            |img: &Image| img.rgb.iter().map(|q| q[1] as f64).sum::<f64>() / img.rgb.len() as f64;
        let ratio = mean(&free) / mean(&free_plain);
        assert!((ratio - 1.0).abs() < 0.05, "{ratio}");
        // A level that cuts the highlights.
        let level = 0.8 * free_plain.rgb.iter().map(|q| q[1]).fold(0.0f32, f32::max) as f64;
        let clamp = Some(SensorClamp {
            level,
            per_sample: true,
        });
        let per_cluster = render_cached(&p, &sc, &clustered, clamp).unwrap();
        // The same points, each its own cluster.
        let single = SampleGeometry {
            cluster: 1,
            points: clustered.points.clone(),
            settings: clustered.settings,
        };
        let per_sample = render_cached(&p, &sc, &single, clamp).unwrap();
        let mut strictly = 0;
        for i in 0..free.rgb.len() {
            for c in 0..3 {
                let (a, b, f) = (per_sample.rgb[i][c], per_cluster.rgb[i][c], free.rgb[i][c]);
                assert!(a <= b + 1e-6 && b <= f + 1e-6, "{a} {b} {f}");
                assert!(b as f64 <= level + 1e-6);
                strictly += (b > a + 1e-6) as usize;
            }
        }
        assert!(
            strictly > 0,
            "no cluster kept a highlight a sample clamp cut"
        );
        let jac = render_jacobian_cached(
            &p,
            &sc,
            &clustered,
            Some(SensorClamp {
                level: 1e-6,
                per_sample: true,
            }),
        )
        .unwrap();
        assert!(jac
            .jacobian
            .iter()
            .all(|d| d.iter().all(|r| r.iter().all(|&x| x == 0.0))));
    }

    /// A part of a view rendered through [`SampleGeometry::of_pixels`] is that part of the
    /// whole view's render, bit for bit; a part beyond the view is refused.
    #[test]
    fn a_part_of_a_view_renders_its_pixels_of_the_whole() {
        let p = FabricParams::example_twill();
        let sc = Scene::default_cylinder().prepare().unwrap();
        let st = part_of_the_view(&sc, 3);
        let whole = render(&p, &sc, &st, None).unwrap();
        let (x0, y0, x1, y1) = (5, 9, 17, 20);
        let part = SampleGeometry::of_pixels(&sc, &st, (x0, y0, x1, y1)).unwrap();
        let img = render_cached(&p, &sc, &part, None).unwrap();
        assert_eq!((img.width, img.height), (x1 - x0, y1 - y0));
        for y in y0..y1 {
            for x in x0..x1 {
                let (i, j) = (
                    ((y - y0) * (x1 - x0) + x - x0) as usize,
                    (y * st.width + x) as usize,
                );
                assert_eq!(img.rgb[i], whole.rgb[j], "pixel ({x}, {y})");
                assert_eq!(img.coverage[i], whole.coverage[j]);
            }
        }
        assert!(SampleGeometry::of_pixels(&sc, &st, (0, 0, st.width + 1, 4)).is_err());
        assert!(SampleGeometry::of_pixels(&sc, &st, (4, 0, 4, 4)).is_err());
    }

    /// A per-sample clamp averages clamped samples (never above the level, below the
    /// pixel-clamped mean where a highlight saturates), a level above every sample changes
    /// nothing, and a fully saturated pixel has no derivative.
    #[test]
    fn a_pixel_is_the_mean_of_its_samples_lobes() {
        let sc = Scene::default_cylinder().prepare().unwrap();
        let p = FabricParams::example_twill();
        let st = small(&sc, 24, 7);
        let g = SampleGeometry::new(&sc, &st).unwrap();
        let samples = render_lobes_cached(&p, &g).unwrap();
        let level = 0.05;
        let clamp = Some(SensorClamp {
            level,
            per_sample: true,
        });
        let (img, clamped) = (
            render_cached(&p, &sc, &g, None).unwrap(),
            render_cached(&p, &sc, &g, clamp).unwrap(),
        );
        let bg = sc.scene.image.background;
        let mut cut = 0;
        for (i, px) in samples.chunks(7).enumerate() {
            for c in 0..3 {
                let value = |s: &Lobes<f32>| {
                    let y = if s.kind == YarnKind::Warp {
                        &p.warp
                    } else {
                        &p.weft
                    };
                    (y.specular[c] as f32 * s.specular + y.diffuse[c] as f32 * s.diffuse) as f64
                };
                let mean = |f: &dyn Fn(f64) -> f64| {
                    px.iter()
                        .map(|s| s.as_ref().map_or(bg[c], |s| f(value(s))))
                        .sum::<f64>()
                        / 7.0
                };
                let plain = mean(&|v| v);
                let capped = mean(&|v| v.min(level));
                cut += usize::from(capped < plain);
                assert!(
                    (plain - img.rgb[i][c] as f64).abs() < 1e-6,
                    "{plain} {:?}",
                    img.rgb[i]
                );
                assert!((capped - clamped.rgb[i][c] as f64).abs() < 1e-6);
            }
        }
        assert!(cut > 0, "the clamp cut nothing");
    }

    /// A warp colour order: every pixel (one sample each) is the render of the fabric in
    /// one of its colours, both colours show, a colour equal to the yarn's own changes no
    /// pixel, and the derivative by the warp's own k_d vanishes on the other colour's yarns.
    #[test]
    fn a_colour_order_colours_each_yarn() {
        use crate::params::YarnColour;
        let sc = Scene::default_cylinder().prepare().unwrap();
        let st = small(&sc, 40, 1);
        let base = FabricParams::example_twill();
        let striped = |diffuse: [f64; 3], specular: [f64; 3]| {
            let mut p = base.clone();
            p.warp
                .set_colour_order(vec![YarnColour { diffuse, specular }], &[(0, 2), (1, 3)]);
            p.validate().unwrap();
            p
        };
        let same = striped(base.warp.diffuse, base.warp.specular);
        assert_eq!(
            render(&same, &sc, &st, None).unwrap(),
            render(&base, &sc, &st, None).unwrap()
        );
        let (kd, ks) = ([0.9, 0.85, 0.8], [0.1, 0.1, 0.1]);
        let p = striped(kd, ks);
        let mut other = base.clone();
        other.warp.diffuse = kd;
        other.warp.specular = ks;
        let a = render_jacobian(&p, &sc, &st, None).unwrap();
        let b = render_jacobian(&base, &sc, &st, None).unwrap();
        let c = render(&other, &sc, &st, None).unwrap();
        let column = crate::param_table::index_of(
            crate::param_table::System::Warp,
            crate::param_table::Quantity::Diffuse(0),
        );
        let (mut own, mut second) = (0, 0);
        let near = |u: [f32; 3], v: [f32; 3]| {
            (0..3).all(|k| (u[k] - v[k]).abs() <= 1e-6 * v[k].abs().max(1e-3))
        };
        for i in 0..a.image.rgb.len() {
            let (x, y, z) = (a.image.rgb[i], b.image.rgb[i], c.rgb[i]);
            if near(x, y) && !near(x, z) {
                own += 1;
                assert_eq!(a.jacobian[i][0][column], b.jacobian[i][0][column]);
            } else if near(x, z) && !near(x, y) {
                second += 1;
                assert_eq!(a.jacobian[i][0][column], 0.0);
            } else {
                assert!(
                    near(x, y) && near(x, z),
                    "pixel {i}: {x:?} is neither colour's {y:?} {z:?}"
                );
            }
        }
        assert!(own > 100 && second > 100, "{own} {second}");
    }

    #[test]
    fn sensor_clamp_per_sample_and_per_pixel() {
        let p = FabricParams::example_twill();
        let mut scene = Scene::default_cylinder();
        scene.image.clamp = None;
        scene.image.exposure = 3.0;
        let sc = scene.prepare().unwrap();
        let st = small(&sc, 32, 16);
        let free = render(&p, &sc, &st, None).unwrap();
        let level = 0.5;
        let with = |per_sample| RenderSettings {
            clamp: Some(SensorClamp { level, per_sample }),
            ..st
        };
        let per_sample = render_jacobian(&p, &sc, &with(true), None).unwrap();
        let per_pixel = render(&p, &sc, &with(false), None).unwrap();
        let mut below = 0;
        for i in 0..free.rgb.len() {
            for c in 0..3 {
                let (f, s, x) = (
                    free.rgb[i][c],
                    per_sample.image.rgb[i][c],
                    per_pixel.rgb[i][c],
                );
                assert!(s <= level as f32 + 1e-6 && s <= f + 1e-6 && x == f.min(level as f32));
                below += (s < x - 1e-4) as usize;
                if s >= level as f32 - 1e-7 {
                    assert!(per_sample.jacobian[i][c].iter().all(|&d| d == 0.0));
                }
            }
        }
        assert!(
            below > 10,
            "the highlight saturates sample by sample ({below})"
        );
        let high = RenderSettings {
            clamp: Some(SensorClamp {
                level: 1e9,
                per_sample: true,
            }),
            ..st
        };
        assert_eq!(render(&p, &sc, &high, None).unwrap(), free);
    }

    #[test]
    fn background_is_not_shaded() {
        let p = FabricParams::example_twill();
        let mut scene = Scene::default_cylinder();
        scene.image.background = [0.25, 0.5, 0.75];
        let sc = scene.prepare().unwrap();
        let img = render(&p, &sc, &small(&sc, 64, 4), None).unwrap();
        let mut bg = 0;
        let mut fab = 0;
        for (v, c) in img.rgb.iter().zip(&img.coverage) {
            if *c == 0.0 {
                bg += 1;
                assert_eq!(*v, [0.25, 0.5, 0.75]);
            } else if *c == 1.0 {
                fab += 1;
            }
        }
        assert!(bg > 100 && fab > 1000, "bg {bg} fab {fab}");
        // The left and right image borders look past the cylinder.
        assert_eq!(img.coverage[32 * 64], 0.0);
        assert_eq!(img.coverage[32 * 64 + 32], 1.0);
    }

    #[test]
    fn window_crop_matches_full_render() {
        let p = FabricParams::example_twill();
        let sc = Scene::default_cylinder().prepare().unwrap();
        let full = RenderSettings {
            width: 64,
            height: 64,
            ..RenderSettings::full(&sc, 1, 3)
        };
        let a = render(&p, &sc, &full, None).unwrap();
        // A window of 16x16 output pixels starting at output pixel (24, 20), same scale.
        let scale = sc.width() as f64 / 64.0;
        let crop = RenderSettings {
            window: Window {
                x0: 24.0 * scale,
                y0: 20.0 * scale,
                x1: 40.0 * scale,
                y1: 36.0 * scale,
            },
            width: 16,
            height: 16,
            ..full
        };
        let b = render(&p, &sc, &crop, None).unwrap();
        // Sample positions inside a pixel are seeded by output indices; with 1 spp the
        // pattern differs, so compare a smooth quantity: mean over the crop.
        let mean = |img: &Image, x0: usize, y0: usize, w: usize| -> f64 {
            let mut s = 0.0;
            for y in y0..y0 + 16 {
                for x in x0..x0 + 16 {
                    s += img.rgb[y * w + x][0] as f64;
                }
            }
            s / 256.0
        };
        let ma = mean(&a, 24, 20, 64);
        let mb = mean(&b, 0, 0, 16);
        assert!((ma - mb).abs() < 0.05 * ma.max(0.01), "{ma} {mb}");
    }

    #[test]
    fn f32_render_is_close_to_f64() {
        let mut p = FabricParams::example_twill();
        p.noise_level = 4;
        let sc = Scene::default_cylinder().prepare().unwrap();
        let st = small(&sc, 40, 2);
        let a = render(&p, &sc, &st, None).unwrap();
        let b = render_f64(&p, &sc, &st).unwrap();
        let mut worst: f64 = 0.0;
        for (x, y) in a.rgb.iter().zip(&b) {
            for c in 0..3 {
                worst = worst.max((x[c] as f64 - y[c]).abs());
            }
        }
        assert!(worst < 2e-4, "{worst}");
    }

    /// Parameter values where the Jacobian check is run: a plane seen head-on, so every
    /// pixel has a smooth neighbourhood; noise on so k varies per segment.
    fn check_jacobian(p: &FabricParams, scene: &Scene) {
        let sc = scene.prepare().unwrap();
        let st = RenderSettings {
            window: Window {
                x0: 200.0,
                y0: 200.0,
                x1: 232.0,
                y1: 232.0,
            },
            width: 8,
            height: 8,
            spp: 1,
            seed: 11,
            clamp: None,
        };
        let jac = render_jacobian_f64(p, &sc, &st).unwrap();
        let base = p.continuous();
        for (i, name) in CONTINUOUS_NAMES.iter().enumerate() {
            let h = 1e-6 * base[i].abs().max(1.0);
            let eval = |x: f64| {
                let mut q = p.clone();
                let mut v = base;
                v[i] = x;
                q.set_continuous(&v);
                render_f64(&q, &sc, &st).unwrap()
            };
            // Three points around the value; at a bound of the valid range (a yarn width of
            // 1) they step inside, with the one-sided second-order weights.
            let valid = crate::param_table::CONTINUOUS[i].valid;
            let (offsets, weights) = if base[i] + h > valid.max {
                ([-2.0, -1.0, 0.0], [0.5, -2.0, 1.5])
            } else if base[i] - h < valid.min {
                ([0.0, 1.0, 2.0], [-1.5, 2.0, -0.5])
            } else {
                ([-1.0, 0.0, 1.0], [-0.5, 0.0, 0.5])
            };
            let [dn, mid, up] = offsets.map(|o| eval(base[i] + o * h));
            let mut checked = 0;
            let mut nonzero = 0;
            for (px, (_, d)) in jac.iter().enumerate() {
                for c in 0..3 {
                    let f = [dn[px][c], mid[px][c], up[px][c]];
                    let fd = (0..3).map(|k| weights[k] * f[k]).sum::<f64>() / h;
                    let an = d[c][i];
                    let scale = an.abs().max(fd.abs()).max(1e-3);
                    // A sample crossing a yarn boundary (density steps) makes one side jump:
                    // the one-sided differences then disagree, and the point is skipped.
                    let right = (up[px][c] - mid[px][c]) / h;
                    let left = (mid[px][c] - dn[px][c]) / h;
                    if (right - left).abs() > 1e-3 * scale {
                        continue;
                    }
                    assert!(
                        (fd - an).abs() <= 1e-5 * scale,
                        "{name} px {px} c {c}: dual {an} vs fd {fd}"
                    );
                    checked += 1;
                    if an.abs() > 1e-6 {
                        nonzero += 1;
                    }
                }
            }
            assert!(
                nonzero >= 10,
                "{name}: only {nonzero} non-zero derivatives checked"
            );
            assert!(checked >= 150, "{name}: only {checked} of 192 comparable");
        }
    }

    #[test]
    fn jacobian_matches_finite_differences_on_cylinder() {
        let mut p = FabricParams::example_twill();
        p.noise_level = 3;
        p.warp.roughness = 0.08;
        check_jacobian(&p, &Scene::default_cylinder());
    }

    #[test]
    fn jacobian_matches_finite_differences_with_flat_and_inverted_yarns() {
        let mut p = FabricParams::example_twill();
        p.pattern = crate::params::PatternSpec::Builtin(crate::pattern::BuiltinPattern::Satin90);
        p.noise_level = 10;
        p.warp.heightfield_scale = 0.3; // k = β − 1 + 1.5R: can be ≤ 0
        p.weft.heightfield_scale = 0.2;
        p.optical_thickness = 0.05;
        let mut scene = Scene::default_cylinder();
        scene.image.clamp = None;
        scene.image.vignette_sigma_px = Some(300.0);
        check_jacobian(&p, &scene);
    }

    #[test]
    fn jacobian_matches_finite_differences_with_gaps_between_yarns() {
        let mut p = FabricParams::example_twill();
        p.noise_level = 2;
        p.warp.width = 0.7;
        p.weft.width = 0.85;
        check_jacobian(&p, &Scene::default_cylinder());
    }

    #[test]
    fn f32_jacobian_agrees_with_f64() {
        let p = FabricParams::example_twill();
        let sc = Scene::default_cylinder().prepare().unwrap();
        let st = small(&sc, 24, 2);
        let a = render_jacobian(&p, &sc, &st, None).unwrap();
        let b = render_jacobian_f64(&p, &sc, &st).unwrap();
        for (x, (_, y)) in a.jacobian.iter().zip(&b) {
            for c in 0..3 {
                for i in 0..CONTINUOUS_COUNT {
                    let (u, v) = (x[c][i] as f64, y[c][i]);
                    assert!(
                        (u - v).abs() <= 1e-3 * v.abs().max(1e-2),
                        "{} {u} {v}",
                        CONTINUOUS_NAMES[i]
                    );
                }
            }
        }
    }

    /// Random parameter sets over the whole accepted domain, biased toward the bounds, and
    /// the hard cases: values and derivatives must be finite, values non-negative.
    #[test]
    fn finite_over_the_whole_parameter_domain() {
        let mut sampler = crate::domain::DomainSampler::new(12345);
        // Density kept moderate so the 12² image still resolves something.
        sampler.density = crate::params::Range::new(5.0, 400.0);
        let sc = Scene::default_cylinder().prepare().unwrap();
        // A window over the cylinder's limb too: grazing view and light.
        let st = RenderSettings {
            window: Window {
                x0: 0.0,
                y0: 0.0,
                x1: 512.0,
                y1: 512.0,
            },
            width: 12,
            height: 12,
            spp: 2,
            seed: 5,
            clamp: None,
        };
        for trial in 0..60 {
            let p = sampler.draw(trial);
            let j = render_jacobian_f64(&p, &sc, &st).unwrap();
            for (v, d) in &j {
                for c in 0..3 {
                    assert!(
                        v[c].is_finite() && v[c] >= 0.0,
                        "trial {trial}: {v:?} for {p:?}"
                    );
                    assert!(d[c].iter().all(|x| x.is_finite()), "trial {trial}: {d:?}");
                }
            }
            let f = render_jacobian(&p, &sc, &st, None).unwrap();
            assert!(f.jacobian.iter().flatten().flatten().all(|x| x.is_finite()));
            assert!(f
                .image
                .rgb
                .iter()
                .flatten()
                .all(|x| x.is_finite() && *x >= 0.0));
        }
    }

    /// FNV-1a over the bits of a render's values, coverage and Jacobian.
    fn render_hash(img: &JacobianImage) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |bits: u32| {
            for b in bits.to_le_bytes() {
                h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
            }
        };
        for (p, rgb) in img.image.rgb.iter().enumerate() {
            rgb.iter().for_each(|v| eat(v.to_bits()));
            eat(img.image.coverage[p].to_bits());
            img.jacobian[p]
                .iter()
                .flatten()
                .for_each(|v| eat(v.to_bits()));
        }
        h
    }

    /// Pins the exact bytes of renders on both surfaces (noise, vignette, rotation on), so
    /// that refactors of the scene and sampler code are proven behaviour-preserving.
    #[test]
    fn render_bytes_are_pinned() {
        let mut p = FabricParams::example_twill();
        p.noise_level = 7;
        let cyl = Scene::default_cylinder();
        let mut plane =
            Scene::from_json_str(include_str!("../../../assets/scenes/plane.json")).unwrap();
        plane.image.vignette_sigma_px = Some(300.0);
        if let crate::scene::Surface::Plane { rotation_deg, .. } = &mut plane.surface {
            *rotation_deg = 17.0;
        }
        let hashes: Vec<u64> = [cyl, plane]
            .iter()
            .map(|sc| {
                let ps = sc.prepare().unwrap();
                let st = small(&ps, 40, 3);
                let value = JacobianImage {
                    jacobian: vec![[[0.0; CONTINUOUS_COUNT]; 3]; 40 * 40],
                    image: render(&p, &ps, &st, None).unwrap(),
                };
                render_hash(&render_jacobian(&p, &ps, &st, None).unwrap()) ^ render_hash(&value)
            })
            .collect();
        assert_eq!(
            hashes,
            [0xc388_26d3_997f_5319, 0xf162_6c0b_84ef_ff94],
            "{hashes:x?}"
        );
    }
}
