//! End-to-end tests of `fabricfit fit`: the README's round trip on the bundled sample, bad
//! input, photos that are not fabrics, and an interrupted fit.

mod common;

use common::{bin, listing, repo, run, stderr};
use std::path::Path;

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Every number in a JSON value is finite (serde_json writes non-finite floats as null).
fn no_nulls_in_params(v: &serde_json::Value) {
    match v {
        serde_json::Value::Null => panic!("a parameter is not finite"),
        serde_json::Value::Array(a) => a.iter().for_each(no_nulls_in_params),
        serde_json::Value::Object(o) => o.values().for_each(no_nulls_in_params),
        _ => {}
    }
}

/// The README's first command: fit the bundled sample (rendered by `fabricfit render` from
/// assets/samples/twill.truth.json) and recover its parameters within stated tolerances.
#[test]
fn round_trip_on_the_bundled_sample() {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    let out = results.join("twill.fit");
    let truth_path = repo("assets/samples/twill.truth.json");
    let o = run(&[
        "fit",
        repo("assets/samples/twill.jpg").to_str().unwrap(),
        "--truth",
        truth_path.to_str().unwrap(),
        "-o",
        results.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // The recovered parameters are printed beside the true ones.
    let e = stderr(&o);
    assert!(
        e.contains("fitted") && e.contains("true") && e.contains("warp.density"),
        "{e}"
    );
    for f in [
        "params.json",
        "scene.json",
        "render.png",
        "compare.png",
        "lattice.png",
        "report.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["pattern"], "twill");
    let fitted = read_json(&out.join("params.json"));
    no_nulls_in_params(&fitted);
    let truth = read_json(&truth_path);
    assert_eq!(fitted["pattern"], truth["pattern"]);
    for y in ["warp", "weft"] {
        let (f, t) = (
            fitted[y]["density"].as_f64().unwrap(),
            truth[y]["density"].as_f64().unwrap(),
        );
        assert!((f / t - 1.0).abs() < 0.01, "{y} density {f} vs {t}");
        for c in 0..3 {
            let (f, t) = (
                fitted[y]["diffuse"][c].as_f64().unwrap(),
                truth[y]["diffuse"][c].as_f64().unwrap(),
            );
            // Measured within 0.021 (docs/results.md, "the search, 2026-12-16").
            assert!((f - t).abs() < 0.06, "{y} diffuse[{c}] {f} vs {t}");
        }
    }
    let q =
        (fitted["noise_level"].as_i64().unwrap() - truth["noise_level"].as_i64().unwrap()).abs();
    assert!(q <= 1, "noise level off by {q}");
    // Measured 0.93 since Q is chosen at the start and the gain freed only in the polish
    // (0.66 before; docs/results.md, "the search, 2026-12-16").
    assert!(report["quality"]["ssim_whole"].as_f64().unwrap() > 0.85);
    // The truth check, end to end: the loss at the truth, the novel view, a verdict.
    let check = &report["truth"];
    assert!(check["loss"].as_f64().unwrap() > 0.0);
    let novel = check["novel_view"]["relative_rms"].as_f64().unwrap();
    // Measured 12 %: the warp's maximum inclination (35°) is outside what the fit varies.
    assert!(novel.is_finite() && novel > 0.0 && novel < 0.2, "{novel}");
    assert!(["agree", "search", "objective"].contains(&check["verdict"].as_str().unwrap()));
    assert_eq!(check["pattern_right"], true);
    assert!(report["quality"]["spectrum_correlation"].as_f64().unwrap() > 0.9);
    assert!(report["registration"]["found"].as_bool().unwrap());
    // Every coordinate (20 parameters and the gain) is either in the final uncertainty or
    // held, with its reason.
    let unc = report["uncertainty"]["params"].as_array().unwrap().len();
    let held = report["held"].as_array().unwrap().len();
    assert_eq!(unc + held, 21, "{unc} with an uncertainty, {held} held");
    // The fitted files reproduce the render.
    let again = dir.path().join("again.png");
    let o = run(&[
        "render",
        out.join("params.json").to_str().unwrap(),
        "--scene",
        out.join("scene.json").to_str().unwrap(),
        "--size",
        "64x64",
        "-o",
        again.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A failing fit: non-zero exit, one line naming the problem, nothing written.
fn assert_fit_fails(extra: &[&str], photo: &Path, needle: &str, dir: &Path) {
    let before = listing(dir);
    let out = dir.join("out");
    let mut args = vec![
        "fit",
        photo.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "-q",
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
    assert_eq!(
        e.trim_end().lines().count(),
        1,
        "{args:?}: not one line: {e}"
    );
    assert!(
        e.to_lowercase().contains(&needle.to_lowercase()),
        "{args:?}: {e} lacks {needle}"
    );
    for rust in ["Os {", "Error {", "panicked", "kind:"] {
        assert!(!e.contains(rust), "{e}");
    }
    assert_eq!(listing(dir), before, "{args:?} left files behind");
}

#[test]
fn bad_input_gives_one_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let grey = d.join("grey.png");
    image::RgbImage::from_pixel(300, 300, image::Rgb([128, 128, 128]))
        .save(&grey)
        .unwrap();
    assert_fit_fails(&[], &d.join("missing.jpg"), "no such file", d);
    let text = d.join("notes.png");
    std::fs::write(&text, "not an image").unwrap();
    assert_fit_fails(&[], &text, "photo", d);
    let small = d.join("small.png");
    image::RgbImage::new(120, 90).save(&small).unwrap();
    assert_fit_fails(&[], &small, "at least 256", d);
    let folder = d.join("folder.png");
    std::fs::create_dir(&folder).unwrap();
    assert_fit_fails(&[], &folder, "folder", d);
    std::fs::remove_dir(&folder).unwrap();
    let missing_w = d.join("none.safetensors");
    assert_fit_fails(
        &["--weights", missing_w.to_str().unwrap()],
        &grey,
        "weights",
        d,
    );
    let scene = d.join("scene.json");
    std::fs::write(&scene, "{\"camera\": 3}").unwrap();
    assert_fit_fails(
        &["--scene", scene.to_str().unwrap()],
        &grey,
        "scene.json",
        d,
    );
    std::fs::remove_file(&scene).unwrap();
    let o = run(&["fit"]);
    assert_eq!(o.status.code(), Some(2), "no photo is a usage error");
}

/// Photos that are not fabrics end in a fit whose report says it is poor (or a clear error),
/// with finite, valid parameters: never a crash or a NaN.
#[test]
fn photos_that_are_not_fabrics_are_flagged() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut seed = 12345u64;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 24) as u8
    };
    let noise = image::RgbImage::from_fn(384, 384, |_, _| image::Rgb([rnd(), rnd(), rnd()]));
    let cases = [
        (
            "grey",
            image::RgbImage::from_pixel(384, 384, image::Rgb([120, 120, 120])),
        ),
        (
            "black",
            image::RgbImage::from_pixel(384, 384, image::Rgb([0, 0, 0])),
        ),
        (
            "white",
            image::RgbImage::from_pixel(384, 384, image::Rgb([255, 255, 255])),
        ),
        ("noise", noise),
    ];
    for (name, img) in cases {
        let photo = d.join(format!("{name}.png"));
        img.save(&photo).unwrap();
        let out = d.join(format!("{name}.fit"));
        let o = run(&[
            "fit",
            photo.to_str().unwrap(),
            "--budget",
            "fast",
            "-o",
            d.to_str().unwrap(),
            "--json",
        ]);
        let e = stderr(&o);
        assert!(!e.contains("panicked"), "{name}: {e}");
        if !o.status.success() {
            assert_eq!(e.trim_end().lines().count(), 1, "{name}: {e}");
            assert!(!out.exists());
            continue;
        }
        let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert!(
            report["quality"]["poor"].as_bool().unwrap(),
            "{name}: not flagged poor"
        );
        assert!(e.contains("poor fit"), "{name}: no warning: {e}");
        let params = read_json(&out.join("params.json"));
        no_nulls_in_params(&params);
        // Valid: the renderer accepts it.
        let o = run(&[
            "render",
            out.join("params.json").to_str().unwrap(),
            "--size",
            "16x16",
            "-o",
            d.join("r.png").to_str().unwrap(),
            "-q",
        ]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
    }
}

/// Killing a fit at any moment, the writing included, leaves either no results or whole
/// ones (an earlier fit's or the new), and the next fit removes the dead run's temporary
/// folder. The kills are spread over the time an uninterrupted fit takes, so that the last
/// ones land while it writes.
#[test]
fn an_interrupted_fit_leaves_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let photo = d.join("grey.png");
    image::RgbImage::from_pixel(512, 512, image::Rgb([90, 100, 110]))
        .save(&photo)
        .unwrap();
    let results = d.join("out");
    let out = results.join("grey.fit");
    let args = [
        "fit",
        photo.to_str().unwrap(),
        "-o",
        results.to_str().unwrap(),
        "-q",
        "--budget",
        "fast",
        "--no-net",
    ];
    let t = std::time::Instant::now();
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let full = t.elapsed().as_secs_f64();
    let whole = |p: &Path| {
        let files = listing(p);
        files.len() == 6
            && files
                .iter()
                .all(|f| p.join(f).metadata().unwrap().len() > 0)
    };
    assert!(whole(&out));
    let mut killed = 0;
    for fraction in [0.3, 0.7, 0.85, 0.92, 0.96, 0.98, 0.995] {
        let mut child = bin().args(args).spawn().unwrap();
        std::thread::sleep(std::time::Duration::from_secs_f64(full * fraction));
        killed += child.try_wait().unwrap().is_none() as usize;
        let _ = child.kill();
        let _ = child.wait();
        // The earlier results, or the new ones: never a half-written folder.
        assert!(
            whole(&out),
            "after a kill at {fraction}: {:?}",
            listing(&out)
        );
    }
    assert!(killed >= 3, "only {killed} runs were interrupted");
    // The dead runs' temporary folders are removed by a later fit once they are stale; a
    // fresh one (of a run that may still be starting) is kept.
    let left = |d: &Path| -> Vec<String> {
        listing(d)
            .into_iter()
            .filter(|n| n.starts_with(".fabricfit-tmp"))
            .collect()
    };
    for name in left(&results) {
        let p = results.join(&name);
        let old = std::time::SystemTime::now() - std::time::Duration::from_secs(60);
        std::fs::File::options()
            .write(true)
            .open(&p)
            .and_then(|f| f.set_modified(old))
            .ok();
    }
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(left(&results).is_empty(), "{:?}", left(&results));
}

/// `-o DIR` never loses what the user keeps there: a results folder holding other files is
/// refused before any work, and DIR itself is never removed.
#[test]
fn foreign_files_in_the_output_are_kept() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let photo = d.join("grey.png");
    image::RgbImage::from_pixel(300, 300, image::Rgb([90, 100, 110]))
        .save(&photo)
        .unwrap();
    let mine = d.join("out").join("grey.fit");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "mine").unwrap();
    let o = run(&[
        "fit",
        photo.to_str().unwrap(),
        "-o",
        d.join("out").to_str().unwrap(),
        "-q",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(
        e.contains("did not write") && e.trim_end().lines().count() == 1,
        "{e}"
    );
    assert_eq!(
        std::fs::read_to_string(mine.join("notes.txt")).unwrap(),
        "mine"
    );
    assert_eq!(listing(&mine), vec!["notes.txt".to_string()]);
}

/// `--hold NAME=VALUE` keeps a known parameter exactly, and `--rotation` replaces the
/// spectrum's rotation estimate; both are stated in the report.
#[test]
fn known_parameters_and_rotation_are_held() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("twill.fit");
    let o = run(&[
        "fit",
        repo("assets/samples/twill.jpg").to_str().unwrap(),
        "-o",
        dir.path().to_str().unwrap(),
        "--budget",
        "fast",
        "--hold",
        "warp.density=70",
        "--hold",
        "weft.roughness=0.5",
        "--rotation",
        "0",
        "--json",
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let fitted = read_json(&out.join("params.json"));
    assert_eq!(fitted["warp"]["density"].as_f64(), Some(70.0));
    assert_eq!(fitted["weft"]["roughness"].as_f64(), Some(0.5));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let held = report["held"].as_array().unwrap();
    for name in ["warp.density", "weft.roughness"] {
        assert!(
            held.iter()
                .any(|h| h["name"] == name && h["reason"] == "given"),
            "{held:?}"
        );
    }
    assert_eq!(report["rotation"]["given"], true);
    assert_eq!(report["rotation"]["estimated_deg"].as_f64(), Some(0.0));

    // A name that is not a parameter, or a value out of its range: a usage error naming it,
    // before any work.
    for (arg, needle) in [
        ("warp.densty=70", "no parameter"),
        ("warp.density=5000", "warp.density must be"),
        ("warp.density", "NAME=VALUE"),
    ] {
        let bad = dir.path().join("bad");
        let o = run(&[
            "fit",
            repo("assets/samples/twill.jpg").to_str().unwrap(),
            "-o",
            bad.to_str().unwrap(),
            "--hold",
            arg,
        ]);
        assert_eq!(o.status.code(), Some(2), "{arg}");
        assert!(stderr(&o).contains(needle), "{arg}: {}", stderr(&o));
        assert!(!bad.exists());
    }
    let o = run(&[
        "fit",
        repo("assets/samples/twill.jpg").to_str().unwrap(),
        "--rotation",
        "400",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("±180"), "{}", stderr(&o));
}

/// `--flat`: a photo of a flat sample fitted without a scene file, its scale reported.
#[test]
fn a_flat_photo_is_fitted_without_a_scene_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The scene --flat builds for a 512² photo 2 cm above the fabric (26 mm lens): 4 pixels
    // per yarn.
    let fov = 2.0
        * (43.266_615_305_567_875 / 2f64.sqrt() / 52.0)
            .atan()
            .to_degrees();
    let scene = format!(
        r#"{{"camera": {{"position": [0, 0, 0.02], "target": [0, 0, 0], "up": [0, 1, 0],
        "fov_y_deg": {fov}, "width": 512, "height": 512}},
        "light": {{"flash_offset": [0.01, 0, 0], "intensity": 0.00051020408}},
        "surface": {{"type": "plane", "center": [0, 0, 0], "normal": [0, 0, 1],
        "warp_direction": [0, 1, 0], "sample_size_mm": [200, 200]}}}}"#
    );
    std::fs::write(d.join("flat.json"), scene).unwrap();
    let photo = d.join("flat.png");
    let ex = repo("assets/examples/plain.json");
    let o = run(&[
        "render",
        ex.to_str().unwrap(),
        "--scene",
        d.join("flat.json").to_str().unwrap(),
        "--spp",
        "4",
        "-o",
        photo.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = d.join("fits");
    let o = run(&[
        "fit",
        photo.to_str().unwrap(),
        "--flat",
        "--distance",
        "2cm",
        "--budget",
        "fast",
        "-o",
        out.to_str().unwrap(),
        "--json",
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = read_json(&out.join("flat.fit/report.json"));
    let c = &report["capture"]["flat"];
    assert_eq!(c["distance_from"], "given");
    assert!((c["distance_m"].as_f64().unwrap() - 0.02).abs() < 1e-12);
    assert_eq!(c["focal_from"], "default");
    assert_eq!(c["scale_dependent"][0], "warp.density");
    // The yarn lattice and the weave family are read from the photo's spectrum, and only
    // that family's built-ins start the fit.
    assert_eq!(c["lattice_found"], true, "{c}");
    assert_eq!(
        (&c["weave"]["family"], &c["weave_read"]),
        (&"plain".into(), &true.into()),
        "{c}"
    );
    assert_eq!(report["pattern"], "plain");
    // The densities are measured at the given scale.
    let fitted = read_json(&out.join("flat.fit/params.json"));
    let truth = read_json(&ex);
    for y in ["warp", "weft"] {
        let (a, b) = (
            fitted[y]["density"].as_f64().unwrap(),
            truth[y]["density"].as_f64().unwrap(),
        );
        assert!((a / b - 1.0).abs() < 0.03, "{y}: {a} vs {b}");
    }
    // Flags that need --flat, and lengths without a unit, are refused in one line.
    for args in [
        vec!["fit", photo.to_str().unwrap(), "--distance", "5cm"],
        vec!["fit", photo.to_str().unwrap(), "--flat", "--distance", "5"],
        vec![
            "fit",
            photo.to_str().unwrap(),
            "--flat",
            "--mm-per-pixel",
            "-1",
        ],
    ] {
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(!stderr(&o).trim().is_empty());
    }
}

/// Photos fitted side by side (`--jobs 2`) get the answers they get one at a time: each fit
/// is deterministic whatever its share of the threads.
#[test]
fn fits_side_by_side_match_fits_one_at_a_time() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut photos = Vec::new();
    for name in ["plain", "satin"] {
        let photo = d.join(format!("{name}.png"));
        let o = run(&[
            "render",
            repo(&format!("assets/examples/{name}.json"))
                .to_str()
                .unwrap(),
            "--size",
            "512x512",
            "--spp",
            "2",
            "-o",
            photo.to_str().unwrap(),
            "-q",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        photos.push(photo.to_str().unwrap().to_string());
    }
    let fit = |jobs: &str| {
        let out = d.join(format!("jobs-{jobs}"));
        let mut args = vec![
            "fit",
            "--budget",
            "fast",
            "--jobs",
            jobs,
            "-o",
            out.to_str().unwrap(),
            "-q",
        ];
        args.extend(photos.iter().map(String::as_str));
        let o = run(&args);
        assert!(o.status.success(), "--jobs {jobs}: {}", stderr(&o));
        ["plain", "satin"]
            .map(|n| std::fs::read_to_string(out.join(format!("{n}.fit/params.json"))).unwrap())
    };
    assert_eq!(fit("1"), fit("2"));
}
