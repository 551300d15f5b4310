"""Where the shading methods fail, swept: the paper's Figure 7 (the error
against the visual angle a sphere fills), polygon size and shininess
against the reflectance map's resolution (the envelope; docs/accuracy.md)."""
from __future__ import annotations

import copy
import math
from pathlib import Path

from . import metrics as mt
from .charts import chart_envelope, chart_figure7
from .accuracy_runs import Frame, _write_csv, compare_runs, render_run, scene_mesh, with_settings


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


