//! The parameter sampler of the paper's Table 2, with optional overrides.
//!
//! Every variable consumes exactly one uniform draw, in a fixed order, whatever its
//! distribution: changing one distribution never shifts the others. The order is pattern,
//! then for warp and then weft: density, roughness, k_d (3), m, β, u_max; then w, Q, Tρ;
//! then, only where `colour_orders.share` is above 0 (it is 0 by default, as Table 2 has no
//! stripes, so that every earlier dataset keeps its bytes), one draw for the colour order,
//! whose details come from a stream of their own; then, likewise only where `gaps.share` is
//! above 0, one draw for the yarn widths (gaps between yarns).

use crate::drafts::random_draft;
use crate::error::DataError;
use crate::rng::Rng;
use fabric_model::param_table::{index_of, Quantity, Sampling, System, CONTINUOUS};
use fabric_model::params::{
    ColourRun, PatternSpec, Range, YarnColour, YarnParams, ALBEDO_RANGE, BLEND_RANGE,
    DENSITY_RANGE, HEIGHTFIELD_RANGE, INCLINATION_RANGE, MAX_COLOUR_REPEAT, MAX_NOISE_LEVEL,
    MAX_YARN_COLOURS, OPTICAL_THICKNESS_RANGE, ROUGHNESS_RANGE, SCHEMA_VERSION, WIDTH_RANGE,
};
use fabric_model::pattern::MAX_DRAFT_SIZE;
use fabric_model::FieldError;
use fabric_model::{BuiltinPattern, FabricParams};
use serde::{Deserialize, Serialize};

/// The `patterns` entry for a random primitive draft.
pub const RANDOM_DRAFT: &str = "draft";

/// A one-dimensional distribution, driven by one uniform draw u ∈ [0, 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Dist {
    /// U(min, max).
    Uniform(f64, f64),
    /// U(min, max)²: Table 2's roughness.
    UniformSquared(f64, f64),
    /// Always this value.
    Fixed(f64),
}

impl Dist {
    pub fn map(&self, u: f64) -> f64 {
        match *self {
            Dist::Uniform(a, b) => a + (b - a) * u,
            Dist::UniformSquared(a, b) => {
                let x = a + (b - a) * u;
                x * x
            }
            Dist::Fixed(v) => v,
        }
    }
    /// Smallest and largest value the distribution produces.
    pub fn support(&self) -> (f64, f64) {
        match *self {
            Dist::Uniform(a, b) => (a.min(b), a.max(b)),
            Dist::UniformSquared(a, b) => {
                let (lo, hi) = (a.min(b), a.max(b));
                let sq = [lo * lo, hi * hi];
                let min = if lo <= 0.0 && hi >= 0.0 {
                    0.0
                } else {
                    sq[0].min(sq[1])
                };
                (min, sq[0].max(sq[1]))
            }
            Dist::Fixed(v) => (v, v),
        }
    }
}

/// The distributions to sample. Defaults are Table 2 of the paper (and documented fixed
/// values for what Table 2 leaves out); any field may be overridden in a JSON file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SamplerConfig {
    /// Pattern drawn uniformly from this list (Table 2: all five). `"draft"` stands for a
    /// random primitive draft of at most `draft_max_size` ends each way ([`crate::drafts`]).
    pub patterns: Vec<String>,
    /// The largest repeat of a `"draft"` pattern (not in Table 2).
    pub draft_max_size: usize,
    /// Yarn density, yarns/inch: U(45, 335).
    pub density: Dist,
    /// Roughness α: U(0.1, 1)².
    pub roughness: Dist,
    /// Diffuse albedo k_d per channel: U(0, 1).
    pub diffuse: Dist,
    /// Exponent m of k_s = k_d^m (one m per yarn system): U(0, 1).
    pub specular_exponent: Dist,
    /// Heightfield scale β: U(0.1, 2).
    pub heightfield_scale: Dist,
    /// Largest yarn inclination u_max, degrees: not in Table 2; fixed at the model default.
    pub max_inclination: Dist,
    /// Blend weight w: U(0, 1).
    pub diffuse_blend: Dist,
    /// Noise level Q drawn uniformly from this list (Table 2: 0..=10).
    pub noise_levels: Vec<u32>,
    /// Optical thickness Tρ: not in Table 2; fixed at the model default.
    pub optical_thickness: Dist,
    /// Stripes and checks: not in Table 2; none by default.
    pub colour_orders: ColourOrders,
    /// Gaps between yarns: not in Table 2 (its yarns fill their cells); none by default.
    pub gaps: Gaps,
}

