"""Checks that span several keys (CHECKS): the camera and its path, the
objects, the views and units, the decomposition and the textures; each
fn(cfg, explicit) -> None or (keys, message)."""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from manna import camerapath
from visa.errors import TextureError
from visa.texture import TextureMemory, height_of, image_of

from .constraints import _fmt
from .schema import TEXTURE_SCHEMA


# --- cross-key checks: fn(cfg, explicit) -> None | (keys, message) -----------

def _view_problem(eye, target, up, names=("camera.eye", "camera.target", "camera.up")):
    """The reason eye, target, up make no camera (look_at), or None."""
    d = [t - e for t, e in zip(target, eye)]
    nd = math.hypot(*d)
    if eye == target or not nd > 0.0 or not math.isfinite(nd):
        return (f"{names[0]} and {names[1]} must differ, got {_fmt(list(eye))} and {_fmt(list(target))}")
    f = [x / nd for x in d]
    s = math.hypot(f[1] * up[2] - f[2] * up[1], f[2] * up[0] - f[0] * up[2], f[0] * up[1] - f[1] * up[0])
    if not (s > 1e-12 and s > 1e-9 * math.hypot(*up)):
        return (f"{names[2]}: must not be parallel to the view direction "
                f"({names[1]} - {names[0]}), got up {_fmt(list(up))}")
    return None


def _check_camera(cfg: dict, explicit: set[str]):
    cam = cfg["camera"]
    if not cam["far"] > cam["near"]:
        return (("camera.far", "camera.near"),
                f"camera.far: must be greater than camera.near ({_fmt(cam['near'])}), got {_fmt(cam['far'])}")
    bad = _view_problem(cam["eye"], cam["target"], cam["up"])
    if bad:
        return (("camera.up", "camera.eye", "camera.target"), bad)
    return None


def _increasing(keys, path: str):
    """Key frames strictly increasing: the message naming the first that
    is not, or None."""
    for i in range(1, len(keys)):
        a, b = keys[i - 1]["frame"], keys[i]["frame"]
        if b <= a:
            how = "repeats" if b == a else "comes before"
            return (f"{path}[{i}].frame: {how} {path}[{i - 1}].frame ({a}); "
                    f"keys must have strictly increasing frames, got {b}")
    return None


def _check_camera_keys(cfg: dict, explicit: set[str]):
    keys = cfg["camera"]["keys"]
    if not keys:
        return None
    for k in ("camera.eye", "camera.target", "camera.up"):
        if k in explicit:
            return ((k, "camera.keys"), f"{k}: not used with [[camera.keys]] (each key gives "
                                        "its eye, target and up)")
    bad = _increasing(keys, "camera.keys")
    if bad:
        return (("camera.keys",), bad)
    for i, k in enumerate(keys):
        p = f"camera.keys[{i}]"
        bad = _view_problem(k["eye"], k["target"], k["up"], (f"{p}.eye", f"{p}.target", f"{p}.up"))
        if bad:
            return (("camera.keys",), bad)
    # every frame between the first and the last key must give a camera
    frames, vals = camerapath.key_arrays(keys)
    for a in range(int(frames[0]), int(frames[-1]) + 1, 65536):
        f = np.arange(a, min(a + 65536, int(frames[-1]) + 1))
        v = camerapath.interpolate(frames, vals, f)
        d = v[:, 1] - v[:, 0]
        nd = np.linalg.norm(d, axis=1)
        s = np.linalg.norm(np.cross(d / np.where(nd > 0, nd, 1.0)[:, None], v[:, 2]), axis=1)
        ok = (nd > 1e-12) & (s > 1e-9)
        if not ok.all():
            j = int(np.argmin(ok))
            i = int(np.searchsorted(frames, f[j], side="right")) - 1
            return (("camera.keys",), f"camera.keys[{i}]..[{i + 1}]: the path between them passes "
                                      f"through its target or looks along up at frame {int(f[j])}")
    return None


#: [scene] keys of the single-mesh form, which [[scene.objects]] replaces
SINGLE_MESH_KEYS = ("scene.mesh", "scene.hue", "scene.saturation", "scene.transform",
                    "scene.spin_deg_per_frame", "scene.material.ka", "scene.material.kd",
                    "scene.material.ks", "scene.material.shininess",
                    *(f"scene.{k}" for k in TEXTURE_SCHEMA))


def _check_objects(cfg: dict, explicit: set[str]):
    objs = cfg["scene"]["objects"]
    if not objs:
        return None
    for k in SINGLE_MESH_KEYS:
        if k in explicit:
            return ((k, "scene.objects"), f"{k}: not used with [[scene.objects]] (give each object "
                                          f"its own {k.split('.', 1)[1]})")
    for i, o in enumerate(objs):
        bad = _increasing(o["keys"], f"scene.objects[{i}].keys")
        if bad:
            return (("scene.objects",), bad)
        for j, k in enumerate(o["keys"]):
            m = np.asarray(k["transform"], np.float64)
            p = f"scene.objects[{i}].keys[{j}].transform"
            if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
                return (("scene.objects",), f"{p}: must be affine (last row [0, 0, 0, 1]), "
                                            f"got last row {_fmt(list(m[3]))}")
            if not abs(np.linalg.det(m[:3, :3])) > 1e-12:
                return (("scene.objects",), f"{p}: must be invertible (its 3x3 part is singular)")
    if cfg["visa"]["shading"] == "fast-phong":
        # one extension record width per stream: as many lights everywhere
        n = {len(cfg["scene"]["lights"] if o["lights"] is None else o["lights"]) for o in objs}
        if len(n) > 1:
            return (("scene.objects", "visa.shading"),
                    "visa.shading: fast-phong needs the same number of lights on every object "
                    f"(its extension record holds one coefficient set per light), got {sorted(n)}")
    return None


