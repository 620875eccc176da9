//! Restarts that exchange what the warp and the weft carry.
//!
//! The loss cannot tell from a short run which yarn system shows which colour: a fabric of a
//! magenta weft over a white warp can be explained, to within a few times the truth's loss,
//! by a green channel carried by the warp's specular term and the weft's diffuse one, or by
//! the two yarns' colours the wrong way round. Gauss–Newton does not leave such a point (it
//! must pass through fabrics that fit much worse), and on the held-out set of
//! `scripts/eval-fit.sh` seven of twenty fits ended there, their losses 12–50× the truth's
//! (docs/results.md, "Fit: colours solved for, and swapped"). So the fit also tries the answer with the two
//! systems' appearance exchanged, wholly or one colour channel at a time, and keeps what
//! the loss prefers (`fit::swap_restarts`).

use fabric_model::params::YarnParams;
use fabric_model::FabricParams;

/// What a variant exchanges between warp and weft.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Swap {
    /// The diffuse albedos.
    Diffuse,
    /// The specular albedos.
    Specular,
    /// Both albedos: the yarns' colours.
    Colours,
    /// Everything but the density and the inclination: which yarn looks like which.
    Appearance,
    /// Diffuse and specular of one colour channel (0 red, 1 green, 2 blue).
    Channel(usize),
}

impl Swap {
    pub const ALL: [Swap; 7] = [
        Swap::Diffuse,
        Swap::Specular,
        Swap::Colours,
        Swap::Appearance,
        Swap::Channel(0),
        Swap::Channel(1),
        Swap::Channel(2),
    ];

    /// It exchanges albedos only (the geometry, and so the basis images of `albedo.rs`,
    /// stay as they were).
    pub fn albedos_only(self) -> bool {
        self != Swap::Appearance
    }

    pub fn name(self) -> String {
        match self {
            Swap::Diffuse => "diffuse".into(),
            Swap::Specular => "specular".into(),
            Swap::Colours => "colours".into(),
            Swap::Appearance => "appearance".into(),
            Swap::Channel(c) => format!("channel {}", ["red", "green", "blue"][c.min(2)]),
        }
    }

    /// `p` with this swap applied.
    pub fn apply(self, p: &FabricParams) -> FabricParams {
        let mut q = p.clone();
        let (a, b) = (&mut q.warp, &mut q.weft);
        match self {
            Swap::Diffuse => std::mem::swap(&mut a.diffuse, &mut b.diffuse),
            Swap::Specular => std::mem::swap(&mut a.specular, &mut b.specular),
            Swap::Colours => {
                std::mem::swap(&mut a.diffuse, &mut b.diffuse);
                std::mem::swap(&mut a.specular, &mut b.specular);
            }
            Swap::Appearance => {
                let keep = |y: &YarnParams, from: &YarnParams| YarnParams {
                    density: y.density,
                    max_inclination: y.max_inclination,
                    width: y.width,
                    ..from.clone()
                };
                let (na, nb) = (keep(a, b), keep(b, a));
                *a = na;
                *b = nb;
            }
            Swap::Channel(c) => {
                std::mem::swap(&mut a.diffuse[c], &mut b.diffuse[c]);
                std::mem::swap(&mut a.specular[c], &mut b.specular[c]);
            }
        }
        q
    }
}

/// The variants of `p` that differ from it, each with its swap.
pub fn variants(p: &FabricParams) -> Vec<(Swap, FabricParams)> {
    Swap::ALL
        .iter()
        .map(|&s| (s, s.apply(p)))
        .filter(|(_, q)| q != p)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    fn two_yarns() -> FabricParams {
        let mut p = FabricParams::example_twill();
        p.warp.diffuse = [0.9, 0.1, 0.8];
        p.warp.specular = [0.7, 0.2, 0.6];
        p.warp.roughness = 0.3;
        p.warp.density = 100.0;
        p.weft.diffuse = [0.2, 0.5, 0.3];
        p.weft.specular = [0.4, 0.9, 0.5];
        p.weft.roughness = 0.6;
        p.weft.density = 150.0;
        p
    }

    #[test]
    fn each_swap_is_its_own_inverse_and_keeps_the_lattice() {
        let p = two_yarns();
        for s in Swap::ALL {
            let q = s.apply(&p);
            assert_ne!(q, p, "{}", s.name());
            assert_eq!(s.apply(&q), p, "{}", s.name());
            assert_eq!((q.warp.density, q.weft.density), (100.0, 150.0));
        }
    }

    #[test]
    fn a_channel_swap_moves_only_that_channel() {
        let q = Swap::Channel(1).apply(&two_yarns());
        assert_eq!(q.warp.diffuse, [0.9, 0.5, 0.8]);
        assert_eq!(q.weft.specular, [0.4, 0.2, 0.5]);
        assert_eq!(q.warp.roughness, 0.3);
    }

    #[test]
    fn identical_yarns_have_no_variants() {
        let mut p = two_yarns();
        p.weft = YarnParams {
            density: p.weft.density,
            ..p.warp.clone()
        };
        assert!(variants(&p).is_empty());
        assert_eq!(variants(&two_yarns()).len(), 7);
    }
}