/// How often and how wide samples get yarns narrower than their cells (docs/params.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Gaps {
    /// Share of samples with gaps, 0..=1.
    pub share: f64,
    /// Each system's width (a fraction of its cell), uniform in `[min, max]`, the two
    /// systems independent.
    pub width: [f64; 2],
}

impl Default for Gaps {
    fn default() -> Self {
        Self {
            share: 0.0,
            width: [0.55, 0.9],
        }
    }
}

impl Gaps {
    fn validate(&self) -> Result<(), DataError> {
        let bad = |field: &str, message: String| {
            Err(DataError::Sampler(FieldError::new(
                format!("sampler.gaps.{field}"),
                message,
            )))
        };
        if !(0.0..=1.0).contains(&self.share) {
            return bad("share", format!("{} is not a share in [0, 1]", self.share));
        }
        let [lo, hi] = self.width;
        if !(WIDTH_RANGE.contains(lo) && WIDTH_RANGE.contains(hi) && lo <= hi) {
            return bad(
                "width",
                format!(
                    "[{lo}, {hi}] must be min ≤ max within [{}, {}]",
                    WIDTH_RANGE.min, WIDTH_RANGE.max
                ),
            );
        }
        Ok(())
    }

    fn apply(&self, rng: &mut Rng, p: &mut FabricParams) {
        let [lo, hi] = self.width;
        p.warp.width = lo + (hi - lo) * rng.uniform();
        p.weft.width = lo + (hi - lo) * rng.uniform();
    }
}

/// How often and how samples get a colour order (stripes or checks; docs/params.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ColourOrders {
    /// Share of samples with a colour order, 0..=1. Of those, a third have warp stripes, a
    /// third weft stripes and a third a check (warp and weft in the same order and colours,
    /// the weft's own taking the warp's).
    pub share: f64,
    /// Most colours per yarn system, the system's own included (at least 2).
    pub max_colours: usize,
    /// Yarns per run, an integer drawn uniformly from `[min, max]`.
    pub run_yarns: [u32; 2],
    /// Most runs in one repeat of the order (at least `max_colours`).
    pub max_runs: usize,
}

impl Default for ColourOrders {
    fn default() -> Self {
        Self {
            share: 0.0,
            max_colours: 3,
            run_yarns: [2, 12],
            max_runs: 4,
        }
    }
}

impl ColourOrders {
    fn validate(&self) -> Result<(), DataError> {
        let bad = |field: &str, message: String| {
            Err(DataError::Sampler(FieldError::new(
                format!("sampler.colour_orders.{field}"),
                message,
            )))
        };
        if !(0.0..=1.0).contains(&self.share) {
            return bad("share", format!("{} is not a share in [0, 1]", self.share));
        }
        if !(2..=MAX_YARN_COLOURS).contains(&self.max_colours) {
            return bad(
                "max_colours",
                format!(
                    "{} must be between 2 and {MAX_YARN_COLOURS}",
                    self.max_colours
                ),
            );
        }
        let [lo, hi] = self.run_yarns;
        if lo == 0 || hi < lo || hi as u64 * self.max_runs as u64 > MAX_COLOUR_REPEAT as u64 {
            return bad(
                "run_yarns",
                format!(
                    "[{lo}, {hi}] must be 1 ≤ min ≤ max, with max × max_runs ≤ {MAX_COLOUR_REPEAT}"
                ),
            );
        }
        if self.max_runs < self.max_colours {
            return bad(
                "max_runs",
                format!(
                    "{} is below max_colours ({})",
                    self.max_runs, self.max_colours
                ),
            );
        }
        Ok(())
    }

