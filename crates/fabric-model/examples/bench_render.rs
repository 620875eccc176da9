//! Speed versus error of the renderer: value-only and value+Jacobian renders at 128² and
//! 512² with 1, 4 and 16 spp, each timed (median of several runs) and compared with a
//! 256-spp reference. Prints a Markdown table; `scripts/bench-render.sh` writes it to
//! docs/results.md.
//!
//!     cargo run --release -p fabric-model --example bench_render [-- PARAMS.json]

use fabric_model::{render, render_jacobian, FabricParams, Image, RenderSettings, Scene};
use std::time::Instant;

fn median_ms(mut f: impl FnMut(), runs: usize) -> f64 {
    f(); // warm-up
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    t[runs / 2]
}

/// RMSE over fabric pixels, relative to the reference's mean (linear values).
fn relative_rmse(img: &Image, reference: &Image) -> f64 {
    let (mut se, mut sum, mut n) = (0.0, 0.0, 0usize);
    for (a, b) in img.rgb.iter().zip(&reference.rgb) {
        for c in 0..3 {
            se += (a[c] as f64 - b[c] as f64).powi(2);
            sum += b[c] as f64;
            n += 1;
        }
    }
    (se / n as f64).sqrt() / (sum / n as f64)
}

fn main() {
    let params = match std::env::args().nth(1) {
        Some(p) => FabricParams::from_json_str(&std::fs::read_to_string(p).unwrap()).unwrap(),
        None => FabricParams::example_twill(),
    };
    let scene = Scene::default_cylinder().prepare().unwrap();
    let threads = rayon::current_num_threads();
    println!(
        "| resolution | spp | value (ms) | value + Jacobian (ms) | relative RMSE vs 256 spp |"
    );
    println!("|---|---|---|---|---|");
    for res in [128u32, 512] {
        let settings = |spp| RenderSettings {
            width: res,
            height: res,
            ..RenderSettings::full(&scene, spp, 1)
        };
        let reference = render(
            &params,
            &scene,
            &RenderSettings {
                seed: 99,
                ..settings(256)
            },
            None,
        )
        .unwrap();
        for spp in [1u32, 4, 16] {
            let st = settings(spp);
            let runs = if res == 512 && spp == 16 { 3 } else { 7 };
            let tv = median_ms(|| drop(render(&params, &scene, &st, None).unwrap()), runs);
            let tj = median_ms(
                || drop(render_jacobian(&params, &scene, &st, None).unwrap()),
                runs.min(5),
            );
            let err = relative_rmse(&render(&params, &scene, &st, None).unwrap(), &reference);
            println!("| {res}² | {spp} | {tv:.1} | {tj:.1} | {:.3} |", err);
        }
    }
    println!();
    println!(
        "{threads} rayon threads; parameters: {}",
        if std::env::args().nth(1).is_some() {
            "given file"
        } else {
            "the issue's twill example (Q = 0)"
        }
    );
}
