//! The fabric baked into textures that another renderer can read (docs/export.md).
//!
//! The model splits into what repeats with the weave and what does not:
//! - the **pattern tile**: one weave repeat (`warps × wefts` cells) at `T` texels per cell,
//!   holding the unscaled bent-yarn frame of the top yarn (normal and tangent, in the fabric's
//!   local frame: s, t, macro normal) and which yarn is on top;
//! - the **cell maps**: one texel per yarn cell over the whole fabric, holding the top yarn's
//!   diffuse colour (its colour in the colour order), its specular colour times the float's specular noise U_s (Eq. 5), its
//!   roughness and the float's heightfield factor k = β·U_n (Eqs. 6–7).
//!
//! A renderer looks both up with nearest filtering (filtering would blend warp and weft) at
//! the point's cell coordinates (u, v) = (s·ρ_warp, t·ρ_weft)/25.4, applies the heightfield
//! scaling and evaluates the BRDF: [`BakedFabric::eval`] is that evaluation in Rust, the
//! reference for the Mitsuba plugin and what the tests compare with the model.

use crate::error::{ExportError, Result};
use fabric_model::brdf::{diffuse_cosine, specular_lobe, Microflake, MIN_COSINE};
use fabric_model::noise::SegmentNoise;
use fabric_model::params::colour_in;
use fabric_model::real::V3;
use fabric_model::yarn::{bent_yarn_frame, locate, scale_heightfield, YarnFrame, MM_PER_INCH};
use fabric_model::{FabricParams, WeavePattern, YarnKind};

/// Largest cell map side: 4096² cells (200 MB of f32 RGB over three maps).
pub const MAX_CELLS_PER_SIDE: usize = 4096;

/// A float RGB texture, row-major, row 0 first (the image's top).
#[derive(Clone, Debug, PartialEq)]
pub struct Map {
    pub width: usize,
    pub height: usize,
    pub texels: Vec<[f32; 3]>,
}

impl Map {
    fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            texels: vec![[0.0; 3]; width * height],
        }
    }

    #[inline]
    pub fn at(&self, col: usize, row: usize) -> [f32; 3] {
        self.texels[row * self.width + col]
    }
}

/// One weave repeat at `texels_per_cell` texels per cell: columns run along s (warp index),
/// rows along t (weft index).
#[derive(Clone, Debug)]
pub struct PatternTile {
    pub warps: usize,
    pub wefts: usize,
    pub texels_per_cell: usize,
    /// Unscaled yarn normal (Eq. 6's n before the heightfield scaling), fabric frame.
    pub normal: Map,
    /// Unscaled yarn tangent, fabric frame.
    pub tangent: Map,
    /// The top yarn per texel.
    pub top: Vec<YarnKind>,
}

impl PatternTile {
    fn bake(params: &FabricParams, pattern: &WeavePattern, texels_per_cell: usize) -> Self {
        let (warps, wefts, n) = (pattern.warps(), pattern.wefts(), texels_per_cell);
        let (w, h) = (warps * n, wefts * n);
        let mut normal = Map::new(w, h);
        let mut tangent = Map::new(w, h);
        let mut top = vec![YarnKind::Warp; w * h];
        for row in 0..h {
            for col in 0..w {
                // At a pitch of 1 mm (25.4 yarns/inch) millimetres are cell coordinates.
                let s = (col as f64 + 0.5) / n as f64;
                let t = (row as f64 + 0.5) / n as f64;
                let yp = locate::<f64>(pattern, s, t, MM_PER_INCH, MM_PER_INCH);
                let kind = yp.cell.top;
                let f = bent_yarn_frame(&yp, params.yarn(kind).max_inclination);
                let i = row * w + col;
                normal.texels[i] = to_f32(f.normal.to_f64());
                tangent.texels[i] = to_f32(f.tangent.to_f64());
                top[i] = kind;
            }
        }
        Self {
            warps,
            wefts,
            texels_per_cell,
            normal,
            tangent,
            top,
        }
    }

    /// The texel holding cell coordinates (u, v).
    #[inline]
    pub fn texel(&self, u: f64, v: f64) -> (usize, usize) {
        let n = self.texels_per_cell;
        let wrap = |x: f64, cells: usize| {
            let c = x.floor();
            let frac = ((x - c) * n as f64).floor().clamp(0.0, (n - 1) as f64) as usize;
            (c as i64).rem_euclid(cells as i64) as usize * n + frac
        };
        (wrap(u, self.warps), wrap(v, self.wefts))
    }
}