    /// A colour order for `p` drawn from `rng`: the system(s) it applies to get 1 to
    /// `max_colours − 1` further colours (k_d uniform per channel, k_s = k_d^m with m as the
    /// system's specular exponent distribution draws it) and 2 to `max_runs` runs, each
    /// colour in at least one, neighbouring runs of different colours.
    fn apply(&self, config: &SamplerConfig, rng: &mut Rng, p: &mut FabricParams) {
        let colours = 2 + rng.below(self.max_colours - 1);
        let mut runs = colours.max(2 + rng.below(self.max_runs - 1));
        if colours == 2 && runs % 2 == 1 {
            // Two colours alternate: an odd count would put one colour beside itself where
            // the order repeats.
            runs -= 1;
        }
        let extra: Vec<YarnColour> = (1..colours)
            .map(|_| {
                let diffuse = [0; 3].map(|_| config.diffuse.map(rng.uniform()));
                let m = config.specular_exponent.map(rng.uniform());
                let specular = diffuse.map(|kd| if m == 0.0 { 1.0 } else { kd.powf(m) });
                YarnColour { diffuse, specular }
            })
            .collect();
        let [lo, hi] = self.run_yarns;
        let mut order: Vec<ColourRun> = Vec::with_capacity(runs);
        for r in 0..runs {
            // Every colour once, in order, then any colour but the previous run's (and, for
            // the last run, but the first's: the order repeats).
            let colour = if r < colours {
                r as u32
            } else {
                loop {
                    let c = rng.below(colours) as u32;
                    let last = r + 1 == runs;
                    if c != order[r - 1].colour && !(last && c == order[0].colour) {
                        break c;
                    }
                }
            };
            let yarns = lo + rng.below((hi - lo + 1) as usize) as u32;
            order.push(ColourRun { colour, yarns });
        }
        let which = rng.below(3);
        if which == 2 {
            // A check (a gingham): both systems in the same colours, in the same order.
            p.weft.diffuse = p.warp.diffuse;
            p.weft.specular = p.warp.specular;
        }
        for (system, y) in [&mut p.warp, &mut p.weft].into_iter().enumerate() {
            if which == 2 || which == system {
                y.colours = extra.clone();
                y.colour_order = order.clone();
            }
        }
    }
}

/// Table 2's distribution of a parameter, from the parameter table; parameters Table 2 leaves
/// out are fixed at their documented default.
fn table2(system: System, quantity: Quantity) -> Dist {
    let spec = &CONTINUOUS[index_of(system, quantity)];
    match spec.table2 {
        Some(Sampling::Uniform(a, b)) => Dist::Uniform(a, b),
        Some(Sampling::UniformSquared(a, b)) => Dist::UniformSquared(a, b),
        None => Dist::Fixed(spec.default),
    }
}

impl Default for SamplerConfig {
    fn default() -> Self {
        Self {
            patterns: BuiltinPattern::ALL
                .iter()
                .map(|p| p.name().to_string())
                .collect(),
            draft_max_size: 8,
            density: table2(System::Warp, Quantity::Density),
            roughness: table2(System::Warp, Quantity::Roughness),
            diffuse: table2(System::Warp, Quantity::Diffuse(0)),
            // k_s = k_d^m: m is Table 2's own variable, not a model parameter.
            specular_exponent: Dist::Uniform(0.0, 1.0),
            heightfield_scale: table2(System::Warp, Quantity::HeightfieldScale),
            max_inclination: table2(System::Warp, Quantity::MaxInclination),
            diffuse_blend: table2(System::Fabric, Quantity::DiffuseBlend),
            noise_levels: (0..=MAX_NOISE_LEVEL).collect(),
            optical_thickness: table2(System::Fabric, Quantity::OpticalThickness),
            colour_orders: ColourOrders::default(),
            gaps: Gaps::default(),
        }
    }
}

fn check_dist(name: &str, d: &Dist, r: Range) -> Result<(), DataError> {
    let (lo, hi) = d.support();
    if !(lo.is_finite() && hi.is_finite()) || lo < r.min || hi > r.max {
        let json = serde_json::to_string(d).expect("distributions serialise");
        return Err(DataError::Sampler(FieldError::new(
            format!("sampler.{name}"),
            format!(
                "{json} produces values outside the accepted range [{}, {}]",
                r.min, r.max
            ),
        )));
    }
    Ok(())
}

