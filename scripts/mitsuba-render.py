#!/usr/bin/env python3
"""Render a scene written by `fabricfit export` with Mitsuba 3 and the fabricfit BSDF.

    scripts/mitsuba-render.py OUT/mitsuba/scene.xml -o render.exr [--spp N] [--threads T]

Imports `fabricfit_bsdf.py` from the scene's folder (which registers the `fabricfit` BSDF), loads
the scene with `mi.load_file` in this process (Python plugins are invisible to the `mitsuba`
command) and writes linear RGBA EXR (alpha: coverage) or, for .png, an sRGB preview clamped at
1. Run in the venv of scripts/setup-mitsuba.sh.
"""

import argparse
import os
import sys
import time


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", help="scene.xml or drape.xml from fabricfit export")
    ap.add_argument("-o", "--output", required=True, help=".exr (linear) or .png (sRGB preview)")
    ap.add_argument("--spp", type=int, default=None, help="samples per pixel (default: the scene's)")
    ap.add_argument("--threads", type=int, default=None, help="render threads (default: all)")
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if not os.path.isfile(args.scene):
        sys.exit(f"mitsuba-render: no scene file {args.scene}")
    import mitsuba as mi
    import drjit as dr

    mi.set_variant(args.variant)
    folder = os.path.dirname(os.path.abspath(args.scene))
    sys.dont_write_bytecode = True  # leave the export folder as fabricfit wrote it
    sys.path.insert(0, folder)
    import fabricfit_bsdf  # noqa: F401  (registers the BSDF)

    t0 = time.time()
    scene = mi.load_file(args.scene)
    if args.threads:
        # After loading: set before any EXR read it hangs (Mitsuba 3.9).
        dr.set_thread_count(args.threads)
    t1 = time.time()
    image = mi.render(scene, spp=args.spp, seed=args.seed) if args.spp else mi.render(scene, seed=args.seed)
    dr.eval(image)
    t2 = time.time()
    bitmap = mi.Bitmap(image, mi.Bitmap.PixelFormat.RGBA)
    out = args.output
    tmp = out + ".tmp" + os.path.splitext(out)[1]
    if out.lower().endswith(".png"):
        bitmap = bitmap.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)
    bitmap.write(tmp)
    os.replace(tmp, out)
    print(f"wrote {out}: load {t1 - t0:.2f} s, render {t2 - t1:.2f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
