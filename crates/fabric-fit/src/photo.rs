//! The photo side: decode (PNG 8/16-bit, JPEG; grey, RGB or RGBA; EXIF orientation), take the
//! centred square, linearise with the scene's encoding, and cut the views FabricNet reads.
//!
//! The square keeps its full resolution: the scene's camera is set to the square's side, so
//! the texture terms of the fit see every photo pixel (docs/fit.md).

use crate::error::{FitError, Result};
use crate::exif::{lens_info, LensInfo};
use crate::jpeg::{quality_of, JpegGrid};
use fabric_data::image_io::decode;
use fabric_data::ViewSpec;
use fabric_model::limits::MAX_IMAGE_SIDE;
use fabric_model::scene::Encoding;
use fabric_model::Scene;
use image::ImageDecoder;
use rayon::prelude::*;
use std::path::Path;

/// The smallest square side the views and the spectrum can be cut from.
pub const MIN_PHOTO_SIDE: u32 = 256;

/// A square linear-RGB photo, row-major.
#[derive(Clone, Debug)]
pub struct Photo {
    pub side: u32,
    pub rgb: Vec<[f32; 3]>,
    /// The file's size before the centred square was cut (after its EXIF orientation).
    pub original_size: (u32, u32),
    /// What the EXIF says about the lens (a flat capture's field of view).
    pub lens: LensInfo,
    /// A JPEG file's quality and block grid, where the square keeps the file's pixels
    /// (no EXIF turn, no resize): the loss mirrors the compression (`jpeg.rs`).
    pub jpeg: Option<JpegGrid>,
}

