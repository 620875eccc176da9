//! Yarn densities and the weave's in-plane rotation from the power spectrum.
//!
//! A central patch of the photo is resampled onto a grid in the fabric's own coordinates
//! (millimetres along the weave's axes, through the scene's camera and surface), which undoes
//! the cylinder's foreshortening and the perspective before any frequency is read. The weave
//! is periodic, so the patch's spectrum is a lattice of peaks whose spacing along each axis is
//! the yarn density divided by the pattern's repeat, and which harmonics are strong depends on
//! the pattern and the yarns. So the photo's spectrum is matched against the spectrum of the
//! candidate pattern rendered at a known density under the same scene: a correlation in
//! log-frequency finds the scale, and the matched peaks, interpolated between bins, give the
//! density to a fraction of a percent (docs/fit.md).

use crate::fft::power_spectrum_2d;
use crate::repeat_comb::RepeatComb;
use fabric_model::{
    render, render_cached, FabricParams, PreparedScene, RenderSettings, SampleGeometry, Window,
};
use rayon::prelude::*;
use serde::Serialize;

/// Largest patch side (samples).
pub const MAX_PATCH: usize = 512;
const MIN_PATCH: usize = 64;

/// Luminance on a rectangle of the full-resolution image, sampled bilinearly.
pub struct Raster {
    pub x0: f64,
    pub y0: f64,
    pub width: usize,
    pub height: usize,
    pub lum: Vec<f32>,
}

impl Raster {
    /// Bilinear sample at a continuous pixel position (pixel centres at +0.5).
    pub fn bilinear(&self, px: f64, py: f64) -> f64 {
        let (x, y) = (px - self.x0 - 0.5, py - self.y0 - 0.5);
        crate::fft::bilinear_taps(x, y, self.width, self.height)
            .iter()
            .map(|&((i, j), w)| w * self.lum[j * self.width + i] as f64)
            .sum()
    }
}

/// Where the patch lies: its side in samples, its spacing (mm), its rotation (degrees, the
/// weave axes relative to the sample's), and its bounding window in the image.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct PatchGeometry {
    pub n: usize,
    pub spacing_mm: f64,
    pub rotation_deg: f64,
    #[serde(skip)]
    pub window: Window,
}

/// Millimetres of fabric per image pixel at the image centre.
pub fn centre_mm_per_px(ps: &PreparedScene) -> Option<f64> {
    let c = ps.hit(ps.ray(ps.width() as f64 * 0.5, ps.height() as f64 * 0.5))?;
    let a = ps.pixel_at(c_sample(ps, &c).0 - 0.5, c_sample(ps, &c).1)?;
    let b = ps.pixel_at(c_sample(ps, &c).0 + 0.5, c_sample(ps, &c).1)?;
    let px = ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
    (px > 0.0).then_some(1.0 / px)
}

/// Sample coordinates (before the weave rotation) of a hit.
fn c_sample(ps: &PreparedScene, hit: &fabric_model::scene::FabricHit) -> (f64, f64) {
    let r = ps.scene.surface.rotation_deg().to_radians();
    let (c, s) = (r.cos(), r.sin());
    (hit.s_mm * c - hit.t_mm * s, hit.s_mm * s + hit.t_mm * c)
}

/// Image positions of the patch's samples, row-major (t down the rows, s along them).
fn patch_pixels(ps: &PreparedScene, g: &PatchGeometry) -> Option<Vec<(f64, f64)>> {
    let centre = ps.hit(ps.ray(ps.width() as f64 * 0.5, ps.height() as f64 * 0.5))?;
    let (cx, cy) = c_sample(ps, &centre);
    let r = (ps.scene.surface.rotation_deg() + g.rotation_deg).to_radians();
    let (c, s) = (r.cos(), r.sin());
    let h = g.n as f64 * 0.5;
    // By rows in parallel: each position is a ray traced back (`pixel_at`).
    (0..g.n * g.n)
        .into_par_iter()
        .map(|k| {
            let t = ((k / g.n) as f64 - h + 0.5) * g.spacing_mm;
            let u = ((k % g.n) as f64 - h + 0.5) * g.spacing_mm;
            ps.pixel_at(cx + u * c - t * s, cy + u * s + t * c)
        })
        .collect()
}

/// The largest patch (power of two, ≤ `MAX_PATCH`) that is visible whole around the centre.
pub fn patch_geometry(ps: &PreparedScene, rotation_deg: f64) -> Option<PatchGeometry> {
    let spacing_mm = centre_mm_per_px(ps)?;
    let mut n = MAX_PATCH;
    while n >= MIN_PATCH {
        let mut g = PatchGeometry {
            n,
            spacing_mm,
            rotation_deg,
            window: Window {
                x0: 0.0,
                y0: 0.0,
                x1: 1.0,
                y1: 1.0,
            },
        };
        // Use at most a third of the image: the centre is where the scene is best known.
        if let Some(px) = patch_pixels(ps, &g) {
            let window = window_around(&px, Window::full(ps));
            if window.x1 - window.x0 <= ps.width() as f64 * 0.55 || n == MIN_PATCH {
                g.window = window;
                return Some(g);
            }
        }
        n /= 2;
    }
    None
}

