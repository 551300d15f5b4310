"""Failure regime: slivers, near-plane crossings and huge coordinates
(clipping and setup), for every shading method.

* Slivers: the planes of a triangle under a pixel wide can overflow their
  registers.  Documented handling: RM rescales the normal planes (direction
  only); Gouraud and polar angle shade the sliver flat (gouraud_flat,
  polar_flat); fast Phong falls back to the linear plane of the vertex
  values or a constant (fast_phong_fallback, fast_phong_saturated).
* Near plane: triangles crossing it are clipped (new vertices with
  interpolated normals); dirty Phong subdivides only the visible part of
  an edge, so the subdivision stays bounded.
* Huge coordinates: a scene scaled by 1e6 with the camera renders the
  same image; a non-finite vertex is dropped and counted.
Never a crash, NaN or garbage pixel; the XYZ pipeline (coverage) is the
same for every method but dirty Phong.
"""
from __future__ import annotations

import numpy as np
import pytest

from manna.mesh import Mesh, make_builtin_fixed, vertex_normals
from mannavisa.studies import accuracy as A
from mannavisa.config import load_config

ALL = ("reflectance-map", "gouraud", "phong", "fast-phong", "polar-angle", "dirty-phong")


def run_all(cfg, mesh):
    out = {}
    for m in ALL:
        fr = A.render_run(A.with_settings(cfg, visa__shading=m), 1, mesh).frames[0]
        out[m] = fr
        assert A.garbage_pixels(fr.image, fr.coverage, cfg, m) == 0, m
    cov = out["phong"].coverage
    for m in ALL:
        if m != "dirty-phong":
            assert np.array_equal(out[m].coverage, cov), m
    return out


def sliver_fan(n=40, seed=1):
    """A fan of long thin triangles with wildly different vertex normals."""
    rng = np.random.default_rng(seed)
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    pos = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], 1) * 1.4])
    # neighbouring rim vertices 0.003 rad apart: slivers
    pos2 = np.concatenate([[[0.0, 0.0, 0.0]],
                           np.stack([np.cos(ang + 0.003), np.sin(ang + 0.003), np.zeros(n)], 1) * 1.4])
    P = np.concatenate([pos, pos2[1:]])
    nrm = rng.normal(size=(len(P), 3))
    nrm[:, 2] = np.abs(nrm[:, 2]) + 0.05
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    faces = np.stack([np.zeros(n, int), 1 + np.arange(n), 1 + n + np.arange(n)], 1)
    return Mesh(P, nrm, faces, "slivers")


def test_slivers():
    cfg = load_config(None, ["display.width=160", "display.height=128", "visa.local_viewer=false"])
    mesh = sliver_fan()
    out = run_all(cfg, mesh)
    assert out["phong"].coverage.sum() > 50
    st = out["fast-phong"].stats
    assert st["fast_phong_fallback"] >= 1          # the guard fired and is counted
    # random normals: any per-vertex or linear scheme is far from phong here
    # (the RM interpolates the normal per pixel, like phong); the guarded
    # methods degrade no further than Gouraud
    g = A.method_error(cfg, "gouraud", mesh=mesh)["psnr"]
    for m in ("fast-phong", "polar-angle"):
        assert A.method_error(cfg, m, mesh=mesh)["psnr"] > g - 1.0, m
    assert A.method_error(cfg, "reflectance-map", mesh=mesh)["psnr"] > 40


