//! The Mitsuba 3 side of the export: the `fabricfit` BSDF plugin (Python), its baked
//! textures as EXR, the meshes as binary PLY, and two scenes: `scene.xml` (the fabricfit
//! scene it was exported with) and `drape.xml` (the cloth in folds, flash and environment).

use crate::bake::{BakedFabric, Map};
use crate::error::{ExportError, Result};
use crate::mesh::Mesh;
use fabric_model::PreparedScene;
use std::fmt::Write as _;
use std::path::Path;

/// The plugin's source, written beside the scenes.
pub const PLUGIN_SOURCE: &str = include_str!("../mitsuba/fabricfit_bsdf.py");
pub const PLUGIN_FILE: &str = "fabricfit_bsdf.py";

/// The drape's view: camera, flash and environment (metres, radiance).
pub struct DrapeView {
    pub camera_position: [f64; 3],
    pub fov_y_deg: f64,
    pub width: u32,
    pub height: u32,
    pub flash_intensity: f64,
    pub environment_radiance: f64,
}

impl Default for DrapeView {
    fn default() -> Self {
        Self {
            camera_position: [0.12, 0.06, 0.55],
            fov_y_deg: 34.0,
            width: 768,
            height: 768,
            flash_intensity: 0.6,
            environment_radiance: 0.15,
        }
    }
}

/// Write an RGB float EXR.
pub fn write_map(map: &Map, path: &Path) -> Result<()> {
    exr::prelude::write_rgb_file(path, map.width, map.height, |x, y| {
        let p = map.at(x, y);
        (p[0], p[1], p[2])
    })
    .map_err(|e| ExportError::write(path, e))
}

/// A binary little-endian PLY with normals and texture coordinates (u, v) = cell
/// coordinates, which is what the plugin reads.
pub fn write_ply(mesh: &Mesh, fabric: &BakedFabric, path: &Path) -> Result<()> {
    let mut header = String::new();
    let _ = write!(
        header,
        "ply\nformat binary_little_endian 1.0\ncomment fabricfit export: u, v are yarn cell coordinates\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         property float nx\nproperty float ny\nproperty float nz\nproperty float u\nproperty float v\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.positions.len(),
        mesh.triangles.len()
    );
    let mut bytes = header.into_bytes();
    for i in 0..mesh.positions.len() {
        let [s, t] = mesh.fabric_mm[i];
        let uv = BakedFabric::cell_coordinates(fabric.warp_density, fabric.weft_density, s, t);
        for x in mesh.positions[i].iter().chain(&mesh.normals[i]).chain(&uv) {
            bytes.extend_from_slice(&(*x as f32).to_le_bytes());
        }
    }
    for tri in &mesh.triangles {
        bytes.push(3);
        for &i in tri {
            bytes.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    std::fs::write(path, bytes).map_err(|e| ExportError::write(path, e))
}

/// The textures of one fabric in `dir`: the shared tile and the cell maps named `prefix`.
pub fn write_textures(fabric: &BakedFabric, dir: &Path, prefix: &str, tile: bool) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| ExportError::write(dir, e))?;
    if tile {
        write_map(&fabric.tile.normal, &dir.join("tile_normal.exr"))?;
        write_map(&fabric.tile.tangent, &dir.join("tile_tangent.exr"))?;
    }
    write_map(
        &fabric.cells.diffuse,
        &dir.join(format!("{prefix}_diffuse.exr")),
    )?;
    write_map(
        &fabric.cells.specular,
        &dir.join(format!("{prefix}_specular.exr")),
    )?;
    write_map(&fabric.cells.yarn, &dir.join(format!("{prefix}_yarn.exr")))
}

fn vec3(v: [f64; 3]) -> String {
    format!("{:.9}, {:.9}, {:.9}", v[0], v[1], v[2])
}

