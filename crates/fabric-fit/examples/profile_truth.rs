//! 1-D loss profiles through the truth of synthetic photos (`fabric_fit::profile`): for each
//! photo, where each free parameter's profile has its minimum, against the Laplace standard
//! error there. Used by scripts/eval-objective.sh.
//!
//!   cargo run --release -p fabric-fit --example profile_truth -- PHOTO TRUTH.json [PHOTO TRUTH.json ...]
//!       [--lf-size N] [--lf-spp N] [--crop-size N] [--crop-spp N] [--json]

use fabric_fit::fit::default_layout;
use fabric_fit::objective::{LossSettings, Objective};
use fabric_fit::optimise::{refine, refine_gain, Method};
use fabric_fit::photo::photo_scene;
use fabric_fit::profile::profiles;
use fabric_fit::register::register;
use fabric_fit::Photo;
use fabric_model::{FabricParams, Scene};
use std::path::PathBuf;

fn main() {
    let mut args = std::env::args().skip(1);
    let mut settings = LossSettings::default();
    let mut pairs: Vec<(PathBuf, PathBuf)> = Vec::new();
    let mut json = false;
    // --refine N: also refine N Gauss–Newton iterations from the truth and print where the
    // loss goes (a search that leaves the truth's basin shows here).
    let mut refine_iters = 0u64;
    let mut pending: Option<PathBuf> = None;
    while let Some(a) = args.next() {
        let mut num = || {
            args.next()
                .and_then(|v| v.parse::<u32>().ok())
                .expect("a number")
        };
        match a.as_str() {
            "--lf-size" => settings.lf_size = num(),
            "--lf-spp" => settings.lf_spp = num(),
            "--crop-size" => settings.crop_size = num(),
            "--crop-spp" => settings.crop_spp = num(),
            "--json" => json = true,
            "--refine" => refine_iters = num() as u64,
            _ => match pending.take() {
                None => pending = Some(a.into()),
                Some(p) => pairs.push((p, a.into())),
            },
        }
    }
    let scene = Scene::default_cylinder();
    let mut centred = (0, 0);
    for (photo_path, truth_path) in pairs {
        let photo = Photo::load(&photo_path, scene.image.encoding).expect("photo");
        let text = std::fs::read_to_string(&truth_path).expect("truth file");
        let truth = FabricParams::from_json_str(&text).expect("truth");
        let nominal = photo_scene(&scene, photo.side);
        let (registered, _) = register(&photo, &nominal);
        let ps = registered.prepare().unwrap();
        let objective = Objective::new(&photo, &ps, settings, &truth, 0).unwrap();
        let layout = default_layout(true);
        let at = refine_gain(&objective, &truth, true).expect("gain at the truth");
        if refine_iters > 0 {
            let cb = |n: usize, l: f64| eprintln!("  evaluation {n}: best loss {l:.5}");
            let r = refine(
                &objective,
                &layout,
                &truth,
                at.gain,
                Method::GaussNewton,
                refine_iters,
                Some(&cb),
            )
            .unwrap();
            println!(
                "  refined from the truth: loss {:.5} → {:.5} in {} iterations, gain {:.4}; {:?}",
                at.terms.total, r.terms.total, r.iterations, r.gain, r.warnings
            );
            continue;
        }
        let prof = profiles(&objective, &layout, &truth, at.gain, 4, 0.02).unwrap();
        if json {
            let line = serde_json::json!({
                "photo": photo_path, "loss": at.terms.total, "gain": at.gain, "profiles": prof
            });
            println!("{line}");
        } else {
            println!(
                "{} (loss at the truth {:.5}, gain {:.4})",
                photo_path.display(),
                at.terms.total,
                at.gain
            );
            for p in &prof {
                println!(
                    "  {:<24} offset {:+.4}  σ {:.4}  step {:.4}  {}",
                    p.name,
                    p.offset,
                    p.std_error,
                    p.step,
                    if p.centred(2.0) { "ok" } else { "OFF" }
                );
            }
        }
        for p in &prof {
            centred.0 += p.centred(2.0) as usize;
            centred.1 += 1;
        }
    }
    eprintln!(
        "profiles centred (within 2σ or one step): {} of {}",
        centred.0, centred.1
    );
}