/// The window around the image positions `px`, two pixels wide of them (the bilinear
/// taps and the rounding), inside `within`.
fn window_around(px: &[(f64, f64)], within: Window) -> Window {
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for &(x, y) in px {
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    Window {
        x0: (x0 - 2.0).floor().max(within.x0),
        y0: (y0 - 2.0).floor().max(within.y0),
        x1: (x1 + 2.0).ceil().min(within.x1),
        y1: (y1 + 2.0).ceil().min(within.y1),
    }
}

/// The centre block of half the side of an n×n row-major grid: the octave check's patch
/// (the grid is centred on the image centre, so its middle samples are the half-size
/// patch's). `None` below [`MIN_OCTAVE_PATCH`] or where `grid` is not n×n.
fn centre_block<T: Copy>(grid: &[T], n: usize) -> Option<Vec<T>> {
    let (h, o) = (n / 2, n / 4);
    if h < MIN_OCTAVE_PATCH || grid.len() != n * n {
        return None;
    }
    Some(
        (0..h * h)
            .map(|k| grid[(k / h + o) * n + k % h + o])
            .collect(),
    )
}

/// The patch's spectral marginals: power summed over the other axis, bins 0..n/2, for the
/// weave's s axis (warp density) and t axis (weft density).
#[derive(Clone, Debug)]
pub struct Marginals {
    pub n: usize,
    pub spacing_mm: f64,
    pub axes: [Vec<f64>; 2],
    /// The full 2-D power spectrum (for the rotation search).
    pub power: Vec<f64>,
    /// The patch's luminance samples, row-major (empty where they were not kept): their
    /// centre block is the octave check's patch ([`Marginals::centre`]).
    pub samples: Vec<f64>,
}

/// The octave check's patch is the centre block of half the spectrum's side, down to this.
const MIN_OCTAVE_PATCH: usize = 128;

impl Marginals {
    /// The spectrum of the [`centre_block`] of the samples, windowed on its own; `None`
    /// where the patch is too small or the samples were not kept.
    pub fn centre(&self) -> Option<Marginals> {
        let vals = centre_block(&self.samples, self.n)?;
        Some(spectrum_of(vals, self.n / 2, self.spacing_mm))
    }
}

/// Windowed power spectrum of a patch read through `lum`.
pub fn measure(
    ps: &PreparedScene,
    g: &PatchGeometry,
    lum: &(dyn Fn(f64, f64) -> f64 + Sync),
) -> Option<Marginals> {
    let px = patch_pixels(ps, g)?;
    Some(measure_at(&px, g, lum))
}

/// [`measure`] at the patch's image positions `px` (from [`patch_pixels`]).
fn measure_at(
    px: &[(f64, f64)],
    g: &PatchGeometry,
    lum: &(dyn Fn(f64, f64) -> f64 + Sync),
) -> Marginals {
    let vals: Vec<f64> = px.par_iter().map(|&(x, y)| lum(x, y)).collect();
    spectrum_of(vals, g.n, g.spacing_mm)
}

/// The Hann-windowed power spectrum of n×n samples `vals` (row-major) and its marginals.
fn spectrum_of(vals: Vec<f64>, n: usize, spacing_mm: f64) -> Marginals {
    let hann = crate::fft::hann(n);
    let mut wsum = 0.0;
    let mut mean = 0.0;
    for j in 0..n {
        for i in 0..n {
            let w = hann[i] * hann[j];
            wsum += w;
            mean += w * vals[j * n + i];
        }
    }
    mean /= wsum;
    let img: Vec<f64> = (0..n * n)
        .map(|k| (vals[k] - mean) * hann[k % n] * hann[k / n])
        .collect();
    let power = power_spectrum_2d(&img, n);
    let half = n / 2;
    let mut s_axis = vec![0.0; half];
    let mut t_axis = vec![0.0; half];
    for ky in 0..n {
        for kx in 0..n {
            let p = power[ky * n + kx];
            let fx = kx.min(n - kx);
            let fy = ky.min(n - ky);
            if fx < half {
                s_axis[fx] += p;
            }
            if fy < half {
                t_axis[fy] += p;
            }
        }
    }
    Marginals {
        n,
        spacing_mm,
        axes: [s_axis, t_axis],
        power,
        samples: vals,
    }
}

/// Parabolic interpolation of ln(power) around bin k: the peak's position in bins.
fn refine_peak(m: &[f64], k: usize) -> f64 {
    if k == 0 || k + 1 >= m.len() {
        return k as f64;
    }
    let l = |v: f64| (v.max(1e-300)).ln();
    let (a, b, c) = (l(m[k - 1]), l(m[k]), l(m[k + 1]));
    let d = a - 2.0 * b + c;
    if d < 0.0 {
        k as f64 + (0.5 * (a - c) / d).clamp(-0.5, 0.5)
    } else {
        k as f64
    }
}

/// Local maxima of a marginal from bin 3 up, strongest first.
fn peaks(m: &[f64]) -> Vec<usize> {
    let mut p: Vec<usize> = (3..m.len().saturating_sub(1))
        .filter(|&k| m[k] > m[k - 1] && m[k] >= m[k + 1])
        .collect();
    p.sort_by(|&a, &b| m[b].total_cmp(&m[a]));
    p
}

/// The densities (yarns/inch) of the marginal's local maxima along `axis` (0: s, 1: t),
/// each refined by a parabola, strongest first: where a yarn lattice may lie when the
/// pattern is unknown.
pub fn peak_densities(m: &Marginals, axis: usize) -> Vec<f64> {
    let per_bin = fabric_model::yarn::MM_PER_INCH / (m.n as f64 * m.spacing_mm);
    let a = &m.axes[axis];
    peaks(a)
        .into_iter()
        .map(|k| refine_peak(a, k) * per_bin)
        .collect()
}

/// The log-frequency profile of a marginal with its smooth trend removed.
fn log_profile(m: &[f64], grid: &[f64]) -> Vec<f64> {
    let floor = m.iter().cloned().fold(0.0, f64::max) * 1e-9 + 1e-300;
    let at = |f: f64| {
        let k = f.floor() as usize;
        let t = f - k as f64;
        let v = m[k] * (1.0 - t) + m[(k + 1).min(m.len() - 1)] * t;
        (v + floor).ln()
    };
    let raw: Vec<f64> = grid.iter().map(|&u| at(u.exp())).collect();
    let w = 12;
    (0..raw.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(w), (i + w + 1).min(raw.len()));
            raw[i] - raw[a..b].iter().sum::<f64>() / (b - a) as f64
        })
        .collect()
}

