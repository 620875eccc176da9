pub mod brdf;
pub mod generate;
pub mod render;
pub mod train;
