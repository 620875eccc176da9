"""fabricfit's woven-fabric BSDF for Mitsuba 3 (``fabricfit``).

Written by ``fabricfit export``; importing this module registers the BSDF. It evaluates the
model of Jin et al., "Woven Fabric Capture from a Single Photo" (SIGGRAPH Asia 2022), exactly
as fabricfit's renderer does (docs/model.md, docs/export.md), from textures baked by the export.

Parameters
----------
tile_normal, tile_tangent (string)
    EXR files: one weave repeat at ``texels_per_cell`` texels per yarn cell; the top yarn's
    unscaled bent-yarn normal and tangent in the fabric frame (s, t, macro normal).
cell_diffuse, cell_specular, cell_yarn (string)
    EXR files, one texel per yarn cell from cell (``cell_j0``, ``cell_k0``): k_d; k_s times the
    float's specular noise U_s (Eq. 5); (alpha, k = beta * U_n, top yarn 0 warp / 1 weft).
texels_per_cell, warps, wefts, cell_j0, cell_k0 (integer)
    The tile's resolution and repeat, the cell maps' first cell.
diffuse_blend (float)
    w of Eq. 4.
optical_thickness (float)
    T*rho of Eq. 2.

The shape's texture coordinates are cell coordinates (u, v) = (s rho_warp, t rho_weft) / 25.4
(s, t in mm, rho in yarns per inch); its shading frame's s axis (dp/du) runs along the
fabric's s. Both maps are read with nearest lookups (filtering would blend warp and weft).

The math, with wi toward the light and wo toward the camera, c_i = wi.z, c_o = wo.z:
    n' ~ (k n_x, k n_y, n_z),  t' ~ (t_x, t_y, k t_z)                (Eqs. 6-8)
    D(h) = 1 / (pi a q^2),  q = 1 - (h.t')^2 + (h.t')^2 / a^2          (Eq. 3)
    sigma(w) = sqrt(1 - (1 - a^2)(w.t')^2)
    f_s c_i = k_s D(h) (1 - exp(-T rho X)) / (4 (sigma_i c_o + sigma_o c_i)) c_i,
              X = (sigma_i c_o + sigma_o c_i) / (c_i c_o)               (Eqs. 1-2)
    f_d c_i = k_d (w <wi.n'>+ + (1 - w) c_i) / pi                       (Eq. 4)
``eval`` returns f_s c_i + f_d c_i; zero when c_i or c_o is below 1e-9.

XML
---
    <bsdf type="fabricfit">
        <string name="tile_normal" value="textures/tile_normal.exr"/>
        ...
        <float name="optical_thickness" value="2.0"/>
    </bsdf>

Python
------
    import mitsuba as mi
    mi.set_variant("llvm_ad_rgb")
    import fabricfit_bsdf  # registers "fabricfit"
    scene = mi.load_file("scene.xml")  # not the `mitsuba` command: it cannot see Python plugins
    image = mi.render(scene, spp=64)
"""

import os

import drjit as dr
import mitsuba as mi
import numpy as np

MIN_COSINE = 1e-9
SATURATED_DEPTH = 40.0


def _resolve(name):
    path = str(mi.Thread.thread().file_resolver().resolve(name))
    if not os.path.exists(path):
        raise FileNotFoundError(f"fabricfit BSDF: cannot find {name}")
    return path


def _load_map(props, key):
    """An EXR as a flat float array (row-major RGB) and its width and height."""
    pixels = np.array(mi.Bitmap(_resolve(props[key])), dtype=np.float32)
    h, w = pixels.shape[0], pixels.shape[1]
    return mi.Float(np.ascontiguousarray(pixels[:, :, :3]).ravel()), w, h


def _gather3(data, index, active):
    i = index * 3
    return mi.Vector3f(
        dr.gather(mi.Float, data, i, active),
        dr.gather(mi.Float, data, i + 1, active),
        dr.gather(mi.Float, data, i + 2, active),
    )


def _wrap(x, n):
    """x mod n for integer-valued floats, in [0, n)."""
    return mi.Int32(x - n * dr.floor(x / n))


def _normalize_or(v, fallback):
    l2 = dr.squared_norm(v)
    return dr.select(l2 > 1e-24, v * dr.rsqrt(dr.maximum(l2, 1e-30)), fallback)


def _one_minus_exp_neg(x):
    """1 - exp(-x) without cancellation for small x (float32)."""
    series = x * (1.0 - x * (0.5 - x / 6.0))
    return dr.select(x < 1e-3, series, 1.0 - dr.exp(-x))


