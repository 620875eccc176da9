//! Shading one fabric point: locate the top yarn, build its frame, evaluate the BRDF times
//! the cosine and the light's irradiance. Generic over [`Partials`] so that one code path
//! gives values (f32) and forward-mode derivatives (duals).
//!
//! Derivatives are taken with respect to a *local* set of 14 variables: both densities, the
//! nine parameters of the yarn seen at the point, w and Tρ. Only the seen yarn's parameters
//! affect a point, so this halves the dual width; [`local_to_global`] scatters into the
//! columns of [`crate::params::CONTINUOUS_NAMES`].

use crate::brdf::{diffuse_cosine, specular_lobe, Microflake};
use crate::error::ModelError;
use crate::noise::SegmentNoise;
use crate::param_table::{index_of, Quantity, System};
use crate::params::FabricParams;
use crate::pattern::{CellInfo, WeavePattern, YarnKind};
use crate::real::{Partials, V3};
use crate::yarn::{locate_visible, shading_frame};

/// Which yarn a local variable reads: a fixed system, or the yarn on top at the point.
#[derive(Clone, Copy)]
enum LocalSystem {
    Fixed(System),
    Top,
}

/// The local derivative variables, in order: both densities (they place every yarn), the
/// top yarn's own parameters, then the fabric-wide ones. Columns come from the parameter
/// table, so this list is the only place the local layout is written.
const LOCAL_VARIABLES: [(LocalSystem, Quantity); LOCAL_COUNT] = [
    (LocalSystem::Fixed(System::Warp), Quantity::Density),
    (LocalSystem::Fixed(System::Weft), Quantity::Density),
    (LocalSystem::Top, Quantity::Roughness),
    (LocalSystem::Top, Quantity::Diffuse(0)),
    (LocalSystem::Top, Quantity::Diffuse(1)),
    (LocalSystem::Top, Quantity::Diffuse(2)),
    (LocalSystem::Top, Quantity::Specular(0)),
    (LocalSystem::Top, Quantity::Specular(1)),
    (LocalSystem::Top, Quantity::Specular(2)),
    (LocalSystem::Top, Quantity::HeightfieldScale),
    (LocalSystem::Top, Quantity::MaxInclination),
    (LocalSystem::Top, Quantity::Width),
    (LocalSystem::Fixed(System::Fabric), Quantity::DiffuseBlend),
    (
        LocalSystem::Fixed(System::Fabric),
        Quantity::OpticalThickness,
    ),
];

/// Number of local derivative variables.
pub const LOCAL_COUNT: usize = 14;

/// The local variable `l` as a column of the global parameter vector, for each top yarn.
/// A table lookup: the renderer calls it for every sample, and the search through the
/// parameter table behind it cost a third of a Jacobian render (docs/results.md).
#[inline]
pub fn local_to_global(kind: YarnKind) -> [usize; LOCAL_COUNT] {
    LOCAL_TO_GLOBAL[kind.index()]
}

/// [`local_to_global`] for both top yarns, evaluated at compile time.
const LOCAL_TO_GLOBAL: [[usize; LOCAL_COUNT]; 2] = {
    let mut t = [[0; LOCAL_COUNT]; 2];
    t[YarnKind::Warp.index()] = columns_for(YarnKind::Warp);
    t[YarnKind::Weft.index()] = columns_for(YarnKind::Weft);
    t
};

const fn columns_for(kind: YarnKind) -> [usize; LOCAL_COUNT] {
    let mut g = [0; LOCAL_COUNT];
    let mut l = 0;
    while l < LOCAL_COUNT {
        let (sys, q) = LOCAL_VARIABLES[l];
        let sys = match sys {
            LocalSystem::Fixed(s) => s,
            LocalSystem::Top => System::of(kind),
        };
        g[l] = index_of(sys, q);
        l += 1;
    }
    g
}

/// The material as seen by a point whose top yarn is `kind`, lifted into `R`.
#[derive(Clone, Copy, Debug)]
pub struct ShadingMaterial<R> {
    pub warp_density: R,
    pub weft_density: R,
    pub roughness: R,
    pub diffuse: [R; 3],
    pub specular: [R; 3],
    pub heightfield_scale: R,
    pub max_inclination: R,
    pub width: R,
    pub diffuse_blend: R,
    pub optical_thickness: R,
}

