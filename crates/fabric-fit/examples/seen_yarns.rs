//! The yarn colours the colour-order stage reads (docs/fit.md §5d, step 1) at a fit's answer,
//! and the order read from them: what to look at where an order is missed.
//!
//!   cargo run --release -p fabric-fit --example seen_yarns -- PHOTO FIT_DIR [YARNS]
//!
//! FIT_DIR is a fit's output folder (its params.json and scene.json). Prints, per yarn
//! system, YARNS yarns (default 60) from the middle of the view: the yarn's number, its
//! pixels and its colour relative to the model's local brightness; then the order read.

use fabric_fit::colour_order::read_order;
use fabric_fit::draft::DraftReader;
use fabric_fit::Photo;
use fabric_model::{FabricParams, Scene};
use std::path::PathBuf;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: seen_yarns PHOTO FIT_DIR [YARNS]");
        std::process::exit(2);
    }
    let (photo_path, dir) = (PathBuf::from(&args[0]), PathBuf::from(&args[1]));
    let count: usize = args
        .get(2)
        .map_or(60, |a| a.parse().expect("a count of yarns"));
    let read = |p: PathBuf| std::fs::read_to_string(&p).expect("a readable file");
    let scene = Scene::from_json_str(&read(dir.join("scene.json"))).expect("a scene");
    let params = FabricParams::from_json_str(&read(dir.join("params.json"))).expect("params");
    let photo = Photo::load(&photo_path, scene.image.encoding).expect("a photo");
    let ps = scene.prepare().expect("a scene that prepares");
    // The stage's own view: 160 cells of the coarser system, at most 1024 pixels.
    let reader = DraftReader::with_view(&photo, &ps, &params, 8, 0, 160, 1024)
        .expect("a view")
        .expect("fabric at the photo's centre");
    let seen = reader
        .seen_yarns([params.warp.density, params.weft.density])
        .expect("the yarns");
    for (name, yarns) in ["warp", "weft"].iter().zip(&seen) {
        println!("{name}: {} yarns seen", yarns.len());
        let from = yarns.len().saturating_sub(count) / 2;
        for y in yarns.iter().skip(from).take(count) {
            println!(
                "  {:5} {:5} px  {:.3} {:.3} {:.3}",
                y.yarn, y.pixels, y.rgb[0], y.rgb[1], y.rgb[2]
            );
        }
        println!("  order: {:?}", read_order(yarns).map(|o| o.sequence));
    }
}
