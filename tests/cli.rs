//! End-to-end tests of the `fabricfit` binary: outputs, the BRDF tool, and bad input.

mod common;

use common::{listing, repo, run, stderr};
use std::path::Path;

/// `fabricfit render PARAMS -o OUT EXTRA... -q`, which must succeed.
fn render_ok(params: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec![
        "render",
        params.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "-q",
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

const TWILL: &str = r#"{"schema_version": 1, "pattern": "twill",
 "warp": {"density": 120.0, "roughness": 0.25, "diffuse": [0.6, 0.2, 0.1], "specular": [0.8, 0.5, 0.4], "heightfield_scale": 1.0},
 "weft": {"density": 90.0,  "roughness": 0.5,  "diffuse": [0.1, 0.1, 0.5], "specular": [0.3, 0.3, 0.7], "heightfield_scale": 0.7},
 "diffuse_blend": 0.5, "noise_level": 0, "optical_thickness": 2.0}"#;

#[test]
fn renders_every_bundled_example_to_png() {
    let dir = tempfile::tempdir().unwrap();
    for name in [
        "plain",
        "twill",
        "twill-90",
        "satin",
        "satin-90",
        "gingham",
        "loose-plain",
    ] {
        let out = dir.path().join(format!("{name}.png"));
        let ex = repo(&format!("assets/examples/{name}.json"));
        render_ok(&ex, &out, &["--size", "96x64"]);
        let img = image::open(&out).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (96, 64));
        // Fabric in the middle, background at the left and right borders.
        let centre = img.get_pixel(48, 32).0;
        assert!(
            centre.iter().map(|&c| c as u32).sum::<u32>() > 30,
            "{name}: centre {centre:?}"
        );
        assert_eq!(img.get_pixel(0, 32).0, [0, 0, 0]);
        assert_eq!(img.get_pixel(95, 32).0, [0, 0, 0]);
    }
    assert_eq!(listing(dir.path()).len(), 7);
}

