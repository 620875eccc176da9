//! The weave draft read from the photo (docs/fit.md §5c).
//!
//! The fit's lattice (its densities, the sample's rotation, the registered camera) says where
//! every yarn crossing of the photo lies. At each crossing one yarn is on top, and the model
//! shows what either looks like there: rendered with the fitted pattern and with its
//! complement (every crossing turned over), each crossing is seen once with the warp on top
//! and once with the weft. So:
//!
//! 1. **Crossings**: the two appearances, averaged over the view per position inside a cell
//!    (bins of about 1.2 pixels, RGB, photo and model divided by the model's local
//!    brightness), are the prototypes of "warp on top" and "weft on top"; every photo
//!    crossing votes for one by the linear discriminant between them.
//! 2. **Lattice**: the photo's lattice refined around the fit's (densities within ±2 %, and
//!    the phase, which no loss term fixes) to where the crossings vote most decisively.
//! 3. **Repeat**: for every repeat W × H up to the largest asked, the crossings' votes summed
//!    per position in the repeat; a repeat scores the votes it explains less the size of
//!    the votes noise alone would give each position (√Σv² per position), so that a finer
//!    repeat wins only where its positions carry signal. The draft is the best repeat's
//!    signs, reduced to its smallest repeat.
//!
//! The read draft enters the fit as a candidate only when its loss beats the built-in
//! patterns' by more than its size costs (`fit::draft_candidate`).

use crate::error::Result;
use crate::photo::Photo;
use crate::spectrum::centre_mm_per_px;
use fabric_model::params::PatternSpec;
use fabric_model::pattern::{is_valid_draft, smallest_repeat};
use fabric_model::real::floor_i64;
use fabric_model::yarn::MM_PER_INCH;
use fabric_model::{render, FabricParams, PreparedScene, RenderSettings, WeavePattern, YarnKind};
use rayon::prelude::*;
use serde::Serialize;

/// What the reading found: the draft and how well the photo's crossings support it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DraftReading {
    /// The smallest repeat read (rows = wefts, 1 = warp on top), in the fit's (s, t) frame.
    pub draft: Vec<Vec<u8>>,
    /// Crossings read.
    pub crossings: usize,
    /// Share of the votes' weight that agrees with the draft (1: every crossing agrees).
    pub agreement: f64,
    /// The photo's densities over the fit's, warp and weft (the lattice refinement).
    pub density_scale: [f64; 2],
    /// The lattice's offset from the model's, in cells, warp and weft.
    pub phase: [f64; 2],
    /// The crossings' mean vote magnitude (1: each as clear as the model's own crossings).
    pub decisiveness: f64,
    /// The fitted densities the reading started from (yarns/inch, warp and weft); the
    /// photo's are these times `density_scale`.
    pub densities: [f64; 2],
}

impl DraftReading {
    /// Whether the crossings agree on the draft enough for it to be a reading of the weave.
    pub fn is_read(&self) -> bool {
        self.agreement >= MIN_AGREEMENT
    }

    /// How well the lattice explains the photo's crossings, to compare readings at other
    /// lattices: agreement times decisiveness (a wrong lattice mixes crossings in each cell,
    /// and its votes are weak and disagree).
    pub fn quality(&self) -> f64 {
        self.agreement * self.decisiveness
    }

    /// The photo's densities: the ones read from, times the lattice refinement.
    pub fn photo_densities(&self) -> [f64; 2] {
        [0, 1].map(|a| self.densities[a] * self.density_scale[a])
    }
}

/// Readings below this agreement are no reading: the crossings do not tell the yarn on top.
pub const MIN_AGREEMENT: f64 = 0.6;

/// The largest repeat tried is at least this (a 5-end satin): fewer crossings are no reading.
const MIN_REPEAT_READ: usize = 5;

/// Fewest crossings per position of the largest repeat tried.
const MIN_CROSSINGS_PER_POSITION: usize = 6;

/// One pixel of the photo's view or of a model render of it: where it lies on the fabric
/// and what it shows, divided by the model's local brightness there (both renders below,
/// box-averaged over about a cell, the same divisor for photo and model): the cylinder's
/// shading then leaves the comparison alone.
#[derive(Clone, Copy)]
struct ViewPixel {
    s_mm: f64,
    t_mm: f64,
    rgb: [f64; 3],
}

/// The model over the view: the pixels of the fitted pattern's render and of its
/// complement's.
struct Patch {
    pixels: [Vec<ViewPixel>; 2],
}

/// How thoroughly a lattice is read: a scan ranks lattices (1 sample per pixel, the phase
/// on a coarse grid, no scale), a full reading refines one (2 samples, phase and scale).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Depth {
    Scan,
    Full,
}

