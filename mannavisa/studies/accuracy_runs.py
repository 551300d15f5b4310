"""The accuracy study's machinery: the modeled hardware cost of each
shading method (the cost model: accuracy.py's opening comment), a
config's frames rendered through the emulator with their coverage and
depth (render_run, FrameSeries), hand-made window triangles, the error
against a reference run (compare_runs, method_error), the Pareto front
and the CSV rows."""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from manna.extend import extend
from manna.pipeline import shade_values
from manna.reflectance import Lighting, reflectance_maps
from manna.scene import calibration_camera, load_scene_mesh
from manna.setup import phong_side_data, setup
from manna.transform import Triangles
from visa import fixedpoint as fx
from visa.renderer import FastVisa
from visa.shading import METHODS

from ..output import write_csv
from ..provenance import CSV_COLUMNS, csv_fields
from ..system.driver import FrameDriver
from . import metrics as mt


# --------------------------------------------------------------------------
# the cost table

#: per pixel / scanline / polygon / vertex, common to every method
COMMON = {"pixel": 3,        # PCC z add, Z-filter compare, HLS->RGB lookup
          "polygon": 100,    # edges, spans, z plane, packing
          "vertex": 43}      # 4x4 position (28) + 3x3 normal (15) transform


def modeled_cost(method: str, st: dict, n_lights: int, local_viewer: bool) -> dict:
    """Modeled operations of one frame from its stats (pixels_generated,
    scanlines, parameter_sets, mesh_vertices, rm_entries_computed and the
    subdivision counts).  Returns the breakdown and the total ``ops``."""
    c = METHODS[method].cost
    L = max(int(n_lights), 1)
    lv = 1 if local_viewer else 0        # only methods with a *_local cost pay for it
    P = st.get("pixels_generated", 0)
    S = st.get("scanlines", 0)
    T = st.get("parameter_sets", 0)
    V = st.get("mesh_vertices", 0)
    out = {
        "pixel_ops": P * (COMMON["pixel"] + c.get("pixel", 0) + L * c.get("pixel_light", 0)
                          + lv * c.get("pixel_local", 0)),
        "scanline_ops": S * (c.get("scanline", 0) + L * c.get("scanline_light", 0)),
        "polygon_ops": T * (COMMON["polygon"] + c.get("polygon", 0) + L * c.get("polygon_light", 0)),
        "vertex_ops": V * COMMON["vertex"] + 3 * T * (c.get("vertex", 0) + L * c.get("vertex_light", 0)
                                                     + lv * c.get("vertex_local", 0)),
        "rm_ops": st.get("rm_entries_computed", 0) * L * c.get("rm_entry_light", 0),
        "subdiv_ops": (st.get("subdiv_new_vertices", 0) * c.get("new_vertex", 0)
                       + st.get("subdiv_faces_out", 0) * c.get("face_out", 0)),
    }
    out["ops"] = int(sum(out.values()))
    return out


def cost_table_markdown() -> str:
    """The cost table as Markdown (docs/accuracy.md)."""
    rows = ["| method | per pixel | per vertex / polygon |", "|---|---|---|"]
    for m in METHODS.values():
        pp = m.cost.get("pixel", 0) + m.cost.get("pixel_light", 0)
        rows.append(f"| {m.name} | {pp} ops: {m.cost_text[0]} | {m.cost_text[1]} |")
    return "\n".join(rows)


# --------------------------------------------------------------------------
# rendering harness

@dataclass
class Frame:
    image: np.ndarray          # (H, W, 3) uint8
    coverage: np.ndarray       # (H, W) bool: written this frame
    stats: dict
    wall_s: float


@dataclass
class FrameSeries:
    """The frames of one method's run (render_run)."""
    cfg: dict
    frames: list = field(default_factory=list)
    mesh: object = None


def with_settings(cfg: dict, **sets) -> dict:
    """Copy of a resolved config with 'section.key' = value settings
    (pass them as section__key=value)."""
    out = copy.deepcopy(cfg)
    for k, v in sets.items():
        sec, key = k.split("__", 1)
        out[sec][key] = v
    return out


def scene_mesh(cfg: dict):
    view0, proj0 = calibration_camera(cfg)
    return load_scene_mesh(cfg, view0, proj0)


