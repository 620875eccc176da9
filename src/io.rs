//! Files in and out: reading inputs with clear errors, writing outputs atomically.

use anyhow::{bail, Context, Result};
use fabric_data::image_io;
use fabric_model::scene::Encoding;
use fabric_model::{FabricParams, Image, Scene};
use std::path::{Path, PathBuf};

pub fn read_text(path: &Path, what: &str) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read {what} {}", path.display()))
}

pub fn read_params(path: &Path) -> Result<FabricParams> {
    let text = read_text(path, "parameter file")?;
    FabricParams::from_json_str(&text).with_context(|| path.display().to_string())
}

pub fn read_scene(path: Option<&Path>) -> Result<Scene> {
    match path {
        None => Ok(Scene::default_cylinder()),
        Some(p) => {
            let text = read_text(p, "scene file")?;
            Scene::from_json_str(&text).with_context(|| p.display().to_string())
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImageFormat {
    Png,
    Exr,
    /// 8-bit display-encoded, quality 92: what a phone writes.
    Jpeg,
}

/// The output format from the file name; refused before any work is done.
pub fn output_format(path: &Path) -> Result<ImageFormat> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if [".png", ".exr", ".jpg", ".jpeg"].contains(&name.to_ascii_lowercase().as_str()) {
        bail!(
            "output file {} has no name before its extension: use, for example, out{name}",
            path.display()
        );
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("png") => Ok(ImageFormat::Png),
        Some("exr") => Ok(ImageFormat::Exr),
        Some("jpg") | Some("jpeg") => Ok(ImageFormat::Jpeg),
        _ => bail!(
            "unsupported output file {}: use .png, .jpg or .exr",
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

/// The folder a path lives in (`.` for a bare name).
pub fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

pub fn write_png(img: &Image, enc: Encoding, sixteen_bit: bool, path: &Path) -> Result<()> {
    let bytes = image_io::png_bytes(img, enc, sixteen_bit)?;
    Ok(image_io::write_bytes_atomic(path, &bytes)?)
}

/// Display-encoded 8-bit JPEG at quality 92 (a phone's photo).
pub fn write_jpeg(img: &Image, enc: Encoding, path: &Path) -> Result<()> {
    use image::ImageEncoder;
    let data: Vec<u8> = img
        .rgb
        .iter()
        .flat_map(|p| p.map(|v| (image_io::encode(v, enc) * 255.0).round() as u8))
        .collect();
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 92)
        .write_image(&data, img.width, img.height, image::ExtendedColorType::Rgb8)
        .context("cannot encode JPEG")?;
    Ok(image_io::write_bytes_atomic(path, &bytes)?)
}

/// Linear f32 RGBA; alpha is the fabric coverage of each pixel. Blocks are compressed and
/// written in increasing order on one thread, so the same render gives the same bytes.
pub fn write_exr(img: &Image, path: &Path) -> Result<()> {
    use exr::prelude::{Image as ExrImage, LineOrder, SpecificChannels, Vec2, WritableImage};
    let w = img.width as usize;
    let channels = SpecificChannels::rgba(|Vec2(x, y): Vec2<usize>| {
        let p = img.rgb[y * w + x];
        (p[0], p[1], p[2], img.coverage[y * w + x])
    });
    let mut exr_image = ExrImage::from_channels((w, img.height as usize), channels);
    exr_image.layer_data.encoding.line_order = LineOrder::Increasing;
    Ok(image_io::write_atomic(path, |tmp| {
        exr_image
            .write()
            .non_parallel()
            .to_file(tmp)
            .map_err(|e| fabric_data::DataError::file(path, format!("cannot write EXR: {e}")))
    })?)
}

/// A linear EXR's first layer as an image: RGB, and alpha as coverage (1 where absent).
pub fn read_exr(path: &Path) -> Result<Image> {
    use exr::prelude::{read_first_rgba_layer_from_file, Vec2};
    if !path.is_file() {
        bail!("cannot read {}: no such file", path.display());
    }
    let img = read_first_rgba_layer_from_file(
        path,
        |res: Vec2<usize>, _| Image {
            width: res.0 as u32,
            height: res.1 as u32,
            rgb: vec![[0.0; 3]; res.0 * res.1],
            coverage: vec![1.0; res.0 * res.1],
        },
        |img: &mut Image, Vec2(x, y), (r, g, b, a): (f32, f32, f32, f32)| {
            let i = y * img.width as usize + x;
            img.rgb[i] = [r, g, b];
            img.coverage[i] = a;
        },
    )
    .map_err(|e| anyhow::anyhow!("cannot read {} as EXR: {e}", path.display()))?;
    Ok(img.layer_data.channel_data.pixels)
}

/// An 8-bit RGB image (a plot) as PNG, atomically.
pub fn write_rgb_png(img: &image::RgbImage, path: &Path) -> Result<()> {
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )
        .context("cannot encode PNG")?;
    Ok(image_io::write_bytes_atomic(path, &bytes)?)
}
