"""Built-in procedural scenes: UV sphere, torus, nine spheres, tessellated
to a target on-screen polygon size (``[scene] polygon_pixels``)."""
from __future__ import annotations

import math

import numpy as np

from ..camera import window_coords
from ..errors import MeshError
from .mesh import Mesh

BUILTIN_SCENES = ("sphere", "torus", "spheres")

_TORUS_R, _TORUS_r = 1.0, 0.35
_SPHERES_RADIUS, _SPHERES_SPACING = 0.3, 0.8
_MAX_TRIANGLES = 4_000_000
_MIN_RES = 3


def _uv_sphere(n: int, radius=1.0, center=(0.0, 0.0, 0.0)):
    """UV sphere, poles on +-y, n stacks x 2n slices: 4n(n-1) triangles."""
    m = 2 * n
    theta = np.pi * np.arange(1, n) / n        # polar angle of the rings
    phi = 2 * np.pi * np.arange(m) / m
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    ring = np.stack([st * np.sin(phi), np.broadcast_to(ct, (n - 1, m)),
                     st * np.cos(phi)], axis=-1).reshape(-1, 3)
    nrm = np.concatenate([[[0.0, 1.0, 0.0]], ring, [[0.0, -1.0, 0.0]]])
    top, bot = 0, 1 + (n - 1) * m

    def rv(i, j):  # ring i (0 = nearest the top), slice j (wraps)
        return 1 + i * m + (j % m)

    def tc(i, j):  # texture coordinates of ring i (-1 top pole, n - 1 bottom), slice j (unwrapped)
        return np.stack([np.asarray(j, np.float64) / m,
                         np.broadcast_to(1.0 - (np.asarray(i, np.float64) + 1) / n, np.shape(j))], axis=-1)

    j = np.arange(m)
    faces = [np.stack([np.full(m, top), rv(0, j), rv(0, j + 1)], axis=1)]
    uv = [np.stack([tc(-1, j + 0.5), tc(0, j), tc(0, j + 1)], axis=1)]
    if n > 2:
        i, jj = np.meshgrid(np.arange(n - 2), j, indexing="ij")
        i, jj = i.ravel(), jj.ravel()
        a, b, c, d = rv(i, jj), rv(i + 1, jj), rv(i + 1, jj + 1), rv(i, jj + 1)
        faces += [np.stack([a, b, c], axis=1), np.stack([a, c, d], axis=1)]
        ta, tb, tc_, td = tc(i, jj), tc(i + 1, jj), tc(i + 1, jj + 1), tc(i, jj + 1)
        uv += [np.stack([ta, tb, tc_], axis=1), np.stack([ta, tc_, td], axis=1)]
    faces.append(np.stack([np.full(m, bot), rv(n - 2, j + 1), rv(n - 2, j)], axis=1))
    uv.append(np.stack([tc(n - 1, j + 0.5), tc(n - 2, j + 1), tc(n - 2, j)], axis=1))
    pos = nrm * radius + np.asarray(center, dtype=np.float64)
    return pos, nrm.copy(), np.concatenate(faces), np.concatenate(uv)


def _torus(n: int):
    """Torus about the y axis; n tube segments, ~n/0.35 around the ring."""
    nu = max(_MIN_RES, int(round(n * _TORUS_R / _TORUS_r)))  # near-square quads
    nv = n
    u = 2 * np.pi * np.arange(nu) / nu   # around the y axis
    v = 2 * np.pi * np.arange(nv) / nv   # around the tube
    U, V = np.meshgrid(u, v, indexing="ij")
    nrm = np.stack([np.cos(V) * np.sin(U), np.sin(V), np.cos(V) * np.cos(U)], axis=-1)
    centre = np.stack([np.sin(U), np.zeros_like(U), np.cos(U)], axis=-1) * _TORUS_R
    pos = (centre + _TORUS_r * nrm).reshape(-1, 3)
    nrm = nrm.reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    i, j = i.ravel(), j.ravel()

    def vid(a, b):
        return (a % nu) * nv + (b % nv)

    a, b, c, d = vid(i, j), vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])

    def tc(a_, b_):     # (around the y axis, around the tube), unwrapped
        return np.stack([a_ / nu, b_ / nv], axis=-1).astype(np.float64)
    ta, tb, tc_, td = tc(i, j), tc(i + 1, j), tc(i + 1, j + 1), tc(i, j + 1)
    uv = np.concatenate([np.stack([ta, tb, tc_], 1), np.stack([ta, tc_, td], 1)])
    return pos, nrm, faces, uv


def _triangles_at(name: str, n: int) -> int:
    if name == "sphere":
        return 4 * n * (n - 1)
    if name == "spheres":
        return 9 * 4 * n * (n - 1)
    return 2 * n * max(_MIN_RES, int(round(n * _TORUS_R / _TORUS_r)))


def _max_resolution(name: str) -> int:
    lo, hi = _MIN_RES, 1 << 16
    while lo < hi:  # largest n whose triangle count fits the cap
        mid = (lo + hi + 1) // 2
        if _triangles_at(name, mid) <= _MAX_TRIANGLES:
            lo = mid
        else:
            hi = mid - 1
    return lo


