//! The fabric parameter set (`params.json`): serde, versioned, strictly validated.
//!
//! Accepted ranges are wider than the paper's Table 2 sampling ranges (they cover real
//! fabrics), but never include values the model cannot render.

use crate::error::{FieldError, ModelError};
use crate::pattern::{BuiltinPattern, WeavePattern, YarnKind};
use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

pub const SCHEMA_VERSION: u32 = 1;

/// An inclusive range of accepted values, shared by validation, docs and the sampler.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    pub min: f64,
    pub max: f64,
}

impl Range {
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }
    pub fn contains(&self, v: f64) -> bool {
        v.is_finite() && v >= self.min && v <= self.max
    }
}

/// Yarns per inch. Below 5 a yarn is wider than 5 mm; above 1000, finer than any loom.
pub const DENSITY_RANGE: Range = Range::new(5.0, 1000.0);
/// Microflake roughness α. Zero is a singular (delta) distribution, so it is refused.
pub const ROUGHNESS_RANGE: Range = Range::new(1e-3, 1.0);
/// Albedos k_d and k_s per channel.
pub const ALBEDO_RANGE: Range = Range::new(0.0, 1.0);
/// Heightfield scale β (Table 2 samples 0.1..2; 0 is a flat yarn).
pub const HEIGHTFIELD_RANGE: Range = Range::new(0.0, 10.0);
/// Largest yarn inclination u_max at a float's ends, in degrees.
pub const INCLINATION_RANGE: Range = Range::new(0.0, 80.0);
/// Blend weight w between normal-mapped and plain Lambertian diffuse.
pub const BLEND_RANGE: Range = Range::new(0.0, 1.0);
/// Optical thickness Tρ of the microflake layer.
pub const OPTICAL_THICKNESS_RANGE: Range = Range::new(0.0, 1000.0);
/// Noise level Q.
pub const MAX_NOISE_LEVEL: u32 = 10;

pub const DEFAULT_DIFFUSE_BLEND: f64 = 0.5;
pub const DEFAULT_NOISE_LEVEL: u32 = 0;
pub const DEFAULT_OPTICAL_THICKNESS: f64 = 2.0;
pub const DEFAULT_MAX_INCLINATION_DEG: f64 = 30.0;

/// The weave: a built-in name or any draft matrix.
#[derive(Clone, Debug, PartialEq)]
pub enum PatternSpec {
    Builtin(BuiltinPattern),
    Draft(Vec<Vec<u8>>),
}

impl PatternSpec {
    /// The built-in name, or "draft" for a custom draft.
    pub fn name(&self) -> &'static str {
        match self {
            PatternSpec::Builtin(b) => b.name(),
            PatternSpec::Draft(_) => "draft",
        }
    }

    pub fn compile(&self) -> Result<WeavePattern, ModelError> {
        match self {
            PatternSpec::Builtin(p) => Ok(WeavePattern::builtin(*p)),
            PatternSpec::Draft(d) => WeavePattern::from_draft(d),
        }
    }
}

impl Serialize for PatternSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            PatternSpec::Builtin(p) => s.serialize_str(p.name()),
            PatternSpec::Draft(d) => {
                use serde::ser::SerializeMap;
                let mut m = s.serialize_map(Some(1))?;
                m.serialize_entry("draft", d)?;
                m.end()
            }
        }
    }
}

impl<'de> Deserialize<'de> for PatternSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Draft {
            draft: Vec<Vec<u8>>,
        }
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Name(String),
            Draft(Draft),
        }
        let names: Vec<&str> = BuiltinPattern::ALL.iter().map(|p| p.name()).collect();
        match Raw::deserialize(d).map_err(|_| {
            D::Error::custom(format!(
                "expected one of {} or {{\"draft\": [[1,0],[0,1]]}} (rows of 0/1 entries)",
                names.join(", ")
            ))
        })? {
            Raw::Name(n) => BuiltinPattern::from_name(&n)
                .map(PatternSpec::Builtin)
                .ok_or_else(|| {
                    D::Error::custom(format!(
                        "unknown pattern \"{n}\"; expected one of {}",
                        names.join(", ")
                    ))
                }),
            Raw::Draft(Draft { draft }) => Ok(PatternSpec::Draft(draft)),
        }
    }
}