/// A photo pixel of the view: its index in the view's square, its (s, t) and its colour.
struct PhotoPixel {
    index: usize,
    s_mm: f64,
    t_mm: f64,
    rgb: [f64; 3],
}

/// What reading at another lattice needs again: the photo's view (computed once) and the
/// scene and fitted parameters the model is rendered with.
pub struct DraftReader<'a> {
    ps: &'a PreparedScene,
    params: FabricParams,
    window: fabric_model::render::Window,
    side: u32,
    view: Vec<PhotoPixel>,
    /// The local brightness's box radius.
    radius: usize,
    mm_per_px: f64,
    max: usize,
    seed: u64,
}

impl<'a> DraftReader<'a> {
    /// The photo's view through `ps` (the fit's scene, its exposure times the fitted gain):
    /// a centred square holding at least 24 cells of the coarser yarn system of `params`
    /// per side (256 to 768 pixels). `None` where the scene shows little fabric there.
    pub fn new(
        photo: &Photo,
        ps: &'a PreparedScene,
        params: &FabricParams,
        max: usize,
        seed: u64,
    ) -> Result<Option<Self>> {
        Self::with_view(photo, ps, params, max, seed, 24, 768)
    }

    /// As [`DraftReader::new`], the view holding `cells` cells of the coarser system per
    /// side, within 256 to `max_side` pixels (a colour order repeats over many more yarns
    /// than a weave).
    pub fn with_view(
        photo: &Photo,
        ps: &'a PreparedScene,
        params: &FabricParams,
        max: usize,
        seed: u64,
        cells: u32,
        max_side: u32,
    ) -> Result<Option<Self>> {
        let mm_per_px = centre_mm_per_px(ps).unwrap_or(f64::NAN);
        if !mm_per_px.is_finite() {
            return Ok(None);
        }
        let pitch_px = MM_PER_INCH / params.warp.density.min(params.weft.density) / mm_per_px;
        let side = ((pitch_px * cells as f64).ceil() as u32)
            .clamp(256, max_side.max(256))
            .min(photo.side);
        let window = crate::objective::crop_window(photo.side, side);
        let (x0, y0) = (window.x0 as u32, window.y0 as u32);
        let n = side as usize;
        let view: Vec<PhotoPixel> = (0..n * n)
            .into_par_iter()
            .filter_map(|i| {
                let (ix, iy) = ((i % n) as u32, (i / n) as u32);
                let hit =
                    ps.hit(ps.ray(window.x0 + ix as f64 + 0.5, window.y0 + iy as f64 + 0.5))?;
                Some(PhotoPixel {
                    index: i,
                    s_mm: hit.s_mm,
                    t_mm: hit.t_mm,
                    rgb: photo.at(x0 + ix, y0 + iy).map(f64::from),
                })
            })
            .collect();
        Ok((view.len() > 1000).then(|| Self {
            ps,
            params: params.clone(),
            window,
            side,
            view,
            radius: (pitch_px.ceil() as usize).clamp(2, 32),
            mm_per_px,
            max,
            seed,
        }))
    }

    /// The scene the view is seen through.
    pub fn scene(&self) -> &PreparedScene {
        self.ps
    }

    /// The draft read at the lattice of `densities` (yarns/inch, warp and weft): `None`
    /// when the view holds too few of its crossings or no repeat gives a valid draft.
    pub fn read(&self, densities: [f64; 2], depth: Depth) -> Result<Option<DraftReading>> {
        let pitch = densities.map(|d| MM_PER_INCH / d / self.mm_per_px);
        let seen = match depth {
            Depth::Full => self.view.len() as f64,
            Depth::Scan => self.view.len().min((SCAN_SIDE * SCAN_SIDE) as usize) as f64,
        };
        let cells = seen / (pitch[0] * pitch[1]);
        // The largest repeat the view holds enough crossings for (a photo of few, coarse
        // yarns still tells a plain weave, a twill and a satin apart).
        let max = self
            .max
            .min((cells / MIN_CROSSINGS_PER_POSITION as f64).sqrt() as usize);
        if max < MIN_REPEAT_READ {
            return Ok(None);
        }
        let mut params = self.params.clone();
        params.warp.density = densities[0];
        params.weft.density = densities[1];
        let (view, patch) = self.normalised(&params, depth)?;
        // About 1.2 pixels per bin: a yarn 2.5 pixels wide still has a centre and two sides.
        let bins = pitch.map(|p| ((p / 1.2).round() as usize).clamp(2, 6));
        let lattice = Lattice { densities, bins };
        let pattern = params.pattern.compile()?;
        let (warp_top, weft_top) = prototypes(&patch, &pattern, &lattice);
        let cells = CellView::new(&view, &lattice, (&warp_top, &weft_top));
        let (density_scale, phase) = match depth {
            Depth::Full => refine_lattice(&cells),
            Depth::Scan => scan_lattice(&cells),
        };
        let phase = phase.map(|v| v - v.round());
        let votes = cells.votes(density_scale, phase);
        Ok(
            best_repeat(&votes, max).map(|(draft, agreement)| DraftReading {
                draft,
                crossings: votes.len(),
                agreement,
                density_scale,
                phase,
                decisiveness: decisiveness(&votes),
                densities,
            }),
        )
    }

