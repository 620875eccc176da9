//! The texture crop lined up with the photo's pixels: the sub-pixel offset between the
//! model's render of the crop and the photo's, by normalised cross-correlation.
//!
//! The texture term's band energies ([`crate::texture`]) are phase-free only for textures
//! with many periods in the window and nothing at the pixel scale: where the photo's pixels
//! alias a glint or a coarse repeat leaks through the window, a camera off by a fifth of a
//! pixel sideways changes the truth's texture term by 2–6× (held-out photo 0: 0.00015 at the
//! true camera, 0.00091 at the registered one, where the answer's was 0.00016;
//! docs/results.md, "the crop lined up"). The silhouette registration is good to a few
//! tenths of a pixel at best, so the fit moves the model's crop window instead, to where its
//! render at the current answer correlates best with the photo's crop. The procedural noise
//! is anchored to the fabric, so at the right parameters the two agree pixel for pixel.
//!
//! The offset is found on a render of the window grown by [`ALIGN_RANGE_PX`] on each side
//! (every whole-pixel shift at once), then refined by renders at quarter-pixel steps around
//! the best, with a parabola through each axis's three correlations.

use crate::error::Result;
use fabric_model::render::{RenderSettings, Window};
use fabric_model::{render, FabricParams, PreparedScene};

/// The largest offset looked at, pixels per axis: the registration's error on the held-out
/// renders is below a pixel sideways (0.04 mm at the scene's 100 mm is about a pixel at 3072²).
pub const ALIGN_RANGE_PX: i32 = 3;

/// The crop moves only where the correlation at the best offset is at least this: below
/// it the render does not resemble the photo pixel for pixel (a wrong lattice, or a real
/// fabric whose yarns lie elsewhere) and no offset means anything.
pub const MIN_ALIGN_CORRELATION: f64 = 0.5;

/// The crop moves only by at least this much (pixels): less changes the texture term by
/// less than the refinement after it can use.
pub const MIN_OFFSET_PX: f64 = 0.05;

/// The offset found: where the model's crop window goes, and how well it lines up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropOffset {
    /// Pixels to add to the window's x0 and y0.
    pub offset: [f64; 2],
    /// Normalised cross-correlation at the offset, and at none.
    pub correlation: f64,
    pub correlation_at_zero: f64,
}

impl CropOffset {
    /// Whether the crop should move: it lines up better there, by at least
    /// [`MIN_OFFSET_PX`].
    pub fn worth_moving(&self) -> bool {
        self.correlation > self.correlation_at_zero
            && self.offset[0].hypot(self.offset[1]) >= MIN_OFFSET_PX
    }
}

