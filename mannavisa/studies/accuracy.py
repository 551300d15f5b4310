"""Speed against accuracy: the shading methods' modeled hardware cost, their
error against exact Phong, the study behind ``mannavisa study accuracy``
and the paper's Figure 7.  docs/accuracy.md explains the results.

Modeled hardware cost
---------------------
Operations per frame, every operation weighted 1 (an addition, a
multiplication, a divide, a square root, a table lookup and a memory
access alike), the way the paper counts them (sec. 1: "5 additions and one
memory access", "about 500 floating point operations per vertex").  What
every method does the same (the XYZ pipeline: PCC z, Z-filter; the
HLS->RGB table; the frame-buffer write; geometry transform, clip, and the
parameter set's edge and z setup) is counted once per pixel / polygon /
vertex with the common rates below so that methods that change the
polygon count (dirty Phong) pay for it; what differs is each method's
``cost`` in the registry (visa.shading):

* ``pixel`` (+ ``pixel_light`` per light, + ``pixel_local`` with
  [visa] local_viewer): the RGB pipeline per pixel generated;
* ``scanline`` (+ ``scanline_light``): the normal (or coefficient)
  initializer per scanline;
* ``polygon`` (+ ``polygon_light``): setup per parameter set;
* ``vertex`` (+ ``vertex_light`` + ``vertex_local``): lighting per vertex;
* ``rm_entry_light``: per reflectance-map entry computed and light;
* ``new_vertex``, ``face_out``: subdivision (dirty Phong).

Link bytes per frame are reported separately (parameter sets x their
size, visa.extension.paramset_size).
"""
from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from manna.camera import look_at
from manna.channels import channels
from manna.camerapath import camera_at
from manna.extend import extend
from manna.mesh.shapes import make_builtin
from manna.objects import Scene, SceneObject, build_scene
from manna.pipeline import geometry, shade_values
from manna.reflectance import Lighting, reflectance_maps
from manna.scene import calibration_camera, load_scene_mesh
from manna.setup import phong_side_data, setup
from manna.texsetup import vertex_uv
from manna.transform import Triangles
from visa import fixedpoint as fx
from visa.hls import hls_to_rgb, to_u8
from visa.renderer import VisaRenderer
from visa.shading import METHODS
from visa.texture import checker

from ..output import write_csv
from ..provenance import CSV_COLUMNS, csv_fields
from ..system.driver import FrameDriver
from ..system.frames import RunScene
from . import metrics as mt
from .charts import chart_envelope, chart_figure7, chart_pareto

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
    vr = renderer if renderer is not None else VisaRenderer(cfg, lt)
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


# --------------------------------------------------------------------------
# the study

@dataclass(frozen=True)
class Point:
    method: str
    knob: str
    sets: tuple = ()          # ((section__key, value), ...)


def study_points(cfg: dict) -> list[Point]:
    """The sweep: RM sizes and arctan bits, dirty-Phong budgets, fast
    Phong, polar angle, Gouraud and the phong reference itself."""
    pts = [Point("phong", "reference")]
    ab = int(cfg["visa"]["atan_bits"])
    for n in (45, 90, 180, 360, 720):
        pts.append(Point("reflectance-map", f"rm_size={n} atan_bits={ab}",
                         (("visa__rm_size", n), ("visa__atan_bits", ab))))
    for b in (6, 8, 10, 12):
        if b != ab:
            pts.append(Point("reflectance-map", f"rm_size=180 atan_bits={b}",
                             (("visa__rm_size", 180), ("visa__atan_bits", b))))
    for px in (16.0, 8.0, 4.0, 2.0):
        pts.append(Point("dirty-phong", f"budget={px:g}px", (("visa__dirty_phong_pixels", px),)))
    pts += [Point("fast-phong", "-"), Point("polar-angle", "-"), Point("gouraud", "-")]
    return pts


COLUMNS = ("viewer", "method", "knob", "psnr_db", "flip", "displacement_px", "psnr_box4_db", "hw_ops_per_frame",
           "link_bytes_per_frame", "wall_s_per_frame", "parameter_sets", "pixels", "pareto_hw",
           "pareto_wall")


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


def _warmup(cfg: dict):
    """Compile / load every kernel once on a tiny frame (so wall times do
    not include numba's JIT)."""
    small = with_settings(cfg, display__width=48, display__height=40)
    small["scene"]["mesh"] = "sphere"
    mesh = scene_mesh(small)
    for m in METHODS:
        render_run(with_settings(small, visa__shading=m), 1, mesh)