/// XML-escape an attribute value.
fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The `<bsdf type="fabricfit">` element for a fabric whose cell maps are `prefix_*.exr`.
fn bsdf_element(fabric: &BakedFabric, prefix: &str) -> String {
    let mut x = String::from("        <bsdf type=\"fabricfit\">\n");
    let mut string = |name: &str, value: &str| {
        let _ = writeln!(
            x,
            "            <string name=\"{name}\" value=\"{}\"/>",
            escape(value)
        );
    };
    string("tile_normal", "textures/tile_normal.exr");
    string("tile_tangent", "textures/tile_tangent.exr");
    string("cell_diffuse", &format!("textures/{prefix}_diffuse.exr"));
    string("cell_specular", &format!("textures/{prefix}_specular.exr"));
    string("cell_yarn", &format!("textures/{prefix}_yarn.exr"));
    let r = &fabric.cells.range;
    for (name, v) in [
        ("texels_per_cell", fabric.tile.texels_per_cell as i64),
        ("warps", fabric.tile.warps as i64),
        ("wefts", fabric.tile.wefts as i64),
        ("cell_j0", r.j0),
        ("cell_k0", r.k0),
    ] {
        let _ = writeln!(x, "            <integer name=\"{name}\" value=\"{v}\"/>");
    }
    for (name, v) in [
        ("diffuse_blend", fabric.diffuse_blend),
        ("optical_thickness", fabric.optical_thickness),
    ] {
        let _ = writeln!(x, "            <float name=\"{name}\" value=\"{v:.9}\"/>");
    }
    x.push_str("        </bsdf>\n");
    x
}

#[allow(clippy::too_many_arguments)]
fn sensor_element(
    origin: [f64; 3],
    target: [f64; 3],
    up: [f64; 3],
    fov_y_deg: f64,
    width: u32,
    height: u32,
    spp: u32,
) -> String {
    format!(
        r#"    <sensor type="perspective">
        <float name="fov" value="{fov_y_deg:.9}"/>
        <string name="fov_axis" value="y"/>
        <float name="near_clip" value="0.001"/>
        <float name="far_clip" value="100"/>
        <transform name="to_world">
            <lookat origin="{}" target="{}" up="{}"/>
        </transform>
        <sampler type="multijitter">
            <integer name="sample_count" value="{spp}"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="{width}"/>
            <integer name="height" value="{height}"/>
            <string name="pixel_format" value="rgba"/>
            <string name="component_format" value="float32"/>
            <rfilter type="box"/>
        </film>
    </sensor>
"#,
        vec3(origin),
        vec3(target),
        vec3(up)
    )
}

fn shape_element(ply: &str, bsdf: &str) -> String {
    format!(
        "    <shape type=\"ply\">\n        <string name=\"filename\" value=\"{}\"/>\n{bsdf}    </shape>\n",
        escape(ply)
    )
}

/// `scene.xml`: the fabricfit scene (camera, flash, surface, exposure) with the fabric on
/// `surface.ply`. Linear radiance before the sensor clamp; the clamp, the encoding and
/// vignetting are image formation that `scripts/mitsuba-render.py` applies (or not).
pub fn scene_xml(scene: &PreparedScene, fabric: &BakedFabric, spp: u32) -> String {
    let sc = &scene.scene;
    let cam = &scene.camera;
    let intensity = sc.image.exposure * sc.light.intensity;
    let target = (cam.position + cam.forward).to_array();
    let mut x = String::from(
        "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n\
         <!-- Written by fabricfit export: the fabricfit scene, in Mitsuba 3. Load it with\n     \
         scripts/mitsuba-render.py (the fabricfit BSDF is a Python plugin, invisible to the\n     \
         `mitsuba` command). Radiance is linear, before the scene's sensor clamp. -->\n\
         <scene version=\"3.0.0\">\n\
         \x20   <integrator type=\"direct\">\n\
         \x20       <integer name=\"emitter_samples\" value=\"1\"/>\n\
         \x20       <integer name=\"bsdf_samples\" value=\"0\"/>\n\
         \x20   </integrator>\n",
    );
    x.push_str(&sensor_element(
        cam.position.to_array(),
        target,
        cam.up.to_array(),
        sc.camera.fov_y_deg,
        sc.camera.width,
        sc.camera.height,
        spp,
    ));
    let _ = write!(
        x,
        "    <emitter type=\"point\">\n        <point name=\"position\" x=\"{:.9}\" y=\"{:.9}\" z=\"{:.9}\"/>\n        \
         <rgb name=\"intensity\" value=\"{intensity:.9}\"/>\n    </emitter>\n",
        scene.light_pos.x, scene.light_pos.y, scene.light_pos.z
    );
    x.push_str(&shape_element(
        "surface.ply",
        &bsdf_element(fabric, "scene_cells"),
    ));
    x.push_str("</scene>\n");
    x
}

