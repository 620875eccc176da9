#!/usr/bin/env python3
"""Render an exported fabric.glb with Blender's Cycles in the view of the export's drape.xml.

    python gltf-render.py OUT/fabric.glb OUT/mitsuba/drape.xml -o blender.exr [--spp N]

Run with a Python that has Blender's `bpy` module (scripts/setup-blender.sh makes that venv).
The glTF importer maps the material to a Principled BSDF (base colour, roughness, normal map,
KHR_materials_anisotropy with its per-texel direction, KHR_materials_specular). Camera, flash
(a point light; Cycles' power P gives intensity P/4pi W/sr, measured) and the uniform
environment are read from drape.xml, converted from glTF's Y-up to Blender's Z-up as the
importer converts the mesh. Output: linear RGBA EXR (alpha: coverage).
"""

import argparse
import math
import os
import sys
import xml.etree.ElementTree as ET


def vec(text):
    return [float(x) for x in text.replace(",", " ").split()]


def drape_view(path):
    root = ET.parse(path).getroot()
    sensor = root.find("sensor")
    look = sensor.find("transform/lookat")
    film = sensor.find("film")
    ints = {e.get("name"): int(e.get("value")) for e in film.findall("integer")}
    view = {
        "origin": vec(look.get("origin")),
        "target": vec(look.get("target")),
        "fov": float(sensor.find("float[@name='fov']").get("value")),
        "width": ints["width"],
        "height": ints["height"],
    }
    for em in root.findall("emitter"):
        if em.get("type") == "point":
            p = em.find("point")
            view["light"] = [float(p.get(a)) for a in "xyz"]
            view["intensity"] = float(em.find("rgb").get("value"))
        elif em.get("type") == "constant":
            view["environment"] = float(em.find("rgb").get("value"))
    return view


def to_blender(p):
    """glTF (Y up) to Blender (Z up), as the glTF importer converts."""
    return (p[0], -p[2], p[1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("glb")
    ap.add_argument("drape_xml")
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--spp", type=int, default=64)
    args = ap.parse_args()
    import bpy
    from mathutils import Vector

    view = drape_view(args.drape_xml)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = args.spp
    sc.cycles.use_denoising = False
    sc.cycles.max_bounces = 2
    # Cycles' pixel filter is a Blackman-Harris of this width (samples are drawn from it):
    # 1 px is the closest to Mitsuba's box; narrower leaves sub-pixel yarns aliased.
    sc.cycles.filter_width = 1.0
    sc.render.resolution_x, sc.render.resolution_y = view["width"], view["height"]
    sc.render.resolution_percentage = 100
    sc.render.film_transparent = True
    sc.view_settings.view_transform = "Standard"
    world = bpy.data.worlds.new("environment")
    sc.world = world
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    e = view.get("environment", 0.0)
    bg.inputs[0].default_value = (e, e, e, 1.0)
    bg.inputs[1].default_value = 1.0

    bpy.ops.import_scene.gltf(filepath=os.path.abspath(args.glb))
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    sc.collection.objects.link(cam)
    sc.camera = cam
    cam.data.sensor_fit = "VERTICAL"
    cam.data.angle = math.radians(view["fov"])
    cam.data.clip_start = 0.001
    o, t = Vector(to_blender(view["origin"])), Vector(to_blender(view["target"]))
    cam.location = o
    cam.rotation_euler = (t - o).to_track_quat("-Z", "Y").to_euler()
    if "light" in view:
        light = bpy.data.lights.new("flash", "POINT")
        light.energy = 4.0 * math.pi * view["intensity"]
        light.shadow_soft_size = 0.0
        lo = bpy.data.objects.new("flash", light)
        sc.collection.objects.link(lo)
        lo.location = to_blender(view["light"])
    sc.render.image_settings.file_format = "OPEN_EXR"
    sc.render.image_settings.color_mode = "RGBA"
    sc.render.image_settings.color_depth = "32"
    tmp = args.output + ".tmp.exr"
    sc.render.filepath = tmp
    bpy.ops.render.render(write_still=True)
    os.replace(tmp, args.output)
    nodes = sorted({n.bl_idname for m in bpy.data.materials if m.node_tree for n in m.node_tree.nodes})
    print(f"wrote {args.output}; material nodes: {', '.join(nodes)}", file=sys.stderr)


if __name__ == "__main__":
    main()