class FabricBSDF(mi.BSDF):
    def __init__(self, props):
        mi.BSDF.__init__(self, props)
        self.texels_per_cell = int(props["texels_per_cell"])
        self.warps = int(props["warps"])
        self.wefts = int(props["wefts"])
        self.cell_j0 = int(props["cell_j0"])
        self.cell_k0 = int(props["cell_k0"])
        self.diffuse_blend = float(props["diffuse_blend"])
        self.optical_thickness = float(props["optical_thickness"])
        self.tile_normal, self.tile_w, self.tile_h = _load_map(props, "tile_normal")
        self.tile_tangent, _, _ = _load_map(props, "tile_tangent")
        self.cell_diffuse, self.cell_w, self.cell_h = _load_map(props, "cell_diffuse")
        self.cell_specular, _, _ = _load_map(props, "cell_specular")
        self.cell_yarn, _, _ = _load_map(props, "cell_yarn")
        n = self.texels_per_cell
        if (self.tile_w, self.tile_h) != (self.warps * n, self.wefts * n):
            raise ValueError("fabricfit BSDF: the tile's size does not match its repeat")
        flags = (
            mi.BSDFFlags.GlossyReflection
            | mi.BSDFFlags.DiffuseReflection
            | mi.BSDFFlags.FrontSide
            | mi.BSDFFlags.SpatiallyVarying
        )
        self.m_flags = flags
        self.m_components = [flags]

    def _lookup(self, si, active):
        """The frame and the material at the hit, from the tile and the cell maps."""
        u, v = si.uv.x, si.uv.y
        fj, fk = dr.floor(u), dr.floor(v)
        n = self.texels_per_cell
        sub_s = dr.clip(mi.Int32(dr.floor((u - fj) * n)), 0, n - 1)
        sub_t = dr.clip(mi.Int32(dr.floor((v - fk) * n)), 0, n - 1)
        col = _wrap(fj, self.warps) * n + sub_s
        row = _wrap(fk, self.wefts) * n + sub_t
        tile = row * self.tile_w + col
        normal = _gather3(self.tile_normal, tile, active)
        tangent = _gather3(self.tile_tangent, tile, active)
        cj = dr.clip(mi.Int32(fj) - self.cell_j0, 0, self.cell_w - 1)
        ck = dr.clip(mi.Int32(fk) - self.cell_k0, 0, self.cell_h - 1)
        cell = ck * self.cell_w + cj
        kd = _gather3(self.cell_diffuse, cell, active)
        ks = _gather3(self.cell_specular, cell, active)
        yarn = _gather3(self.cell_yarn, cell, active)
        k = yarn.y
        up = mi.Vector3f(0.0, 0.0, 1.0)
        normal = _normalize_or(mi.Vector3f(k * normal.x, k * normal.y, normal.z), up)
        tangent = _normalize_or(mi.Vector3f(tangent.x, tangent.y, k * tangent.z), tangent)
        return normal, tangent, kd, ks, yarn.x

    def _value(self, si, wi, active):
        """f_r cos(theta_i) for wi toward the light (local frame); wo = si.wi, the camera."""
        wo = si.wi
        ci, co = wi.z, wo.z
        active = active & (ci >= MIN_COSINE) & (co >= MIN_COSINE)
        normal, tangent, kd, ks, alpha = self._lookup(si, active)
        up = mi.Vector3f(0.0, 0.0, 1.0)
        h = _normalize_or(wi + wo, up)
        c = dr.dot(h, tangent)
        q = 1.0 - c * c + c * c / (alpha * alpha)
        d = 1.0 / (dr.pi * alpha * q * q)

        def sigma(w):
            cw = dr.dot(w, tangent)
            s2 = 1.0 - (1.0 - alpha * alpha) * cw * cw
            return dr.select(s2 < 1e-30, alpha, dr.sqrt(dr.maximum(s2, 1e-30)))

        denom = sigma(wi) * co + sigma(wo) * ci
        depth = self.optical_thickness * denom / (ci * co)
        absorbed = dr.select(depth > SATURATED_DEPTH, 1.0, _one_minus_exp_neg(depth))
        spec = d * absorbed / (4.0 * denom) * ci
        w = self.diffuse_blend
        diff = (w * dr.maximum(dr.dot(wi, normal), 0.0) + (1.0 - w) * ci) / dr.pi
        value = ks * spec + kd * diff
        return dr.select(active, mi.Color3f(value.x, value.y, value.z), mi.Color3f(0.0))

    def eval(self, ctx, si, wo, active=True):
        return self._value(si, wo, active)

    def pdf(self, ctx, si, wo, active=True):
        return dr.select(
            (si.wi.z > 0) & (wo.z > 0), mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0
        )

    def eval_pdf(self, ctx, si, wo, active=True):
        return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

    def sample(self, ctx, si, sample1, sample2, active=True):
        bs = mi.BSDFSample3f()
        bs.wo = mi.warp.square_to_cosine_hemisphere(sample2)
        bs.pdf = mi.warp.square_to_cosine_hemisphere_pdf(bs.wo)
        bs.eta = 1.0
        bs.sampled_type = mi.UInt32(+mi.BSDFFlags.GlossyReflection)
        bs.sampled_component = 0
        active = active & (si.wi.z > 0) & (bs.pdf > 0)
        value = self._value(si, bs.wo, active) / dr.maximum(bs.pdf, 1e-12)
        return bs, dr.select(active, value, mi.Color3f(0.0))

    def to_string(self):
        return f"FabricBSDF[{self.warps}x{self.wefts} repeat, {self.texels_per_cell} texels/cell]"


mi.register_bsdf("fabricfit", lambda props: FabricBSDF(props))
