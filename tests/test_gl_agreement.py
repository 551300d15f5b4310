"""The emulator's images against an OpenGL reference (benchmarks/glref.py).

Targets (from the issue): 'phong' covers the same pixels as OpenGL
(>= 99.5 % of the union of both coverages) and matches its colours to
PSNR >= 40 dB over the pixels both cover; 'reflectance-map' with a viewer
at infinity (the reference then uses V = (0, 0, 1) too) to >= 35 dB.
Skipped when moderngl or an EGL driver is missing, except where
MANNAVISA_REQUIRE_GL=1 (CI, .ci/run): there they fail, so the oracle
cannot drop out of CI unnoticed.  The file meshes (teapot, Stanford
bunny) are in the repository, tests/data/ (tests/meshdata.py).  On a failure the two images and a diff
image are written to the test's tmp_path.
"""
from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

import numpy as np
import pytest

REQUIRE_GL = os.environ.get("MANNAVISA_REQUIRE_GL") == "1"
if not REQUIRE_GL:
    pytest.importorskip("moderngl")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import glref  # noqa: E402

from manna.mesh import load_mesh  # noqa: E402
from meshdata import mesh_file  # noqa: E402
from mannavisa.config import config_from_dict  # noqa: E402
from mannavisa.system.driver import render_frames  # noqa: E402

pytestmark = pytest.mark.skipif(not REQUIRE_GL and not glref.gl_available(), reason="no EGL OpenGL 3.3 context")

COVERAGE_MIN = 0.995
PSNR_PHONG_MIN = 40.0
PSNR_RM_MIN = 35.0

TWO_LIGHTS = [{"direction": [1.0, 1.0, 1.0], "color": [1.0, 1.0, 1.0]},
              {"direction": [-1.0, 0.3, 0.6], "color": [0.2, 0.35, 0.5]}]

# For unit-radius objects: close fills and overfills the viewport (clipping
# against the side planes); nearcut puts the near plane through the object
# (you look through the cut into culled back faces); far: small on screen,
# sub-pixel triangles for the file meshes; offaxis: an oblique, rolled camera
# aimed off the centre, with a second, coloured light (three RMs); grazing
# (torus, teapot): very close, near plane cutting, surfaces seen edge-on
# near the image border.
CAMERAS = {
    "close": {"camera": {"eye": [0.25, 0.3, 1.6], "target": [0.0, 0.0, 0.0]}},
    "nearcut": {"camera": {"eye": [0.2, 0.25, 3.0], "target": [0.0, 0.0, 0.0], "near": 2.6}},
    "far": {"camera": {"eye": [0.0, 0.0, 9.0], "target": [0.0, 0.0, 0.0]}},
    "offaxis": {"camera": {"eye": [2.0, 1.5, 2.2], "target": [0.25, -0.15, 0.1], "up": [0.3, 1.0, 0.0]},
                "scene": {"lights": TWO_LIGHTS, "hue": 200.0, "saturation": 0.6}},
    "grazing": {"camera": {"eye": [0.25, 0.3, 1.3], "target": [0.0, 0.0, 0.0], "near": 0.5}},
}


def mesh_path(name: str) -> Path:
    """The file mesh's path: tests/data/ (tests/meshdata.py)."""
    return mesh_file(name)


def test_gl_context():
    """An EGL OpenGL 3.3 context exists (the other tests skip without one,
    and fail in CI)."""
    assert glref.gl_available(), "no EGL OpenGL 3.3 context (moderngl and an EGL driver, e.g. Mesa llvmpipe)"
    assert glref.renderer_name()


@functools.lru_cache(maxsize=None)
def unit_transform(path: str) -> list[list[float]]:
    """Model matrix that centres the mesh and scales it to radius 1."""
    return glref.unit_transform(load_mesh(path).positions)