def ground_grid(n=12, size=40.0):
    """A big ground plane (y = -0.5) that runs under and behind the eye."""
    g = np.linspace(-size, size, n + 1)
    X, Z = np.meshgrid(g, g)
    pos = np.stack([X.ravel(), np.full(X.size, -0.5), Z.ravel()], 1)
    # a gently bumpy normal field so the shading varies
    nrm = np.stack([0.2 * np.sin(X.ravel()), np.ones(X.size), 0.2 * np.cos(Z.ravel())], 1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    b, c, d = a + 1, a + n + 2, a + n + 1
    faces = np.concatenate([np.stack([a, d, c], 1), np.stack([a, c, b], 1)])
    return Mesh(pos, nrm, faces, "ground")


def test_near_plane_crossings():
    cfg = load_config(None, ["display.width=128", "display.height=96", "camera.eye=[0, 0, 0]",
                             "camera.target=[0, -0.3, -1]", "camera.near=0.05", "camera.far=100",
                             "visa.dirty_phong_pixels=6"])
    mesh = ground_grid()
    out = run_all(cfg, mesh)
    st = out["phong"].stats
    assert st["clipped"] > 0 and out["phong"].coverage.sum() > 3000
    d = out["dirty-phong"].stats
    # visible-length measurement: bounded work although edges reach behind the
    # eye; ground cells running from 0.6 to 7 units away converge slowly under
    # midpoint splitting, so the level cap may end it: then it is reported
    assert d["subdiv_levels"] <= 16 and d["subdiv_capped"] in (0, 1)
    assert d["subdiv_faces_out"] < 40 * d["subdiv_faces_in"]
    assert (out["dirty-phong"].coverage ^ out["gouraud"].coverage).sum() < 0.01 * out["gouraud"].coverage.sum()


@pytest.mark.parametrize("scale", [1e-4, 1e6])
def test_huge_and_tiny_coordinates(scale):
    base = ["display.width=128", "display.height=96", "visa.local_viewer=true"]
    cfg1 = load_config(None, base + ["camera.fit=off"])     # the default camera, scaled below
    cam = cfg1["camera"]
    cfgs = load_config(None, base + [f"camera.eye=[0, 0, {3 * scale}]", f"camera.near={0.1 * scale}",
                                     f"camera.far={100 * scale}"])
    sphere = make_builtin_fixed("sphere", 12)
    big = Mesh(sphere.positions * scale, sphere.normals, sphere.faces, "sphere")
    assert cam["eye"] == [0.0, 0.0, 3.0]
    a = run_all(cfg1, sphere)
    b = run_all(cfgs, big)
    for m in ALL:
        diff = (a[m].coverage ^ b[m].coverage).sum()
        assert diff <= 0.002 * a[m].coverage.sum(), (m, diff)
        both = a[m].coverage & b[m].coverage
        from mannavisa.studies.metrics import psnr
        assert psnr(a[m].image, b[m].image, both) > 40, m


def test_nonfinite_vertex_dropped():
    cfg = load_config(None, ["display.width=96", "display.height=80"])
    s = make_builtin_fixed("sphere", 8)
    pos = s.positions.copy()
    pos[5] = [np.inf, 0.0, 0.0]
    pos[9] = [1e300, -1e300, 1e300]
    mesh = Mesh(pos, s.normals, s.faces, "broken")
    out = run_all(cfg, mesh)
    assert out["phong"].stats["nonfinite"] >= 1
    assert out["phong"].coverage.sum() > 500


def test_degenerate_mesh_normals():
    """Zero-area faces and normals computed from them (fallback +z)."""
    cfg = load_config(None, ["display.width=96", "display.height=80"])
    s = make_builtin_fixed("torus", 8)
    pos = s.positions.copy()
    pos[s.faces[::7, 1]] = pos[s.faces[::7, 0]]          # collapse some edges
    mesh = Mesh(pos, vertex_normals(pos, s.faces), s.faces, "collapsed")
    out = run_all(cfg, mesh)
    assert out["phong"].coverage.sum() > 500


# ------------------------------------------------------------ huge coordinates
def _huge_tris(size, z=-2.0):
    """Two triangles of half-size `size` sharing the diagonal through the
    view centre (upper-left and lower-right halves of a square)."""
    from manna.transform import Triangles
    pts = np.array([[-size, -size, z, 1.0], [size, size, z, 1.0], [-size, size, z, 1.0], [size, -size, z, 1.0]])
    proj = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, -1.01, -0.2], [0, 0, -1.0, 0]])
    clip = pts @ proj.T
    f = np.array([[0, 1, 2], [0, 3, 1]])
    c = clip[f]
    eye = pts[f][:, :, :3]
    nrm = np.broadcast_to([0.0, 0.0, 1.0], eye.shape).copy()
    return Triangles(c, eye, nrm, np.arange(2, dtype=np.int64))


@pytest.mark.parametrize("size", [1e15, 1e30, 1e200])
def test_huge_triangles_clip_to_the_view_exactly(size):
    """Beyond manna.clip.EXACT_ABOVE the clip is exact: the polygon that
    covers the view ends on its corners (x/w, y/w = +-1 to rounding), and the
    edge the two triangles share gets bit-identical new vertices."""
    from manna.clip import EXACT_ABOVE, clip_polygons
    assert size > EXACT_ABOVE
    out = clip_polygons(_huge_tris(size))
    ndc = out.clip[:, :, :2] / out.clip[:, :, 3:4]
    assert np.isfinite(ndc).all()
    assert np.abs(ndc).max() <= 1.0 + 1e-12
    a = out.clip[out.source == 0].reshape(-1, 4)
    # triangle 0 covers the view's upper-left half: three corners
    for corner in ([-1, -1], [-1, 1], [1, 1]):
        assert (np.abs(a[:, :2] / a[:, 3:] - corner).max(axis=1) < 1e-12).any(), corner
    b = out.clip[out.source == 1].reshape(-1, 4)
    shared = {tuple(v) for v in a} & {tuple(v) for v in b}
    assert len(shared) == 2           # the diagonal's two new vertices, bit for bit


def test_moderate_triangles_keep_the_float_clip(monkeypatch):
    """Below the threshold nothing changes: the vectorised float path (the
    exact one is never called), agreeing with the exact clip to rounding."""
    from manna import clip as C
    from manna.clip import EXACT_ABOVE, _clip_exact, clip_polygons
    calls = []
    monkeypatch.setattr(C, "_clip_exact", lambda v: calls.append(1) or _clip_exact(v))
    assert len(clip_polygons(_huge_tris(EXACT_ABOVE * 4))) > 0 and calls    # the probe sees the exact path
    calls.clear()
    t = _huge_tris(EXACT_ABOVE / 4)
    out = clip_polygons(t)
    assert len(out) > 0 and not calls
    ex = _clip_exact(np.concatenate([t.clip[0], t.eye[0], t.normal[0]], axis=1))
    got = out.clip[out.source == 0].reshape(-1, 4)
    # the same polygon within float error, computed by the float path
    assert np.allclose(np.sort(np.unique(got, axis=0), axis=0), np.sort(np.unique(ex[:, :4], axis=0), axis=0),
                       rtol=1e-6, atol=1e-6 * EXACT_ABOVE * 2.0 ** -52)
