//! The loss at the truth and at a fit's answer under the true camera and under a moved one
//! (the fit's registration): which part of an `objective` verdict the camera explains.
//!
//!   cargo run --release -p fabric-fit --example truth_camera -- PHOTO TRUTH.json ANSWER.json [DZ_MM DX_MM ROLL_DEG]

use fabric_fit::objective::{LossSettings, Objective};
use fabric_fit::optimise::refine_gain;
use fabric_fit::photo::photo_scene;
use fabric_fit::register::moved_camera;
use fabric_fit::Photo;
use fabric_model::{FabricParams, Scene};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        eprintln!("usage: truth_camera PHOTO TRUTH.json ANSWER.json [DZ_MM DX_MM ROLL_DEG]");
        std::process::exit(2);
    }
    let read = |p: &str| {
        FabricParams::from_json_str(&std::fs::read_to_string(p).expect("a parameter file"))
            .expect("valid parameters")
    };
    let (truth, answer) = (read(&args[1]), read(&args[2]));
    let moved: Vec<f64> = args[3..]
        .iter()
        .map(|a| a.parse().expect("a number"))
        .collect();
    let scene = Scene::default_cylinder();
    let photo = Photo::load(Path::new(&args[0]), scene.image.encoding).expect("the photo");
    let nominal = photo_scene(&scene, photo.side);
    let mut cameras = vec![("true camera", nominal.clone())];
    if moved.len() == 3 {
        cameras.push((
            "moved camera",
            moved_camera(&nominal, moved[0], moved[1], moved[2]),
        ));
    }
    for (name, s) in cameras {
        let ps = s.prepare().expect("the scene");
        // CROP_SPP, LF_SPP and SEED (environment) vary the views' samples and the render seed.
        let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse().ok());
        let mut settings = LossSettings::default();
        if let Some(spp) = env("CROP_SPP") {
            settings.crop_spp = spp;
        }
        if let Some(spp) = env("LF_SPP") {
            settings.lf_spp = spp;
        }
        let seed: u64 = std::env::var("SEED")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        let mut objective = Objective::new(&photo, &ps, settings, &truth, seed).unwrap();
        for aligned in [false, true] {
            let label = if aligned {
                "crop lined up"
            } else {
                "as registered"
            };
            if aligned {
                let gain = refine_gain(&objective, &answer, true)
                    .expect("an evaluation")
                    .gain;
                let o = objective.align_crop(&answer, gain).expect("a render");
                println!("{name}: the crop lined up at the answer: {o:?}");
            }
            for (what, p) in [("truth", &truth), ("answer", &answer)] {
                let at = refine_gain(&objective, p, true).expect("an evaluation");
                let t = at.terms;
                println!(
                    "{name:<13} {label:<14} {what:<7} total {:.5}  low frequency {:.5}  texture {:.5}  gain {:.4}",
                    t.total, t.low_frequency, t.texture, at.gain
                );
            }
        }
    }
}