impl<R: Partials> ShadingMaterial<R> {
    /// Lift the parameters with derivative seeds for a point whose top yarn is `kind`.
    pub fn lift(p: &FabricParams, kind: YarnKind) -> Self {
        let all = p.continuous();
        let columns = local_to_global(kind);
        let v: [R; LOCAL_COUNT] = std::array::from_fn(|l| R::variable(all[columns[l]], l));
        let [warp_density, weft_density, roughness, d0, d1, d2, s0, s1, s2, heightfield_scale, max_inclination, width, diffuse_blend, optical_thickness] =
            v;
        Self {
            warp_density,
            weft_density,
            roughness,
            diffuse: [d0, d1, d2],
            specular: [s0, s1, s2],
            heightfield_scale,
            max_inclination,
            width,
            diffuse_blend,
            optical_thickness,
        }
    }
}

/// A yarn system's colours as the shader reads them: the albedos of colour c ≥ 1 (colour 0
/// is the system's material), constants of the derivatives (the parameter vector holds
/// colour 0 only), and the colour of each yarn of one repeat of the colour order.
#[derive(Clone, Debug, Default)]
pub struct ShadingColours {
    pub extra: Vec<([f32; 3], [f32; 3])>,
    pub sequence: Vec<u16>,
}

impl ShadingColours {
    fn of(y: &crate::params::YarnParams) -> Self {
        let f = |v: [f64; 3]| v.map(|x| x as f32);
        Self {
            extra: y
                .colours
                .iter()
                .map(|c| (f(c.diffuse), f(c.specular)))
                .collect(),
            sequence: y.colour_sequence(),
        }
    }

    /// The colour of yarn number `yarn` (0: the system's own).
    #[inline]
    pub fn colour_of(&self, yarn: i64) -> u16 {
        crate::params::colour_in(&self.sequence, yarn)
    }
}

/// Everything shading needs that does not change per sample.
pub struct Shader<R> {
    pub pattern: WeavePattern,
    pub noise_level: u32,
    /// Indexed by [`YarnKind::index`].
    pub materials: [ShadingMaterial<R>; 2],
    /// Indexed by [`YarnKind::index`].
    pub colours: [ShadingColours; 2],
}

impl<R: Partials> Shader<R> {
    pub fn new(p: &FabricParams) -> Result<Self, ModelError> {
        Ok(Self {
            pattern: p.pattern.compile()?,
            noise_level: p.noise_level(),
            materials: [
                ShadingMaterial::lift(p, YarnKind::Warp),
                ShadingMaterial::lift(p, YarnKind::Weft),
            ],
            colours: [ShadingColours::of(&p.warp), ShadingColours::of(&p.weft)],
        })
    }

    /// The albedos (k_d, k_s) of colour `colour` of the `kind` yarns.
    #[inline]
    fn albedos(&self, kind: YarnKind, colour: u16) -> ([R; 3], [R; 3]) {
        match colour {
            0 => {
                let m = &self.materials[kind.index()];
                (m.diffuse, m.specular)
            }
            c => {
                let (d, s) = self.colours[kind.index()].extra[c as usize - 1];
                (d.map(|v| R::cst(v as f64)), s.map(|v| R::cst(v as f64)))
            }
        }
    }
}

/// One sample's top yarn and its two lobes before the albedos: each channel of the sample is
/// k_s·specular + k_d·diffuse of colour `colour` of the `kind` yarns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lobes<R> {
    pub kind: YarnKind,
    pub colour: u16,
    pub specular: R,
    pub diffuse: R,
}

/// Geometry of one shading point, in the fabric's local frame (s, t, macro normal = z).
#[derive(Clone, Copy, Debug)]
pub struct ShadingPoint {
    pub s_mm: f64,
    pub t_mm: f64,
    /// Unit direction toward the light.
    pub wi: [f64; 3],
    /// Unit direction toward the camera.
    pub wo: [f64; 3],
    /// Irradiance factor: intensity / d² times exposure and vignetting.
    pub irradiance: f64,
}

/// Remembers the noise of the segments a render has seen: neighbouring samples mostly share
/// a float, and neighbouring rows the same floats, while each segment's noise costs three
/// hashes and a logarithm. The last segment, then a direct-mapped table on the segment key.
/// The noise is a pure function of the segment, so what the cache holds never changes a
/// pixel: a render is the same whichever thread renders which rows.
pub struct NoiseCache {
    last: Option<(u64, SegmentNoise)>,
    slots: Box<[NoiseSlot]>,
}

/// One remembered segment: its key, the noise level it was hashed at, its noise.
#[derive(Clone, Copy)]
struct NoiseSlot {
    key: u64,
    level: u32,
    noise: SegmentNoise,
}

/// log2 of [`NoiseCache`]'s slots: 32 KiB of 32-byte slots, within a core's L2.
const NOISE_SLOT_BITS: u32 = 10;

