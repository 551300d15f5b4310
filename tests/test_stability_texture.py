"""Stability at affine texture interpolation's failure regime: an oblique
textured plane (a square of two triangles) tilted ever farther from facing the viewer,
so the depth range across it grows.  Perspective-correct interpolation (a divide per pixel,
visa.texture) stays at the float64 reference for every depth range;
affine interpolation's error grows with the range (the texture slides
along each triangle by the difference between screen-linear and
perspective-correct coordinates).  The reference: the phong render times
the checker sampled bilinearly at the float64 perspective-correct
coordinates (mannavisa.studies.accuracy.reference_uv, sample_float)."""
from __future__ import annotations

import numpy as np

from manna.objects import build_scene
from manna.scene import calibration_camera
from mannavisa.config import config_from_dict
from mannavisa.studies import metrics as mt
from mannavisa.studies.accuracy import reference_uv, render_run, sample_float
from visa.texture import checker

#: tilt of the square away from the viewer, degrees: its far edge's
#: distance / its near edge's = (D + sin a) / (D - sin a)
TILTS = (15.0, 30.0, 50.0, 70.0)
D = 2.6


def depth_ratio(tilt_deg: float) -> float:
    s = np.sin(np.radians(tilt_deg))
    return (D + s) / (D - s)


def square_obj(path, repeats: float = 0.5):
    """A 2 x 2 square in the x-y plane facing +z, (u, v) 0..repeats."""
    path.write_text("v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\n"
                    f"vt 0 0\nvt {repeats} 0\nvt {repeats} {repeats}\nvt 0 {repeats}\nvn 0 0 1\n"
                    "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")


def plane_error(tmp_path, tilt: float, interp: str) -> float:
    p = tmp_path / "square.obj"
    square_obj(p)
    a = np.radians(tilt)
    # tilted about x (top edge away from the viewer), D in front of the eye
    m = [[1, 0, 0, 0], [0, np.cos(a), -np.sin(a), 0], [0, np.sin(a), np.cos(a), -D], [0, 0, 0, 1]]
    cfg = config_from_dict({
        # lit by ambient light alone, white: every pixel shows its texel, whatever the tilt
        "scene": {"mesh": str(p), "texture": "checker", "texture_filter": "bilinear", "saturation": 0.0,
                  "material": {"ka": 1.0, "kd": 0.0, "ks": 0.0},
                  "transform": [[float(v) for v in r] for r in m]},
        "camera": {"fit": "off", "eye": [0.0, 0.0, 0.0], "target": [0.0, 0.0, -1.0], "near": 0.1,
                   "far": 20.0, "fov_y": 60.0},
        "display": {"width": 160, "height": 128},
        "visa": {"shading": "phong", "texture_interp": interp, "local_viewer": False}})
    view0, proj0 = calibration_camera(cfg)
    scene = build_scene(cfg, view0, proj0)
    run = render_run(cfg, 1, scene)
    plain = dict(cfg, scene=dict(cfg["scene"], texture=None))
    ph = render_run(plain, 1, build_scene(plain, view0, proj0)).frames[0]
    uv, cov = reference_uv(cfg, scene)
    ref = np.clip(np.rint(ph.image * sample_float(checker(), uv, "bilinear") / 255.0), 0, 255).astype(np.uint8)
    fr = run.frames[0]
    both = cov & ph.coverage & fr.coverage
    assert both.sum() > 2000            # the square fills a good part of the frame
    return mt.psnr(ref, fr.image, both)


def test_affine_error_grows_with_depth_range(tmp_path):
    r = [depth_ratio(t) for t in TILTS]
    assert r == sorted(r) and r[0] > 1.2 and r[-1] > 2.1       # the depth range grows
    persp = [plane_error(tmp_path, t, "perspective") for t in TILTS]
    affine = [plane_error(tmp_path, t, "affine") for t in TILTS]
    # perspective-correct: at the reference whatever the range
    assert min(persp) >= 40.0, persp
    # affine: worse at every range, and ever worse as the range grows
    assert all(a < p - 3.0 for a, p in zip(affine, persp)), (affine, persp)
    assert all(b < a for a, b in zip(affine, affine[1:])), affine
    assert affine[-1] < 20.0, affine
