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
use crate::weave_family::{read_weave_family, WeaveFamily, WeaveReading};
use crate::yarn_lattice::{lattice_of, welch_of, YarnLattice};
use fabric_model::params::PatternSpec;
use fabric_model::yarn::MM_PER_INCH;
use fabric_model::Scene;
use serde::Serialize;

/// A phone's main camera (24–28 mm equivalent on recent phones).
pub const DEFAULT_FOCAL_35MM: f64 = 26.0;
/// Where a phone focuses comfortably on a fabric and its flash still lights it evenly.
pub const DEFAULT_DISTANCE_M: f64 = 0.25;
/// Flash beside the lens.
pub const FLASH_OFFSET_M: f64 = 0.01;
/// Where the photo's yarn lattice is found and the default distance would put its
/// densities outside the model's range (Table 2's 45–335 yarns/inch), the camera is placed
/// where the lattice reads this many yarns per inch (the range's geometric middle).
pub const NOMINAL_DENSITY: f64 = 123.0;
/// The model's densities (Table 2's range, yarns per inch: the density targets' span).
fn density_range() -> (f64, f64) {
    use fabric_model::param_table::{index_of, Quantity, System, CONTINUOUS};
    let t = CONTINUOUS[index_of(System::Warp, Quantity::Density)]
        .target
        .expect("the density is a network target");
    (t.lo, t.hi)
}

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
    /// "given", "mm-per-pixel", "default" or "yarn lattice" (no scale given, and the
    /// default distance would put the found lattice outside the model's densities: placed
    /// where it reads [`NOMINAL_DENSITY`]).
    pub distance_from: &'static str,
    /// The photo's yarn pitch along x and y in pixels, with each one's prominence
    /// (`yarn_lattice.rs`); `lattice_found` says whether both stand out.
    pub yarn_lattice: Option<YarnLattice>,
    pub lattice_found: bool,
    /// The weave family the spectrum reads at the found lattice (`weave_family.rs`), and
    /// whether it stands out enough to choose the fit's candidates by.
    pub weave: Option<WeaveReading>,
    pub weave_read: bool,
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
    let spectrum = welch_of(photo);
    let lattice = spectrum.as_ref().map(lattice_of);
    let found_lattice = lattice.filter(|l| l.found());
    let weave = match (&spectrum, &found_lattice) {
        (Some((power, n)), Some(l)) => read_weave_family(power, *n, l),
        _ => None,
    };
    let fov = field_of_view_deg(focal, w, h, w.min(h));
    let half_tan = (fov.to_radians() * 0.5).tan();
    // The square the fit sees spans 2·d·tan(fov/2) at distance d.
    let (distance, distance_from) = match scale {
        FlatScale::Distance(d) => (positive(d, "the distance")?, "given"),
        FlatScale::MmPerPixel(m) => {
            let m = positive(m, "the millimetres per pixel")?;
            (m * photo.side as f64 / (2000.0 * half_tan), "mm-per-pixel")
        }
        FlatScale::Unknown => match found_lattice {
            Some(l) => lattice_distance(l.period_px, photo.side, half_tan),
            None => (DEFAULT_DISTANCE_M, "default"),
        },
    };
    let mm_per_pixel = 2000.0 * distance * half_tan / photo.side as f64;
    // A sample larger than the view, so the fabric fills the frame; the light's intensity
    // gives the same irradiance as the cylinder scene's flash at its 14 cm.
    let view_mm = 2000.0 * distance * half_tan * 1.5;
    let intensity = 0.025 * (distance / 0.14).powi(2);
    // Placed by its yarn lattice, the capture's scale is unknown: the whole capture is scaled
    // (flash offset with the distance), so the photo's angles stay a phone's at 25 cm and
    // only the fabric's size changes. A distance the user gives is a real one.
    let flash = if distance_from == "yarn lattice" {
        FLASH_OFFSET_M * distance / DEFAULT_DISTANCE_M
    } else {
        FLASH_OFFSET_M
    };
    let scene = Scene::from_json_str(&format!(
        r#"{{"camera": {{"position": [0, 0, {distance}], "target": [0, 0, 0], "up": [0, 1, 0],
             "fov_y_deg": {fov}, "width": {s}, "height": {s}}},
            "light": {{"flash_offset": [{flash}, 0, 0], "intensity": {intensity}}},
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
        yarn_lattice: lattice,
        lattice_found: found_lattice.is_some(),
        weave_read: weave.as_ref().is_some_and(|w| w.is_read()),
        weave,
    })
}

