//! A fit's re-render against its photo at a quarter of the photo's side: the measure the
//! real-photo issue states ("SSIM of the 4×-downsampled images"). The report's own
//! `quality.ssim_whole` compares at 128² whatever the photo's size (7.5× down for a
//! 960-pixel photo, 24× for 3072), so for photos larger than 512 it is another number.
//!
//! The answer is rendered at the photo's side with `SPP` samples per pixel (default 64,
//! i.e. 1024 behind each quarter-side pixel), both images are area-averaged to a quarter of
//! the side, and SSIM is taken on display-encoded luminance over the pixels the fabric
//! covers entirely, as the report's SSIM is.
//!
//!   cargo run --release -p fabric-fit --example ssim_quarter -- PHOTO FIT_DIR [SPP]
//!
//! FIT_DIR is what `fabricfit fit PHOTO -o DIR` wrote for the photo (params.json and
//! scene.json).

use fabric_fit::metrics::ssim;
use fabric_fit::photo::luminance;
use fabric_fit::Photo;
use fabric_model::render::{render, RenderSettings};
use fabric_data::image_io::encode;
use fabric_model::{FabricParams, Scene};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: ssim_quarter PHOTO FIT_DIR [SPP]");
        std::process::exit(2);
    }
    let dir = Path::new(&args[1]);
    let spp: u32 = args.get(2).map_or(64, |s| s.parse().expect("SPP is a count"));
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).expect(name);
    let params = FabricParams::from_json_str(&read("params.json")).expect("params.json");
    let scene = Scene::from_json_str(&read("scene.json")).expect("scene.json");
    let photo = Photo::load(args[0].as_ref(), scene.image.encoding).expect("the photo");
    let ps = scene.prepare().expect("the scene");
    assert_eq!(ps.width(), photo.side, "the fit's scene is the photo's");
    let img = render(
        &params,
        &ps,
        &RenderSettings::full(&ps, spp, 1),
        None,
    )
    .expect("the render");
    let side = photo.side;
    let n = side / 4;
    let whole = [0.0, 0.0, side as f64, side as f64];
    let down = |rgb: Vec<[f32; 3]>| Photo::from_linear(side, rgb).area_resample(whole, n);
    let render_q = down(img.rgb.clone());
    let coverage = down(img.coverage.iter().map(|&c| [c; 3]).collect());
    let photo_q = photo.area_resample(whole, n);
    let enc = scene.image.encoding;
    let display = |p: &[f32; 3]| encode(luminance(p.map(|v| v.clamp(0.0, 1.0))), enc) as f64;
    let mask: Vec<bool> = coverage.iter().map(|c| c[0] >= 1.0 - 1e-4).collect();
    let a: Vec<f64> = photo_q.iter().map(display).collect();
    let b: Vec<f64> = render_q.iter().map(display).collect();
    let s = ssim(&a, &b, n as usize, n as usize, Some(&mask));
    println!("{} {n}x{n} ssim {s:.4}", args[0]);
}
