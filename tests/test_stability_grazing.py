"""Failure regime: grazing normals, zn -> 0 and zn < 0 after interpolation.

Perspective makes front faces visible whose vertex normals point slightly
away from the viewer (zn < 0 in eye space) at the silhouette, and the
interpolated normal of a polygon between opposite normals can vanish.

* RM: the Z-divider forms xn/zn, yn/zn; the documented rim clamp
  (visa.normal_shader) raises zn so the address lands on the rim cell in
  the direction of (xn, yn), never on the far side of the map.
* fast Phong: a vanishing centroid normal is detected
  (fast_phong_degenerate) and the triangle shaded at its mean vertex
  values; polar angle: a zero normal is counted (polar_zero_normals) and
  read as +z; phong: a zero normal shades ambient.
Never a crash, NaN or garbage pixel.
"""
from __future__ import annotations

import numpy as np
import pytest

from manna.channels import channels
from manna.pipeline import node_frame
from manna.reflectance import Lighting
from manna.scene import model_at
from mannavisa.studies import accuracy as A
from mannavisa.config import load_config
from visa.renderer import FastVisa
from conftest import ReadoutHLS, read12

W, H = 128, 96
ALL = ("reflectance-map", "gouraud", "phong", "fast-phong", "polar-angle")


def quad_win(x0, y0, x1, y1):
    """Two counter-clockwise (y-up GL) window triangles covering a rectangle."""
    p = np.array([[x0, y1], [x1, y1], [x1, y0], [x0, y0]], np.float64)
    win = np.zeros((2, 3, 4))
    win[0, :, :2] = p[[0, 1, 2]]
    win[1, :, :2] = p[[0, 2, 3]]
    win[:, :, 2] = 0.5
    win[:, :, 3] = 1.0
    return win


def rim_test_map(n):
    """RM whose rim cells say which rim they are: left 1000, right 2000,
    top (j = 0) 3000, bottom 4000; interior 0."""
    m = np.zeros((1, n, n), np.uint16)
    m[0, :, 0] = 1000
    m[0, :, n - 1] = 2000
    m[0, 0, 1:n - 1] = 3000
    m[0, n - 1, 1:n - 1] = 4000
    return m


@pytest.mark.parametrize("rm_size", [45, 180])
@pytest.mark.parametrize("normal, rim", [
    ((-1.0, 0.2, -0.3), 1000),     # xn dominant, pointing left, behind the silhouette
    ((1.0, -0.25, -0.05), 2000),   # right
    ((1.0, 0.3, 0.0), 2000),       # zn exactly 0
    ((0.2, 1.0, -0.5), 4000),      # yn dominant (a2 row n-1 is +yn)
    ((-0.1, -1.0, -1e-4), 3000),
])
def test_rm_rim_addressing(rm_size, normal, rim):
    cfg = load_config(None, [f"display.width={W}", f"display.height={H}", f"visa.rm_size={rm_size}",
                             "visa.shading=reflectance-map"])
    win = quad_win(10.3, 8.6, 110.2, 80.1)
    nrm = np.tile(np.array(normal), (2, 3, 1))
    # a little variation, all vertices in the same regime
    nrm[:, 1] *= [1.0, 1.05, 1.0]
    vr = FastVisa(cfg, Lighting(cfg, np.eye(4)))
    vr.hls = ReadoutHLS()
    _, st = A.render_window_triangles(cfg, win, nrm, renderer=vr, maps=rim_test_map(rm_size))
    got = read12(st["image"])[st["coverage"]]
    assert st["coverage"].sum() > 5000
    assert np.all(got == rim), np.unique(got)


def test_close_up_silhouettes_have_back_pointing_normals_and_stay_valid():
    """A unit sphere at a 50 degree visual angle, off axis in a wide field
    of view: the front faces at its silhouette towards the axis carry
    zn < 0 normals (eye space); every method still draws valid pixels
    there, the same coverage, and the error stays bounded."""
    base = load_config(None)
    c = A.visual_angle_cfg(base, 50.0, 128, polygon_pixels=30.0)
    c["camera"]["fov_y"] = 100.0
    c["scene"]["transform"] = [[1.0, 0, 0, 1.3], [0, 1.0, 0, 0.8], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]
    mesh = A.scene_mesh(c)
    ch = channels(c)[0]
    lt = Lighting(c, ch.view)
    out = node_frame(mesh, c, lt, model_at(c, 0), ch.view, ch.proj)
    nz = (mesh.normals @ ch.view[:3, :3].T)[mesh.faces[out.stats["pset_source"]]][..., 2]
    assert (nz < 0).any(axis=1).sum() >= 5           # the regime is reached
    ref = A.render_run(A.with_settings(c, visa__shading="phong"), 1, mesh)
    for m in ALL:
        fr = A.render_run(A.with_settings(c, visa__shading=m), 1, mesh).frames[0]
        assert A.garbage_pixels(fr.image, fr.coverage, c, m) == 0, m
        assert (fr.coverage == ref.frames[0].coverage).all(), m
    # (Gouraud's error here is its large-polygon one, test_stability_large_polygons)
    for m in ("fast-phong", "polar-angle"):
        assert A.method_error(c, m, mesh=mesh)["psnr"] > 35, m


@pytest.mark.parametrize("method", ALL)
def test_vanishing_interpolated_normal(method):
    """Opposite vertex normals: the interpolated normal passes through 0."""
    cfg = load_config(None, [f"display.width={W}", f"display.height={H}", f"visa.shading={method}",
                             "visa.local_viewer=false"])
    win = quad_win(5.0, 5.0, 120.0, 90.0)
    nrm = np.array([[[0.6, 0.3, 0.74], [-0.6, -0.3, -0.74], [0.6, 0.3, 0.74]],
                    [[0.6, 0.3, 0.74], [0.6, 0.3, 0.74], [-0.6, -0.3, -0.74]]])
    vr, st = A.render_window_triangles(cfg, win, nrm)
    assert st["coverage"].sum() > 9000
    assert A.garbage_pixels(st["image"], st["coverage"], cfg, method) == 0
    if method == "fast-phong":
        # the centroid normal of the first triangle is 1/3 of a unit normal:
        # not degenerate; a triangle with a zero centroid normal is
        nrm2 = np.array([[[0.6, 0.3, 0.74], [-0.6, -0.3, -0.74], [0.0, 0.0, 0.0]]])
        _, st2 = A.render_window_triangles(cfg, win[:1], nrm2)
        assert st2["fast_phong_degenerate"] == 1
        assert A.garbage_pixels(st2["image"], st2["coverage"], cfg, method) == 0
    if method == "polar-angle":
        nrm2 = np.array([[[0.0, 0.0, 0.0], [0.6, 0.3, 0.74], [0.6, 0.3, 0.74]]])
        _, st2 = A.render_window_triangles(cfg, win[:1], nrm2)
        assert st2["polar_zero_normals"] == 1
        assert A.garbage_pixels(st2["image"], st2["coverage"], cfg, method) == 0
