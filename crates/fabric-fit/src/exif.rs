//! The few EXIF fields a flat capture needs, read from the raw EXIF block (a TIFF structure)
//! that the image decoder hands over: the 35 mm equivalent focal length (tag 0xA405), else
//! the focal length (0x920A) with the focal-plane resolution (0xA20E, 0xA210) and the image
//! width (0xA002), which give the sensor width.

/// What a photo's EXIF says about its lens, when it says anything.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LensInfo {
    /// Focal length in 35 mm equivalent millimetres (36 × 24 mm frame).
    pub focal_35mm: Option<f64>,
}

/// The diagonal of the 36 × 24 mm frame that "35 mm equivalent" refers to.
pub const FULL_FRAME_DIAGONAL_MM: f64 = 43.266_615_305_567_875;

struct Tiff<'a> {
    b: &'a [u8],
    le: bool,
}

impl Tiff<'_> {
    fn u16(&self, at: usize) -> Option<u16> {
        let s = self.b.get(at..at + 2)?;
        Some(if self.le {
            u16::from_le_bytes([s[0], s[1]])
        } else {
            u16::from_be_bytes([s[0], s[1]])
        })
    }

    fn u32(&self, at: usize) -> Option<u32> {
        let s = self.b.get(at..at + 4)?;
        let a = [s[0], s[1], s[2], s[3]];
        Some(if self.le {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        })
    }

    /// Entries of the IFD at `offset`: (tag, type, count, value-or-offset position).
    fn entries(&self, offset: usize) -> Vec<(u16, u16, u32, usize)> {
        let Some(n) = self.u16(offset) else {
            return Vec::new();
        };
        (0..n as usize)
            .filter_map(|i| {
                let e = offset + 2 + 12 * i;
                Some((self.u16(e)?, self.u16(e + 2)?, self.u32(e + 4)?, e + 8))
            })
            .collect()
    }

    /// A SHORT, LONG or RATIONAL value as a number.
    fn number(&self, kind: u16, at: usize) -> Option<f64> {
        match kind {
            3 => self.u16(at).map(f64::from),
            4 => self.u32(at).map(f64::from),
            5 => {
                let off = self.u32(at)? as usize;
                let (n, d) = (self.u32(off)?, self.u32(off + 4)?);
                (d != 0).then(|| n as f64 / d as f64)
            }
            _ => None,
        }
    }
}

/// Read [`LensInfo`] from a raw EXIF block (starting at the TIFF header, with or without the
/// "Exif\0\0" prefix). Anything malformed reads as "not given".
pub fn lens_info(exif: &[u8]) -> LensInfo {
    let b = exif.strip_prefix(b"Exif\0\0").unwrap_or(exif);
    let le = match b.get(0..2) {
        Some(b"II") => true,
        Some(b"MM") => false,
        _ => return LensInfo::default(),
    };
    let t = Tiff { b, le };
    let Some(ifd0) = t.u32(4) else {
        return LensInfo::default();
    };
    let Some(exif_ifd) = t
        .entries(ifd0 as usize)
        .into_iter()
        .find(|e| e.0 == 0x8769)
        .and_then(|e| t.u32(e.3))
    else {
        return LensInfo::default();
    };
    let mut focal_35 = None;
    let mut focal = None;
    let (mut res_x, mut unit, mut width) = (None, None, None);
    for (tag, kind, _count, at) in t.entries(exif_ifd as usize) {
        match tag {
            0xA405 => focal_35 = t.number(kind, at).filter(|&f| f > 0.0),
            0x920A => focal = t.number(kind, at).filter(|&f| f > 0.0),
            0xA20E => res_x = t.number(kind, at).filter(|&r| r > 0.0),
            0xA210 => unit = t.number(kind, at),
            0xA002 => width = t.number(kind, at).filter(|&w| w > 0.0),
            _ => {}
        }
    }
    // Sensor width from the focal-plane resolution (pixels per inch or per cm).
    let from_sensor = || -> Option<f64> {
        let mm_per_unit = match unit? as u32 {
            2 => 25.4,
            3 => 10.0,
            4 => 1.0,
            _ => return None,
        };
        let sensor_w = width? / res_x? * mm_per_unit;
        // The sensor's width against the full frame's 36 mm (a 3:2 frame; close enough for
        // the 4:3 phones, whose 35 mm equivalents are defined on the diagonal, see fov).
        Some(focal? * 36.0 / sensor_w)
    };
    LensInfo {
        focal_35mm: focal_35.or_else(from_sensor),
    }
}