impl SamplerConfig {
    pub fn from_json_str(text: &str) -> Result<Self, DataError> {
        let c: SamplerConfig = fabric_model::json::parse(
            text,
            "a sampler configuration",
            &[
                ("camera", "a scene file"),
                ("schema_version", "a parameter file"),
            ],
        )
        .map_err(|e| {
            let field = match e.field.as_str() {
                "" | "." | "?" => "sampler".to_string(),
                f => format!("sampler.{f}"),
            };
            DataError::Sampler(FieldError::new(field, e.message))
        })?;
        c.validate()?;
        Ok(c)
    }

    pub fn validate(&self) -> Result<(), DataError> {
        if self.patterns.is_empty() {
            return Err(DataError::Sampler(FieldError::new(
                "sampler.patterns",
                "the list is empty",
            )));
        }
        for p in &self.patterns {
            if p != RANDOM_DRAFT && BuiltinPattern::from_name(p).is_none() {
                return Err(DataError::Sampler(FieldError::new(
                    "sampler.patterns",
                    format!("unknown pattern \"{p}\""),
                )));
            }
        }
        if !(2..=MAX_DRAFT_SIZE).contains(&self.draft_max_size) {
            return Err(DataError::Sampler(FieldError::new(
                "sampler.draft_max_size",
                format!(
                    "{} must be between 2 and {MAX_DRAFT_SIZE}",
                    self.draft_max_size
                ),
            )));
        }
        if self.noise_levels.is_empty() || self.noise_levels.iter().any(|&q| q > MAX_NOISE_LEVEL) {
            return Err(DataError::Sampler(FieldError::new(
                "sampler.noise_levels",
                format!(
                    "{:?} must be a non-empty list of integers 0..={MAX_NOISE_LEVEL}",
                    self.noise_levels
                ),
            )));
        }
        check_dist("density", &self.density, DENSITY_RANGE)?;
        check_dist("roughness", &self.roughness, ROUGHNESS_RANGE)?;
        check_dist("diffuse", &self.diffuse, ALBEDO_RANGE)?;
        check_dist(
            "specular_exponent",
            &self.specular_exponent,
            Range::new(0.0, 100.0),
        )?;
        check_dist(
            "heightfield_scale",
            &self.heightfield_scale,
            HEIGHTFIELD_RANGE,
        )?;
        check_dist("max_inclination", &self.max_inclination, INCLINATION_RANGE)?;
        self.colour_orders.validate()?;
        self.gaps.validate()?;
        check_dist("diffuse_blend", &self.diffuse_blend, BLEND_RANGE)?;
        check_dist(
            "optical_thickness",
            &self.optical_thickness,
            OPTICAL_THICKNESS_RANGE,
        )?;
        Ok(())
    }

    fn yarn(&self, rng: &mut Rng) -> YarnParams {
        let density = self.density.map(rng.uniform());
        let roughness = self.roughness.map(rng.uniform());
        let diffuse = [0; 3].map(|_| self.diffuse.map(rng.uniform()));
        let m = self.specular_exponent.map(rng.uniform());
        let heightfield_scale = self.heightfield_scale.map(rng.uniform());
        let max_inclination = self.max_inclination.map(rng.uniform());
        // k_s = k_d^m per channel (Table 2); 0^0 is taken as 1.
        let specular = diffuse.map(|kd| if m == 0.0 { 1.0 } else { kd.powf(m) });
        YarnParams::plain(
            density,
            roughness,
            diffuse,
            specular,
            heightfield_scale,
            max_inclination,
        )
    }

