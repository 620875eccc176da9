//! The weave repeat's comb of photos on the default cylinder scene
//! (`fabric_fit::repeat_comb`), with no fit: repeats per inch along the warp and weft
//! axes and how well the spectral peaks agree with them. Given the parameters a photo was
//! rendered from, also the comb times the draft's repeat over the true densities.
//!
//!   cargo run --release -p fabric-fit --example repeat_comb -- PHOTO [PARAMS.json] ...

use fabric_fit::photo::{luminance, photo_scene};
use fabric_fit::repeat_comb::repeat_comb;
use fabric_fit::spectrum::{measure, patch_geometry};
use fabric_fit::Photo;
use fabric_model::{FabricParams, Scene};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.is_empty() {
        eprintln!("usage: repeat_comb PHOTO [PARAMS.json] ...");
        std::process::exit(2);
    }
    let scene = Scene::default_cylinder();
    let mut i = 0;
    while i < args.len() {
        let path = &args[i];
        let params = args.get(i + 1).filter(|a| a.ends_with(".json")).map(|a| {
            let text = std::fs::read_to_string(a).expect("the parameters");
            FabricParams::from_json_str(&text).expect("valid parameters")
        });
        i += if params.is_some() { 2 } else { 1 };
        let photo = Photo::load(path.as_ref(), scene.image.encoding).expect("the photo");
        let ps = photo_scene(&scene, photo.side)
            .prepare()
            .expect("the scene");
        let comb = patch_geometry(&ps, 0.0)
            .and_then(|g| measure(&ps, &g, &|x, y| luminance(photo.bilinear(x, y)) as f64))
            .and_then(|m| repeat_comb(&m));
        let Some(c) = comb else {
            println!("{path}: no comb");
            continue;
        };
        print!(
            "{path}: {:.3} x {:.3} repeats/inch, agreement {:.3} {:.3}, {} peaks",
            c.repeats_per_inch[0], c.repeats_per_inch[1], c.agreement[0], c.agreement[1], c.peaks
        );
        if let Some(p) = params {
            let draft = p.pattern.compile().expect("a pattern").draft().to_vec();
            let d = c.densities(draft[0].len(), draft.len());
            print!(
                "; x {}x{} over the truth: {:.4} {:.4}",
                draft[0].len(),
                draft.len(),
                d[0] / p.warp.density,
                d[1] / p.weft.density
            );
        }
        println!();
    }
}
