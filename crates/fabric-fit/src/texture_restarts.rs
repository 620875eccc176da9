//! Restarts where the answer misses the photo's texture.
//!
//! On the held-out photos of `scripts/eval-fit.sh` the fits that ended in a wrong basin
//! were the ones whose texture term stayed far above the truth's (3–34×; the low-frequency
//! terms were alike), while every fit that found the fabric ended with a texture term under
//! [`TEXTURE_GATE`]. Three mechanisms left them there, and Gauss–Newton leaves none:
//! - the densities a few per cent off (a satin's warp 3.6 % low; a weft 2 % high): the
//!   texture term's minimum in density is narrow, and from outside it the gradient points
//!   anywhere;
//! - the yarn geometry in another basin: roughness α, relief β and the specular albedo
//!   trade against each other (Jin et al. 2022, §7; docs/fit.md "Known limits"), so from
//!   FabricNet's α = 0.3 the fit does not reach a yarn of α = 0.02, and a relief off by 0.5
//!   is a basin of its own once the albedos have adapted to it;
//! - the noise level Q off (5 of 40 held-out photos, each a `search` failure with a loss
//!   1.7–13× the truth's): relief and specular albedo adapt to the Q the refinement starts
//!   at, so no other level judges better at the answer's parameters, and the tail's search
//!   over Q at fixed parameters keeps it.
//!
//! So above the gate the fit also scans the densities (`fit::density_scan`), tries the
//! answer with each yarn's (α, β), or both yarns', moved to every point of a coarse grid,
//! the albedos solved at each point's geometry (`albedo.rs`), gives every other noise level
//! a short run of its own (`fit::noise_level_points`), and continues the best
//! (`fit::texture_restarts`). The gate is relative: the answer's texture term against its
//! floor, the term the answer leaves against a render of itself
//! (`Objective::texture_floor`; [`TEXTURE_FLOOR_FACTOR`]), since what render noise alone
//! leaves varies a hundredfold between fabrics. Below the gate nothing is tried: a fit
//! that matches the texture is left as it is, and costs no more.

use fabric_model::param_table::{index_of, Quantity, System, CONTINUOUS};
use fabric_model::FabricParams;

/// A texture term (`Terms::texture`) that render noise alone leaves on few fabrics: the
/// truth's own on the first 20 held-out photos was 0.4–4.7 · 10⁻⁴, the `agree` fits'
/// 0.8–5.4 · 10⁻⁴, the `search` failures' 2.6 · 10⁻⁴ – 0.06 (docs/results.md). It was the
/// restarts' gate until the floor-relative one ([`TEXTURE_FLOOR_FACTOR`]); ten times it is
/// the noise level's ([`NOISE_LEVEL_GATE`]).
pub const TEXTURE_GATE: f64 = 4.5e-4;

/// The restarts run where the answer's texture term is above this many times its floor
/// (`Objective::texture_floor`: the term the answer leaves against a render of itself).
/// On the 40 held-out photos the truths' own texture terms were 0.4–3.1× the floor at
/// the fit's answer on 36 (12–100× on photos 20, 31, 32 and 37, where something other
/// than render noise leaves the truth's texture off, not found); the `agree` fits'
/// 0.6–3.2× but for photo 5 (5.0×) and two the restarts mended (7.9×, 10.8×); the
/// `search` failures' 2.1–79×. The factor was read off those 40; on 20 photos it was not
/// chosen on it was neutral against the fixed gate. Against the fixed
/// [`TEXTURE_GATE`] it opens on two `search` failures whose term was small in itself
/// (photos 18, 22: 7.3× and 5.2× their floors) and stays shut on six fits whose term was
/// large but at their floor, among them photo 24, which the restarts had turned from
/// `agree` to `search` (docs/results.md, "The restarts' gate against the answer's floor").
pub const TEXTURE_FLOOR_FACTOR: f64 = 5.0;

/// The texture term above which every other noise level also gets a short run
/// (`fit::noise_level_points`): ten times [`TEXTURE_GATE`]. A wrong Q is another noise
/// realisation and amplitude, which leaves the texture far off: on the 40 held-out photos
/// the five fits with a wrong Q that the restarts reached ended at 0.0084–0.023 (40–100× the
/// truth's), the fits with the right Q and a density or geometry a little off at
/// 0.0005–0.0052 (docs/results.md, "The noise level restarted").
pub const NOISE_LEVEL_GATE: f64 = 10.0 * TEXTURE_GATE;

