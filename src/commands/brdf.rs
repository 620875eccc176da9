//! `fabricfit brdf`: the BRDF value for one yarn frame, for plotting and checking lobes.

use crate::cli::{BrdfArgs, YarnArg};
use crate::io;
use anyhow::Result;
use fabric_model::brdf::evaluate_brdf;
use fabric_model::YarnKind;

pub fn run(args: &BrdfArgs) -> Result<()> {
    let params = io::read_params(&args.params)?;
    let kind = match args.yarn {
        YarnArg::Warp => YarnKind::Warp,
        YarnArg::Weft => YarnKind::Weft,
    };
    let y = params.yarn(kind);
    let v = evaluate_brdf(
        args.wi,
        args.wo,
        args.macro_normal,
        args.normal,
        args.tangent,
        y.diffuse,
        y.specular,
        y.roughness,
        params.optical_thickness,
        params.diffuse_blend,
    );
    let out = serde_json::json!({
        "specular": v.specular,
        "diffuse": v.diffuse,
        "total": v.total(),
    });
    println!("{out}");
    Ok(())
}