/// The cells `[j0, j0 + width) × [k0, k0 + height)` (warp index j along s, weft index k along t).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CellRange {
    pub j0: i64,
    pub k0: i64,
    pub width: usize,
    pub height: usize,
}

impl CellRange {
    /// The cells covering cell coordinates `[u0, u1] × [v0, v1]`, with one cell of margin.
    pub fn covering(u: [f64; 2], v: [f64; 2]) -> Result<Self> {
        let side = |a: f64, b: f64| -> Result<(i64, usize)> {
            if !(a.is_finite() && b.is_finite()) {
                return Err(ExportError::Options(
                    "the surface's texture coordinates are not finite".into(),
                ));
            }
            let lo = a.floor() as i64 - 1;
            let n = (b.ceil() as i64 + 1 - lo + 1) as usize;
            if n > MAX_CELLS_PER_SIDE {
                return Err(ExportError::TooManyCells {
                    cells: n,
                    max: MAX_CELLS_PER_SIDE,
                });
            }
            Ok((lo, n))
        };
        let (j0, width) = side(u[0], u[1])?;
        let (k0, height) = side(v[0], v[1])?;
        Ok(Self {
            j0,
            k0,
            width,
            height,
        })
    }

    /// The texel of cell coordinates (u, v), clamped to the range.
    #[inline]
    pub fn texel(&self, u: f64, v: f64) -> (usize, usize) {
        let c = |x: f64, lo: i64, n: usize| (x.floor() as i64 - lo).clamp(0, n as i64 - 1) as usize;
        (c(u, self.j0, self.width), c(v, self.k0, self.height))
    }
}

/// Per-cell values of the top yarn's float.
#[derive(Clone, Debug)]
pub struct CellMaps {
    pub range: CellRange,
    /// k_d of the top yarn.
    pub diffuse: Map,
    /// k_s of the top yarn times the float's U_s.
    pub specular: Map,
    /// (α, k = β·U_n, top yarn: 0 warp, 1 weft).
    pub yarn: Map,
}

impl CellMaps {
    fn bake(params: &FabricParams, pattern: &WeavePattern, range: CellRange) -> Self {
        let q = params.noise_level();
        let (w, h) = (range.width, range.height);
        let mut diffuse = Map::new(w, h);
        let mut specular = Map::new(w, h);
        let mut yarn = Map::new(w, h);
        let orders = [params.warp.colour_sequence(), params.weft.colour_sequence()];
        for row in 0..h {
            for col in 0..w {
                let cell = pattern.cell(range.j0 + col as i64, range.k0 + row as i64);
                let y = params.yarn(cell.top);
                let (kd, ks) = y.colour(colour_in(&orders[cell.top.index()], cell.yarn) as usize);
                let noise = SegmentNoise::of(&cell, q);
                let k = noise.heightfield_factor(y.heightfield_scale, q);
                let i = row * w + col;
                diffuse.texels[i] = to_f32(kd);
                specular.texels[i] = to_f32(ks.map(|c| c * noise.specular_scale));
                yarn.texels[i] = to_f32([y.roughness, k, cell.top.index() as f64]);
            }
        }
        Self {
            range,
            diffuse,
            specular,
            yarn,
        }
    }
}

/// Everything a renderer needs to shade the fabric: the two texture sets and the constants.
#[derive(Clone, Debug)]
pub struct BakedFabric {
    pub tile: PatternTile,
    pub cells: CellMaps,
    pub warp_density: f64,
    pub weft_density: f64,
    pub diffuse_blend: f64,
    pub optical_thickness: f64,
}

impl BakedFabric {
    /// Bake `params` over the cells `range` at `texels_per_cell` texels per cell in the tile.
    pub fn bake(params: &FabricParams, range: CellRange, texels_per_cell: usize) -> Result<Self> {
        params
            .validate()
            .map_err(fabric_model::ModelError::Params)?;
        if !(1..=256).contains(&texels_per_cell) {
            return Err(ExportError::Options(format!(
                "{texels_per_cell} texels per cell is out of range [1, 256]"
            )));
        }
        let pattern = params.pattern.compile()?;
        Ok(Self {
            tile: PatternTile::bake(params, &pattern, texels_per_cell),
            cells: CellMaps::bake(params, &pattern, range),
            warp_density: params.warp.density,
            weft_density: params.weft.density,
            diffuse_blend: params.diffuse_blend,
            optical_thickness: params.optical_thickness,
        })
    }

