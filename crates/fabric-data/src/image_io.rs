//! Images at the edge: display encoding, PNG bytes, decoding to linear CHW tensors-to-be,
//! and atomic file writes.

use crate::error::DataError;
use fabric_model::scene::Encoding;
use fabric_model::Image;
use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Linear → display value in [0, 1].
pub fn encode(v: f32, enc: Encoding) -> f32 {
    let v = v.clamp(0.0, 1.0);
    match enc {
        Encoding::Linear => v,
        Encoding::Gamma(g) => v.powf(1.0 / g as f32),
        Encoding::Srgb => {
            if v <= 0.003_130_8 {
                12.92 * v
            } else {
                1.055 * v.powf(1.0 / 2.4) - 0.055
            }
        }
    }
}

/// Display value in [0, 1] → linear (the inverse of [`encode`]).
pub fn decode(v: f32, enc: Encoding) -> f32 {
    let v = v.clamp(0.0, 1.0);
    match enc {
        Encoding::Linear => v,
        Encoding::Gamma(g) => v.powf(g as f32),
        Encoding::Srgb => {
            if v <= 0.040_45 {
                v / 12.92
            } else {
                ((v + 0.055) / 1.055).powf(2.4)
            }
        }
    }
}

/// PNG bytes of a render, display-encoded, 8 or 16 bits per channel.
pub fn png_bytes(img: &Image, enc: Encoding, sixteen_bit: bool) -> Result<Vec<u8>, DataError> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    let enc_png = image::codecs::png::PngEncoder::new(&mut out);
    let (w, h) = (img.width, img.height);
    let res = if sixteen_bit {
        // The encoder takes 16-bit samples as native-endian bytes (it writes PNG's big-endian).
        let data: Vec<u8> = img
            .rgb
            .par_iter()
            .flat_map_iter(|p| p.map(|v| (encode(v, enc) * 65535.0).round() as u16))
            .flat_map_iter(|v| v.to_ne_bytes())
            .collect();
        enc_png.write_image(&data, w, h, image::ExtendedColorType::Rgb16)
    } else {
        let data: Vec<u8> = img
            .rgb
            .par_iter()
            .flat_map_iter(|p| p.map(|v| (encode(v, enc) * 255.0).round() as u8))
            .collect();
        enc_png.write_image(&data, w, h, image::ExtendedColorType::Rgb8)
    };
    res.map_err(|e| DataError::Refused(format!("cannot encode PNG: {e}")))?;
    Ok(out)
}

/// A linear RGB image as a CHW `f32` array (channel planes R, G, B).
#[derive(Clone, Debug, PartialEq)]
pub struct ViewTensor {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

/// Decode an image file, whatever its format says it is.
fn open_image(path: &Path) -> Result<image::DynamicImage, DataError> {
    image::ImageReader::open(path)
        .map_err(|e| DataError::file(path, format!("cannot read image: {e}")))?
        .with_guessed_format()
        .map_err(|e| DataError::file(path, format!("cannot read image: {e}")))?
        .decode()
        .map_err(|e| DataError::file(path, format!("cannot decode image: {e}")))
}

/// An 8-bit display-encoded RGB image, row-major HWC (what a dataset view file holds).
#[derive(Clone, Debug, PartialEq)]
pub struct Rgb8 {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

/// Decode an image file to 8-bit RGB, as stored (no linearisation): compact enough to keep a
/// whole training set in memory.
pub fn load_rgb8(path: &Path) -> Result<Rgb8, DataError> {
    let rgb = open_image(path)?.to_rgb8();
    let (width, height) = rgb.dimensions();
    Ok(Rgb8 {
        width,
        height,
        data: rgb.into_raw(),
    })
}

/// Compress to JPEG at `quality` (1..=100) and decode again: what a phone's encoder does
/// to a photo (8×8 DCT blocks, quantisation).
pub fn jpeg_round_trip(img: &Rgb8, quality: u8) -> Rgb8 {
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality.clamp(1, 100));
    if enc
        .write_image(
            &img.data,
            img.width,
            img.height,
            image::ExtendedColorType::Rgb8,
        )
        .is_err()
    {
        return img.clone();
    }
    match image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg) {
        Ok(d) => Rgb8 {
            width: img.width,
            height: img.height,
            data: d.to_rgb8().into_raw(),
        },
        Err(_) => img.clone(),
    }
}

