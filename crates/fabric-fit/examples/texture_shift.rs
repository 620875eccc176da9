//! How much the texture term's band energies of a render move when the camera moves
//! sideways by a fraction of a pixel (docs/results.md, "the texture term and the camera's
//! sub-pixel position"): the crop of `fit`'s default scene at 3072², rendered at each offset,
//! its green channel's energy per radial band (orientations summed) as ln(energy / energy at
//! offset 0).
//!
//!   cargo run --release -p fabric-fit --example texture_shift -- PARAMS.json [Q] [SPP]

use fabric_fit::objective::crop_window;
use fabric_fit::photo::photo_scene;
use fabric_fit::register::moved_camera;
use fabric_fit::texture::Bands;
use fabric_model::{render, FabricParams, RenderSettings, Scene};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(path) = args.first() else {
        eprintln!("usage: texture_shift PARAMS.json [Q] [SPP]");
        std::process::exit(2);
    };
    let text = std::fs::read_to_string(path).expect("the parameters");
    let mut p = FabricParams::from_json_str(&text).expect("valid parameters");
    if let Some(q) = args.get(1).and_then(|q| q.parse().ok()) {
        p.noise_level = q;
    }
    let spp = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(8);
    let nominal = photo_scene(&Scene::default_cylinder(), 3072);
    let bands = Bands::new(128);
    let radial_energies = |dx_mm: f64| -> Vec<f64> {
        let ps = moved_camera(&nominal, 0.0, dx_mm, 0.0)
            .prepare()
            .expect("the scene");
        let st = RenderSettings {
            window: crop_window(3072, 128),
            width: 128,
            height: 128,
            spp,
            seed: 7,
            clamp: None,
        };
        let img = render(&p, &ps, &st, None).expect("a render");
        let e = bands.energies(&img.rgb.iter().map(|v| v[1] as f64).collect::<Vec<_>>());
        e.chunks(6).map(|o| o.iter().sum()).collect()
    };
    let base = radial_energies(0.0);
    for dx in [0.005, 0.01, 0.02, 0.05] {
        let d: Vec<String> = radial_energies(dx)
            .iter()
            .zip(&base)
            .map(|(x, y)| format!("{:+.2}", (x / y).ln()))
            .collect();
        println!("{dx:.3} mm: {}", d.join(" "));
    }
}