#[test]
fn renders_linear_exr_and_sixteen_bit_png() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("p.json");
    std::fs::write(&params, TWILL).unwrap();
    let exr = dir.path().join("out.exr");
    render_ok(&params, &exr, &["--size", "32x32", "--spp", "2"]);
    let bytes = std::fs::read(&exr).unwrap();
    assert_eq!(&bytes[..4], &[0x76, 0x2f, 0x31, 0x01], "OpenEXR magic");
    // Read it back: linear RGB, alpha = coverage (0 at the silhouette's outside, 1 inside).
    use exr::prelude::*;
    let img = read_first_rgba_layer_from_file(
        &exr,
        |res, _| vec![[0f32; 4]; res.width() * res.height()],
        |px: &mut Vec<[f32; 4]>, pos, (r, g, b, a): (f32, f32, f32, f32)| {
            px[pos.y() * 32 + pos.x()] = [r, g, b, a]
        },
    )
    .unwrap();
    let px = &img.layer_data.channel_data.pixels;
    assert_eq!(px.len(), 32 * 32);
    assert_eq!(px[16 * 32], [0.0, 0.0, 0.0, 0.0]);
    let centre = px[16 * 32 + 16];
    assert_eq!(centre[3], 1.0);
    assert!(
        centre[..3].iter().all(|&v| v > 0.0 && v <= 1.0),
        "{centre:?}"
    );
    let png16 = dir.path().join("out16.png");
    render_ok(&params, &png16, &["--size", "32x32", "--bit-depth", "16"]);
    assert_eq!(
        image::open(&png16).unwrap().color(),
        image::ColorType::Rgb16
    );
    // The plane scene renders too, and the same seed gives the same bytes.
    let a = dir.path().join("a.png");
    let b = dir.path().join("b.png");
    let plane = repo("assets/scenes/plane.json");
    for out in [&a, &b] {
        let plane = plane.to_str().unwrap();
        render_ok(
            &params,
            out,
            &["--scene", plane, "--size", "40x40", "--seed", "3"],
        );
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

fn brdf(params: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec!["brdf", params.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn brdf_matches_the_equations() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("p.json");
    std::fs::write(&params, TWILL).unwrap();
    // Warp yarn: α = 0.25, k_d = (0.6, 0.2, 0.1), k_s = (0.8, 0.5, 0.4), w = 0.5, Tρ = 2.
    let v = brdf(
        &params,
        &[
            "--yarn",
            "warp",
            "--normal",
            "0,0,1",
            "--tangent",
            "0,1,0",
            "--wi",
            "0,0.6,0.8",
            "--wo",
            "0.6,0,0.8",
        ],
    );
    // Independent evaluation of Eqs. 1–4 in f64.
    let (a, tau, w) = (0.25f64, 2.0f64, 0.5f64);
    let wi = [0.0, 0.6, 0.8];
    let wo = [0.6, 0.0, 0.8];
    let hs = [0.3, 0.3, 0.8f64];
    let hl = (hs[0] * hs[0] + hs[1] * hs[1] + hs[2] * hs[2]).sqrt();
    let ht = hs[1] / hl; // h · t, t = y
    let q = 1.0 - ht * ht + ht * ht / (a * a);
    let d = 1.0 / (std::f64::consts::PI * a * q * q);
    let sigma = |wt: f64| (1.0 - wt * wt + a * a * wt * wt).sqrt();
    let lam = sigma(wi[1]) / wi[2] + sigma(wo[1]) / wo[2];
    let g = (1.0 - (-tau * lam).exp()) / lam;
    let spec = d * g / (4.0 * wi[2] * wo[2]);
    // Normal-mapped diffuse with ω_n = ω_m: w·⟨ωi·ωn⟩/⟨ωi·ωm⟩ + (1 − w) = 1.
    let diff = (w * 1.0 + (1.0 - w)) / std::f64::consts::PI;
    let ks = [0.8, 0.5, 0.4];
    let kd = [0.6, 0.2, 0.1];
    for c in 0..3 {
        let s = v["specular"][c].as_f64().unwrap();
        let df = v["diffuse"][c].as_f64().unwrap();
        let t = v["total"][c].as_f64().unwrap();
        assert!(
            (s - ks[c] * spec).abs() < 1e-12 * spec.max(1.0),
            "{s} vs {}",
            ks[c] * spec
        );
        assert!((df - kd[c] * diff).abs() < 1e-12);
        assert!((t - s - df).abs() < 1e-12);
    }
    // Unnormalised input gives the same answer; the weft's parameters differ.
    let v2 = brdf(
        &params,
        &[
            "--yarn",
            "warp",
            "--normal",
            "0,0,2",
            "--tangent",
            "0,3,0",
            "--wi",
            "0,6,8",
            "--wo",
            "3,0,4",
        ],
    );
    for key in ["specular", "diffuse", "total"] {
        for c in 0..3 {
            let (x, y) = (v[key][c].as_f64().unwrap(), v2[key][c].as_f64().unwrap());
            assert!((x - y).abs() < 1e-14, "{key}: {x} vs {y}");
        }
    }
    let vw = brdf(
        &params,
        &[
            "--yarn",
            "weft",
            "--normal",
            "0,0,1",
            "--tangent",
            "0,1,0",
            "--wi",
            "0,0.6,0.8",
            "--wo",
            "0.6,0,0.8",
        ],
    );
    assert_ne!(v, vw);
    // Below the macro surface: zero.
    let z = brdf(
        &params,
        &[
            "--yarn",
            "warp",
            "--normal",
            "0,0,1",
            "--tangent",
            "0,1,0",
            "--wi",
            "0,0.6,-0.8",
            "--wo",
            "0,0,1",
        ],
    );
    assert_eq!(z["total"], serde_json::json!([0.0, 0.0, 0.0]));
    // A tilted macro normal: directions below it give zero even if above z = 0.
    let t = brdf(
        &params,
        &[
            "--yarn",
            "warp",
            "--normal",
            "1,0,0",
            "--tangent",
            "0,1,0",
            "--wi",
            "-0.1,0,1",
            "--wo",
            "1,0,0.2",
            "--macro-normal",
            "1,0,0",
        ],
    );
    assert_eq!(t["total"], serde_json::json!([0.0, 0.0, 0.0]));
}

/// A failing command: non-zero exit, one line on stderr containing `needle`, nothing written.
fn assert_fails(args: &[&str], needle: &str, dir: &Path) {
    let before = listing(dir);
    let o = run(args);
    let e = stderr(&o);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert_eq!(
        e.trim_end().lines().count(),
        1,
        "{args:?}: not one line: {e}"
    );
    assert!(
        e.to_lowercase().contains(&needle.to_lowercase()),
        "{args:?}: {e} lacks {needle}"
    );
    assert_eq!(listing(dir), before, "{args:?} left files behind");
}

#[test]
fn bad_input_gives_one_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let write = |name: &str, text: &str| {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let good = write("good.json", TWILL);
    let out = d.join("out.png");
    let out_s = out.to_str().unwrap();
    let with = |field: &str, value: &str| TWILL.replacen(field, value, 1);

    // (what to replace in the good file, with what, what the error must mention)
    let edits = [
        (
            "\"noise_level\"",
            "\"noise_levle\": 1, \"noise_level\"",
            "unknown field",
        ),
        ("\"roughness\": 0.25", "\"roughness\": 0", "warp.roughness"),
        ("\"roughness\": 0.25", "\"roughness\": NaN", "roughness"),
        ("[0.6, 0.2, 0.1]", "[0.6, -0.2, 0.1]", "warp.diffuse[1]"),
        ("\"noise_level\": 0", "\"noise_level\": 11", "noise_level"),
        ("\"twill\"", "\"herringbone\"", "herringbone"),
        ("\"twill\"", "{\"draft\": []}", "empty"),
        ("\"twill\"", "{\"draft\": [[1,0],[0]]}", "ragged"),
        (
            "\"twill\"",
            "{\"draft\": [[1,0],[1,1]]}",
            "never interlaces",
        ),
        (
            "\"schema_version\": 1",
            "\"schema_version\": 7",
            "schema_version",
        ),
    ];
    let mut cases: Vec<(String, &str)> = vec![
        (
            d.join("missing.json").to_str().unwrap().to_string(),
            "cannot read",
        ),
        (write("trunc.json", &TWILL[..80]), "EOF"),
        (write("notjson.json", "this is not json"), "expected"),
    ];
    for (n, (find, replace, needle)) in edits.iter().enumerate() {
        cases.push((write(&format!("bad{n}.json"), &with(find, replace)), needle));
    }
    for (params, needle) in &cases {
        assert_fails(
            &["render", params, "-o", out_s, "--size", "16x16", "-q"],
            needle,
            d,
        );
    }
    // Output problems are caught before rendering.
    let bad_ext = d.join("out.tiff");
    assert_fails(
        &["render", &good, "-o", bad_ext.to_str().unwrap(), "-q"],
        "unsupported output",
        d,
    );
    let no_dir = d.join("nope/out.png");
    assert_fails(
        &["render", &good, "-o", no_dir.to_str().unwrap(), "-q"],
        "does not exist",
        d,
    );
    let file_as_dir = format!("{good}/out.png");
    assert_fails(
        &["render", &good, "-o", &file_as_dir, "-q"],
        "does not exist",
        d,
    );
    // Bad scenes and flags.
    let scene = write("scene.json", "{\"camera\": {}}");
    assert_fails(
        &["render", &good, "--scene", &scene, "-o", out_s],
        "camera",
        d,
    );
    assert_fails(&["render", &good, "--size", "0x10", "-o", out_s], "size", d);
    assert_fails(&["render", &good, "--spp", "0", "-o", out_s], "--spp", d);
    assert_fails(
        &[
            "brdf",
            &good,
            "--yarn",
            "warp",
            "--normal",
            "0,0",
            "--tangent",
            "0,1,0",
            "--wi",
            "0,0,1",
            "--wo",
            "0,0,1",
        ],
        "X,Y,Z",
        d,
    );
    assert_fails(
        &[
            "brdf",
            &good,
            "--yarn",
            "warp",
            "--normal",
            "0,0,0",
            "--tangent",
            "0,1,0",
            "--wi",
            "0,0,1",
            "--wo",
            "0,0,1",
        ],
        "zero length",
        d,
    );
    assert!(!out.exists());
}

#[test]
fn existing_output_survives_a_failed_render() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("keep.png");
    std::fs::write(&out, b"old").unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{").unwrap();
    let o = run(&["render", bad.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert_eq!(std::fs::read(&out).unwrap(), b"old");
}

#[test]
fn brdf_hard_cases_are_finite_and_scale_free() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("p.json");
    std::fs::write(
        &params,
        TWILL.replace("\"optical_thickness\": 2.0", "\"optical_thickness\": 0"),
    )
    .unwrap();
    // Both directions 1e-170 above the horizon with Tρ = 0: no specular (it was 1.3e169).
    let v = brdf(
        &params,
        &[
            "--yarn",
            "warp",
            "--normal",
            "0,0,1",
            "--tangent",
            "1,0,0",
            "--wi",
            "1,0,1e-170",
            "--wo",
            "-1,0,1e-170",
        ],
    );
    assert_eq!(v["specular"], serde_json::json!([0.0, 0.0, 0.0]));
    for x in v["total"].as_array().unwrap() {
        assert!(x.as_f64().unwrap().is_finite());
    }
    // A direction is normalised by scaling, whatever its length.
    std::fs::write(&params, TWILL).unwrap();
    let with_tangent = |t: &str| {
        brdf(
            &params,
            &[
                "--yarn",
                "warp",
                "--normal",
                "0,0,1",
                "--tangent",
                t,
                "--wi",
                "0.3,0.1,1",
                "--wo",
                "-0.2,0.3,1",
            ],
        )
    };
    let reference = with_tangent("1,0,0");
    for t in ["1e-13,0,0", "1e-11,0,0", "1e-300,0,0", "1e300,0,0"] {
        assert_eq!(with_tangent(t), reference, "tangent {t}");
    }
}

#[test]
fn errors_speak_json_and_flags_not_rust() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = repo("assets/scenes/cylinder.json");
    let twill = repo("assets/examples/twill.json");
    let out = d.join("out.png");
    let out_s = out.to_str().unwrap();
    assert_fails(
        &["render", scene.to_str().unwrap(), "-o", out_s],
        "this is a scene file, not a parameter file",
        d,
    );
    let args = ["render", twill.to_str().unwrap(), "--scene"];
    let mut swapped = args.to_vec();
    swapped.extend([twill.to_str().unwrap(), "-o", out_s]);
    assert_fails(&swapped, "this is a parameter file, not a scene file", d);
    let sampler = d.join("sampler.json");
    std::fs::write(&sampler, r#"{"density": {"uniform": [1]}}"#).unwrap();
    let ds = d.join("ds");
    let o = run(&[
        "generate",
        ds.to_str().unwrap(),
        "--count",
        "1",
        "--sampler",
        sampler.to_str().unwrap(),
    ]);
    let e = stderr(&o);
    assert!(e.contains("a list of two numbers"), "{e}");
    let o = run(&[
        "generate",
        ds.to_str().unwrap(),
        "--count",
        "1",
        "--photo-size",
        "5",
    ]);
    let e = stderr(&o);
    assert!(e.contains("--photo-size: 5"), "{e}");
    for e in [e] {
        for rust in ["struct", "variant", "Dist::", "views."] {
            assert!(!e.contains(rust), "{e}");
        }
    }
}

#[test]
fn first_commands_work_as_typed() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("params.json");
    std::fs::write(&params, TWILL).unwrap();
    // `render params.json` writes params.png beside it and says so.
    let o = run(&["render", params.to_str().unwrap(), "--size", "24x24"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let png = dir.path().join("params.png");
    assert!(png.exists());
    assert!(stderr(&o).contains(png.to_str().unwrap()), "{}", stderr(&o));
    // Bare `fabricfit`: clap's help, several lines, usage exit code.
    let o = run(&[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).lines().count() > 5 && stderr(&o).contains("Commands:"));
    // `generate --help` shows every view default and names the paper.
    let o = run(&["generate", "--help"]);
    let help = String::from_utf8_lossy(&o.stdout);
    for d in [
        "[default: 3072]",
        "[default: 128]",
        "[default: 16]",
        "[default: 4]",
        "[default: 20000",
    ] {
        assert!(help.contains(d), "{d} missing from {help}");
    }
    assert!(help.contains("Jin et al.") && help.contains("SIGGRAPH Asia 2022"));
}

#[test]
fn usage_errors_exit_2_and_runtime_errors_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("p.json");
    std::fs::write(&params, TWILL).unwrap();
    let p = params.to_str().unwrap();
    let out = dir.path().join("o.png");
    let o = out.to_str().unwrap();
    for args in [
        vec!["render", p, "--spp", "0", "-o", o],
        vec!["render", p, "--size", "0x0", "-o", o],
        vec!["render", p, "--frobnicate"],
        vec!["generate", o, "--count", "0"],
    ] {
        assert_eq!(run(&args).status.code(), Some(2), "{args:?}");
    }
    let dot_png = dir.path().join(".png");
    for args in [
        vec!["render", "missing.json", "-o", o],
        vec!["render", p, "-o", dot_png.to_str().unwrap()],
    ] {
        let r = run(&args);
        assert_eq!(r.status.code(), Some(1), "{args:?}");
        if args[3].ends_with(".png") && args[3] != o {
            assert!(
                stderr(&r).contains("no name before its extension"),
                "{}",
                stderr(&r)
            );
        }
    }
}

#[test]
fn exr_output_is_byte_identical_for_the_same_render() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("p.json");
    std::fs::write(&params, TWILL).unwrap();
    let a = dir.path().join("a.exr");
    let b = dir.path().join("b.exr");
    render_ok(&params, &a, &["--size", "64x200"]);
    render_ok(&params, &b, &["--size", "64x200"]);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn train_refuses_bad_input_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("w.safetensors");
    let out_s = out.to_str().unwrap();
    // A folder that is not a dataset, and a dataset with no finished sample.
    let not_ds = d.join("notes");
    std::fs::create_dir(&not_ds).unwrap();
    assert_fails(
        &["train", not_ds.to_str().unwrap(), "-o", out_s, "-q"],
        "is not a dataset",
        d,
    );
    let empty = d.join("empty");
    let o = run(&[
        "generate",
        empty.to_str().unwrap(),
        "--count",
        "4",
        "--limit",
        "0",
        "-q",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_fails(
        &["train", empty.to_str().unwrap(), "-o", out_s, "-q"],
        "no finished samples",
        d,
    );
    // Weights that are missing, corrupt, or truncated.
    let junk = d.join("junk.safetensors");
    std::fs::write(&junk, b"not weights").unwrap();
    std::fs::write(d.join("junk.json"), b"{}").unwrap();
    for (w, needle) in [
        (d.join("none.safetensors"), "no such weights file"),
        (junk, "corrupt or truncated"),
    ] {
        assert_fails(
            &[
                "train",
                "--evaluate",
                empty.to_str().unwrap(),
                "--weights",
                w.to_str().unwrap(),
            ],
            needle,
            d,
        );
    }
}
