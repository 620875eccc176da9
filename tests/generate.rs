//! `fabricfit generate` from the command line: a small run, resume, merge and bad arguments.

use std::path::Path;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fabricfit"))
        .args(args)
        .output()
        .expect("binary runs")
}

const SMALL: [&str; 10] = [
    "--photo-size",
    "256",
    "--whole-size",
    "16",
    "--whole-spp",
    "1",
    "--crop-size",
    "16",
    "--crop-spp",
    "1",
];

fn generate(dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["generate", dir.to_str().unwrap()];
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(extra);
    run(&args)
}

fn manifest_lines(dir: &Path) -> usize {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "jsonl"))
        .map(|p| std::fs::read_to_string(p).unwrap().lines().count())
        .sum()
}

#[test]
fn generates_resumes_and_merges() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("ds");
    let o = generate(&d, &["--count", "5", "--seed", "4", "--limit", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(
        msg.contains("2 new samples") && msg.contains("3 left"),
        "{msg}"
    );
    assert_eq!(manifest_lines(&d), 2);
    let o = generate(&d, &["--count", "5", "--seed", "4", "--quiet"]);
    assert!(o.status.success());
    assert!(o.stderr.is_empty(), "quiet prints nothing");
    assert_eq!(manifest_lines(&d), 5);
    // Sharded into a second folder, then merged: the same records.
    let e = tmp.path().join("sharded");
    for s in ["0/2", "1/2"] {
        let o = generate(&e, &["--count", "5", "--seed", "4", "--shard", s, "-q"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let o = run(&["generate", e.to_str().unwrap(), "--merge"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sorted = |p: &Path| {
        let mut v: Vec<String> = std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        v.sort();
        v
    };
    assert_eq!(
        sorted(&d.join("manifest.jsonl")),
        sorted(&e.join("manifest.jsonl"))
    );
}

fn assert_fails(args: &[&str], needle: &str) {
    let o = run(args);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{args:?} succeeded");
    assert_eq!(e.trim_end().lines().count(), 1, "{args:?}: {e}");
    assert!(e.contains(needle), "{args:?}: {e} lacks {needle}");
}

#[test]
fn bad_arguments_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("ds");
    let ds = d.to_str().unwrap();
    assert_fails(&["generate", ds, "--count", "0"], "--count");
    assert!(!d.exists(), "nothing created for a bad count");
    for bad in ["3/2", "1", "x/4", "0/0"] {
        assert_fails(&["generate", ds, "--count", "3", "--shard", bad], "shard");
    }
    assert_fails(
        &["generate", ds, "--count", "3", "--pattern", "tartan"],
        "tartan",
    );
    let o = generate(&d, &["--count", "1", "--seed", "1", "-q"]);
    assert!(o.status.success());
    let mut args = vec!["generate", ds, "--count", "1", "--seed", "2"];
    args.extend_from_slice(&SMALL);
    assert_fails(&args, "seed 1");
    let file = tmp.path().join("file");
    std::fs::write(&file, b"x").unwrap();
    let under = file.join("ds");
    assert_fails(
        &["generate", under.to_str().unwrap(), "--count", "1"],
        "cannot create",
    );
    assert_fails(
        &["generate", file.to_str().unwrap(), "--count", "1"],
        "not a folder",
    );
    let bad_sampler = tmp.path().join("s.json");
    std::fs::write(&bad_sampler, r#"{"density": {"uniform": [0, 10]}}"#).unwrap();
    assert_fails(
        &[
            "generate",
            ds,
            "--count",
            "1",
            "--seed",
            "1",
            "--sampler",
            bad_sampler.to_str().unwrap(),
        ],
        "density",
    );
    assert_fails(
        &["generate", ds, "--count", "1", "--whole-size", "0"],
        "whole",
    );
}

#[test]
fn default_count_and_kept_count_are_announced() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("ds");
    let o = generate(&d, &["--limit", "2"]);
    assert!(o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("20000 samples, the size of the default training set"),
        "{e}"
    );
    let spec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("dataset.json")).unwrap()).unwrap();
    assert_eq!(spec["count"], 20000);
    assert_eq!(manifest_lines(&d), 2);
    let o = generate(&d, &["--count", "3", "--limit", "1"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("already holds 20000 samples; --count 3 does not shrink it"),
        "{e}"
    );
    assert_eq!(manifest_lines(&d), 3);
    // An impossible count is a usage error, and nothing is written.
    let big = tmp.path().join("big");
    let o = generate(&big, &["--count", "1000000000000", "--limit", "1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!big.exists());
}