    /// Draw one parameter set.
    pub fn sample(&self, rng: &mut Rng) -> FabricParams {
        // One draw, as `Rng::below` makes it; a random draft takes its own stream from it.
        let u = rng.uniform();
        let n = self.patterns.len();
        let name = &self.patterns[((u * n as f64) as usize).min(n - 1)];
        let pattern = if name == RANDOM_DRAFT {
            PatternSpec::Draft(random_draft(
                &mut Rng::new(u.to_bits()),
                self.draft_max_size,
            ))
        } else {
            PatternSpec::Builtin(BuiltinPattern::from_name(name).expect("validated"))
        };
        let warp = self.yarn(rng);
        let weft = self.yarn(rng);
        let diffuse_blend = self.diffuse_blend.map(rng.uniform());
        let noise_level = self.noise_levels[rng.below(self.noise_levels.len())] as i64;
        let optical_thickness = self.optical_thickness.map(rng.uniform());
        let mut p = FabricParams {
            schema_version: SCHEMA_VERSION,
            pattern,
            warp,
            weft,
            diffuse_blend,
            noise_level,
            optical_thickness,
        };
        if self.colour_orders.share > 0.0 {
            let u = rng.uniform();
            if u < self.colour_orders.share {
                self.colour_orders
                    .apply(self, &mut Rng::new(u.to_bits() ^ 0x0c01_00e5), &mut p);
            }
        }
        if self.gaps.share > 0.0 {
            let u = rng.uniform();
            if u < self.gaps.share {
                self.gaps
                    .apply(&mut Rng::new(u.to_bits() ^ 0x6a95_0000), &mut p);
            }
        }
        p
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    const N: usize = 20_000;

    /// Sample `i` of a dataset with seed `seed` and sampler `c`, through the generator's path.
    pub(crate) fn sample_of(c: &SamplerConfig, seed: u64, i: u64) -> FabricParams {
        let spec = crate::DatasetSpec::new(
            seed,
            i + 1,
            fabric_model::Scene::default_cylinder(),
            crate::ViewSpec::default(),
            c.clone(),
        );
        spec.sample_params(i)
    }

    fn samples() -> Vec<FabricParams> {
        let c = SamplerConfig::default();
        (0..N as u64).map(|i| sample_of(&c, 2024, i)).collect()
    }

    /// Kolmogorov–Smirnov statistic of `xs` against `cdf`.
    fn ks(mut xs: Vec<f64>, cdf: impl Fn(f64) -> f64) -> f64 {
        xs.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let n = xs.len() as f64;
        xs.iter()
            .enumerate()
            .map(|(i, &x)| {
                let f = cdf(x);
                (f - i as f64 / n).abs().max(((i + 1) as f64 / n - f).abs())
            })
            .fold(0.0, f64::max)
    }

    /// KS critical value at significance 0.001.
    fn ks_crit(n: usize) -> f64 {
        1.95 / (n as f64).sqrt()
    }

    /// Chi-square statistic of counts against uniform expectation.
    fn chi2_uniform(counts: &[usize]) -> f64 {
        let n: usize = counts.iter().sum();
        let e = n as f64 / counts.len() as f64;
        counts.iter().map(|&c| (c as f64 - e).powi(2) / e).sum()
    }

    /// CDF of k_d^m with k_d, m ~ U(0, 1): P(k_d ≤ x^(1/m)) = ∫₀¹ x^(1/m) dm.
    fn cdf_kd_pow_m(x: f64) -> f64 {
        if x <= 0.0 {
            return 0.0;
        }
        if x >= 1.0 {
            return 1.0;
        }
        let n = 256;
        (0..n)
            .map(|i| x.powf(1.0 / ((i as f64 + 0.5) / n as f64)))
            .sum::<f64>()
            / n as f64
    }

    /// Colour orders: none by default (the samples of a share of 0 are the samples of a
    /// configuration without the field), and at share 1 every sample has a valid one, warp
    /// stripes, weft stripes and checks about a third each, every colour used.
    #[test]
    fn colour_orders_are_drawn_only_when_asked() {
        let plain = SamplerConfig::default();
        let mut none = plain.clone();
        none.colour_orders.max_colours = 4;
        for i in 0..50 {
            let p = sample_of(&none, 9, i);
            assert_eq!(p, sample_of(&plain, 9, i));
            assert!(!p.has_colour_orders());
        }
        let mut all = plain.clone();
        all.colour_orders.share = 1.0;
        all.validate().unwrap();
        let mut kinds = [0usize; 3];
        for i in 0..600 {
            let p = sample_of(&all, 9, i);
            p.validate().unwrap();
            let (w, f) = (p.warp.has_colour_order(), p.weft.has_colour_order());
            assert!(w || f);
            kinds[if w && f {
                2
            } else if w {
                0
            } else {
                1
            }] += 1;
            for y in [&p.warp, &p.weft]
                .into_iter()
                .filter(|y| y.has_colour_order())
            {
                let seq = y.colour_sequence();
                assert!((2..=3).contains(&y.colour_count()));
                assert!((0..y.colour_count() as u16).all(|c| seq.contains(&c)));
                let runs = &y.colour_order;
                assert!(
                    (0..runs.len()).all(|r| runs[r].colour != runs[(r + 1) % runs.len()].colour)
                );
                assert!(runs.iter().all(|r| (2..=12).contains(&r.yarns)));
            }
        }
        assert!(kinds.iter().all(|&k| k > 150), "{kinds:?}");
        let mut bad = plain;
        bad.colour_orders.share = 1.5;
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("colour_orders.share"));
    }

