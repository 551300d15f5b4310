"""Failure regime: long spans (fixed-point drift of the forward
differences) and deep scenes (z precision).

* Fast Phong: the forward differences are exact integer additions, so a
  pixel's value differs from the float Taylor polynomial only by the
  rounding of its six s3.28 coefficients, which grows with the offset from
  the reference pixel: manna.extend.fp_drift_bound.  Checked on a 2048-px
  span (a 2048 x 8 frame: long, but few pixels).
* Gouraud: s1.30 lightness accumulators; 2048 additions of a rounded
  increment drift < 2^-19 (visa.fixedpoint), under one 12-bit step.
* z: 24-bit window z; the eye-space depth step of one z LSB grows with
  depth^2 (mannavisa.studies.accuracy.z_resolution).  Two parallel surfaces more
  than 2 steps apart are always ordered right; a fraction of a step
  apart, the first drawn wins (z-fighting), for every method alike.
"""
from __future__ import annotations

import numpy as np
import pytest

from manna.mesh import Mesh
from manna.reflectance import Lighting
from mannavisa.studies import accuracy as A
from mannavisa.config import load_config
from visa import fixedpoint as fx
from manna import extend as mext
from visa import extension as vext
from visa import paramset as ps
from visa.renderer import FastVisa
from conftest import ReadoutHLS, read12

W, H = 2048, 8


def long_triangle():
    win = np.zeros((1, 3, 4))
    win[0, :, :2] = np.rint(np.array([[1.3, 0.6], [600.2, 7.7], [2046.7, 3.2]]) * 256) / 256
    win[:, :, 2] = 0.5
    win[:, :, 3] = 1.0
    n = np.array([[[-0.3, 0.1, 0.95], [0.0, -0.15, 0.99], [0.3, 0.1, 0.95]]])   # ~35 deg spread
    return win, n / np.linalg.norm(n, axis=-1, keepdims=True)


def fast_phong_span(ks: float):
    """The long triangle in fast Phong: (X, Y offsets of the covered pixels
    from the reference pixel, |kernel - exact quadratic| in 12-bit steps,
    the tolerance from fp_drift_bound, the lighting, the frame stats);
    benchmarks/accuracy_extras.py prints the drift from it."""
    cfg = load_config(None, [f"display.width={W}", f"display.height={H}", "visa.shading=fast-phong",
                             "visa.local_viewer=false", f"scene.material.ks={ks}"])
    win, nrm = long_triangle()
    lt = Lighting(cfg, np.eye(4))
    vr = FastVisa(cfg, lt)
    vr.hls = ReadoutHLS()
    _, st = A.render_window_triangles(cfg, win, nrm, lighting=lt, renderer=vr)
    assert st["fast_phong_fallback"] == 0 and st["fast_phong_saturated"] == 0
    f = ps.unpack(vext.split_records(st["packed"], "default")[0], "default")
    xref, y0 = int(f["xref"][0]), int(f["y0"][0])
    px, py = win[:, :, 0], win[:, :, 1]
    coef, _, _ = mext.taylor_coefficients(px, py, nrm, lt.dirs, np.array([[0.0, 0.0, 1.0]]),
                                        np.array([xref + 0.5]), np.array([y0 + 0.5]), lt.kd)
    cov = st["coverage"]
    ys, xs = np.nonzero(cov)
    X, Y = (xs - xref).astype(np.float64), (ys - y0).astype(np.float64)
    assert np.ptp(X) > 1800 and cov.sum() > 6000

    def P(c):
        return c[0] + c[1] * X + c[2] * Y + c[3] * X * X + c[4] * X * Y + c[5] * Y * Y
    d, r = P(coef[0, 0, 0]), P(coef[0, 0, 1])
    spec = lt.ks * np.clip(r, 0, 1) ** lt.shininess
    want = fx.RM_ONE * (lt.ka + np.where(d > 0, d + spec, 0.0))
    got = read12(st["image"])[cov]
    bound = mext.fp_drift_bound(X, Y)
    # the specular term turns an error in r into n ks times that (+ table rounding)
    slope = 1.0 + lt.shininess * lt.ks
    tol = fx.RM_ONE * (slope * bound + lt.shininess * lt.ks * 0.5 / (1 << fx.SPEC_BITS)) + 0.5 + 1e-9
    return X, Y, np.abs(got - want), tol, lt, st


