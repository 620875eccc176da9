//! fabric-data: synthetic training and test data for fabricfit.
//!
//! The Table 2 parameter sampler ([`sampler`]), the dataset layout ([`dataset`]), the
//! reproducible, restartable and shardable generator ([`generate`]), the streaming reader
//! with a deterministic split ([`reader`]), normalised network targets ([`targets`]) and
//! image encoding and decoding ([`image_io`]).

// Per-channel loops index several arrays at once; iterators would hide that.
#![allow(clippy::needless_range_loop)]

pub mod dataset;
pub mod drafts;
pub mod error;
pub mod generate;
pub mod image_io;
pub mod reader;
pub mod rng;
pub mod sampler;
pub mod targets;

pub use dataset::{DatasetSpec, Record, Shard, ViewSpec};
pub use error::{DataError, ViewOption};
pub use generate::{merge, Plan, Summary};
pub use reader::{Batch, Dataset, Sample, Split};
pub use sampler::SamplerConfig;
