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
//!   cargo run --release -p fabric-fit --example ssim_quarter -- PHOTO FIT_DIR [SPP [R]]
//!
//! With R, also the best SSIM over the render's whole-pixel shifts within ±R pixels.
//!
//! FIT_DIR is what `fabricfit fit PHOTO -o DIR` wrote for the photo (params.json and
//! scene.json).

use fabric_data::image_io::encode;
use fabric_fit::metrics::ssim;
use fabric_fit::photo::luminance;
use fabric_fit::Photo;
use fabric_model::render::{render, RenderSettings};
use fabric_model::{FabricParams, Scene};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: ssim_quarter PHOTO FIT_DIR [SPP [R]]");
        std::process::exit(2);
    }
    let dir = Path::new(&args[1]);
    let spp: u32 = args
        .get(2)
        .map_or(64, |s| s.parse().expect("SPP is a count"));
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).expect(name);
    let params = FabricParams::from_json_str(&read("params.json")).expect("params.json");
    let scene = Scene::from_json_str(&read("scene.json")).expect("scene.json");
    let photo = Photo::load(args[0].as_ref(), scene.image.encoding).expect("the photo");
    let ps = scene.prepare().expect("the scene");
    assert_eq!(ps.width(), photo.side, "the fit's scene is the photo's");
    let img = render(&params, &ps, &RenderSettings::full(&ps, spp, 1), None).expect("the render");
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
    // With a fourth argument R: the best SSIM over the render's whole-pixel shifts within
    // ±R (both images cut to the part every shift covers), an upper bound on what lining
    // the model's yarn lattice up with the photo's could give.
    let Some(r) = args.get(3).map(|s| s.parse::<i64>().expect("R is a count")) else {
        return;
    };
    let inner = side as i64 - 2 * r;
    let m = (inner / 4) as u32;
    let cut = |v: &[[f32; 3]], dx: i64, dy: i64| -> Vec<[f32; 3]> {
        let mut out = Vec::with_capacity((inner * inner) as usize);
        for y in 0..inner {
            for x in 0..inner {
                out.push(v[((y + r + dy) * side as i64 + x + r + dx) as usize]);
            }
        }
        let w = [0.0, 0.0, inner as f64, inner as f64];
        Photo::from_linear(inner as u32, out).area_resample(w, m)
    };
    let cov: Vec<[f32; 3]> = img.coverage.iter().map(|&c| [c; 3]).collect();
    let photo_px: Vec<[f32; 3]> = (0..side * side)
        .map(|i| photo.at(i % side, i / side))
        .collect();
    let pa: Vec<f64> = cut(&photo_px, 0, 0).iter().map(display).collect();
    let mut best = (f64::MIN, 0, 0);
    for dy in -r..=r {
        for dx in -r..=r {
            let rb: Vec<f64> = cut(&img.rgb, dx, dy).iter().map(display).collect();
            let mk: Vec<bool> = cut(&cov, dx, dy)
                .iter()
                .map(|c| c[0] >= 1.0 - 1e-4)
                .collect();
            let s = ssim(&pa, &rb, m as usize, m as usize, Some(&mk));
            if s > best.0 {
                best = (s, dx, dy);
            }
        }
    }
    println!(
        "{} {m}x{m} best shift ({}, {}) ssim {:.4}",
        args[0], best.1, best.2, best.0
    );
}
