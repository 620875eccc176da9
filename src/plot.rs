//! Plots that people would rather see than read: loss curves, a confusion matrix and the
//! fitted yarn lattice over the photo, drawn straight into an RGB image (no plotting
//! dependency).

use image::{Rgb, RgbImage};
use rayon::prelude::*;

const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
const GREY: Rgb<u8> = Rgb([200, 200, 200]);
const BLACK: Rgb<u8> = Rgb([0, 0, 0]);

fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: Rgb<u8>) {
    let n = ((x1 - x0).abs().max((y1 - y0).abs()) as usize).max(1) * 2;
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
        for (dx, dy) in [(0, 0), (1, 0), (0, 1)] {
            let (px, py) = (x as i64 + dx, y as i64 + dy);
            if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                img.put_pixel(px as u32, py as u32, c);
            }
        }
    }
}

/// One curve: its colour and its points (x, y).
pub type Series = (Rgb<u8>, Vec<(f64, f64)>);

/// Curves on a log-y axis with a light grid.
pub fn curves(series: &[Series], width: u32, height: u32) -> RgbImage {
    let mut img = RgbImage::from_pixel(width, height, WHITE);
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.1.iter().copied())
        .filter(|p| p.1 > 0.0)
        .collect();
    if pts.is_empty() {
        return img;
    }
    let (xmin, xmax) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (ymin, ymax) = pts.iter().fold((f64::MAX, f64::MIN), |a, p| {
        (a.0.min(p.1.ln()), a.1.max(p.1.ln()))
    });
    let (xr, yr) = ((xmax - xmin).max(1e-9), (ymax - ymin).max(1e-9));
    let m = 30.0;
    let to = |x: f64, y: f64| {
        (
            m + (x - xmin) / xr * (width as f64 - 2.0 * m),
            height as f64 - m - (y.ln() - ymin) / yr * (height as f64 - 2.0 * m),
        )
    };
    for k in 0..=4 {
        let y = m + k as f64 / 4.0 * (height as f64 - 2.0 * m);
        line(&mut img, (m, y), (width as f64 - m, y), GREY);
    }
    line(&mut img, (m, m), (m, height as f64 - m), BLACK);
    line(
        &mut img,
        (m, height as f64 - m),
        (width as f64 - m, height as f64 - m),
        BLACK,
    );
    for (c, s) in series {
        for w in s.windows(2) {
            if w[0].1 > 0.0 && w[1].1 > 0.0 {
                line(&mut img, to(w[0].0, w[0].1), to(w[1].0, w[1].1), *c);
            }
        }
        for p in s.iter().filter(|p| p.1 > 0.0) {
            let (x, y) = to(p.0, p.1);
            for dx in -2..=2 {
                for dy in -2..=2 {
                    let (px, py) = (x as i64 + dx, y as i64 + dy);
                    if px >= 0 && py >= 0 && (px as u32) < width && (py as u32) < height {
                        img.put_pixel(px as u32, py as u32, *c);
                    }
                }
            }
        }
    }
    img
}

/// A confusion matrix as a grid of cells, darker for a larger share of the true class.
pub fn confusion(m: &[[usize; 5]; 5], cell: u32) -> RgbImage {
    let n = 5u32;
    let mut img = RgbImage::from_pixel(n * cell, n * cell, WHITE);
    for (t, row) in m.iter().enumerate() {
        let total: usize = row.iter().sum::<usize>().max(1);
        for (p, &v) in row.iter().enumerate() {
            let share = v as f64 / total as f64;
            let g = (255.0 * (1.0 - share)) as u8;
            let colour = if t == p {
                Rgb([g, g, 255])
            } else {
                Rgb([255, g, g])
            };
            for y in 1..cell - 1 {
                for x in 1..cell - 1 {
                    img.put_pixel(p as u32 * cell + x, t as u32 * cell + y, colour);
                }
            }
        }
    }
    img
}

/// Output side of [`lattice_overlay`], and the photo pixels it magnifies.
const LATTICE_SIDE: u32 = 768;
const LATTICE_CROP: u32 = 128;

/// The fitted yarn lattice over the photo's centre crop (128 pixels magnified 6×), so that a
/// person can check the densities and the registration: warp boundaries (lines along the
/// warp) in yellow, weft boundaries in cyan, where the fitted scene and densities put them.
pub fn lattice_overlay(
    photo: &fabric_fit::Photo,
    scene: &fabric_model::PreparedScene,
    params: &fabric_model::FabricParams,
    enc: fabric_model::scene::Encoding,
) -> RgbImage {
    use fabric_model::yarn::MM_PER_INCH;
    let n = LATTICE_SIDE;
    let crop = LATTICE_CROP.min(photo.side);
    let c0 = (photo.side - crop) as f64 / 2.0;
    let step = crop as f64 / n as f64;
    // Cell coordinates at every output pixel's centre (None off the fabric).
    let cells: Vec<Option<(i64, i64)>> = (0..n * n)
        .into_par_iter()
        .map(|k| {
            let (i, j) = ((k % n) as f64, (k / n) as f64);
            let (px, py) = (c0 + (i + 0.5) * step, c0 + (j + 0.5) * step);
            scene.hit(scene.ray(px, py)).map(|h| {
                let u = h.s_mm * params.warp.density / MM_PER_INCH;
                let v = h.t_mm * params.weft.density / MM_PER_INCH;
                (u.floor() as i64, v.floor() as i64)
            })
        })
        .collect();
    let to8 = |v: f32| (fabric_data::image_io::encode(v, enc) * 255.0).round() as u8;
    let mut img = RgbImage::new(n, n);
    // Rows in parallel: the display encoding of 768² pixels took 0.1 s on one thread.
    let row_bytes = 3 * n as usize;
    img.par_chunks_mut(row_bytes)
        .enumerate()
        .for_each(|(j, row)| {
            let j = j as u32;
            for i in 0..n {
                let (x, y) = (
                    (c0 + (i as f64 + 0.5) * step) as u32,
                    (c0 + (j as f64 + 0.5) * step) as u32,
                );
                let mut c = photo
                    .at(x.min(photo.side - 1), y.min(photo.side - 1))
                    .map(to8);
                let here = cells[(j * n + i) as usize];
                let right = (i + 1 < n)
                    .then(|| cells[(j * n + i + 1) as usize])
                    .flatten();
                let below = (j + 1 < n)
                    .then(|| cells[((j + 1) * n + i) as usize])
                    .flatten();
                if let Some((u, v)) = here {
                    let warp_edge = [right, below].iter().flatten().any(|&(u2, _)| u2 != u);
                    let weft_edge = [right, below].iter().flatten().any(|&(_, v2)| v2 != v);
                    let mark = match (warp_edge, weft_edge) {
                        (true, _) => Some([255u8, 220, 0]),
                        (false, true) => Some([0u8, 220, 255]),
                        _ => None,
                    };
                    if let Some(m) = mark {
                        c = [0, 1, 2].map(|k| ((c[k] as u16 * 2 + m[k] as u16 * 3) / 5) as u8);
                    }
                }
                row[3 * i as usize..3 * i as usize + 3].copy_from_slice(&c);
            }
        });
    img
}
