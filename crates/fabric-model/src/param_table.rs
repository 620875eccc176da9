//! The one table of continuous parameters. Every layout that lists them (the parameter
//! vector and the Jacobian's columns, validation, the shading variables, the network
//! targets, the Table 2 sampler's defaults) is derived from [`CONTINUOUS`], so adding a
//! parameter is one entry here plus the field it reads.

use crate::params::{
    FabricParams, Range, ALBEDO_RANGE, BLEND_RANGE, DEFAULT_DIFFUSE_BLEND,
    DEFAULT_MAX_INCLINATION_DEG, DEFAULT_OPTICAL_THICKNESS, DENSITY_RANGE, HEIGHTFIELD_RANGE,
    INCLINATION_RANGE, OPTICAL_THICKNESS_RANGE, ROUGHNESS_RANGE, WIDTH_RANGE,
};
use crate::pattern::YarnKind;

/// Which yarn system a parameter belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum System {
    Warp,
    Weft,
    /// Shared by the whole fabric.
    Fabric,
}

impl System {
    pub const fn of(kind: YarnKind) -> Self {
        match kind {
            YarnKind::Warp => System::Warp,
            YarnKind::Weft => System::Weft,
        }
    }
}

/// What a parameter is (the field it reads), independent of its yarn system.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    Density,
    Roughness,
    /// k_d, channel 0..3.
    Diffuse(usize),
    /// k_s, channel 0..3.
    Specular(usize),
    HeightfieldScale,
    MaxInclination,
    /// Yarn width, a fraction of the cell.
    Width,
    DiffuseBlend,
    OpticalThickness,
}

/// How the paper's Table 2 samples a parameter (`None` in the table: Table 2 does not sample
/// it directly, or leaves it fixed).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sampling {
    Uniform(f64, f64),
    /// U(a, b)²: Table 2's roughness.
    UniformSquared(f64, f64),
}

/// The network target of a parameter: `(f(x) − lo)/(hi − lo)` with `f` the identity or √,
/// chosen so that Table 2's distribution becomes U(0, 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalisation {
    pub lo: f64,
    pub hi: f64,
    pub sqrt: bool,
}

impl Normalisation {
    pub fn apply(&self, x: f64) -> f64 {
        let f = if self.sqrt { x.max(0.0).sqrt() } else { x };
        (f - self.lo) / (self.hi - self.lo)
    }
    pub fn invert(&self, u: f64) -> f64 {
        let f = self.lo + (self.hi - self.lo) * u;
        if self.sqrt {
            f * f
        } else {
            f
        }
    }
}

/// One continuous parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamSpec {
    /// Its path in params.json, e.g. `warp.diffuse[1]`.
    pub name: &'static str,
    pub system: System,
    pub quantity: Quantity,
    /// Natural unit, for reports.
    pub unit: &'static str,
    /// Accepted values.
    pub valid: Range,
    /// Value used where nothing else gives one (a parameter held fixed, a template).
    pub default: f64,
    pub table2: Option<Sampling>,
    /// Predicted by FabricNet, normalised this way; `None`: not a network target.
    pub target: Option<Normalisation>,
}

const fn unit_target() -> Option<Normalisation> {
    Some(Normalisation {
        lo: 0.0,
        hi: 1.0,
        sqrt: false,
    })
}

