//! Which of a fit's parameters its novel-view error comes from: the answer's novel-view
//! error against the truth, and again with each group of parameters (the pattern, the
//! densities, the roughnesses, ...) put back to the truth's, one group at a time
//! (docs/results.md, "Where the novel-view error comes from").
//!
//!   cargo run --release -p fabric-fit --example novel_blame -- FIT_DIR TRUTH.json [FIT_DIR TRUTH.json ...]
//!
//! Prints one line per fit: the error, then each group's error with it put right.

use fabric_fit::novel::novel_view_error;
use fabric_model::FabricParams;
use serde_json::Value;
use std::path::Path;

/// Groups of fields of a params file, by their JSON paths: per yarn system, or the fabric's.
const GROUPS: &[(&str, &[&str])] = &[
    ("pattern", &["pattern"]),
    ("density", &["warp.density", "weft.density"]),
    ("roughness", &["warp.roughness", "weft.roughness"]),
    ("specular", &["warp.specular", "weft.specular"]),
    ("diffuse", &["warp.diffuse", "weft.diffuse"]),
    (
        "relief",
        &["warp.heightfield_scale", "weft.heightfield_scale"],
    ),
    ("blend", &["diffuse_blend"]),
    ("noise", &["noise_level"]),
    ("thickness", &["optical_thickness"]),
];

fn field<'a>(v: &'a mut Value, path: &str) -> Option<&'a mut Value> {
    path.split('.').try_fold(v, |v, k| v.get_mut(k))
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.is_empty() || args.len() % 2 != 0 {
        eprintln!("usage: novel_blame FIT_DIR TRUTH.json [FIT_DIR TRUTH.json ...]");
        std::process::exit(2);
    }
    let read = |p: &Path| std::fs::read_to_string(p).expect("a readable file");
    let names: Vec<&str> = GROUPS.iter().map(|g| g.0).collect();
    println!("fit error {}", names.join(" "));
    for pair in args.chunks(2) {
        let dir = Path::new(&pair[0]);
        let answer: Value = serde_json::from_str(&read(&dir.join("params.json"))).expect("params");
        let truth_text = read(Path::new(&pair[1]));
        let truth_json: Value = serde_json::from_str(&truth_text).expect("the truth");
        let truth = FabricParams::from_json_str(&truth_text).expect("the truth");
        let nv = |v: &Value| {
            let p = FabricParams::from_json_str(&v.to_string()).expect("params");
            novel_view_error(&p, &truth, 0)
                .expect("a render")
                .relative_rms
        };
        let mut line = format!("{} {:.4}", dir.display(), nv(&answer));
        for (_, paths) in GROUPS {
            let mut v = answer.clone();
            for path in *paths {
                let mut t = truth_json.clone();
                if let (Some(dst), Some(src)) = (field(&mut v, path), field(&mut t, path)) {
                    *dst = src.clone();
                }
            }
            line += &format!(" {:.4}", nv(&v));
        }
        println!("{line}");
    }
}