/// Decode an image file (PNG, JPEG; 8 or 16 bits; grey, RGB or RGBA) into linear RGB, CHW.
/// `image`'s float conversion leaves display-encoded values, so linearise explicitly.
pub fn load_linear(path: &Path, enc: Encoding) -> Result<ViewTensor, DataError> {
    let rgb = open_image(path)?.to_rgb32f();
    let (w, h) = rgb.dimensions();
    let plane = (w * h) as usize;
    let mut data = vec![0.0f32; 3 * plane];
    for (i, p) in rgb.pixels().enumerate() {
        for c in 0..3 {
            data[c * plane + i] = decode(p.0[c], enc);
        }
    }
    Ok(ViewTensor {
        width: w,
        height: h,
        data,
    })
}

/// Write through a temporary file in the same folder, then rename: a reader never sees a
/// half-written file under the final name, and a failure leaves nothing behind.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), DataError>,
) -> Result<(), DataError> {
    let tmp = temp_path(path);
    let result = write(&tmp)
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| DataError::io("write", path, e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Write `bytes` to `path` atomically.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), DataError> {
    write_atomic(path, |tmp| {
        let mut f = std::fs::File::create(tmp).map_err(|e| DataError::io("write", path, e))?;
        f.write_all(bytes)
            .map_err(|e| DataError::io("write", path, e))
    })
}

/// The temporary name used for `path`: hidden, in the same folder, marked with the process
/// id, and keeping the real extension last so encoders that look at it still work.
pub fn temp_path(path: &Path) -> PathBuf {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    dir.join(format!("{TEMP_PREFIX}{}-{name}", std::process::id()))
}

/// Prefix of every temporary file this crate writes.
pub const TEMP_PREFIX: &str = ".fabricfit-tmp-";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_round_trips() {
        for i in 0..=255 {
            let v = i as f32 / 255.0;
            let back = encode(decode(v, Encoding::Srgb), Encoding::Srgb);
            assert!((back - v).abs() < 1e-5);
            assert!(
                (decode(encode(v, Encoding::Gamma(2.2)), Encoding::Gamma(2.2)) - v).abs() < 1e-5
            );
        }
        assert!((encode(2.0, Encoding::Srgb) - 1.0).abs() < 1e-6);
        assert!((decode(0.5, Encoding::Srgb) - 0.214_041).abs() < 1e-5);
    }

    #[test]
    fn png_round_trips_through_the_decoder() {
        let dir = tempfile::tempdir().unwrap();
        let img = Image {
            width: 3,
            height: 2,
            rgb: vec![
                [0.0, 0.5, 1.0],
                [0.2, 0.2, 0.2],
                [0.9, 0.1, 0.0],
                [0.0; 3],
                [1.0; 3],
                [0.04, 0.3, 0.7],
            ],
            coverage: vec![1.0; 6],
        };
        for sixteen in [false, true] {
            let p = dir.path().join(format!("x{sixteen}.png"));
            write_bytes_atomic(&p, &png_bytes(&img, Encoding::Srgb, sixteen).unwrap()).unwrap();
            let t = load_linear(&p, Encoding::Srgb).unwrap();
            assert_eq!((t.width, t.height), (3, 2));
            let tol = if sixteen { 1e-4 } else { 5e-3 };
            for (i, px) in img.rgb.iter().enumerate() {
                for c in 0..3 {
                    assert!((t.data[c * 6 + i] - px[c]).abs() < tol, "{sixteen} {i} {c}");
                }
            }
        }
        // Only the final files remain.
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 2);
    }

    #[test]
    fn corrupt_images_are_reported() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.png");
        std::fs::write(&p, b"\x89PNG\r\n\x1a\nnot really").unwrap();
        assert!(load_linear(&p, Encoding::Srgb)
            .unwrap_err()
            .to_string()
            .contains("cannot decode"));
        assert!(load_linear(&dir.path().join("none.png"), Encoding::Srgb)
            .unwrap_err()
            .to_string()
            .contains("cannot read"));
    }
}