    /// Cell coordinates of fabric coordinates (mm): the texture coordinates the meshes carry.
    pub fn cell_coordinates(
        warp_density: f64,
        weft_density: f64,
        s_mm: f64,
        t_mm: f64,
    ) -> [f64; 2] {
        [
            s_mm * warp_density / MM_PER_INCH,
            t_mm * weft_density / MM_PER_INCH,
        ]
    }

    /// The shading frame at cell coordinates (u, v): the tile's frame scaled by the cell's k.
    pub fn frame(&self, u: f64, v: f64) -> YarnFrame<f64> {
        let (tc, tr) = self.tile.texel(u, v);
        let (cc, cr) = self.cells.range.texel(u, v);
        let f = YarnFrame {
            normal: V3::from_f64(to_f64(self.tile.normal.at(tc, tr))),
            tangent: V3::from_f64(to_f64(self.tile.tangent.at(tc, tr))),
        };
        scale_heightfield(&f, self.cells.yarn.at(cc, cr)[1] as f64)
    }

    /// f_r·cos θ_i at cell coordinates (u, v), `wi` toward the light and `wo` toward the
    /// camera in the fabric's local frame (unit vectors): what the Mitsuba plugin's `eval`
    /// returns, and what the renderer's `shade` gives per unit irradiance.
    pub fn eval(&self, u: f64, v: f64, wi: [f64; 3], wo: [f64; 3]) -> [f64; 3] {
        if wi[2] < MIN_COSINE || wo[2] < MIN_COSINE {
            return [0.0; 3];
        }
        let frame = self.frame(u, v);
        let (cc, cr) = self.cells.range.texel(u, v);
        let [alpha, _, _] = to_f64(self.cells.yarn.at(cc, cr));
        let kd = to_f64(self.cells.diffuse.at(cc, cr));
        let ks = to_f64(self.cells.specular.at(cc, cr));
        let z = V3::from_f64([0.0, 0.0, 1.0]);
        let (wi3, wo3) = (V3::from_f64(wi), V3::from_f64(wo));
        let lobe = Microflake {
            alpha,
            optical_thickness: self.optical_thickness,
        };
        let spec = specular_lobe(wi3, wo3, z, frame.tangent, lobe) * wi[2];
        let diff = diffuse_cosine(wi3, z, frame.normal, self.diffuse_blend);
        [0, 1, 2].map(|c| ks[c] * spec + kd[c] * diff)
    }
}

fn to_f32(v: [f64; 3]) -> [f32; 3] {
    v.map(|x| x as f32)
}