/// The scale photo/model of one axis, from a log-frequency correlation over `ratio` range
/// refined by the strongest matched peaks. Returns (ratio, correlation).
/// `prior`: where the start is trusted (FabricNet's estimate), a mild preference for scales
/// near 1, so that a harmonic of the right pitch (an octave away) must correlate clearly better.
pub fn match_axis(
    photo: &[f64],
    model: &[f64],
    ratio: (f64, f64),
    prior: bool,
) -> Option<(f64, f64)> {
    let top = photo.len().min(model.len()) as f64 - 2.0;
    if top < 8.0 {
        return None;
    }
    let (u0, u1) = (3.0f64.ln(), top.ln());
    let steps = 600;
    let du = (u1 - u0) / steps as f64;
    let grid: Vec<f64> = (0..=steps).map(|i| u0 + i as f64 * du).collect();
    let (p, m) = (log_profile(photo, &grid), log_profile(model, &grid));
    let (s_lo, s_hi) = (
        (ratio.0.ln() / du).floor() as i64,
        (ratio.1.ln() / du).ceil() as i64,
    );
    let mut best = (f64::MIN, 0i64, 0.0);
    for s in s_lo..=s_hi {
        let (mut sxy, mut sxx, mut syy, mut cnt) = (0.0, 0.0, 0.0, 0);
        for (i, mv) in m.iter().enumerate() {
            let j = i as i64 + s;
            if j < 0 || j as usize >= p.len() {
                continue;
            }
            let pv = p[j as usize];
            sxy += pv * mv;
            sxx += pv * pv;
            syy += mv * mv;
            cnt += 1;
        }
        if cnt < steps / 4 {
            continue;
        }
        let c = sxy / (sxx * syy).sqrt().max(1e-300);
        let ln_r = s as f64 * du;
        let score = if prior {
            c - 0.05 * (ln_r / 0.35).powi(2)
        } else {
            c
        };
        if score > best.0 {
            best = (score, s, c);
        }
    }
    if best.0 == f64::MIN {
        return None;
    }
    let coarse = (best.1 as f64 * du).exp();
    // Refine on the model's strongest peaks that have a photo peak where the scale puts them.
    let (mut num, mut den) = (0.0, 0.0);
    for &k in peaks(model).iter().take(4) {
        let km = refine_peak(model, k);
        let want = km * coarse;
        let (lo, hi) = (
            (want * 0.96).floor() as usize,
            (want * 1.04).ceil() as usize,
        );
        if hi + 1 >= photo.len() || lo < 2 {
            continue;
        }
        let Some(kp) = (lo..=hi).max_by(|&a, &b| photo[a].total_cmp(&photo[b])) else {
            continue;
        };
        if kp == lo || kp == hi {
            continue; // not a local maximum inside the search band
        }
        let w = model[k].sqrt();
        num += w * refine_peak(photo, kp) / km;
        den += w;
    }
    let ratio = if den > 0.0 { num / den } else { coarse };
    Some((ratio, best.2))
}

