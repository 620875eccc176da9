//! The colour-order stage (docs/fit.md §5d) on a fit's answer: what it reads and the losses.
//!
//!   cargo run --release -p fabric-fit --example colour_order -- PHOTO FIT_DIR [TRUTH.json]
//!
//! FIT_DIR is a fit's output folder (its params.json and scene.json, the gain in the scene's
//! exposure). With TRUTH, the truth's own colour order is also tried at the answer's
//! geometry, albedos solved: what the stage could reach with a perfect reading.

use fabric_fit::colour_order::{fit_colour_orders, solve_order_albedos};
use fabric_fit::fit::default_layout;
use fabric_fit::objective::{LossSettings, Objective};
use fabric_fit::optimise::Refined;
use fabric_fit::Photo;
use fabric_model::{FabricParams, Scene};
use std::path::PathBuf;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (photo_path, dir) = (PathBuf::from(&args[0]), PathBuf::from(&args[1]));
    let read = |p: PathBuf| std::fs::read_to_string(&p).expect("file");
    let scene = Scene::from_json_str(&read(dir.join("scene.json"))).expect("scene");
    let params = FabricParams::from_json_str(&read(dir.join("params.json"))).expect("params");
    let photo = Photo::load(&photo_path, scene.image.encoding).expect("photo");
    let ps = scene.prepare().unwrap();
    let objective = Objective::new(&photo, &ps, LossSettings::default(), &params, 0).unwrap();
    let layout = default_layout(true);
    let terms = objective
        .evaluate(&layout, &params, 1.0, false)
        .unwrap()
        .terms;
    println!("answer: {terms:?}");
    let chosen = Refined {
        params: params.clone(),
        gain: 1.0,
        terms,
        iterations: 0,
        evaluations: 0,
        warnings: Vec::new(),
    };
    let (better, report) = fit_colour_orders(&photo, &ps, &objective, &layout, &chosen, 0).unwrap();
    println!("{}", serde_json::to_string_pretty(&report).unwrap());
    if let Some(b) = better {
        println!("entered: {}", b.params.to_json_pretty());
    }
    if let Some(t) = args.get(2) {
        let truth = FabricParams::from_json_str(&read(PathBuf::from(t))).expect("truth");
        let mut at = params.clone();
        at.warp.colours = truth.warp.colours.clone();
        at.warp.colour_order = truth.warp.colour_order.clone();
        at.weft.colours = truth.weft.colours.clone();
        at.weft.colour_order = truth.weft.colour_order.clone();
        let before = objective.evaluate(&layout, &at, 1.0, false).unwrap().terms;
        let solved = solve_order_albedos(&objective, &at, 1.0).unwrap();
        let after = objective
            .evaluate(&layout, &solved, 1.0, false)
            .unwrap()
            .terms;
        println!(
            "the truth's order at the answer: as given {before:?}\n  albedos solved {after:?}"
        );
        let mut cur = solved;
        for round in 0..3 {
            let r = fabric_fit::optimise::refine(
                &objective,
                &layout,
                &cur,
                1.0,
                fabric_fit::optimise::Method::GaussNewton,
                10,
                None,
            )
            .unwrap();
            println!("  round {round}: refined {:?} gain {}", r.terms, r.gain);
            cur = solve_order_albedos(&objective, &r.params, r.gain).unwrap();
            let t = objective
                .evaluate(&layout, &cur, r.gain, false)
                .unwrap()
                .terms;
            println!("  round {round}: solved again {t:?}");
        }
        let tt = objective
            .evaluate(&layout, &truth, 1.0, false)
            .unwrap()
            .terms;
        println!("the truth itself (gain 1): {tt:?}");
    }
}
