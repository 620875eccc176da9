//! The fabric parameter set (`params.json`): serde, versioned, strictly validated.
//!
//! Accepted ranges are wider than the paper's Table 2 sampling ranges (they cover real
//! fabrics), but never include values the model cannot render.

use crate::error::{FieldError, ModelError};
use crate::pattern::{BuiltinPattern, WeavePattern, YarnKind};
use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The version this build writes: 2 added yarn colour orders (stripes and checks), 3 yarn
/// widths below their cell (gaps between yarns).
pub const SCHEMA_VERSION: u32 = 3;
/// The oldest version this build reads: a version 1 file is a version 2 file without colour
/// orders, a version 2 file a version 3 file whose yarns fill their cells.
pub const OLDEST_SCHEMA_VERSION: u32 = 1;
/// The first version with colour orders.
pub const COLOUR_ORDER_SCHEMA_VERSION: u32 = 2;
/// The first version with yarn widths.
pub const WIDTH_SCHEMA_VERSION: u32 = 3;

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
/// A yarn's width as a fraction of its cell: 1 fills it (the paper's model); below, a gap
/// between neighbouring yarns. Below a fifth the yarns are threads the model does not shade.
pub const WIDTH_RANGE: Range = Range::new(0.2, 1.0);
/// Optical thickness Tρ of the microflake layer.
pub const OPTICAL_THICKNESS_RANGE: Range = Range::new(0.0, 1000.0);
/// Noise level Q.
pub const MAX_NOISE_LEVEL: u32 = 10;
/// Most yarns in one repeat of a colour order (a tartan's sett rarely passes 500).
pub const MAX_COLOUR_REPEAT: u32 = 4096;
/// Most colours one yarn system may have.
pub const MAX_YARN_COLOURS: usize = 16;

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

/// One further colour of a yarn system (a stripe's or a check's yarns): the albedos its yarns
/// have instead of the system's own `diffuse` and `specular`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct YarnColour {
    /// Diffuse albedo k_d (linear RGB).
    pub diffuse: [f64; 3],
    /// Microflake reflectance k_s (linear RGB).
    pub specular: [f64; 3],
}

/// A run of a colour order: `yarns` neighbouring yarns of colour `colour` (0: the system's
/// own albedos, k ≥ 1: `colours[k − 1]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColourRun {
    pub colour: u32,
    pub yarns: u32,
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
    /// Further colours of this system's yarns (stripes, checks), numbered from 1; colour 0
    /// is `diffuse` and `specular` above. Schema version 2.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub colours: Vec<YarnColour>,
    /// The colour order: runs of yarns of one colour, repeated over the fabric from yarn 0
    /// both ways; empty, every yarn is colour 0. Schema version 2.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub colour_order: Vec<ColourRun>,
    /// Width of each yarn as a fraction of its cell, across the yarn: 1 (the default) fills
    /// the cell; below, what lies behind the fabric shows between neighbouring yarns, and the
    /// yarn under a crossing shows beside the one on top. Schema version 3.
    #[serde(default = "full_width", skip_serializing_if = "is_full_width")]
    pub width: f64,
}

fn full_width() -> f64 {
    1.0
}

fn is_full_width(w: &f64) -> bool {
    *w == 1.0
}

impl YarnParams {
    /// A yarn system of one colour with these parameters.
    pub fn plain(
        density: f64,
        roughness: f64,
        diffuse: [f64; 3],
        specular: [f64; 3],
        heightfield_scale: f64,
        max_inclination: f64,
    ) -> Self {
        Self {
            density,
            roughness,
            diffuse,
            specular,
            heightfield_scale,
            max_inclination,
            colours: Vec::new(),
            colour_order: Vec::new(),
            width: 1.0,
        }
    }

    /// Give the system further `colours` and the colour order `runs` ((colour, yarns) each).
    pub fn set_colour_order(&mut self, colours: Vec<YarnColour>, runs: &[(u32, u32)]) {
        self.colours = colours;
        self.colour_order = runs
            .iter()
            .map(|&(colour, yarns)| ColourRun { colour, yarns })
            .collect();
    }

    /// Whether some yarn of this system has another colour than its own albedos.
    pub fn has_colour_order(&self) -> bool {
        self.colour_order.iter().any(|r| r.colour != 0)
    }

    /// How many colours the system has (1 without a colour order).
    pub fn colour_count(&self) -> usize {
        1 + self.colours.len()
    }

    /// Colour `c`'s albedos (diffuse, specular): 0 is the system's own.
    pub fn colour(&self, c: usize) -> ([f64; 3], [f64; 3]) {
        match c {
            0 => (self.diffuse, self.specular),
            _ => (self.colours[c - 1].diffuse, self.colours[c - 1].specular),
        }
    }

    /// The colour of every yarn of one repeat of the colour order, yarn 0 first; empty
    /// without an order (every yarn colour 0).
    pub fn colour_sequence(&self) -> Vec<u16> {
        if !self.has_colour_order() {
            return Vec::new();
        }
        self.colour_order
            .iter()
            .flat_map(|r| std::iter::repeat_n(r.colour as u16, r.yarns as usize))
            .collect()
    }

