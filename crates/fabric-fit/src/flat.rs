//! A flat capture without a scene file (`fabricfit fit photo.jpg --flat`): the fabric lying
//! flat, the phone held parallel above it, the flash beside the lens (docs/capture.md,
//! "A flat photo").
//!
//! The field of view comes from the photo's EXIF 35 mm equivalent focal length, else
//! [`DEFAULT_FOCAL_35MM`]. The absolute scale is what a flat photo cannot tell: the same
//! weave twice as far looks like twice the yarn density. It comes from the distance the user
//! gives (or the millimetres per pixel), else [`DEFAULT_DISTANCE_M`], and the report says
//! which numbers depend on it.

use crate::error::{FitError, Result};
use crate::exif::field_of_view_deg;
use crate::photo::{luminance, Photo};
use fabric_model::Scene;
use serde::Serialize;

/// A phone's main camera (24–28 mm equivalent on recent phones).
pub const DEFAULT_FOCAL_35MM: f64 = 26.0;
/// Where a phone focuses comfortably on a fabric and its flash still lights it evenly.
pub const DEFAULT_DISTANCE_M: f64 = 0.25;
/// Flash beside the lens.
pub const FLASH_OFFSET_M: f64 = 0.01;
/// The lattice period is looked for between these (photo pixels).
const PERIOD_PX: (f64, f64) = (2.5, 64.0);

/// The numbers that scale with the assumed distance.
pub const SCALE_DEPENDENT: [&str; 2] = ["warp.density", "weft.density"];

/// What the user says about the capture's scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FlatScale {
    /// Camera to fabric, metres.
    Distance(f64),
    /// Millimetres of fabric per photo pixel at the image centre.
    MmPerPixel(f64),
    /// Nothing given: [`DEFAULT_DISTANCE_M`].
    Unknown,
}

/// The scene made for a flat photo, and where each of its numbers came from (report.json's
/// `capture`).
#[derive(Clone, Debug, Serialize)]
pub struct FlatCapture {
    #[serde(skip)]
    pub scene: Scene,
    pub focal_35mm: f64,
    /// "exif", "given" or "default".
    pub focal_from: &'static str,
    pub distance_m: f64,
    /// "given", "mm-per-pixel" or "default".
    pub distance_from: &'static str,
    /// The photo's strongest periods along x and y (pixels), when one stands out: for a
    /// person to set the scale by (measured: choosing the distance from them did worse
    /// than the default, docs/capture.md).
    pub lattice_period_px: Option<[f64; 2]>,
    pub mm_per_pixel: f64,
    pub field_of_view_deg: f64,
    /// Parameters whose values scale with the distance.
    pub scale_dependent: Vec<&'static str>,
}

/// The flat scene for `photo`; `focal_35mm` overrides the EXIF.
pub fn flat_capture(
    photo: &Photo,
    scale: FlatScale,
    focal_35mm: Option<f64>,
) -> Result<FlatCapture> {
    let positive = |v: f64, what: &str| {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(FitError::Invalid(format!(
                "{what} must be a positive number, not {v}"
            )))
        }
    };
    let (focal, focal_from) = match (focal_35mm, photo.lens.focal_35mm) {
        (Some(f), _) => (positive(f, "the focal length")?, "given"),
        (None, Some(f)) => (f, "exif"),
        (None, None) => (DEFAULT_FOCAL_35MM, "default"),
    };
    let (w, h) = photo.original_size;
    let period = lattice_period_px(photo);
    let fov = field_of_view_deg(focal, w, h, w.min(h));
    let half_tan = (fov.to_radians() * 0.5).tan();
    // The square the fit sees spans 2·d·tan(fov/2) at distance d.
    let (distance, distance_from) = match scale {
        FlatScale::Distance(d) => (positive(d, "the distance")?, "given"),
        FlatScale::MmPerPixel(m) => {
            let m = positive(m, "the millimetres per pixel")?;
            (m * photo.side as f64 / (2000.0 * half_tan), "mm-per-pixel")
        }
        FlatScale::Unknown => (DEFAULT_DISTANCE_M, "default"),
    };
    let mm_per_pixel = 2000.0 * distance * half_tan / photo.side as f64;
    // A sample larger than the view, so the fabric fills the frame; the light's intensity
    // gives the same irradiance as the cylinder scene's flash at its 14 cm.
    let view_mm = 2000.0 * distance * half_tan * 1.5;
    let intensity = 0.025 * (distance / 0.14).powi(2);
    let scene = Scene::from_json_str(&format!(
        r#"{{"camera": {{"position": [0, 0, {distance}], "target": [0, 0, 0], "up": [0, 1, 0],
             "fov_y_deg": {fov}, "width": {s}, "height": {s}}},
            "light": {{"flash_offset": [{FLASH_OFFSET_M}, 0, 0], "intensity": {intensity}}},
            "surface": {{"type": "plane", "center": [0, 0, 0], "normal": [0, 0, 1],
             "warp_direction": [0, 1, 0], "sample_size_mm": [{view_mm}, {view_mm}]}},
            "image": {{"exposure": 1.0, "clamp": 1.0, "encoding": "srgb"}}}}"#,
        s = photo.side
    ))?;
    Ok(FlatCapture {
        scene,
        focal_35mm: focal,
        focal_from,
        distance_m: distance,
        distance_from,
        mm_per_pixel,
        field_of_view_deg: fov,
        scale_dependent: SCALE_DEPENDENT.to_vec(),
        lattice_period_px: period,
    })
}

