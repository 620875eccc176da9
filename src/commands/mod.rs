pub mod brdf;
pub mod compare;
pub mod export;
pub mod fit;
pub mod generate;
pub mod render;
pub mod train;
