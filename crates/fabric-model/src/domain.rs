//! Parameter sets drawn over the model's whole accepted domain, biased toward its bounds and
//! toward the known hard cases (a zero heightfield under noise level 10, which makes the
//! yarn's relief negative; zero optical thickness), for finiteness checks: the renderer's
//! test and `examples/sweep_finite.rs`, whose counts docs/results.md reports.

use crate::noise::splitmix64;
use crate::params::*;
use crate::pattern::BuiltinPattern;

/// A deterministic stream of parameter sets; `draw(k)` depends only on the seed and on how
/// many sets were drawn before.
pub struct DomainSampler {
    state: u64,
    /// Density range drawn from (the accepted range by default; a test rendering a dozen
    /// pixels keeps it moderate so that its image still resolves yarns).
    pub density: Range,
}

impl DomainSampler {
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed,
            density: DENSITY_RANGE,
        }
    }

    fn uniform(&mut self) -> f64 {
        self.state = splitmix64(self.state);
        (self.state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A quarter of the draws at each bound, half uniform inside.
    fn pick(&mut self, r: Range) -> f64 {
        let u = self.uniform();
        if u < 0.25 {
            r.min
        } else if u < 0.5 {
            r.max
        } else {
            r.min + (r.max - r.min) * self.uniform()
        }
    }

    /// Parameter set number `trial`: the pattern cycles through the built-in ones, the noise
    /// level is 10 on even trials, and every third trial has a flat warp and a zero optical
    /// thickness.
    pub fn draw(&mut self, trial: usize) -> FabricParams {
        let mut p = FabricParams::example_twill();
        p.pattern = PatternSpec::Builtin(BuiltinPattern::ALL[trial % BuiltinPattern::ALL.len()]);
        let density = self.density;
        for system in 0..2 {
            let mut y = YarnParams::plain(
                self.pick(density),
                self.pick(ROUGHNESS_RANGE),
                [0; 3].map(|_| self.pick(ALBEDO_RANGE)),
                [0; 3].map(|_| self.pick(ALBEDO_RANGE)),
                self.pick(HEIGHTFIELD_RANGE),
                self.pick(INCLINATION_RANGE),
            );
            y.width = self.pick(WIDTH_RANGE);
            if system == 0 {
                p.warp = y;
            } else {
                p.weft = y;
            }
        }
        p.diffuse_blend = self.pick(BLEND_RANGE);
        p.optical_thickness = self.pick(OPTICAL_THICKNESS_RANGE);
        p.noise_level = if trial.is_multiple_of(2) {
            MAX_NOISE_LEVEL as i64
        } else {
            (trial % (MAX_NOISE_LEVEL as usize + 1)) as i64
        };
        if trial.is_multiple_of(3) {
            p.warp.heightfield_scale = 0.0;
            p.optical_thickness = 0.0;
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_valid_reach_the_bounds_and_repeat() {
        let mut a = DomainSampler::new(7);
        let mut b = DomainSampler::new(7);
        let (mut at_min, mut at_max) = (false, false);
        for k in 0..200 {
            let p = a.draw(k);
            assert!(p.validate().is_ok(), "{p:?}");
            assert_eq!(p, b.draw(k));
            at_min |= p.warp.roughness == ROUGHNESS_RANGE.min;
            at_max |= p.weft.density == DENSITY_RANGE.max;
        }
        assert!(at_min && at_max);
    }
}