/// The strongest periods of the photo's centre crop along x and y: the peak of each axis's
/// marginal power spectrum (Hann-windowed luminance, mean removed) between [`PERIOD_PX`].
pub fn lattice_period_px(photo: &Photo) -> Option<[f64; 2]> {
    let n = [512usize, 256]
        .into_iter()
        .find(|&n| n <= photo.side as usize)?;
    let c0 = (photo.side as usize - n) / 2;
    let hann = crate::fft::hann(n);
    let mut img: Vec<f64> = (0..n * n)
        .map(|k| luminance(photo.at((c0 + k % n) as u32, (c0 + k / n) as u32)) as f64)
        .collect();
    let mean = img.iter().sum::<f64>() / img.len() as f64;
    for (k, v) in img.iter_mut().enumerate() {
        *v = (*v - mean) * hann[k % n] * hann[k / n];
    }
    let power = crate::fft::power_spectrum_2d(&img, n);
    let peak = |along_x: bool| -> Option<f64> {
        let (k_lo, k_hi) = (
            (n as f64 / PERIOD_PX.1).ceil() as usize,
            (n as f64 / PERIOD_PX.0) as usize,
        );
        let bands: Vec<(usize, f64)> = (k_lo.max(1)..=k_hi.min(n / 2 - 1))
            .map(|k| {
                let e: f64 = (0..n)
                    .map(|o| {
                        if along_x {
                            power[o * n + k]
                        } else {
                            power[k * n + o]
                        }
                    })
                    .sum();
                (k, e)
            })
            .collect();
        let mut sorted: Vec<f64> = bands.iter().map(|b| b.1).collect();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let total: f64 = sorted.iter().sum();
        // A peak, not the largest of a flat (or empty) spectrum.
        bands
            .into_iter()
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .filter(|&(_, e)| e > 4.0 * median && e > 1e-9 * total.max(1e-300) && total > 1e-20)
            .map(|(k, _)| n as f64 / k as f64)
    };
    Some([peak(true)?, peak(false)?])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::exif::LensInfo;

    fn photo(lens: LensInfo) -> Photo {
        let mut p = Photo::from_linear(300, vec![[0.5; 3]; 300 * 300]);
        p.original_size = (400, 300);
        p.lens = lens;
        p
    }

    #[test]
    fn defaults_exif_and_given_values_are_used_and_reported() {
        let c = flat_capture(&photo(LensInfo::default()), FlatScale::Unknown, None).unwrap();
        // A uniform photo: no lattice, so the default distance.
        assert_eq!((c.focal_from, c.distance_from), ("default", "default"));
        assert_eq!(c.distance_m, DEFAULT_DISTANCE_M);
        let exif = LensInfo {
            focal_35mm: Some(52.0),
        };
        let c2 = flat_capture(&photo(exif), FlatScale::Distance(0.1), None).unwrap();
        assert_eq!((c2.focal_from, c2.distance_from), ("exif", "given"));
        // Twice the focal length: about half the field of view.
        assert!((c2.field_of_view_deg / c.field_of_view_deg - 0.5).abs() < 0.05);
        let c3 = flat_capture(&photo(exif), FlatScale::Distance(0.1), Some(26.0)).unwrap();
        assert_eq!(c3.focal_from, "given");
        assert!(flat_capture(&photo(exif), FlatScale::Distance(-1.0), None).is_err());
        assert!(flat_capture(&photo(exif), FlatScale::MmPerPixel(f64::NAN), None).is_err());
    }

    #[test]
    fn the_strongest_periods_are_found_and_reported() {
        // Stripes 8 pixels apart along x, 12 along y.
        let side = 512u32;
        let rgb = (0..side * side)
            .map(|k| {
                let (x, y) = ((k % side) as f64, (k / side) as f64);
                let v = 0.5
                    + 0.2 * (x * std::f64::consts::TAU / 8.0).sin()
                    + 0.2 * (y * std::f64::consts::TAU / 12.0).sin();
                [v as f32; 3]
            })
            .collect();
        let p = Photo::from_linear(side, rgb);
        let [px, py] = lattice_period_px(&p).unwrap();
        assert!(
            (px - 8.0).abs() < 0.2 && (py - 12.0).abs() < 0.3,
            "{px} {py}"
        );
        let c = flat_capture(&p, FlatScale::Unknown, None).unwrap();
        assert_eq!(c.lattice_period_px, Some([px, py]));
        assert_eq!(
            (c.distance_from, c.distance_m),
            ("default", DEFAULT_DISTANCE_M)
        );
        // A featureless photo has no period that stands out.
        let blank = Photo::from_linear(side, vec![[0.5; 3]; (side * side) as usize]);
        assert_eq!(lattice_period_px(&blank), None);
    }

    #[test]
    fn millimetres_per_pixel_round_trip_through_the_distance() {
        let c = flat_capture(
            &photo(LensInfo::default()),
            FlatScale::MmPerPixel(0.05),
            None,
        )
        .unwrap();
        assert!((c.mm_per_pixel - 0.05).abs() < 1e-12);
        assert_eq!(c.distance_from, "mm-per-pixel");
        // The scene's centre pixel covers that much fabric.
        let ps = c.scene.prepare().unwrap();
        let a = ps.hit(ps.ray(150.0, 150.0)).unwrap();
        let b = ps.hit(ps.ray(151.0, 150.0)).unwrap();
        assert!(((b.s_mm - a.s_mm).abs() - 0.05).abs() < 1e-4);
        // The fabric fills the view.
        assert!(ps.hit(ps.ray(0.5, 0.5)).is_some());
    }
}