CHANNELS = {"mono": (1, 1), "stereo": (2, 2), "look-around": (2, 4)}
DEFAULT_CHANNELS = {"mono": 1, "stereo": 2, "look-around": 4}


def _check_view_channels(cfg: dict, explicit: set[str]):
    sysc = cfg["system"]
    out = sysc["output"]
    if "system.channels" not in explicit:
        sysc["channels"] = DEFAULT_CHANNELS[out]
        return None
    lo, hi = CHANNELS[out]
    n = sysc["channels"]
    if not lo <= n <= hi:
        need = (f"{lo} channel" + "s" * (lo != 1)) if lo == hi else f"{lo}..{hi} channels"
        return (("system.channels", "system.output"),
                f"system.channels: output '{out}' needs {need}, got {n}")
    return None


#: VISAs per view (views: 1 mono, 2 stereo) a decomposition can split a
#: view over; tiles: the screen regions' grid (columns, rows)
TILE_GRID = {2: (2, 1), 3: (3, 1), 4: (2, 2)}


def decomposition_layout(cfg: dict) -> tuple[int, int]:
    """(views, VISAs per view) of the resolved config."""
    sysc = cfg["system"]
    if sysc["decomposition"] == "channels":
        return int(sysc["channels"]), 1
    views = CHANNELS[sysc["output"]][0]
    return views, int(sysc["channels"]) // views


def _check_decomposition(cfg: dict, explicit: set[str]):
    sysc = cfg["system"]
    dec, out, n = sysc["decomposition"], sysc["output"], int(sysc["channels"])
    if dec == "channels":
        return None
    keys = ("system.decomposition", "system.channels", "system.output")
    if out == "look-around":
        return (keys, f"system.decomposition: {dec} splits mono or stereo views over several VISA; "
                      "look-around's channels are views of their own (use channels)")
    views = CHANNELS[out][0]
    if n < 2 * views or n % views:
        need = "2..4 VISA" if views == 1 else "4 VISA (two per eye)"
        return (keys, f"system.decomposition: {dec} with output '{out}' needs {need} in "
                      f"system.channels, got {n}")
    cols, rows = TILE_GRID[n // views]
    w, h = int(cfg["display"]["width"]), int(cfg["display"]["height"])
    if dec == "tiles" and (w < cols or h < rows):
        return (("system.decomposition", "display.width", "display.height"),
                f"system.decomposition: tiles of {cols} x {rows} regions need a display of at least "
                f"{cols} x {rows} pixels, got {w} x {h}")
    return None


def _check_channels(cfg: dict, explicit: set[str]):
    if cfg["system"]["decomposition"] != "channels":
        if "system.channels" not in explicit:
            cfg["system"]["channels"] = DEFAULT_CHANNELS[cfg["system"]["output"]]
        return _check_decomposition(cfg, explicit)
    return _check_view_channels(cfg, explicit)


def _check_textures(cfg: dict, explicit: set[str]):
    """Texture files readable PNGs of at least 1x1, the shading able to
    take them, the texture memory large enough (visa.texture)."""
    sc = cfg["scene"]
    objs = sc["objects"] or [sc]
    shading_ = cfg["visa"]["shading"]
    for i, o in enumerate(objs):
        pre = f"scene.objects[{i}]." if sc["objects"] else "scene."
        where = ("scene.objects",) if sc["objects"] else ()
        for k, read in (("texture", image_of), ("bump", height_of)):
            if o.get(k):
                if shading_ in ("fast-phong", "polar-angle", "dirty-phong"):
                    return (where + ("visa.shading", pre + k),
                            f"{pre}{k}: visa.shading {shading_} takes no texture (its parameter sets carry "
                            "another extension record or are subdivided); use reflectance-map, gouraud "
                            "or phong")
                try:
                    read(o[k])
                except TextureError as e:
                    return (where + (pre + k,), f"{pre}{k}: {e}")
        if o.get("bump") and shading_ != "reflectance-map":
            return (where + ("visa.shading", pre + "bump"),
                    f"{pre}bump: bump mapping tilts the reflectance map's address: it needs visa.shading "
                    f"reflectance-map, got {shading_}")
    if cfg["system"].get("setup") == "dedicated" and any(o.get("texture") or o.get("bump") for o in objs):
        return (("system.setup",), "system.setup: the dedicated setup processor takes no textured "
                                   "objects (its vertex records carry no texture coordinates)")
    try:
        TextureMemory(cfg)
    except TextureError as e:
        return (("visa.texture_memory_kb",), str(e))
    return None


CHECKS: list[Callable[[dict, set[str]], Any]] = [_check_camera, _check_camera_keys, _check_objects,
                                                  _check_channels, _check_textures]