/// Parameters of one yarn system (warp or weft).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct YarnParams {
    /// Yarns per inch; the pitch is 25.4 / density mm.
    pub density: f64,
    /// Microflake roughness α.
    pub roughness: f64,
    /// Diffuse albedo k_d (linear RGB).
    pub diffuse: [f64; 3],
    /// Microflake reflectance k_s (linear RGB).
    pub specular: [f64; 3],
    /// Heightfield scale β.
    pub heightfield_scale: f64,
    /// Largest inclination u_max at a float's ends, degrees.
    #[serde(default = "default_inclination")]
    pub max_inclination: f64,
}

fn default_inclination() -> f64 {
    DEFAULT_MAX_INCLINATION_DEG
}
fn default_blend() -> f64 {
    DEFAULT_DIFFUSE_BLEND
}
fn default_thickness() -> f64 {
    DEFAULT_OPTICAL_THICKNESS
}

/// One complete parameter set of the fabric model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FabricParams {
    pub schema_version: u32,
    pub pattern: PatternSpec,
    pub warp: YarnParams,
    pub weft: YarnParams,
    /// w: weight of the normal-mapped diffuse term.
    #[serde(default = "default_blend")]
    pub diffuse_blend: f64,
    /// Q, integer 0..=10 (read as i64 so that a negative value gets a range error).
    #[serde(default)]
    pub noise_level: i64,
    /// Tρ of Eq. 2.
    #[serde(default = "default_thickness")]
    pub optical_thickness: f64,
}

fn check(errors: &mut Vec<FieldError>, field: String, v: f64, r: Range) {
    if !r.contains(v) {
        errors.push(FieldError::new(
            field,
            format!("{v} is out of range [{}, {}]", r.min, r.max),
        ));
    }
}

use crate::param_table::CONTINUOUS;
pub use crate::param_table::{CONTINUOUS_COUNT, CONTINUOUS_NAMES, YARN_PARAM_COUNT};

