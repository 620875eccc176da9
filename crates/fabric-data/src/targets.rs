//! Network targets: a parameter set as a vector in [0, 1] and back.
//!
//! The targets are the continuous parameters that the parameter table
//! (`fabric_model::param_table::CONTINUOUS`) gives a normalisation, each mapped so that
//! Table 2's distribution becomes U(0, 1) (density (y − 45)/290, roughness (√α − 0.1)/0.9,
//! k_d and k_s as they are, β (β − 0.1)/1.9, w as it is), followed by the noise level as
//! Q/10. The pattern is a class label, not part of the vector. The mapping is fixed (it does
//! not follow a sampler override), so networks trained on different sets predict the same
//! thing.

use fabric_model::param_table::{ParamSpec, CONTINUOUS, CONTINUOUS_COUNT};
use fabric_model::params::{PatternSpec, MAX_NOISE_LEVEL};
use fabric_model::{BuiltinPattern, FabricParams};

const fn continuous_target_count() -> usize {
    let mut n = 0;
    let mut i = 0;
    while i < CONTINUOUS_COUNT {
        if CONTINUOUS[i].target.is_some() {
            n += 1;
        }
        i += 1;
    }
    n
}

/// Continuous targets (all but the last entry, the noise level).
pub const CONTINUOUS_TARGET_COUNT: usize = continuous_target_count();
pub const TARGET_COUNT: usize = CONTINUOUS_TARGET_COUNT + 1;

/// The parameter-table entries of the continuous targets, in target order.
pub const TARGET_SPECS: [ParamSpec; CONTINUOUS_TARGET_COUNT] = {
    let mut t = [CONTINUOUS[0]; CONTINUOUS_TARGET_COUNT];
    let (mut i, mut k) = (0, 0);
    while i < CONTINUOUS_COUNT {
        if CONTINUOUS[i].target.is_some() {
            t[k] = CONTINUOUS[i];
            k += 1;
        }
        i += 1;
    }
    t
};

pub const TARGET_NAMES: [&str; TARGET_COUNT] = {
    let mut n = ["noise_level"; TARGET_COUNT];
    let mut k = 0;
    while k < CONTINUOUS_TARGET_COUNT {
        n[k] = TARGET_SPECS[k].name;
        k += 1;
    }
    n
};

/// The normalised target vector of a parameter set.
pub fn normalise(p: &FabricParams) -> [f32; TARGET_COUNT] {
    let mut t = [0.0; TARGET_COUNT];
    for (k, spec) in TARGET_SPECS.iter().enumerate() {
        let norm = spec.target.expect("targets have a normalisation");
        t[k] = norm.apply(spec.get(p)) as f32;
    }
    t[CONTINUOUS_TARGET_COUNT] = p.noise_level as f32 / MAX_NOISE_LEVEL as f32;
    t
}

/// The class label of a built-in pattern (the paper's pattern number), if it is one.
pub fn pattern_label(p: &FabricParams) -> Option<usize> {
    match p.pattern {
        PatternSpec::Builtin(b) => BuiltinPattern::ALL.iter().position(|x| *x == b),
        PatternSpec::Draft(_) => None,
    }
}

/// A parameter set from a target vector and a pattern label; values are clamped into
/// Table 2's ranges, and parameters the vector does not carry take their defaults from the
/// parameter table.
pub fn denormalise(t: &[f32; TARGET_COUNT], label: usize) -> FabricParams {
    let pattern =
        PatternSpec::Builtin(BuiltinPattern::ALL[label.min(BuiltinPattern::ALL.len() - 1)]);
    let mut p = FabricParams::defaults(pattern);
    for (k, spec) in TARGET_SPECS.iter().enumerate() {
        let norm = spec.target.expect("targets have a normalisation");
        let v = norm.invert(t[k].clamp(0.0, 1.0) as f64);
        spec.set(&mut p, v.clamp(spec.valid.min, spec.valid.max));
    }
    let q = t[CONTINUOUS_TARGET_COUNT].clamp(0.0, 1.0) * MAX_NOISE_LEVEL as f32;
    p.noise_level = q.round() as i64;
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampler::tests::sample_of;
    use crate::sampler::SamplerConfig;

    #[test]
    fn round_trip_and_unit_range() {
        let c = SamplerConfig::default();
        for i in 0..500 {
            let p = sample_of(&c, 9, i);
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
        assert_eq!(TARGET_COUNT, 20);
        assert_eq!(TARGET_NAMES[8], "warp.heightfield_scale");
        assert_eq!(TARGET_NAMES[19], "noise_level");
    }
}
