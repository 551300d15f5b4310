"""The scene as configured, per frame: the single-mesh form's mesh (the
``[scene]`` section's file or built-in shape) and its model matrix
(``scene.transform``, then the spin of ``scene.spin_deg_per_frame`` about
the camera's up axis); the camera framing of ``camera.fit = "auto"`` (the
scene's bounds in view) and why a frame shows next to nothing.  Several
objects: manna.objects."""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .camera import fit_view, look_at, perspective, rotation_about
from .camerapath import camera_at
from .clip import PLANES
from .cull import facing_det, front_facing
from .mesh.load import load_mesh
from .mesh.shapes import BUILTIN_SCENES, make_builtin, make_builtin_fixed

#: tessellation of a built-in shape whose vertices stand for its bounds
#: when framing (they lie on the exact surface)
FIT_RESOLUTION = 48
#: sides of the polygon about the up axis that bounds a spinning scene
SPIN_SIDES = 32
#: the framed near and far planes: half the nearest depth, twice the
#: farthest (24-bit z keeps its precision for the scene)
FIT_NEAR, FIT_FAR = 0.5, 2.0


def calibration_camera(cfg: dict):
    """(view, projection) of the configured camera, before any stereo or
    look-around offset: what built-in scenes are sized for."""
    cam, d = cfg["camera"], cfg["display"]
    return (look_at(*camera_at(cfg, 0)),
            perspective(cam["fov_y"], d["width"] / d["height"], cam["near"], cam["far"]))


_MESH_CACHE: dict = {}


def mesh_file(path):
    """The mesh of a file, loaded once per process while the file is
    unchanged (the camera framing and the run read the same file)."""
    try:
        st = os.stat(path)
        key = (str(Path(path).resolve()), st.st_mtime_ns, st.st_size)
    except OSError:
        return load_mesh(path)           # raises the reader's MeshError
    if key not in _MESH_CACHE:
        mesh = load_mesh(path)
        _MESH_CACHE.clear()
        _MESH_CACHE[key] = mesh
    return _MESH_CACHE[key]


def load_scene_mesh(cfg: dict, view: np.ndarray, proj: np.ndarray):
    """The scene's mesh (file or built-in), in model coordinates."""
    sc_cfg = cfg["scene"]
    name = sc_cfg["mesh"]
    base = base_model(cfg)
    if name in BUILTIN_SCENES:
        return make_builtin(name, polygon_pixels=float(sc_cfg["polygon_pixels"]), view=view,
                            proj=proj, width=cfg["display"]["width"],
                            height=cfg["display"]["height"], model=base)
    return mesh_file(name)


def base_model(cfg: dict) -> np.ndarray:
    """scene.transform (identity when not set)."""
    t = cfg["scene"].get("transform")
    return np.eye(4) if t is None else np.asarray(t, np.float64)


def model_at(cfg: dict, frame: int) -> np.ndarray:
    """The model matrix of a frame: the base, then the spin about camera.up."""
    spin = float(cfg["scene"]["spin_deg_per_frame"])
    m = base_model(cfg)
    if spin:
        m = rotation_about(cfg["camera"]["up"], spin * frame) @ m
    return m


# --- framing -------------------------------------------------------------------

def scene_points(cfg: dict, mesh=None) -> np.ndarray:
    """World-space points whose hull holds everything the scene shows in
    any frame: the vertices of the mesh's triangles under scene.transform
    (a built-in shape: its vertices at FIT_RESOLUTION); a spinning scene:
    the rims of the prism about the up axis that its vertices sweep."""
    if mesh is None:
        name = cfg["scene"]["mesh"]
        mesh = (make_builtin_fixed(name, FIT_RESOLUTION) if name in BUILTIN_SCENES
                else mesh_file(name))
    used = np.zeros(len(mesh.positions), bool)
    used[mesh.faces.ravel()] = True
    p = mesh.positions[used]
    m = base_model(cfg)
    with np.errstate(all="ignore"):
        w = p @ m[3, :3] + m[3, 3]
        p = p @ m[:3, :3].T + m[:3, 3]
        if not np.all(w == 1.0):
            p = p / w[:, None]
        p = p[np.isfinite(p).all(axis=1)]
        if not len(p) or not float(cfg["scene"]["spin_deg_per_frame"]):
            return p
        a = np.asarray(cfg["camera"]["up"], np.float64)
        a = a / np.linalg.norm(a)
        h = p @ a
        rho = float(np.linalg.norm(p - h[:, None] * a, axis=1).max())
        e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(a, e1)
        t = 2.0 * np.pi * np.arange(SPIN_SIDES) / SPIN_SIDES
        r = rho / math.cos(math.pi / SPIN_SIDES)      # the polygon holds the circle
        ring = r * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2)
        return np.concatenate([ring + h.min() * a, ring + h.max() * a])


