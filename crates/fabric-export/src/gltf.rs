//! `fabric.glb`: the draped cloth in glTF 2.0 with a PBR material approximating the fabric
//! (docs/export.md, "glTF").
//!
//! glTF has no fabric BSDF; the material carries what its extensions can:
//! - `baseColorTexture`: the top yarn's k_d per texel (sRGB), its colour in the colour
//!   order (the textures then span whole colour repeats too: [`texture_repeat`]);
//! - `normalTexture`: the bent, heightfield-scaled yarn normal (Eqs. 6–8, the noise's mean
//!   factor k = β − 0.025·Q), tangent space T = s (the glTF TANGENT), B = t;
//! - `KHR_materials_anisotropy`: the highlight's stretch runs across each yarn (the flakes'
//!   normals spread around the yarn's tangent), so the direction is s on warps and t on
//!   wefts, per texel, at full strength;
//! - roughness per texel √α (glTF's α is roughness²), metallic 0;
//! - `KHR_materials_specular`: F0 = k_s of the top yarn (colour texture, factor 1/0.04).
//!
//! Left out: the per-float noise of U_s and U_n (the textures are one repeat, wrapped),
//! the optical thickness and the diffuse blend w. Every texture uses nearest sampling:
//! filtering would blend warp and weft.

use crate::bake::{BakedFabric, CellRange};
use crate::error::{ExportError, Result};
use crate::mesh::Mesh;
use fabric_model::params::colour_in;
use fabric_model::scene::Encoding;
use fabric_model::{FabricParams, YarnKind};
use serde_json::{json, Value};
use std::path::Path;

const NEAREST: u32 = 9728;
const REPEAT: u32 = 10497;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
/// glTF's dielectric F0 at the default index of refraction 1.5.
const DIELECTRIC_F0: f64 = 0.04;

