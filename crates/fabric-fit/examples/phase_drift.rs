//! The lattice's phase across the photo: the model's crop lined up with the photo's at
//! crops away from the centre, for the answer and for the answer with the truth's
//! densities. A density off by ε drifts the offset by about ε · distance.
//!
//!   cargo run --release -p fabric-fit --example phase_drift -- PHOTO FIT_DIR TRUTH.json

use fabric_fit::crop_align::crop_offset;
use fabric_fit::Photo;
use fabric_model::render::{RenderSettings, Window};
use fabric_model::{FabricParams, Scene};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let read = |p: &Path| std::fs::read_to_string(p).expect("a readable file");
    let dir = Path::new(&args[1]);
    let answer = FabricParams::from_json_str(&read(&dir.join("params.json"))).expect("params");
    let truth = FabricParams::from_json_str(&read(Path::new(&args[2]))).expect("truth");
    let mut scene = Scene::from_json_str(&read(&dir.join("scene.json"))).expect("scene");
    let photo = Photo::load(Path::new(&args[0]), scene.image.encoding).expect("photo");
    let clamp = scene.image.clamp.take();
    let ps = scene.prepare().expect("scene");
    if std::env::var("DRIFTS").is_err() {
        phase_fit_report(
            &photo,
            &Scene::from_json_str(&read(&dir.join("scene.json"))).unwrap(),
            &answer,
            &truth,
        );
        return;
    }
    let mut fixed = answer.clone();
    fixed.warp.density = truth.warp.density;
    fixed.weft.density = truth.weft.density;
    let n = 128u32;
    let c = photo.side as f64 / 2.0;
    for d in [0.0, 128.0, 256.0, 512.0, 1024.0] {
        for (dx, dy) in [(d, 0.0), (-d, 0.0), (0.0, d), (0.0, -d)] {
            if d == 0.0 && (dx, dy) != (0.0, 0.0) {
                continue;
            }
            let (x0, y0) = (
                (c + dx - n as f64 / 2.0).round(),
                (c + dy - n as f64 / 2.0).round(),
            );
            let st = RenderSettings {
                window: Window {
                    x0,
                    y0,
                    x1: x0 + n as f64,
                    y1: y0 + n as f64,
                },
                width: n,
                height: n,
                spp: 4,
                seed: 7,
                clamp: clamp.map(|level| fabric_model::SensorClamp {
                    level,
                    per_sample: false,
                }),
            };
            let target = fabric_fit::lattice_phase::photo_crop(&photo, [x0 as u32, y0 as u32], n);
            let hit = ps.hit(ps.ray(c + dx, c + dy));
            let st_mm = hit
                .map(|h| (h.s_mm, h.t_mm))
                .unwrap_or((f64::NAN, f64::NAN));
            let show = |p: &FabricParams| match crop_offset(p, &ps, &st, &target).unwrap() {
                Some(o) => format!(
                    "{:+.2} {:+.2} ({:.2})",
                    o.offset[0], o.offset[1], o.correlation
                ),
                None => "none".into(),
            };
            println!(
                "at {dx:+5.0} {dy:+5.0} s {:+7.2} t {:+7.2} mm  answer {}  truth densities {}",
                st_mm.0,
                st_mm.1,
                show(&answer),
                show(&fixed)
            );
        }
    }
}

/// The phase fit's answer against the truth (printed by `main` after the drifts).
pub fn phase_fit_report(photo: &Photo, scene: &Scene, answer: &FabricParams, truth: &FabricParams) {
    let mut s = scene.clone();
    let clamp = s.image.clamp.take();
    let passes: usize = std::env::var("PASSES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let mut answer = answer.clone();
    let mut total = [0.0f64; 2];
    for _ in 1..passes {
        let f = fabric_fit::lattice_phase::phase_fit(photo, &s, clamp, &answer, 1.0, 0).unwrap();
        let Some(f) = f else { break };
        answer.warp.density = f.densities[0];
        answer.weft.density = f.densities[1];
        s = fabric_fit::register::moved_camera(&s, f.distance_change_mm, f.sideways_change_mm, 0.0);
        total[0] += f.distance_change_mm;
        total[1] += f.sideways_change_mm;
        println!(
            "pass: camera {:+.3} {:+.3} so far {:+.3} {:+.3}, warp {:+.3} % weft {:+.3} %",
            f.distance_change_mm,
            f.sideways_change_mm,
            total[0],
            total[1],
            (f.densities[0] / truth.warp.density - 1.0) * 100.0,
            (f.densities[1] / truth.weft.density - 1.0) * 100.0
        );
    }
    let answer = &answer;
    let t = std::time::Instant::now();
    let fit = fabric_fit::lattice_phase::phase_fit(photo, &s, clamp, answer, 1.0, 0).unwrap();
    let rel = |a: f64, b: f64| (a / b - 1.0) * 100.0;
    println!(
        "before: warp {:+.3} % weft {:+.3} %",
        rel(answer.warp.density, truth.warp.density),
        rel(answer.weft.density, truth.weft.density)
    );
    match fit {
        Some(f) => println!(
            "phase fit ({:.2} s): warp {:+.3} % weft {:+.3} %, camera {:+.3} mm (se {:.3}) sideways {:+.3} mm, {} rounds, {} crops, rms {:.3} yarns",
            t.elapsed().as_secs_f64(),
            rel(f.densities[0], truth.warp.density),
            rel(f.densities[1], truth.weft.density),
            f.distance_change_mm,
            f.distance_se_mm,
            f.sideways_change_mm,
            f.rounds,
            f.crops,
            f.rms_yarns
        ),
        None => println!("phase fit: none"),
    }
}
