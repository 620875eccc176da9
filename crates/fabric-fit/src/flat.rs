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
use crate::photo::Photo;
use fabric_model::Scene;
use serde::Serialize;

/// A phone's main camera (24–28 mm equivalent on recent phones).
pub const DEFAULT_FOCAL_35MM: f64 = 26.0;
/// Where a phone focuses comfortably on a fabric and its flash still lights it evenly.
pub const DEFAULT_DISTANCE_M: f64 = 0.25;
/// Flash beside the lens.
pub const FLASH_OFFSET_M: f64 = 0.01;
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
    })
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