    /// The colour of yarn `index` (any integer: the order repeats both ways). It expands the
    /// order each call: in a loop, take [`Self::colour_sequence`] once and [`colour_in`].
    pub fn colour_of(&self, index: i64) -> usize {
        let seq = self.colour_sequence();
        colour_in(&seq, index) as usize
    }

    /// The same yarns with one colour, this system's own.
    pub fn without_colour_order(&self) -> Self {
        Self {
            colours: Vec::new(),
            colour_order: Vec::new(),
            ..self.clone()
        }
    }

    fn check_colours(&self, name: &str, version: u32, errors: &mut Vec<FieldError>) {
        if self.colours.is_empty() && self.colour_order.is_empty() {
            return;
        }
        if version < COLOUR_ORDER_SCHEMA_VERSION {
            errors.push(FieldError::new(
                format!("{name}.colour_order"),
                format!(
                    "colours and colour orders need schema_version \
                     {COLOUR_ORDER_SCHEMA_VERSION} or later"
                ),
            ));
        }
        if self.colours.len() >= MAX_YARN_COLOURS {
            errors.push(FieldError::new(
                format!("{name}.colours"),
                format!(
                    "{} colours; at most {} besides the yarn's own",
                    self.colours.len(),
                    MAX_YARN_COLOURS - 1
                ),
            ));
        }
        for (i, c) in self.colours.iter().enumerate() {
            for ch in 0..3 {
                check(
                    errors,
                    format!("{name}.colours[{i}].diffuse[{ch}]"),
                    c.diffuse[ch],
                    ALBEDO_RANGE,
                );
                check(
                    errors,
                    format!("{name}.colours[{i}].specular[{ch}]"),
                    c.specular[ch],
                    ALBEDO_RANGE,
                );
            }
        }
        let mut used = vec![false; self.colour_count()];
        let mut total = 0u64;
        for (i, r) in self.colour_order.iter().enumerate() {
            if r.colour as usize >= self.colour_count() {
                errors.push(FieldError::new(
                    format!("{name}.colour_order[{i}].colour"),
                    format!(
                        "{} names no colour (0 is the yarn's own, 1..={} its `colours`)",
                        r.colour,
                        self.colours.len()
                    ),
                ));
            } else {
                used[r.colour as usize] = true;
            }
            if r.yarns == 0 {
                errors.push(FieldError::new(
                    format!("{name}.colour_order[{i}].yarns"),
                    "0 yarns; a run holds at least one".to_string(),
                ));
            }
            total += r.yarns as u64;
        }
        if total > MAX_COLOUR_REPEAT as u64 {
            errors.push(FieldError::new(
                format!("{name}.colour_order"),
                format!("{total} yarns in one repeat; at most {MAX_COLOUR_REPEAT}"),
            ));
        }
        if let Some(k) = (1..used.len()).find(|&k| !used[k]) {
            errors.push(FieldError::new(
                format!("{name}.colours[{}]", k - 1),
                format!("colour {k} is in no run of the colour order"),
            ));
        }
    }
}