    /// The model rendered over the view with the fitted pattern and with its complement,
    /// and the photo's and both renders' pixels divided by the renders' local brightness.
    fn normalised(&self, params: &FabricParams, depth: Depth) -> Result<(Vec<ViewPixel>, Patch)> {
        // A scan reads the centre of the view, at most 256² pixels.
        let (side, off) = match depth {
            Depth::Full => (self.side, 0),
            Depth::Scan => {
                let s = self.side.min(SCAN_SIDE);
                (s, (self.side - s) / 2)
            }
        };
        let window = fabric_model::render::Window {
            x0: self.window.x0 + off as f64,
            y0: self.window.y0 + off as f64,
            x1: self.window.x0 + (off + side) as f64,
            y1: self.window.y0 + (off + side) as f64,
        };
        let settings = RenderSettings {
            window,
            width: side,
            height: side,
            spp: if depth == Depth::Full { 2 } else { 1 },
            seed: self.seed ^ 0xd7af,
            clamp: None,
        };
        let mut turned = params.clone();
        let draft = params.pattern.compile()?.draft().to_vec();
        turned.pattern = PatternSpec::Draft(complement(&draft));
        let renders = [
            render(params, self.ps, &settings, None)?,
            render(&turned, self.ps, &settings, None)?,
        ];
        // The model clipped where the sensor clips the photo.
        let clamp = self.ps.scene.image.clamp.unwrap_or(f64::INFINITY);
        let model = |m: usize, i: usize| renders[m].rgb[i].map(|v| (v as f64).min(clamp));
        let n = side as usize;
        let lum: Vec<f64> = (0..n * n)
            .map(|i| 0.5 * (luminance(model(0, i)) + luminance(model(1, i))))
            .collect();
        let local = box_mean(&lum, n, self.radius);
        // A view pixel's index in this render, if it lies inside.
        let full = self.side as usize;
        let inside = |p: &PhotoPixel| {
            let (x, y) = (p.index % full, p.index / full);
            let o = off as usize;
            (x >= o && y >= o && x < o + n && y < o + n).then(|| (y - o) * n + (x - o))
        };
        let covered = |i: usize| renders[0].coverage[i] >= 1.0 && renders[1].coverage[i] >= 1.0;
        let at = |p: &PhotoPixel, i: usize, rgb: [f64; 3]| ViewPixel {
            s_mm: p.s_mm,
            t_mm: p.t_mm,
            rgb: rgb.map(|v| v / local[i].max(1e-6)),
        };
        let pixels: Vec<(&PhotoPixel, usize)> = self
            .view
            .iter()
            .filter_map(|p| inside(p).filter(|&i| covered(i)).map(|i| (p, i)))
            .collect();
        let view = pixels.iter().map(|&(p, i)| at(p, i, p.rgb)).collect();
        let patch = Patch {
            pixels: [0, 1].map(|m| pixels.iter().map(|&(p, i)| at(p, i, model(m, i))).collect()),
        };
        Ok((view, patch))
    }
}

/// A yarn seen in the view: its number in the model's lattice, the mean colour of the
/// view's pixels along it, and how many there are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeenYarn {
    pub yarn: i64,
    pub rgb: [f64; 3],
    pub pixels: usize,
}

