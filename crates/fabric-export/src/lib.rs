//! fabric-export: a captured fabric for other renderers (docs/export.md).
//!
//! [`bake`] turns the model into textures (a weave-repeat tile of yarn frames, per-cell
//! colours and noise), [`mesh`] builds the surfaces that carry it (the scene's own, a draped
//! cloth), [`mitsuba`] writes a Mitsuba 3 BSDF plugin with its scenes, [`gltf`] a glTF 2.0
//! binary with an approximating PBR material. [`export`] writes all of it into a folder;
//! making that folder atomic is the caller's job.

pub mod bake;
pub mod error;
pub mod gltf;
pub mod mesh;
pub mod mitsuba;

pub use bake::{BakedFabric, CellRange};
pub use error::{ExportError, Result};
pub use mesh::Mesh;

use fabric_model::{FabricParams, PreparedScene};
use std::path::Path;

/// What `fabricfit export` can change.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// Texels per yarn cell in the Mitsuba tile (the frame's resolution).
    pub texels_per_cell: usize,
    /// Texels per yarn cell in the glTF textures.
    pub gltf_texels_per_cell: usize,
    /// The draped cloth's size, millimetres (across, along the warp).
    pub drape_size_mm: [f64; 2],
    /// Samples per pixel written into the scenes.
    pub spp: u32,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            texels_per_cell: 32,
            gltf_texels_per_cell: 16,
            drape_size_mm: [240.0, 300.0],
            spp: 64,
        }
    }
}

/// What an export could not carry over (it writes [`FILES`]).
#[derive(Clone, Debug, Default)]
pub struct ExportSummary {
    pub warnings: Vec<String>,
}

/// Write the Mitsuba files under `dir/mitsuba` and `dir/fabric.glb`.
pub fn export(
    params: &FabricParams,
    scene: &PreparedScene,
    options: &ExportOptions,
    dir: &Path,
) -> Result<ExportSummary> {
    if options.spp == 0 {
        return Err(ExportError::Options(
            "samples per pixel must be at least 1".into(),
        ));
    }
    let mut warnings = scene_warnings(scene);
    warnings.extend(params_warnings(params));
    let summary = ExportSummary { warnings };
    let surface = Mesh::of_surface(scene)?;
    let drape = Mesh::drape(options.drape_size_mm[0], options.drape_size_mm[1])?;
    let bake = |mesh: &Mesh, texels: usize| {
        let (u, v) = mesh.cell_bounds(params.warp.density, params.weft.density);
        BakedFabric::bake(params, CellRange::covering(u, v)?, texels)
    };
    let on_surface = bake(&surface, options.texels_per_cell)?;
    let on_drape = bake(&drape, options.texels_per_cell)?;

    let mi_dir = dir.join("mitsuba");
    let tex = mi_dir.join("textures");
    mitsuba::write_textures(&on_surface, &tex, "scene_cells", true)?;
    mitsuba::write_textures(&on_drape, &tex, "drape_cells", false)?;
    mitsuba::write_ply(&surface, &on_surface, &mi_dir.join("surface.ply"))?;
    mitsuba::write_ply(&drape, &on_drape, &mi_dir.join("drape.ply"))?;
    let text_files = [
        (mitsuba::PLUGIN_FILE, mitsuba::PLUGIN_SOURCE.to_string()),
        (
            "scene.xml",
            mitsuba::scene_xml(scene, &on_surface, options.spp),
        ),
        (
            "drape.xml",
            mitsuba::drape_xml(&on_drape, &mitsuba::DrapeView::default(), options.spp),
        ),
        ("params.json", params.to_json_pretty()),
        ("scene.json", scene.scene.to_json_pretty()),
    ];
    for (name, text) in &text_files {
        let path = mi_dir.join(name);
        std::fs::write(&path, text).map_err(|e| ExportError::write(&path, e))?;
    }
    gltf::write_glb(
        params,
        &drape,
        options.gltf_texels_per_cell,
        &dir.join("fabric.glb"),
    )?;
    Ok(summary)
}

/// Image formation the Mitsuba scene does not carry.
fn scene_warnings(scene: &PreparedScene) -> Vec<String> {
    let im = &scene.scene.image;
    let mut w = Vec::new();
    if im.vignette_sigma_px.is_some() {
        w.push("the scene's vignetting is not in scene.xml (multiply the render by it)".into());
    }
    if im.background.iter().any(|&b| b != 0.0) {
        w.push(
            "the scene's background colour is not in scene.xml (its background is black)".into(),
        );
    }
    w
}

/// The model's features the baked textures do not carry: gaps between yarns (the tile
/// holds the top yarn's frame at every texel, so the exported yarns fill their cells).
fn params_warnings(params: &FabricParams) -> Vec<String> {
    if !params.has_gaps() {
        return Vec::new();
    }
    vec![format!(
        "the gaps between yarns (warp width {:.2}, weft {:.2} of the cell) are not exported: the exported yarns fill their cells",
        params.warp.width, params.weft.width
    )]
}

/// Every file [`export`] writes, relative to its folder.
pub const FILES: &[&str] = &[
    "fabric.glb",
    "mitsuba/fabricfit_bsdf.py",
    "mitsuba/scene.xml",
    "mitsuba/drape.xml",
    "mitsuba/surface.ply",
    "mitsuba/drape.ply",
    "mitsuba/params.json",
    "mitsuba/scene.json",
    "mitsuba/textures/tile_normal.exr",
    "mitsuba/textures/tile_tangent.exr",
    "mitsuba/textures/scene_cells_diffuse.exr",
    "mitsuba/textures/scene_cells_specular.exr",
    "mitsuba/textures/scene_cells_yarn.exr",
    "mitsuba/textures/drape_cells_diffuse.exr",
    "mitsuba/textures/drape_cells_specular.exr",
    "mitsuba/textures/drape_cells_yarn.exr",
];

/// The folders [`export`] makes.
pub const DIRS: &[&str] = &["mitsuba", "mitsuba/textures"];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_between_yarns_are_named_as_not_exported() {
        let mut p = FabricParams::example_twill();
        assert!(params_warnings(&p).is_empty());
        p.weft.width = 0.7;
        let w = params_warnings(&p);
        assert_eq!(w.len(), 1);
        assert!(
            w[0].contains("gaps between yarns") && w[0].contains("0.70"),
            "{w:?}"
        );
    }
}
