//! fabric-model: the procedural woven-fabric appearance model of fabricfit.
//!
//! Parameters ([`params`]), weave patterns from drafts ([`pattern`]), yarn geometry
//! ([`yarn`]), the BRDF ([`brdf`]), deterministic noise ([`noise`]), scenes as data
//! ([`scene`]), a parallel renderer with forward-mode derivatives ([`render`]) and a sampler
//! of its whole accepted domain for finiteness checks ([`domain`]). This crate
//! knows nothing of files, images, candle or argmin.

// Per-channel loops index several arrays at once; iterators would hide that.
#![allow(clippy::needless_range_loop)]

pub mod brdf;
pub mod domain;
pub mod error;
pub mod json;
pub mod limits;
pub mod noise;
pub mod param_table;
pub mod params;
pub mod pattern;
pub mod real;
pub mod render;
pub mod sampler;
pub mod scene;
pub mod shading;
pub mod yarn;

pub use error::{FieldError, ModelError};
pub use params::{FabricParams, CONTINUOUS_COUNT, CONTINUOUS_NAMES};
pub use pattern::{BuiltinPattern, WeavePattern, YarnKind};
pub use render::{
    render, render_cached, render_jacobian, render_jacobian_cached, render_lobes_cached, Image,
    JacobianImage, RenderSettings, SampleGeometry, SensorClamp, Window,
};
pub use scene::{PreparedScene, Scene};