impl FabricParams {
    /// Parse and validate a `params.json` document.
    pub fn from_json_str(text: &str) -> Result<Self, ModelError> {
        let p: FabricParams = crate::json::parse(
            text,
            "a parameter file",
            &[
                ("camera", "a scene file"),
                ("count", "a dataset description"),
            ],
        )
        .map_err(|e| ModelError::Params(vec![e]))?;
        p.validate().map_err(ModelError::Params)?;
        Ok(p)
    }

    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("parameters serialise")
    }

    /// Every problem with the values, each naming its field, value and allowed range.
    pub fn validate(&self) -> Result<(), Vec<FieldError>> {
        let mut errors = Vec::new();
        if self.schema_version != SCHEMA_VERSION {
            errors.push(FieldError {
                field: "schema_version".into(),
                message: format!(
                    "{} is not supported (this build reads version {SCHEMA_VERSION})",
                    self.schema_version
                ),
            });
        }
        if let Err(e) = self.pattern.compile() {
            errors.push(FieldError::new("pattern.draft", e.to_string()));
        }
        for spec in &CONTINUOUS {
            check(&mut errors, spec.name.into(), spec.get(self), spec.valid);
        }
        if !(0..=MAX_NOISE_LEVEL as i64).contains(&self.noise_level) {
            errors.push(FieldError {
                field: "noise_level".into(),
                message: format!(
                    "{} is out of range 0..={MAX_NOISE_LEVEL} (an integer)",
                    self.noise_level
                ),
            });
        }
        if errors.is_empty() {
            Ok(())
        } else {
            Err(errors)
        }
    }

    pub fn yarn(&self, kind: YarnKind) -> &YarnParams {
        match kind {
            YarnKind::Warp => &self.warp,
            YarnKind::Weft => &self.weft,
        }
    }

    pub fn noise_level(&self) -> u32 {
        self.noise_level.clamp(0, MAX_NOISE_LEVEL as i64) as u32
    }

    /// The continuous parameters as a flat vector, ordered as [`CONTINUOUS_NAMES`].
    pub fn continuous(&self) -> [f64; CONTINUOUS_COUNT] {
        CONTINUOUS.map(|spec| spec.get(self))
    }

    /// Replace the continuous parameters (the inverse of [`Self::continuous`]).
    pub fn set_continuous(&mut self, v: &[f64; CONTINUOUS_COUNT]) {
        for (spec, &x) in CONTINUOUS.iter().zip(v) {
            spec.set(self, x);
        }
    }

    /// A parameter set with every continuous parameter at its documented default
    /// (`param_table::CONTINUOUS`), no noise, and the given pattern.
    pub fn defaults(pattern: PatternSpec) -> Self {
        let yarn = YarnParams {
            density: 0.0,
            roughness: 0.0,
            diffuse: [0.0; 3],
            specular: [0.0; 3],
            heightfield_scale: 0.0,
            max_inclination: 0.0,
        };
        let mut p = Self {
            schema_version: SCHEMA_VERSION,
            pattern,
            warp: yarn.clone(),
            weft: yarn,
            diffuse_blend: 0.0,
            noise_level: DEFAULT_NOISE_LEVEL as i64,
            optical_thickness: 0.0,
        };
        p.set_continuous(&CONTINUOUS.map(|spec| spec.default));
        p
    }

    /// The issue's reference parameter set (a twill), handy for tests and docs.
    pub fn example_twill() -> Self {
        Self::from_json_str(
            r#"{"schema_version": 1, "pattern": "twill",
                "warp": {"density": 120.0, "roughness": 0.25, "diffuse": [0.6, 0.2, 0.1], "specular": [0.8, 0.5, 0.4], "heightfield_scale": 1.0},
                "weft": {"density": 90.0, "roughness": 0.5, "diffuse": [0.1, 0.1, 0.5], "specular": [0.3, 0.3, 0.7], "heightfield_scale": 0.7},
                "diffuse_blend": 0.5, "noise_level": 0, "optical_thickness": 2.0}"#,
        )
        .expect("example parameters are valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"{"schema_version": 1, "pattern": "twill",
        "warp": {"density": 120.0, "roughness": 0.25, "diffuse": [0.6, 0.2, 0.1], "specular": [0.8, 0.5, 0.4], "heightfield_scale": 1.0},
        "weft": {"density": 90.0, "roughness": 0.5, "diffuse": [0.1, 0.1, 0.5], "specular": [0.3, 0.3, 0.7], "heightfield_scale": 0.7}}"#;

    fn err(text: &str) -> String {
        FabricParams::from_json_str(text).unwrap_err().to_string()
    }
    fn with(field: &str, value: &str) -> String {
        let mut v: serde_json::Value = serde_json::from_str(BASE).unwrap();
        let path: Vec<&str> = field.split('.').collect();
        let mut cur = &mut v;
        for p in &path[..path.len() - 1] {
            cur = &mut cur[*p];
        }
        cur[path[path.len() - 1]] = serde_json::from_str(value).unwrap();
        v.to_string()
    }

    #[test]
    fn defaults_fill_optional_fields() {
        let p = FabricParams::from_json_str(BASE).unwrap();
        assert_eq!(p.diffuse_blend, DEFAULT_DIFFUSE_BLEND);
        assert_eq!(p.noise_level, 0);
        assert_eq!(p.optical_thickness, DEFAULT_OPTICAL_THICKNESS);
        assert_eq!(p.warp.max_inclination, DEFAULT_MAX_INCLINATION_DEG);
        assert_eq!(p.pattern, PatternSpec::Builtin(BuiltinPattern::Twill));
    }

    #[test]
    fn round_trips_through_json() {
        let mut p = FabricParams::example_twill();
        p.pattern = PatternSpec::Draft(vec![vec![1, 0, 0], vec![0, 1, 0], vec![0, 0, 1]]);
        let q = FabricParams::from_json_str(&p.to_json_pretty()).unwrap();
        assert_eq!(p, q);
        let mut c = q.continuous();
        c[1] = 0.3;
        let mut r = q.clone();
        r.set_continuous(&c);
        assert_eq!(r.warp.roughness, 0.3);
        assert_eq!(r.continuous(), c);
    }

    #[test]
    fn errors_name_field_value_and_range() {
        let e = err(&with("warp.roughness", "0"));
        assert!(
            e.contains("warp.roughness") && e.contains("0 is out of range [0.001, 1]"),
            "{e}"
        );
        let e = err(&with("weft.diffuse", "[0.1, -0.2, 0.3]"));
        assert!(e.contains("weft.diffuse[1]") && e.contains("-0.2"), "{e}");
        let e = err(&with("noise_level", "11"));
        assert!(e.contains("noise_level") && e.contains("11"), "{e}");
        let e = err(&with("noise_level", "-1"));
        assert!(e.contains("noise_level"), "{e}");
        let e = err(&with("noise_level", "2.5"));
        assert!(e.contains("noise_level"), "{e}");
        let e = err(&BASE.replace("120.0", "1e999"));
        assert!(e.contains("warp.density"), "{e}");
        let e = err(&with("schema_version", "2"));
        assert!(e.contains("schema_version"), "{e}");
        let e = err(&with("optical_thickness", "-1"));
        assert!(e.contains("optical_thickness"), "{e}");
    }

    #[test]
    fn every_range_violation_is_reported() {
        let text = BASE
            .replace("\"roughness\": 0.25", "\"roughness\": 0")
            .replace("[0.1, 0.1, 0.5]", "[0.1, 2.0, 0.5]");
        let e = err(&text);
        assert!(
            e.contains("warp.roughness: 0 is out of range")
                && e.contains("weft.diffuse[1]: 2 is out of range [0, 1]"),
            "{e}"
        );
        assert_eq!(e.lines().count(), 1);
    }

    #[test]
    fn structure_errors_are_refused() {
        let e = err(&with("warp.colour", "1"));
        assert!(
            e.contains("unknown field") && e.contains("colour") && e.contains("warp"),
            "{e}"
        );
        let e = err(&with("extra", "1"));
        assert!(e.contains("unknown field"), "{e}");
        let e = err(r#"{"schema_version": 1, "pattern": "twill"}"#);
        assert!(e.contains("missing field"), "{e}");
        let e = err(&with("pattern", "\"herringbone\""));
        assert!(e.contains("pattern") && e.contains("herringbone"), "{e}");
        let e = err(&with("pattern", r#"{"draft": [[1,0],[0]]}"#));
        assert!(e.contains("pattern.draft") && e.contains("ragged"), "{e}");
        let e = err(&with("pattern", r#"{"draft": []}"#));
        assert!(e.contains("empty"), "{e}");
        let e = err(&with("pattern", r#"{"draft": [[1,1],[0,1]]}"#));
        assert!(e.contains("never interlaces"), "{e}");
        assert!(err("{\"schema_version\": 1,").contains("EOF"));
        assert!(err("NaN").len() > 3);
    }

    #[test]
    fn every_builtin_name_parses() {
        for b in BuiltinPattern::ALL {
            let p = FabricParams::from_json_str(&with("pattern", &format!("\"{}\"", b.name())))
                .unwrap();
            assert_eq!(p.pattern, PatternSpec::Builtin(b));
        }
    }
}
