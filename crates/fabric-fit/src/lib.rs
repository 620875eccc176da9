//! fabric-fit: recover a fabric's parameters from one photo (Jin et al., "Woven Fabric Capture
//! from a Single Photo", SIGGRAPH Asia 2022), by inverse rendering through fabric-model's
//! differentiable renderer, started from FabricNet and from the photo's power spectrum.
//!
//! [`photo`] (decode, linearise, views), [`register`] (camera from the cylinder's silhouette),
//! [`spectrum`] (yarn densities and rotation from spectral peaks), [`texture`] (translation-
//! invariant statistics), [`objective`] (the loss as residuals with their Jacobian),
//! [`reparam`] (bounded parameters as unconstrained ones), [`optimise`] (argmin's L-BFGS and a
//! Gauss–Newton trust region), [`uncertainty`] (Laplace standard errors, held parameters),
//! [`novel`] (two fabrics compared in a scene no fit sees), [`fit`] (the pipeline, as named
//! stages) and [`report`] (what a fit reports).

// Numerical code indexes colour channels, bands and matrix entries by number; iterator
// chains there would hide which index is which.
#![allow(clippy::needless_range_loop)]

pub mod albedo;
pub mod colour_order;
pub mod colours;
pub mod crop_align;
pub mod draft;
pub mod error;
pub mod exif;
pub mod exposure;
pub mod fft;
pub mod fit;
pub mod flat;
pub mod gaps;
pub mod jpeg;
pub mod lattice_phase;
pub mod metrics;
pub mod novel;
pub mod objective;
pub mod optimise;
pub mod photo;
pub mod profile;
pub mod register;
pub mod reparam;
pub mod repeat_comb;
pub mod report;
pub mod residual;
pub mod spectrum;
pub mod swaps;
pub mod texture;
pub mod texture_restarts;
pub mod uncertainty;
pub mod weave_family;
pub mod yarn_lattice;

pub use error::FitError;
pub use fit::{fit, FitOptions, FitResult};
pub use optimise::Method;
pub use photo::Photo;
pub use report::{Budget, Report, TruthCheck, Verdict};