impl DraftReader<'_> {
    /// Every yarn of the view in the lattice of `densities` (yarns/inch; the model's phase),
    /// warps then wefts: a warp's colour is the mean over the view's pixels of its column
    /// where the fitted pattern puts it on top, a weft's over its row's cells where the weft
    /// is, each within the middle half of the yarn's width and divided by the model's local
    /// brightness (about a cell, so that stripes of two or more yarns stay). Who is on top
    /// comes from the fitted pattern, not from the photo's crossings: read from crossings,
    /// stripes of other colours would mislead the model's one-colour prototypes. Over a
    /// whole column instead, a yarn that floats on a fifth of its cells (a weft-faced
    /// satin's warps) showed a fifth of its colour's contrast and the wefts' mean elsewhere,
    /// and its order was not read (docs/results.md, "yarn colour orders"). A yarn the
    /// pattern never puts on top in the view is not seen.
    pub fn seen_yarns(&self, densities: [f64; 2]) -> Result<[Vec<SeenYarn>; 2]> {
        let mut params = self.params.clone();
        params.warp.density = densities[0];
        params.weft.density = densities[1];
        // One render of the fitted pattern gives the local brightness (what `normalised`
        // makes from two, with every pixel's copy: a third of the memory at 2048²).
        let n = self.side as usize;
        let settings = RenderSettings {
            window: self.window,
            width: self.side,
            height: self.side,
            spp: 1,
            seed: self.seed ^ 0xd7af,
            clamp: None,
        };
        let model = render(&params, self.ps, &settings, None)?;
        let clamp = self.ps.scene.image.clamp.unwrap_or(f64::INFINITY);
        let lum: Vec<f64> = model
            .rgb
            .iter()
            .map(|v| luminance(v.map(|x| (x as f64).min(clamp))))
            .collect();
        let local = box_mean(&lum, n, self.radius);
        let pattern = params.pattern.compile()?;
        let mut sums: [std::collections::BTreeMap<i64, ([f64; 3], usize)>; 2] = Default::default();
        for p in self.view.iter().filter(|p| model.coverage[p.index] >= 1.0) {
            let l = local[p.index].max(1e-6);
            let x = p.s_mm * densities[0] / MM_PER_INCH;
            let y = p.t_mm * densities[1] / MM_PER_INCH;
            let (j, k) = (floor_i64(x), floor_i64(y));
            // The pixel shows the yarn on top at its crossing, and counts for it alone, where
            // its centre lies in the middle half of that yarn's width: nearer the yarn's
            // edge its footprint takes in the next yarn, and where yarns are two or three
            // pixels apart that mix beats with the pixel grid.
            let (a, yarn, across) = match pattern.cell(j, k).top {
                YarnKind::Warp => (0, j, x - j as f64),
                YarnKind::Weft => (1, k, y - k as f64),
            };
            if (across - 0.5).abs() >= 0.25 {
                continue;
            }
            let e = sums[a].entry(yarn).or_insert(([0.0; 3], 0));
            (0..3).for_each(|c| e.0[c] += p.rgb[c] / l);
            e.1 += 1;
        }
        Ok(sums.map(|m| {
            m.into_iter()
                .map(|(yarn, (rgb, count))| SeenYarn {
                    yarn,
                    rgb: rgb.map(|v| v / count as f64),
                    pixels: count,
                })
                .collect()
        }))
    }
}

/// The side of the view's centre a scan reads.
const SCAN_SIDE: u32 = 256;

/// Read the draft from `photo`, seen through `ps` (the fit's scene, its exposure times the
/// fitted gain), at the lattice of the fitted `params`. `max` is the largest repeat tried
/// each way. `None` when the view holds too few crossings or no repeat gives a valid draft;
/// a reading whose agreement is below [`MIN_AGREEMENT`] is no reading of the weave
/// ([`DraftReading::is_read`]).
pub fn read_draft(
    photo: &Photo,
    ps: &PreparedScene,
    params: &FabricParams,
    max: usize,
    seed: u64,
) -> Result<Option<DraftReading>> {
    match DraftReader::new(photo, ps, params, max, seed)? {
        Some(r) => r.read([params.warp.density, params.weft.density], Depth::Full),
        None => Ok(None),
    }
}

/// The complement of a draft: every crossing turned over (valid whenever the draft is).
pub fn complement(draft: &[Vec<u8>]) -> Vec<Vec<u8>> {
    draft
        .iter()
        .map(|r| r.iter().map(|&v| 1 - v).collect())
        .collect()
}

fn luminance(c: [f64; 3]) -> f64 {
    0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]
}

/// A lattice being read: its densities (yarns/inch) and the prototypes' bins per cell.
struct Lattice {
    densities: [f64; 2],
    bins: [usize; 2],
}

impl Lattice {
    /// Cell coordinates of a pixel, the lattice scaled by `scale` and offset by `phase`.
    fn cell(&self, p: &ViewPixel, scale: [f64; 2], phase: [f64; 2]) -> (f64, f64) {
        (
            p.s_mm * self.densities[0] * scale[0] / MM_PER_INCH + phase[0],
            p.t_mm * self.densities[1] * scale[1] / MM_PER_INCH + phase[1],
        )
    }
}