impl Default for NoiseCache {
    fn default() -> Self {
        let empty = NoiseSlot {
            key: 0,
            level: u32::MAX,
            noise: SegmentNoise::NONE,
        };
        Self {
            last: None,
            slots: vec![empty; 1 << NOISE_SLOT_BITS].into_boxed_slice(),
        }
    }
}

impl NoiseCache {
    fn get(&mut self, cell: &CellInfo, q: u32) -> SegmentNoise {
        if q == 0 {
            return SegmentNoise::NONE;
        }
        let key = cell.segment_key();
        if let Some((k, n)) = self.last {
            if k == key {
                return n;
            }
        }
        // Fibonacci hashing: the key's high bits (kind, yarn) and low bits (float) mixed.
        let i = (key.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> (64 - NOISE_SLOT_BITS)) as usize;
        let slot = &mut self.slots[i];
        let n = if slot.key == key && slot.level == q {
            slot.noise
        } else {
            let n = SegmentNoise::of(cell, q);
            *slot = NoiseSlot {
                key,
                level: q,
                noise: n,
            };
            n
        };
        self.last = Some((key, n));
        n
    }
}

/// Outgoing radiance (linear RGB, before clamping) at one point, and the top yarn's kind
/// (which says how the local derivatives map to parameters).
pub fn shade<R: Partials>(
    sh: &Shader<R>,
    pt: &ShadingPoint,
    cache: &mut NoiseCache,
) -> (YarnKind, [R; 3]) {
    let l = lobes(sh, pt, cache);
    let (kd, ks) = sh.albedos(l.kind, l.colour);
    (
        l.kind,
        [0, 1, 2].map(|c| ks[c] * l.specular + kd[c] * l.diffuse),
    )
}

/// The yarn seen, its colour and its two lobes at one point, before the albedos: each
/// channel of [`shade`] is k_s·specular + k_d·diffuse of that yarn's colour. In a gap
/// between yarns both lobes are zero: nothing behind the fabric returns the light
/// (docs/model.md).
pub fn lobes<R: Partials>(sh: &Shader<R>, pt: &ShadingPoint, cache: &mut NoiseCache) -> Lobes<R> {
    let m0 = &sh.materials[0];
    let widths = [sh.materials[0].width, sh.materials[1].width];
    let Some(yp) = locate_visible(
        &sh.pattern,
        pt.s_mm,
        pt.t_mm,
        m0.warp_density,
        m0.weft_density,
        widths,
    ) else {
        return Lobes {
            kind: YarnKind::Warp,
            colour: 0,
            specular: R::zero(),
            diffuse: R::zero(),
        };
    };
    let kind = yp.cell.top;
    let m = &sh.materials[kind.index()];
    let noise = cache.get(&yp.cell, sh.noise_level);
    let frame = shading_frame(
        &yp,
        m.heightfield_scale,
        m.max_inclination,
        &noise,
        sh.noise_level,
    );
    let wi = V3::<R>::from_f64(pt.wi);
    let wo = V3::<R>::from_f64(pt.wo);
    let z = V3::<R>::from_f64([0.0, 0.0, 1.0]);
    let ci = pt.wi[2];
    let spec = specular_lobe(
        wi,
        wo,
        z,
        frame.tangent,
        Microflake {
            alpha: m.roughness,
            optical_thickness: m.optical_thickness,
        },
    )
    .scale(noise.specular_scale * ci * pt.irradiance);
    let diff = diffuse_cosine(wi, z, frame.normal, m.diffuse_blend).scale(pt.irradiance);
    Lobes {
        kind,
        colour: sh.colours[kind.index()].colour_of(yp.cell.yarn),
        specular: spec,
        diffuse: diff,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whatever the cache holds (the last segment, a slot, a slot another key or level
    /// took), it answers what the hash gives.
    #[test]
    fn the_noise_cache_answers_the_hash() {
        let mut cache = NoiseCache::default();
        let cells: Vec<CellInfo> = (0..20_000i64)
            .map(|i| CellInfo {
                top: if i % 3 == 0 {
                    YarnKind::Weft
                } else {
                    YarnKind::Warp
                },
                yarn: (i * 7919) % 1500 - 700,
                float_start: (i * 104_729) % 4001 - 2000,
                float_len: 3,
            })
            .collect();
        for round in 0..3 {
            for (i, c) in cells.iter().enumerate() {
                let q = [7, 7, 3][round] + (i % 2) as u32;
                assert_eq!(
                    cache.get(c, q),
                    SegmentNoise::of(c, q),
                    "cell {i}, round {round}"
                );
                assert_eq!(cache.get(c, q), SegmentNoise::of(c, q));
            }
        }
        assert_eq!(cache.get(&cells[0], 0), SegmentNoise::NONE);
    }
}