def make_cfg(mesh: str, camera: str, mode: str, size=(640, 512), extra=None) -> dict:
    d: dict = {"scene": {}, "display": {"width": size[0], "height": size[1]},
               "visa": {"shading": mode}}
    if mesh.endswith(".obj"):
        p = str(mesh_path(mesh))
        d["scene"].update(mesh=p, transform=unit_transform(p))
    else:
        d["scene"]["mesh"] = mesh
    for sec, vals in CAMERAS[camera].items():
        d.setdefault(sec, {}).update(vals)
    if mode == "reflectance-map":
        d["visa"]["local_viewer"] = False
    for sec, vals in (extra or {}).items():
        d.setdefault(sec, {}).update(vals)
    return config_from_dict(d, source=f"<{mesh} {camera} {mode}>")


def emulator_image(cfg: dict, frames: int = 1):
    images, _, _ = render_frames(cfg, frames=frames)
    img = images["mono"]
    # every lit pixel has lightness >= ka > 0, so no channel is 0 on it
    assert cfg["scene"]["material"]["ka"] > 0 and not any(cfg["display"]["background"])
    return img, img.any(axis=-1)


def dump(dirpath: Path, emu, emu_mask, ref, ref_mask) -> Path:
    """emulator.png, gl.png and diff.png (red: |difference| x 16 where both
    cover; green: emulator only; blue: reference only)."""
    from PIL import Image
    d = np.abs(emu.astype(np.int16) - ref.astype(np.int16)).max(axis=-1)
    diff = np.zeros(emu.shape, np.uint8)
    diff[..., 0] = np.clip(d * 16, 0, 255)
    diff[emu_mask & ~ref_mask] = (0, 255, 0)
    diff[ref_mask & ~emu_mask] = (0, 0, 255)
    for name, im in (("emulator", emu), ("gl", ref), ("diff", diff)):
        Image.fromarray(im).save(dirpath / f"{name}.png")
    return dirpath


def check(cfg, psnr_min, tmp_path, frames: int = 1):
    emu, emu_mask = emulator_image(cfg, frames)
    ref, ref_mask = glref.render_gl(cfg, frame=frames - 1)
    assert ref_mask.any(), "the reference covers no pixel: a useless case"
    r = glref.compare(emu, emu_mask, ref, ref_mask)
    ok = r["coverage"] >= COVERAGE_MIN and r["psnr"] >= psnr_min
    if not ok:
        dump(tmp_path, emu, emu_mask, ref, ref_mask)
    assert r["coverage"] >= COVERAGE_MIN, f"coverage {r} (images in {tmp_path})"
    assert r["psnr"] >= psnr_min, f"PSNR {r} (images in {tmp_path})"
    return r


MESHES = ("sphere", "torus", "teapot.obj", "stanford-bunny.obj")
CASES = [(m, c) for m in MESHES for c in ("close", "nearcut", "far", "offaxis")]
CASES += [("torus", "grazing"), ("teapot.obj", "grazing")]
BIG = [("teapot.obj", "offaxis"), ("stanford-bunny.obj", "close")]   # at 1280x1024
MODES = [("phong", PSNR_PHONG_MIN), ("reflectance-map", PSNR_RM_MIN)]


# --- the helpers ----------------------------------------------------------------

def test_metrics():
    a = np.zeros((4, 4), bool)
    b = np.zeros((4, 4), bool)
    assert glref.coverage_agreement(a, b) == 1.0
    a[0, :2] = True
    b[0, 1:3] = True
    assert glref.coverage_agreement(a, b) == pytest.approx(1 / 3)
    x = np.zeros((4, 4, 3), np.uint8)
    y = x.copy()
    assert glref.masked_psnr(x, y, a) == np.inf
    y[0, 0] = 255          # one channel of one of the 2 masked pixels: MSE = 255^2 / 6
    y[3, 3] = 255          # outside the mask: ignored
    y[0, 0, 1:] = 0
    assert glref.masked_psnr(x, y, a) == pytest.approx(10 * np.log10(6))


