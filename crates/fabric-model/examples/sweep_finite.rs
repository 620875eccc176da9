//! The renderer and its Jacobian over the whole accepted parameter domain: parameter sets
//! from `fabric_model::domain::DomainSampler` (a quarter of each draw at either bound, noise
//! level 10 on half the trials, flat yarns with zero optical thickness on a third), each
//! rendered with values and forward-mode derivatives in f32 and in f64, under the bundled
//! cylinder and plane scenes, over the whole image and over a window on the cylinder's
//! grazing limb. Prints one JSON object: cases tried, pixels, and the counts of non-finite or
//! negative values and non-finite derivatives (all must be 0).
//!
//!     cargo run --release -p fabric-model --example sweep_finite -- [TRIALS] [SEED]

use fabric_model::domain::DomainSampler;
use fabric_model::render::render_jacobian_f64;
use fabric_model::{render_jacobian, RenderSettings, Scene, Window};

fn main() {
    let mut args = std::env::args().skip(1);
    let trials: usize = args.next().map_or(1000, |a| a.parse().expect("TRIALS"));
    let seed: u64 = args.next().map_or(2022, |a| a.parse().expect("SEED"));
    let assets = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/scenes/");
    let load = |name: &str| {
        let text = std::fs::read_to_string(format!("{assets}{name}")).expect("bundled scene");
        Scene::from_json_str(&text)
            .expect("bundled scene")
            .prepare()
            .unwrap()
    };
    let scenes = [
        ("cylinder", load("cylinder.json")),
        ("plane", load("plane.json")),
    ];
    let mut sampler = DomainSampler::new(seed);
    let (mut cases, mut pixels) = (0u64, 0u64);
    let (mut bad_value, mut bad_derivative, mut negative) = (0u64, 0u64, 0u64);
    let mut first_failure: Option<String> = None;
    for trial in 0..trials {
        let p = sampler.draw(trial);
        for (name, scene) in &scenes {
            let (w, h) = (scene.width() as f64, scene.height() as f64);
            // The whole view, and the right-hand tenth where the cylinder turns away.
            let windows = [
                Window {
                    x0: 0.0,
                    y0: 0.0,
                    x1: w,
                    y1: h,
                },
                Window {
                    x0: 0.9 * w,
                    y0: 0.3 * h,
                    x1: w,
                    y1: 0.7 * h,
                },
            ];
            for window in windows {
                let st = RenderSettings {
                    window,
                    width: 16,
                    height: 16,
                    spp: 2,
                    seed: trial as u64,
                    clamp: None,
                };
                cases += 1;
                let f32_render = render_jacobian(&p, scene, &st, None).expect("valid parameters");
                let f64_render = render_jacobian_f64(&p, scene, &st).expect("valid parameters");
                // (precision, value, all derivatives finite) for every pixel of both renders.
                let f32_pixels =
                    f32_render
                        .image
                        .rgb
                        .iter()
                        .zip(&f32_render.jacobian)
                        .map(|(v, d)| {
                            let finite = d.iter().flatten().all(|x| x.is_finite());
                            ("f32", v.map(f64::from), finite)
                        });
                let f64_pixels = f64_render
                    .iter()
                    .map(|(v, d)| ("f64", *v, d.iter().flatten().all(|x| x.is_finite())));
                for (precision, v, derivatives_finite) in f32_pixels.chain(f64_pixels) {
                    pixels += 1;
                    let mut fail = |what: &str| {
                        if first_failure.is_none() {
                            first_failure =
                                Some(format!("trial {trial}, {name}, {precision} {what}: {p:?}"));
                        }
                    };
                    if v.iter().any(|x| !x.is_finite()) {
                        bad_value += 1;
                        fail("value");
                    } else if v.iter().any(|x| *x < 0.0) {
                        negative += 1;
                        fail("negative value");
                    }
                    if !derivatives_finite {
                        bad_derivative += 1;
                        fail("derivative");
                    }
                }
            }
        }
    }
    let report = serde_json::json!({
        "trials": trials,
        "seed": seed,
        "cases": cases,
        "pixels": pixels,
        "non_finite_values": bad_value,
        "negative_values": negative,
        "non_finite_derivatives": bad_derivative,
        "first_failure": first_failure,
    });
    println!("{report}");
    if bad_value + bad_derivative + negative > 0 {
        std::process::exit(1);
    }
}
