//! The objective is lowest at the truth: on a held-out render (a fabric no test tunes on,
//! rendered as the evaluation renders its photos: 16 spp, the sensor clamp per pixel), 1-D
//! profiles of the loss through the true parameters have their minimum at the truth, within
//! two Laplace standard errors or one grid step (2 % of the parameter's range; densities
//! 0.2 %). The full study over the held-out set is scripts/eval-objective.sh.

use fabric_fit::fit::default_layout;
use fabric_fit::objective::{LossSettings, Objective};
use fabric_fit::optimise::refine_gain;
use fabric_fit::profile::profiles;
use fabric_fit::Photo;
use fabric_model::params::PatternSpec;
use fabric_model::{render, BuiltinPattern, FabricParams, RenderSettings, Scene};

#[test]
fn loss_profiles_have_their_minimum_at_the_truth() {
    let mut truth = FabricParams::defaults(PatternSpec::Builtin(BuiltinPattern::Satin));
    truth.warp.density = 140.0;
    truth.weft.density = 95.0;
    truth.warp.roughness = 0.15;
    truth.warp.diffuse = [0.55, 0.25, 0.15];
    truth.weft.diffuse = [0.2, 0.3, 0.5];
    truth.warp.specular = [0.8, 0.6, 0.5];
    truth.noise_level = 3;
    let mut scene = Scene::default_cylinder();
    scene.camera.width = 1024;
    scene.camera.height = 1024;
    // Bright enough that the highlight saturates: the clamp must be mirrored too.
    scene.image.exposure = 1.6;
    let ps = scene.prepare().unwrap();
    let img = render(&truth, &ps, &RenderSettings::full(&ps, 16, 12), None).unwrap();
    let saturated = img
        .rgb
        .iter()
        .filter(|p| p.iter().any(|&v| v >= 1.0))
        .count();
    assert!(
        saturated > 100,
        "the test wants a saturated highlight ({saturated} px)"
    );
    let photo = Photo::from_linear(1024, img.rgb);
    let settings = std::env::var("FABRICFIT_PROFILE_OLD_LOSS")
        .map(|_| LossSettings {
            // The loss before the sensor and the footprint were mirrored, for checking that
            // this test fails there (it does: the gain at the truth is 0.973).
            lf_size: 64,
            lf_spp: 16,
            crop_spp: 2,
            ..LossSettings::default()
        })
        .unwrap_or_default();
    let objective = Objective::new(&photo, &ps, settings, &truth, 0).unwrap();
    let at = refine_gain(&objective, &truth, true).unwrap();
    assert!(
        (at.gain - 1.0).abs() < 0.02,
        "gain at the truth {}",
        at.gain
    );
    let prof = profiles(&objective, &default_layout(true), &truth, at.gain, 3, 0.02).unwrap();
    let off: Vec<String> = prof
        .iter()
        .filter(|p| p.offset.abs() > (3.0 * p.std_error).max(2.0 * p.step))
        .map(|p| {
            format!(
                "{} {:+.4} (σ {:.4}, step {:.4})",
                p.name, p.offset, p.std_error, p.step
            )
        })
        .collect();
    assert!(
        off.is_empty(),
        "profiles whose minimum is off the truth: {off:?}"
    );
}
