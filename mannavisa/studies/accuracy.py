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

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from manna.camera import look_at
from manna.camerapath import camera_at
from manna.mesh.shapes import make_builtin
from manna.objects import Scene, SceneObject, build_scene
from manna.scene import calibration_camera
from visa.shading import METHODS

from . import metrics as mt
from .charts import chart_pareto
from .accuracy_runs import (_mean_metrics, _min_wall, _write_csv, box4, box4_mask, compare_runs,
                            cost_table_markdown, garbage_pixels, method_error, modeled_cost, pareto,
                            render_run, render_window_triangles, scene_mesh, window_parameter_sets,
                            with_settings, z_resolution)
from .accuracy_envelope import (FIGURE7_FILL, envelope_sweeps, figure7, highlight_halfwidth_deg,
                                peak_lightness, polygon_size_cfg, rm_cell_deg, rm_peak_bound,
                                rm_undersampled, visual_angle_camera, visual_angle_cfg,
                                visual_angle_errors)
from .accuracy_texture import bump_rows, reference_uv, sample_float, texture_rows

#: the study's API (the fronts' rows, the references, the sweeps), from its modules
__all__ = [
    "COLUMNS", "FIGURE7_FILL", "Point", "STUDY_TRANSPARENCY", "blended_reference", "box4", "box4_mask",
    "bump_rows", "compare_runs", "cost_table_markdown", "figure7", "garbage_pixels",
    "highlight_halfwidth_deg", "method_error", "modeled_cost", "pareto", "peak_lightness",
    "polygon_size_cfg", "reference_uv", "render_run", "render_window_triangles", "rm_cell_deg",
    "rm_peak_bound", "rm_undersampled", "run_study", "sample_float", "scene_mesh", "study_points",
    "texture_rows", "transparency_rows", "transparency_scene", "visual_angle_camera",
    "visual_angle_cfg", "visual_angle_errors", "window_parameter_sets", "with_settings", "z_resolution",
]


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