    #[test]
    fn gaps_are_drawn_only_when_asked_and_keep_the_other_draws() {
        let none = SamplerConfig::default();
        let mut some = SamplerConfig::default();
        some.gaps.share = 0.5;
        let (mut with, mut within) = (0, true);
        for i in 0..200 {
            let (a, b) = (sample_of(&none, 9, i), sample_of(&some, 9, i));
            assert!(!a.has_gaps());
            // Only the widths differ: the draws before them are the same.
            let mut b_full = b.clone();
            b_full.warp.width = 1.0;
            b_full.weft.width = 1.0;
            assert_eq!(a, b_full);
            if b.has_gaps() {
                with += 1;
                within &= [b.warp.width, b.weft.width]
                    .iter()
                    .all(|w| (0.55..=0.9).contains(w));
                b.validate().unwrap();
            }
        }
        assert!((70..=130).contains(&with), "{with} of 200 with gaps");
        assert!(within);
        let mut bad = SamplerConfig::default();
        bad.gaps.width = [0.9, 0.5];
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("gaps.width"));
    }

    #[test]
    fn random_drafts_mix_with_builtins_and_keep_the_other_draws() {
        let mut c = SamplerConfig {
            patterns: vec!["plain".into(), RANDOM_DRAFT.into()],
            draft_max_size: 6,
            ..Default::default()
        };
        let plain_only = SamplerConfig {
            patterns: vec!["plain".into(), "plain".into()],
            ..c.clone()
        };
        let mut drafts = 0;
        for i in 0..200 {
            let p = sample_of(&c, 11, i);
            let q = sample_of(&plain_only, 11, i);
            // The draft takes no draw of its own: every other parameter is the same.
            assert_eq!(p.warp, q.warp);
            assert_eq!(p.noise_level, q.noise_level);
            if let PatternSpec::Draft(d) = &p.pattern {
                drafts += 1;
                assert!(d.len() <= 6 && d[0].len() <= 6);
                assert!(p.validate().is_ok());
            }
        }
        assert!((60..140).contains(&drafts), "{drafts} drafts of 200");
        c.draft_max_size = 1;
        assert!(c.validate().is_err());
    }

    #[test]
    fn continuous_marginals_match_table_2() {
        let s = samples();
        type Get = fn(&FabricParams) -> Vec<f64>;
        type Cdf = Box<dyn Fn(f64) -> f64>;
        let u = |a: f64, b: f64| move |x: f64| ((x - a) / (b - a)).clamp(0.0, 1.0);
        let checks: Vec<(&str, Get, Cdf)> = vec![
            (
                "density",
                |p| vec![p.warp.density, p.weft.density],
                Box::new(u(45.0, 335.0)),
            ),
            (
                "roughness",
                |p| vec![p.warp.roughness, p.weft.roughness],
                Box::new(|x: f64| ((x.sqrt() - 0.1) / 0.9).clamp(0.0, 1.0)),
            ),
            (
                "diffuse",
                |p| [p.warp.diffuse, p.weft.diffuse].concat(),
                Box::new(u(0.0, 1.0)),
            ),
            (
                "specular",
                |p| [p.warp.specular, p.weft.specular].concat(),
                Box::new(cdf_kd_pow_m),
            ),
            (
                "heightfield_scale",
                |p| vec![p.warp.heightfield_scale, p.weft.heightfield_scale],
                Box::new(u(0.1, 2.0)),
            ),
            (
                "diffuse_blend",
                |p| vec![p.diffuse_blend],
                Box::new(u(0.0, 1.0)),
            ),
        ];
        for (name, get, cdf) in checks {
            // Warp and weft (and channels) separately: each must follow the marginal.
            let width = get(&s[0]).len();
            for k in 0..width {
                let xs: Vec<f64> = s.iter().map(|p| get(p)[k]).collect();
                let d = ks(xs, &cdf);
                assert!(d < ks_crit(N), "{name}[{k}]: KS {d} ≥ {}", ks_crit(N));
            }
        }
    }

    #[test]
    fn discrete_marginals_match_table_2() {
        let s = samples();
        let mut pat = [0usize; 5];
        let mut q = [0usize; 11];
        for p in &s {
            if let PatternSpec::Builtin(b) = p.pattern {
                pat[BuiltinPattern::ALL.iter().position(|x| *x == b).unwrap()] += 1;
            }
            q[p.noise_level as usize] += 1;
        }
        // Chi-square critical values at 0.001: 4 dof 18.47, 10 dof 29.59.
        assert!(chi2_uniform(&pat) < 18.47, "{pat:?}");
        assert!(chi2_uniform(&q) < 29.59, "{q:?}");
        assert!(pat.iter().all(|&c| c > 0) && q.iter().all(|&c| c > 0));
    }

    #[test]
    fn specular_is_a_power_of_diffuse_with_one_exponent_per_yarn() {
        for p in samples().iter().take(500) {
            for y in [&p.warp, &p.weft] {
                let ms: Vec<f64> = (0..3)
                    .filter(|&c| y.diffuse[c] > 0.05 && y.diffuse[c] < 0.95)
                    .map(|c| y.specular[c].ln() / y.diffuse[c].ln())
                    .collect();
                for m in &ms {
                    assert!((m - ms[0]).abs() < 1e-9 && (0.0..=1.0).contains(m));
                }
            }
            assert_eq!(p.optical_thickness, 2.0);
            assert_eq!(p.warp.max_inclination, 30.0);
            assert!(p.validate().is_ok());
        }
    }

    #[test]
    fn warp_and_weft_are_independent() {
        let s = samples();
        let a: Vec<f64> = s.iter().map(|p| p.warp.density).collect();
        let b: Vec<f64> = s.iter().map(|p| p.weft.density).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let (ma, mb) = (mean(&a), mean(&b));
        let cov: f64 = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - ma) * (y - mb))
            .sum::<f64>()
            / a.len() as f64;
        let sd = |v: &[f64], m: f64| {
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        let r = cov / (sd(&a, ma) * sd(&b, mb));
        assert!(r.abs() < 0.03, "correlation {r}");
    }

    #[test]
    fn overrides_apply_and_bad_configs_are_refused() {
        let c = SamplerConfig::from_json_str(r#"{"patterns": ["satin"], "noise_levels": [10], "optical_thickness": {"uniform": [0.5, 4.0]}}"#).unwrap();
        for i in 0..50 {
            let p = sample_of(&c, 1, i);
            assert_eq!(p.pattern, PatternSpec::Builtin(BuiltinPattern::Satin));
            assert_eq!(p.noise_level, 10);
            assert!((0.5..=4.0).contains(&p.optical_thickness));
        }
        // Overriding one distribution leaves the draws of the others unchanged.
        let d = SamplerConfig::default();
        let a = sample_of(&d, 1, 3);
        let b = sample_of(&c, 1, 3);
        assert_eq!(a.warp, b.warp);
        assert!(
            SamplerConfig::from_json_str(r#"{"density": {"uniform": [1, 400]}}"#)
                .unwrap_err()
                .to_string()
                .contains("density")
        );
        assert!(SamplerConfig::from_json_str(r#"{"patterns": ["tartan"]}"#)
            .unwrap_err()
            .to_string()
            .contains("tartan"));
        assert!(SamplerConfig::from_json_str(r#"{"noise_levels": [11]}"#).is_err());
        assert!(SamplerConfig::from_json_str(r#"{"colour": 1}"#)
            .unwrap_err()
            .to_string()
            .contains("unknown field"));
    }
}
