//! Accuracy a user can see: two parameter sets rendered in a scene no fit ever sees (a flat
//! sample, the camera 45° off the normal, the light to the side: `assets/scenes/novel-view.json`)
//! and compared as linear images averaged over 8×8 pixels, a viewing distance at which the
//! yarns blend. Degenerate parameters can differ a lot and look the same in the capture; what
//! a user sees is the fabric elsewhere (docs/fit.md, "The truth as a check").
//!
//! Measured: the same fabric with another render seed differs by about 1 % relative RMS,
//! different fabrics of the same pattern by 50–95 %.

use crate::error::Result;
use crate::metrics::spectrum_correlation;
use crate::photo::luminance;
use fabric_model::{render, FabricParams, RenderSettings, Scene};
use serde::Serialize;

/// Pixels averaged along each axis before the comparison.
pub const BLOCK: usize = 8;
/// Samples per pixel of each render: the 8×8 average then holds 256 samples.
const SPP: u32 = 4;

/// The novel view's scene (bundled with the tool).
pub fn novel_scene() -> Scene {
    Scene::from_json_str(include_str!("../../../assets/scenes/novel-view.json"))
        .expect("bundled scene is valid")
}

#[derive(Clone, Copy, Debug, Serialize)]
pub struct NovelViewError {
    /// ‖a − b‖ / ‖b‖ over the 8×8-averaged linear RGB pixels that see fabric, b the reference.
    pub relative_rms: f64,
    /// Correlation of the log band energies of the two full-resolution centre crops
    /// (luminance): 1 for the same texture.
    pub spectrum_correlation: f64,
}

/// `answer` against `reference` in the novel view. Both are rendered with the same samples,
/// so equal parameters give exactly 0.
pub fn novel_view_error(
    answer: &FabricParams,
    reference: &FabricParams,
    seed: u64,
) -> Result<NovelViewError> {
    let ps = novel_scene().prepare()?;
    let st = RenderSettings::full(&ps, SPP, seed);
    let a = render(answer, &ps, &st, None)?;
    let b = render(reference, &ps, &st, None)?;
    Ok(image_difference(&a, &b))
}

/// `a` against the reference `b`, two linear renders of one view (coverage in [0, 1]): the
/// relative RMS over the 8×8 blocks both cover fully, and the spectrum correlation of the
/// centre crops. The novel view's measure, also what `fabricfit compare` prints.
///
/// # Panics
/// When the two images differ in size.
pub fn image_difference(a: &fabric_model::Image, b: &fabric_model::Image) -> NovelViewError {
    assert_eq!(
        (a.width, a.height),
        (b.width, b.height),
        "images differ in size"
    );
    let (w, h) = (a.width as usize, a.height as usize);
    let (bw, bh) = (w / BLOCK, h / BLOCK);
    let (mut diff, mut norm) = (0.0, 0.0);
    for by in 0..bh {
        for bx in 0..bw {
            let mut sa = [0.0f64; 3];
            let mut sb = [0.0f64; 3];
            let mut covered = true;
            for y in by * BLOCK..(by + 1) * BLOCK {
                for x in bx * BLOCK..(bx + 1) * BLOCK {
                    let i = y * w + x;
                    // Renders with other samplers reach full coverage to within rounding.
                    covered &= a.coverage[i] >= 0.999 && b.coverage[i] >= 0.999;
                    for c in 0..3 {
                        sa[c] += a.rgb[i][c] as f64;
                        sb[c] += b.rgb[i][c] as f64;
                    }
                }
            }
            if !covered {
                continue;
            }
            for c in 0..3 {
                diff += (sa[c] - sb[c]).powi(2);
                norm += sb[c].powi(2);
            }
        }
    }
    let relative_rms = if norm > 0.0 {
        (diff / norm).sqrt()
    } else {
        f64::NAN
    };
    let n = 256.min(w).min(h);
    let (x0, y0) = ((w - n) / 2, (h - n) / 2);
    let crop = |img: &fabric_model::Image| -> Vec<f64> {
        (y0..y0 + n)
            .flat_map(|y| (x0..x0 + n).map(move |x| (x, y)))
            .map(|(x, y)| luminance(img.rgb[y * w + x]) as f64)
            .collect()
    };
    NovelViewError {
        relative_rms,
        spectrum_correlation: spectrum_correlation(&crop(a), &crop(b), n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_fabric_is_zero_and_another_fabric_is_far() {
        let p = FabricParams::example_twill();
        let same = novel_view_error(&p, &p, 3).unwrap();
        assert_eq!(same.relative_rms, 0.0);
        assert!(same.spectrum_correlation > 0.999);
        let ps = novel_scene().prepare().unwrap();
        assert!(ps.width() % BLOCK as u32 == 0);
        // Another fabric of the same pattern: darker warp, rougher.
        let mut q = p.clone();
        q.warp.diffuse = q.warp.diffuse.map(|v| v * 0.5);
        q.warp.roughness *= 2.0;
        let far = novel_view_error(&q, &p, 3).unwrap();
        assert!(far.relative_rms > 0.1, "{far:?}");
    }
}