macro_rules! yarn_block {
    ($sys:expr, $p:literal) => {
        [
            ParamSpec {
                name: concat!($p, ".density"),
                system: $sys,
                quantity: Quantity::Density,
                unit: "yarns/inch",
                valid: DENSITY_RANGE,
                default: 100.0,
                table2: Some(Sampling::Uniform(45.0, 335.0)),
                target: Some(Normalisation {
                    lo: 45.0,
                    hi: 335.0,
                    sqrt: false,
                }),
            },
            ParamSpec {
                name: concat!($p, ".roughness"),
                system: $sys,
                quantity: Quantity::Roughness,
                unit: "α",
                valid: ROUGHNESS_RANGE,
                default: 0.25,
                table2: Some(Sampling::UniformSquared(0.1, 1.0)),
                target: Some(Normalisation {
                    lo: 0.1,
                    hi: 1.0,
                    sqrt: true,
                }),
            },
            yarn_block!(@albedo $sys, concat!($p, ".diffuse[0]"), Diffuse(0), 0.5, Some(Sampling::Uniform(0.0, 1.0))),
            yarn_block!(@albedo $sys, concat!($p, ".diffuse[1]"), Diffuse(1), 0.5, Some(Sampling::Uniform(0.0, 1.0))),
            yarn_block!(@albedo $sys, concat!($p, ".diffuse[2]"), Diffuse(2), 0.5, Some(Sampling::Uniform(0.0, 1.0))),
            // k_s = k_d^m (Table 2): not sampled on its own.
            yarn_block!(@albedo $sys, concat!($p, ".specular[0]"), Specular(0), 0.5, None),
            yarn_block!(@albedo $sys, concat!($p, ".specular[1]"), Specular(1), 0.5, None),
            yarn_block!(@albedo $sys, concat!($p, ".specular[2]"), Specular(2), 0.5, None),
            ParamSpec {
                name: concat!($p, ".heightfield_scale"),
                system: $sys,
                quantity: Quantity::HeightfieldScale,
                unit: "β",
                valid: HEIGHTFIELD_RANGE,
                default: 1.0,
                table2: Some(Sampling::Uniform(0.1, 2.0)),
                target: Some(Normalisation {
                    lo: 0.1,
                    hi: 2.0,
                    sqrt: false,
                }),
            },
            ParamSpec {
                name: concat!($p, ".max_inclination"),
                system: $sys,
                quantity: Quantity::MaxInclination,
                unit: "degrees",
                valid: INCLINATION_RANGE,
                default: DEFAULT_MAX_INCLINATION_DEG,
                table2: None,
                target: None,
            },
            // Not in the paper (its yarns fill their cells): a departure, docs/model.md.
            ParamSpec {
                name: concat!($p, ".width"),
                system: $sys,
                quantity: Quantity::Width,
                unit: "of the cell",
                valid: WIDTH_RANGE,
                default: 1.0,
                table2: None,
                target: None,
            },
        ]
    };
    (@albedo $sys:expr, $name:expr, $q:ident($c:literal), $default:expr, $t2:expr) => {
        ParamSpec {
            name: $name,
            system: $sys,
            quantity: Quantity::$q($c),
            unit: "albedo",
            valid: ALBEDO_RANGE,
            default: $default,
            table2: $t2,
            target: unit_target(),
        }
    };
}

const WARP: [ParamSpec; YARN_PARAM_COUNT] = yarn_block!(System::Warp, "warp");
const WEFT: [ParamSpec; YARN_PARAM_COUNT] = yarn_block!(System::Weft, "weft");
const FABRIC: [ParamSpec; 2] = [
    ParamSpec {
        name: "diffuse_blend",
        system: System::Fabric,
        quantity: Quantity::DiffuseBlend,
        unit: "w",
        valid: BLEND_RANGE,
        default: DEFAULT_DIFFUSE_BLEND,
        table2: Some(Sampling::Uniform(0.0, 1.0)),
        target: unit_target(),
    },
    ParamSpec {
        name: "optical_thickness",
        system: System::Fabric,
        quantity: Quantity::OpticalThickness,
        unit: "Tρ",
        valid: OPTICAL_THICKNESS_RANGE,
        default: DEFAULT_OPTICAL_THICKNESS,
        table2: None,
        target: None,
    },
];

/// Continuous parameters per yarn system.
pub const YARN_PARAM_COUNT: usize = 11;
/// Number of continuous parameters (columns of the Jacobian).
pub const CONTINUOUS_COUNT: usize = 2 * YARN_PARAM_COUNT + FABRIC.len();

/// The table: warp block, weft block, then the fabric-wide parameters.
pub const CONTINUOUS: [ParamSpec; CONTINUOUS_COUNT] = {
    let mut t = [WARP[0]; CONTINUOUS_COUNT];
    let mut i = 0;
    while i < YARN_PARAM_COUNT {
        t[i] = WARP[i];
        t[YARN_PARAM_COUNT + i] = WEFT[i];
        i += 1;
    }
    let mut j = 0;
    while j < FABRIC.len() {
        t[2 * YARN_PARAM_COUNT + j] = FABRIC[j];
        j += 1;
    }
    t
};

/// Names of the continuous parameters, in the order of [`FabricParams::continuous`] and of
/// the Jacobian's columns.
pub const CONTINUOUS_NAMES: [&str; CONTINUOUS_COUNT] = {
    let mut n = [""; CONTINUOUS_COUNT];
    let mut i = 0;
    while i < CONTINUOUS_COUNT {
        n[i] = CONTINUOUS[i].name;
        i += 1;
    }
    n
};

