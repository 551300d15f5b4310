"""MANNA's texture setup: the texture record behind each parameter set of a
textured scene (visa.texture.RECORD; widths in visa.fixedpoint).

Per triangle: texture coordinates at its (clipped) vertices, from the
barycentric coordinates of each vertex in its source face (eye space, so
the clipper needs to carry nothing); q = (1/w) / max(1/w) over the three
vertices; integer offsets u_off = floor(min u), v_off = floor(min v);
then the screen-space planes of q, s = (u - u_off) q, t = (v - v_off) q
(affine: q = 1, s = u - u_off, t = v - v_off) at the parameter set's plane
reference, the centre of pixel (xref, y0), with their x and y
increments, rounded to the record's fixed point and saturated (counted
in ``tex_saturated``).  Vectorised numpy; ``texture_record_scalar`` is the
same for one triangle in plain Python (tests hold the two together).
"""
from __future__ import annotations

import math

import numpy as np

from visa import extension, paramset
from visa import fixedpoint as fx
from visa.texture import NO_TEXTURE, RECORD, RTYPE_TEXTURE

from .setup import screen_plane


def vertex_uv(eye: np.ndarray, source: np.ndarray, mesh, mv: np.ndarray) -> np.ndarray:
    """(M, 3, 2) texture coordinates at the vertices of triangles whose eye
    positions are eye (M, 3, 3), cut from mesh faces source (M,), the mesh
    under model-view mv: barycentric in the source face's eye triangle."""
    m = len(source)
    if m == 0:
        return np.zeros((0, 3, 2))
    p = mesh.positions[mesh.faces[source]]                 # (M, 3, 3) model space
    e = p @ mv[:3, :3].T + mv[:3, 3]
    a, b, c = e[:, 0], e[:, 1], e[:, 2]
    v0, v1 = b - a, c - a
    d00 = (v0 * v0).sum(-1)
    d01 = (v0 * v1).sum(-1)
    d11 = (v1 * v1).sum(-1)
    den = d00 * d11 - d01 * d01
    ok = den > 0
    den = np.where(ok, den, 1.0)
    v2 = eye - a[:, None, :]                               # (M, 3, 3)
    d20 = (v2 * v0[:, None, :]).sum(-1)
    d21 = (v2 * v1[:, None, :]).sum(-1)
    bb = (d11[:, None] * d20 - d01[:, None] * d21) / den[:, None]
    bc = (d00[:, None] * d21 - d01[:, None] * d20) / den[:, None]
    ba = 1.0 - bb - bc
    # a degenerate source face: its corners' coordinates as they are
    eye3 = np.broadcast_to(np.eye(3), (m, 3, 3))
    bary = np.where(ok[:, None, None], np.stack([ba, bb, bc], axis=-1), eye3)
    uv = mesh.uv[source]                                   # (M, 3, 2)
    return np.einsum("mvk,mkc->mvc", bary, uv)


def _sat(v, bits, count):
    lo, hi = fx.sat_range(bits)
    over = (v < lo) | (v > hi)
    count[0] += int(over.sum())
    return np.clip(v, lo, hi)


def texture_records(packed: np.ndarray, win: np.ndarray, uv: np.ndarray | None, tex_id: int,
                    layout: str, affine: bool = False) -> tuple[np.ndarray, dict]:
    """Texture records (M, 48) uint8 for the parameter sets packed (M, rs)
    of triangles with window coordinates win (M, 3, 4) and vertex texture
    coordinates uv (M, 3, 2) (None with tex_id NO_TEXTURE: an empty record)."""
    m = len(packed)
    rec = np.zeros(m, RECORD)
    rec["rtype"] = RTYPE_TEXTURE
    rec["tex"] = tex_id
    count = [0]
    if m and tex_id != NO_TEXTURE:
        f = paramset.unpack_fast(packed, layout, check=False)
        xs = np.rint(win[:, :, 0] * fx.SUBPIXEL) / fx.SUBPIXEL
        ys = np.rint(win[:, :, 1] * fx.SUBPIXEL) / fx.SUBPIXEL
        lo_, hi_ = fx.sat_range(fx.TEX_OFF_BITS)
        off = np.clip(np.floor(uv.min(axis=1)), lo_, hi_)          # (M, 2)
        rel = uv - off[:, None, :]
        if affine:
            q = np.ones((m, 3))
        else:
            iw = win[:, :, 3]
            q = iw / iw.max(axis=1, keepdims=True)
        vals = np.stack([q, rel[:, :, 0] * q, rel[:, :, 1] * q], axis=-1)   # (M, 3, 3)
        v0, dx, dy = screen_plane(xs, ys, vals)
        cx = f["xref"] + 0.5 - xs[:, 0]
        cy = f["y0"] + 0.5 - ys[:, 0]
        ref = v0 + dx * cx[:, None] + dy * cy[:, None]
        scale = np.array([1 << fx.TEX_Q_FRAC_BITS, 1 << fx.TEX_ST_FRAC_BITS, 1 << fx.TEX_ST_FRAC_BITS],
                         np.float64)
        with np.errstate(invalid="ignore", over="ignore"):
            for name, val in (("qst", ref), ("dx", dx), ("dy", dy)):
                v = np.nan_to_num(val * scale, nan=0.0, posinf=2.0 ** 40, neginf=-2.0 ** 40)
                rec[name] = _sat(np.rint(v).astype(np.int64), fx.TEX_REG_BITS, count)
        rec["uoff"] = off[:, 0].astype(np.int64)
        rec["voff"] = off[:, 1].astype(np.int64)
    return extension.finish(rec), {"tex_saturated": count[0], "ext_record_bytes": RECORD.itemsize}


def texture_record_scalar(xref: int, y0: int, win, uv, affine: bool = False) -> dict:
    """One triangle's record fields (Python ints) the plain way: the
    reference of texture_records."""
    xs = [round(float(win[i][0]) * fx.SUBPIXEL) / fx.SUBPIXEL for i in range(3)]
    ys = [round(float(win[i][1]) * fx.SUBPIXEL) / fx.SUBPIXEL for i in range(3)]
    lo_, hi_ = fx.sat_range(fx.TEX_OFF_BITS)
    off = [min(max(math.floor(min(float(uv[i][c]) for i in range(3))), lo_), hi_) for c in range(2)]
    iw = [float(win[i][3]) for i in range(3)]
    q = [1.0] * 3 if affine else [w / max(iw) for w in iw]
    vals = [[q[i], (float(uv[i][0]) - off[0]) * q[i], (float(uv[i][1]) - off[1]) * q[i]] for i in range(3)]
    x1, y1 = xs[1] - xs[0], ys[1] - ys[0]
    x2, y2 = xs[2] - xs[0], ys[2] - ys[0]
    d = x1 * y2 - x2 * y1
    d = 1.0 if d == 0 else d
    out = {"qst": [], "dx": [], "dy": [], "uoff": int(off[0]), "voff": int(off[1])}
    lo, hi = fx.sat_range(fx.TEX_REG_BITS)
    for c in range(3):
        f1, f2 = vals[1][c] - vals[0][c], vals[2][c] - vals[0][c]
        a = (f1 * y2 - f2 * y1) / d
        b = (f2 * x1 - f1 * x2) / d
        r = vals[0][c] + a * (xref + 0.5 - xs[0]) + b * (y0 + 0.5 - ys[0])
        sc = float(1 << (fx.TEX_Q_FRAC_BITS if c == 0 else fx.TEX_ST_FRAC_BITS))
        for name, v in (("qst", r), ("dx", a), ("dy", b)):
            out[name].append(min(max(int(np.rint(v * sc)), lo), hi))
    return out
