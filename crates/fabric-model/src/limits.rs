//! Limits shared by every place that checks image sizes and sample counts.

/// Largest image side accepted anywhere (a 16k × 16k render is already 3 GB of f32 RGB).
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// Largest number of samples per pixel.
pub const MAX_SPP: u32 = 65536;