def test_reference_is_gl_convention():
    """The reference itself: row 0 at the top, CCW front faces, black
    background, lit sphere centred."""
    cfg = make_cfg("sphere", "far", "phong", size=(160, 128))
    rgb, mask = glref.render_gl(cfg)
    assert rgb.shape == (128, 160, 3) and mask.shape == (128, 160)
    assert not rgb[~mask].any()
    ys, xs = np.nonzero(mask)
    assert abs(xs.mean() - 79.5) < 0.5 and abs(ys.mean() - 63.5) < 0.5
    # the light comes from (1, 1, 1): the upper right is the brighter half
    lum = rgb.astype(float).sum(axis=-1)
    assert lum[:64, 80:][mask[:64, 80:]].mean() > lum[64:, :80][mask[64:, :80]].mean()


# --- agreement ------------------------------------------------------------------

@pytest.mark.parametrize("mesh,camera", CASES)
@pytest.mark.parametrize("mode,psnr_min", MODES)
def test_matches_gl(mode, psnr_min, mesh, camera, tmp_path):
    """phong: local viewer, as configured by default; reflectance-map:
    visa.local_viewer = false on both sides (make_cfg)."""
    check(make_cfg(mesh, camera, mode), psnr_min, tmp_path)


@pytest.mark.parametrize("mesh,camera", BIG)
@pytest.mark.parametrize("mode,psnr_min", MODES)
def test_matches_gl_1280x1024(mode, psnr_min, mesh, camera, tmp_path):
    check(make_cfg(mesh, camera, mode, size=(1280, 1024)), psnr_min, tmp_path)


def test_phong_spinning_frame_matches_gl(tmp_path):
    """model_at: the second frame of a spinning torus."""
    cfg = make_cfg("torus", "offaxis", "phong", extra={"scene": {"spin_deg_per_frame": 25.0}})
    check(cfg, PSNR_PHONG_MIN, tmp_path, frames=2)


# --- textured (visa.texture) ------------------------------------------------------

def _textured_inputs(tmp_path):
    """A UV sphere (tests/test_texture.py's generator), a noise texture and
    an oblique 4x-repeated plane: generated, no file outside the repo."""
    from PIL import Image
    from test_texture import plane_obj, uv_sphere_obj
    uv_sphere_obj(tmp_path / "s.obj", 32, 16)
    plane_obj(tmp_path / "p.obj", 4.0)
    rng = np.random.default_rng(7)
    Image.fromarray(rng.integers(0, 256, (24, 40, 3)).astype(np.uint8)).save(tmp_path / "n.png")
    return tmp_path


TEX_CASES = [("s.obj", "checker", "close"), ("s.obj", "n.png", "offaxis"), ("s.obj", "n.png", "close"),
             ("p.obj", "n.png", "oblique")]


@pytest.mark.parametrize("mesh,tex,camera", TEX_CASES)
@pytest.mark.parametrize("mode,psnr_min", [("phong", 35.0), ("reflectance-map", 35.0)])
@pytest.mark.parametrize("filt", ["nearest", "bilinear"])
def test_textured_matches_gl(mesh, tex, camera, mode, psnr_min, filt, tmp_path):
    """Textured Phong (and the reflectance-map's) against llvmpipe with the
    same texture: perspective-correct, no mipmaps, the same filter; the
    issue's target: PSNR >= 35 dB with the same coverage."""
    d = _textured_inputs(tmp_path)
    cams = dict(CAMERAS, oblique={"camera": {"eye": [0.0, -2.2, 0.9], "target": [0.0, 0.2, 0.0],
                                             "near": 0.3}})
    cfg_d = {"scene": {"mesh": str(d / mesh), "texture": tex if tex == "checker" else str(d / tex),
                       "texture_filter": filt},
             "display": {"width": 320, "height": 256}, "visa": {"shading": mode}}
    if mode == "reflectance-map":
        cfg_d["visa"]["local_viewer"] = False
    for sec, vals in cams[camera].items():
        cfg_d.setdefault(sec, {}).update(vals)
    r = check(config_from_dict(cfg_d, source=f"<{mesh} {tex} {camera}>"), psnr_min, tmp_path)
    assert r["union"] > 2000