def framed_camera(cfg: dict, mesh=None, points=None) -> dict | None:
    """camera.fit = "auto": the camera that frames the scene's bounds along
    the configured view direction (camera.target - camera.eye) with the
    configured up vector and field of view: {eye, target, near, far,
    distance}; None when there is nothing to frame (no triangles, all in
    one spot) or the bounds are too large to project in float64.  points:
    the bounds' points (default scene_points; objects: manna.objects)."""
    cam, d = cfg["camera"], cfg["display"]
    direction = np.asarray(cam["target"], np.float64) - np.asarray(cam["eye"], np.float64)
    fit = fit_view(scene_points(cfg, mesh) if points is None else points, direction, cam["up"], float(cam["fov_y"]),
                   d["width"] / d["height"])
    if fit is None:
        return None
    eye, target, nearest, farthest = fit
    near, far = FIT_NEAR * nearest, FIT_FAR * farthest
    dist = float(np.linalg.norm(target - eye))
    vals = [*eye, *target, near, far, dist, 2.0 * far * near]
    if not (all(math.isfinite(v) for v in vals) and near > 0.0 and far > near):
        return None
    return {"eye": [float(x) for x in eye], "target": [float(x) for x in target],
            "near": float(near), "far": float(far), "distance": dist}


# --- what a frame shows ---------------------------------------------------------

def why_little(mesh, model, view, proj, width: int, height: int) -> tuple[str, str]:
    """Why a frame of the mesh draws nothing or next to nothing: (kind,
    one phrase); kind is empty, nonfinite, behind (the near plane),
    beyond (the far plane), outside (the view), culled (every triangle in
    view faces away), eye-plane or small (the pixels the triangles in view
    span)."""
    n = len(mesh.faces)
    if n == 0:
        return "empty", "the mesh has no triangles"
    mvp = np.asarray(proj, np.float64) @ np.asarray(view, np.float64) @ np.asarray(model, np.float64)
    with np.errstate(all="ignore"):
        clip = (mesh.positions @ mvp[:, :3].T + mvp[:, 3])[mesh.faces]      # (F, 3, 4)
        ok = np.isfinite(clip).all(axis=(1, 2))
        if not ok.any():
            return "nonfinite", f"all {n} triangles have non-finite coordinates"
        clip = clip[ok]
        out = {}
        for axis, sign in PLANES:        # all three vertices outside one plane
            out[(axis, sign)] = ((clip[..., 3] + sign * clip[..., axis]) < 0.0).all(axis=1)
        behind, beyond = out[(2, 1.0)], out[(2, -1.0)]
        aside = out[(0, 1.0)] | out[(0, -1.0)] | out[(1, 1.0)] | out[(1, -1.0)]
        inview = ~(behind | beyond | aside)
        if not inview.any():
            m = len(clip)
            if behind.all():
                return "behind", f"all {m} triangles are behind the near plane (or behind the eye)"
            if beyond.all():
                return "beyond", f"all {m} triangles are beyond the far plane"
            parts = [f"{int(k.sum())} {what}" for k, what in
                     ((behind, "behind the near plane"), (beyond, "beyond the far plane"),
                      (aside & ~behind & ~beyond, "beside the view")) if k.any()]
            return "outside", f"every triangle is outside the view ({', '.join(parts)})"
        seen = clip[inview]
        front = front_facing(seen)
        if not front.any():
            flat = int((facing_det(seen) == 0.0).sum())
            if flat == len(seen):
                return "culled", (f"all {flat} triangles in view have zero area on screen "
                                  f"(edge-on or degenerate)")
            return "culled", (f"every triangle in view faces away from the camera ({len(seen) - flat} "
                              f"back-face culled: seen from inside, or wound clockwise"
                              + (f"; {flat} of zero area" if flat else "") + ")")
        v = seen[front].reshape(-1, 4)
        v = v[v[:, 3] > 0.0]
        if not len(v):
            return "eye-plane", "the triangles in view cross the eye plane"
        x = (v[:, 0] / v[:, 3] + 1.0) * 0.5 * width
        y = (1.0 - v[:, 1] / v[:, 3]) * 0.5 * height
        wx = float(np.clip(x, 0, width).max() - np.clip(x, 0, width).min())
        wy = float(np.clip(y, 0, height).max() - np.clip(y, 0, height).min())
    return "small", (f"the {int(front.sum())} front-facing triangles in view span only "
            f"{wx:.1f} x {wy:.1f} pixels")
