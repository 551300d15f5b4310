"""The texture unit's and bump mapping's rows of the accuracy study:
perspective-correct against affine, nearest against bilinear, and bump
against none, each against its float64 reference (reference_uv and
sample_float; bump_reference), on their own fronts."""
from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np

from manna.channels import channels
from manna.objects import Scene, build_scene
from manna.pipeline import geometry
from manna.reflectance import Lighting
from manna.scene import calibration_camera
from manna.texsetup import vertex_uv
from visa.hls import hls_to_rgb, to_u8
from visa.texture import checker

from ..system.frames import RunScene
from . import metrics as mt
from .accuracy_runs import _mean_metrics, _min_wall, pareto, render_run, with_settings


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