impl FlatCapture {
    /// The densities (warp, weft) the found yarn lattice reads at this capture's scale:
    /// warps run along the image's y, so their pitch is the x period.
    pub fn lattice_densities(&self) -> Option<[f64; 2]> {
        let l = self.yarn_lattice.filter(|_| self.lattice_found)?;
        Some(l.period_px.map(|p| MM_PER_INCH / (p * self.mm_per_pixel)))
    }

    /// The draft the spectrum reads, where its family is read and its repeat is none of the
    /// family's built-ins (a 3- or 8-end twill, a 7- or 8-end satin).
    pub fn weave_draft(&self) -> Option<Vec<Vec<u8>>> {
        let w = self.weave.as_ref().filter(|_| self.weave_read)?;
        let built_in = w.family.builtins().any(|b| {
            PatternSpec::Builtin(b)
                .compile()
                .is_ok_and(|p| p.warps() == w.repeat)
        });
        (!built_in).then(|| w.draft.clone())
    }

    /// The weave family the spectrum reads, where it stands out.
    pub fn weave_family(&self) -> Option<WeaveFamily> {
        self.weave
            .as_ref()
            .filter(|_| self.weave_read)
            .map(|w| w.family)
    }
}

/// The distance for a photo of unknown scale whose yarn lattice was found: the default,
/// unless it would put a density outside the model's range; then where the lattice reads
/// [`NOMINAL_DENSITY`] (geometric mean of the two axes).
fn lattice_distance(period_px: [f64; 2], side: u32, half_tan: f64) -> (f64, &'static str) {
    let mm_per_px = |d: f64| 2000.0 * d * half_tan / side as f64;
    let density = |p: f64, d: f64| MM_PER_INCH / (p * mm_per_px(d));
    let (lo, hi) = density_range();
    let in_range = period_px
        .iter()
        .all(|&p| (lo..=hi).contains(&density(p, DEFAULT_DISTANCE_M)));
    if in_range {
        return (DEFAULT_DISTANCE_M, "default");
    }
    let pitch = (period_px[0] * period_px[1]).sqrt();
    let m = MM_PER_INCH / (NOMINAL_DENSITY * pitch);
    (m * side as f64 / (2000.0 * half_tan), "yarn lattice")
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
    fn a_found_lattice_out_of_the_models_range_sets_the_distance() {
        // Yarns 8 pixels apart along x, 12 along y: at the default 25 cm, 5–7 yarns per inch.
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
        let c = flat_capture(&p, FlatScale::Unknown, None).unwrap();
        let l = c.yarn_lattice.unwrap();
        assert!(c.lattice_found);
        assert!(
            (l.period_px[0] - 8.0).abs() < 0.2 && (l.period_px[1] - 12.0).abs() < 0.3,
            "{l:?}"
        );
        assert_eq!(c.distance_from, "yarn lattice");
        let density = |p: f64| MM_PER_INCH / (p * c.mm_per_pixel);
        let mean = (density(l.period_px[0]) * density(l.period_px[1])).sqrt();
        assert!((mean / NOMINAL_DENSITY - 1.0).abs() < 1e-9, "{mean}");
        // A distance the user gives wins.
        let given = flat_capture(&p, FlatScale::Distance(0.25), None).unwrap();
        assert_eq!((given.distance_from, given.distance_m), ("given", 0.25));
        // A featureless photo has no lattice: the default distance.
        let blank = Photo::from_linear(side, vec![[0.5; 3]; (side * side) as usize]);
        let c = flat_capture(&blank, FlatScale::Unknown, None).unwrap();
        assert!(!c.lattice_found);
        assert_eq!(
            (c.distance_from, c.distance_m),
            ("default", DEFAULT_DISTANCE_M)
        );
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
