//! The weave draft read from a photo at given parameters (`fabric_fit::draft`), on the
//! default cylinder scene at the photo's resolution: a check of the reader on synthetic
//! photos, where the parameters are the truth (or a fit's params.json).
//!
//!   cargo run --release -p fabric-fit --example read_draft -- PHOTO PARAMS.json [MAX]

use fabric_fit::draft::read_draft;
use fabric_fit::photo::photo_scene;
use fabric_fit::Photo;
use fabric_model::{FabricParams, Scene};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: read_draft PHOTO PARAMS.json [MAX]");
        std::process::exit(2);
    }
    let scene = Scene::default_cylinder();
    let photo = Photo::load(args[0].as_ref(), scene.image.encoding).expect("the photo");
    let text = std::fs::read_to_string(&args[1]).expect("the parameters");
    let params = FabricParams::from_json_str(&text).expect("valid parameters");
    let max = args.get(2).and_then(|m| m.parse().ok()).unwrap_or(8);
    let ps = photo_scene(&scene, photo.side)
        .prepare()
        .expect("the scene");
    let t = std::time::Instant::now();
    let r = read_draft(&photo, &ps, &params, max, 1).expect("the reading");
    let truth = params
        .pattern
        .compile()
        .expect("a pattern")
        .draft()
        .to_vec();
    let _ = std::io::Write::flush(&mut std::io::stdout());
    match r {
        Some(r) => println!(
            "{}x{} read, {} crossings, decisiveness {:.3}, agreement {:.3}, scale {:.4} {:.4}, phase {:.3} {:.3}, same as the parameters' draft up to a shift: {}, {:.2} s\nread  {:?}\ngiven {:?}",
            r.draft[0].len(),
            r.draft.len(),
            r.crossings,
            r.decisiveness,
            r.agreement,
            r.density_scale[0],
            r.density_scale[1],
            r.phase[0],
            r.phase[1],
            fabric_model::pattern::same_up_to_shift(&r.draft, &truth),
            t.elapsed().as_secs_f64(),
            r.draft,
            truth
        ),
        None => println!("no reading"),
    }
}