/// Roughness α of the grid (√α about evenly over Table 2's √α range, 0.1–1). A 4 × 3 grid
/// (α 0.02, 0.12, 0.36, 0.72; β 0.35, 1, 1.65) found the same basins on held-out photos 2,
/// 4 and 12 and slightly deeper ones on 3 and 13, for 1.96 s of basis images against
/// 0.85 s (docs/results.md, "Restarts where the texture is missed").
pub const ROUGHNESS_GRID: [f64; 3] = [0.02, 0.15, 0.5];

/// Relief β of the grid (over Table 2's 0.1–2).
pub const RELIEF_GRID: [f64; 2] = [0.5, 1.5];

/// Which yarns a variant moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Yarns {
    Both,
    Warp,
    Weft,
}

impl Yarns {
    pub const ALL: [Yarns; 3] = [Yarns::Both, Yarns::Warp, Yarns::Weft];

    fn systems(self) -> &'static [System] {
        match self {
            Yarns::Both => &[System::Warp, System::Weft],
            Yarns::Warp => &[System::Warp],
            Yarns::Weft => &[System::Weft],
        }
    }

    fn name(self) -> &'static str {
        match self {
            Yarns::Both => "both yarns",
            Yarns::Warp => "warp",
            Yarns::Weft => "weft",
        }
    }
}

/// Every grid variant of `p` (named for the report), held parameters (their `CONTINUOUS`
/// indices) kept, `p` itself and repeats left out.
pub fn variants(p: &FabricParams, held: &[usize]) -> Vec<(String, FabricParams)> {
    grid_variants(p, held, &ROUGHNESS_GRID, &RELIEF_GRID)
}

/// As [`variants`], over the grid `alphas` × `betas`.
pub fn grid_variants(
    p: &FabricParams,
    held: &[usize],
    alphas: &[f64],
    betas: &[f64],
) -> Vec<(String, FabricParams)> {
    let mut out: Vec<(String, FabricParams)> = Vec::new();
    for yarns in Yarns::ALL {
        for &alpha in alphas {
            for &beta in betas {
                let mut q = p.clone();
                for &s in yarns.systems() {
                    for (quantity, v) in [
                        (Quantity::Roughness, alpha),
                        (Quantity::HeightfieldScale, beta),
                    ] {
                        let i = index_of(s, quantity);
                        if !held.contains(&i) {
                            CONTINUOUS[i].set(&mut q, v);
                        }
                    }
                }
                if q != *p && !out.iter().any(|(_, o)| *o == q) {
                    out.push((format!("{}: α {alpha}, β {beta}", yarns.name()), q));
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_grid_point_for_each_choice_of_yarns() {
        let p = FabricParams::example_twill();
        let v = variants(&p, &[]);
        assert_eq!(v.len(), 3 * ROUGHNESS_GRID.len() * RELIEF_GRID.len());
        let (name, q) = &v[0];
        assert!(name.starts_with("both yarns"));
        assert_eq!(q.warp.roughness, ROUGHNESS_GRID[0]);
        assert_eq!(q.weft.heightfield_scale, RELIEF_GRID[0]);
        // A weft variant leaves the warp alone.
        let (_, w) = v.iter().find(|(n, _)| n.starts_with("weft")).unwrap();
        assert_eq!(w.warp.roughness, p.warp.roughness);
        assert_eq!(w.warp.heightfield_scale, p.warp.heightfield_scale);
    }

    #[test]
    fn a_held_parameter_stays_and_repeats_are_dropped() {
        let p = FabricParams::example_twill();
        let held: Vec<usize> = [System::Warp, System::Weft]
            .iter()
            .map(|&s| index_of(s, Quantity::Roughness))
            .collect();
        let v = variants(&p, &held);
        assert!(v
            .iter()
            .all(|(_, q)| q.warp.roughness == p.warp.roughness
                && q.weft.roughness == p.weft.roughness));
        // Only β moves: one variant per relief value and choice of yarns.
        assert_eq!(v.len(), 3 * RELIEF_GRID.len());
    }
}
