//! The loss at a fit's answer and at the truth under render seeds other than the fit's own:
//! which part of an `objective` verdict is the fit's choice among its many candidates on one
//! seed's sampling noise (docs/results.md, "The verdict under other seeds"). The fit's
//! registered scene (its `scene.json`, the answer's gain folded into the exposure), the crop
//! lined up at the answer as the fit lines it up, each point's gain refined alone.
//!
//!   cargo run --release -p fabric-fit --example seed_check -- PHOTO FIT_DIR TRUTH.json [SEED...]

use fabric_fit::objective::{LossSettings, Objective};
use fabric_fit::optimise::refine_gain;
use fabric_fit::photo::photo_scene;
use fabric_fit::Photo;
use fabric_model::{FabricParams, Scene};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        eprintln!("usage: seed_check PHOTO FIT_DIR TRUTH.json [SEED...]");
        std::process::exit(2);
    }
    let read = |p: &Path| std::fs::read_to_string(p).expect("a readable file");
    let dir = Path::new(&args[1]);
    let answer = FabricParams::from_json_str(&read(&dir.join("params.json"))).expect("params");
    let truth = FabricParams::from_json_str(&read(Path::new(&args[2]))).expect("the truth");
    let scene = Scene::from_json_str(&read(&dir.join("scene.json"))).expect("a scene");
    let photo = Photo::load(Path::new(&args[0]), scene.image.encoding).expect("the photo");
    let ps = photo_scene(&scene, photo.side)
        .prepare()
        .expect("the scene");
    let seeds: Vec<u64> = if args.len() > 3 {
        args[3..]
            .iter()
            .map(|s| s.parse().expect("a seed"))
            .collect()
    } else {
        vec![0, 1, 2, 3]
    };
    for seed in seeds {
        let mut objective =
            Objective::new(&photo, &ps, LossSettings::default(), &answer, seed).expect("a loss");
        objective.align_crop(&answer, 1.0).expect("a render");
        let at = |p: &FabricParams| refine_gain(&objective, p, true).expect("an evaluation");
        let (a, t) = (at(&answer), at(&truth));
        println!(
            "seed {seed}: answer {:.6} (texture {:.6})  truth {:.6} (texture {:.6})  answer / truth {:.3}",
            a.terms.total,
            a.terms.texture,
            t.terms.total,
            t.terms.texture,
            a.terms.total / t.terms.total
        );
    }
}
