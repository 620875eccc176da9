//! fabric-net: FabricNet in candle, the network that gives fabricfit's optimiser its start.
//!
//! [`model`] (the architecture, with [`conv`]'s im2col convolution), [`train`] (the training
//! loop, resumable, with [`optim`]'s saveable AdamW and [`augment`]'s phone degradations),
//! [`evaluate`] (scores on a dataset) and [`infer`] (candidates for the fitter).

pub mod augment;
pub mod checkpoint;
pub mod conv;
pub mod data;
pub mod error;
pub mod evaluate;
pub mod infer;
pub mod model;
pub mod optim;
pub mod train;

pub use error::NetError;
pub use infer::{Candidate, Predictor};
pub use model::{FabricNet, NetConfig};