/// The photo's crop (row-major, `side`², linear RGB) against renders of `p` over `window`
/// moved by an offset: the offset of best correlation, or `None` where no offset reaches
/// [`MIN_ALIGN_CORRELATION`].
pub fn crop_offset(
    p: &FabricParams,
    scene: &PreparedScene,
    st: &RenderSettings,
    photo: &[[f64; 3]],
) -> Result<Option<CropOffset>> {
    let n = st.width as usize;
    let target = centred_luminance(photo);
    let r = ALIGN_RANGE_PX;
    // Every whole-pixel offset from one render of the grown window.
    let grown = RenderSettings {
        window: shifted(&st.window, -(r as f64), -(r as f64), 2.0 * r as f64),
        width: st.width + 2 * r as u32,
        height: st.height + 2 * r as u32,
        ..*st
    };
    let big = luminance_of(&render(p, scene, &grown, None)?.rgb);
    let side = n + 2 * r as usize;
    let at_whole = |dx: i32, dy: i32| -> f64 {
        let sub: Vec<f64> = (0..n * n)
            .map(|k| {
                let (x, y) = ((k % n) as i32 + dx + r, (k / n) as i32 + dy + r);
                big[y as usize * side + x as usize]
            })
            .collect();
        correlation(&target, &sub)
    };
    let mut best = (f64::MIN, 0, 0);
    for dy in -r..=r {
        for dx in -r..=r {
            let c = at_whole(dx, dy);
            if c > best.0 {
                best = (c, dx, dy);
            }
        }
    }
    let at_zero = at_whole(0, 0);
    if best.0 < MIN_ALIGN_CORRELATION {
        return Ok(None);
    }
    // Half-pixel renders around the best whole offset, one axis at a time: a step toward
    // the higher side until the middle is highest, then the parabola's vertex.
    let at = |o: [f64; 2]| -> Result<f64> {
        let s = RenderSettings {
            window: shifted(&st.window, o[0], o[1], 0.0),
            ..*st
        };
        Ok(correlation(
            &target,
            &luminance_of(&render(p, scene, &s, None)?.rgb),
        ))
    };
    let step = 0.5;
    let mut offset = [best.1 as f64, best.2 as f64];
    let mut c0 = best.0;
    for axis in 0..2 {
        let moved = |o: [f64; 2], by: f64| {
            let mut o = o;
            o[axis] += by;
            o
        };
        // Both sides at once: two small renders that keep two cores only partly busy alone.
        let (cm, cp) = rayon::join(|| at(moved(offset, -step)), || at(moved(offset, step)));
        let (mut cm, mut cp) = (cm?, cp?);
        for _ in 0..2 * ALIGN_RANGE_PX {
            if cm > c0 && cm >= cp {
                offset = moved(offset, -step);
                (cp, c0, cm) = (c0, cm, at(moved(offset, -step))?);
            } else if cp > c0 {
                offset = moved(offset, step);
                (cm, c0, cp) = (c0, cp, at(moved(offset, step))?);
            } else {
                break;
            }
        }
        let (d, c) = parabola_peak(cm, c0, cp);
        offset[axis] += d * step;
        c0 = c;
    }
    Ok(Some(CropOffset {
        offset,
        correlation: c0,
        correlation_at_zero: at_zero,
    }))
}

/// The vertex of the parabola through (−1, a), (0, b), (1, c), in steps, within ±1, and the
/// parabola's value there; 0 and b where b is not the largest.
fn parabola_peak(a: f64, b: f64, c: f64) -> (f64, f64) {
    let curvature = a - 2.0 * b + c;
    if !(b >= a && b >= c) || curvature >= 0.0 {
        return if a > b && a >= c {
            (-1.0, a)
        } else if c > b {
            (1.0, c)
        } else {
            (0.0, b)
        };
    }
    let d = (0.5 * (a - c) / curvature).clamp(-1.0, 1.0);
    (d, b - 0.25 * (a - c) * d)
}

/// `w` moved by (dx, dy) and grown by `grow` in width and height.
fn shifted(w: &Window, dx: f64, dy: f64, grow: f64) -> Window {
    Window {
        x0: w.x0 + dx,
        y0: w.y0 + dy,
        x1: w.x1 + dx + grow,
        y1: w.y1 + dy + grow,
    }
}