/// Mean of `v` (n × n) over a (2r + 1)² box, clipped at the edges (a summed-area table).
fn box_mean(v: &[f64], n: usize, r: usize) -> Vec<f64> {
    let mut sat = vec![0.0; (n + 1) * (n + 1)];
    for y in 0..n {
        let mut row = 0.0;
        for x in 0..n {
            row += v[y * n + x];
            sat[(y + 1) * (n + 1) + x + 1] = sat[y * (n + 1) + x + 1] + row;
        }
    }
    let mut out = vec![0.0; n * n];
    for y in 0..n {
        let (ya, yb) = (y.saturating_sub(r), (y + r + 1).min(n));
        for x in 0..n {
            let (xa, xb) = (x.saturating_sub(r), (x + r + 1).min(n));
            let s = sat[yb * (n + 1) + xb] - sat[ya * (n + 1) + xb] - sat[yb * (n + 1) + xa]
                + sat[ya * (n + 1) + xa];
            out[y * n + x] = s / ((yb - ya) * (xb - xa)) as f64;
        }
    }
    out
}

/// Per bin of a cell (RGB), the model's appearance with the warp on top and with the weft
/// on top, averaged over the patch.
fn prototypes(patch: &Patch, pattern: &WeavePattern, lattice: &Lattice) -> (Vec<f64>, Vec<f64>) {
    let b = lattice.bins;
    let n = b[0] * b[1];
    let mut sums = [vec![0.0; n * 3], vec![0.0; n * 3]];
    let mut counts = [vec![0.0f64; n], vec![0.0f64; n]];
    // Render 0 has the fitted pattern's top yarn at each crossing, render 1 the other.
    for (m, pixels) in patch.pixels.iter().enumerate() {
        for p in pixels {
            let (x, y) = lattice.cell(p, [1.0; 2], [0.0; 2]);
            let (j, k) = (floor_i64(x), floor_i64(y));
            let bin = cell_bin(x - j as f64, y - k as f64, b);
            let top = pattern.cell(j, k).top;
            let t = usize::from((top == YarnKind::Warp) != (m == 0));
            for c in 0..3 {
                sums[t][bin * 3 + c] += p.rgb[c];
            }
            counts[t][bin] += 1.0;
        }
    }
    let [w, f] = [0, 1].map(|t| {
        (0..n * 3)
            .map(|i| sums[t][i] / counts[t][i / 3].max(1.0))
            .collect::<Vec<f64>>()
    });
    (w, f)
}

fn cell_bin(fx: f64, fy: f64, b: [usize; 2]) -> usize {
    let bx = ((fx * b[0] as f64) as usize).min(b[0] - 1);
    let by = ((fy * b[1] as f64) as usize).min(b[1] - 1);
    by * b[0] + bx
}

/// One crossing of the photo: its cell in the photo's lattice and its vote (positive: the
/// warp on top), the discriminant over its pixels scaled to about ±1.
struct Vote {
    j: i64,
    k: i64,
    v: f64,
}

/// The view in lattice units, ready to vote at any scale and phase: per pixel its cell
/// coordinates at scale 1 and phase 0 (x = s·density_warp, y = t·density_weft, in cells) and
/// its colour, with the prototypes' discriminant per bin. Every (scale, phase) the lattice
/// search tries is an affine map of these, so nothing per pixel is recomputed but the bin.
struct CellView {
    xy: Vec<[f64; 2]>,
    rgb: Vec<[f64; 3]>,
    /// The extent of `xy`, to size the dense grid of cells without a pass over the pixels.
    min: [f64; 2],
    max: [f64; 2],
    bins: [usize; 2],
    /// Per bin and channel: warp-on-top minus weft-on-top, and their midpoint.
    diff: Vec<f64>,
    mid: Vec<f64>,
    /// Per bin: half the discriminant's squared norm (the vote's scale).
    norm: Vec<f64>,
}

