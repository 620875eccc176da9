//! `fabricfit compare`: two linear renders of one view, scored as the evaluation scores the
//! novel view (crates/fabric-fit/src/novel.rs), e.g. Mitsuba's render of an export against
//! fabricfit's own.

use crate::cli::CompareArgs;
use crate::io;
use anyhow::{bail, Result};
use fabric_fit::novel::image_difference;

pub fn run(args: &CompareArgs) -> Result<()> {
    let a = io::read_exr(&args.image)?;
    let b = io::read_exr(&args.reference)?;
    if (a.width, a.height) != (b.width, b.height) {
        bail!(
            "{} is {}x{} and {} is {}x{}: compare renders of the same size",
            args.image.display(),
            a.width,
            a.height,
            args.reference.display(),
            b.width,
            b.height
        );
    }
    let d = image_difference(&a, &b);
    println!(
        "{}",
        serde_json::json!({
            "relative_rms": d.relative_rms,
            "spectrum_correlation": d.spectrum_correlation,
            "block_px": fabric_fit::novel::BLOCK,
        })
    );
    Ok(())
}