fn to_f64(v: [f32; 3]) -> [f64; 3] {
    v.map(|x| x as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fabric_model::shading::{shade, NoiseCache, Shader, ShadingPoint};

    fn direction(x: f64, y: f64, z: f64) -> [f64; 3] {
        let l = (x * x + y * y + z * z).sqrt();
        [x / l, y / l, z / l]
    }

    /// A small deterministic generator for sample points.
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn example(pattern: &str, q: i64) -> FabricParams {
        let mut p = FabricParams::from_json_str(&format!(
            r#"{{"schema_version": 1, "pattern": "{pattern}",
            "warp": {{"density": 96.0, "roughness": 0.3, "diffuse": [0.5, 0.2, 0.1],
                      "specular": [0.6, 0.6, 0.5], "heightfield_scale": 0.8, "max_inclination": 30.0}},
            "weft": {{"density": 71.0, "roughness": 0.12, "diffuse": [0.1, 0.3, 0.6],
                      "specular": [0.3, 0.4, 0.5], "heightfield_scale": 1.4, "max_inclination": 22.0}},
            "diffuse_blend": 0.6, "noise_level": {q}, "optical_thickness": 1.5}}"#
        ))
        .unwrap();
        p.noise_level = q;
        p
    }

    /// `p` as a check: warp and weft each 3 yarns of their own colour, then 2 of a light one.
    fn checked(mut p: FabricParams) -> FabricParams {
        use fabric_model::params::YarnColour;
        for y in [&mut p.warp, &mut p.weft] {
            y.set_colour_order(
                vec![YarnColour {
                    diffuse: [0.9, 0.85, 0.8],
                    specular: [0.2, 0.25, 0.3],
                }],
                &[(0, 3), (1, 2)],
            );
        }
        p.validate().unwrap();
        p
    }

    /// The model's radiance per unit irradiance at (s, t) mm.
    fn model(p: &FabricParams, s: f64, t: f64, wi: [f64; 3], wo: [f64; 3]) -> [f64; 3] {
        let sh = Shader::<f64>::new(p).unwrap();
        let pt = ShadingPoint {
            s_mm: s,
            t_mm: t,
            wi,
            wo,
            irradiance: 1.0,
        };
        shade(&sh, &pt, &mut NoiseCache::default()).1
    }

    fn close(a: [f64; 3], b: [f64; 3], rel: f64) -> bool {
        (0..3).all(|c| (a[c] - b[c]).abs() <= rel * b[c].abs().max(1e-3))
    }

    /// At texel centres the baked fabric is the model, to f32 rounding, noise included.
    #[test]
    fn texel_centres_match_the_model() {
        for pattern in ["plain", "twill", "satin-90"] {
            for q in [0, 7] {
                let p = match q {
                    0 => example(pattern, q),
                    _ => checked(example(pattern, q)),
                };
                let range = CellRange::covering([-40.0, 40.0], [-30.0, 30.0]).unwrap();
                let n = 16;
                let baked = BakedFabric::bake(&p, range, n).unwrap();
                let mut rng = Lcg(3);
                for _ in 0..400 {
                    // A texel centre, in cell coordinates, then in mm.
                    let u =
                        ((rng.next() * 70.0 - 35.0) * n as f64).floor() / n as f64 + 0.5 / n as f64;
                    let v =
                        ((rng.next() * 50.0 - 25.0) * n as f64).floor() / n as f64 + 0.5 / n as f64;
                    let s = u * MM_PER_INCH / p.warp.density;
                    let t = v * MM_PER_INCH / p.weft.density;
                    let wi = direction(rng.next() - 0.5, rng.next() - 0.5, rng.next() + 0.1);
                    let wo = direction(rng.next() - 0.5, rng.next() - 0.5, rng.next() + 0.1);
                    let a = baked.eval(u, v, wi, wo);
                    let b = model(&p, s, t, wi, wo);
                    assert!(
                        close(a, b, 2e-4),
                        "{pattern} Q{q} at ({u}, {v}): {a:?} vs {b:?}"
                    );
                }
            }
        }
    }

    /// Anywhere, the nearest texel's frame is close: the mean over many random points
    /// differs from the model's by well under a percent at 32 texels per cell.
    #[test]
    fn random_points_average_to_the_model() {
        let p = example("twill", 5);
        let baked = BakedFabric::bake(
            &p,
            CellRange::covering([-60.0, 60.0], [-60.0, 60.0]).unwrap(),
            32,
        )
        .unwrap();
        let mut rng = Lcg(11);
        let (mut sa, mut sb) = ([0.0; 3], [0.0; 3]);
        let wi = direction(0.1, 0.05, 1.0);
        let wo = direction(-0.05, 0.02, 1.0);
        for _ in 0..20000 {
            let (u, v) = (rng.next() * 100.0 - 50.0, rng.next() * 100.0 - 50.0);
            let a = baked.eval(u, v, wi, wo);
            let b = model(
                &p,
                u * MM_PER_INCH / p.warp.density,
                v * MM_PER_INCH / p.weft.density,
                wi,
                wo,
            );
            for c in 0..3 {
                sa[c] += a[c];
                sb[c] += b[c];
            }
        }
        assert!(close(sa, sb, 0.005), "{sa:?} vs {sb:?}");
    }

    #[test]
    fn cell_ranges_cover_with_a_margin_and_refuse_huge_ones() {
        let r = CellRange::covering([-1.5, 2.2], [0.0, 0.5]).unwrap();
        assert_eq!((r.j0, r.k0), (-3, -1));
        assert!(r.texel(-1.5, 0.0) == (1, 1));
        assert!(r.j0 + r.width as i64 > 3 && r.k0 + r.height as i64 > 1);
        assert!(matches!(
            CellRange::covering([0.0, 1e5], [0.0, 1.0]),
            Err(ExportError::TooManyCells { .. })
        ));
        assert!(CellRange::covering([f64::NAN, 1.0], [0.0, 1.0]).is_err());
    }

    #[test]
    fn tile_wraps_negative_coordinates() {
        let p = example("twill", 0);
        let baked =
            BakedFabric::bake(&p, CellRange::covering([0.0, 1.0], [0.0, 1.0]).unwrap(), 8).unwrap();
        let t = &baked.tile;
        assert_eq!(t.texel(-0.01, -0.01), (4 * 8 - 1, 4 * 8 - 1));
        assert_eq!(t.texel(4.0, 8.0), (0, 0));
        assert_eq!(t.texel(1.5, 2.99), (12, 23));
    }
}