/// Entry `index` of a colour sequence repeated both ways (0 for an empty one).
#[inline]
pub fn colour_in(sequence: &[u16], index: i64) -> u16 {
    if sequence.is_empty() {
        0
    } else {
        sequence[index.rem_euclid(sequence.len() as i64) as usize]
    }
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
    /// Parse and validate a `params.json` document of any version this build reads; the
    /// result is of the current version.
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
        // An older version reads as this one (version 1 is version 2 without colour orders,
        // version 2 is version 3 with full-width yarns), and is written as this one.
        let mut p = p;
        p.schema_version = SCHEMA_VERSION;
        Ok(p)
    }

    pub fn to_json_pretty(&self) -> String {
        serde_json::to_string_pretty(self).expect("parameters serialise")
    }

    /// Every problem with the values, each naming its field, value and allowed range.
    pub fn validate(&self) -> Result<(), Vec<FieldError>> {
        let mut errors = Vec::new();
        if !(OLDEST_SCHEMA_VERSION..=SCHEMA_VERSION).contains(&self.schema_version) {
            errors.push(FieldError {
                field: "schema_version".into(),
                message: format!(
                    "{} is not supported (this build reads versions \
                     {OLDEST_SCHEMA_VERSION} to {SCHEMA_VERSION})",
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
        self.warp
            .check_colours("warp", self.schema_version, &mut errors);
        self.weft
            .check_colours("weft", self.schema_version, &mut errors);
        for (name, y) in [("warp", &self.warp), ("weft", &self.weft)] {
            if y.width != 1.0 && self.schema_version < WIDTH_SCHEMA_VERSION {
                errors.push(FieldError::new(
                    format!("{name}.width"),
                    format!("yarn widths need schema_version {WIDTH_SCHEMA_VERSION} or later"),
                ));
            }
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

    /// Whether either yarn system has a colour order (stripes or checks).
    pub fn has_colour_orders(&self) -> bool {
        self.warp.has_colour_order() || self.weft.has_colour_order()
    }

    /// Whether a yarn system leaves gaps between its yarns.
    pub fn has_gaps(&self) -> bool {
        self.warp.width < 1.0 || self.weft.width < 1.0
    }

    /// The same fabric with one colour per yarn system, each system's own.
    pub fn without_colour_orders(&self) -> Self {
        Self {
            warp: self.warp.without_colour_order(),
            weft: self.weft.without_colour_order(),
            ..self.clone()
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
        let yarn = YarnParams::plain(0.0, 0.0, [0.0; 3], [0.0; 3], 0.0, 0.0);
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
        let e = err(&with("schema_version", "4"));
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

    /// Yarn widths: version 3 reads and round-trips them, full widths are not written,
    /// older versions and widths out of range are refused with the field named.
    #[test]
    fn yarn_widths_need_version_3_and_a_range() {
        let v3 = with("schema_version", "3");
        let mut v: serde_json::Value = serde_json::from_str(&v3).unwrap();
        v["weft"]["width"] = 0.7.into();
        let p = FabricParams::from_json_str(&v.to_string()).unwrap();
        assert!(p.has_gaps() && p.warp.width == 1.0 && p.weft.width == 0.7);
        let text = p.to_json_pretty();
        assert!(text.contains("\"width\": 0.7") && text.matches("width").count() == 1);
        assert_eq!(FabricParams::from_json_str(&text).unwrap(), p);
        // Older files read as version 3 with full-width yarns.
        let old = FabricParams::from_json_str(&with("schema_version", "2")).unwrap();
        assert_eq!(old.schema_version, SCHEMA_VERSION);
        assert!(!old.has_gaps());
        v["schema_version"] = 2.into();
        let e = err(&v.to_string());
        assert!(
            e.contains("weft.width") && e.contains("schema_version 3"),
            "{e}"
        );
        v["schema_version"] = 3.into();
        for bad in ["0.1", "1.2", "0"] {
            v["weft"]["width"] = serde_json::from_str(bad).unwrap();
            let e = err(&v.to_string());
            assert!(
                e.contains("weft.width") && e.contains("[0.2, 1]"),
                "{bad}: {e}"
            );
        }
    }

    /// A gingham's colour order: version 2 reads it, repeats it both ways, round-trips it;
    /// version 1 and every malformed order are refused with the field named.
    #[test]
    fn colour_orders_repeat_and_are_checked() {
        let order = r#"{"colours": [{"diffuse": [0.9, 0.9, 0.9], "specular": [0.2, 0.2, 0.2]}],
                        "colour_order": [{"colour": 0, "yarns": 3}, {"colour": 1, "yarns": 2}]}"#;
        let v2 = with("schema_version", "2");
        let mut v: serde_json::Value = serde_json::from_str(&v2).unwrap();
        let extra: serde_json::Value = serde_json::from_str(order).unwrap();
        for (k, x) in extra.as_object().unwrap() {
            v["warp"][k] = x.clone();
        }
        let p = FabricParams::from_json_str(&v.to_string()).unwrap();
        assert!(p.has_colour_orders() && !p.weft.has_colour_order());
        assert_eq!(p.warp.colour_sequence(), vec![0, 0, 0, 1, 1]);
        let colours: Vec<usize> = (-5..6).map(|j| p.warp.colour_of(j)).collect();
        assert_eq!(colours, vec![0, 0, 0, 1, 1, 0, 0, 0, 1, 1, 0]);
        assert_eq!(p.warp.colour(1).0, [0.9; 3]);
        assert_eq!(FabricParams::from_json_str(&p.to_json_pretty()).unwrap(), p);
        assert!(!p.without_colour_orders().has_colour_orders());
        // A file without orders is written without the new fields.
        assert!(!FabricParams::example_twill()
            .to_json_pretty()
            .contains("colour"));

        v["schema_version"] = 1.into();
        let e = err(&v.to_string());
        assert!(
            e.contains("warp.colour_order") && e.contains("schema_version 2"),
            "{e}"
        );
        let bad = |path: &str, value: &str| {
            let mut w = v.clone();
            w["schema_version"] = 2.into();
            let mut cur = &mut w;
            for part in path.split('.') {
                cur = match part.parse::<usize>() {
                    Ok(i) => &mut cur[i],
                    Err(_) => &mut cur[part],
                };
            }
            *cur = serde_json::from_str(value).unwrap();
            err(&w.to_string())
        };
        let e = bad("warp.colour_order.1.colour", "2");
        assert!(
            e.contains("warp.colour_order[1].colour") && e.contains("names no colour"),
            "{e}"
        );
        let e = bad("warp.colour_order.0.yarns", "0");
        assert!(e.contains("warp.colour_order[0].yarns"), "{e}");
        let e = bad("warp.colours.0.diffuse", "[0.1, 1.5, 0.1]");
        assert!(e.contains("warp.colours[0].diffuse[1]"), "{e}");
        let e = bad("warp.colour_order.1.colour", "0");
        assert!(e.contains("warp.colours[0]") && e.contains("no run"), "{e}");
        let e = bad("warp.colour_order.0.yarns", "5000");
        assert!(e.contains("at most 4096"), "{e}");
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