/// `drape.xml`: the cloth of [`Mesh::drape`] seen by `view`, lit by a flash beside the lens
/// and a uniform environment.
pub fn drape_xml(fabric: &BakedFabric, view: &DrapeView, spp: u32) -> String {
    let c = view.camera_position;
    let flash = [c[0] + 0.01, c[1], c[2]];
    let mut x = String::from(
        "<?xml version=\"1.0\" encoding=\"utf-8\"?>\n\
         <!-- Written by fabricfit export: the captured fabric on a cloth in folds, a flash\n     \
         beside the lens and a uniform environment. Render with scripts/mitsuba-render.py. -->\n\
         <scene version=\"3.0.0\">\n\
         \x20   <integrator type=\"path\">\n\
         \x20       <integer name=\"max_depth\" value=\"3\"/>\n\
         \x20       <boolean name=\"hide_emitters\" value=\"true\"/>\n\
         \x20   </integrator>\n",
    );
    x.push_str(&sensor_element(
        c,
        [0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        view.fov_y_deg,
        view.width,
        view.height,
        spp,
    ));
    let _ = write!(
        x,
        "    <emitter type=\"point\">\n        <point name=\"position\" x=\"{:.9}\" y=\"{:.9}\" z=\"{:.9}\"/>\n        \
         <rgb name=\"intensity\" value=\"{:.9}\"/>\n    </emitter>\n    \
         <emitter type=\"constant\">\n        <rgb name=\"radiance\" value=\"{:.9}\"/>\n    </emitter>\n",
        flash[0], flash[1], flash[2], view.flash_intensity, view.environment_radiance
    );
    x.push_str(&shape_element(
        "drape.ply",
        &bsdf_element(fabric, "drape_cells"),
    ));
    x.push_str("</scene>\n");
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bake::CellRange;
    use fabric_model::{FabricParams, Scene};

    /// A minimal XML well-formedness check: balanced tags, quoted attributes, no stray `&`.
    fn well_formed(xml: &str) -> std::result::Result<(), String> {
        let body = xml.split_once("?>").ok_or("no declaration")?.1;
        let mut stack: Vec<String> = Vec::new();
        let mut rest = body;
        while let Some(open) = rest.find('<') {
            let text = &rest[..open];
            if text.contains('&') && !text.contains("&amp;") {
                return Err(format!("stray & in {text:?}"));
            }
            rest = &rest[open..];
            if let Some(r) = rest.strip_prefix("<!--") {
                rest = &r[r.find("-->").ok_or("open comment")? + 3..];
                continue;
            }
            let close = rest.find('>').ok_or("open tag")?;
            let tag = &rest[1..close];
            rest = &rest[close + 1..];
            if tag.matches('"').count() % 2 != 0 {
                return Err(format!("unbalanced quotes in <{tag}>"));
            }
            if let Some(name) = tag.strip_prefix('/') {
                if stack.pop().as_deref() != Some(name.trim()) {
                    return Err(format!("</{name}> closes nothing"));
                }
            } else if !tag.ends_with('/') {
                stack.push(tag.split_whitespace().next().unwrap_or("").to_string());
            }
        }
        if stack.is_empty() {
            Ok(())
        } else {
            Err(format!("unclosed {stack:?}"))
        }
    }

    #[test]
    fn scenes_are_well_formed_and_carry_the_scene() {
        let ps = Scene::default_cylinder().prepare().unwrap();
        let fabric = BakedFabric::bake(
            &FabricParams::example_twill(),
            CellRange::covering([0.0, 4.0], [0.0, 4.0]).unwrap(),
            4,
        )
        .unwrap();
        let x = scene_xml(&ps, &fabric, 16);
        well_formed(&x).unwrap();
        assert!(x.contains("<float name=\"fov\" value=\"50.000000000\"/>"));
        assert!(x.contains("value=\"0.025000000\"")); // exposure × intensity
        assert!(x.contains("<integer name=\"warps\" value=\"4\"/>"));
        well_formed(&drape_xml(&fabric, &DrapeView::default(), 16)).unwrap();
        assert!(well_formed("<?xml?><a><b></a>").is_err());
        assert!(well_formed("<?xml?><a x=\"1></a>").is_err());
        assert_eq!(escape("a&b<\""), "a&amp;b&lt;&quot;");
    }

    #[test]
    fn ply_has_the_declared_size() {
        let m = Mesh::drape(20.0, 10.0).unwrap();
        let fabric = BakedFabric::bake(
            &FabricParams::example_twill(),
            CellRange::covering([-20.0, 20.0], [-20.0, 20.0]).unwrap(),
            4,
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.ply");
        write_ply(&m, &fabric, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let end = bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        let expect = m.positions.len() * 8 * 4 + m.triangles.len() * 13;
        assert_eq!(bytes.len() - end, expect);
    }
}
