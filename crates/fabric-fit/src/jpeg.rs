//! A JPEG photo's compression, mirrored on the model's texture crop.
//!
//! JPEG quantises each 8×8 block's DCT coefficients, the fine ones hardest, so a JPEG photo
//! has less energy in some high-frequency bands and ringing in others. Left out of the
//! loss, that difference is a bias the fit removes by changing the fabric: on a held-out
//! render saved at quality 92, the truth's texture term was 0.00271 against 0.00004 for the
//! same render saved as PNG, and the fit's answer won (docs/results.md, "JPEG mirrored").
//! So where the photo is a JPEG, the model's crop goes through the same encoder at the
//! photo's quality, on the photo's block grid, before its band energies are taken.
//!
//! The quality is read from the file's luminance quantisation table (the libjpeg scaling of
//! the standard table of ITU-T T.81 Annex K, which our own `render -o x.jpg` and most
//! cameras use); a phone's own tables and chroma subsampling make the mirror approximate.

use fabric_data::image_io::{decode, encode, jpeg_round_trip, Rgb8};
use fabric_model::scene::Encoding;
use serde::Serialize;

/// The luminance quantisation table of ITU-T T.81 Annex K (quality 50).
const STANDARD_LUMINANCE: [u32; 64] = [
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69, 56,
    14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113,
    92, 49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99,
];

/// What the fit knows of a JPEG photo's compression.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct JpegGrid {
    /// The quality (1–100) its luminance table corresponds to.
    pub quality: u8,
    /// The fit's square's top-left corner in the file, modulo the 8-pixel block.
    pub origin: [u32; 2],
}

/// The quality of a JPEG file's first luminance table (table 0), by the libjpeg scaling
/// (a table's sum over the standard's, ×100, is 5000/q below quality 50 and 200 − 2q
/// above); `None` where the bytes are not a JPEG or hold no table before the scan.
pub fn quality_of(bytes: &[u8]) -> Option<u8> {
    if bytes.get(..2)? != [0xFF, 0xD8] {
        return None;
    }
    let mut i = 2;
    while i + 4 <= bytes.len() {
        if bytes[i] != 0xFF {
            return None;
        }
        let marker = bytes[i + 1];
        if marker == 0xFF {
            i += 1; // fill byte
            continue;
        }
        if marker == 0x01 || (0xD0..=0xD8).contains(&marker) {
            i += 2;
            continue;
        }
        if marker == 0xDA || marker == 0xD9 {
            return None;
        }
        let len = u16::from_be_bytes([bytes[i + 2], bytes[i + 3]]) as usize;
        let segment = bytes.get(i + 4..i + 2 + len)?;
        if marker == 0xDB {
            let mut j = 0;
            while j < segment.len() {
                let (precision, table) = (segment[j] >> 4, segment[j] & 0x0F);
                j += 1;
                let size = if precision == 0 { 64 } else { 128 };
                let values = segment.get(j..j + size)?;
                if table == 0 {
                    let sum: u32 = if precision == 0 {
                        values.iter().map(|&v| v as u32).sum()
                    } else {
                        values
                            .chunks_exact(2)
                            .map(|c| u16::from_be_bytes([c[0], c[1]]) as u32)
                            .sum()
                    };
                    let scale = 100.0 * sum as f64 / STANDARD_LUMINANCE.iter().sum::<u32>() as f64;
                    let q = if scale <= 100.0 {
                        (200.0 - scale) / 2.0
                    } else {
                        5000.0 / scale
                    };
                    return Some(q.round().clamp(1.0, 100.0) as u8);
                }
                j += size;
            }
        }
        i += 2 + len;
    }
    None
}

/// An n×n crop of linear values (row-major) at `gain`, as the photo's encoding and JPEG
/// would leave it, back in the crop's own units (÷ gain). `phase`: where the crop's first
/// pixel falls in its 8×8 block; the rows and columns padded onto the blocks at the
/// crop's border repeat its edge (the photo has its neighbours there: the Hann window of
/// the texture bands makes that border count little).
pub fn round_trip(
    v: &[[f64; 3]],
    n: usize,
    gain: f64,
    phase: [usize; 2],
    quality: u8,
    encoding: Encoding,
) -> Vec<[f64; 3]> {
    let (px, py) = (phase[0] % 8, phase[1] % 8);
    let (w, h) = ((px + n).div_ceil(8) * 8, (py + n).div_ceil(8) * 8);
    let mut data = vec![0u8; w * h * 3];
    for y in 0..h {
        let sy = y.saturating_sub(py).min(n - 1);
        for x in 0..w {
            let sx = x.saturating_sub(px).min(n - 1);
            let p = v[sy * n + sx];
            for c in 0..3 {
                let e = encode((gain * p[c]) as f32, encoding);
                data[(y * w + x) * 3 + c] = (e * 255.0).round() as u8;
            }
        }
    }
    let img = Rgb8 {
        width: w as u32,
        height: h as u32,
        data,
    };
    let out = jpeg_round_trip(&img, quality);
    let lut: Vec<f64> = (0..256)
        .map(|k| decode(k as f32 / 255.0, encoding) as f64 / gain)
        .collect();
    (0..n * n)
        .map(|k| {
            let (x, y) = (k % n + px, k / n + py);
            let at = (y * w + x) * 3;
            [0, 1, 2].map(|c| lut[out.data[at + c] as usize])
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jpeg_bytes(quality: u8) -> Vec<u8> {
        use image::ImageEncoder;
        let (w, h) = (32u32, 24u32);
        let data: Vec<u8> = (0..w * h * 3).map(|k| (k * 37 % 251) as u8).collect();
        let mut bytes = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
            .write_image(&data, w, h, image::ExtendedColorType::Rgb8)
            .unwrap();
        bytes
    }

    /// The quality our own encoder wrote comes back from its table.
    #[test]
    fn reads_the_quality_of_its_own_encoder() {
        for q in [30u8, 50, 75, 92, 97] {
            let got = quality_of(&jpeg_bytes(q)).expect("a table");
            assert!((got as i32 - q as i32).abs() <= 1, "{q} → {got}");
        }
        assert_eq!(quality_of(b"\x89PNG\r\n\x1a\n"), None);
        assert_eq!(quality_of(&[0xFF, 0xD8, 0xFF]), None);
    }

    /// A flat crop passes unchanged (to the 8-bit step); a textured one changes, but keeps
    /// its mean.
    #[test]
    fn the_round_trip_keeps_flat_crops_and_means() {
        let n = 32;
        let flat = vec![[0.2, 0.4, 0.1]; n * n];
        let out = round_trip(&flat, n, 1.0, [3, 5], 92, Encoding::Srgb);
        for (a, b) in flat.iter().zip(&out) {
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 0.01, "{a:?} {b:?}");
            }
        }
        let textured: Vec<[f64; 3]> = (0..n * n)
            .map(|k| {
                let v = if (k % n + k / n) % 2 == 0 { 0.8 } else { 0.05 };
                [v, 0.5 * v, 0.2]
            })
            .collect();
        let out = round_trip(&textured, n, 1.0, [0, 0], 50, Encoding::Srgb);
        let diff: f64 = textured
            .iter()
            .zip(&out)
            .map(|(a, b)| (a[0] - b[0]).abs())
            .sum::<f64>()
            / (n * n) as f64;
        assert!(
            diff > 0.01,
            "a checkerboard survives quality 50 untouched: {diff}"
        );
        let mean = |v: &[[f64; 3]]| v.iter().map(|p| p[1]).sum::<f64>() / v.len() as f64;
        assert!((mean(&textured) - mean(&out)).abs() < 0.02);
    }
}
