//! Files in and out: reading inputs with clear errors, writing outputs atomically.

use anyhow::{bail, Context, Result};
use fabric_model::scene::Encoding;
use fabric_model::{FabricParams, Image, Scene};
use std::path::{Path, PathBuf};

pub fn read_text(path: &Path, what: &str) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {what} {}", path.display()))
}

pub fn read_params(path: &Path) -> Result<FabricParams> {
    let text = read_text(path, "parameter file")?;
    FabricParams::from_json_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

pub fn read_scene(path: Option<&Path>) -> Result<Scene> {
    match path {
        None => Ok(Scene::default_cylinder()),
        Some(p) => {
            let text = read_text(p, "scene file")?;
            Scene::from_json_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    Png,
    Exr,
}

/// The output format from the file name; refused before any work is done.
pub fn output_format(path: &Path) -> Result<ImageFormat> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("png") => Ok(ImageFormat::Png),
        Some("exr") => Ok(ImageFormat::Exr),
        _ => bail!(
            "unsupported output file {}: use .png or .exr",
            path.display()
        ),
    }
}

/// Fail early (before rendering) when the output's folder does not exist.
pub fn check_output_dir(path: &Path) -> Result<()> {
    let dir = parent_dir(path);
    if !dir.is_dir() {
        bail!(
            "cannot write {}: folder {} does not exist",
            path.display(),
            dir.display()
        );
    }
    Ok(())
}

fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Write through a temporary file in the same folder, then rename: readers never see a
/// half-written file, and a failure leaves nothing behind.
pub fn write_atomic(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let dir = parent_dir(path);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    // Keep the extension last: encoders pick the format from it.
    let tmp = dir.join(format!(".fabricfit-tmp-{}-{name}", std::process::id()));
    let result = write(&tmp).and_then(|()| {
        std::fs::rename(&tmp, path).with_context(|| format!("cannot write {}", path.display()))
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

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

pub fn write_png(img: &Image, enc: Encoding, sixteen_bit: bool, path: &Path) -> Result<()> {
    write_atomic(path, |tmp| {
        let (w, h) = (img.width, img.height);
        let res = if sixteen_bit {
            let data: Vec<u16> = img
                .rgb
                .iter()
                .flat_map(|p| p.map(|v| (encode(v, enc) * 65535.0).round() as u16))
                .collect();
            image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(w, h, data)
                .expect("size matches")
                .save(tmp)
        } else {
            let data: Vec<u8> = img
                .rgb
                .iter()
                .flat_map(|p| p.map(|v| (encode(v, enc) * 255.0).round() as u8))
                .collect();
            image::RgbImage::from_raw(w, h, data)
                .expect("size matches")
                .save(tmp)
        };
        res.with_context(|| format!("cannot write {}", path.display()))
    })
}

/// Linear f32 RGBA; alpha is the fabric coverage of each pixel.
pub fn write_exr(img: &Image, path: &Path) -> Result<()> {
    write_atomic(path, |tmp| {
        let w = img.width as usize;
        exr::prelude::write_rgba_file(tmp, w, img.height as usize, |x, y| {
            let p = img.rgb[y * w + x];
            (p[0], p[1], p[2], img.coverage[y * w + x])
        })
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
    })
}