/// The weave's rotation (degrees, in (−45, 45]) relative to the patch axes: the angle at
/// which the spectrum's strongest peaks line up in rows and columns, as a lattice aligned with
/// the axes does. Returns (angle, score at that angle / score at 0).
pub fn estimate_rotation(m: &Marginals) -> (f64, f64) {
    estimate_rotation_within(m, 45.0)
}

/// [`estimate_rotation`] searched within ±`limit_deg` only: where the photo's yarn lattice
/// was found on its axes (`yarn_lattice.rs`, ±4°), a plain weave's checkerboard must not
/// turn it by 45°.
pub fn estimate_rotation_within(m: &Marginals, limit_deg: f64) -> (f64, f64) {
    let n = m.n as i64;
    let at = |kx: i64, ky: i64| m.power[(ky.rem_euclid(n) * n + kx.rem_euclid(n)) as usize];
    let mut pk: Vec<(f64, f64, f64)> = Vec::new();
    let lim = n / 2 - 1;
    for ky in 0..=lim {
        for kx in -lim..=lim {
            if (ky == 0 && kx <= 0) || kx * kx + ky * ky < 9 {
                continue;
            }
            let v = at(kx, ky);
            let is_max = (-1..=1)
                .all(|dy| (-1..=1).all(|dx| (dx == 0 && dy == 0) || at(kx + dx, ky + dy) < v));
            if is_max {
                pk.push((kx as f64, ky as f64, v));
            }
        }
    }
    pk.sort_by(|a, b| b.2.total_cmp(&a.2));
    pk.truncate(60);
    let w: Vec<f64> = pk.iter().map(|p| p.2.sqrt()).collect();
    let score = |deg: f64| {
        let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
        let proj: Vec<(f64, f64)> = pk
            .iter()
            .map(|p| (p.0 * c + p.1 * s, -p.0 * s + p.1 * c))
            .collect();
        // A weave's repeat is a rectangle on its axes, so its peaks fall in columns AND rows
        // there; other lattice directions line up in one projection only.
        let (mut sx, mut sy) = (0.0, 0.0);
        for i in 0..pk.len() {
            for j in i + 1..pk.len() {
                let (dx, dy) = (proj[i].0 - proj[j].0, proj[i].1 - proj[j].1);
                sx += w[i] * w[j] * (-dx * dx / 0.5).exp();
                sy += w[i] * w[j] * (-dy * dy / 0.5).exp();
            }
        }
        sx * sy
    };
    let s0 = score(0.0).max(1e-300);
    let mut best = (0.0, s0);
    let limit = limit_deg.clamp(0.25, 45.0);
    // The quarter-degree steps from −limit scored side by side (each a few thousand
    // exponentials), then taken in order: the first highest wins, as before.
    let mut steps = Vec::new();
    let mut deg = -limit + 0.25;
    while deg <= limit {
        steps.push(deg);
        deg += 0.25;
    }
    let scores: Vec<f64> = steps.par_iter().map(|&d| score(d)).collect();
    for (&deg, &s) in steps.iter().zip(&scores) {
        if s > best.1 {
            best = (deg, s);
        }
    }
    // Golden-section polish within ±0.25°.
    let (mut a, mut b) = (best.0 - 0.25, best.0 + 0.25);
    for _ in 0..20 {
        let (c, d) = (b - 0.618 * (b - a), a + 0.618 * (b - a));
        if score(c) > score(d) {
            b = d
        } else {
            a = c
        }
    }
    let ang = 0.5 * (a + b);
    (ang, score(ang) / s0)
}

/// One sample per pixel over `window`, at its own pixel size.
fn raster_settings(window: Window, seed: u64) -> RenderSettings {
    RenderSettings {
        window,
        width: (window.x1 - window.x0).round() as u32,
        height: (window.y1 - window.y0).round() as u32,
        spp: 1,
        seed,
        clamp: None,
    }
}

/// The luminance of a render of `window` ([`raster_settings`]).
fn raster_of(img: &fabric_model::Image, window: Window) -> Raster {
    Raster {
        x0: window.x0,
        y0: window.y0,
        width: img.width as usize,
        height: img.height as usize,
        lum: img
            .rgb
            .iter()
            .map(|p| crate::photo::luminance(*p))
            .collect(),
    }
}

