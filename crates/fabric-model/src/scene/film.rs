//! Image formation: exposure, sensor clamp, display encoding, vignetting and background.

use super::check::positive;
use crate::error::FieldError;
use serde::{Deserialize, Serialize};

/// Display encoding for 8/16-bit output.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum Encoding {
    Srgb,
    Linear,
    Gamma(f64),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageFormation {
    /// Linear multiplier on radiance.
    #[serde(default = "one")]
    pub exposure: f64,
    /// Sensor saturation: linear values are clamped to [0, clamp]; null disables.
    #[serde(default = "some_one")]
    pub clamp: Option<f64>,
    #[serde(default = "srgb")]
    pub encoding: Encoding,
    /// Gaussian vignetting: gain exp(−r²/2σ²), r in full-resolution pixels from the centre.
    #[serde(default)]
    pub vignette_sigma_px: Option<f64>,
    /// Linear value of pixels that see no fabric.
    #[serde(default)]
    pub background: [f64; 3],
}

fn one() -> f64 {
    1.0
}
fn some_one() -> Option<f64> {
    Some(1.0)
}
fn srgb() -> Encoding {
    Encoding::Srgb
}

impl Default for ImageFormation {
    fn default() -> Self {
        Self {
            exposure: 1.0,
            clamp: Some(1.0),
            encoding: Encoding::Srgb,
            vignette_sigma_px: None,
            background: [0.0; 3],
        }
    }
}

impl ImageFormation {
    pub fn validate(&self) -> Result<(), FieldError> {
        positive("image.exposure", self.exposure)?;
        if let Some(cl) = self.clamp {
            positive("image.clamp", cl)?;
        }
        if let Encoding::Gamma(g) = self.encoding {
            positive("image.encoding.gamma", g)?;
        }
        if let Some(s) = self.vignette_sigma_px {
            positive("image.vignette_sigma_px", s)?;
        }
        if self
            .background
            .iter()
            .any(|b| !(b.is_finite() && *b >= 0.0))
        {
            return Err(FieldError::new(
                "image.background",
                format!("{:?} must be non-negative", self.background),
            ));
        }
        Ok(())
    }
}
