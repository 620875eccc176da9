//! The texture term's band energies at the truth of a synthetic photo, against the photo's,
//! for crops sampled several ways: one render at 8, 16 and 64 spp, and two independent
//! 4-spp halves whose difference estimates the render noise's energy (E_M − c·E_D).
//! Which sampling leaves the truth's band energies where the photo's are.
//!
//!   cargo run --release -p fabric-fit --example crop_noise -- PHOTO TRUTH.json

use fabric_fit::objective::crop_window;
use fabric_fit::photo::photo_scene;
use fabric_fit::texture::Bands;
use fabric_fit::Photo;
use fabric_model::{render, FabricParams, RenderSettings, Scene};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let truth = FabricParams::from_json_str(&std::fs::read_to_string(&args[1]).unwrap()).unwrap();
    let scene = Scene::default_cylinder();
    let photo = Photo::load(Path::new(&args[0]), scene.image.encoding).unwrap();
    let mut s = photo_scene(&scene, photo.side);
    let clamp = s.image.clamp.take().unwrap_or(f64::INFINITY);
    let ps = s.prepare().unwrap();
    let n = 128u32;
    let w = crop_window(photo.side, n);
    let bands = Bands::new(n as usize);
    let nb = bands.count();
    let px: Vec<[f64; 3]> = (w.y0 as u32..w.y1 as u32)
        .flat_map(|y| (w.x0 as u32..w.x1 as u32).map(move |x| (x, y)))
        .map(|(x, y)| photo.at(x, y).map(|v| v as f64))
        .collect();
    let energies = |img: &[[f64; 3]]| -> Vec<Vec<f64>> {
        (0..3)
            .map(|c| bands.energies(&img.iter().map(|q| q[c]).collect::<Vec<_>>()))
            .collect()
    };
    let target = energies(&px);
    let eps: Vec<f64> = target
        .iter()
        .map(|t| 1e-3 * t.iter().sum::<f64>() / t.len() as f64 + 1e-12)
        .collect();
    let wt2 = 0.3 / (3 * nb) as f64;
    let term = |e: &[Vec<f64>]| -> f64 {
        let mut t = 0.0;
        for c in 0..3 {
            for b in 0..nb {
                let r =
                    ((e[c][b].max(0.0) + eps[c]).ln() - (target[c][b] + eps[c]).ln()) * wt2.sqrt();
                t += 0.5 * r * r;
            }
        }
        t
    };
    let high = |e: &[Vec<f64>]| -> f64 {
        // Mean log ratio to the photo over the top third of the bands.
        let mut t = 0.0;
        let mut k = 0.0;
        for c in 0..3 {
            for b in (2 * nb / 3)..nb {
                t += ((e[c][b].max(0.0) + eps[c]) / (target[c][b] + eps[c])).ln();
                k += 1.0;
            }
        }
        t / k
    };
    let base_seed = 0x5eedu64;
    let rend = |spp: u32, seed: u64| -> Vec<[f64; 3]> {
        let st = RenderSettings {
            window: w,
            width: n,
            height: n,
            spp,
            seed,
            clamp: None,
        };
        render(&truth, &ps, &st, None)
            .unwrap()
            .rgb
            .iter()
            .map(|v| v.map(|x| x as f64))
            .collect()
    };
    let cl =
        |v: &[[f64; 3]]| -> Vec<[f64; 3]> { v.iter().map(|q| q.map(|x| x.min(clamp))).collect() };
    for spp in [8u32, 16, 64] {
        let e = energies(&cl(&rend(spp, base_seed)));
        println!(
            "single {spp:>3} spp: term {:.6}  high-band log ratio {:+.3}",
            term(&e),
            high(&e)
        );
    }
    for half in [4u32, 8] {
        let a = rend(half, base_seed);
        let b = rend(half, base_seed ^ 0x4a1f);
        let m: Vec<[f64; 3]> = a
            .iter()
            .zip(&b)
            .map(|(x, y)| std::array::from_fn(|c| 0.5 * (x[c] + y[c])))
            .collect();
        let d: Vec<[f64; 3]> = a
            .iter()
            .zip(&b)
            .map(|(x, y)| std::array::from_fn(|c| 0.5 * (x[c] - y[c])))
            .collect();
        let em = energies(&cl(&m));
        let ed = energies(&d);
        for cfac in [0.0, 0.5, 0.75, 1.0] {
            let e: Vec<Vec<f64>> = (0..3)
                .map(|c| (0..nb).map(|k| em[c][k] - cfac * ed[c][k]).collect())
                .collect();
            println!(
                "halves {half}+{half} c {cfac:.2}: term {:.6}  high-band log ratio {:+.3}",
                term(&e),
                high(&e)
            );
        }
    }
}