/// Luminance of a linear-RGB render over a window, for [`measure`].
pub fn render_raster(
    params: &FabricParams,
    ps: &PreparedScene,
    window: Window,
    seed: u64,
) -> Option<Raster> {
    let img = render(params, ps, &raster_settings(window, seed), None).ok()?;
    Some(raster_of(&img, window))
}

/// The candidates' side of the spectrum: the patch rendered under the scene turned by the
/// patch's rotation, and read through the same geometry as the photo. Its samples' shading
/// points and the patch's image positions are made once, for the dozen renders of each
/// candidate (the wide match, the octave check's nine lattices, the narrow matches).
pub struct ModelPatch {
    scene: PreparedScene,
    /// The patch at rotation 0 in the turned scene.
    full: PatchView,
    /// Its centre block of half the side ([`Marginals::centre`]), where there is one: the
    /// octave check's lattices are told apart there at a quarter of the samples.
    centre: Option<PatchView>,
}

/// A patch as the renderer sees it: its geometry, its samples' image positions and the
/// shading points of the window they lie in.
struct PatchView {
    patch: PatchGeometry,
    pixels: Vec<(f64, f64)>,
    geometry: SampleGeometry,
}

impl PatchView {
    fn new(scene: &PreparedScene, patch: PatchGeometry, pixels: Vec<(f64, f64)>) -> Option<Self> {
        let geometry = SampleGeometry::new(scene, &raster_settings(patch.window, 7)).ok()?;
        Some(Self {
            patch,
            pixels,
            geometry,
        })
    }

    /// The [`centre_block`] of the patch, in a window around its own positions inside
    /// the patch's.
    fn centre(&self, scene: &PreparedScene) -> Option<Self> {
        let pixels = centre_block(&self.pixels, self.patch.n)?;
        let patch = PatchGeometry {
            n: self.patch.n / 2,
            window: window_around(&pixels, self.patch.window),
            ..self.patch
        };
        Self::new(scene, patch, pixels)
    }

    fn marginals(&self, params: &FabricParams, scene: &PreparedScene) -> Option<Marginals> {
        let img = render_cached(params, scene, &self.geometry, None).ok()?;
        let raster = raster_of(&img, self.patch.window);
        Some(measure_at(&self.pixels, &self.patch, &|x, y| {
            raster.bilinear(x, y)
        }))
    }
}

impl ModelPatch {
    pub fn new(ps: &PreparedScene, g: &PatchGeometry) -> Option<Self> {
        let scene = crate::fit::with_rotation(&ps.scene, g.rotation_deg)
            .prepare()
            .ok()?;
        let mut patch = *g;
        patch.rotation_deg = 0.0;
        let pixels = patch_pixels(&scene, &patch)?;
        let full = PatchView::new(&scene, patch, pixels)?;
        let centre = full.centre(&scene);
        Some(Self {
            scene,
            full,
            centre,
        })
    }

    /// The candidate's own spectrum over the patch.
    fn marginals(&self, params: &FabricParams) -> Option<Marginals> {
        self.full.marginals(params, &self.scene)
    }
}

/// What the spectrum said about one candidate.
#[derive(Clone, Debug, Serialize)]
pub struct DensityEstimate {
    pub warp_density: f64,
    pub weft_density: f64,
    /// Log-frequency correlation of photo and model spectra, per axis (1 = identical).
    pub correlation: [f64; 2],
}

/// Densities of `params`' pattern in the photo: render the candidate at its own densities
/// under the scene, and scale them by the photo/model spectral ratio of each axis.
pub fn estimate_densities(
    params: &FabricParams,
    patch: &ModelPatch,
    photo: &Marginals,
    ratio_range: (f64, f64),
) -> Option<DensityEstimate> {
    let model = patch.marginals(params)?;
    let prior = ratio_range.0 * ratio_range.1 > 0.9 && ratio_range.0 * ratio_range.1 < 1.1;
    let (rs, cs) = match_axis(&photo.axes[0], &model.axes[0], ratio_range, prior)?;
    let (rt, ct) = match_axis(&photo.axes[1], &model.axes[1], ratio_range, prior)?;
    Some(DensityEstimate {
        warp_density: params.warp.density * rs,
        weft_density: params.weft.density * rt,
        correlation: [cs, ct],
    })
}

