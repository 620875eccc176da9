//! The yarn lattice and the weave family each photo's spectrum reads, with no fit
//! (docs/fit.md, "The yarn lattice of a flat photo"): one JSON line per photo.
//!
//!   cargo run --release -p fabric-fit --example weave_family -- PHOTO...

use fabric_fit::weave_family::read_weave_family;
use fabric_fit::yarn_lattice::{lattice_of, welch_of};
use fabric_fit::Photo;
use fabric_model::scene::Encoding;
use std::path::Path;

fn main() {
    for arg in std::env::args().skip(1) {
        let photo = match Photo::load(Path::new(&arg), Encoding::Srgb) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("{arg}: {e}");
                continue;
            }
        };
        let Some(spectrum) = welch_of(&photo) else {
            eprintln!("{arg}: under 64 pixels");
            continue;
        };
        let lattice = lattice_of(&spectrum);
        let reading = read_weave_family(&spectrum.0, spectrum.1, &lattice);
        let line = serde_json::json!({
            "photo": arg,
            "lattice": lattice,
            "lattice_found": lattice.found(),
            "weave": reading,
            "weave_read": reading.as_ref().is_some_and(|r| r.is_read()),
        });
        println!("{line}");
    }
}