def render_run(cfg: dict, frames: int = 1, mesh=None, depth: list | None = None) -> FrameSeries:
    """Render `frames` frames of the config's first channel with its
    shading method (system.driver, reflectance maps only for a method that
    reads them, never lazy); per frame the image, the coverage mask, stats
    with the modeled cost, wall.  depth: a list that receives each
    frame's z where covered (for the blended reference)."""
    drv = FrameDriver(cfg, mesh, channels=1, rm="if-used", lazy=False, coverage=True)
    method = cfg["visa"]["shading"]
    n_lights = len(drv.scene.lightings[drv.chans[0].name].dirs)
    run = FrameSeries(cfg, [], drv.mesh)
    for f in range(frames):
        cf, = drv.frame(f)
        st, out = cf.stats, cf.out
        st["mesh_vertices"] = int(drv.mesh.n_vertices + st.get("subdiv_new_vertices", 0))
        st["link_bytes"] = int(out.packed.size)
        st["record_bytes"] = int(out.packed.shape[1]) if out.packed.ndim == 2 else 0
        st.update(modeled_cost(method, st, n_lights, bool(cfg["visa"]["local_viewer"])))
        run.frames.append(Frame(cf.image, cf.coverage, st, st["wall_s"]))
        if depth is not None:
            depth.append(cf.depth)
    return run


def window_parameter_sets(cfg: dict, win: np.ndarray, normals: np.ndarray, eye: np.ndarray | None = None,
                          method: str | None = None, lighting=None):
    """Set up window-space triangles as the node's setup stage does (and
    extend them for fast Phong / polar angle) without rendering.

    win (N, 3, 4): x, y (down), depth, 1/w; normals (N, 3, 3) eye-space;
    eye (N, 3, 3) eye-space positions (default: 1/w-consistent points on
    z = -1 / w, only the local viewer uses them).  Returns (packed rows,
    phong side data or None, stats); stats["keep"] indexes the input.
    """
    method = METHODS[method or cfg["visa"]["shading"]]
    lt = lighting if lighting is not None else Lighting(cfg, np.eye(4))
    win = np.asarray(win, np.float64)
    normals = np.asarray(normals, np.float64)
    if eye is None:
        eye = np.zeros(win.shape[:2] + (3,))
        w = 1.0 / win[:, :, 3]
        eye[:, :, 0] = (win[:, :, 0] / cfg["display"]["width"] - 0.5) * w
        eye[:, :, 1] = (0.5 - win[:, :, 1] / cfg["display"]["height"]) * w
        eye[:, :, 2] = -w
    tris = Triangles(np.zeros(win.shape[:2] + (4,)), eye, normals, np.arange(len(win)))
    lv = bool(cfg["visa"]["local_viewer"])
    shade = shade_values(method, tris, lt, lv)
    w, h = int(cfg["display"]["width"]), int(cfg["display"]["height"])
    layout = cfg["visa"]["paramset_layout"]
    packed, keep, st = setup(win, shade, width=w, height=h, mode=method.name,
                             hue_deg=float(cfg["scene"]["hue"]), saturation=float(cfg["scene"]["saturation"]),
                             coloured=lt.coloured, layout=layout)
    side = None
    if method.side_data:
        side = phong_side_data(win[keep], eye[keep], normals[keep])
    if method.extension is not None:
        packed, est = extend(method.extension, packed, win[keep], normals[keep], eye[keep], lt, lv, layout)
        st.update(est)
    st["parameter_sets"] = int(len(packed))
    st["keep"] = keep
    st["packed"] = packed
    return packed, side, st


def render_window_triangles(cfg: dict, win: np.ndarray, normals: np.ndarray, eye: np.ndarray | None = None,
                            method: str | None = None, lighting=None, renderer=None, maps=None):
    """Set up and render window-space triangles directly (tests, probes).

    Arguments as window_parameter_sets.  Renders one frame and returns
    (renderer, stats); stats["image"] is the frame, stats["coverage"] the
    pixels it wrote, renderer.zf.zmem its z.
    """
    method = METHODS[method or cfg["visa"]["shading"]]
    lt = lighting if lighting is not None else Lighting(cfg, np.eye(4))
    packed, side, st = window_parameter_sets(cfg, win, normals, eye, method.name, lt)
    w, h = int(cfg["display"]["width"]), int(cfg["display"]["height"])
    vr = renderer if renderer is not None else FastVisa(cfg, lt)
    if method.uses_rm:
        vr.load_rm(0, maps if maps is not None else reflectance_maps(lt, int(cfg["visa"]["rm_size"])))
    vr.begin_frame()
    vr.render(packed, side)
    st["coverage"] = (vr.zf.fcm == vr.zf.fc).reshape(h, w).copy()
    st.update(vr.end_frame())
    st["image"] = vr.image().copy()
    return vr, st


def compare_runs(ref: FrameSeries, test: FrameSeries, flip: bool = True) -> list[dict]:
    """Per frame metrics of test against ref."""
    return [mt.compare(a.image, b.image, a.coverage, b.coverage, flip=flip)
            for a, b in zip(ref.frames, test.frames)]


