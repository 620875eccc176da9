//! "Model only what the photo can tell": on a fabric built so that the weft is nearly hidden
//! (a 7/1 warp-faced satin: the weft is on top in one cell of eight), the Laplace
//! approximation flags the weft's parameters and keeps the warp's density and colours.

use fabric_fit::fit::default_layout;
use fabric_fit::objective::{LossSettings, Objective};
use fabric_fit::uncertainty::{laplace, to_hold};
use fabric_fit::Photo;
use fabric_model::params::PatternSpec;
use fabric_model::{render, FabricParams, RenderSettings, Scene};

#[test]
fn a_hidden_weft_is_held_and_the_warp_is_not() {
    let draft: Vec<Vec<u8>> = (0..8)
        .map(|k| (0..8).map(|j| u8::from((j * 3) % 8 != k)).collect())
        .collect();
    let mut p = FabricParams::example_twill();
    p.pattern = PatternSpec::Draft(draft);
    p.warp.density = 110.0;
    p.weft.density = 90.0;
    let mut scene = Scene::default_cylinder();
    scene.camera.width = 768;
    scene.camera.height = 768;
    let ps = scene.prepare().unwrap();
    let img = render(&p, &ps, &RenderSettings::full(&ps, 4, 3), None).unwrap();
    let photo = Photo::from_linear(768, img.rgb);
    let settings = LossSettings {
        lf_size: 48,
        lf_spp: 8,
        crop_size: 128,
        crop_spp: 2,
        ..LossSettings::default()
    };
    let obj = Objective::new(&photo, &ps, settings, &p, 1).unwrap();
    let layout = default_layout(true);
    let ev = obj.evaluate_exact(&layout, &p, 1.0).unwrap();
    let v = p.continuous();
    let mut values: Vec<f64> = layout.free.iter().map(|&i| v[i]).collect();
    values.push(1.0);
    // At the truth the residual is only sampling noise; Laplace needs a residual scale, so
    // use a realistic one (1 % of the photo level per residual).
    let residuals: Vec<f64> = ev.residuals.iter().map(|_| 0.01).collect();
    let u = laplace(
        &layout,
        &values,
        &residuals,
        ev.jacobian.as_deref().unwrap(),
    );
    let held: Vec<String> = to_hold(&u)
        .into_iter()
        .map(|h| layout.names()[h.0].to_string())
        .collect();
    eprintln!("held: {held:?}");
    for p in &u.params {
        eprintln!("{}: ±{:.4} of {:.3}", p.name, p.std_error, p.span);
    }
    let weft_held = held.iter().filter(|n| n.starts_with("weft.")).count();
    assert!(
        weft_held >= 3,
        "the hidden weft's parameters were not held: {held:?}"
    );
    for keep in [
        "warp.density",
        "warp.diffuse[0]",
        "warp.diffuse[1]",
        "warp.diffuse[2]",
    ] {
        assert!(!held.iter().any(|h| h == keep), "{keep} held: {held:?}");
    }
}