/// The binary chunk under construction: views appended 4-byte aligned.
#[derive(Default)]
struct Binary {
    bytes: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Binary {
    fn view(&mut self, data: &[u8], target: Option<u32>) -> usize {
        while !self.bytes.len().is_multiple_of(4) {
            self.bytes.push(0);
        }
        let mut v = json!({"buffer": 0, "byteOffset": self.bytes.len(), "byteLength": data.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.bytes.extend_from_slice(data);
        self.views.push(v);
        self.views.len() - 1
    }

    /// A float accessor of `kind` ("VEC2", "VEC3", "VEC4") over `rows`.
    fn floats<const N: usize>(&mut self, rows: &[[f32; N]], kind: &str, bounds: bool) -> usize {
        let data: Vec<u8> = rows
            .iter()
            .flatten()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        let view = self.view(&data, Some(ARRAY_BUFFER));
        let mut a =
            json!({"bufferView": view, "componentType": FLOAT, "count": rows.len(), "type": kind});
        if bounds {
            let min: Vec<f32> = (0..N)
                .map(|c| rows.iter().map(|r| r[c]).fold(f32::INFINITY, f32::min))
                .collect();
            let max: Vec<f32> = (0..N)
                .map(|c| rows.iter().map(|r| r[c]).fold(f32::NEG_INFINITY, f32::max))
                .collect();
            a["min"] = json!(min);
            a["max"] = json!(max);
        }
        self.accessors.push(a);
        self.accessors.len() - 1
    }

    fn indices(&mut self, triangles: &[[u32; 3]]) -> usize {
        let data: Vec<u8> = triangles
            .iter()
            .flatten()
            .flat_map(|i| i.to_le_bytes())
            .collect();
        let view = self.view(&data, Some(ELEMENT_ARRAY_BUFFER));
        self.accessors.push(json!({
            "bufferView": view, "componentType": UNSIGNED_INT,
            "count": triangles.len() * 3, "type": "SCALAR"
        }));
        self.accessors.len() - 1
    }
}

/// An 8-bit RGB PNG in memory.
fn png(width: usize, height: usize, texel: impl Fn(usize, usize) -> [f64; 3]) -> Result<Vec<u8>> {
    let mut img = image::RgbImage::new(width as u32, height as u32);
    for (x, y, p) in img.enumerate_pixels_mut() {
        let v = texel(x as usize, y as usize);
        *p = image::Rgb(v.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8));
    }
    let mut out = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
        .map_err(|e| ExportError::Options(format!("cannot encode a texture: {e}")))?;
    Ok(out)
}

/// Linear to sRGB, as fabricfit's PNG output encodes.
fn srgb_encode(linear: f64) -> f64 {
    fabric_data::image_io::encode(linear as f32, Encoding::Srgb) as f64
}

/// The largest k_s of any yarn colour: the specular texture is relative to it.
fn max_specular(params: &FabricParams) -> f64 {
    [&params.warp, &params.weft]
        .iter()
        .flat_map(|y| (0..y.colour_count()).flat_map(|c| y.colour(c).1))
        .fold(1e-6f64, f64::max)
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// Largest texture side, in texels: what glTF viewers load everywhere.
const MAX_TEXTURE_SIDE: usize = 8192;

/// The textures' repeat in cells, warps × wefts: the weave's repeat, stretched to hold whole
/// repeats of each colour order (a 4 × 4 twill with a warp order of 6 yarns repeats over
/// 12 × 4 cells).
pub fn texture_repeat(params: &FabricParams) -> Result<[usize; 2]> {
    let pattern = params.pattern.compile()?;
    let with_order = |cells: usize, order: usize| match order {
        0 => cells,
        n => cells / gcd(cells, n) * n,
    };
    Ok([
        with_order(pattern.warps(), params.warp.colour_sequence().len()),
        with_order(pattern.wefts(), params.weft.colour_sequence().len()),
    ])
}

/// The material's five textures over one repeat ([`texture_repeat`]), as PNG: base colour,
/// metallic-roughness, normal, anisotropy, specular colour.
fn material_textures(params: &FabricParams, texels_per_cell: usize) -> Result<[Vec<u8>; 5]> {
    let fabric = BakedFabric::bake(
        params,
        CellRange::covering([0.0, 1.0], [0.0, 1.0])?,
        texels_per_cell,
    )?;
    let tile = &fabric.tile;
    let [cells_w, cells_h] = texture_repeat(params)?;
    let (w, h) = (cells_w * texels_per_cell, cells_h * texels_per_cell);
    if w.max(h) > MAX_TEXTURE_SIDE {
        return Err(ExportError::Options(format!(
            "the weave and colour repeat spans {cells_w} × {cells_h} cells: {w} × {h} texels \
             at {texels_per_cell} per cell, above {MAX_TEXTURE_SIDE}; ask for fewer texels per cell"
        )));
    }
    // The weave tile repeats inside the texture; each texel's colour is its yarn's.
    let (tw, th) = (tile.normal.width, tile.normal.height);
    let top = |x: usize, y: usize| tile.top[(y % th) * tw + x % tw];
    let yarn = |x: usize, y: usize| params.yarn(top(x, y));
    let orders = [params.warp.colour_sequence(), params.weft.colour_sequence()];
    let colour = |x: usize, y: usize| {
        let kind = top(x, y);
        let index = match kind {
            YarnKind::Warp => x / texels_per_cell,
            YarnKind::Weft => y / texels_per_cell,
        };
        params
            .yarn(kind)
            .colour(colour_in(&orders[kind.index()], index as i64) as usize)
    };
    let mean_k =
        |x: usize, y: usize| yarn(x, y).heightfield_scale - 0.025 * params.noise_level() as f64;
    let max_ks = max_specular(params);
    Ok([
        png(w, h, |x, y| colour(x, y).0.map(srgb_encode))?,
        png(w, h, |x, y| [0.0, yarn(x, y).roughness.sqrt(), 0.0])?,
        png(w, h, |x, y| {
            let n = tile.normal.at(x % tw, y % th).map(|c| c as f64);
            let k = mean_k(x, y);
            let v = [k * n[0], k * n[1], n[2]];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-12);
            v.map(|c| c / l * 0.5 + 0.5)
        })?,
        png(w, h, |x, y| match top(x, y) {
            YarnKind::Warp => [1.0, 0.5, 1.0],
            YarnKind::Weft => [0.5, 1.0, 1.0],
        })?,
        png(w, h, |x, y| colour(x, y).1.map(|c| srgb_encode(c / max_ks)))?,
    ])
}

/// Write `mesh` (the drape) with the fabric's approximating material as a binary glTF.
pub fn write_glb(
    params: &FabricParams,
    mesh: &Mesh,
    texels_per_cell: usize,
    path: &Path,
) -> Result<()> {
    let bytes = glb(params, mesh, texels_per_cell)?;
    std::fs::write(path, bytes).map_err(|e| ExportError::write(path, e))
}

/// The `.glb` bytes.
pub fn glb(params: &FabricParams, mesh: &Mesh, texels_per_cell: usize) -> Result<Vec<u8>> {
    let [warps, wefts] = texture_repeat(params)?.map(|n| n as f64);
    let f32x3 = |v: &[f64; 3]| v.map(|x| x as f32);
    let positions: Vec<[f32; 3]> = mesh.positions.iter().map(f32x3).collect();
    let normals: Vec<[f32; 3]> = mesh.normals.iter().map(f32x3).collect();
    let tangents: Vec<[f32; 4]> = mesh
        .s_axis
        .iter()
        .map(|s| [s[0] as f32, s[1] as f32, s[2] as f32, 1.0])
        .collect();
    // Texture coordinates in texture repeats (the textures wrap); v runs down the image, as t
    // runs down the tile's rows.
    let uvs: Vec<[f32; 2]> = mesh
        .fabric_mm
        .iter()
        .map(|&[s, t]| {
            let [u, v] =
                BakedFabric::cell_coordinates(params.warp.density, params.weft.density, s, t);
            [(u / warps) as f32, (v / wefts) as f32]
        })
        .collect();

    let mut bin = Binary::default();
    let position = bin.floats(&positions, "VEC3", true);
    let normal = bin.floats(&normals, "VEC3", false);
    let tangent = bin.floats(&tangents, "VEC4", false);
    let uv = bin.floats(&uvs, "VEC2", false);
    let indices = bin.indices(&mesh.triangles);
    let images: Vec<Value> = material_textures(params, texels_per_cell)?
        .iter()
        .map(|png| json!({"bufferView": bin.view(png, None), "mimeType": "image/png"}))
        .collect();
    let textures: Vec<Value> = (0..images.len())
        .map(|i| json!({"sampler": 0, "source": i}))
        .collect();
    let max_ks = max_specular(params);
    let f0 = max_ks / DIELECTRIC_F0;
    let doc = json!({
        "asset": {"version": "2.0", "generator": "fabricfit export"},
        "extensionsUsed": ["KHR_materials_anisotropy", "KHR_materials_specular"],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "cloth"}],
        "meshes": [{"name": "cloth", "primitives": [{
            "attributes": {"POSITION": position, "NORMAL": normal, "TANGENT": tangent, "TEXCOORD_0": uv},
            "indices": indices, "material": 0
        }]}],
        "materials": [{
            "name": format!("fabricfit {}", params.pattern.name()),
            "pbrMetallicRoughness": {
                "baseColorTexture": {"index": 0},
                "metallicFactor": 1.0,
                "roughnessFactor": 1.0,
                "metallicRoughnessTexture": {"index": 1}
            },
            "normalTexture": {"index": 2},
            "extensions": {
                "KHR_materials_anisotropy": {
                    "anisotropyStrength": 1.0, "anisotropyRotation": 0.0, "anisotropyTexture": {"index": 3}
                },
                "KHR_materials_specular": {
                    "specularFactor": 1.0,
                    "specularColorFactor": [f0, f0, f0],
                    "specularColorTexture": {"index": 4}
                }
            }
        }],
        "samplers": [{"magFilter": NEAREST, "minFilter": NEAREST, "wrapS": REPEAT, "wrapT": REPEAT}],
        "textures": textures,
        "images": images,
        "accessors": bin.accessors,
        "bufferViews": bin.views,
        "buffers": [{"byteLength": bin.bytes.len()}]
    });
    Ok(pack(&doc, bin.bytes))
}