impl CellView {
    fn new(view: &[ViewPixel], lattice: &Lattice, (warp_top, weft_top): (&[f64], &[f64])) -> Self {
        let xy: Vec<[f64; 2]> = view
            .iter()
            .map(|p| {
                let (x, y) = lattice.cell(p, [1.0; 2], [0.0; 2]);
                [x, y]
            })
            .collect();
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        for c in &xy {
            for a in 0..2 {
                min[a] = min[a].min(c[a]);
                max[a] = max[a].max(c[a]);
            }
        }
        let diff: Vec<f64> = (0..warp_top.len())
            .map(|i| warp_top[i] - weft_top[i])
            .collect();
        let mid = (0..warp_top.len())
            .map(|i| 0.5 * (warp_top[i] + weft_top[i]))
            .collect();
        let norm = diff
            .chunks_exact(3)
            .map(|d| 0.5 * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]))
            .collect();
        Self {
            xy,
            rgb: view.iter().map(|p| p.rgb).collect(),
            min,
            max,
            bins: lattice.bins,
            diff,
            mid,
            norm,
        }
    }

    /// Per crossing of the lattice scaled by `scale` and offset by `phase`: the
    /// discriminant summed over its pixels and its norm, on a dense grid of cells (the
    /// first cell's indices, the grid's width, the sums).
    fn cell_sums(&self, scale: [f64; 2], phase: [f64; 2]) -> ([i64; 2], usize, Vec<(f64, f64)>) {
        // Cell coordinates are increasing in x and y (scale > 0): the extent maps to the grid's.
        let lo = [0, 1].map(|a| floor_i64(self.min[a] * scale[a] + phase[a]));
        let hi = [0, 1].map(|a| floor_i64(self.max[a] * scale[a] + phase[a]));
        let w = (hi[0] - lo[0] + 1).max(1) as usize;
        let h = (hi[1] - lo[1] + 1).max(1) as usize;
        let mut cells = vec![(0.0, 0.0); w * h];
        let b = self.bins;
        for (c, rgb) in self.xy.iter().zip(&self.rgb) {
            let (x, y) = (c[0] * scale[0] + phase[0], c[1] * scale[1] + phase[1]);
            let (j, k) = (floor_i64(x), floor_i64(y));
            let bin = cell_bin(x - j as f64, y - k as f64, b);
            let (d, m) = (
                &self.diff[bin * 3..bin * 3 + 3],
                &self.mid[bin * 3..bin * 3 + 3],
            );
            let v = (rgb[0] - m[0]) * d[0] + (rgb[1] - m[1]) * d[1] + (rgb[2] - m[2]) * d[2];
            // The extent's floor can differ from a pixel's by rounding: keep it on the grid.
            let jx = (j - lo[0]).clamp(0, w as i64 - 1) as usize;
            let ky = (k - lo[1]).clamp(0, h as i64 - 1) as usize;
            let e = &mut cells[ky * w + jx];
            e.0 += v;
            e.1 += self.norm[bin];
        }
        (lo, w, cells)
    }

    /// Every crossing's vote (positive: the warp on top), the discriminant over its pixels
    /// scaled to about ±1.
    fn votes(&self, scale: [f64; 2], phase: [f64; 2]) -> Vec<Vote> {
        if self.xy.is_empty() {
            return Vec::new();
        }
        let (lo, w, cells) = self.cell_sums(scale, phase);
        cells
            .into_iter()
            .enumerate()
            .filter(|(_, (_, norm))| *norm > 0.0)
            .map(|(i, (d, norm))| Vote {
                j: lo[0] + (i % w) as i64,
                k: lo[1] + (i / w) as i64,
                v: (d / norm).clamp(-1.0, 1.0),
            })
            .collect()
    }

    /// The votes' [`decisiveness`] without the votes.
    fn decisiveness(&self, scale: [f64; 2], phase: [f64; 2]) -> f64 {
        if self.xy.is_empty() {
            return 0.0;
        }
        let (_, _, cells) = self.cell_sums(scale, phase);
        let (sum, n) = cells
            .iter()
            .filter(|(_, norm)| *norm > 0.0)
            .fold((0.0, 0usize), |(s, n), (d, norm)| {
                (s + (d / norm).clamp(-1.0, 1.0).abs(), n + 1)
            });
        sum / n.max(1) as f64
    }
}

/// How decisive the votes are: their mean magnitude.
fn decisiveness(votes: &[Vote]) -> f64 {
    votes.iter().map(|v| v.v.abs()).sum::<f64>() / votes.len().max(1) as f64
}

/// The best (scale, phase) of `grid` by the votes' decisiveness.
fn most_decisive(cells: &CellView, grid: Vec<([f64; 2], [f64; 2])>) -> ([f64; 2], [f64; 2]) {
    grid.into_par_iter()
        .map(|(scale, ph)| ((scale, ph), cells.decisiveness(scale, ph)))
        .reduce(
            || (([1.0; 2], [0.0; 2]), f64::NEG_INFINITY),
            |a, b| if b.1 > a.1 { b } else { a },
        )
        .0
}

/// Offsets `centre + i·step`, i in −n..=n.
fn around(centre: f64, step: f64, n: i32) -> impl Iterator<Item = f64> {
    (-n..=n).map(move |i| centre + i as f64 * step)
}

/// Phases around `centre`, (2n + 1)² of them `step` apart, at `scale`.
fn phase_grid(scale: [f64; 2], centre: [f64; 2], step: f64, n: i32) -> Vec<([f64; 2], [f64; 2])> {
    around(centre[0], step, n)
        .flat_map(|a| around(centre[1], step, n).map(move |b| (scale, [a, b])))
        .collect()
}

