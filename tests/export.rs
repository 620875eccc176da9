//! End-to-end tests of `fabricfit export` and `fabricfit compare`.

mod common;

use common::{listing, repo, run, stderr};
use std::path::Path;

fn export(params: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "export",
        params.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "-q",
    ];
    args.extend_from_slice(extra);
    run(&args)
}

/// Every file the export promises, and nothing else.
fn files_under(root: &Path, dir: &Path, out: &mut Vec<String>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            files_under(root, &p, out);
        } else {
            out.push(
                p.strip_prefix(root)
                    .unwrap()
                    .to_string_lossy()
                    .replace('\\', "/"),
            );
        }
    }
}

#[test]
fn exports_every_file_and_replaces_only_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("twill.export");
    let ex = repo("assets/examples/twill.json");
    let o = export(
        &ex,
        &out,
        &["--texels-per-cell", "8", "--drape-size", "60x40"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let mut files = Vec::new();
    files_under(&out, &out, &mut files);
    files.sort();
    let mut expect: Vec<String> = fabric_export_files();
    expect.sort();
    assert_eq!(files, expect);
    let xml = std::fs::read_to_string(out.join("mitsuba/scene.xml")).unwrap();
    assert!(xml.contains("<bsdf type=\"fabricfit\">") && xml.contains("surface.ply"));
    // The glb is a glTF 2.0 binary.
    let glb = std::fs::read(out.join("fabric.glb")).unwrap();
    assert_eq!(&glb[..4], b"glTF");
    assert_eq!(
        u32::from_le_bytes(glb[8..12].try_into().unwrap()) as usize,
        glb.len()
    );

    // Again: the earlier export is replaced; nothing temporary is left beside it.
    let o = export(
        &ex,
        &out,
        &["--texels-per-cell", "4", "--drape-size", "60x40"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(listing(dir.path()), vec!["twill.export".to_string()]);

    // A file of the user's inside it: refused, and the file is kept.
    std::fs::write(out.join("mitsuba/notes.txt"), "mine").unwrap();
    let o = export(&ex, &out, &[]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(e.contains("did not write"), "{e}");
    assert!(out.join("mitsuba/notes.txt").exists());
}

/// The files the export promises (what lets a later export replace it).
fn fabric_export_files() -> Vec<String> {
    fabric_export::FILES.iter().map(|s| s.to_string()).collect()
}

#[test]
fn bad_input_is_refused_in_one_line_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let ex = repo("assets/examples/plain.json");
    let bad_params = dir.path().join("bad.json");
    std::fs::write(&bad_params, r#"{"schema_version": 1, "pattern": "plain"}"#).unwrap();
    let scene_as_params = repo("assets/scenes/plane.json");
    let huge = dir.path().join("huge.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&ex).unwrap()).unwrap();
    v["warp"]["density"] = 400.0.into();
    std::fs::write(&huge, v.to_string()).unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![dir.path().join("missing.json").display().to_string()],
            "missing.json",
        ),
        (vec![bad_params.display().to_string()], "bad.json"),
        (vec![scene_as_params.display().to_string()], "scene"),
        (
            vec![
                huge.display().to_string(),
                "--drape-size".into(),
                "4000x300".into(),
            ],
            "yarn cells",
        ),
        (
            vec![
                ex.display().to_string(),
                "--texels-per-cell".into(),
                "0".into(),
            ],
            "texels-per-cell",
        ),
        (
            vec![
                ex.display().to_string(),
                "--scene".into(),
                ex.display().to_string(),
            ],
            "parameter file",
        ),
    ];
    for (args, word) in cases {
        let out = dir.path().join("out.export");
        let mut a: Vec<&str> = vec!["export"];
        a.extend(args.iter().map(|s| s.as_str()));
        a.extend(["-o", out.to_str().unwrap(), "-q"]);
        let o = run(&a);
        assert!(!o.status.success(), "{a:?} succeeded");
        let e = stderr(&o);
        assert!(
            e.trim().lines().count() <= 2 && e.contains(word),
            "{a:?}: {e}"
        );
        assert!(!out.exists(), "{a:?} left {}", out.display());
        assert!(
            listing(dir.path())
                .iter()
                .all(|n| !n.starts_with(".fabricfit")),
            "{a:?} left a temporary folder"
        );
    }
}

#[test]
fn compare_scores_two_renders() {
    let dir = tempfile::tempdir().unwrap();
    let ex = repo("assets/examples/satin.json");
    let other = repo("assets/examples/plain.json");
    let (a, b, c) = (
        dir.path().join("a.exr"),
        dir.path().join("b.exr"),
        dir.path().join("c.exr"),
    );
    for (params, out, seed) in [(&ex, &a, "1"), (&ex, &b, "2"), (&other, &c, "1")] {
        let o = run(&[
            "render",
            params.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--size",
            "128x128",
            "--spp",
            "4",
            "--seed",
            seed,
            "-q",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let score = |x: &Path, y: &Path| {
        let o = run(&["compare", x.to_str().unwrap(), y.to_str().unwrap()]);
        assert!(o.status.success(), "{}", stderr(&o));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["relative_rms"].as_f64().unwrap()
    };
    // Two sample patterns of one fabric: close, not equal; another fabric: far.
    let same = score(&a, &b);
    let different = score(&c, &b);
    assert!(same > 0.0 && same < 0.15, "{same}");
    assert!(different > 2.0 * same, "{different} vs {same}");
    let o = run(&["compare", a.to_str().unwrap(), a.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["relative_rms"].as_f64().unwrap(), 0.0);
    let o = run(&["compare", a.to_str().unwrap(), ex.to_str().unwrap()]);
    assert!(!o.status.success());
    assert_eq!(stderr(&o).trim().lines().count(), 1);
}