fn photo_error(path: &Path, message: impl Into<String>) -> FitError {
    FitError::Photo {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl Photo {
    /// Read a photo file and linearise it with `encoding`.
    pub fn load(path: &Path, encoding: Encoding) -> Result<Self> {
        let reader = image::ImageReader::open(path)
            .map_err(|e| photo_error(path, format!("cannot read the photo: {}", io_words(&e))))?
            .with_guessed_format()
            .map_err(|e| photo_error(path, format!("cannot read the photo: {}", io_words(&e))))?;
        let format = reader.format();
        if format.is_none() {
            return Err(photo_error(path, "is not a PNG, JPEG or BMP image"));
        }
        let jpeg_quality = if format == Some(image::ImageFormat::Jpeg) {
            std::fs::read(path).ok().and_then(|b| quality_of(&b))
        } else {
            None
        };
        let mut decoder = reader
            .into_decoder()
            .map_err(|e| photo_error(path, format!("cannot decode the photo: {e}")))?;
        let orientation = decoder
            .orientation()
            .unwrap_or(image::metadata::Orientation::NoTransforms);
        let lens = decoder
            .exif_metadata()
            .ok()
            .flatten()
            .map(|e| lens_info(&e))
            .unwrap_or_default();
        let mut img = image::DynamicImage::from_decoder(decoder)
            .map_err(|e| photo_error(path, format!("cannot decode the photo: {e}")))?;
        img.apply_orientation(orientation);
        let (w, h) = (img.width(), img.height());
        let side = w.min(h);
        if side < MIN_PHOTO_SIDE {
            return Err(photo_error(
                path,
                format!(
                    "is {w}×{h} pixels; a fit needs at least {MIN_PHOTO_SIDE}×{MIN_PHOTO_SIDE}"
                ),
            ));
        }
        // Centred square; 16-bit sources keep their precision through f32.
        let jpeg = jpeg_quality
            .filter(|_| orientation == image::metadata::Orientation::NoTransforms)
            .filter(|_| side <= MAX_IMAGE_SIDE)
            .map(|quality| JpegGrid {
                quality,
                origin: [((w - side) / 2) % 8, ((h - side) / 2) % 8],
            });
        // The centred square is read in place (a copy of a 3072² photo took 60 ms); only a
        // photo larger than the renderer's limit is cropped and resized first.
        let (img, x0, y0) = if side > MAX_IMAGE_SIDE {
            let square = img.crop_imm((w - side) / 2, (h - side) / 2, side, side);
            let small = square.resize_exact(
                MAX_IMAGE_SIDE,
                MAX_IMAGE_SIDE,
                image::imageops::FilterType::Triangle,
            );
            (small, 0, 0)
        } else {
            (img, (w - side) / 2, (h - side) / 2)
        };
        let side = side.min(MAX_IMAGE_SIDE);
        let eight_bit = img.color().bytes_per_pixel() / img.color().channel_count() == 1;
        let rgb = if eight_bit {
            // 8-bit: decode through a table, straight from the bytes.
            let lut: Vec<f32> = (0..256)
                .map(|v| decode(v as f32 / 255.0, encoding))
                .collect();
            let raw = img.into_rgb8();
            square_rows(raw.as_raw(), raw.width(), [x0, y0], side, |p: &[u8]| {
                [lut[p[0] as usize], lut[p[1] as usize], lut[p[2] as usize]]
            })
        } else {
            let raw = img.into_rgb32f();
            square_rows(raw.as_raw(), raw.width(), [x0, y0], side, |p: &[f32]| {
                [0, 1, 2].map(|c| decode(p[c], encoding))
            })
        };
        Ok(Self {
            side,
            rgb,
            original_size: (w, h),
            lens,
            jpeg,
        })
    }

    /// Build from linear pixels (tests, synthetic photos).
    pub fn from_linear(side: u32, rgb: Vec<[f32; 3]>) -> Self {
        assert_eq!(rgb.len(), (side * side) as usize);
        Self {
            side,
            rgb,
            original_size: (side, side),
            lens: LensInfo::default(),
            jpeg: None,
        }
    }

    pub fn at(&self, x: u32, y: u32) -> [f32; 3] {
        self.rgb[(y * self.side + x) as usize]
    }

    /// Bilinear sample at a continuous pixel position (pixel centres at +0.5).
    pub fn bilinear(&self, px: f64, py: f64) -> [f32; 3] {
        let n = self.side as usize;
        let mut out = [0.0f32; 3];
        for ((i, j), w) in crate::fft::bilinear_taps(px - 0.5, py - 0.5, n, n) {
            let v = self.at(i as u32, j as u32);
            for k in 0..3 {
                out[k] += w as f32 * v[k];
            }
        }
        out
    }

    /// Area-average the window [x0, x1) × [y0, y1) (full-resolution pixels) into an n×n image:
    /// each output pixel is the exact mean over its footprint (fractional pixel weights), as a
    /// render with many samples per pixel sees it.
    pub fn area_resample(&self, window: [f64; 4], n: u32) -> Vec<[f32; 3]> {
        let [x0, y0, x1, y1] = window;
        let (sx, sy) = ((x1 - x0) / n as f64, (y1 - y0) / n as f64);
        let spans = |lo: f64, step: f64, i: u32| -> Vec<(u32, f64)> {
            let (a, b) = (lo + i as f64 * step, lo + (i + 1) as f64 * step);
            let (first, last) = (
                a.floor().max(0.0) as i64,
                (b.ceil() as i64).min(self.side as i64),
            );
            (first..last)
                .filter_map(|p| {
                    let w = (b.min(p as f64 + 1.0) - a.max(p as f64)).max(0.0);
                    (w > 0.0).then_some((p as u32, w))
                })
                .collect()
        };
        let xs: Vec<_> = (0..n).map(|i| spans(x0, sx, i)).collect();
        let side = self.side as usize;
        let mut out = vec![[0.0f32; 3]; (n * n) as usize];
        // Rows in parallel: a whole 3072² photo is read several times per fit. Within an
        // output row the photo's rows stream by in order, each adding its stretch to every
        // output pixel: each pixel still sums its footprint row by row, left to right, so
        // the result is that of the pixel-by-pixel loop bit for bit, at a fraction of its
        // cache misses (`area_resample_sums_each_footprint_in_order`).
        out.par_chunks_mut(n as usize)
            .enumerate()
            .for_each(|(j, row)| {
                let ys = spans(y0, sy, j as u32);
                let mut acc = vec![[0.0f64; 3]; row.len()];
                let mut wsum = vec![0.0f64; row.len()];
                for &(y, wy) in &ys {
                    let line = &self.rgb[y as usize * side..(y as usize + 1) * side];
                    for ((a, ws), xi) in acc.iter_mut().zip(&mut wsum).zip(&xs) {
                        for &(x, wx) in xi {
                            let v = line[x as usize];
                            let w = wx * wy;
                            *ws += w;
                            for c in 0..3 {
                                a[c] += v[c] as f64 * w;
                            }
                        }
                    }
                }
                for ((px, a), &ws) in row.iter_mut().zip(&acc).zip(&wsum) {
                    if ws > 0.0 {
                        *px = a.map(|a| (a / ws) as f32);
                    }
                }
            });
        out
    }

    /// FabricNet's two views (linear RGB, CHW, `size`² each): the whole photo, and its centre
    /// over `views.crop.size × scale` photo pixels (`fit::net_crop_scale`: the training crop's
    /// fabric, however large this photo is and however far its camera was).
    pub fn net_views(&self, views: &ViewSpec, size: u32, scale: f64) -> (Vec<f32>, Vec<f32>) {
        let s = self.side as f64;
        let whole = self.area_resample([0.0, 0.0, s, s], size);
        let half = (0.5 * views.crop.size as f64 * scale).min(0.5 * s);
        let c = 0.5 * s;
        let crop = self.area_resample([c - half, c - half, c + half, c + half], size);
        (to_chw(&whole), to_chw(&crop))
    }

    /// Mean linear luminance.
    pub fn mean_luminance(&self) -> f64 {
        self.rgb.iter().map(|p| luminance(*p) as f64).sum::<f64>() / self.rgb.len() as f64
    }
}

pub fn luminance(p: [f32; 3]) -> f32 {
    0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]
}

pub fn to_chw(hwc: &[[f32; 3]]) -> Vec<f32> {
    let n = hwc.len();
    let mut out = vec![0.0; 3 * n];
    for (i, p) in hwc.iter().enumerate() {
        for c in 0..3 {
            out[c * n + i] = p[c];
        }
    }
    out
}

/// The scene a photo of `side` pixels is fitted under: the given scene with its camera at
/// the photo's resolution (vignetting, given in the scene's pixels, scaled along).
pub fn photo_scene(scene: &Scene, side: u32) -> Scene {
    let mut s = scene.clone();
    let scale = side as f64 / scene.camera.height as f64;
    s.camera.width = side;
    s.camera.height = side;
    if let Some(v) = s.image.vignette_sigma_px.as_mut() {
        *v *= scale;
    }
    s
}

fn io_words(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::NotFound => "no such file".into(),
        std::io::ErrorKind::PermissionDenied => "permission denied".into(),
        _ if e.raw_os_error() == Some(21) => "is a folder, not a file".into(),
        _ => e.to_string(),
    }
}