fn luminance_of(rgb: &[[f32; 3]]) -> Vec<f64> {
    rgb.iter()
        .map(|p| (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0)
        .collect()
}

fn centred_luminance(rgb: &[[f64; 3]]) -> Vec<f64> {
    let l: Vec<f64> = rgb.iter().map(|p| (p[0] + p[1] + p[2]) / 3.0).collect();
    let mean = l.iter().sum::<f64>() / l.len().max(1) as f64;
    l.iter().map(|v| v - mean).collect()
}

/// Normalised cross-correlation of a mean-free `a` with `b`; 0 where either is flat.
fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let mb = b.iter().sum::<f64>() / b.len().max(1) as f64;
    let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let y = y - mb;
        ab += x * y;
        aa += x * x;
        bb += y * y;
    }
    if aa <= 0.0 || bb <= 0.0 {
        0.0
    } else {
        ab / (aa * bb).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fabric_model::Scene;

    #[test]
    fn the_parabola_finds_its_vertex() {
        // y = 1 − (x − 0.3)²
        let f = |x: f64| 1.0 - (x - 0.3) * (x - 0.3);
        let (d, v) = parabola_peak(f(-1.0), f(0.0), f(1.0));
        assert!(
            (d - 0.3).abs() < 1e-12 && (v - 1.0).abs() < 1e-12,
            "{d} {v}"
        );
        assert_eq!(parabola_peak(3.0, 1.0, 0.0).0, -1.0);
        assert_eq!(parabola_peak(0.0, 0.0, 0.0), (0.0, 0.0));
    }

    /// The default cylinder at 3072², and the settings of a 64² crop at its centre (8 spp).
    fn centre_crop() -> (fabric_model::PreparedScene, RenderSettings) {
        let side = 3072u32;
        let mut s = Scene::default_cylinder();
        s.camera.width = side;
        s.camera.height = side;
        let n = 64u32;
        let x0 = (side - n) as f64 / 2.0;
        let st = RenderSettings {
            window: Window {
                x0,
                y0: x0,
                x1: x0 + n as f64,
                y1: x0 + n as f64,
            },
            width: n,
            height: n,
            spp: 8,
            seed: 3,
            clamp: None,
        };
        (s.prepare().unwrap(), st)
    }

    /// `p` over the crop of `st` moved by `offset` pixels, at 16 spp and another seed: the
    /// photo's crop.
    fn photo_at(
        p: &FabricParams,
        ps: &fabric_model::PreparedScene,
        st: &RenderSettings,
        offset: [f64; 2],
    ) -> Vec<[f64; 3]> {
        let photo_st = RenderSettings {
            window: shifted(&st.window, offset[0], offset[1], 0.0),
            spp: 16,
            seed: 11,
            ..*st
        };
        render(p, ps, &photo_st, None)
            .unwrap()
            .rgb
            .iter()
            .map(|v| v.map(|x| x as f64))
            .collect()
    }

    /// A render taken as the photo, its window moved by a known sub-pixel offset: the
    /// offset comes back within a twentieth of a pixel, and a fabric of another lattice
    /// does not line up at all. The yarns are 10–13 pixels apart, so that no other yarn's
    /// peak lies within the range (a whole yarn off would leave the band energies as they
    /// are: the ambiguity is harmless in a fit, not in this test).
    #[test]
    fn finds_a_known_sub_pixel_offset() {
        let (ps, st) = centre_crop();
        let mut p = FabricParams::example_twill();
        p.warp.density = 55.0;
        p.weft.density = 70.0;
        let truth = [0.62, -1.35];
        let photo = photo_at(&p, &ps, &st, truth);
        let found = crop_offset(&p, &ps, &st, &photo)
            .unwrap()
            .expect("lined up");
        eprintln!("{found:?}");
        for a in 0..2 {
            assert!((found.offset[a] - truth[a]).abs() < 0.05, "{found:?}");
        }
        assert!(found.correlation > found.correlation_at_zero);
        let mut other = p.clone();
        other.warp.density *= 1.37;
        other.weft.density *= 0.71;
        let none = crop_offset(&other, &ps, &st, &photo).unwrap();
        assert!(none.is_none(), "{none:?}");
    }

    /// A striped fabric (a dark warp every other three) lines up with a model that has
    /// its stripes and not with the one-colour model of the same lattice: why the fit reads
    /// the lattice's phase again once the colour orders entered (`fit::phase_with_orders`).
    #[test]
    fn stripes_line_up_only_with_the_stripes_in_the_model() {
        use fabric_model::params::YarnColour;
        let (ps, st) = centre_crop();
        let mut one_colour = FabricParams::example_twill();
        one_colour.warp.density = 55.0;
        one_colour.weft.density = 70.0;
        one_colour.warp.diffuse = [0.5; 3];
        one_colour.weft.diffuse = [0.5; 3];
        let mut striped = one_colour.clone();
        striped.warp.set_colour_order(
            vec![YarnColour {
                diffuse: [0.03; 3],
                specular: [0.05; 3],
            }],
            &[(0, 3), (1, 3)],
        );
        striped.validate().unwrap();
        let truth = [0.4, -0.7];
        let photo = photo_at(&striped, &ps, &st, truth);
        let found = crop_offset(&striped, &ps, &st, &photo)
            .unwrap()
            .expect("lined up with the stripes");
        for a in 0..2 {
            assert!((found.offset[a] - truth[a]).abs() < 0.1, "{found:?}");
        }
        let none = crop_offset(&one_colour, &ps, &st, &photo).unwrap();
        assert!(none.is_none(), "{none:?}");
    }
}