def _check_name(name: str):
    if name not in BUILTIN_SCENES:
        raise MeshError(f"unknown built-in scene {name!r} (choose one of {', '.join(BUILTIN_SCENES)})")


def make_builtin_fixed(name: str, resolution: int) -> Mesh:
    """A built-in shape at a given tessellation (clamped to the allowed range)."""
    _check_name(name)
    n = int(min(max(int(resolution), _MIN_RES), _max_resolution(name)))
    if name == "sphere":
        pos, nrm, faces, uv = _uv_sphere(n)
    elif name == "torus":
        pos, nrm, faces, uv = _torus(n)
    else:
        parts = []
        off = 0
        for y in (-1, 0, 1):
            for x in (-1, 0, 1):
                p, q, f, t = _uv_sphere(n, _SPHERES_RADIUS,
                                        (x * _SPHERES_SPACING, y * _SPHERES_SPACING, 0.0))
                parts.append((p, q, f + off, t))
                off += len(p)
        pos = np.concatenate([p[0] for p in parts])
        nrm = np.concatenate([p[1] for p in parts])
        faces = np.concatenate([p[2] for p in parts])
        uv = np.concatenate([p[3] for p in parts])
    # texture coordinates per corner (sphere: longitude / 360 deg, latitude
    # from the bottom pole; torus: around the axis, around the tube)
    return Mesh(pos, nrm, faces.astype(np.int32), name, uv)


def mean_visible_area(mesh: Mesh, mvp, width: int, height: int) -> tuple[float, int]:
    """Mean window-space area (pixels) of front-facing on-screen triangles.

    Counts triangles with all vertices in front of the eye (w > 0) and the
    centroid inside the viewport.  Returns (mean area, count).
    """
    if mesh.n_faces == 0:
        return 0.0, 0
    mvp = np.asarray(mvp, dtype=np.float64)
    clip = mesh.positions @ mvp[:, :3].T + mvp[:, 3]
    w = clip[:, 3]
    front = w > 0
    win = window_coords(np.where(front[:, None], clip, 1.0), width, height)
    f = mesh.faces
    ok = front[f].all(axis=1)
    x, y = win[:, 0][f], win[:, 1][f]
    # y points down, so counter-clockwise-in-OpenGL faces have negative area
    area = -0.5 * ((x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0])
                   - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0]))
    cx, cy = x.mean(axis=1), y.mean(axis=1)
    ok &= (area > 0) & (cx >= 0) & (cx < width) & (cy >= 0) & (cy < height)
    cnt = int(ok.sum())
    return (float(area[ok].mean()) if cnt else 0.0), cnt


#: the tessellation make_builtin chose, by (shape, target, mvp, viewport):
#: the search measures up to six meshes; a process that frames the same
#: shape the same way again (the ranks' frames, a study's points, the tests)
#: builds only the one it chose
_CHOSEN: dict = {}
_CHOSEN_MAX = 64


def make_builtin(name: str, *, polygon_pixels: float, view, proj, width: int, height: int,
                 model=None) -> Mesh:
    """A built-in shape tessellated so its visible triangles average polygon_pixels.

    The mesh is returned in object space; ``model`` (default identity)
    is only used to measure the on-screen size.
    """
    _check_name(name)
    if not (polygon_pixels > 0 and math.isfinite(polygon_pixels)):
        raise ValueError(f"polygon_pixels must be a positive number, got {polygon_pixels!r}")
    mvp = np.asarray(proj, np.float64) @ np.asarray(view, np.float64)
    if model is not None:
        mvp = mvp @ np.asarray(model, np.float64)
    key = (name, float(polygon_pixels), mvp.tobytes(), int(width), int(height))
    n = _CHOSEN.get(key)
    if n is not None:
        return make_builtin_fixed(name, n)
    mesh, n = _search(name, polygon_pixels, mvp, width, height)
    if len(_CHOSEN) >= _CHOSEN_MAX:
        _CHOSEN.clear()
    _CHOSEN[key] = n
    return mesh


def _search(name: str, polygon_pixels: float, mvp, width: int, height: int) -> tuple[Mesh, int]:
    """make_builtin's search: the mesh and its resolution."""
    n_max = _max_resolution(name)
    n = 24
    best, best_n, best_err = None, None, math.inf
    tried = set()
    for _ in range(6):
        n = int(min(max(n, _MIN_RES), n_max))
        if n in tried:
            break
        tried.add(n)
        mesh = make_builtin_fixed(name, n)
        area, cnt = mean_visible_area(mesh, mvp, width, height)
        if cnt == 0:  # nothing on screen: no basis for calibrating
            return (best, best_n) if best is not None else (mesh, n)
        err = abs(area - polygon_pixels) / polygon_pixels
        if err < best_err:
            best, best_n, best_err = mesh, n, err
        if err < 0.01:
            break
        # triangle area scales as 1/n^2
        n = int(round(n * math.sqrt(area / polygon_pixels)))
    return best, best_n