/// The `side`² square at `origin` of an interleaved RGB buffer `width` pixels wide, each
/// pixel mapped by `linear`, rows in parallel.
fn square_rows<T: Sync>(
    raw: &[T],
    width: u32,
    origin: [u32; 2],
    side: u32,
    linear: impl Fn(&[T]) -> [f32; 3] + Sync,
) -> Vec<[f32; 3]> {
    let (stride, side) = (width as usize * 3, side as usize);
    let [x0, y0] = origin.map(|v| v as usize);
    let mut rgb = vec![[0.0f32; 3]; side * side];
    rgb.par_chunks_mut(side).enumerate().for_each(|(j, row)| {
        let start = (y0 + j) * stride + x0 * 3;
        let src = &raw[start..start + side * 3];
        for (px, p) in row.iter_mut().zip(src.chunks_exact(3)) {
            *px = linear(p);
        }
    });
    rgb
}

/// `p` rendered over the whole of `ps`'s square view at 16 samples (seed 3), as a photo:
/// the synthetic photo of the crate's unit tests.
#[cfg(test)]
pub(crate) fn rendered(p: &fabric_model::FabricParams, ps: &fabric_model::PreparedScene) -> Photo {
    use fabric_model::render::{RenderSettings, Window};
    let side = ps.width();
    let st = RenderSettings {
        window: Window::full(ps),
        width: side,
        height: side,
        spp: 16,
        seed: 3,
        clamp: None,
    };
    Photo::from_linear(side, fabric_model::render(p, ps, &st, None).unwrap().rgb)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, img: image::DynamicImage) -> std::path::PathBuf {
        let p = dir.join(name);
        img.save(&p).unwrap();
        p
    }

    #[test]
    fn decodes_every_layout_to_the_same_linear_values() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (400u32, 300u32);
        let grey = image::GrayImage::from_fn(w, h, |x, _| image::Luma([(x % 256) as u8]));
        let rgb8 = image::DynamicImage::ImageLuma8(grey.clone()).to_rgb8();
        let rgba8 = image::DynamicImage::ImageLuma8(grey.clone()).to_rgba8();
        let rgb16 = image::DynamicImage::ImageLuma8(grey.clone()).to_rgb16();
        let photos: Vec<Photo> = [
            write(dir.path(), "g.png", image::DynamicImage::ImageLuma8(grey)),
            write(dir.path(), "rgb.png", image::DynamicImage::ImageRgb8(rgb8)),
            write(
                dir.path(),
                "rgba.png",
                image::DynamicImage::ImageRgba8(rgba8),
            ),
            write(
                dir.path(),
                "rgb16.png",
                image::DynamicImage::ImageRgb16(rgb16),
            ),
        ]
        .iter()
        .map(|p| Photo::load(p, Encoding::Srgb).unwrap())
        .collect();
        for p in &photos {
            assert_eq!(p.side, 300, "centred square of the short side");
            // Column 50 of the square is column 100 of the file: value 100/255, linearised.
            let want = decode(100.0 / 255.0, Encoding::Srgb);
            assert!((p.at(50, 10)[1] - want).abs() < 1e-4);
        }
    }

    #[test]
    fn a_portrait_photo_gives_its_centred_square() {
        let dir = tempfile::tempdir().unwrap();
        let rows =
            image::RgbImage::from_fn(300, 400, |x, y| image::Rgb([(y % 256) as u8, x as u8, 7]));
        let wide = image::DynamicImage::ImageRgb8(rows.clone()).to_rgb16();
        for img in [
            image::DynamicImage::ImageRgb8(rows),
            image::DynamicImage::ImageRgb16(wide),
        ] {
            let p = Photo::load(&write(dir.path(), "p.png", img), Encoding::Linear).unwrap();
            assert_eq!(p.side, 300);
            // Row 10 of the square is row 60 of the file; columns are not shifted.
            let v = p.at(20, 10);
            assert!((v[0] - 60.0 / 255.0).abs() < 1e-6, "{v:?}");
            assert!((v[1] - 20.0 / 255.0).abs() < 1e-6, "{v:?}");
            assert!((v[2] - 7.0 / 255.0).abs() < 1e-6, "{v:?}");
        }
    }

    #[test]
    fn bad_files_are_refused_in_words() {
        let dir = tempfile::tempdir().unwrap();
        let missing = Photo::load(&dir.path().join("nope.png"), Encoding::Srgb).unwrap_err();
        assert!(missing.to_string().contains("no such file"), "{missing}");
        let text = dir.path().join("t.png");
        std::fs::write(&text, "hello").unwrap();
        let e = Photo::load(&text, Encoding::Srgb).unwrap_err().to_string();
        assert!(
            e.contains("not a PNG, JPEG or BMP") || e.contains("cannot decode"),
            "{e}"
        );
        let small = write(
            dir.path(),
            "s.png",
            image::DynamicImage::ImageRgb8(image::RgbImage::new(100, 500)),
        );
        let e = Photo::load(&small, Encoding::Srgb).unwrap_err().to_string();
        assert!(e.contains("at least 256"), "{e}");
    }

    /// The footprint mean of one output pixel, pixel by pixel: the order of additions
    /// `area_resample` must keep.
    fn footprint_mean(p: &Photo, window: [f64; 4], n: u32, i: u32, j: u32) -> [f32; 3] {
        let [x0, y0, x1, y1] = window;
        let (sx, sy) = ((x1 - x0) / n as f64, (y1 - y0) / n as f64);
        let span = |lo: f64, step: f64, i: u32| {
            let (a, b) = (lo + i as f64 * step, lo + (i + 1) as f64 * step);
            (a.floor().max(0.0) as i64..(b.ceil() as i64).min(p.side as i64))
                .filter_map(move |q| {
                    let w = (b.min(q as f64 + 1.0) - a.max(q as f64)).max(0.0);
                    (w > 0.0).then_some((q as u32, w))
                })
                .collect::<Vec<_>>()
        };
        let (mut acc, mut wsum) = ([0.0f64; 3], 0.0);
        for (y, wy) in span(y0, sy, j) {
            for (x, wx) in span(x0, sx, i) {
                let (v, w) = (p.at(x, y), wx * wy);
                wsum += w;
                for c in 0..3 {
                    acc[c] += v[c] as f64 * w;
                }
            }
        }
        if wsum > 0.0 {
            acc.map(|a| (a / wsum) as f32)
        } else {
            [0.0; 3]
        }
    }

    #[test]
    fn area_resample_sums_each_footprint_in_order() {
        let side = 97;
        let rgb: Vec<[f32; 3]> = (0..side * side)
            .map(|i| {
                let h = (i as u32).wrapping_mul(2_654_435_761);
                [h as f32 / 4e9, (h >> 7) as f32 / 3e7, 0.1 + (i % 13) as f32]
            })
            .collect();
        let p = Photo::from_linear(side, rgb);
        for (window, n) in [
            ([0.0, 0.0, 97.0, 97.0], 8),
            ([0.0, 0.0, 97.0, 97.0], 97),
            ([3.25, 10.5, 60.75, 90.0], 13),
            ([-4.0, 90.0, 20.0, 101.0], 5),
        ] {
            let got = p.area_resample(window, n);
            for j in 0..n {
                for i in 0..n {
                    let want = footprint_mean(&p, window, n, i, j);
                    assert_eq!(got[(j * n + i) as usize], want, "{window:?} {n} ({i}, {j})");
                }
            }
        }
    }

    #[test]
    fn area_resample_preserves_the_mean() {
        let side = 300;
        let rgb: Vec<[f32; 3]> = (0..side * side)
            .map(|i| [(i % 7) as f32, 1.0, 0.0])
            .collect();
        let p = Photo::from_linear(side, rgb);
        let v = p.area_resample([0.0, 0.0, 300.0, 300.0], 128);
        let mean = v.iter().map(|q| q[0] as f64).sum::<f64>() / v.len() as f64;
        let want = p.rgb.iter().map(|q| q[0] as f64).sum::<f64>() / p.rgb.len() as f64;
        assert!((mean - want).abs() < 1e-3);
        assert!(v.iter().all(|q| (q[1] - 1.0).abs() < 1e-6));
    }
}