const fn same_quantity(a: Quantity, b: Quantity) -> bool {
    match (a, b) {
        (Quantity::Diffuse(x), Quantity::Diffuse(y)) => x == y,
        (Quantity::Specular(x), Quantity::Specular(y)) => x == y,
        (Quantity::Density, Quantity::Density)
        | (Quantity::Roughness, Quantity::Roughness)
        | (Quantity::HeightfieldScale, Quantity::HeightfieldScale)
        | (Quantity::MaxInclination, Quantity::MaxInclination)
        | (Quantity::Width, Quantity::Width)
        | (Quantity::DiffuseBlend, Quantity::DiffuseBlend)
        | (Quantity::OpticalThickness, Quantity::OpticalThickness) => true,
        _ => false,
    }
}

const fn same_system(a: System, b: System) -> bool {
    matches!(
        (a, b),
        (System::Warp, System::Warp)
            | (System::Weft, System::Weft)
            | (System::Fabric, System::Fabric)
    )
}

/// The column of (system, quantity); panics (at compile time in const use) if absent.
pub const fn index_of(system: System, quantity: Quantity) -> usize {
    let mut i = 0;
    while i < CONTINUOUS_COUNT {
        if same_system(CONTINUOUS[i].system, system)
            && same_quantity(CONTINUOUS[i].quantity, quantity)
        {
            return i;
        }
        i += 1;
    }
    panic!("no such continuous parameter")
}

impl ParamSpec {
    /// This parameter's value in `p`.
    pub fn get(&self, p: &FabricParams) -> f64 {
        let y = match self.system {
            System::Warp => &p.warp,
            System::Weft => &p.weft,
            System::Fabric => {
                return match self.quantity {
                    Quantity::DiffuseBlend => p.diffuse_blend,
                    Quantity::OpticalThickness => p.optical_thickness,
                    q => unreachable!("{q:?} is not fabric-wide"),
                }
            }
        };
        match self.quantity {
            Quantity::Density => y.density,
            Quantity::Roughness => y.roughness,
            Quantity::Diffuse(c) => y.diffuse[c],
            Quantity::Specular(c) => y.specular[c],
            Quantity::HeightfieldScale => y.heightfield_scale,
            Quantity::MaxInclination => y.max_inclination,
            Quantity::Width => y.width,
            q => unreachable!("{q:?} is not per yarn"),
        }
    }

    /// Set this parameter's value in `p`.
    pub fn set(&self, p: &mut FabricParams, v: f64) {
        let y = match self.system {
            System::Warp => &mut p.warp,
            System::Weft => &mut p.weft,
            System::Fabric => {
                match self.quantity {
                    Quantity::DiffuseBlend => p.diffuse_blend = v,
                    Quantity::OpticalThickness => p.optical_thickness = v,
                    q => unreachable!("{q:?} is not fabric-wide"),
                }
                return;
            }
        };
        match self.quantity {
            Quantity::Density => y.density = v,
            Quantity::Roughness => y.roughness = v,
            Quantity::Diffuse(c) => y.diffuse[c] = v,
            Quantity::Specular(c) => y.specular[c] = v,
            Quantity::HeightfieldScale => y.heightfield_scale = v,
            Quantity::MaxInclination => y.max_inclination = v,
            Quantity::Width => y.width = v,
            q => unreachable!("{q:?} is not per yarn"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_consistent() {
        let names: std::collections::BTreeSet<_> = CONTINUOUS_NAMES.iter().collect();
        assert_eq!(names.len(), CONTINUOUS_COUNT, "names are unique");
        let mut p = FabricParams::example_twill();
        for (i, s) in CONTINUOUS.iter().enumerate() {
            assert_eq!(index_of(s.system, s.quantity), i);
            assert!(s.valid.contains(s.default), "{}", s.name);
            if let Some(t) = s.target {
                assert!((t.invert(t.apply(s.default)) - s.default).abs() < 1e-12);
            }
            // get/set address exactly one field each.
            let before = p.continuous();
            s.set(&mut p, s.default + 0.125);
            let after = p.continuous();
            for k in 0..CONTINUOUS_COUNT {
                assert_eq!(after[k] != before[k], k == i, "{} touched {k}", s.name);
            }
            s.set(&mut p, before[i]);
        }
        assert_eq!(CONTINUOUS_NAMES[0], "warp.density");
        assert_eq!(CONTINUOUS_NAMES[CONTINUOUS_COUNT - 1], "optical_thickness");
    }
}
