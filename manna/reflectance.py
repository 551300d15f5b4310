"""MANNA: the lighting model and the VISA reflectance maps (paper sec. 3.3, 4).

Lightness (the L of HLS) of a surface with unit normal N, for channel c:

    L_c = ka + sum_lights color_c * (kd * max(N.L, 0) + ks * max(R.V, 0)^n)

with the specular term only where N.L > 0, R = 2(N.L)N - L, unit L and V,
clamped to [0, 1].  The reflectance map tabulates it for parallel light
and parallel view (V = +z in eye space, Figure 4) over the angles
a1 = arctan(xn/zn), a2 = arctan(yn/zn), each in (-90, 90) degrees, sampled
at the cell centres; entries are 12-bit lightness (visa.fixedpoint.RM_BITS).
White lights share one map; coloured lights need three (R, G, B).
"""
from __future__ import annotations

import numpy as np

from visa import fixedpoint as fx


class Lighting:
    """Eye-space lights and the material, as every shader sees them."""

    def __init__(self, cfg: dict, view: np.ndarray, material: dict | None = None, lights=None):
        """material, lights: an object's own (manna.objects); default the
        [scene] material and lights."""
        mat = cfg["scene"]["material"] if material is None else material
        self.ka, self.kd, self.ks = float(mat["ka"]), float(mat["kd"]), float(mat["ks"])
        self.shininess = float(mat["shininess"])
        dirs, cols = [], []
        for lt in (cfg["scene"]["lights"] if lights is None else lights):
            d = view[:3, :3] @ np.asarray(lt["direction"], np.float64)
            dirs.append(d / np.linalg.norm(d))
            cols.append(np.asarray(lt.get("color", [1.0, 1.0, 1.0]), np.float64))
        self.dirs = np.array(dirs, np.float64).reshape(-1, 3)
        self.colors = np.array(cols, np.float64).reshape(-1, 3)
        self.coloured = bool(len(cols)) and not np.all(self.colors == self.colors[:, :1])

    @property
    def material(self) -> np.ndarray:
        return np.array([self.ka, self.kd, self.ks, self.shininess])

    def key(self) -> tuple:
        """What a reflectance map depends on (for 'RM needs update')."""
        return (self.material.tobytes(), self.dirs.tobytes(), self.colors.tobytes())

    def lightness(self, n: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(..., 3) normals (any length) and unit view vectors -> (..., 3)
        lightness per channel R, G, B, clamped to [0, 1]."""
        nn = n / np.linalg.norm(n, axis=-1, keepdims=True)
        out = np.full(n.shape[:-1] + (3,), self.ka)
        for d, c in zip(self.dirs, self.colors):
            nl = nn @ d
            lit = nl > 0.0
            r = 2.0 * nl[..., None] * nn - d
            rv = np.maximum((r * v).sum(axis=-1), 0.0)
            spec = np.where(lit, self.ks * rv ** self.shininess, 0.0)
            term = self.kd * np.maximum(nl, 0.0) + spec
            out += term[..., None] * c
        return np.clip(out, 0.0, 1.0)


def cell_normals(rm_size: int) -> np.ndarray:
    """(rm_size, rm_size, 3) unit normals at the cell centres; [j, i] is
    a2 cell j (row), a1 cell i (column)."""
    a = ((np.arange(rm_size) + 0.5) / rm_size - 0.5) * np.pi
    t = np.tan(a)
    n = np.empty((rm_size, rm_size, 3))
    n[:, :, 0] = t[None, :]
    n[:, :, 1] = t[:, None]
    n[:, :, 2] = 1.0
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def reflectance_maps(lighting: Lighting, rm_size: int, entries: np.ndarray | None = None) -> np.ndarray:
    """The maps for parallel view: (C, rm_size, rm_size) uint16, C = 1 for
    white light, 3 for coloured light.  `entries` (bool mask) computes only
    those cells (the lazy map); the rest stay 0."""
    n = cell_normals(rm_size)
    v = np.array([0.0, 0.0, 1.0])
    if entries is None:
        lum = lighting.lightness(n, v)
    else:
        lum = np.zeros((rm_size, rm_size, 3))
        lum[entries] = lighting.lightness(n[entries], v)
    q = np.rint(lum * fx.RM_ONE).astype(np.uint16)
    if lighting.coloured:
        return np.ascontiguousarray(np.moveaxis(q, -1, 0))
    return np.ascontiguousarray(q[None, :, :, 0])


def lazy_entries(normals: np.ndarray, rm_size: int) -> np.ndarray:
    """The map cells a frame's triangles can address, for the lazy map.

    normals: (N, 3, 3) eye-space vertex normals of the triangles sent.
    The shader addresses cells of arctan(xn/zn), arctan(yn/zn) of normals
    interpolated across a triangle; a ratio of linear interpolants takes
    its extremes at the vertices, so each triangle's cells lie in the box
    spanned by its vertices' cells (with the rim clamp applied to each
    vertex as the shader applies it), widened by one cell for fixed-point
    rounding.  Returns a (rm_size, rm_size) bool mask [a2 row, a1 column].
    """
    mask = np.zeros((rm_size, rm_size), bool)
    if len(normals) == 0:
        return mask
    n = normals / np.maximum(np.abs(normals).max(axis=2, keepdims=True), 1e-300)
    xn, yn, zn = n[..., 0], n[..., 1], n[..., 2]
    zlo = np.maximum(np.abs(xn), np.abs(yn)) * np.tan(np.pi / (2 * rm_size))
    zc = np.maximum(zn, np.maximum(zlo, 1e-9))
    def cell(q):
        return np.clip(np.floor((np.arctan(q) / np.pi + 0.5) * rm_size), 0, rm_size - 1).astype(np.int64)
    ci, cj = cell(xn / zc), cell(yn / zc)
    i0 = np.clip(ci.min(axis=1) - 1, 0, rm_size - 1)
    i1 = np.clip(ci.max(axis=1) + 1, 0, rm_size - 1)
    j0 = np.clip(cj.min(axis=1) - 1, 0, rm_size - 1)
    j1 = np.clip(cj.max(axis=1) + 1, 0, rm_size - 1)
    # union of boxes: 2-D difference array, then cumulative sums
    d = np.zeros((rm_size + 1, rm_size + 1), np.int64)
    np.add.at(d, (j0, i0), 1)
    np.add.at(d, (j0, i1 + 1), -1)
    np.add.at(d, (j1 + 1, i0), -1)
    np.add.at(d, (j1 + 1, i1 + 1), 1)
    return np.cumsum(np.cumsum(d, axis=0), axis=1)[:rm_size, :rm_size] > 0
