//! How the sensor clamp of the low-frequency view should act, at the truth of a synthetic
//! photo: the least-squares gain of the truth's view against the photo's, rendered with
//! many samples, its clamp per sample, per cluster of samples one photo pixel wide (what a
//! photo pixel clamps), and none. A gain above 1 means the model renders the truth darker.
//!
//!   cargo run --release -p fabric-fit --example lf_clamp -- PHOTO TRUTH.json [SPP]

use fabric_fit::photo::photo_scene;
use fabric_fit::Photo;
use fabric_model::{render, FabricParams, RenderSettings, Scene};
use fabric_model::{SensorClamp, Window};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let truth = FabricParams::from_json_str(&std::fs::read_to_string(&args[1]).unwrap()).unwrap();
    let spp: u32 = args.get(2).map_or(1024, |s| s.parse().unwrap());
    let scene = Scene::default_cylinder();
    let photo = Photo::load(Path::new(&args[0]), scene.image.encoding).unwrap();
    let mut s = photo_scene(&scene, photo.side);
    let level = s.image.clamp.take().unwrap();
    let ps = s.prepare().unwrap();
    let n = 32u32;
    let side = photo.side as f64;
    let target: Vec<[f32; 3]> = photo.area_resample([0.0, 0.0, side, side], n);
    let st = RenderSettings {
        window: Window {
            x0: 0.0,
            y0: 0.0,
            x1: side,
            y1: side,
        },
        width: n,
        height: n,
        spp,
        seed: 3,
        clamp: None,
    };
    let unclamped = render(&truth, &ps, &st, None).unwrap();
    let cov = unclamped.coverage;
    let mask: Vec<usize> = (0..cov.len()).filter(|&i| cov[i] >= 1.0).collect();
    let gain_of = |img: &[[f32; 3]]| -> (f64, f64) {
        let (mut mp, mut mm, mut pp) = (0.0, 0.0, 0.0);
        for &i in &mask {
            for c in 0..3 {
                let (m, p) = (img[i][c] as f64, target[i][c] as f64);
                mp += m * p;
                mm += m * m;
                pp += p * p;
            }
        }
        let g = mp / mm;
        (g, ((pp - 2.0 * g * mp + g * g * mm) / pp).sqrt())
    };
    let per_sample = render(
        &truth,
        &ps,
        &RenderSettings {
            clamp: Some(SensorClamp {
                level,
                per_sample: true,
            }),
            ..st
        },
        None,
    )
    .unwrap()
    .rgb;
    let none = unclamped.rgb;
    println!(
        "clamp per sample: gain {:.4}  relative rms {:.4}",
        gain_of(&per_sample).0,
        gain_of(&per_sample).1
    );
    println!(
        "no clamp:         gain {:.4}  relative rms {:.4}",
        gain_of(&none).0,
        gain_of(&none).1
    );
    // Photo pixels clamped on their own mean: a 32-photo-pixel-square patch per LF pixel at
    // 16 spp, clamped per pixel, averaged (a sub-sampled mirror of the photo's own making).
    let k = 32u32;
    let step = side / n as f64;
    let mut mirrored = vec![[0f32; 3]; (n * n) as usize];
    for &i in &mask {
        let (ix, iy) = ((i as u32 % n) as f64, (i as u32 / n) as f64);
        let (cx, cy) = ((ix + 0.5) * step, (iy + 0.5) * step);
        let h = k as f64 * 0.5;
        let w = Window {
            x0: (cx - h).floor(),
            y0: (cy - h).floor(),
            x1: (cx - h).floor() + k as f64,
            y1: (cy - h).floor() + k as f64,
        };
        let sub = RenderSettings {
            window: w,
            width: k,
            height: k,
            spp: 16,
            seed: 5 + i as u64,
            clamp: Some(SensorClamp {
                level,
                per_sample: false,
            }),
        };
        let img = render(&truth, &ps, &sub, None).unwrap().rgb;
        let mut m = [0f64; 3];
        for q in &img {
            for c in 0..3 {
                m[c] += q[c] as f64;
            }
        }
        mirrored[i] = m.map(|v| (v / img.len() as f64) as f32);
    }
    println!("photo pixels clamped on their mean (a 32² patch at the LF pixel's centre): gain {:.4}  relative rms {:.4}", gain_of(&mirrored).0, gain_of(&mirrored).1);
}