/// The 2-D log power spectrum with its smooth part removed (a 7×7 box blur subtracted): what
/// is left are the lattice's peaks, wherever the colours and the shading put their energy.
fn peak_map(m: &Marginals) -> Vec<f64> {
    let n = m.n;
    let floor = m.power.iter().cloned().fold(0.0, f64::max) * 1e-10 + 1e-300;
    let lp: Vec<f64> = m.power.iter().map(|v| (v + floor).ln()).collect();
    // The box is separable: a periodic running sum along x, then along y.
    let r = 3usize;
    let box_pass = |x: &[f64], step: usize, stride: usize| -> Vec<f64> {
        let mut out = vec![0.0; n * n];
        for line in 0..n {
            let at = |k: usize| x[line * stride + (k % n) * step];
            let mut s: f64 = (0..=2 * r).map(|k| at(k + n - r)).sum();
            for k in 0..n {
                out[line * stride + k * step] = s;
                s += at(k + r + 1) - at(k + n - r);
            }
        }
        out
    };
    let smooth = box_pass(&box_pass(&lp, 1, n), n, 1);
    let area = ((2 * r + 1) * (2 * r + 1)) as f64;
    lp.iter().zip(&smooth).map(|(v, s)| v - s / area).collect()
}

/// How well the candidate's 2-D spectral lattice lines up with the photo's: the correlation
/// of their peak maps away from the origin. A density an octave off keeps the peaks on the
/// axis it doubles, but moves every oblique one (a twill's diagonal turns), so this settles
/// the octave where the per-axis marginals cannot.
pub fn lattice_match(
    params: &FabricParams,
    patch: &ModelPatch,
    photo_peaks: &[f64],
) -> Option<f64> {
    lattice_match_at(params, &patch.scene, &patch.full, photo_peaks)
}