def method_error(cfg: dict, method: str, ref_cfg: dict | None = None, frames: int = 1,
                 flip: bool = False, mesh=None, **sets) -> dict:
    """Mean metrics of `method` (with settings) against phong on the same
    frames; `ref_cfg` defaults to cfg with shading = phong."""
    mesh = mesh if mesh is not None else scene_mesh(cfg)
    rc = ref_cfg if ref_cfg is not None else with_settings(cfg, visa__shading="phong")
    ref = render_run(rc, frames, mesh)
    test = render_run(with_settings(cfg, visa__shading=method, **sets), frames, mesh)
    m = compare_runs(ref, test, flip)
    return _mean_metrics(m) | {"ops": float(np.mean([f.stats["ops"] for f in test.frames]))}


def _mean_metrics(ms: list[dict]) -> dict:
    out = {}
    for k in ("psnr", "flip", "displacement", "covered", "coverage_diff"):
        v = np.array([m[k] for m in ms], np.float64)
        out[k] = float(np.mean(v)) if len(v) else math.nan
    return out


def box4(img: np.ndarray) -> np.ndarray:
    """Mean of each 4 x 4 block (the screen-door mask's period), uint8 RGB."""
    h, w = (img.shape[0] // 4) * 4, (img.shape[1] // 4) * 4
    b = img[:h, :w].astype(np.float64).reshape(h // 4, 4, w // 4, 4, 3).mean(axis=(1, 3))
    return np.rint(b).astype(np.uint8)


def box4_mask(cov: np.ndarray) -> np.ndarray:
    """The 4 x 4 blocks wholly covered."""
    h, w = (cov.shape[0] // 4) * 4, (cov.shape[1] // 4) * 4
    return cov[:h, :w].reshape(h // 4, 4, w // 4, 4).all(axis=(1, 3))


def _min_wall(run: FrameSeries, cfg: dict, frames: int, mesh, budget_s: float = 1.0, repeats: int = 3):
    """Emulator wall time is noisy on a shared machine: a cheap point is
    rendered again (up to `repeats` times in all) and each frame keeps the
    fastest of its wall times."""
    for _ in range(repeats - 1):
        if sum(f.wall_s for f in run.frames) > budget_s:
            return
        again = render_run(cfg, frames, mesh)
        for a, b in zip(run.frames, again.frames):
            a.wall_s = min(a.wall_s, b.wall_s)


def _fmt(v):
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf"
        return f"{v:.6g}"
    return v


def _write_csv(path: Path, rows: list[dict], cols, cfg: dict):
    """rows as CSV, each with the provenance columns (version, commit, the
    study's resolved config: a row's own columns say what it changed)."""
    prov = csv_fields(cfg)
    write_csv(path, list(cols) + list(CSV_COLUMNS), [{**r, **prov} for r in rows], cell=_fmt,
              lineterminator="\n")


# --------------------------------------------------------------------------
# stability helpers (tests/test_stability_*.py)

def garbage_pixels(image: np.ndarray, coverage: np.ndarray, cfg: dict, method: str | None = None) -> int:
    """Pixels no correct rendering can produce: a covered pixel whose RGB
    is no entry of the HLS->RGB table row of the object's colour (every
    method but the float phong reference goes through that table), or an
    uncovered pixel that is not the background."""
    method = method or cfg["visa"]["shading"]
    bg = np.rint(np.asarray(cfg["display"]["background"], np.float64) * 255).astype(np.uint8)
    bad = int((~coverage & (image != bg).any(axis=2)).sum())
    if method != "phong" and coverage.any():
        ok = mt.valid_pixels(image, coverage, float(cfg["scene"]["hue"]), float(cfg["scene"]["saturation"]))
        bad += int((~ok).sum())
    return bad


def z_resolution(depth, near: float, far: float):
    """Eye-space depth step of one 24-bit z LSB at `depth` (perspective
    z: window z = (1 + (f + n)/(f - n) - 2 f n / ((f - n) d)) / 2, times
    Z_FAR): (f - n) d^2 / (f n Z_FAR).  Surfaces closer than about one
    step at that depth can z-fight; > 2 steps apart always resolve."""
    d = np.asarray(depth, np.float64)
    return (far - near) * d * d / (far * near * fx.Z_FAR)

def pareto(costs, errors) -> np.ndarray:
    """Bool mask of the points no other point beats in both (lower cost,
    lower error; ties kept)."""
    c = np.asarray(costs, np.float64)
    e = np.asarray(errors, np.float64)
    keep = np.ones(len(c), bool)
    for i in range(len(c)):
        dom = (c <= c[i]) & (e <= e[i]) & ((c < c[i]) | (e < e[i]))
        keep[i] = not dom.any()
    return keep