/// The field of view (degrees) across `side_px` pixels of a `width_px × height_px` photo
/// taken at a 35 mm equivalent focal length: "equivalent" matches the diagonals.
pub fn field_of_view_deg(focal_35mm: f64, width_px: u32, height_px: u32, side_px: u32) -> f64 {
    let diag_px = ((width_px as f64).powi(2) + (height_px as f64).powi(2)).sqrt();
    let side_mm = FULL_FRAME_DIAGONAL_MM * side_px as f64 / diag_px;
    2.0 * (side_mm / (2.0 * focal_35mm)).atan().to_degrees()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little-endian EXIF block: IFD0 with the Exif pointer, the Exif IFD with `entries`.
    fn exif_le(entries: &[(u16, u16, u32, u32)], rationals: &[(u32, u32)]) -> Vec<u8> {
        let mut b = b"II".to_vec();
        b.extend_from_slice(&42u16.to_le_bytes());
        b.extend_from_slice(&8u32.to_le_bytes());
        // IFD0 at 8: one entry (ExifIFD pointer), next-IFD 0.
        let exif_at = 8 + 2 + 12 + 4;
        b.extend_from_slice(&1u16.to_le_bytes());
        b.extend_from_slice(&0x8769u16.to_le_bytes());
        b.extend_from_slice(&4u16.to_le_bytes());
        b.extend_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&(exif_at as u32).to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        let data_at = exif_at + 2 + 12 * entries.len() + 4;
        b.extend_from_slice(&(entries.len() as u16).to_le_bytes());
        let mut r = 0;
        for &(tag, kind, count, value) in entries {
            b.extend_from_slice(&tag.to_le_bytes());
            b.extend_from_slice(&kind.to_le_bytes());
            b.extend_from_slice(&count.to_le_bytes());
            if kind == 5 {
                b.extend_from_slice(&((data_at + 8 * r) as u32).to_le_bytes());
                r += 1;
            } else {
                b.extend_from_slice(&value.to_le_bytes());
            }
        }
        b.extend_from_slice(&0u32.to_le_bytes());
        for &(n, d) in rationals {
            b.extend_from_slice(&n.to_le_bytes());
            b.extend_from_slice(&d.to_le_bytes());
        }
        b
    }

    #[test]
    fn reads_the_35mm_focal_length() {
        let b = exif_le(&[(0xA405, 3, 1, 26)], &[]);
        assert_eq!(lens_info(&b).focal_35mm, Some(26.0));
        let mut prefixed = b"Exif\0\0".to_vec();
        prefixed.extend_from_slice(&b);
        assert_eq!(lens_info(&prefixed).focal_35mm, Some(26.0));
    }

    #[test]
    fn falls_back_to_focal_length_and_sensor_size() {
        // 4.25 mm lens, 4000 px across at 5000 px/cm: a 8 mm wide sensor → 19.1 mm equivalent.
        let b = exif_le(
            &[
                (0x920A, 5, 1, 0),
                (0xA20E, 5, 1, 0),
                (0xA210, 3, 1, 3),
                (0xA002, 4, 1, 4000),
            ],
            &[(425, 100), (5000, 1)],
        );
        let f = lens_info(&b).focal_35mm.unwrap();
        assert!((f - 4.25 * 36.0 / 8.0).abs() < 1e-9, "{f}");
    }

    #[test]
    fn malformed_blocks_say_nothing() {
        for b in [
            &b""[..],
            b"II",
            b"XX*\0\x08\0\0\0",
            &[0x49, 0x49, 42, 0, 200, 0, 0, 0][..],
        ] {
            assert_eq!(lens_info(b), LensInfo::default());
        }
        let truncated = exif_le(&[(0xA405, 3, 1, 26)], &[]);
        assert_eq!(lens_info(&truncated[..20]), LensInfo::default());
    }

    #[test]
    fn field_of_view_of_a_phone_main_camera() {
        // 26 mm equivalent, 4:3 photo, the short side: 43.27·0.6 = 25.96 mm → 53.0°.
        let fov = field_of_view_deg(26.0, 4000, 3000, 3000);
        assert!((fov - 53.0).abs() < 0.1, "{fov}");
    }
}
