//! `fabricfit export`: a parameter set for Mitsuba 3 and glTF 2.0 (docs/export.md).

use crate::cli::ExportArgs;
use crate::results_dir::{self, Contents};
use crate::{io, ui};
use anyhow::{Context, Result};
use fabric_export::{export, ExportOptions};
use std::path::{Path, PathBuf};

/// What an export folder holds; an earlier export there may be replaced.
const EXPORT: Contents = Contents {
    what: "export",
    files: fabric_export::FILES,
    dirs: fabric_export::DIRS,
};

pub fn run(args: &ExportArgs) -> Result<()> {
    let out = args
        .output
        .clone()
        .unwrap_or_else(|| default_output(&args.params));
    results_dir::check_destination(&out, &EXPORT)?;
    let params = io::read_params(&args.params)?;
    let scene = io::read_scene(args.scene.as_deref())?;
    let prepared = scene.prepare().context("scene")?;
    let options = ExportOptions {
        texels_per_cell: args.texels_per_cell as usize,
        gltf_texels_per_cell: args.gltf_texels_per_cell as usize,
        drape_size_mm: [args.drape_size.0 as f64, args.drape_size.1 as f64],
        spp: args.spp,
    };
    let start = std::time::Instant::now();
    let mut summary = None;
    results_dir::write(&out, &EXPORT, |dir| {
        summary = Some(export(&params, &prepared, &options, dir)?);
        Ok(())
    })?;
    let summary = summary.expect("the export ran");
    for w in &summary.warnings {
        ui::note(args.quiet, &format!("note: {w}"));
    }
    ui::note(
        args.quiet,
        &format!(
            "wrote {} ({} files: mitsuba/scene.xml, mitsuba/drape.xml, fabric.glb, ...) in {:.2} s",
            out.display(),
            fabric_export::FILES.len(),
            start.elapsed().as_secs_f64()
        ),
    );
    Ok(())
}

/// Beside the parameters: `PHOTO.export` for a fit's `PHOTO.fit/params.json`, else
/// `NAME.export` for `NAME.json`.
fn default_output(params: &Path) -> PathBuf {
    let parent = io::parent_dir(params);
    let in_fit = parent
        .file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.ends_with(".fit"));
    if in_fit {
        parent.with_extension("export")
    } else {
        params.with_extension("export")
    }
}
