pub mod brdf;
pub mod render;