/// The photo's lattice: its densities over `lattice`'s (within ±2 %) and its phase
/// (cells), where the crossings vote most decisively. At the photo's own lattice every cell
/// holds one crossing and votes clearly; a scale off by 1 % drifts by a cell over a
/// hundred. The phase over one cell first, then each axis's scale with its phase, then the
/// phase again.
fn refine_lattice(cells: &CellView) -> ([f64; 2], [f64; 2]) {
    let best = |grid| most_decisive(cells, grid);
    let (mut scale, mut phase) = best(phase_grid([1.0; 2], [0.0; 2], 0.125, 4));
    for axis in 0..2 {
        for (step, n, pstep) in [(0.0025, 8, 0.1), (0.0008, 3, 0.04)] {
            let grid: Vec<([f64; 2], [f64; 2])> = around(scale[axis], step, n)
                .flat_map(|sc| {
                    around(phase[axis], pstep, 2).map(move |ph| {
                        let (mut s2, mut p2) = (scale, phase);
                        s2[axis] = sc;
                        p2[axis] = ph;
                        (s2, p2)
                    })
                })
                .collect();
            (scale, phase) = best(grid);
        }
    }
    best(phase_grid(scale, phase, 0.03, 2))
}

/// A scan's lattice: the phase on a quarter-cell grid, then each axis's scale within
/// ±0.6 % (a lattice from the repeat's comb is that close; over the 256² pixels a scan
/// reads, 0.4 % drifts a 2.6-pixel yarn by 0.4 of a cell, and its votes no longer decide).
fn scan_lattice(cells: &CellView) -> ([f64; 2], [f64; 2]) {
    let (mut scale, mut phase) = most_decisive(cells, phase_grid([1.0; 2], [0.0; 2], 0.25, 2));
    for axis in 0..2 {
        let grid: Vec<([f64; 2], [f64; 2])> = around(1.0, 0.002, 3)
            .flat_map(|sc| {
                around(phase[axis], 0.1, 2).map(move |ph| {
                    let (mut s2, mut p2) = (scale, phase);
                    s2[axis] = sc;
                    p2[axis] = ph;
                    (s2, p2)
                })
            })
            .collect();
        (scale, phase) = most_decisive(cells, grid);
    }
    (scale, phase)
}