def run_study(cfg: dict, out_dir, frames: int = 1, progress: bool = False, viewers=("local", "infinite"),
              points=None, figure7_size: int = 256, envelope: bool = True, flip: bool = True) -> dict:
    """The accuracy study; writes results.csv, results-frames.csv,
    pareto.png, figure7.png/.csv and (envelope) envelope.csv/.png."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # a walk-through: the RM is recomputed every frame (the paper's worst
    # case), so its cost per frame does not depend on the number of frames
    cfg = with_settings(cfg, system__output="mono", system__channels=1, system__rm_every_frame=True)
    pts = list(points) if points is not None else study_points(cfg)
    flip = flip and mt.flip_available()
    if not flip:
        print("mannavisa: note: the FLIP column is empty: " + mt.FLIP_INSTALL)
    _warmup(cfg)
    mesh = scene_mesh(cfg)
    todo = [(v, p) for v in viewers for p in pts]
    bar = None
    if progress:
        bar = tqdm(total=len(todo) + len(viewers) + (3 if figure7_size else 0) + (1 if envelope else 0),
                   desc="accuracy", unit="point")
    rows, frame_rows = [], []
    for viewer in viewers:
        vcfg = with_settings(cfg, visa__local_viewer=(viewer == "local"))
        rcfg = with_settings(vcfg, visa__shading="phong")
        ref = render_run(rcfg, frames, mesh)
        _min_wall(ref, rcfg, frames, mesh)
        for p in pts:
            if bar is not None:
                bar.set_postfix_str(f"{viewer} {p.method} {p.knob}")
            if p.method == "phong":
                run = ref
                ms = [dict(psnr=math.inf, flip=0.0, displacement=0.0, covered=int(f.coverage.sum()),
                           coverage_diff=0) for f in ref.frames]
            else:
                pcfg = with_settings(vcfg, visa__shading=p.method, **dict(p.sets))
                run = render_run(pcfg, frames, mesh)
                ms = compare_runs(ref, run, flip)
                _min_wall(run, pcfg, frames, mesh)
            for fi, (m, fr) in enumerate(zip(ms, run.frames)):
                frame_rows.append({"viewer": viewer, "method": p.method, "knob": p.knob, "frame": fi,
                                   "psnr_db": m["psnr"], "flip": m["flip"],
                                   "displacement_px": m["displacement"], "hw_ops": fr.stats["ops"],
                                   "link_bytes": fr.stats["link_bytes"], "wall_s": fr.wall_s,
                                   "coverage_diff": m["coverage_diff"]})
            mm = _mean_metrics(ms)
            st = [f.stats for f in run.frames]
            rows.append({
                "viewer": viewer, "method": p.method, "knob": p.knob,
                "psnr_db": mm["psnr"], "flip": mm["flip"], "displacement_px": mm["displacement"],
                "hw_ops_per_frame": float(np.mean([s["ops"] for s in st])),
                "link_bytes_per_frame": float(np.mean([s["link_bytes"] for s in st])),
                "wall_s_per_frame": float(np.mean([f.wall_s for f in run.frames])),
                "parameter_sets": float(np.mean([s["parameter_sets"] for s in st])),
                "pixels": float(np.mean([s["pixels_generated"] for s in st])),
            })
            if bar is not None:
                bar.update(1)
        # transparency: the screen door against blended phong
        for r in transparency_rows(vcfg, frames, flip, mesh):
            r["viewer"] = viewer
            rows.append(r)
        # texture: its own front (the texture unit's methods against each other)
        for r in texture_rows(vcfg, frames, flip) + bump_rows(vcfg, frames, flip):
            r["viewer"] = viewer
            rows.append(r)
        if bar is not None:
            bar.update(1)
    for viewer in viewers:
        sel = [r for r in rows if r["viewer"] == viewer and r["method"] not in ("screen-door", "texture", "bump")]
        err = [(-r["psnr_db"] if math.isfinite(r["psnr_db"]) else -1e9) for r in sel]
        for key, col in (("hw_ops_per_frame", "pareto_hw"), ("wall_s_per_frame", "pareto_wall")):
            front = pareto([r[key] for r in sel], err)
            for r, f in zip(sel, front):
                r[col] = bool(f)
    _write_csv(out / "results.csv", rows, COLUMNS, cfg)
    _write_csv(out / "results-frames.csv", frame_rows, list(frame_rows[0]) if frame_rows else [], cfg)
    chart_pareto([r for r in rows if r["method"] not in ("texture", "bump")], out / "pareto.png", viewers)
    # the texture unit's methods, each pair on its own front against its own float64 reference
    chart_pareto([r for r in rows if r["method"] == "texture"], out / "pareto-texture.png", viewers)
    chart_pareto([r for r in rows if r["method"] == "bump"], out / "pareto-bump.png", viewers)
    result = {"rows": rows}
    if figure7_size:
        result["figure7"] = figure7(cfg, out, size=figure7_size, bar=bar)
    if envelope:
        result["envelope"] = envelope_sweeps(cfg, out)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return result


# --------------------------------------------------------------------------
# transparency: the screen door against alpha blending

#: transparency of the sphere the study adds when the config has none
STUDY_TRANSPARENCY = 0.5


def transparency_scene(cfg: dict, mesh=None) -> Scene:
    """The study's scene with a transparent object: the config's own
    objects when one of them is transparent, else its scene plus a
    half-transparent sphere between it and the eye, off to one side
    (radius 0.18 of the eye's distance to the target, centred 0.4 of the
    way from the target to the eye and 0.12 of it to the right)."""
    view, proj = calibration_camera(cfg)
    objs = cfg["scene"].get("objects") or []
    if any(o["transparency"] > 0 for o in objs):
        return build_scene(cfg, view, proj)
    base = build_scene(cfg, view, proj, mesh=mesh)
    eye, target, up = (np.asarray(v, np.float64) for v in camera_at(cfg, 0))
    d = eye - target
    dist = float(np.linalg.norm(d))
    right = look_at(eye, target, up)[0, :3]
    t = np.eye(4) * 0.18 * dist
    t[3, 3] = 1.0
    t[:3, 3] = target + 0.4 * d + 0.12 * dist * right
    sc, dsp = cfg["scene"], cfg["display"]
    sphere = make_builtin("sphere", polygon_pixels=float(sc["polygon_pixels"]), view=view, proj=proj,
                          width=dsp["width"], height=dsp["height"], model=t)
    first = base.objects[0]
    extra = SceneObject(len(base.objects), sphere, (first.hue + 180.0) % 360.0, first.saturation,
                        dict(first.material), STUDY_TRANSPARENCY, first.lights, t)
    return Scene(base.objects + [extra])


def blended_reference(cfg: dict, scene: Scene, frames: int = 1) -> list:
    """The exact-Phong reference of a scene with transparent objects, per
    frame (image, coverage): every object rendered alone on the float64
    Phong path (z-buffered within itself: each object shows its nearest
    surface; drawn opaque, no screen door), then at every pixel the objects that cover it sorted by
    depth and alpha-blended front to back over the background, with alpha
    = 1 - transparency."""
    pc = with_settings(cfg, visa__shading="phong")
    layers = []
    for o in scene.objects:
        zs: list = []
        run = render_run(pc, frames, Scene([dataclasses.replace(o, transparency=0.0)]), depth=zs)
        layers.append((1.0 - o.transparency, run, zs))
    bg = np.asarray(cfg["display"]["background"], np.float64) * 255.0
    out = []
    for f in range(frames):
        cov = np.stack([run.frames[f].coverage for _, run, _ in layers])          # (O, H, W)
        z = np.stack([np.where(run.frames[f].coverage, zs[f], np.iinfo(np.int64).max).astype(np.int64)
                      for _, run, zs in layers])
        col = np.stack([run.frames[f].image.astype(np.float64) for _, run, _ in layers])
        alpha = np.array([a for a, _, _ in layers])[:, None, None] * cov
        order = np.argsort(z, axis=0, kind="stable")           # nearest first
        acc = np.zeros(col.shape[1:])
        keep = np.ones(cov.shape[1:])                           # transmittance so far
        for k in range(len(layers)):
            idx = order[k]
            a = np.take_along_axis(alpha, idx[None], 0)[0]
            c = np.take_along_axis(col, idx[None, :, :, None], 0)[0]
            acc += (keep * a)[..., None] * c
            keep *= 1.0 - a
        acc += keep[..., None] * bg
        out.append((np.clip(np.rint(acc), 0, 255).astype(np.uint8), cov.any(axis=0)))
    return out


def transparency_rows(cfg: dict, frames: int = 1, flip: bool = False, mesh=None) -> list[dict]:
    """The screen door (visa.screendoor) against the blended reference, on
    the reflectance-map path and on the float Phong path (whose difference
    is the screen door's alone): PSNR, FLIP and displacement over the
    pixels any object covers, and the screen-door render's modeled cost
    and wall time, as rows of the study."""
    scene = transparency_scene(cfg, mesh)
    ref = blended_reference(cfg, scene, frames)
    level = max(o.transparency for o in scene.objects)
    rows = []
    for method in ("reflectance-map", "phong"):
        pcfg = with_settings(cfg, visa__shading=method)
        run = render_run(pcfg, frames, scene)
        _min_wall(run, pcfg, frames, scene)
        ms = [mt.compare(r_img, fr.image, r_cov, r_cov, flip=flip) for (r_img, r_cov), fr in zip(ref, run.frames)]
        mm = _mean_metrics(ms)
        # seen from afar: both averaged over the mask's 4 x 4 period
        box = [mt.psnr(box4(r_img), box4(fr.image), box4_mask(r_cov))
               for (r_img, r_cov), fr in zip(ref, run.frames)]
        st = [f.stats for f in run.frames]
        rows.append({
            "method": "screen-door", "knob": f"{method} transparency={level:g}",
            "psnr_db": mm["psnr"], "flip": mm["flip"], "displacement_px": mm["displacement"],
            "psnr_box4_db": float(np.mean(box)),
            "hw_ops_per_frame": float(np.mean([s["ops"] for s in st])),
            "link_bytes_per_frame": float(np.mean([s["link_bytes"] for s in st])),
            "wall_s_per_frame": float(np.mean([f.wall_s for f in run.frames])),
            "parameter_sets": float(np.mean([s["parameter_sets"] for s in st])),
            "pixels": float(np.mean([s["pixels_generated"] for s in st])),
            "pareto_hw": False, "pareto_wall": False})
    return rows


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
# Figure 7: RM against exact (local-viewer) Phong at close range

FIGURE7_ANGLES = (11.0, 30.0, 50.0)
FIGURE7_FILL = 0.8     # the sphere's image radius / the frame's half height


def visual_angle_camera(angle_deg: float, fill: float = FIGURE7_FILL) -> dict:
    """Camera settings at which a unit sphere at the origin subtends
    angle_deg: distance 1 / sin(angle / 2), and fov_y such that the
    sphere's image radius is `fill` of the frame's half height."""
    a = math.radians(angle_deg) / 2.0
    d = 1.0 / math.sin(a)
    fov = 2.0 * math.degrees(math.atan(math.tan(a) / fill))
    return {"eye": [0.0, 0.0, d], "target": [0.0, 0.0, 0.0], "fov_y": fov,
            "near": 0.5 * (d - 1.0), "far": d + 2.0}


def visual_angle_cfg(cfg: dict, angle_deg: float, size: int = 256, shading: str = "reflectance-map",
                     polygon_pixels: float = 8.0) -> dict:
    c = copy.deepcopy(cfg)
    c["camera"].update(visual_angle_camera(angle_deg))
    c["camera"]["up"] = [0.0, 1.0, 0.0]
    c["display"]["width"] = c["display"]["height"] = int(size)
    c["scene"]["mesh"] = "sphere"
    c["scene"]["transform"] = None
    c["scene"]["spin_deg_per_frame"] = 0.0
    c["scene"]["polygon_pixels"] = float(polygon_pixels)
    c["system"]["output"] = "mono"
    c["system"]["channels"] = 1
    c["visa"]["shading"] = shading
    c["visa"]["local_viewer"] = True
    return c


def visual_angle_errors(cfg: dict, angles=FIGURE7_ANGLES, size: int = 256, method: str = "reflectance-map",
                        flip: bool = False, keep_images: bool = False) -> list[dict]:
    """Per visual angle: the method against local-viewer phong."""
    res = []
    for a in angles:
        c = visual_angle_cfg(cfg, a, size, method)
        mesh = scene_mesh(c)
        ref = render_run(with_settings(c, visa__shading="phong"), 1, mesh)
        test = render_run(c, 1, mesh)
        m = compare_runs(ref, test, flip)[0]
        r = {"angle_deg": a, "distance": c["camera"]["eye"][2], "fov_y": c["camera"]["fov_y"],
             "psnr_db": m["psnr"], "flip": m["flip"], "displacement_px": m["displacement"],
             "highlight_ref": mt.highlight_centroid(ref.frames[0].image, ref.frames[0].coverage),
             "highlight_test": mt.highlight_centroid(test.frames[0].image, test.frames[0].coverage)}
        if keep_images:
            r["ref_image"], r["test_image"] = ref.frames[0].image, test.frames[0].image
        res.append(r)
    return res


def figure7(cfg: dict, out_dir, size: int = 256, angles=FIGURE7_ANGLES, bar=None, name="figure7") -> list[dict]:
    """DIR/figure7.png: exact local-viewer Phong (top) and RM-based Phong
    (bottom) of a unit sphere at visual angles 11, 30, 50 degrees, the
    measured highlight displacement under each; DIR/figure7.csv."""
    flip = mt.flip_available()
    res = []
    for a in angles:
        res += visual_angle_errors(cfg, (a,), size, flip=flip, keep_images=True)
        if bar is not None:
            bar.update(1)
    chart_figure7(res, Path(out_dir) / f"{name}.png", flip)
    rows = [{k: v for k, v in r.items() if not k.endswith("_image") and not k.startswith("highlight")}
            for r in res]
    _write_csv(Path(out_dir) / f"{name}.csv", rows,
               ("angle_deg", "distance", "fov_y", "psnr_db", "flip", "displacement_px"), cfg)
    return rows


# --------------------------------------------------------------------------
# envelopes (docs/accuracy.md; the stability tests use the same functions)

def polygon_size_cfg(cfg: dict, polygon_pixels: float, size=(320, 256), shininess: float | None = None) -> dict:
    c = copy.deepcopy(cfg)
    c["display"]["width"], c["display"]["height"] = int(size[0]), int(size[1])
    c["scene"]["mesh"] = "sphere"
    c["scene"]["polygon_pixels"] = float(polygon_pixels)
    c["scene"]["spin_deg_per_frame"] = 0.0
    c["system"]["output"] = "mono"
    c["system"]["channels"] = 1
    c["visa"]["local_viewer"] = False
    if shininess is not None:
        c["scene"]["material"]["shininess"] = float(shininess)
    return c


def polygon_size_sweep(cfg: dict, sizes=(15, 60, 240, 960),
                       methods=("fast-phong", "polar-angle", "gouraud", "reflectance-map"),
                       size=(320, 256)) -> list[dict]:
    """Error against phong (viewer at infinity) as the polygons grow."""
    out = []
    for pp in sizes:
        c = polygon_size_cfg(cfg, pp, size)
        mesh = scene_mesh(c)
        ref = render_run(with_settings(c, visa__shading="phong"), 1, mesh)
        for m in methods:
            run = render_run(with_settings(c, visa__shading=m), 1, mesh)
            r = compare_runs(ref, run, flip=False)[0]
            out.append({"sweep": "polygon_pixels", "x": pp, "method": m, "psnr_db": r["psnr"],
                        "displacement_px": r["displacement"],
                        "peak_deficit": peak_lightness(ref.frames[0]) - peak_lightness(run.frames[0]),
                        "saturated": run.frames[0].stats.get("fast_phong_saturated", 0)})
    return out


def peak_lightness(fr: Frame) -> float:
    lum = mt.lightness(fr.image)
    return float(lum[fr.coverage].max()) if fr.coverage.any() else 0.0


def highlight_halfwidth_deg(shininess: float) -> float:
    """Angle by which the *normal* may turn before (R.V)^n halves: R turns
    twice as fast, so half of arccos(2^(-1/n))."""
    if shininess <= 0:
        return 90.0
    return math.degrees(math.acos(2.0 ** (-1.0 / shininess))) / 2.0


def rm_cell_deg(rm_size: int) -> float:
    """Width of one reflectance-map cell, degrees of a1 / a2."""
    return 180.0 / rm_size


def rm_undersampled(shininess: float, rm_size: int) -> bool:
    """Detection: the highlight (its full width at half maximum, in normal
    angle) is narrower than two map cells, so cell-centre sampling can
    shrink, square off or miss it."""
    return 2.0 * highlight_halfwidth_deg(shininess) < 2.0 * rm_cell_deg(rm_size)


def rm_peak_bound(shininess: float, rm_size: int, ks: float) -> float:
    """Bound on the lightness lost at the highlight peak by cell-centre
    sampling: the normal may be half a cell diagonal from a cell centre,
    the reflected vector twice that from the peak direction."""
    d = math.radians(rm_cell_deg(rm_size)) * math.sqrt(2.0) / 2.0
    return ks * (1.0 - math.cos(min(2.0 * d, math.pi / 2)) ** shininess)


def shininess_sweep(cfg: dict, shininesses=(8, 32, 128, 512, 2048), rm_sizes=(45, 90, 180, 720),
                    size=(320, 256)) -> list[dict]:
    """RM against phong (viewer at infinity) as the highlight narrows; the
    material is set to kd = ks = 0.4 so that the peak is not clipped at 1."""
    out = []
    for n in shininesses:
        c = polygon_size_cfg(cfg, 8.0, size, shininess=n)
        c["scene"]["material"]["kd"] = c["scene"]["material"]["ks"] = 0.4
        mesh = scene_mesh(c)
        ref = render_run(with_settings(c, visa__shading="phong"), 1, mesh)
        for rs in rm_sizes:
            run = render_run(with_settings(c, visa__shading="reflectance-map", visa__rm_size=rs), 1, mesh)
            r = compare_runs(ref, run, flip=False)[0]
            out.append({"sweep": "shininess", "x": n, "method": "reflectance-map", "knob": f"rm_size={rs}",
                        "psnr_db": r["psnr"], "displacement_px": r["displacement"],
                        "peak_deficit": peak_lightness(ref.frames[0]) - peak_lightness(run.frames[0]),
                        "undersampled": rm_undersampled(n, rs),
                        "bound": rm_peak_bound(n, rs, c["scene"]["material"]["ks"])})
    return out


def envelope_sweeps(cfg: dict, out_dir=None) -> list[dict]:
    """Polygon size, shininess and visual angle sweeps; envelope.csv/.png."""
    rows = polygon_size_sweep(cfg) + shininess_sweep(cfg)
    for r in visual_angle_errors(cfg, size=160):
        rows.append({"sweep": "visual_angle", "x": r["angle_deg"], "method": "reflectance-map",
                     "psnr_db": r["psnr_db"], "displacement_px": r["displacement_px"]})
    if out_dir is not None:
        _write_csv(Path(out_dir) / "envelope.csv", rows,
                   ("sweep", "x", "method", "knob", "psnr_db", "displacement_px", "peak_deficit",
                    "undersampled", "bound", "saturated"), cfg)
        chart_envelope(rows, Path(out_dir) / "envelope.png")
    return rows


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


# --------------------------------------------------------------------------
# texture (visa.texture): affine against perspective-correct, nearest
# against bilinear, on their own error-against-cost front

#: modeled operations of the texture unit, per textured pixel and per
#: parameter set (added to the shading method's; every operation 1):
#: per pixel the planes (perspective q, s, t: 3 adds; affine s, t: 2), the
#: divides (perspective 2, affine 0), the fetches (nearest 1, bilinear 4),
#: the blend (bilinear: 2 weights, 3 channels x (4 mul + 3 add) = 23),
#: modulate 3; per parameter set the setup of the planes (perspective
#: 3 planes, affine 2, each ~12: 2 differences, 2 products, 1 divide and the
#: reference point, twice) and the record's 12 words.
TEXTURE_COST = {("perspective", "pixel"): 3 + 2 + 3, ("affine", "pixel"): 2 + 3,
                ("nearest", "pixel"): 1, ("bilinear", "pixel"): 4 + 23,
                ("perspective", "polygon"): 3 * 12 + 12, ("affine", "polygon"): 2 * 12 + 12}
#: the study's texture: the built-in checker, repeated 4 x 2 over the sphere
TEXTURE_REPEAT = 4.0
TEXTURE_KNOBS = (("perspective", "nearest"), ("perspective", "bilinear"), ("affine", "nearest"),
                 ("affine", "bilinear"))


def texture_ops(interp: str, filt: str, textured_pixels: int, psets: int) -> int:
    return int(textured_pixels * (TEXTURE_COST[(interp, "pixel")] + TEXTURE_COST[(filt, "pixel")])
               + psets * TEXTURE_COST[(interp, "polygon")])


def reference_uv(cfg: dict, scene: Scene, frame: int = 0):
    """Float64 texture coordinates at every pixel centre of channel 0's
    frame: the scene's front-facing triangles rasterised in window space
    (the centre inside, nearest screen-linear depth), u, v interpolated
    perspective-correct from the vertices (barycentrics / w).  Returns
    (uv (H, W, 2), covered (H, W))."""
    uv, _, cov = reference_raster(cfg, scene, frame)
    return uv, cov


def reference_raster(cfg: dict, scene: Scene, frame: int = 0):
    """reference_uv and the eye-space normal (not unit), interpolated the
    same way: (uv (H, W, 2), normal (H, W, 3), covered (H, W))."""
    w, h = int(cfg["display"]["width"]), int(cfg["display"]["height"])
    name = channels(cfg)[0].name
    ch = RunScene(cfg).state(frame).chan(name)       # the frame's camera (a path's included)
    view, proj = ch.view, ch.proj
    zbuf = np.full((h, w), np.inf)
    uvimg = np.zeros((h, w, 2))
    nimg = np.zeros((h, w, 3))
    nimg[:, :, 2] = 1.0
    for o, model in zip(scene.objects, scene.models(cfg, frame)):
        tris, win, _ = geometry(o.mesh, model, view, proj, w, h)
        uv = vertex_uv(tris.eye, tris.source, o.mesh, view @ model)
        for k in range(len(win)):
            x, y, z, iw = win[k, :, 0], win[k, :, 1], win[k, :, 2], win[k, :, 3]
            area = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0])
            if not area < 0:                 # back-facing or degenerate (y-down window)
                continue
            x0, x1 = max(int(np.floor(x.min())), 0), min(int(np.ceil(x.max())), w)
            y0, y1 = max(int(np.floor(y.min())), 0), min(int(np.ceil(y.max())), h)
            if x0 >= x1 or y0 >= y1:
                continue
            px, py = np.meshgrid(np.arange(x0, x1) + 0.5, np.arange(y0, y1) + 0.5)
            b1 = ((px - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (py - y[0])) / area
            b2 = ((x[1] - x[0]) * (py - y[0]) - (px - x[0]) * (y[1] - y[0])) / area
            b0 = 1.0 - b1 - b2
            inside = (b0 >= 0) & (b1 >= 0) & (b2 >= 0)
            zz = b0 * z[0] + b1 * z[1] + b2 * z[2]
            sub = zbuf[y0:y1, x0:x1]
            win_ = inside & (zz < sub)
            if not win_.any():
                continue
            p0, p1, p2 = b0 * iw[0], b1 * iw[1], b2 * iw[2]
            s = p0 + p1 + p2
            for c in range(2):
                val = (p0 * uv[k, 0, c] + p1 * uv[k, 1, c] + p2 * uv[k, 2, c]) / s
                uvimg[y0:y1, x0:x1, c][win_] = val[win_]
            nr = tris.normal[k]
            for c in range(3):
                val = (p0 * nr[0, c] + p1 * nr[1, c] + p2 * nr[2, c]) / s
                nimg[y0:y1, x0:x1, c][win_] = val[win_]
            sub[win_] = zz[win_]
    return uvimg, nimg, np.isfinite(zbuf)


def sample_float(img: np.ndarray, uv: np.ndarray, filt: str, wrap: str = "repeat") -> np.ndarray:
    """Float64 texel values (..., 3) in [0, 255] at uv (..., 2): OBJ's
    convention (v up from the image's bottom, texel centres at (i + 0.5) / w)."""
    h, w = img.shape[:2]
    U, V = uv[..., 0] * w, uv[..., 1] * h

    def fix(i, n):
        return np.mod(i, n) if wrap == "repeat" else np.clip(i, 0, n - 1)
    t = img.astype(np.float64)
    if filt == "nearest":
        i, j = fix(np.floor(U).astype(np.int64), w), fix(np.floor(V).astype(np.int64), h)
        return t[h - 1 - j, i]
    U, V = U - 0.5, V - 0.5
    i0, j0 = np.floor(U).astype(np.int64), np.floor(V).astype(np.int64)
    fu, fv = (U - i0)[..., None], (V - j0)[..., None]
    out = 0.0
    for dj, wv in ((0, 1 - fv), (1, fv)):
        for di, wu in ((0, 1 - fu), (1, fu)):
            out = out + t[h - 1 - fix(j0 + dj, h), fix(i0 + di, w)] * wu * wv
    return out


def texture_study_cfg(cfg: dict, interp: str = "perspective", filt: str = "bilinear") -> dict:
    """The study's config, the scene a built-in sphere with the checker
    (phong shading, so the texture unit's error is alone in the difference)."""
    c = with_settings(cfg, visa__shading="phong", visa__texture_interp=interp)
    c["scene"]["objects"] = []
    c["scene"]["mesh"] = "sphere"
    c["scene"].update(texture="checker", texture_filter=filt, texture_wrap="repeat", bump=None)
    return c


def _repeat_uv(scene: Scene, k: float):
    for o in scene.objects:
        if o.mesh.uv is not None:
            o.mesh.uv = o.mesh.uv * np.array([k, k / 2])


def texture_rows(cfg: dict, frames: int = 1, flip: bool = False) -> list[dict]:
    """Affine against perspective-correct and nearest against bilinear:
    each render (phong shading plus the texture unit) against one float64
    reference (the phong render, untextured, times the texture sampled
    bilinearly, in float, at the float64 perspective-correct texture
    coordinates; OpenGL's modulate in float), over the pixels both cover.
    Nearest's error is then its reconstruction error, affine's its
    interpolation error.  Each row's
    cost: the phong render's modeled operations plus TEXTURE_COST."""
    base = texture_study_cfg(cfg)
    view0, proj0 = calibration_camera(base)
    scene = build_scene(base, view0, proj0)
    _repeat_uv(scene, TEXTURE_REPEAT)
    tex = checker()
    plain = copy.deepcopy(base)
    plain["scene"]["texture"] = None
    plain_scene = build_scene(plain, view0, proj0)
    phong = render_run(plain, frames, plain_scene)
    uvs = [reference_uv(base, scene, f) for f in range(frames)]
    rows = []
    for interp, filt in TEXTURE_KNOBS:
        pcfg = texture_study_cfg(cfg, interp, filt)
        run = render_run(pcfg, frames, scene)
        _min_wall(run, pcfg, frames, scene)
        ms, ops = [], []
        for fr, ph, (uv, cov) in zip(run.frames, phong.frames, uvs):
            ref = np.clip(np.rint(ph.image.astype(np.float64) * sample_float(tex, uv, "bilinear") / 255.0),
                          0, 255)
            ref = ref.astype(np.uint8)
            ms.append(mt.compare(ref, fr.image, cov & ph.coverage, fr.coverage, flip=flip))
            ops.append(fr.stats["ops"] + texture_ops(interp, filt, fr.stats["pixels_written"],
                                                     fr.stats["parameter_sets"]))
        rows.append(_extra_row("texture", f"{interp} {filt}", ms, ops, run))
    return _mark_pareto(rows)


def _extra_row(method: str, knob: str, ms: list, ops: list, run) -> dict:
    """A texture or bump row: the frames' mean metrics and costs."""
    mm = _mean_metrics(ms)
    st = [f.stats for f in run.frames]
    return {"method": method, "knob": knob,
            "psnr_db": mm["psnr"], "flip": mm["flip"], "displacement_px": mm["displacement"],
            "psnr_box4_db": math.nan, "hw_ops_per_frame": float(np.mean(ops)),
            "link_bytes_per_frame": float(np.mean([s["link_bytes"] for s in st])),
            "wall_s_per_frame": float(np.mean([f.wall_s for f in run.frames])),
            "parameter_sets": float(np.mean([s["parameter_sets"] for s in st])),
            "pixels": float(np.mean([s["pixels_generated"] for s in st]))}


def _mark_pareto(rows: list) -> list:
    """Each row's place on the front of error against hardware ops and against wall time."""
    err = [-r["psnr_db"] for r in rows]
    for key, col in (("hw_ops_per_frame", "pareto_hw"), ("wall_s_per_frame", "pareto_wall")):
        for r, f in zip(rows, pareto([r[key] for r in rows], err)):
            r[col] = bool(f)
    return rows



# --------------------------------------------------------------------------
# bump mapping against none, against a float64 bumped reference

#: per bumped pixel: 4 height fetches, 2 differences, 2 multiplies, 2
#: index adds with their clamps, and the u, v the texture unit computes
BUMP_PIXEL_OPS = 4 + 2 + 2 + 4
BUMP_SCALE = 3.0


def bump_heights(size: int = 64, period: int = 16) -> np.ndarray:
    """The study's height map: a grid of smooth bumps, (size, size) uint8."""
    i = np.arange(size)
    s = np.sin(2 * np.pi * i / period)
    return np.clip(np.rint(128 + 100 * s[:, None] * s[None, :]), 0, 255).astype(np.uint8)


def bump_reference(cfg: dict, scene: Scene, heights: np.ndarray, bump_scale: float, frame: int = 0):
    """Float64 image of the bumped scene (RM shading's model in float,
    viewer at infinity): the perspective-correct normal's two angles
    a1 = atan(xn / zn), a2 = atan(yn / zn), each less bump_scale x the
    height map's central difference (h in [0, 1], / 2) at the pixel's
    texel, the normal (tan a1, tan a2, 1) lit by the exact lighting model,
    HLS -> RGB.  Returns (image uint8, covered)."""
    uv, n, cov = reference_raster(cfg, scene, frame)
    hh, ww = heights.shape
    i = np.mod(np.floor(uv[..., 0] * ww).astype(np.int64), ww)
    j = np.mod(np.floor(uv[..., 1] * hh).astype(np.int64), hh)
    hf = heights.astype(np.float64) / 255.0

    def at(ii, jj):
        return hf[hh - 1 - np.mod(jj, hh), np.mod(ii, ww)]
    g1 = (at(i + 1, j) - at(i - 1, j)) / 2.0
    g2 = (at(i, j + 1) - at(i, j - 1)) / 2.0
    zn = np.maximum(n[..., 2], 1e-12)
    lim = np.pi / 2 - 1e-9
    a1 = np.clip(np.arctan2(n[..., 0], zn) - bump_scale * g1, -lim, lim)
    a2 = np.clip(np.arctan2(n[..., 1], zn) - bump_scale * g2, -lim, lim)
    nb = np.stack([np.tan(a1), np.tan(a2), np.ones_like(a1)], axis=-1)
    ch = RunScene(cfg).state(frame).chan(channels(cfg)[0].name)
    lt = Lighting(cfg, ch.view)
    lum = lt.lightness(nb, np.broadcast_to(np.array([0.0, 0.0, 1.0]), nb.shape))
    sc = cfg["scene"]
    h16 = int(round((sc["hue"] % 360.0) / 360.0 * 65536)) & 0xFFFF
    s8 = int(round(min(max(sc["saturation"], 0.0), 1.0) * 255))
    hue, sat = h16 * 360.0 / 65536.0, s8 / 255.0
    rgb = np.stack([hls_to_rgb(hue, lum[..., c], sat)[..., c] for c in range(3)], axis=-1)
    img = to_u8(rgb)
    img[~cov] = 0
    return img, cov


def bump_rows(cfg: dict, frames: int = 1, flip: bool = False) -> list[dict]:
    """Bump mapping against none (reflectance-map shading, viewer at
    infinity, the built-in sphere with bump_heights()) against the float64
    bumped reference: what leaving the bumps out costs in accuracy, what
    they cost in operations (BUMP_PIXEL_OPS per pixel + the texture
    planes' setup); their own front."""
    import tempfile
    from PIL import Image
    rows = []
    heights = bump_heights()
    with tempfile.TemporaryDirectory() as tmp:
        hp = str(Path(tmp) / "heights.png")
        Image.fromarray(heights).save(hp)
        base = with_settings(cfg, visa__shading="reflectance-map", visa__local_viewer=False)
        base["scene"]["objects"] = []
        base["scene"].update(mesh="sphere", texture=None, bump=hp, bump_scale=BUMP_SCALE)
        view0, proj0 = calibration_camera(base)
        scene = build_scene(base, view0, proj0)
        refs = [bump_reference(base, scene, heights, BUMP_SCALE, f) for f in range(frames)]
        plain = copy.deepcopy(base)
        plain["scene"]["bump"] = None
        for knob, pcfg in (("bump", base), ("none", plain)):
            sc = scene if knob == "bump" else build_scene(plain, view0, proj0)
            run = render_run(pcfg, frames, sc)
            _min_wall(run, pcfg, frames, sc)
            ms = [mt.compare(r, fr.image, c, fr.coverage, flip=flip) for (r, c), fr in zip(refs, run.frames)]
            ops = [fr.stats["ops"] + (fr.stats["pixels_written"] * BUMP_PIXEL_OPS
                                      + fr.stats["parameter_sets"] * TEXTURE_COST[("perspective", "polygon")]
                                      if knob == "bump" else 0) for fr in run.frames]
            rows.append(_extra_row("bump", f"reflectance-map {knob}", ms, ops, run))
    return _mark_pareto(rows)
