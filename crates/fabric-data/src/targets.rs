//! Network targets: a parameter set as a vector in [0, 1]⁺ and back.
//!
//! Each continuous parameter is mapped so that Table 2's distribution becomes U(0, 1):
//! density (y − 45)/290, roughness (√α − 0.1)/0.9, k_d and k_s as they are, β (β − 0.1)/1.9,
//! w as it is, Q/10. The pattern is a class label, not part of the vector. The mapping is
//! fixed (it does not follow a sampler override), so networks trained on different sets
//! predict the same thing.

use fabric_model::params::{PatternSpec, YarnParams, SCHEMA_VERSION};
use fabric_model::{BuiltinPattern, FabricParams};

pub const TARGET_NAMES: [&str; TARGET_COUNT] = [
    "warp.density",
    "warp.roughness",
    "warp.diffuse[0]",
    "warp.diffuse[1]",
    "warp.diffuse[2]",
    "warp.specular[0]",
    "warp.specular[1]",
    "warp.specular[2]",
    "warp.heightfield_scale",
    "weft.density",
    "weft.roughness",
    "weft.diffuse[0]",
    "weft.diffuse[1]",
    "weft.diffuse[2]",
    "weft.specular[0]",
    "weft.specular[1]",
    "weft.specular[2]",
    "weft.heightfield_scale",
    "diffuse_blend",
    "noise_level",
];
pub const TARGET_COUNT: usize = 20;

fn yarn_to(y: &YarnParams, out: &mut [f32]) {
    out[0] = ((y.density - 45.0) / 290.0) as f32;
    out[1] = ((y.roughness.sqrt() - 0.1) / 0.9) as f32;
    for c in 0..3 {
        out[2 + c] = y.diffuse[c] as f32;
        out[5 + c] = y.specular[c] as f32;
    }
    out[8] = ((y.heightfield_scale - 0.1) / 1.9) as f32;
}

fn yarn_from(v: &[f32], template: &YarnParams) -> YarnParams {
    let v: Vec<f64> = v.iter().map(|&x| x as f64).collect();
    let r = 0.1 + 0.9 * v[1];
    YarnParams {
        density: 45.0 + 290.0 * v[0],
        roughness: r * r,
        diffuse: [v[2], v[3], v[4]],
        specular: [v[5], v[6], v[7]],
        heightfield_scale: 0.1 + 1.9 * v[8],
        max_inclination: template.max_inclination,
    }
}

/// The normalised target vector of a parameter set.
pub fn normalise(p: &FabricParams) -> [f32; TARGET_COUNT] {
    let mut t = [0.0; TARGET_COUNT];
    yarn_to(&p.warp, &mut t[0..9]);
    yarn_to(&p.weft, &mut t[9..18]);
    t[18] = p.diffuse_blend as f32;
    t[19] = p.noise_level as f32 / 10.0;
    t
}

/// The class label of a built-in pattern (the seed's pattern number), if it is one.
pub fn pattern_label(p: &FabricParams) -> Option<usize> {
    match p.pattern {
        PatternSpec::Builtin(b) => BuiltinPattern::ALL.iter().position(|x| *x == b),
        PatternSpec::Draft(_) => None,
    }
}

/// A parameter set from a target vector and a pattern label; values are clamped into the
/// accepted ranges, and fields the vector does not carry come from the model defaults.
pub fn denormalise(t: &[f32; TARGET_COUNT], label: usize) -> FabricParams {
    let template = FabricParams::example_twill();
    let c = |x: f32| x.clamp(0.0, 1.0);
    let mut v = *t;
    for x in v.iter_mut() {
        *x = c(*x);
    }
    FabricParams {
        schema_version: SCHEMA_VERSION,
        pattern: PatternSpec::Builtin(BuiltinPattern::ALL[label.min(4)]),
        warp: yarn_from(&v[0..9], &template.warp),
        weft: yarn_from(&v[9..18], &template.weft),
        diffuse_blend: v[18] as f64,
        noise_level: (v[19] * 10.0).round() as i64,
        optical_thickness: fabric_model::params::DEFAULT_OPTICAL_THICKNESS,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::sampler::SamplerConfig;

    #[test]
    fn round_trip_and_unit_range() {
        let c = SamplerConfig::default();
        for i in 0..500 {
            let p = c.sample(&mut Rng::for_sample(9, i));
            let t = normalise(&p);
            assert!(t.iter().all(|x| (-1e-6..=1.0 + 1e-6).contains(x)), "{t:?}");
            let q = denormalise(&t, pattern_label(&p).unwrap());
            assert_eq!(q.pattern, p.pattern);
            assert_eq!(q.noise_level, p.noise_level);
            let (a, b) = (p.continuous(), q.continuous());
            for k in 0..a.len() {
                assert!(
                    (a[k] - b[k]).abs() <= 1e-5 * a[k].abs().max(1.0),
                    "{k}: {} {}",
                    a[k],
                    b[k]
                );
            }
            assert!(q.validate().is_ok());
        }
    }
}
