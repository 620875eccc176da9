pub mod brdf;
pub mod fit;
pub mod generate;
pub mod render;
pub mod train;