/// The GLB container: header, JSON chunk (space-padded), BIN chunk (zero-padded).
fn pack(doc: &Value, mut bin: Vec<u8>) -> Vec<u8> {
    let mut text = serde_json::to_vec(doc).expect("JSON serialises");
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + text.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&text);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_glb_reads_back_with_its_mesh_and_material() {
        let p = FabricParams::example_twill();
        let mesh = Mesh::drape(60.0, 40.0).unwrap();
        let bytes = glb(&p, &mesh, 8).unwrap();
        let g = ::gltf::Gltf::from_slice(&bytes).unwrap();
        let blob = g.blob.as_deref().unwrap();
        let prim = g.meshes().next().unwrap().primitives().next().unwrap();
        let reader = prim.reader(|_| Some(blob));
        assert_eq!(
            reader.read_positions().unwrap().count(),
            mesh.positions.len()
        );
        assert_eq!(
            reader.read_tangents().unwrap().count(),
            mesh.positions.len()
        );
        let tri = reader.read_indices().unwrap().into_u32().count();
        assert_eq!(tri, mesh.triangles.len() * 3);
        // Texture coordinates: one weave repeat (4 × 4 cells) per unit.
        let uv: Vec<[f32; 2]> = reader.read_tex_coords(0).unwrap().into_f32().collect();
        let [s, t] = mesh.fabric_mm[7];
        assert!((uv[7][0] as f64 - s * p.warp.density / 25.4 / 4.0).abs() < 1e-4);
        assert!((uv[7][1] as f64 - t * p.weft.density / 25.4 / 4.0).abs() < 1e-4);
        assert_eq!(g.textures().count(), 5);
        for t in g.textures() {
            let s = t.sampler();
            assert_eq!(s.mag_filter(), Some(::gltf::texture::MagFilter::Nearest));
        }
        let m = g.materials().next().unwrap();
        let ext = m.extensions().unwrap();
        assert!(ext.contains_key("KHR_materials_anisotropy"));
        assert!(m.normal_texture().is_some());
        // The images are PNGs of one repeat at 8 texels per cell.
        let img = g.images().next().unwrap();
        let ::gltf::image::Source::View { view, .. } = img.source() else {
            panic!()
        };
        let png = &blob[view.offset()..view.offset() + view.length()];
        let decoded = image::load_from_memory(png).unwrap();
        assert_eq!((decoded.width(), decoded.height()), (32, 32));
    }

    #[test]
    fn warp_and_weft_texels_carry_their_own_anisotropy_and_colour() {
        let p = FabricParams::example_twill();
        let [base, _, _, aniso, _] = material_textures(&p, 4).unwrap();
        let base = image::load_from_memory(&base).unwrap().to_rgb8();
        let aniso = image::load_from_memory(&aniso).unwrap().to_rgb8();
        let pattern = p.pattern.compile().unwrap();
        for (j, k) in [(0, 0), (1, 0), (2, 3)] {
            let top = pattern.cell(j, k).top;
            let (x, y) = (j as u32 * 4 + 2, k as u32 * 4 + 2);
            let a = aniso.get_pixel(x, y).0;
            let across_s = a[0] > a[1];
            assert_eq!(across_s, top == YarnKind::Warp, "cell {j},{k}");
            let kd = p
                .yarn(top)
                .diffuse
                .map(|c| (srgb_encode(c) * 255.0).round() as u8);
            assert_eq!(base.get_pixel(x, y).0, kd);
        }
    }

    /// A warp order of 6 yarns on a 4 × 4 twill: the textures span 12 × 4 cells, each
    /// warp-top texel in its warp's colour, and a repeat too large is refused.
    #[test]
    fn a_colour_order_widens_the_textures_to_whole_repeats() {
        use fabric_model::params::YarnColour;
        let mut p = FabricParams::example_twill();
        p.warp.set_colour_order(
            vec![YarnColour {
                diffuse: [0.9, 0.9, 0.9],
                specular: [0.1, 0.1, 0.1],
            }],
            &[(0, 4), (1, 2)],
        );
        assert_eq!(texture_repeat(&p).unwrap(), [12, 4]);
        let [base, ..] = material_textures(&p, 4).unwrap();
        let base = image::load_from_memory(&base).unwrap().to_rgb8();
        assert_eq!((base.width(), base.height()), (48, 16));
        let pattern = p.pattern.compile().unwrap();
        let mut light = 0;
        for j in 0..12i64 {
            for k in 0..4i64 {
                let cell = pattern.cell(j, k);
                if cell.top != YarnKind::Warp {
                    continue;
                }
                let (kd, _) = p.warp.colour(p.warp.colour_of(j));
                let want = kd.map(|c| (srgb_encode(c) * 255.0).round() as u8);
                assert_eq!(base.get_pixel(j as u32 * 4 + 2, k as u32 * 4 + 2).0, want);
                light += usize::from(p.warp.colour_of(j) == 1);
            }
        }
        assert!(light >= 4);
        p.warp.colour_order[0].yarns = 4093;
        assert!(material_textures(&p, 4).is_err());
    }
}