@pytest.mark.parametrize("ks", [0.0, 0.5])
def test_fast_phong_drift_within_bound(ks):
    X, Y, err, tol, lt, st = fast_phong_span(ks)
    assert np.all(err <= tol), (err.max(), tol[np.argmax(err - tol)])
    # the bound itself: 2048 px from the reference it is ~0.8 % of the range
    assert mext.fp_drift_bound(2048, 8) == pytest.approx(2.0 ** -29 * (1 + 2048 + 8 + 2048 ** 2 + 2048 * 8 + 64))
    assert mext.fp_drift_bound(2048, 8) < 0.01


def test_gouraud_long_span_exact_to_one_step():
    cfg = load_config(None, [f"display.width={W}", f"display.height={H}", "visa.shading=gouraud",
                             "visa.local_viewer=false"])
    win, nrm = long_triangle()
    lt = Lighting(cfg, np.eye(4))
    vr = FastVisa(cfg, lt)
    vr.hls = ReadoutHLS()
    _, st = A.render_window_triangles(cfg, win, nrm, lighting=lt, renderer=vr)
    from manna.pipeline import G_SCALE
    from manna.setup import screen_plane
    vals = lt.lightness(nrm, np.array([0.0, 0.0, 1.0])) * G_SCALE
    f0, a, b = screen_plane(win[:, :, 0], win[:, :, 1], vals)
    ys, xs = np.nonzero(st["coverage"])
    want = (f0[0, 0] + a[0, 0] * (xs + 0.5 - win[0, 0, 0]) + b[0, 0] * (ys + 0.5 - win[0, 0, 1])) * (1 << fx.RM_BITS)
    got = read12(st["image"])[st["coverage"]]
    assert np.abs(got - want).max() <= 1.0


def two_planes(depth, gap, size=1.0):
    """Two parallel squares facing the camera (on -z), the far one first in
    the mesh (drawn first), the near one `gap` nearer; the far one's
    normal faces the light, the near one's away, so they differ."""
    s = size * depth
    quad = np.array([[-s, -s], [s, -s], [s, s], [-s, s]])
    pos = np.zeros((8, 3))
    pos[:4, :2] = quad
    pos[:4, 2] = -depth
    pos[4:, :2] = quad
    pos[4:, 2] = -(depth - gap)
    nrm = np.zeros((8, 3))
    nrm[:4] = [0.5, 0.5, 0.707]
    nrm[4:] = [-0.6, -0.6, 0.53]
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    return Mesh(pos, nrm, faces, "planes")


@pytest.mark.parametrize("method", ["reflectance-map", "gouraud", "phong", "fast-phong", "polar-angle"])
def test_z_precision_in_deep_scenes(method):
    near, far, depth = 0.1, 1000.0, 100.0
    step = float(A.z_resolution(depth, near, far))
    assert 1e-3 < step < 1e-2
    cfg = load_config(None, ["display.width=96", "display.height=80", f"visa.shading={method}",
                             "camera.eye=[0, 0, 0]", "camera.target=[0, 0, -1]",
                             f"camera.near={near}", f"camera.far={far}", "camera.fov_y=40"])
    only_near = A.render_run(cfg, 1, two_planes(depth, 0.0, 0.2)).frames[0]   # reference: same geometry

    def near_wins(gap):
        fr = A.render_run(cfg, 1, two_planes(depth, gap, 0.2)).frames[0]
        assert A.garbage_pixels(fr.image, fr.coverage, cfg, method) == 0
        # the near square is darker (normal away from the light)
        img = fr.image.astype(int).sum(axis=2)
        far_only = A.render_run(cfg, 1, Mesh(*_far_only(depth, 0.2), "far")).frames[0]
        return (img[fr.coverage] < far_only.image.astype(int).sum(axis=2)[fr.coverage] - 6).mean()

    assert near_wins(3 * step) == 1.0            # > 2 z steps apart: always right
    assert near_wins(0.1 * step) < 0.5           # a tenth of a step: the first drawn wins
    assert only_near.coverage.any()


def _far_only(depth, size):
    m = two_planes(depth, 0.0, size)
    return m.positions[:4], m.normals[:4], m.faces[:2]