/// The repeat that explains the votes best (module doc, step 3), as a valid smallest-repeat
/// draft, and its agreement; `None` when no repeat gives a valid draft.
fn best_repeat(votes: &[Vote], max: usize) -> Option<(Vec<Vec<u8>>, f64)> {
    let total: f64 = votes.iter().map(|v| v.v.abs()).sum();
    if total <= 0.0 {
        return None;
    }
    let mut best: Option<(f64, Vec<Vec<u8>>, f64)> = None;
    for h in 2..=max {
        for w in 2..=max {
            let mut sum = vec![0.0; w * h];
            let mut sq = vec![0.0; w * h];
            for v in votes {
                let i = v.k.rem_euclid(h as i64) as usize * w + v.j.rem_euclid(w as i64) as usize;
                sum[i] += v.v;
                sq[i] += v.v * v.v;
            }
            let explained: f64 = sum.iter().map(|s| s.abs()).sum();
            let noise: f64 = sq.iter().map(|s| s.sqrt()).sum();
            let score = explained - noise;
            let draft: Vec<Vec<u8>> = (0..h)
                .map(|k| (0..w).map(|j| u8::from(sum[k * w + j] > 0.0)).collect())
                .collect();
            if !is_valid_draft(&draft) {
                continue;
            }
            if best.as_ref().is_none_or(|b| score > b.0) {
                best = Some((score, draft, explained / total));
            }
        }
    }
    let (_, draft, agreement) = best?;
    Some((smallest_repeat(&draft), agreement))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn votes_of(draft: &[Vec<u8>], n: i64, flip_every: usize) -> Vec<Vote> {
        let (h, w) = (draft.len() as i64, draft[0].len() as i64);
        let mut out = Vec::new();
        let mut i = 0;
        for k in 0..n {
            for j in 0..n {
                i += 1;
                let bit = draft[k.rem_euclid(h) as usize][j.rem_euclid(w) as usize];
                let mut v = if bit == 1 { 0.8 } else { -0.8 };
                if flip_every > 0 && i % flip_every == 0 {
                    v = -v;
                }
                out.push(Vote { j, k, v });
            }
        }
        out
    }

    #[test]
    fn the_repeat_is_the_smallest_that_explains_the_votes() {
        let twill = fabric_model::BuiltinPattern::Twill.draft();
        // Every seventh crossing misread: the twill still, not a larger repeat.
        let (d, a) = best_repeat(&votes_of(&twill, 48, 7), 8).unwrap();
        assert_eq!(d, twill);
        assert!(a > 0.6 && a < 0.8, "{a}");
        let odd = vec![
            vec![1, 1, 0, 1, 0, 0, 0],
            vec![0, 1, 1, 0, 0, 1, 0],
            vec![1, 0, 0, 1, 1, 0, 1],
        ];
        let (d, _) = best_repeat(&votes_of(&odd, 56, 11), 8).unwrap();
        assert_eq!(d, odd);
        let plain = fabric_model::BuiltinPattern::Plain.draft();
        assert_eq!(best_repeat(&votes_of(&plain, 40, 5), 8).unwrap().0, plain);
        // Votes with no pattern at all: no draft.
        let mut rng = fabric_data::rng::Rng::new(5);
        let noise: Vec<Vote> = (0..2000)
            .map(|i| Vote {
                j: i % 40,
                k: i / 40,
                v: rng.uniform() - 0.5,
            })
            .collect();
        assert!(best_repeat(&noise, 8).is_none_or(|r| r.1 < MIN_AGREEMENT));
    }

    /// A photo of `params` at `side`², only its centre rendered (the reader looks nowhere
    /// else), on the default cylinder.
    fn centre_photo(params: &FabricParams, side: u32) -> (Photo, PreparedScene) {
        centre_photo_of(params, side, 256)
    }

    /// [`centre_photo`] with a centre of `centre`² pixels rendered.
    pub(crate) fn centre_photo_of(
        params: &FabricParams,
        side: u32,
        centre: u32,
    ) -> (Photo, PreparedScene) {
        let scene = crate::photo::photo_scene(&fabric_model::Scene::default_cylinder(), side);
        let ps = scene.prepare().unwrap();
        (centre_photo_in(params, &ps, side, centre), ps)
    }

    /// A `side`² photo of `params` through `ps`, only its centre of `centre`² pixels
    /// rendered.
    pub(crate) fn centre_photo_in(
        params: &FabricParams,
        ps: &PreparedScene,
        side: u32,
        centre: u32,
    ) -> Photo {
        let c = centre.min(side);
        let window = crate::objective::crop_window(side, c);
        let st = RenderSettings {
            window,
            width: c,
            height: c,
            spp: 8,
            seed: 99,
            clamp: None,
        };
        let img = render(params, ps, &st, None).unwrap();
        let mut rgb = vec![[0.0f32; 3]; (side * side) as usize];
        for y in 0..c {
            for x in 0..c {
                let (px, py) = (window.x0 as u32 + x, window.y0 as u32 + y);
                rgb[(py * side + px) as usize] = img.rgb[(y * c + x) as usize].map(|v| v.min(1.0));
            }
        }
        Photo::from_linear(side, rgb)
    }

    #[test]
    fn drafts_are_read_from_renders_up_to_a_shift() {
        use fabric_model::pattern::same_up_to_shift;
        let mut rng = fabric_data::rng::Rng::new(2);
        let random = fabric_data::drafts::random_draft(&mut rng, 7);
        let herringbone = vec![
            vec![1, 1, 0, 0, 0, 0, 1, 1],
            vec![0, 1, 1, 0, 0, 1, 1, 0],
            vec![0, 0, 1, 1, 1, 1, 0, 0],
            vec![1, 0, 0, 1, 1, 0, 0, 1],
        ];
        let twill = fabric_model::BuiltinPattern::Twill.draft();
        for (draft, off) in [(random, 1.0), (herringbone, 1.012), (twill, 0.99)] {
            let mut p = FabricParams::example_twill();
            p.pattern = PatternSpec::Draft(draft.clone());
            p.warp.density = 75.0;
            p.weft.density = 62.0;
            let (photo, ps) = centre_photo(&p, 1536);
            // Read at densities off by `off`: the lattice refinement finds the photo's.
            let mut at = p.clone();
            at.warp.density *= off;
            at.weft.density /= off;
            // The fit's pattern is a built-in; the reader must not depend on it.
            at.pattern = PatternSpec::Builtin(fabric_model::BuiltinPattern::Satin);
            let r = read_draft(&photo, &ps, &at, 8, 1)
                .unwrap()
                .expect("a reading");
            assert!(r.is_read(), "{r:?}");
            assert!(
                same_up_to_shift(&r.draft, &draft),
                "read {:?}, truth {draft:?}",
                r.draft
            );
            let [w, f] = r.photo_densities();
            assert!(
                (w / 75.0 - 1.0).abs() < 0.004 && (f / 62.0 - 1.0).abs() < 0.004,
                "{w} {f}"
            );
        }
    }

    #[test]
    fn a_photo_without_yarns_reads_no_draft() {
        let p = FabricParams::example_twill();
        let scene = crate::photo::photo_scene(&fabric_model::Scene::default_cylinder(), 1536);
        let ps = scene.prepare().unwrap();
        let photo = Photo::from_linear(1536, vec![[0.3, 0.2, 0.1]; 1536 * 1536]);
        let r = read_draft(&photo, &ps, &p, 8, 1).unwrap();
        assert!(r.as_ref().is_none_or(|r| !r.is_read()), "{r:?}");
    }
}