/// [`lattice_match`] on one view of the patch, `photo_peaks` being the photo's peak map
/// over the same samples.
fn lattice_match_at(
    params: &FabricParams,
    scene: &PreparedScene,
    view: &PatchView,
    photo_peaks: &[f64],
) -> Option<f64> {
    let model = view.marginals(params, scene)?;
    let (a, b) = (photo_peaks, peak_map(&model));
    let n = model.n as i64;
    let (lo, hi) = (3.0, n as f64 * 0.45);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for y in 0..n {
        for x in 0..n {
            let (fx, fy) = (x.min(n - x) as f64, y.min(n - y) as f64);
            let f = (fx * fx + fy * fy).sqrt();
            if f < lo || f > hi {
                continue;
            }
            let k = (y * n + x) as usize;
            // Only peaks count: a valley is where neither spectrum has a lattice point.
            let (pa, pb) = (a[k].max(0.0), b[k].max(0.0));
            sab += pa * pb;
            saa += pa * pa;
            sbb += pb * pb;
        }
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}

/// Densities the spectrum may return: well beyond Table 2's 45–335 (real fabrics stray), and
/// inside the fit's bounds (`reparam::fit_bounds`), so that no start sits on a bound.
pub const MEASURABLE_DENSITY: (f64, f64) = (36.0, 400.0);

/// Measure a candidate's densities in the photo, in place: a wide match (`wide` bounds the
/// photo/model ratio), the octave check (with the repeat's `comb` as a further choice), then
/// two narrow matches at the chosen densities, where the model's and the photo's peaks
/// coincide. A density in `held` (given by the user) is neither measured nor octave-checked.
/// Returns the last estimate, `None` when no axis could be matched.
pub fn fit_densities(
    p: &mut FabricParams,
    patch: &ModelPatch,
    photo: &Marginals,
    held: [bool; 2],
    wide: (f64, f64),
    octaves: bool,
    comb: Option<&RepeatComb>,
) -> Option<DensityEstimate> {
    let valid =
        |d: f64| d.is_finite() && (MEASURABLE_DENSITY.0..=MEASURABLE_DENSITY.1).contains(&d);
    let apply = |p: &mut FabricParams, e: &DensityEstimate| {
        if !held[0] && e.correlation[0] > 0.3 && valid(e.warp_density) {
            p.warp.density = e.warp_density;
        }
        if !held[1] && e.correlation[1] > 0.3 && valid(e.weft_density) {
            p.weft.density = e.weft_density;
        }
    };
    if !held[0] {
        p.warp.density = p.warp.density.clamp(45.0, 335.0);
    }
    if !held[1] {
        p.weft.density = p.weft.density.clamp(45.0, 335.0);
    }
    let mut est = estimate_densities(p, patch, photo, wide);
    if let Some(e) = &est {
        apply(p, e);
    }
    if octaves {
        *p = octave_check(p, patch, photo, held, &valid, comb);
    }
    for _ in 0..2 {
        if let Some(e) = estimate_densities(p, patch, photo, (0.9, 1.1)) {
            apply(p, &e);
            est = Some(e);
        }
    }
    est
}

/// The octave check: a comb at twice the pitch hits every other true peak, so the per-axis
/// match can land an octave off (FabricNet's estimate does not settle it: at the ends of
/// Table 2's range it is off by more than ×1.6). The 2-D lattice decides among ×½, ×1, ×2
/// per axis ([`lattice_match`]) and, given the repeat's comb, the pattern's repeat times its
/// fundamental (a start off by ×1.5, which no octave mends, on a held-out twill); a held
/// axis stays.
fn octave_check(
    p: &FabricParams,
    patch: &ModelPatch,
    photo: &Marginals,
    held: [bool; 2],
    valid: &dyn Fn(f64) -> bool,
    comb: Option<&RepeatComb>,
) -> FabricParams {
    let from_comb = comb.and_then(|c| {
        let compiled = p.pattern.compile().ok()?;
        let draft = compiled.draft();
        Some(c.densities(draft.first()?.len(), draft.len()))
    });
    let choices = |axis: usize, density: f64| -> Vec<f64> {
        if held[axis] {
            return vec![density];
        }
        let mut out = vec![density, density * 0.5, density * 2.0];
        if let Some(d) = from_comb.map(|d| d[axis]) {
            // Only where no octave is within the comb's own error already.
            if out.iter().all(|&o| (d / o - 1.0).abs() > COMB_DISTINCT) {
                out.push(d);
            }
        }
        out
    };
    // The lattices are told apart on the patch's centre block where both sides have one
    // (a quarter of the samples per render; docs/results.md, "Fast in 2 s?").
    let (photo_peaks, view) = match (photo.centre(), patch.centre.as_ref()) {
        (Some(c), Some(view)) if c.n == view.patch.n => (peak_map(&c), view),
        _ => (peak_map(photo), &patch.full),
    };
    let mut variants = Vec::new();
    for &dw in &choices(0, p.warp.density) {
        for &dt in &choices(1, p.weft.density) {
            if valid(dw) && valid(dt) {
                let mut q = p.clone();
                q.warp.density = dw;
                q.weft.density = dt;
                variants.push(q);
            }
        }
    }
    // Side by side: each variant's spectrum and peak map are serial work (the render
    // alone is parallel); the first best in the listed order wins, as one at a time.
    let scores: Vec<Option<f64>> = variants
        .par_iter()
        .map(|q| lattice_match_at(q, &patch.scene, view, &photo_peaks))
        .collect();
    let mut best = (f64::MIN, p.clone());
    for (q, score) in variants.into_iter().zip(scores) {
        if let Some(c) = score {
            if c > best.0 + 1e-9 {
                best = (c, q);
            }
        }
    }
    best.1
}

/// The comb's density is a choice of its own only where it differs from each octave by more
/// than this: the comb is within 3 % of the truth on most axes (docs/results.md).
pub const COMB_DISTINCT: f64 = 0.05;

#[cfg(test)]
mod tests {
    use super::*;
    use fabric_model::params::PatternSpec;
    use fabric_model::BuiltinPattern;
    use fabric_model::Scene;

    fn scene(side: u32, rotation: f64) -> PreparedScene {
        let mut s = Scene::default_cylinder();
        s.camera.width = side;
        s.camera.height = side;
        if let fabric_model::scene::Surface::Cylinder { rotation_deg, .. } = &mut s.surface {
            *rotation_deg = rotation;
        }
        s.prepare().unwrap()
    }

    fn truth(pattern: BuiltinPattern, warp: f64, weft: f64) -> FabricParams {
        let mut p = FabricParams::example_twill();
        p.pattern = PatternSpec::Builtin(pattern);
        p.warp.density = warp;
        p.weft.density = weft;
        p
    }

    /// The separable running box of `peak_map` is the 7×7 periodic box it stands for.
    #[test]
    fn peak_map_is_the_log_spectrum_less_its_periodic_box_mean() {
        let n = 16usize;
        let power: Vec<f64> = (0..n * n)
            .map(|k| 1.0 + ((k * 7919) % 97) as f64 + if k % 37 == 0 { 1e4 } else { 0.0 })
            .collect();
        let m = Marginals {
            n,
            spacing_mm: 0.1,
            axes: [vec![], vec![]],
            power: power.clone(),
            samples: Vec::new(),
        };
        let got = peak_map(&m);
        let floor = power.iter().cloned().fold(0.0, f64::max) * 1e-10 + 1e-300;
        let lp = |x: i64, y: i64| {
            let (x, y) = (
                x.rem_euclid(n as i64) as usize,
                y.rem_euclid(n as i64) as usize,
            );
            (power[y * n + x] + floor).ln()
        };
        for y in 0..n as i64 {
            for x in 0..n as i64 {
                let mut s = 0.0;
                for dy in -3..=3 {
                    for dx in -3..=3 {
                        s += lp(x + dx, y + dy);
                    }
                }
                let want = lp(x, y) - s / 49.0;
                let k = y as usize * n + x as usize;
                assert!(
                    (got[k] - want).abs() < 1e-9,
                    "({x}, {y}): {} vs {want}",
                    got[k]
                );
            }
        }
    }

    /// Densities of known renders, started 20 % off with other parameters at their defaults.
    #[test]
    fn recovers_densities_of_known_renders() {
        let ps = scene(3072, 0.0);
        let g = patch_geometry(&ps, 0.0).unwrap();
        assert_eq!(g.n, MAX_PATCH);
        for (pattern, warp, weft) in [
            (BuiltinPattern::Twill, 150.0, 110.0),
            (BuiltinPattern::Satin, 90.0, 210.0),
            (BuiltinPattern::Plain, 260.0, 60.0),
        ] {
            let photo = render_raster(&truth(pattern, warp, weft), &ps, g.window, 3).unwrap();
            let m = measure(&ps, &g, &|x, y| photo.bilinear(x, y)).unwrap();
            let mut start = FabricParams::defaults(PatternSpec::Builtin(pattern));
            start.warp.density = warp * 0.8;
            start.weft.density = weft * 1.2;
            let model = ModelPatch::new(&ps, &g).unwrap();
            let e = estimate_densities(&start, &model, &m, (0.6, 1.6)).unwrap();
            let (ew, et) = (e.warp_density / warp - 1.0, e.weft_density / weft - 1.0);
            eprintln!(
                "{pattern:?}: warp {:+.3}% weft {:+.3}% {:?}",
                ew * 100.0,
                et * 100.0,
                e.correlation
            );
            assert!(ew.abs() < 0.005 && et.abs() < 0.005, "{pattern:?} {e:?}");
        }
    }

    /// A start off by ×½ on warp and ×1.5 on weft (FabricNet's on a held-out twill): the
    /// octave check mends the warp alone; with the repeat's comb as a further choice it
    /// mends both, and the narrow matches then land on the truth.
    #[test]
    fn the_repeat_comb_mends_a_start_no_octave_mends() {
        let ps = scene(3072, 0.0);
        let g = patch_geometry(&ps, 0.0).unwrap();
        let (warp, weft) = (181.0, 61.0);
        let pattern = BuiltinPattern::Twill;
        let photo = render_raster(&truth(pattern, warp, weft), &ps, g.window, 3).unwrap();
        let m = measure(&ps, &g, &|x, y| photo.bilinear(x, y)).unwrap();
        let comb = crate::repeat_comb::repeat_comb(&m).expect("a comb on a clean twill");
        let model = ModelPatch::new(&ps, &g).unwrap();
        let mut start = FabricParams::defaults(PatternSpec::Builtin(pattern));
        start.warp.density = warp * 0.5;
        start.weft.density = weft * 1.5;
        let valid = |d: f64| (MEASURABLE_DENSITY.0..=MEASURABLE_DENSITY.1).contains(&d);
        let off = |p: &FabricParams| [p.warp.density / warp - 1.0, p.weft.density / weft - 1.0];
        let octaves = octave_check(&start, &model, &m, [false; 2], &valid, None);
        let with_comb = octave_check(&start, &model, &m, [false; 2], &valid, Some(&comb));
        eprintln!(
            "octaves {:?}, with the comb {:?}",
            off(&octaves),
            off(&with_comb)
        );
        assert!(
            off(&octaves)[1].abs() > 0.2,
            "no octave of ×1.5 is the truth"
        );
        assert!(
            off(&with_comb).iter().all(|e| e.abs() < 0.05),
            "{:?}",
            off(&with_comb)
        );
        // Held axes stay where they are, comb or not.
        let held = octave_check(&start, &model, &m, [false, true], &valid, Some(&comb));
        assert_eq!(held.weft.density, start.weft.density);
        let mut fitted = start.clone();
        fit_densities(
            &mut fitted,
            &model,
            &m,
            [false; 2],
            (0.9, 1.1),
            true,
            Some(&comb),
        )
        .unwrap();
        // Within the narrow matches' reach of the truth: +1 % on this sparse weft with the
        // start's other parameters at the defaults; the refinement takes the rest.
        assert!(
            off(&fitted).iter().all(|e| e.abs() < 0.02),
            "{:?}",
            off(&fitted)
        );
    }

    #[test]
    fn recovers_the_weave_rotation() {
        for rot in [0.0, 7.0, -12.0] {
            let ps = scene(3072, rot);
            let nominal = scene(3072, 0.0);
            let g = patch_geometry(&nominal, 0.0).unwrap();
            let photo = render_raster(
                &truth(BuiltinPattern::Twill, 140.0, 120.0),
                &ps,
                g.window,
                3,
            )
            .unwrap();
            let m = measure(&nominal, &g, &|x, y| photo.bilinear(x, y)).unwrap();
            let (est, gain) = estimate_rotation(&m);
            eprintln!("rotation {rot}: {est:.3} (score ×{gain:.2})");
            assert!((est - rot).abs() < 0.5, "{rot} → {est}");
        }
    }
}
